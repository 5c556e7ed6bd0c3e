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

from .. import DT
from ..progress import format_duration as _duration
from ..sim.warm import ticks
from ..topics import (EVALUATOR, GOVERNOR, INJECTOR, LAUNCHER_PREFIX, PLANT, RECORDER,
                      RUN_STATUS)
from . import dds
from ..paths import unique_dir
from .common import GO, GO_ENV, PARENT_ENV, Stop, localhost_only

NODES = ((INJECTOR, 'injector'), (GOVERNOR, 'governor'), (PLANT, 'plant'),
         (EVALUATOR, 'evaluator'), (RECORDER, 'recorder'))

#: Stepped-mode speed assumed for the up-front wall-time estimate (ticks per second, measured
#: on a 2-core machine with other load; the progress lines then give the measured rate).
STEPPED_TICKS_PER_S = {'single': 800.0, 'multi': 400.0}
#: How long the launcher listens for another graph in the namespace before it claims it.
#: KFR_TEST_CLAIM_WAIT_S replaces it for the test suite only, whose runs each have a ROS
#: domain of their own (test/conftest.py); users pass ``launch(..., claim_wait_s=...)``.
CLAIM_WAIT_S = float(os.environ.get('KFR_TEST_CLAIM_WAIT_S') or 2.0)
#: Wait after the graph is complete before the first tick (s) when the governor is not ours
#: (an external node, a PLC bridge): whether its writers have matched the plant and the
#: recorder cannot be seen from outside it. The built-in graph waits for none: each of its
#: nodes tells when its writers are matched (ros/common.MatchedGate).
FOREIGN_SETTLE_S = 2.0


#: How long past the watchdog a loop may be silent before the launcher's supervisor, which
#: does not share it, ends the run (s).
HANG_GRACE_S = 3.0


class HangGuard:
    """
    The launcher's supervisor: a thread that shares no executor with the run. ``beats`` maps
    a part's name to a function giving when it last showed life (``time.monotonic()``); when
    one is older than ``limit_s``, ``on_hang(reason)`` is called once, from the thread, with a
    reason naming the part and for how long it stopped.
    """

    def __init__(self, beats, limit_s, on_hang, period_s=0.2):
        import threading
        self.beats, self.limit_s, self.on_hang = beats, limit_s, on_hang
        self.period_s = period_s
        self.reason = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name='kfr-hang-guard', daemon=True)

    def start(self):
        self.thread.start()
        return self

    def stop(self):
        self._stop.set()

    def check(self, now=None):
        """The reason of a hang, or None (also what the thread calls)."""
        now = time.monotonic() if now is None else now
        for name, beat in self.beats.items():
            last = beat()
            if last is not None and now - last > self.limit_s:
                return (f'supervisor: {name} stopped: no sign of life for {now - last:.1f} s '
                        f'(limit: watchdog + {HANG_GRACE_S:g} s); the run is ended without '
                        'its final result')
        return None

    def _run(self):
        while not self._stop.wait(self.period_s):
            reason = self.check()
            if reason:
                self.reason = reason
                self.on_hang(reason)
                return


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


