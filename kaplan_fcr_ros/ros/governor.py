"""
fcr_governor: the built-in FCR governor, one setpoint per frequency message.

Subscribes ``fcr/frequency`` (Hz) and ``plant/power`` (MW); publishes ``governor/gv_setpoint``
(pu) and the two performance-mode flags. Each answer is one tick of the lockstep stepper's
governor side (sim/stepper.GovernorSide), the code ``simulate()`` runs, so the graph computes
the in-process numbers. In stepped mode a governor that uses power feedback answers tick k only
once the plant's sample of tick k - 1 has arrived, so the result does not depend on message
interleaving.
"""

from collections import deque

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64

from ..sim.warm import ticks
from ..topics import FREQUENCY, GOVERNOR_TICK, GV_SETPOINT, PERF_DOWN, PERF_UP, POWER
from .common import MatchedGate, declare_run, load_run, node_main, qos, tick_clock


class FcrGovernorNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('fcr_governor', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..sim.stepper import GovernorSide
        self.params = declare_run(self)
        self.spec, request = load_run(self.params, signal=False)  # the run, resolved once
        self.side = GovernorSide.from_requests([request]).warm()
        self.uses_power = self.side.uses_power
        self.stepped = self.spec.mode != 'realtime'
        self.setpoint_pub = self.create_publisher(Float64, GV_SETPOINT.name, qos(GV_SETPOINT))
        self.up_pub = self.create_publisher(Bool, PERF_UP.name, qos(PERF_UP))
        self.down_pub = self.create_publisher(Bool, PERF_DOWN.name, qos(PERF_DOWN))
        # The optional tick echo (docs/governor.md): the k-th frequency message is tick k.
        self.echo_pub = self.create_publisher(Clock, GOVERNOR_TICK.name, qos(GOVERNOR_TICK)) \
            if not self.stepped else None
        self.create_subscription(Float64, FREQUENCY.name, self._on_frequency, qos(FREQUENCY))
        self.create_subscription(Float64, POWER.name, self._on_power, qos(POWER))
        # Its settings come with the run's parameters; the operating point is read only so
        # that its acknowledgement tells the injector this node has matched the frequency
        # writer from its side, and its own writers every reader (ros/common.MatchedGate).
        writers = [(self.setpoint_pub, GV_SETPOINT), (self.up_pub, PERF_UP),
                   (self.down_pub, PERF_DOWN)]
        if self.echo_pub is not None:
            writers.append((self.echo_pub, GOVERNOR_TICK))
        self.gate = MatchedGate(self, writers)
        self.pending = deque()
        self.ticks = 0
        self.powers = 0
        self.power_mw = None  # the plant's latest sample (MW), as the plant published it

    def _on_power(self, msg):
        self.powers += 1
        self.power_mw = np.array([msg.data])
        self._drain()

    def _on_frequency(self, msg):
        self.pending.append(msg.data)
        self._drain()

    def _drain(self):
        while self.pending:
            if self.stepped and self.uses_power and self.ticks > 0 and \
                    self.powers < self.ticks:
                return  # wait for the plant sample of the previous tick
            f = np.array([self.pending.popleft()])
            u, performance = self.side.tick(f, self.power_mw)
            if self.echo_pub is not None:
                self.echo_pub.publish(tick_clock(self.ticks))
            self.ticks += 1
            # The setpoint first: the plant's answer to it is what the next tick waits for.
            self.setpoint_pub.publish(Float64(data=float(u[0])))
            self.up_pub.publish(Bool(data=bool(performance[0, 0])))
            self.down_pub.publish(Bool(data=bool(performance[0, 1])))


def main(args=None):
    node_main(lambda ctx: FcrGovernorNode(ctx), args, prepare=lambda: ticks(('governor',)))


if __name__ == '__main__':
    main()
