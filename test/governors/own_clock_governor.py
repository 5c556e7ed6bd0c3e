#!/usr/bin/env python3
"""
A governor on its own clock, as a vendor writes one from the README (plain rclpy): the
example's proportional droop with a first-order lag, computed and published by a timer at
``rate_hz`` from the latest frequency received, whatever the bench's tick rate. It starts
publishing once a first frequency message arrived, or, with ``early``, at once (as a PLC does:
50 Hz assumed until a frequency arrives, so its load setpoint before the run).

Faults for the tests (parameters):

- ``stall_every`` / ``stall_s``: after every ``stall_every`` publishes, block ``stall_s``;
- ``best_effort``: publish the setpoint best-effort (incompatible with the bench);
- ``exit_after``: leave the graph (destroy the node, exit 0) after that many publishes;
- ``touch_file`` / ``touch_after``: create that file after that many publishes (a test then
  knows the run is under way, to kill the process then).

    python3 test/governors/own_clock_governor.py --ros-args -p rate_hz:=50.0 -r __ns:=/g1
"""

import json
import math
import signal
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String


class OwnClockGovernor(Node):
    def __init__(self):
        super().__init__('own_clock_governor')
        self.rate_hz = self.declare_parameter('rate_hz', 100.0).value
        self.load = self.declare_parameter('load', 0.6).value
        self.droop = self.declare_parameter('droop', 0.04).value
        self.lag_s = self.declare_parameter('lag_s', 2.0).value
        self.stall_every = self.declare_parameter('stall_every', 0).value
        self.stall_s = self.declare_parameter('stall_s', 0.0).value
        self.exit_after = self.declare_parameter('exit_after', 0).value
        self.early = self.declare_parameter('early', False).value
        self.touch_file = self.declare_parameter('touch_file', '').value
        self.touch_after = self.declare_parameter('touch_after', 0).value
        best_effort = self.declare_parameter('best_effort', False).value
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT
                         if best_effort else ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', qos)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'run/operating_point', self.on_operating_point,
                                 latched)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)
        self.frequency = None
        self.state = None
        self.published = 0
        self.done = False
        self.create_timer(1.0 / self.rate_hz, self.on_timer)

    def on_operating_point(self, msg):
        op = json.loads(msg.data)
        self.load = float(op.get('initial_gv', self.load))
        self.droop = float(op.get('droop') or self.droop)
        self.state = None

    def on_frequency(self, msg):
        self.frequency = msg.data

    def on_timer(self):
        if self.done or (self.frequency is None and not self.early):
            return
        frequency = 50.0 if self.frequency is None else self.frequency
        dt = 1.0 / self.rate_hz  # its own clock: the integration step is its timer's
        target = max(-0.1, min(0.1, 50.0 - frequency)) / 50.0 / self.droop
        if self.state is None:
            self.state = target
        self.state += (1.0 - math.exp(-dt / self.lag_s)) * (target - self.state)
        self.pub.publish(Float64(data=max(0.0, min(1.0, self.load + self.state))))
        self.published += 1
        if self.touch_file and self.published == self.touch_after:
            open(self.touch_file, 'w').close()
        if self.stall_every and self.published % self.stall_every == 0:
            time.sleep(self.stall_s)
        if self.exit_after and self.published >= self.exit_after:
            self.done = True


def main():
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = OwnClockGovernor()
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    executor.add_node(node)
    while rclpy.ok() and not stop and not node.done:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
