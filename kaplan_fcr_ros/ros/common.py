"""Shared pieces of the nodes: QoS, run parameters, signal handling and the spin loop."""

import json
import os
import signal
import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from .. import DT

from ..signals.editions import DEFAULT_EDITION
from ..topics import OPERATING_POINT, SIGNAL_QOS_DEPTH, volatile_readers
from ..procs import die_with_parent
from ..unit_config import UnitConfig, parse_set


#: Nanoseconds of one tick (10 ms): tick k is ``clock`` k x 10 ms.
NS_PER_TICK = int(round(DT * 1e9))


def tick_clock(k):
    """The ``clock`` message of tick ``k``: the injector's ``clock`` and a governor's tick
    echo (``governor/tick``) carry it."""
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(k) * NS_PER_TICK, 1_000_000_000)
    return msg


def clock_tick(msg):
    """The tick a ``clock`` message names (the inverse of :func:`tick_clock`)."""
    return int(round((msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) / NS_PER_TICK))


def qos(topic):
    """The rclpy QoS of a topic (reliable; transient local for latched topics)."""
    if getattr(topic, 'latched', False):
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

_TYPES = {str: ParameterType.PARAMETER_STRING, float: ParameterType.PARAMETER_DOUBLE,
          bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          list: ParameterType.PARAMETER_STRING_ARRAY}

#: Run parameters shared by the injector, governor, plant and evaluator: (default, unit, text).
#: ``run_spec`` (a RunSpec as JSON, or the path of a spec file or bag) describes the whole run
#: and is what the launcher sets; the flat ones below it are for a node started by hand or by
#: launch/kaplan_fcr.launch.py and are ignored when ``run_spec`` is given.
RUN_PARAMETERS = {
    'run_spec': ('', '', 'the whole run: RunSpec JSON, or a spec file / bag path ("" = the '
                         'parameters below)'),
    'test': ('fcr-d-up-ramp', '', 'test name, e.g. fcr-n-sine:40 or replay:PATH'),
    'load': (0.6, 'pu', 'load setpoint Y0 as GV opening'),
    'droop': (0.04, 'pu', "the tested product's droop (0.04 = 4 %)"),
    'fcr_n_droop': (0.0, 'pu', 'FCR-N droop beside FCR-D (0 = off)'),
    'endurance': (False, '', 'endurance variant of the sequence'),
    'edition': (DEFAULT_EDITION, '', 'requirements edition'),
    'unit_file': ('', '', 'unit YAML ("" = the shipped study unit)'),
    'unit_overrides': (['none'], '', 'KEY=VALUE overrides of unit keys ("none" = no override)'),
    'mode': ('stepped', '', 'stepped (lockstep, sim time) or realtime'),
}
MODES = ('stepped', 'realtime')


def declare(node, name, default, unit='', text=''):
    """Declare a typed parameter whose descriptor carries its unit; return its value."""
    descriptor = ParameterDescriptor(name=name, type=_TYPES[type(default)],
                                     description=f'{text} [{unit}]' if unit else text)
    return node.declare_parameter(name, default, descriptor).value


def declare_run(node):
    """Declare the run parameters on ``node``; returns them as a dict."""
    return {name: declare(node, name, *spec) for name, spec in RUN_PARAMETERS.items()}


def run_spec(params):
    """
    The :class:`~kaplan_fcr_ros.sim.spec.RunSpec` of a node's run parameters: ``run_spec``
    whole when given, else built from the flat parameters (``make_request``, as
    ``kaplan-fcr run`` builds it). Its ``mode`` is the run's mode (stepped or realtime).
    """
    return _spec_of(params)[0]


def load_run(params, signal=True):
    """
    A node's run, resolved once at its start: ``(spec, request)``.

    ``spec`` is :func:`run_spec`'s (``run_spec`` parsed once). ``request`` is the
    :class:`~kaplan_fcr_ros.sim.runner.RunRequest` the node runs: built once from that spec,
    or, for flat parameters, the one ``make_request`` built (not rebuilt from its own spec).
    ``signal=False``: a request built from a spec has no signal (the governor and the plant
    are given the frequency tick by tick).
    """
    spec, request = _spec_of(params)
    return spec, request if request is not None else spec.to_request(signal=signal)


