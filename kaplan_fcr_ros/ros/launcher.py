"""
The graph launcher: start the five nodes for one test, wait for the run, always leave a
finalized bag, and hand back its path and results.

``single`` layout: all nodes in this process on one EventsExecutor (the fast path).
``multi``: one process per node, as a hardware-in-the-loop rig would run them.
``governor='external'``: the built-in governor is not started; the injector waits (with a
timeout and a message saying what is missing) for a node that subscribes ``fcr/frequency``
and publishes ``governor/gv_setpoint``. ``governor='modbus'``: a governor PLC over Modbus TCP
through the ``plc_bridge`` node (:mod:`.modbus_bridge`, its own process in either layout).

Python API::

    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import make_request
    result = launch(make_request('fcr-n-sine:40', 0.75, 0.04), layout='multi', domain_id=42)
    result.bag, result.results, result.returncode, result.complete

Trust: the launcher claims the namespace on its domain before any node starts and refuses
the run when another graph or a foreign publisher is there (:mod:`.isolation`); every node
process ends with the launcher, also on SIGKILL (:class:`.common.ParentWatch`); the DDS
sockets of every node and of the launcher stay on loopback unless ``network_interface`` opens
one (:mod:`.dds`); the first failure is blamed (a stopped plant is reported as the plant, not
as the recorder that closed the bag after it); progress with an ETA goes to stderr.
"""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..sim.warm import ticks
from ..topics import (EVALUATOR, GOVERNOR, INJECTOR, LAUNCHER_PREFIX, PLANT, RECORDER,
                      RUN_STATUS)
from . import dds
from ..paths import unique_dir
from .common import GO, GO_ENV, PARENT_ENV, Stop, localhost_only
from .launch_progress import STEPPED_TICKS_PER_S, Progress  # noqa: F401 (importable here)
from .supervision import HANG_GRACE_S, HangGuard, stop_all, supervise

NODES = ((INJECTOR, 'injector'), (GOVERNOR, 'governor'), (PLANT, 'plant'),
         (EVALUATOR, 'evaluator'), (RECORDER, 'recorder'))

def claim_wait_default(environ=os.environ):
    """
    How long a launch listens for another graph in its namespace before it claims it (s):
    ``KFR_CLAIM_WAIT_S`` when set (more than 0, at most 60), else 2 s. On a machine or a ROS
    domain of its own a shorter wait starts each run sooner (the test suite, whose runs each
    have a domain of their own, uses 0.3 s); ``launch(..., claim_wait_s=...)`` sets it per
    run. ``KFR_TEST_CLAIM_WAIT_S``, its name before, is read too.
    """
    from ..errors import InputError
    for name in ('KFR_CLAIM_WAIT_S', 'KFR_TEST_CLAIM_WAIT_S'):
        text = environ.get(name)
        if text:
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not 0 < value <= 60:
                raise InputError(f'{name}={text!r}: expected seconds, more than 0, at most 60')
            return value
    return 2.0


#: How long the launcher listens for another graph in the namespace before it claims it.
CLAIM_WAIT_S = claim_wait_default()
#: Wait after the graph is complete before the first tick (s) when the governor is not ours
#: (an external node, a PLC bridge): whether its writers have matched the plant and the
#: recorder cannot be seen from outside it. The built-in graph waits for none: each of its
#: nodes tells when its writers are matched (ros/common.MatchedGate).
FOREIGN_SETTLE_S = 2.0


@dataclass
class LaunchResult:
    """What a launched run left: the bag, its final results, and how it ended."""

    bag: Path
    returncode: int
    message: str = ''
    results: dict = None
    status: dict = None
    wall_s: float = 0.0
    metadata: dict = field(default_factory=dict)
    #: True only when the run finished and the evaluator's final (non-partial) result arrived.
    complete: bool = False
    run_id: str = ''