class Progress:
    """Expected wall time up front, then progress with counts and an ETA (stderr, sparse)."""

    MIN_GAP_S = 5.0   # at most one line this often for the 10 % steps
    MAX_GAP_S = 30.0  # and at least this often (the injector reports every 30 s too)

    def __init__(self, request, mode, layout, enabled=True, stream=None, *, test=None,
                 ticks=None):
        """``request`` (a RunRequest) gives the test's name and ticks, or ``test`` and
        ``ticks`` do (a RunSpec launched as given)."""
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.test = test if test is not None else request.test.name
        self.ticks = ticks if ticks is not None else len(request.signal.f)
        self.mode = mode
        self.layout = layout
        self.printed_at = None
        self.lines = 0

    def expected_wall_s(self):
        if self.mode == 'realtime':
            return self.ticks * DT
        return self.ticks / STEPPED_TICKS_PER_S[self.layout]

    def say(self, text):
        if self.enabled:
            print(text, file=self.stream, flush=True)
            self.lines += 1

    def announce(self):
        sim_s = self.ticks * DT
        how = ('real time' if self.mode == 'realtime' else
               f'stepped {self.layout}, estimated at {STEPPED_TICKS_PER_S[self.layout]:g} '
               'ticks/s')
        self.say(f'{self.test}: {self.ticks} ticks ({_duration(sim_s)} of signal); expected '
                 f'wall time about {_duration(self.expected_wall_s())} ({how})')
        self.printed_at = time.monotonic()

    def update(self, status):
        sent, elapsed = status.get('sent'), status.get('elapsed_s')
        if not isinstance(sent, int) or not isinstance(elapsed, (int, float)) or sent <= 0:
            return
        now = time.monotonic()
        gap = now - (self.printed_at or 0.0)
        step = status.get('sent', 0) * 10 // max(1, self.ticks)
        if gap < self.MIN_GAP_S or (gap < self.MAX_GAP_S and step == getattr(self, 'step', -1)):
            return
        self.step = step
        rate = sent / elapsed if elapsed > 0 else 0.0
        eta = (self.ticks - sent) / rate if rate > 0 else float('nan')
        self.say(f'{self.test}: {sent}/{self.ticks} ticks ({100.0 * sent / self.ticks:.0f} %), '
                 f'{_duration(elapsed)} elapsed, {rate:.0f} ticks/s, ETA {_duration(eta)}')
        self.printed_at = now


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
    if mode not in ('stepped', 'realtime'):
        raise ValueError(f'--mode {mode!r}: expected stepped or realtime')
    if layout not in ('single', 'multi'):
        raise ValueError(f'--layout {layout!r}: expected single or multi')
    if governor not in ('builtin', 'external', 'modbus'):
        raise ValueError(f'--governor {governor!r}: expected builtin, external or modbus')
    bridge = None
    if governor == 'modbus':  # the PLC's bridge stands in for an external governor
        from .modbus_bridge import BridgeLaunch
        bridge = BridgeLaunch(plc_map, plc_host, plc_port, plc_timeout_s, mode)
        governor = 'external'
    if domain_id is not None and not 0 <= int(domain_id) <= 232:
        raise ValueError(f'--domain-id {domain_id}: expected 0 to 232')
    interface = dds.check_interface(network_interface)
    if live_port:
        from ..live import check_port
        check_port(live_port, live_host)  # a port in use: refused before any node starts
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
    bag = unique_dir(out, bag_name or f'ros_{test_name.replace(":", "_")}')
    Path(out).mkdir(parents=True, exist_ok=True)
    run_id = uuid.uuid4().hex[:12]
    params = _parameters(spec, mode, bag, watchdog_s, start_timeout_s, t_fme_s)
    params.update({'run_id': run_id, 'governor': governor, 'live_port': int(live_port),
                   'live_host': str(live_host),
                   'governor_timeout_s': governor_timeout(governor_timeout_s, bridge)})
    if bridge is not None:
        params.update(bridge.graph_parameters(plc_limits))
    # Discovery is per pair of endpoints: the injector seeing every peer does not mean that
    # the governor's setpoint writer has matched the plant (or the recorder) yet, and a
    # setpoint sent before it has is lost to that reader. Our nodes say when theirs have
    # (common.MatchedGate); a foreign governor's writers are given time.
    params['settle_s'] = 0.0 if governor == 'builtin' else FOREIGN_SETTLE_S
    # Partial scoring would stall the shared executor, and with it the real-time ticks.
    params['partial_results'] = not (mode == 'realtime' and layout == 'single')
    info = {'test': test_name, 'bag': str(bag), 'layout': layout, 'mode': mode}
    shown = Progress(None, mode, layout, progress, test=test_name, ticks=ticks)
    started = time.monotonic()
    with dds.environment(interface):
        localhost_only()
        if layout == 'single':
            code, message = _run_single(params, governor, namespace, domain_id, run_id, info,
                                        shown, claim_wait_s, bridge)
        else:
            code, message = _run_multi(params, governor, namespace, domain_id, bag, run_id,
                                       info, shown, claim_wait_s, bridge)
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


def _run_single(params, governor, namespace, domain_id, run_id, info, shown, claim_wait_s,
                bridge=None):
    import rclpy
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


def _run_multi(params, governor, namespace, domain_id, bag, run_id, info, shown,
               claim_wait_s, bridge=None):
    import rclpy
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
        return _supervise(children, stop, logs, watch,
                          float(params['watchdog_s']) + HANG_GRACE_S, bridge)
    finally:
        if bridge is not None:
            bridge.stop()
        _stop_all(children)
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


def _tail(path, lines=5):
    try:
        text = Path(path).read_text().strip().splitlines()
    except OSError:
        return ''
    return '\n'.join(text[-lines:])


def _exit_text(code):
    if code is not None and code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


def _process_state(pid):
    """'stopped' / 'zombie' / ... for a process, from /proc (None when unknown)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    state = stat[stat.rindex(')') + 2:].split()[0]
    return {'T': 'stopped (SIGSTOP?)', 't': 'stopped by a debugger', 'Z': 'a zombie (it died)',
            'D': 'blocked in I/O'}.get(state)


def _injector_failed(proc, logs):
    """Why the injector failed, never empty: its state (stopped, a zombie) or how it exited,
    then its log's last lines (or that its log is empty)."""
    code = proc.poll()
    state = _process_state(proc.pid) if code is None else None
    how = f'is {state}' if state else _exit_text(code) if code is not None else 'failed'
    tail = _tail(logs / 'fcr_injector.log', 3)
    return (f'fcr_injector failed: fcr_injector (pid {proc.pid}) {how}; '
            + (f'its log ends: {tail}' if tail else f'its log {logs / "fcr_injector.log"} is '
               'empty'))