def _spec_of(params):
    """``(spec, request)``: the request ``make_request`` built for flat parameters, None for a
    ``run_spec`` given whole."""
    from ..sim.spec import RunSpec, load_spec
    if str(params.get('run_spec') or '').strip():
        spec = load_spec(params['run_spec'])
        if spec.mode not in MODES:  # a spec of an in-process run: run it as the node says
            spec = spec.with_(mode=params.get('mode') or 'stepped')
        return spec, None
    from ..sim.runner import make_request
    unit = UnitConfig.load(params['unit_file'] or None)
    overrides = [o for o in params['unit_overrides'] if o and o != 'none']
    if overrides:
        unit = unit.with_overrides(parse_set(overrides))
    request = make_request(params['test'], params['load'], params['droop'],
                           params['fcr_n_droop'] or None, unit, params['edition'],
                           params['endurance'])
    return RunSpec.from_request(request, mode=params['mode']), request


def operating_point(request, mode='stepped', run_id=''):
    """
    What a governor needs to configure itself for a run (``run/operating_point``, JSON):
    the test, the initial GV opening, each product's droop and whether it is on, mode
    shifting, the edition. Droops are in pu (0.04 = 4 %); ``null`` = the product is off.
    """
    from ..model.unit import F_NOMINAL, UnitModel
    from ..sim.spec import tested_droop
    op, test, unit = request.op, request.test, request.unit
    model = UnitModel(unit)
    lfsm = model.lfsm_droop(op) if op.lfsm else None
    fcr_d = op.fcr_d_droop or None
    return {
        'schema': 1,
        'run_id': run_id,
        'test': test.name, 'kind': test.kind, 'product': test.product,
        'direction': test.direction, 'period_s': test.period_s or None,
        'edition': str(request.edition), 'endurance': bool(request.endurance), 'mode': mode,
        'load_gv': float(op.load_gv), 'initial_gv': float(op.load_gv),
        'droop': tested_droop(test, op),
        'droops': {'fcr-n': op.fcr_n_droop or None, 'fcr-d-up': fcr_d, 'fcr-d-down': fcr_d,
                   'lfsm-o': lfsm, 'lfsm-u': lfsm},
        'fcr_n': op.fcr_n_droop > 0, 'fcr_d': op.fcr_d_droop > 0, 'lfsm': bool(op.lfsm),
        'mode_shifting': bool(op.mode_shift and op.fcr_d_droop > 0),
        'mode_shift': {'threshold_hz': unit.get('governor.mode_shift.threshold_hz'),
                       'max_on_s': unit.get('governor.mode_shift.max_on_s'),
                       'block_s': unit.get('governor.mode_shift.block_s')},
        'f_nominal_hz': float(F_NOMINAL), 'dt_s': 0.01,
        'unit': unit.get('unit.name'), 'rated_power_mw': float(model.rated_power_mw),
        'capacity_mw': float(request.capacity_mw(model)),
    }


class MatchedGate:
    """
    A node's half of the built-in graph's start rule. A per-tick (volatile) sample reaches
    only the readers its writer has matched when it is written, and each process matches
    each other on its own schedule, so the injector cannot see from its side whether the
    governor's setpoint writer has matched the plant yet. This gate can: it checks every
    ``period_s`` whether each of ``writers`` (``[(publisher, Topic)]``) has matched every
    reader the graph has for its topic (``topics.volatile_readers``), and only then
    subscribes the node to the run's latched ``run/operating_point``. The injector starts
    when each such node has acknowledged the operating point (ros/injector.StartGate),
    so no waiting "for discovery to settle" is needed where the graph is ours.
    """

    def __init__(self, node, writers, governor='builtin', period_s=0.01):
        from std_msgs.msg import String
        self._string = String
        self.node = node
        self.needs = [(pub, len(volatile_readers(topic, governor))) for pub, topic in writers]
        self.ready = False
        self.timer = node.create_timer(period_s, self.check)

    def unmatched(self):
        """``[(topic name, matched, expected)]`` of the writers still short of readers."""
        return [(pub.topic_name, pub.get_subscription_count(), n) for pub, n in self.needs
                if pub.get_subscription_count() < n]

    def check(self):
        if self.ready or self.unmatched():
            return
        self.ready = True
        self.node.destroy_timer(self.timer)
        self.node.create_subscription(self._string, OPERATING_POINT.name, lambda _msg: None,
                                      qos(OPERATING_POINT))


