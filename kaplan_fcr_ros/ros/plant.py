"""
kaplan_plant: the servo, turbine and waterway model.

Each tick is one tick of the lockstep stepper's plant side (sim/stepper.PlantSide), the code
``simulate()`` runs: stepped mode answers each ``governor/gv_setpoint`` with one sample of
every output (Moore form: the outputs of the current state), then the state advances with
that setpoint. The plant starts in the steady state of the run's operating point (where
``simulate()`` starts: ``sim.lanes.start_setpoint``), not at the governor's first setpoint.
Real-time mode: a 100 Hz timer ticks with the latest setpoint received by then (the
real-time rule, docs/governor.md). Outputs are published in ``PLANT_OUTPUTS`` order,
``plant/power`` last in each tick.

Real time: the plant stamps every setpoint's arrival and every tick (when due, when run,
which setpoint it used) with the monotonic clock, and the governor's optional tick echo
(``governor/tick``); when the injector reports the run over it publishes them on
``plant/timing`` (latched, recorded), which the real-time gate judges
(:mod:`kaplan_fcr_ros.evaluation.timing`).
"""

import json
import time

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from .. import DT
from ..sim.warm import ticks
from ..topics import GOVERNOR_TICK, GV_SETPOINT, PLANT_TIMING, RUN_STATUS, TOPIC_OF_SIGNAL
from .common import (LATCHED, MatchedGate, PacedTicker, clock_tick, declare, declare_run,
                     load_run, node_main, qos)


class KaplanPlantNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('kaplan_plant', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..sim.stepper import PLANT_OUTPUTS, PlantSide
        self.params = declare_run(self)
        self.spec, request = load_run(self.params)  # the run, resolved once
        from ..sim.lanes import start_setpoint
        # The steady state of the run's operating point, as simulate() starts (the model
        # governor's setpoint at the signal's first frequency), whatever the governor sends
        # first: a governor that starts elsewhere is judged, not followed into a wrong start.
        self.start_setpoint = start_setpoint(request)
        self.side = PlantSide.from_requests([request]).warm()
        self.side.settle(np.array([self.start_setpoint]))
        # PLANT_OUTPUTS order, plant/power last; each output on its topic (Topic.key). Power
        # first would start the next tick sooner, but then a governor's second (faulty)
        # answer to tick k often reached the injector after power k, inside the pause before
        # a probe tick (core/contract.PROBE_TICKS), and was named "a governor on its own
        # clock" instead of "two setpoints for one message" (seen in CI).
        self.pubs = [(self.create_publisher(Float64, TOPIC_OF_SIGNAL[key].name,
                                            qos(TOPIC_OF_SIGNAL[key])), key)
                     for key in PLANT_OUTPUTS]
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint,
                                 qos(GV_SETPOINT))
        # Ready once every reader of its outputs is matched (the governor's only when it is
        # the built-in one): then it acknowledges the operating point (MatchedGate).
        governor = declare(self, 'governor', '', '', 'builtin, external or "" (unknown)')
        self.gate = MatchedGate(self, [(pub, TOPIC_OF_SIGNAL[key]) for pub, key in self.pubs],
                                governor)
        self.setpoint = None
        self.realtime = self.spec.mode == 'realtime'
        if self.realtime:
            self.epoch = time.monotonic()
            self.arrivals, self.echoes = [], []
            self.tick_due, self.tick_ran, self.used = [], [], []
            self.timing_sent = False
            self.timing_pub = self.create_publisher(String, PLANT_TIMING.name, LATCHED)
            self.create_subscription(String, RUN_STATUS.name, self._on_status, LATCHED)
            self.create_subscription(Clock, GOVERNOR_TICK.name, self._on_echo,
                                     qos(GOVERNOR_TICK))
            self.ticker = PacedTicker(self, DT, self._realtime_tick)

    def _on_setpoint(self, msg):
        self.setpoint = np.array([msg.data])
        if not self.realtime:
            self._tick()
        else:
            self.arrivals.append(time.monotonic())

    def _on_echo(self, msg):
        self.echoes.append(clock_tick(msg))

    def _realtime_tick(self, k, _lateness_s):
        """One tick on the 100 Hz schedule; when it was due, when it ran and its setpoint
        are kept (its lateness: the difference)."""
        if self.setpoint is None:
            return
        self.tick_ran.append(time.monotonic())
        self.tick_due.append(self.ticker.due(k))
        self.used.append(len(self.arrivals) - 1)
        self._tick()

    def _on_status(self, msg):
        try:
            state = json.loads(msg.data).get('state')
        except (ValueError, AttributeError):
            return
        if state in ('done', 'failed') and not self.timing_sent:
            self.timing_sent = True
            self.timing_pub.publish(String(data=json.dumps(self.timing_record())))

    def timing_record(self):
        def us(values):
            return [int(round((x - self.epoch) * 1e6)) for x in values]
        n = len(self.arrivals)
        echo = self.echoes[:n] if len(self.echoes) >= n else [-1] * n
        return {'schema': 1, 'epoch_s': self.epoch, 'setpoint_us': us(self.arrivals),
                'echo': echo, 'echoes': len(self.echoes), 'tick_due_us': us(self.tick_due),
                'tick_us': us(self.tick_ran), 'used': list(self.used)}

    def _tick(self):
        if self.setpoint is None:
            return
        outputs = self.side.tick(self.setpoint)
        for pub, key in self.pubs:
            pub.publish(Float64(data=float(outputs[key][0])))


def main(args=None):
    node_main(lambda ctx: KaplanPlantNode(ctx), args, prepare=lambda: ticks(('plant',)))


if __name__ == '__main__':
    main()