def _blame(reason, children):
    """Add the process state of the nodes a failure names (a stopped plant says so)."""
    notes = []
    for name, (proc, _out) in children.items():
        if name in reason:
            state = _process_state(proc.pid) if proc.poll() is None else None
            if state:
                notes.append(f'{name} (pid {proc.pid}) is {state}')
    return reason + (' [' + '; '.join(notes) + ']' if notes else '')


def _beat_of(path):
    """When the file at ``path`` was last touched, on the monotonic clock (None until it
    exists: the injector creates it once it supervises the run)."""
    try:
        age = time.time() - path.stat().st_mtime
    except OSError:
        return None
    return time.monotonic() - max(0.0, age)


#: The recorder's own wait for the evaluator's final result after the run ended (its
#: ``results_timeout_s`` default, ros/recorder.py).
RECORDER_RESULTS_TIMEOUT_S = 10.0


def _supervise(children, stop, logs, watch, hang_limit_s=None, bridge=None):
    """
    Wait for the run; the first failure is blamed: a node process that exits during the
    run, or the injector's watchdog / isolation verdict on ``run/status`` (naming the node it
    waited for), before the recorder that closes the bag after either.
    """
    recorder = children[RECORDER][0]
    injector = children[INJECTOR][0]
    failure = None
    # The injector's supervision (its watchdog) runs in its own process: when that process
    # stops, nothing of the run notices it but this loop (the injector touches the file).
    # The recorder's likewise: a recorder that stops leaves the launcher waiting for its bag
    # once the injector is done.
    beats = {f'{name} (pid {children[name][0].pid})':
             (lambda n=name: _beat_of(logs / f'{n}.heartbeat')
              if children[n][0].poll() is None else None)
             for name in (INJECTOR, RECORDER)}
    guard = HangGuard(beats, hang_limit_s or 1e9, lambda _reason: None)
    # Once the injector has ended well, the recorder closes the bag when its "done" status
    # arrives (and the final result, within its results_timeout_s): give it that and the hang
    # limit, then name it. A recorder still beating but never told the run ended would
    # otherwise be waited for without end (seen under load: a lost final status).
    injector_ended = None
    recorder_limit_s = RECORDER_RESULTS_TIMEOUT_S + (hang_limit_s or HANG_GRACE_S)
    while failure is None:
        watch.spin(0.05)
        hung = guard.check()
        if hung:
            failure = _blame(hung, children)
            break
        if injector_ended is None and injector.poll() == 0:
            injector_ended = time.monotonic()
        if injector_ended is not None and recorder.poll() is None and \
                time.monotonic() - injector_ended > recorder_limit_s:
            failure = (f'mcap_recorder (pid {recorder.pid}) did not close the bag within '
                       f'{recorder_limit_s:.0f} s of fcr_injector ending (exit 0): the run\'s '
                       'final status never reached it; the bag holds what was recorded')
            break
        if stop.requested:
            _close_recorder(recorder)
            return 130, 'interrupted'
        reason = (bridge.failure() if bridge is not None else None) or watch.failed_reason()
        if reason:
            failure = _blame(reason, children)
            break
        if recorder.poll() is not None:
            break
        for name, (proc, _out) in children.items():
            code = proc.poll()
            if code is None or name == RECORDER or (name == INJECTOR and code == 0):
                continue
            if name == INJECTOR:
                failure = watch.failed_reason() or _injector_failed(proc, logs)
            else:
                failure = (f'{name} (pid {proc.pid}) {_exit_text(code)} during the run; its '
                           f'log ({logs / (name + ".log")}):\n{_tail(logs / (name + ".log"))}')
            break
    if failure is not None:
        if bridge is not None and bridge.failure():
            bridge.settle(watch.spin)
        _close_recorder(recorder)
        return 1, failure
    # The recorder closed the bag: a finished run, or one the injector failed (its status
    # may still be on its way) or a recorder that failed on its own.
    deadline = time.monotonic() + 5
    while injector.poll() is None and time.monotonic() < deadline:
        watch.spin(0.05)
    for _ in range(10):
        if watch.status and watch.status.get('state') in ('done', 'failed'):
            break
        watch.spin(0.05)
    reason = watch.failed_reason()
    if reason:
        return 1, _blame(reason, children)
    if injector.returncode not in (0, None):
        return 1, _injector_failed(injector, logs)
    if recorder.returncode not in (0, None):
        return 1, (f'mcap_recorder {_exit_text(recorder.returncode)}: '
                   + _tail(logs / 'mcap_recorder.log'))
    return 0, ''


def _close_recorder(recorder):
    if recorder.poll() is None:
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(timeout=10)
        except subprocess.TimeoutExpired:
            recorder.kill()


def _stop_all(children):
    for name, (proc, _out) in children.items():
        if proc.stdin is not None and not proc.stdin.closed:
            try:
                proc.stdin.close()  # one still waiting for "go" ends (common.wait_for_go)
            except OSError:
                pass
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.send_signal(signal.SIGCONT)  # a stopped node gets the SIGTERM too
    deadline = time.monotonic() + 5
    for name, (proc, out) in children.items():
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        out.close()


__all__ = ['launch', 'LaunchResult']