def status(state, **extra):
    return json.dumps(dict(state=state, **extra))


class Stop:
    """SIGINT/SIGTERM set a flag the spin loop checks (a blocked spin ignores signals)."""

    def __init__(self):
        self.requested = False
        self.signal = None
        self.futures = []  # completed on a signal, so a busy executor returns at once

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, _frame):
        self.requested = True
        self.signal = signum
        for future in self.futures:
            if not future.done():
                future.set_result('stopped')


#: Environment variable carrying the launcher's pid to the node processes it starts.
PARENT_ENV = 'KFR_LAUNCHER_PID'


class ParentWatch:
    """
    A node process started by the launcher ends with it, also when the launcher is killed
    with SIGKILL: the kernel sends SIGTERM at its death (``prctl(PR_SET_PDEATHSIG)``), and, as
    a fallback (another OS, a launcher thread that exited), ``gone()`` notices the new parent.
    Without ``KFR_LAUNCHER_PID`` (a node started by hand or by ``ros2 launch``) it does nothing.
    """

    def __init__(self, environ=None):
        value = (os.environ if environ is None else environ).get(PARENT_ENV, '')
        self.parent = int(value) if value.isdigit() else None
        if self.parent is None:
            return
        die_with_parent(signal.SIGTERM)  # not Linux: the parent watch below still ends it

    def gone(self):
        return self.parent is not None and os.getppid() != self.parent


