"""
Hydraulic servo with input delay, dead band, rate limits and mechanical backlash.

Used for both the guide vanes and the runner blades (docs/model.md, "Servos"): input delay
``T_del`` -> position error through a dead band of total width ``DB`` -> velocity
``error / T_s`` limited to ``[-RL_close, +RL_open]`` pu/s -> integrated position -> backlash of
total width ``BL`` -> measured position.

Discretization (step ``dt``): the delay is a whole number of samples, ``round(T_del/dt)``.
Between limits the lag is integrated exactly, ``dx = (1 - exp(-dt/T_s)) * e_db`` for the held
error ``e_db``; when that exceeds the rate limit the step is ``RL * dt``. The piston position is
kept in [0, 1].
"""

from dataclasses import dataclass, fields

import numpy as np

from ._lanes import lanes, stack


@dataclass(frozen=True)
class ServoParams:
    """
    A servo's parameters, one value per lane ((n,) arrays or scalars), named as in the unit
    file (``guide_vane_servo.*``, ``runner_servo.*``; docs/model.md, "Servos").
    """

    time_constant_s: object
    delay_s: object
    backlash_pu: object
    dead_band_pu: object
    rate_open_pu_s: object
    rate_close_pu_s: object

    @classmethod
    def from_unit(cls, units, block):
        """From a unit (or one unit per lane) by block name: ``'guide_vane_servo'`` or
        ``'runner_servo'``."""
        return cls(**{f.name: stack(units, f'{block}.{f.name}') for f in fields(cls)})

    def as_dict(self):
        return {f.name: getattr(self, f.name) for f in fields(self)}


class Servo:
    """
    Lane-parallel servo.

    Parameters
    ----------
    n : int
        Number of lanes.
    time_constant_s, delay_s, backlash_pu, dead_band_pu, rate_open_pu_s, rate_close_pu_s :
        scalar or (n,) arrays (``T_s``, ``T_del``, ``BL``, ``DB``, ``RL_open``, ``RL_close``).
    dt : float
        Step (s).

    State: ``position`` (piston, pu), ``measured`` (after backlash, pu), the delay line.
    Output (Moore form): ``measured``.
    """

    def __init__(self, n, time_constant_s, delay_s, backlash_pu, dead_band_pu, rate_open_pu_s,
                 rate_close_pu_s, dt):
        self.n = n
        self.dt = dt
        t_s = lanes(time_constant_s, n, 'time_constant_s')
        if np.any(t_s <= 0):
            raise ValueError(f'time_constant_s: expected > 0 s, got {t_s.min():g}')
        self.gain = 1.0 - np.exp(-dt / t_s)
        self.delay = np.rint(lanes(delay_s, n, 'delay_s') / dt).astype(np.intp)
        if np.any(self.delay < 0):
            raise ValueError(f'delay_s: expected >= 0 s, got {self.delay.min() * dt:g}')
        self.half_backlash = 0.5 * lanes(backlash_pu, n, 'backlash_pu')
        self.half_dead_band = 0.5 * lanes(dead_band_pu, n, 'dead_band_pu')
        self.max_open = lanes(rate_open_pu_s, n, 'rate_open_pu_s') * dt
        self.max_close = -lanes(rate_close_pu_s, n, 'rate_close_pu_s') * dt
        self._depth = int(self.delay.max()) + 1
        self._lane = np.arange(n)
        self.reset(np.zeros(n))

    @classmethod
    def from_params(cls, params, n, dt):
        """A servo of ``n`` lanes from :class:`ServoParams`."""
        return cls(n, dt=dt, **params.as_dict())

    def reset(self, position):
        """Steady state at ``position``: delay line full of it, backlash centred."""
        position = lanes(position, self.n, 'position')
        self.position = position.copy()
        self.measured = position.copy()
        self._line = np.tile(position, (self._depth, 1))
        self._k = 0

    def step(self, setpoint):
        """Advance one step with ``setpoint`` (n,); returns the new measured position."""
        depth = self._depth
        self._line[self._k % depth] = setpoint
        delayed = self._line[(self._k - self.delay) % depth, self._lane]
        self._k += 1
        error = delayed - self.position
        excess = np.abs(error) - self.half_dead_band
        error_db = np.where(excess > 0.0, np.copysign(excess, error), 0.0)
        move = np.minimum(np.maximum(self.gain * error_db, self.max_close), self.max_open)
        position = np.minimum(np.maximum(self.position + move, 0.0), 1.0)
        self.position = position
        self.measured = np.minimum(np.maximum(self.measured, position - self.half_backlash),
                                   position + self.half_backlash)
        return self.measured
