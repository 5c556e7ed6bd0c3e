"""
The lockstep tick protocol, written once (docs/architecture.md, "Stepped mode").

Tick ``k`` (time ``k * 10 ms``):

1. the injector emits ``f_k``;
2. the governor answers ``Y*_k``. At tick 0 it first settles at ``f_0`` (its own steady
   state) and has no plant feedback; from tick 1 on it uses the plant's power of tick
   ``k - 1``, converted from MW (as published on ``plant/power``) to pu of the rated power;
3. the plant, at its first setpoint, settles at it (steady state); it then gives its outputs
   of tick ``k`` (Moore form: from state only; power in MW) and advances with ``Y*_k``.

Everything that runs the model goes through :class:`GovernorSide` and :class:`PlantSide`:
the in-process runner (:class:`Lockstep` over a whole batch), the governor and plant nodes
(one side each, one lane) and ``check-governor`` (the plant side). The power crosses from
plant to governor in MW in every path, so the graph and the in-process run compute the same
floating-point numbers.
"""

import numpy as np

#: Plant outputs of one tick, in publishing order (``plant/power`` last).
PLANT_OUTPUTS = ('gv_position', 'runner_angle', 'flow', 'head', 'power_mw')


class GovernorSide:
    """The governor's half of the protocol, for ``n`` lanes of a governor block."""

    def __init__(self, governor, rated_power_mw):
        self.governor = governor
        self.rated_power_mw = np.asarray(rated_power_mw, dtype=float)
        self.ticks = 0

    @property
    def uses_power(self):
        """Whether any lane needs the plant's power (active-power feedback)."""
        return bool(np.any(self.governor.feedback == 1))

    def tick(self, frequency_hz, power_mw=None):
        """
        Answer tick ``k``: frequency (n,) in Hz and the plant's power of tick ``k - 1`` (n,)
        in MW (ignored at tick 0). Returns ``(setpoint (n,), performance (n, 2))``.
        """
        f = np.asarray(frequency_hz, dtype=float)
        if self.ticks == 0:
            self.governor.reset(f)
            feedback = None
        else:
            feedback = (None if power_mw is None
                        else np.asarray(power_mw, dtype=float) / self.rated_power_mw)
        u = self.governor.step(f, feedback)
        self.ticks += 1
        return u, self.governor.performance


class PlantSide:
    """The plant's half of the protocol, for ``n`` lanes of a plant block."""

    def __init__(self, plant):
        self.plant = plant
        self.ticks = 0

    def tick(self, setpoint):
        """
        Answer setpoint ``Y*_k`` (n,): settle at it on the first tick, return the outputs of
        tick ``k`` (dict of (n,) arrays, ``PLANT_OUTPUTS``), then advance with it.
        """
        u = np.asarray(setpoint, dtype=float)
        plant = self.plant
        if self.ticks == 0:
            plant.reset(u)
        out = {'gv_position': plant.gv.measured.copy(),
               'runner_angle': plant.runner.measured.copy(),
               'flow': plant.water.flow.copy(),
               'head': plant.water.head(),
               'power_mw': plant.water.power() * plant.rated_power_mw}
        plant.step(u)
        self.ticks += 1
        return out


class Lockstep:
    """Both halves in one process: injector -> governor -> plant, tick by tick."""

    def __init__(self, governor, plant):
        self.governor = GovernorSide(governor, plant.rated_power_mw)
        self.plant = PlantSide(plant)
        self.power_mw = None

    def tick(self, frequency_hz):
        """One tick; returns ``(setpoint, performance (n, 2), plant outputs)``."""
        u, performance = self.governor.tick(frequency_hz, self.power_mw)
        out = self.plant.tick(u)
        self.power_mw = out['power_mw']
        return u, performance, out

    def run(self, freq, rec, progress=None):
        """
        Run the whole frequency trajectory ``freq`` (steps, n), writing every tick into the
        ``(steps, n)`` arrays of ``rec`` (keys: ``frequency``, ``gv_setpoint``,
        ``performance_up``, ``performance_down`` and ``PLANT_OUTPUTS``). ``progress(k)`` is
        called every 2000 ticks.
        """
        r_f, r_u, r_up, r_dn = (rec['frequency'], rec['gv_setpoint'], rec['performance_up'],
                                rec['performance_down'])
        outs = [(rec[name], name) for name in PLANT_OUTPUTS]
        for k in range(freq.shape[0]):
            f = freq[k]
            u, performance, out = self.tick(f)
            r_f[k] = f
            r_u[k] = u
            r_up[k] = performance[:, 0]
            r_dn[k] = performance[:, 1]
            for target, name in outs:
                target[k] = out[name]
            if progress is not None and not k % 2000:
                progress(k)
