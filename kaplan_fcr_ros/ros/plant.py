"""
kaplan_plant: the servo, turbine and waterway model.

Each tick is one tick of the lockstep stepper's plant side (sim/stepper.PlantSide), the code
``simulate()`` runs: stepped mode answers each ``governor/gv_setpoint`` with one sample of every
output (Moore form: the outputs of the current state), then the state advances with that
setpoint; the first setpoint sets the steady state. Real-time mode: a 100 Hz timer ticks with
the latest setpoint held. Outputs are published in ``PLANT_OUTPUTS`` order, ``plant/power``
last in each tick.
"""

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64

from .. import DT
from ..topics import GV_SETPOINT, TOPIC_OF_SIGNAL
from .common import PacedTicker, declare_run, load_run, qos, spin_node


class KaplanPlantNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('kaplan_plant', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..sim.stepper import PLANT_OUTPUTS, PlantSide
        self.params = declare_run(self)
        self.spec, request = load_run(self.params, signal=False)  # the run, resolved once
        self.side = PlantSide.from_requests([request]).warm()
        # PLANT_OUTPUTS order, plant/power last; each output on its topic (Topic.key).
        self.pubs = [(self.create_publisher(Float64, TOPIC_OF_SIGNAL[key].name,
                                            qos(TOPIC_OF_SIGNAL[key])), key)
                     for key in PLANT_OUTPUTS]
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint,
                                 qos(GV_SETPOINT))
        self.setpoint = None
        self.realtime = self.spec.mode == 'realtime'
        if self.realtime:
            self.ticker = PacedTicker(self, DT, lambda _k, _late: self._tick())

    def _on_setpoint(self, msg):
        self.setpoint = np.array([msg.data])
        if not self.realtime:
            self._tick()

    def _tick(self):
        if self.setpoint is None:
            return
        outputs = self.side.tick(self.setpoint)
        for pub, key in self.pubs:
            pub.publish(Float64(data=float(outputs[key][0])))


def main(args=None):
    raise SystemExit(spin_node(lambda ctx: KaplanPlantNode(ctx), args))


if __name__ == '__main__':
    main()