def localhost_only():
    """Limit discovery to this machine unless the user chose otherwise."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


class PacedTicker:
    """
    Wall-clock ticks every ``period_s`` on a fixed schedule from the first one, without drift.

    A 1 ms timer checks which ticks are due and runs ``callback(k, lateness_s)`` for each
    (an executor timer re-armed after each callback drifts by its own latency).
    """

    def __init__(self, node, period_s, callback, poll_s=0.001):
        self.period_s = period_s
        self.callback = callback
        self.k = 0
        self.first = None
        self.timer = node.create_timer(poll_s, self._poll)

    def _poll(self):
        now = time.monotonic()
        if self.first is None:
            self.first = now
        while now >= self.due(self.k):
            k = self.k
            self.k += 1
            # Lateness when the tick runs, not when the poll began: a poll that catches up
            # several ticks (after a stall, a SIGSTOP) must not report them on time.
            if self.callback(k, time.monotonic() - self.due(k)) is False:
                self.cancel()
                return

    def due(self, k):
        """When tick ``k`` is due (``time.monotonic()`` seconds)."""
        return self.first + k * self.period_s

    def cancel(self):
        self.timer.cancel()


def finished_future(node):
    """Give ``node`` a ``finished`` future (set by ``mark_done``) and a ``done`` flag."""
    from rclpy.task import Future
    node.finished = Future()
    node.done = False


def mark_done(node):
    node.done = True
    if not node.finished.done():
        node.finished.set_result(True)


def spin_until(executor, context, future, stop, parent=None):
    """
    Spin until ``future`` completes, the context ends or a signal asks to stop (or, with a
    :class:`ParentWatch`, the launcher is gone: then ``stop.requested`` is set). Spins in C++
    for up to 0.2 s at a time (cheap per callback; signals are seen within 0.2 s).
    """
    stop.futures.append(future)
    while context.ok() and not stop.requested and not future.done():
        executor.spin_until_future_complete(future, timeout_sec=0.2)
        if parent is not None and parent.gone():
            stop.requested = True


def make_executor(context):
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


#: How long a node process that ends waits for its last messages to be acknowledged.
FLUSH_S = 2.0


def flush_publishers(node, timeout_s=FLUSH_S):
    """
    Wait, at most ``timeout_s`` in all, until every reliable publisher of ``node`` has its
    messages acknowledged by the readers matched now. A node process that ends right after
    its last message would otherwise take it with it: seen under load, the injector's final
    ``run/status`` ("done") never reached the recorder, which then held the bag open for
    good (500 of 500 ticks recorded, the last status "running"). Best-effort publishers
    return at once.
    """
    from rclpy.duration import Duration
    deadline = time.monotonic() + timeout_s
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        try:
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                return False
        except Exception:  # noqa: BLE001 (a publisher already gone: nothing left to wait for)
            continue
    return True


#: Set by the launcher for the node processes it starts while it is still claiming the
#: namespace: such a process loads what it needs, then waits for ``go`` on its stdin before
#: it joins the graph (an end of file instead: the run was refused, it exits with 3).
GO_ENV = 'KFR_WAIT_FOR_GO'
GO = 'go'


def wait_for_go(stop, parent, stream=None, poll_s=0.2):
    """Block until the launcher writes ``go`` (True), or closes the pipe, is gone or a signal
    arrives (False)."""
    import select
    stream = sys.stdin if stream is None else stream
    while not stop.requested and not parent.gone():
        readable, _, _ = select.select([stream], [], [], poll_s)
        if readable:
            return stream.readline().strip() == GO
    return False


def spin_node(node_factory, args=None, prepare=None):
    """
    Standalone node process: init a context, build the node, spin with timeouts until the
    node says it is done or a signal arrives; exit code 0, or 1 when the node failed.
    Started by the launcher before its claim (``GO_ENV``): ``prepare()`` runs first (what
    needs no run: the compiled ticks), then the process waits for ``go``.
    """
    parent = ParentWatch()
    stop = Stop().install()
    if parent.gone():
        return 3  # the launcher died before this node started
    if os.environ.get(GO_ENV):
        if prepare is not None:
            prepare()
        if not wait_for_go(stop, parent):
            return 3  # the run was refused or interrupted before it started
    localhost_only()
    context = rclpy.Context()
    rclpy.init(args=args, context=context,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    code = 0
    node = None
    try:
        node = node_factory(context)
        if not hasattr(node, 'finished'):
            finished_future(node)  # a node that runs until it is stopped
        executor = make_executor(context)
        executor.add_node(node)
        spin_until(executor, context, node.finished, stop, parent)
        if stop.requested and hasattr(node, 'on_stop'):
            node.on_stop()
        code = 1 if getattr(node, 'failed', False) else 0
        if not parent.gone():
            flush_publishers(node)
    except ValueError as exc:
        print(f'{getattr(node, "name", "node")}: error: {exc}', flush=True)
        code = 2
    finally:
        if node is not None:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
    return code


def node_main(node_factory, args=None, prepare=None):
    """
    A node process's entry point: :func:`spin_node`, then the process ends at once with its
    code. By then the node has closed what it writes and the context is shut down; the
    interpreter's own teardown (0.5-0.8 s with numba and rclpy loaded, measured) would only
    keep the launcher waiting for the process.
    """
    code = spin_node(node_factory, args, prepare)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def touch(path):
    """Mark ``path`` as alive now (a heartbeat the launcher's supervisor reads); '' = none."""
    if not path:
        return
    try:
        if os.path.exists(path):
            os.utime(path)
        else:
            open(path, 'w').close()
    except OSError:
        pass


def endpoints(infos, kind=None):
    """Graph endpoint infos (``get_publishers_info_by_topic``...) as plain dicts: node, its
    namespace and the QoS policies (lower-case names, as rosbag2 writes them)."""
    out = []
    for info in infos:
        q = info.qos_profile

        def name(policy):
            return getattr(policy, 'name', str(policy)).lower()
        entry = {'node': info.node_name, 'namespace': info.node_namespace,
                 'reliability': name(q.reliability), 'durability': name(q.durability),
                 'history': name(q.history), 'depth': int(q.depth)}
        if kind:
            entry['endpoint'] = kind
        out.append(entry)
    return out
