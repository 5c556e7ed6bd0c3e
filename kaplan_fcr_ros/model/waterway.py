"""
Rigid, nonlinear water column and the optional compensation low-pass.

docs/model.md, "Waterway": with ``h0 = 1``, ``h = (Q/G)^2``, ``dQ/dt = -(h - h0)/T_W``,
``P = h Q`` (pu). In steady state ``Q = G`` and ``P = G``. Linearized about ``G0``:
``dP/dG = (1 - G0 T_W s)/(1 + 0.5 G0 T_W s)`` (non-minimum phase).

Exact discretization: with ``q = Q/G`` and ``G`` held over a step, ``dq/dt = (1 - q^2)/(G T_W)``
is a Riccati equation with solution ``q1 = (q0 + t)/(1 + q0 t)``, ``t = tanh(dt/(G T_W))``.
This is stable for every ``T_W`` down to 0.01 s (where RK4 at 10 ms would not be).
"""

import math
from dataclasses import dataclass

import numpy as np

from ._lanes import lanes, stack



def _tanh(x):
    """
    The C library's ``tanh`` per element, as the compiled core (sim/kernel.py) uses it.

    numpy's own ``tanh`` is vectorised (SIMD) and differs from it by up to one unit in the
    last place for about a third of the arguments, depending on how many lanes run; with the
    C library's the numpy blocks and the compiled core compute identical numbers.
    """
    return np.fromiter(map(math.tanh, np.asarray(x, dtype=float).tolist()), float,
                       count=np.size(x))

#: Smallest equivalent gate opening used in the water column (guard against G -> 0).
G_MIN = 1e-4


@dataclass(frozen=True)
class WaterwayParams:
    """The waterway's parameters per lane, named as in the unit file (``waterway.*``)."""

    water_time_constant_s: object
    compensation_time_constant_s: object = 0.0

    @classmethod
    def from_unit(cls, units):
        """From a unit (or one unit per lane)."""
        return cls(stack(units, 'waterway.water_time_constant_s'),
                   stack(units, 'waterway.compensation_time_constant_s'))


class WaterColumn:
    """
    Lane-parallel rigid water column, optionally behind a first-order low-pass on ``G``.

    State: ``flow`` ``Q`` and ``gate`` (the, possibly filtered, equivalent opening ``G``).
    Outputs (Moore form): ``head()``, ``power()``, from state only.
    """

    def __init__(self, n, water_time_constant_s, compensation_time_constant_s, dt):
        self.n = n
        self.dt = dt
        t_w = lanes(water_time_constant_s, n, 'water_time_constant_s')
        if np.any(t_w <= 0):
            raise ValueError(f'water_time_constant_s: expected > 0 s, got {t_w.min():g}')
        self.t_w = t_w
        t_c = lanes(compensation_time_constant_s, n, 'compensation_time_constant_s')
        self.filter_gain = np.where(t_c > 0, 1.0 - np.exp(-dt / np.maximum(t_c, 1e-12)), 1.0)
        self.reset(np.full(n, 0.5))

    @classmethod
    def from_params(cls, params, n, dt):
        """A water column of ``n`` lanes from :class:`WaterwayParams`."""
        return cls(n, params.water_time_constant_s, params.compensation_time_constant_s, dt)

    def reset(self, gate):
        """Steady state at equivalent opening ``gate``: ``Q = G``, filter settled."""
        gate = np.maximum(lanes(gate, self.n, 'gate'), G_MIN)
        self.gate = gate.copy()
        self.flow = gate.copy()

    def head(self):
        """Head at the turbine (pu)."""
        return (self.flow / self.gate) ** 2

    def power(self):
        """Hydraulic power ``h Q`` (pu)."""
        q = self.flow / self.gate
        return q * q * self.flow

    def step(self, gate_in):
        """Advance one step; ``gate_in`` is the characteristic's output ``G`` (n,)."""
        g = self.gate
        q0 = self.flow / g
        t = _tanh(self.dt / (g * self.t_w))
        self.flow = g * (q0 + t) / (1.0 + q0 * t)
        self.gate = np.maximum(g + self.filter_gain * (gate_in - g), G_MIN)
