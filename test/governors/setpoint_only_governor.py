#!/usr/bin/env python3
"""
A governor that keeps to the minimum of the plug-in contract (plain rclpy, does not import
kaplan_fcr_ros): it subscribes ``fcr/frequency`` and answers every message with one
``governor/gv_setpoint``. It publishes neither performance-mode topic.

Control law: a PI with permanent droop in the usual Kaplan FCR form (the study's governor,
guide-vane basis), on the FCR-N band (deviation clipped to +-0.1 Hz)::

    e = clip(50 - f, -0.1, 0.1) / 50 / droop        (the static response, pu GV)
    Y = Y0 + (gain * e + I) / (1 + gain),  I -> e with time constant (1 + gain) * T_feedback

``gain`` 0 makes it a pure first-order integrating governor (no proportional part): correct
but slow with ``feedback_time_s`` 31 s.

Operating point: from the latched ``run/operating_point`` (std_msgs/String holding JSON,
transient-local) when the graph offers it: ``initial_gv`` is Y0, ``droop`` the tested
product's droop; it then starts again in steady state. Without it (or with
``-p operating_point_topic:=false``), the parameters ``load`` (Y0, pu GV opening) and
``droop`` (pu).

    python3 test/governors/setpoint_only_governor.py --ros-args -p load:=0.75 -r __ns:=/g1
"""

import json
import math
import signal

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String


class SetpointOnlyGovernor(Node):
    def __init__(self):
        super().__init__('setpoint_only_governor')
        self.load = self.declare_parameter('load', 0.6).value            # Y0, pu GV opening
        self.droop = self.declare_parameter('droop', 0.04).value         # pu
        self.gain = self.declare_parameter('gain', 0.25).value           # K
        self.t_feedback = self.declare_parameter('feedback_time_s', 31.0).value  # s
        self.sign = self.declare_parameter('sign', 1.0).value            # -1: inverted (a bug)
        self.dt = 0.01                                                    # s, one tick
        self.integral = None
        self.operating_point = None
        # Keep-last 1000: the recorder may fetch a few seconds behind the lockstep.
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 1000)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)
        if not self.declare_parameter('operating_point_topic', True).value:
            return  # parameters only (and no reset at the start of a run)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'run/operating_point', self.on_operating_point,
                                 latched)

    def on_operating_point(self, msg):
        data = json.loads(msg.data)
        self.operating_point = data
        self.load = float(data.get('initial_gv', data.get('load_gv', self.load)))
        self.droop = float(data.get('droop') or self.droop)
        self.integral = None  # a new run: start again in steady state
        self.get_logger().info(f'operating point from run/operating_point: load {self.load:g} '
                               f'pu, droop {self.droop:g} pu')

    def on_frequency(self, msg):
        e = self.sign * max(-0.1, min(0.1, 50.0 - msg.data)) / 50.0 / self.droop
        if self.integral is None:
            self.integral = e  # start in steady state at the first sample
        y = self.load + (self.gain * e + self.integral) / (1.0 + self.gain)
        decay = math.exp(-self.dt / ((1.0 + self.gain) * self.t_feedback))
        self.integral = self.integral * decay + (1.0 - decay) * e
        self.pub.publish(Float64(data=max(0.0, min(1.0, y))))


def main():
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = SetpointOnlyGovernor()
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    executor.add_node(node)
    while rclpy.ok() and not stop:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
