#!/usr/bin/env python3
"""
A vendor's governor node written from docs/governor.md alone (plain rclpy, no kaplan_fcr_ros):
a proportional droop per product with a first-order lag, configured for each run from
``run/operating_point`` (``initial_gv``; ``droops`` per product, null = off), one setpoint
per frequency message. FCR-N acts on 50 Hz +- 0.1 Hz; FCR-D up below 49.9 Hz, FCR-D down
above 50.1 Hz, each on the deviation beyond its threshold up to 0.4 Hz. It stays up for a
whole programme: each run's operating point re-initialises it.

Optional (parameters): ``echo`` publishes the tick echo (``governor/tick``: the k-th
frequency message since the last operating point is tick k); ``modes`` the performance-mode
topics (on while FCR-D of that direction is on, mode shifting allowed, and the deviation
beyond the threshold is more than 0.1 Hz). Faults, for check-governor's tests:
``dead_band_hz`` (an FCR-N dead band), ``fcr_d_threshold_hz`` (FCR-D acting beyond this
distance from 50 Hz instead of 0.1 Hz), ``echo_offset`` (the echo off by that many ticks),
``modes_always`` (performance mode up on all the time), ``own_load`` (its ``load`` parameter
kept, the operating point's ``initial_gv`` ignored), ``ramp_in_s`` (after each operating point
it starts 0.05 pu below it and ramps in over that many seconds of ticks).

    python3 test/governors/product_governor.py --ros-args -r __ns:=/unit1
"""

import json
import math
import signal

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, String


class ProductGovernor(Node):
    def __init__(self):
        super().__init__('product_governor')
        self.lag_s = self.declare_parameter('lag_s', 1.0).value
        self.load = self.declare_parameter('load', 0.6).value
        self.droops, self.state, self.runs, self.tick = {'fcr-n': 0.04}, None, 0, 0
        self.mode_shifting = False
        self.dead_band = self.declare_parameter('dead_band_hz', 0.0).value
        self.d_threshold = self.declare_parameter('fcr_d_threshold_hz', 0.1).value
        self.echo_offset = self.declare_parameter('echo_offset', 0).value
        self.modes_always = self.declare_parameter('modes_always', False).value
        self.own_load = self.declare_parameter('own_load', False).value
        self.ramp_in_s = self.declare_parameter('ramp_in_s', 0.0).value
        self.pub = self.create_publisher(Float64, 'governor/gv_setpoint', 1000)
        self.echo_pub = self.create_publisher(Clock, 'governor/tick', 1000) \
            if self.declare_parameter('echo', False).value else None
        self.mode_pubs = (self.create_publisher(Bool, 'governor/performance_mode_up', 1000),
                          self.create_publisher(Bool, 'governor/performance_mode_down', 1000)) \
            if self.declare_parameter('modes', False).value else None
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, 'run/operating_point', self.on_operating_point,
                                 latched)
        self.create_subscription(Float64, 'fcr/frequency', self.on_frequency, 1000)

    def on_operating_point(self, msg):
        op = json.loads(msg.data)
        if not self.own_load:
            self.load = float(op['initial_gv'])
        self.droops = {k: v for k, v in (op.get('droops') or {}).items() if v}
        self.mode_shifting = bool(op.get('mode_shifting'))
        self.state = None
        self.runs += 1
        self.tick = 0  # a new run: its ticks count from 0

    def target(self, f):
        dy = 0.0
        if 'fcr-n' in self.droops:
            e = 50.0 - f
            e = math.copysign(max(0.0, abs(e) - self.dead_band), e)
            dy += max(-0.1, min(0.1, e)) / 50.0 / self.droops['fcr-n']
        up, down = 50.0 - self.d_threshold, 50.0 + self.d_threshold
        if 'fcr-d-up' in self.droops:
            dy += max(0.0, min(0.4, up - f)) / 50.0 / self.droops['fcr-d-up']
        if 'fcr-d-down' in self.droops:
            dy -= max(0.0, min(0.4, f - down)) / 50.0 / self.droops['fcr-d-down']
        return dy

    def modes(self, f):
        on = self.mode_shifting
        up = on and 'fcr-d-up' in self.droops and f < 50.0 - self.d_threshold - 0.1
        down = on and 'fcr-d-down' in self.droops and f > 50.0 + self.d_threshold + 0.1
        return up or self.modes_always, down

    def on_frequency(self, msg):
        target = self.target(msg.data)
        if self.state is None:
            self.state = target  # steady state at the run's first frequency
        self.state += (1.0 - math.exp(-0.01 / self.lag_s)) * (target - self.state)
        if self.echo_pub is not None:
            echo = Clock()
            echo.clock.sec, echo.clock.nanosec = divmod((self.tick + self.echo_offset) *
                                                        10_000_000, 1_000_000_000)
            self.echo_pub.publish(echo)
        ramp = 0.0
        if self.ramp_in_s > 0:
            ramp = -0.05 * max(0.0, 1.0 - self.tick * 0.01 / self.ramp_in_s)
        self.tick += 1
        self.pub.publish(Float64(data=max(0.0, min(1.0, self.load + self.state + ramp))))
        if self.mode_pubs is not None:
            for pub, on in zip(self.mode_pubs, self.modes(msg.data)):
                pub.publish(Bool(data=bool(on)))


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
