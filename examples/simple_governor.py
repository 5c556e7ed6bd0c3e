#!/usr/bin/env python3
"""
A minimal third-party FCR governor for kaplan_fcr_ros, written against plain rclpy.

It does not import kaplan_fcr_ros: this is the whole plug-in contract (docs/governor.md). Subscribe
``fcr/frequency`` (std_msgs/Float64, Hz), answer every message with exactly one
``governor/gv_setpoint`` (std_msgs/Float64, guide-vane opening in pu, 0..1). rclpy's default
QoS is reliable; keep the last 1000 setpoints (the recorder may run a few seconds behind the
lockstep, and a keep-last-10 writer would drop setpoints it has not fetched yet). Optional feedback: ``plant/power`` (MW), ``plant/gv_position``.

This one is a proportional FCR-N droop with a first-order lag:
``Y* = Y0 + lag(clip(50 - f, -0.1, 0.1) / 50 / droop)``.

It configures itself from ``run/operating_point`` (std_msgs/String holding JSON, latched:
transient-local durability) when the graph offers it: ``initial_gv`` is Y0 and ``droop`` the
tested product's droop; without that topic it uses its ``load`` and ``droop`` parameters.

    python3 examples/simple_governor.py --ros-args -p load:=0.75 -p droop:=0.04 -r __ns:=/unit1

then `kaplan-fcr launch TEST --governor external --namespace unit1`, which scores the run as
any launch does (default: edition 2025, T_FME 1 s). The governor itself needs neither.
"""

import json
import math
import signal

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String


class SimpleGovernor(Node):
    def __init__(self):
        super().__init__('simple_governor')
        self.load = self.declare_parameter('load', 0.6).value          # pu GV opening
        self.droop = self.declare_parameter('droop', 0.04).value       # pu (0.04 = 4 %)
        self.lag_s = self.declare_parameter('lag_s', 2.0).value        # s
        self.dt = 0.01                                                  # s, one tick
        self.state = None
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 1000)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'run/operating_point', self.on_operating_point,
                                 latched)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)

    def on_operating_point(self, msg):
        op = json.loads(msg.data)
        self.load = float(op.get('initial_gv', self.load))
        self.droop = float(op.get('droop') or self.droop)
        self.state = None  # a new run: start again in steady state
        self.get_logger().info(f'operating point from {op.get("test")}: load {self.load:g} pu, '
                               f'droop {self.droop:g} pu')

    def on_frequency(self, msg):
        target = max(-0.1, min(0.1, 50.0 - msg.data)) / 50.0 / self.droop
        if self.state is None:
            self.state = target  # start in steady state at the first sample
        self.state += (1.0 - math.exp(-self.dt / self.lag_s)) * (target - self.state)
        setpoint = max(0.0, min(1.0, self.load + self.state))
        self.pub.publish(Float64(data=setpoint))


def main():
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = SimpleGovernor()
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    executor.add_node(node)
    while rclpy.ok() and not stop:
        executor.spin_once(timeout_sec=0.1)  # spin with a timeout so signals get through
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
