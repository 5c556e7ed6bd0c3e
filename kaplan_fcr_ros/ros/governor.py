"""
fcr_governor: the built-in FCR governor, one setpoint per frequency message.

Subscribes ``fcr/frequency`` (Hz), ``plant/power`` (MW) and ``plant/gv_position`` (pu);
publishes ``governor/gv_setpoint`` (pu) and the two performance-mode flags. In stepped mode a
governor that uses power feedback answers tick k only once the plant's sample of tick k - 1
has arrived, so the result does not depend on message interleaving.
"""

from collections import deque

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Bool, Float64

from ..topics import FREQUENCY, GV_POSITION, GV_SETPOINT, PERF_DOWN, PERF_UP, POWER
from .common import declare_run, qos, run_request, spin_node


class FcrGovernorNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('fcr_governor', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..sim.runner import build_lanes
        self.params = declare_run(self)
        request = run_request(self.params)
        self.governor, _plant, (model,) = build_lanes([request])
        self.rated_mw = model.rated_power_mw
        self.uses_power = bool(self.governor.feedback[0] == 1)
        self.stepped = self.params['mode'] != 'realtime'
        self.setpoint_pub = self.create_publisher(Float64, GV_SETPOINT.name, qos(GV_SETPOINT))
        self.up_pub = self.create_publisher(Bool, PERF_UP.name, qos(PERF_UP))
        self.down_pub = self.create_publisher(Bool, PERF_DOWN.name, qos(PERF_DOWN))
        self.create_subscription(Float64, FREQUENCY.name, self._on_frequency, qos(FREQUENCY))
        self.create_subscription(Float64, POWER.name, self._on_power, qos(POWER))
        self.create_subscription(Float64, GV_POSITION.name, self._on_gv, qos(GV_POSITION))
        self.pending = deque()
        self.ticks = 0
        self.powers = 0
        self.power_pu = None
        self.gv_position = None

    def _on_power(self, msg):
        self.powers += 1
        self.power_pu = np.array([msg.data / self.rated_mw])
        self._drain()

    def _on_gv(self, msg):
        self.gv_position = msg.data

    def _on_frequency(self, msg):
        self.pending.append(msg.data)
        self._drain()

    def _drain(self):
        while self.pending:
            if self.stepped and self.uses_power and self.powers < self.ticks:
                return  # wait for the plant sample of the previous tick
            f = np.array([self.pending.popleft()])
            if self.ticks == 0:
                self.governor.reset(f)
            feedback = self.power_pu if self.ticks > 0 else None
            u = self.governor.step(f, feedback)
            self.ticks += 1
            self.up_pub.publish(Bool(data=bool(self.governor.performance[0, 0])))
            self.down_pub.publish(Bool(data=bool(self.governor.performance[0, 1])))
            self.setpoint_pub.publish(Float64(data=float(u[0])))


def main(args=None):
    raise SystemExit(spin_node(lambda ctx: FcrGovernorNode(ctx), args))


if __name__ == '__main__':
    main()