def _parameters(spec, mode, bag, watchdog_s, start_timeout_s, t_fme_s):
    """Every node's parameters for one run (each node reads the ones it declares): the run
    itself is the one ``run_spec`` (JSON here; the multi layout hands its processes a file)."""
    params = {'run_spec': spec.to_json(), 'mode': mode}
    params.update({'bag_path': str(bag), 'watchdog_s': float(watchdog_s),
                   'start_timeout_s': float(start_timeout_s), 't_fme_s': float(t_fme_s),
                   'expected_frequency_subscribers': 3})
    return params


def _finish(bag, code, message, wall, run_id=''):
    from ..bag.reader import read_bag
    from ..bag.recover import recover_if_needed
    result = LaunchResult(Path(bag), code, message, wall_s=wall, run_id=run_id)
    if not Path(bag).exists():
        return result  # refused before any node started: nothing recorded
    try:
        recover_if_needed(bag)  # a recorder killed inside a flush: summary, metadata.yaml
        data = read_bag(bag)
    except ValueError as exc:
        result.message = (message + '; ' if message else '') + str(exc)
        return result
    result.results = data.results
    result.metadata = data.metadata or {}
    try:
        stamps, values = data.topics[data.find_topic(RUN_STATUS.name)]
        result.status = json.loads(values[-1]) if len(values) else None
    except ValueError:
        pass
    result.complete = bool(
        code == 0 and isinstance(result.results, dict)
        and result.results.get('partial') is False
        and isinstance(result.status, dict) and result.status.get('state') == 'done')
    # The recorder's end-of-run check (ros/recorder.py): a per-tick topic short of ticks
    # makes the run incomplete, whatever the evaluator said about what it received.
    report = data._json('recorder/report')
    if isinstance(report, dict):
        result.metadata = dict(result.metadata, recorder=report)
        if report.get('complete') is False:
            result.complete = False
            error = f'mcap_recorder lost samples: {report.get("error")}'
            result.message = (result.message + '; ' if result.message else '') + error
    return result


class _Quoted(str):
    """A string parameter value, written single-quoted (``params_yaml``)."""


class _ParamsDumper(yaml.SafeDumper):
    pass


_ParamsDumper.add_representer(
    _Quoted, lambda dumper, value: dumper.represent_scalar('tag:yaml.org,2002:str', str(value),
                                                           style="'"))


