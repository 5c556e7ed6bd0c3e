"""
The Kaplan plant: GV servo -> combination curve -> runner servo -> characteristic ->
(optional) compensation low-pass -> water column (docs/model.md, "Signal chain").

Moore form: ``outputs()`` depends on state only; ``step(setpoint)`` advances the state. The
runner setpoint is the combination curve of the measured GV position.
"""

from dataclasses import dataclass

import numpy as np

from ._lanes import lanes, stack
from .characteristic import cam_angle
from .servo import Servo, ServoParams
from .waterway import WaterColumn, WaterwayParams


@dataclass(frozen=True)
class PlantParams:
    """The plant's per-lane parameters: rated power and one parameter object per block."""

    rated_power_mw: object
    guide_vane_servo: ServoParams
    runner_servo: ServoParams
    waterway: WaterwayParams

    @classmethod
    def from_unit(cls, units):
        """From a unit (or one unit per lane), every block by its unit-file name."""
        return cls(stack(units, 'unit.rated_power_mw'),
                   ServoParams.from_unit(units, 'guide_vane_servo'),
                   ServoParams.from_unit(units, 'runner_servo'),
                   WaterwayParams.from_unit(units))


class KaplanPlant:
    """
    Lane-parallel Kaplan plant.

    Parameters
    ----------
    n : int
        Lanes.
    characteristic : TurbineCharacteristic
        Shared by all lanes.
    head_ratio : scalar or (n,)
        ``h_act / h_nom``.
    combination : (6,) array
        Combination polynomial (highest power first), fitted at the head.
    rated_power_mw : scalar or (n,)
    gv_servo, runner_servo : dict
        Keyword arguments of :class:`Servo` (without ``n`` and ``dt``), scalars or (n,).
    water_time_constant_s, compensation_time_constant_s : scalar or (n,)
    dt : float
    """

    def __init__(self, n, characteristic, head_ratio, combination, rated_power_mw, gv_servo,
                 runner_servo, water_time_constant_s, compensation_time_constant_s, dt):
        self.n = n
        self.characteristic = characteristic
        self.head_ratio = lanes(head_ratio, n, 'head_ratio')
        self.combination = np.asarray(combination, dtype=float)
        self.rated_power_mw = lanes(rated_power_mw, n, 'rated_power_mw')
        self.gv = Servo(n, dt=dt, **gv_servo)
        self.runner = Servo(n, dt=dt, **runner_servo)
        self.water = WaterColumn.from_params(
            WaterwayParams(water_time_constant_s, compensation_time_constant_s), n, dt)
        self.reset(np.full(n, 0.6))

    @classmethod
    def from_params(cls, params, n, characteristic, head_ratio, combination, dt):
        """A plant of ``n`` lanes from :class:`PlantParams` (characteristic shared)."""
        return cls(n, characteristic, head_ratio, combination, params.rated_power_mw,
                   params.guide_vane_servo.as_dict(), params.runner_servo.as_dict(),
                   params.waterway.water_time_constant_s,
                   params.waterway.compensation_time_constant_s, dt)

    def cam(self, gv):
        """Runner angle setpoint on the combination curve for GV opening ``gv``
        (:func:`~kaplan_fcr_ros.model.characteristic.cam_angle`)."""
        return cam_angle(gv, self.combination)

    def reset(self, gv_setpoint):
        """Steady state at ``gv_setpoint`` (n,): servos settled, runner on the cam, Q = G."""
        gv_setpoint = lanes(gv_setpoint, self.n, 'gv_setpoint')
        self.gv.reset(gv_setpoint)
        self.runner.reset(self.cam(self.gv.measured))
        self.water.reset(self._gate())

    def _gate(self):
        return self.characteristic.power(self.gv.measured, self.runner.measured,
                                         self.head_ratio)

    def outputs(self):
        """Current outputs: GV and runner positions (pu), power (MW), flow and head (pu)."""
        return {
            'gv_position': self.gv.measured,
            'runner_angle': self.runner.measured,
            'power_mw': self.water.power() * self.rated_power_mw,
            'flow': self.water.flow,
            'head': self.water.head(),
        }

    def step(self, gv_setpoint):
        """Advance one step with the GV setpoint (n,)."""
        gv = self.gv.step(gv_setpoint)
        self.runner.step(self.cam(gv))
        self.water.step(self._gate())
