"""
kaplan_plant: the servo, turbine and waterway model.

Stepped mode: each ``governor/gv_setpoint`` is answered with one sample of every output
(Moore form: the outputs of the current state), then the state advances with that setpoint;
the first setpoint sets the steady state. Real-time mode: a 100 Hz timer publishes and
advances with the latest setpoint held. ``plant/power`` is published last in each tick.
"""

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64

from .. import DT
from ..topics import FLOW, GV_POSITION, GV_SETPOINT, HEAD, POWER, RUNNER_ANGLE
from .common import PacedTicker, declare_run, qos, run_request, spin_node


class KaplanPlantNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('kaplan_plant', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..sim.runner import build_lanes
        self.params = declare_run(self)
        _gov, self.plant, _models = build_lanes([run_request(self.params)])
        self.pubs = [(self.create_publisher(Float64, t.name, qos(t)), t.key)
                     for t in (GV_POSITION, RUNNER_ANGLE, FLOW, HEAD, POWER)]
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint,
                                 qos(GV_SETPOINT))
        self.setpoint = None
        self.ticks = 0
        if self.params['mode'] == 'realtime':
            self.ticker = PacedTicker(self, DT, lambda _k, _late: self._tick())

    def _on_setpoint(self, msg):
        self.setpoint = np.array([msg.data])
        if self.params['mode'] != 'realtime':
            self._tick()

    def _tick(self):
        if self.setpoint is None:
            return
        if self.ticks == 0:
            self.plant.reset(self.setpoint)
        outputs = self.plant.outputs()
        for pub, key in self.pubs:
            pub.publish(Float64(data=float(outputs[key][0])))
        self.plant.step(self.setpoint)
        self.ticks += 1


def main(args=None):
    raise SystemExit(spin_node(lambda ctx: KaplanPlantNode(ctx), args))


if __name__ == '__main__':
    main()
