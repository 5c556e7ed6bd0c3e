"""
``kaplan-fcr check-governor``: a short conformance sequence against whatever governor is on
the graph (built-in or a user's node).

The checker plays injector and plant (the shipped study unit, so governors that use power
feedback see realistic values): it sends frequency in lockstep, one message at a time, and
reports what is wrong: no answer, more or fewer than one setpoint per frequency message, NaN,
setpoints outside [0, 1], a response of the wrong sign.
"""

import math
import time

import numpy as np
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64

from .. import DT
from ..topics import FREQUENCY, GV_POSITION, GV_SETPOINT, POWER, absolute
from .common import localhost_only, qos

#: (duration s, start Hz, end Hz) segments of the conformance sequence.
SEQUENCE = ((3.0, 50.0, 50.0), (4.0, 49.9, 49.9), (4.0, 50.1, 50.1), (2.0, 49.9, 49.5),
            (2.0, 49.5, 49.5), (2.0, 50.0, 50.0))


def conformance_sequence():
    parts = [np.linspace(a, b, int(round(d / DT))) for d, a, b in SEQUENCE]
    return np.concatenate(parts)


class GovernorCheck(Node):
    def __init__(self, context, namespace=''):
        super().__init__('governor_check', namespace=namespace, context=context)
        from ..sim.runner import build_lanes, make_request
        _gov, self.plant, (model,) = build_lanes([make_request('fcr-n-sine:10', 0.6, 0.04)])
        self.rated = model.rated_power_mw
        self.freq_pub = self.create_publisher(Float64, FREQUENCY.name, qos(FREQUENCY))
        self.power_pub = self.create_publisher(Float64, POWER.name, qos(POWER))
        self.gv_pub = self.create_publisher(Float64, GV_POSITION.name, qos(GV_POSITION))
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint, 10)
        self.answers = []

    def _on_setpoint(self, msg):
        self.answers.append(msg.data)


def check_governor(namespace='', domain_id=None, timeout_s=10.0, answer_timeout_s=1.0):
    """Run the conformance sequence; returns ``(problems, stats)``."""
    localhost_only()
    from .common import make_executor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = GovernorCheck(context, namespace)
    executor = make_executor(context)
    executor.add_node(node)
    ns = node.get_namespace()
    problems = []
    f = conformance_sequence()
    setpoints = []
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (
                node.count_subscribers(FREQUENCY.name) >= 1
                and node.count_publishers(GV_SETPOINT.name) >= 1):
            executor.spin_once(timeout_sec=0.1)
        if node.count_subscribers(FREQUENCY.name) < 1:
            problems.append(f'no node subscribes {absolute(FREQUENCY.name, ns)} '
                            f'(waited {timeout_s:g} s)')
        if node.count_publishers(GV_SETPOINT.name) < 1:
            problems.append(f'no node publishes {absolute(GV_SETPOINT.name, ns)} '
                            f'(waited {timeout_s:g} s)')
        if problems:
            return problems, {}
        for _ in range(5):
            executor.spin_once(timeout_sec=0.1)  # let both sides match
        started = time.monotonic()
        for k, fk in enumerate(f):
            node.freq_pub.publish(Float64(data=float(fk)))
            wait_until = time.monotonic() + (answer_timeout_s * (3 if k == 0 else 1))
            while len(node.answers) <= k and time.monotonic() < wait_until:
                executor.spin_once(timeout_sec=0.01)
            if len(node.answers) <= k:
                problems.append(f'no answer on {absolute(GV_SETPOINT.name, ns)} to frequency '
                                f'message {k} within {answer_timeout_s:g} s')
                break
            u = node.answers[k]
            setpoints.append(u)
            if k == 0:
                node.plant.reset(np.array([u if math.isfinite(u) else 0.5]))
            out = node.plant.outputs()
            node.gv_pub.publish(Float64(data=float(out['gv_position'][0])))
            node.power_pub.publish(Float64(data=float(out['power_mw'][0])))
            if math.isfinite(u):
                node.plant.step(np.array([min(max(u, 0.0), 1.0)]))
        elapsed = time.monotonic() - started
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)  # late extra answers
        sent = len(setpoints) if problems else len(f)
        stats = {'frequency_messages': sent, 'setpoints': len(node.answers),
                 'answers_per_second': len(setpoints) / elapsed if elapsed > 0 else None}
        if len(node.answers) > sent:
            problems.append(f'wrong rate: {len(node.answers)} setpoints for {sent} frequency '
                            'messages (expected exactly one per message)')
        values = np.asarray(setpoints, dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            problems.append(f'{int(bad.sum())} setpoints are NaN or inf (first at message '
                            f'{int(np.argmax(bad))})')
        outside = np.isfinite(values) & ((values < 0) | (values > 1))
        if outside.any():
            problems.append(f'{int(outside.sum())} setpoints outside [0, 1] pu (e.g. '
                            f'{values[outside][0]:g} at message {int(np.argmax(outside))})')
        if len(values) == len(f) and not bad.any():
            t = np.arange(len(f)) * DT
            level = lambda a, b: values[(t >= a) & (t < b)].mean()  # noqa: E731
            at_50, at_499, at_501 = level(2.0, 3.0), level(6.0, 7.0), level(10.0, 11.0)
            stats.update(setpoint_at_50_hz=at_50, setpoint_at_49_9_hz=at_499,
                         setpoint_at_50_1_hz=at_501)
            if not at_499 > at_50 > at_501:
                problems.append('wrong sign: the setpoint must rise when frequency falls '
                                f'(50.0 Hz: {at_50:.4f}, 49.9 Hz: {at_499:.4f}, 50.1 Hz: '
                                f'{at_501:.4f} pu)')
        return problems, stats
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
