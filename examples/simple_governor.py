#!/usr/bin/env python3
"""
A minimal third-party FCR governor for kaplan_fcr_ros, written against plain rclpy.

It does not import kaplan_fcr_ros: this is the whole plug-in contract. Subscribe
``fcr/frequency`` (std_msgs/Float64, Hz), answer every message with exactly one
``governor/gv_setpoint`` (std_msgs/Float64, guide-vane opening in pu, 0..1). rclpy's default
QoS (reliable, depth 10) is fine. Optional feedback: ``plant/power`` (MW), ``plant/gv_position``.

This one is a proportional FCR-N droop with a first-order lag:
``Y* = Y0 + lag(clip(50 - f, -0.1, 0.1) / 50 / droop)``.

    python3 examples/simple_governor.py --ros-args -p load:=0.75 -p droop:=0.04 -r __ns:=/unit1
"""

import math
import signal

import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64


class SimpleGovernor(Node):
    def __init__(self):
        super().__init__('simple_governor')
        self.load = self.declare_parameter('load', 0.6).value          # pu GV opening
        self.droop = self.declare_parameter('droop', 0.04).value       # pu (0.04 = 4 %)
        self.lag_s = self.declare_parameter('lag_s', 2.0).value        # s
        self.dt = 0.01                                                  # s, one tick
        self.state = None
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 10)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 10)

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
