#!/usr/bin/env python3
"""
A vendor's governor node written from docs/governor.md alone (plain rclpy, no kaplan_fcr_ros):
a proportional droop per product with a first-order lag, configured for each run from
``run/operating_point`` (``initial_gv``; ``droops`` per product, null = off), one setpoint
per frequency message. FCR-N acts on 50 Hz +- 0.1 Hz; FCR-D up below 49.9 Hz, FCR-D down
above 50.1 Hz, each on the deviation beyond its threshold up to 0.4 Hz. It stays up for a
whole programme: each run's operating point re-initialises it.

    python3 test/governors/product_governor.py --ros-args -r __ns:=/unit1
"""

import json
import math
import signal

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String


class ProductGovernor(Node):
    def __init__(self):
        super().__init__('product_governor')
        self.lag_s = self.declare_parameter('lag_s', 1.0).value
        self.load, self.droops, self.state, self.runs = 0.6, {'fcr-n': 0.04}, None, 0
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 1000)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'run/operating_point', self.on_operating_point,
                                 latched)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)

    def on_operating_point(self, msg):
        op = json.loads(msg.data)
        self.load = float(op['initial_gv'])
        self.droops = {k: v for k, v in (op.get('droops') or {}).items() if v}
        self.state = None
        self.runs += 1

    def target(self, f):
        dy = 0.0
        if 'fcr-n' in self.droops:
            dy += max(-0.1, min(0.1, 50.0 - f)) / 50.0 / self.droops['fcr-n']
        if 'fcr-d-up' in self.droops:
            dy += max(0.0, min(0.4, 49.9 - f)) / 50.0 / self.droops['fcr-d-up']
        if 'fcr-d-down' in self.droops:
            dy -= max(0.0, min(0.4, f - 50.1)) / 50.0 / self.droops['fcr-d-down']
        return dy

    def on_frequency(self, msg):
        target = self.target(msg.data)
        if self.state is None:
            self.state = target  # steady state at the run's first frequency
        self.state += (1.0 - math.exp(-0.01 / self.lag_s)) * (target - self.state)
        self.pub.publish(Float64(data=max(0.0, min(1.0, self.load + self.state))))


def main():
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = ProductGovernor()
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    executor.add_node(node)
    while rclpy.ok() and not stop:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
