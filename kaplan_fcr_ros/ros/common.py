"""Shared pieces of the nodes: QoS, run parameters, signal handling and the spin loop."""

import json
import os
import signal
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..signals.editions import DEFAULT_EDITION
from ..topics import SIGNAL_QOS_DEPTH
from ..unit_config import UnitConfig, parse_set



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
RUN_PARAMETERS = {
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


def declare(node, name, default, unit='', text=''):
    """Declare a typed parameter whose descriptor carries its unit; return its value."""
    descriptor = ParameterDescriptor(name=name, type=_TYPES[type(default)],
                                     description=f'{text} [{unit}]' if unit else text)
    return node.declare_parameter(name, default, descriptor).value


def declare_run(node):
    """Declare the run parameters on ``node``; returns them as a dict."""
    return {name: declare(node, name, *spec) for name, spec in RUN_PARAMETERS.items()}


def run_request(params):
    """The :class:`~kaplan_fcr_ros.sim.runner.RunRequest` the run parameters describe."""
    from ..sim.runner import make_request
    unit = UnitConfig.load(params['unit_file'] or None)
    overrides = [o for o in params['unit_overrides'] if o and o != 'none']
    if overrides:
        unit = unit.with_overrides(parse_set(overrides))
    return make_request(params['test'], params['load'], params['droop'],
                        params['fcr_n_droop'] or None, unit, params['edition'],
                        params['endurance'])


def run_parameters(request, mode='stepped', unit_file='', overrides=()):
    """The run parameters (as a dict) for a request (the launcher's side of ``run_request``)."""
    return {'test': request.test.name, 'load': float(request.op.load_gv),
            'droop': float(request.op.fcr_n_droop if request.test.product == 'fcr-n'
                           and request.test.kind != 'ramp' else request.op.fcr_d_droop),
            'fcr_n_droop': float(request.op.fcr_n_droop if request.test.kind == 'ramp'
                                 else 0.0),
            'endurance': bool(request.endurance), 'edition': str(request.edition),
            'unit_file': str(unit_file or ''), 'unit_overrides': list(overrides) or ['none'],
            'mode': mode}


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
        while now >= self.first + self.k * self.period_s:
            k = self.k
            self.k += 1
            if self.callback(k, now - (self.first + k * self.period_s)) is False:
                self.cancel()
                return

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


def spin_until(executor, context, future, stop):
    """
    Spin until ``future`` completes, the context ends or a signal asks to stop. Spins in C++
    for up to 0.2 s at a time (cheap per callback; signals are seen within 0.2 s).
    """
    stop.futures.append(future)
    while context.ok() and not stop.requested and not future.done():
        executor.spin_until_future_complete(future, timeout_sec=0.2)


def make_executor(context):
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin_node(node_factory, args=None):
    """
    Standalone node process: init a context, build the node, spin with timeouts until the
    node says it is done or a signal arrives; exit code 0, or 1 when the node failed.
    """
    localhost_only()
    context = rclpy.Context()
    rclpy.init(args=args, context=context,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = Stop().install()
    code = 0
    node = None
    try:
        node = node_factory(context)
        if not hasattr(node, 'finished'):
            finished_future(node)  # a node that runs until it is stopped
        executor = make_executor(context)
        executor.add_node(node)
        spin_until(executor, context, node.finished, stop)
        if stop.requested and hasattr(node, 'on_stop'):
            node.on_stop()
        code = 1 if getattr(node, 'failed', False) else 0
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