def params_yaml(tree):
    """
    A ROS 2 parameters file (``--params-file``) of ``tree``, every string value quoted. rcl's
    parser types an unquoted scalar by its look, where YAML 1.1 (PyYAML) does not: a run id
    such as ``76222218e08`` reads as the double 7.6e15 and the node refuses it ("Trying to set
    parameter 'run_id' to '76222218008.0' of type 'DOUBLE', expecting type 'STRING'"; CI,
    one run of several hundred).
    """
    def quoted(value):
        if isinstance(value, dict):
            return {k: quoted(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [quoted(v) for v in value]
        return _Quoted(value) if isinstance(value, str) else value
    return yaml.dump(quoted(tree), Dumper=_ParamsDumper)


class _Watch:
    """The launcher's node: it claims the namespace and follows ``run/status``."""

    def __init__(self, context, namespace, domain_id, run_id, info, governor, progress):
        from rclpy.node import Node
        from std_msgs.msg import String

        from .common import LATCHED, make_executor
        from .isolation import NamespaceClaim
        self.node = Node(f'{LAUNCHER_PREFIX}_{os.getpid()}', namespace=namespace,
                         context=context)
        self.executor = make_executor(context)
        self.executor.add_node(self.node)
        self.claim = NamespaceClaim(self.node, self.executor, namespace, domain_id, run_id,
                                    info, governor)
        self.progress = progress
        self.status = None
        self.node.create_subscription(String, RUN_STATUS.name, self._on_status, LATCHED)

    def _on_status(self, msg):
        try:
            status = json.loads(msg.data)
        except ValueError:
            return
        if not isinstance(status, dict):
            return
        self.status = status
        if status.get('state') == 'running':
            self.progress.update(status)

    def failed_reason(self):
        if isinstance(self.status, dict) and self.status.get('state') == 'failed':
            return str(self.status.get('reason') or 'fcr_injector reported the run failed')
        return None

    def spin(self, timeout_s):
        self.executor.spin_once(timeout_sec=timeout_s)

    def destroy(self):
        self.node.destroy_node()


def launch(request, mode='stepped', layout='single', governor='builtin', namespace='',
           domain_id=None, out='runs', bag_name=None, unit_file='', overrides=(),
           watchdog_s=5.0, start_timeout_s=30.0, t_fme_s=1.0, network_interface='loopback',
           progress=True, claim_wait_s=CLAIM_WAIT_S, live_port=0, live_host='127.0.0.1',
           plc_map=None, plc_host='127.0.0.1', plc_port=None, plc_timeout_s=0.5,
           plc_limits=None, governor_timeout_s=None):
    """
    Run ``request`` (a :class:`~kaplan_fcr_ros.sim.runner.RunRequest`, or a
    :class:`~kaplan_fcr_ros.sim.spec.RunSpec`) on the node graph. Every node is handed the
    run's spec whole (its unit as given, also one built in memory); ``unit_file`` and
    ``overrides`` are accepted for compatibility and not needed (the spec holds the unit).

    ``network_interface``: ``'loopback'`` (default: every DDS socket on 127.0.0.1), an IPv4
    address of this machine (that interface too, for a governor on another machine) or
    ``'all'`` (DDS as the environment configures it). ``progress``: expected wall time, then
    progress lines, on stderr. ``live_port``: serve the run to Foxglove on this WebSocket port
    from the recorder (0: no live view; kaplan_fcr_ros/live.py), on ``live_host``.
    ``governor_timeout_s``: real time, fail when the governor has published nothing for
    this long (default ``core.contract.GOVERNOR_TIMEOUT_S``, 1 s).

    ``governor='modbus'``: a governor PLC over Modbus TCP (real time only): the bridge node
    (:mod:`.modbus_bridge`) polls the PLC at ``plc_host`` (loopback by default) and
    ``plc_port`` (default: the map's) with the register map ``plc_map``; ``plc_timeout_s``
    of silence fails the run naming the PLC; ``plc_limits`` overrides the I/O gate's limits
    (``{'plc_io_max_p99_s': 0.05, ...}``, EvaluationSettings).
    """
    return _launch(request, LaunchOptions(
        mode=mode, layout=layout, governor=governor, namespace=namespace, domain_id=domain_id,
        out=out, bag_name=bag_name, watchdog_s=watchdog_s, start_timeout_s=start_timeout_s,
        t_fme_s=t_fme_s, network_interface=network_interface, progress=progress,
        claim_wait_s=claim_wait_s, live_port=live_port, live_host=live_host, plc_map=plc_map,
        plc_host=plc_host, plc_port=plc_port, plc_timeout_s=plc_timeout_s,
        plc_limits=plc_limits, governor_timeout_s=governor_timeout_s))


@dataclass
class LaunchOptions:
    """
    How a run is launched: :func:`launch`'s keyword arguments (see there), checked once when
    made, each error naming the option, its value and what was expected.
    """

    mode: str = 'stepped'
    layout: str = 'single'
    governor: str = 'builtin'
    namespace: str = ''
    domain_id: object = None
    out: object = 'runs'
    bag_name: object = None
    watchdog_s: float = 5.0
    start_timeout_s: float = 30.0
    t_fme_s: float = 1.0
    network_interface: str = 'loopback'
    progress: bool = True
    claim_wait_s: float = CLAIM_WAIT_S
    live_port: int = 0
    live_host: str = '127.0.0.1'
    plc_map: object = None
    plc_host: str = '127.0.0.1'
    plc_port: object = None
    plc_timeout_s: float = 0.5
    plc_limits: object = None
    governor_timeout_s: object = None

    def __post_init__(self):
        if self.mode not in ('stepped', 'realtime'):
            raise ValueError(f'--mode {self.mode!r}: expected stepped or realtime')
        if self.layout not in ('single', 'multi'):
            raise ValueError(f'--layout {self.layout!r}: expected single or multi')
        if self.governor not in ('builtin', 'external', 'modbus'):
            raise ValueError(f'--governor {self.governor!r}: expected builtin, external or '
                             'modbus')
        if self.domain_id is not None and not 0 <= int(self.domain_id) <= 232:
            raise ValueError(f'--domain-id {self.domain_id}: expected 0 to 232')

    @property
    def graph_governor(self):
        """The governor as the graph sees it: ``builtin`` or ``external`` (a PLC's bridge
        stands in for an external governor)."""
        return 'external' if self.governor == 'modbus' else self.governor


def _launch(request, opts):
    """:func:`launch` with its options checked (:class:`LaunchOptions`)."""
    bridge = None
    if opts.governor == 'modbus':
        from .modbus_bridge import BridgeLaunch
        bridge = BridgeLaunch(opts.plc_map, opts.plc_host, opts.plc_port, opts.plc_timeout_s,
                              opts.mode)
    governor, mode, layout = opts.graph_governor, opts.mode, opts.layout
    interface = dds.check_interface(opts.network_interface)
    if opts.live_port:
        from ..live import check_port
        check_port(opts.live_port, opts.live_host)  # a port in use: refused before any node
    from ..sim.spec import RunSpec
    if isinstance(request, RunSpec):
        # A spec runs as given: the nodes are handed it whole (not turned into a request and
        # back into a spec). It is resolved here once, so that a bad spec is refused before
        # any node starts, and for the progress's tick count.
        spec = request.with_(mode=mode)
        resolved = spec.to_request()
        test_name, ticks = resolved.test.name, len(resolved.signal.f)
    else:
        spec = RunSpec.from_request(request, mode=mode)
        _check_signal(request, spec)
        test_name, ticks = request.test.name, len(request.signal.f)
        resolved = request
    bag = unique_dir(opts.out, opts.bag_name or f'ros_{test_name.replace(":", "_")}')
    if bridge is not None:
        # Every entry of the map once, before any node starts (``kaplan-fcr plc check``): a
        # wrong address, too many registers or a PLC that does not answer is named now,
        # not seconds into the graph as a silent PLC.
        from .common import operating_point
        failure = bridge.check(operating_point(resolved, mode))
        if failure:
            return LaunchResult(Path(bag), 1, failure)
    Path(opts.out).mkdir(parents=True, exist_ok=True)
    run_id = uuid.uuid4().hex[:12]
    params = _parameters(spec, mode, bag, opts.watchdog_s, opts.start_timeout_s, opts.t_fme_s)
    params.update({'run_id': run_id, 'governor': governor, 'live_port': int(opts.live_port),
                   'live_host': str(opts.live_host),
                   'governor_timeout_s': governor_timeout(opts.governor_timeout_s, bridge)})
    if bridge is not None:
        params.update(bridge.graph_parameters(opts.plc_limits))
    # Discovery is per pair of endpoints: the injector seeing every peer does not mean that
    # the governor's setpoint writer has matched the plant (or the recorder) yet, and a
    # setpoint sent before it has is lost to that reader. Our nodes say when theirs have
    # (common.MatchedGate); a foreign governor's writers are given time.
    params['settle_s'] = 0.0 if governor == 'builtin' else FOREIGN_SETTLE_S
    # Partial scoring would stall the shared executor, and with it the real-time ticks.
    params['partial_results'] = not (mode == 'realtime' and layout == 'single')
    info = {'test': test_name, 'bag': str(bag), 'layout': layout, 'mode': mode}
    shown = Progress(None, mode, layout, opts.progress, test=test_name, ticks=ticks)
    started = time.monotonic()
    with dds.environment(interface):
        localhost_only()
        if layout == 'single':
            code, message = _run_single(params, opts, run_id, info, shown, bridge)
        else:
            code, message = _run_multi(params, opts, bag, run_id, info, shown, bridge)
    return _finish(bag, code, message, time.monotonic() - started, run_id)


def governor_timeout(given, bridge=None):
    """
    The injector's real-time limit of the governor's silence (s): ``given``, else
    ``core.contract.GOVERNOR_TIMEOUT_S`` (1 s), and with a PLC bridge at least twice the
    bridge's ``--plc-timeout``, so that a silent PLC is named by the bridge (address, unit,
    last good exchange, the Modbus error) before the injector's plainer watchdog fires (with
    both at 1 s they raced, and the plainer one sometimes won).
    """
    from ..core.contract import GOVERNOR_TIMEOUT_S
    if given is not None:
        return float(given)
    if bridge is not None:
        return max(GOVERNOR_TIMEOUT_S, 2.0 * bridge.timeout_s)
    return float(GOVERNOR_TIMEOUT_S)


def _check_signal(request, spec):
    """The nodes rebuild the signal from the spec: refuse a request whose signal is not the
    one its test and options give (one edited by hand would silently not be what runs)."""
    import numpy as np

    from ..errors import InputError
    built = spec.signal().f
    given = np.asarray(request.signal.f, dtype=float)
    if built.shape != given.shape or not np.array_equal(built, given):
        raise InputError(
            f'launch: the request\'s signal ({len(given)} ticks) is not the one {spec.test} '
            f'gives ({len(built)} ticks{", options " + str(spec.options) if spec.options else ""}'
            '); the graph runs what a RunSpec describes: make the request with make_request '
            '(stop_s to cut it) or replay the frequency (replay:PATH)')


def _run_single(params, opts, run_id, info, shown, bridge=None):
    import rclpy
    governor, namespace, domain_id = opts.graph_governor, opts.namespace, opts.domain_id
    claim_wait_s = opts.claim_wait_s
    from rclpy.parameter import Parameter

    from .common import spin_until
    from .evaluator import FcrEvaluatorNode
    from .governor import FcrGovernorNode
    from .injector import FcrInjector
    from .plant import KaplanPlantNode
    from .recorder import McapRecorderNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    stop = Stop()
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    nodes = []
    watch = None
    try:
        stop.install()
        watch = _Watch(context, namespace, domain_id, run_id, info, governor, shown)
        # The compiled ticks load while the claim listens (it only waits for discovery).
        problems = watch.claim.check(claim_wait_s, work=ticks)
        if problems:
            return 1, watch.claim.refusal(problems)
        watch.claim.publish()
        if bridge is not None:  # its own process: its socket I/O stays off this executor
            bridge.attach(watch.node)
            bridge.start(str(params['bag_path']) + '_logs', namespace, domain_id)
        shown.announce()
        classes = [McapRecorderNode, FcrEvaluatorNode, KaplanPlantNode]
        if governor == 'builtin':
            classes.append(FcrGovernorNode)
        classes.append(FcrInjector)
        executor = watch.executor
        for cls in classes:
            nodes.append(cls(context, namespace=namespace, parameter_overrides=overrides))
            executor.add_node(nodes[-1])
        recorder, injector = nodes[0], nodes[-1]

        def hang(_reason):
            # The shared executor stopped: wake it (a shut-down context ends its wait) and
            # stop the spin loop, so that the bag is closed and the reason returned.
            stop.requested = True
            context.try_shutdown()
        guard = HangGuard({'the single-process executor (every node of the run)':
                           lambda: injector.heartbeat if injector.state == 'running'
                           else None},
                          float(params['watchdog_s']) + HANG_GRACE_S, hang).start()
        try:
            spin_until(executor, context, recorder.finished, stop, parent=bridge)
        finally:
            guard.stop()
        if guard.reason:
            recorder.close()
            return 1, guard.reason
        if bridge is not None and bridge.failure():
            bridge.settle(lambda t: executor.spin_once(timeout_sec=t))
            recorder.close()
            return 1, bridge.failure()
        if stop.requested:
            recorder.close()
            return 130, 'interrupted'
        if injector.failed:
            return 1, injector.reason
        return 0, ''
    finally:
        if bridge is not None:
            bridge.stop()
        for node in nodes:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        if watch is not None:
            watch.destroy()
        if context.ok():
            rclpy.shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_multi(params, opts, bag, run_id, info, shown, bridge=None):
    import rclpy
    governor, namespace, domain_id = opts.graph_governor, opts.namespace, opts.domain_id
    claim_wait_s = opts.claim_wait_s
    logs = Path(str(bag) + '_logs')
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env[PARENT_ENV] = str(os.getpid())  # the nodes die with this process (ParentWatch)
    # The nodes run the launcher's own copy of the package, not one that happens to lie in
    # the current folder (``python -m`` would put the folder first on the path; ``-P`` does
    # not): a clone or an older copy there would run other code, and compile it anew.
    package_root = str(Path(__file__).resolve().parents[2])
    env['PYTHONPATH'] = os.pathsep.join(
        [package_root] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    children = {}
    stop = Stop()
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    watch = None
    claimed = False
    try:
        stop.install()
        watch = _Watch(context, namespace, domain_id, run_id, info, governor, shown)
        # The node processes start now and load what they need (imports, the compiled ticks)
        # while the claim listens; they join the graph only on "go" (common.GO_ENV), so a
        # refused run disturbs nothing there.
        logs.mkdir(parents=True, exist_ok=True)
        params_file = logs / 'params.yaml'
        for name, module in NODES:
            if name == GOVERNOR and governor == 'external':
                continue
            cmd = [sys.executable, '-P', '-m', f'kaplan_fcr_ros.ros.{module}', '--ros-args',
                   '--params-file', str(params_file)]
            if namespace.strip('/'):
                cmd += ['-r', f'__ns:=/{namespace.strip("/")}']
            out = open(logs / f'{name}.log', 'w')
            children[name] = (subprocess.Popen(cmd, env=dict(env, **{GO_ENV: '1'}),
                                               stdin=subprocess.PIPE, stdout=out,
                                               stderr=subprocess.STDOUT), out)
        problems = watch.claim.check(claim_wait_s)
        if problems:
            return 1, watch.claim.refusal(problems)
        watch.claim.publish()
        claimed = True
        spec_file = logs / 'run_spec.json'
        spec_file.write_text(params['run_spec'])
        params = dict(params, run_spec=str(spec_file.resolve()))
        # Each node process its own heartbeat file (the injector and the recorder touch it).
        node_params = {f'/**/{name}': {'ros__parameters': {
            'heartbeat_file': str(logs / f'{name}.heartbeat')}} for name in (INJECTOR, RECORDER)}
        params_file.write_text(params_yaml(dict({'/**': {'ros__parameters': params}},
                                                **node_params)))
        shown.announce()
        for proc, _out in children.values():
            _go(proc)
        if bridge is not None:
            bridge.attach(watch.node)
            bridge.start(logs, namespace, domain_id)
        return supervise(children, stop, logs, watch,
                          float(params['watchdog_s']) + HANG_GRACE_S, bridge)
    finally:
        if bridge is not None:
            bridge.stop()
        stop_all(children)
        if not claimed:
            shutil.rmtree(logs, ignore_errors=True)  # refused or interrupted: nothing kept
        if watch is not None:
            watch.destroy()
        if context.ok():
            rclpy.shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _go(proc):
    """Let a node process started before the claim join the graph (common.GO_ENV); one that
    already ended is named by the supervision."""
    try:
        proc.stdin.write(f'{GO}\n'.encode())
        proc.stdin.close()
    except OSError:
        pass


__all__ = ['launch', 'LaunchOptions', 'LaunchResult']
