"""
A unit resolved for simulation: configuration, loaded characteristic, cam curve, and the
theoretical capacity ``dP_theo`` of each product at an operating point.

``dP_theo`` follows docs/requirements.md (the TSOs' example for a guide-vane controlled hydro
unit with known steady-state curve ``P(Y)``), with ``P`` the power along the unit's own
combination curve at the test head and ``dY = df / (Ep * 50 Hz)``:

* FCR-N: ``(P(Y0 + dY_0.1) - P(Y0 - dY_0.1)) / 2`` (mean of up and down), or the smaller of
  the two when the unit's ``capacity.fcr_n_method`` is ``min``;
* FCR-D up: ``P(Y0 + dY_0.4) - P(Y0)``, or ``P(Y0 + dY_0.1 + dY_0.4) - P(Y0 + dY_0.1)`` when
  FCR-N runs beside it; down mirrored.

With active-power or tabulated feedback the controller output is a power change, so
``dP_theo = df / (Ep * 50 Hz)`` pu of ``P_nom`` (docs/model.md).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import F_NOMINAL
from ..signals.editions import full_band_hz
from .characteristic import AXIS, load_characteristic

#: Band widths of the products (Hz), from the default requirements edition's ``bands``.
FULL_BAND_HZ = full_band_hz()


def gv_travel_pu(product, droop):
    """
    Guide-vane travel (pu) of the governor's static droop over ``product``'s full band:
    ``dY = df / (Ep * 50 Hz)`` (0.1 Hz for FCR-N, 0.4 Hz for FCR-D).
    """
    return FULL_BAND_HZ[product] / (droop * F_NOMINAL)


@lru_cache(maxsize=16)
def _characteristic(path, nominal_head_m):
    return load_characteristic(path, nominal_head_m)


@dataclass(frozen=True)
class OperatingPoint:
    """
    Where and how a test runs: load setpoint and the droops of active controllers.

    ``fcr_n_droop`` / ``fcr_d_droop`` of 0 mean the product is off. LFSM uses the unit's LFSM
    droop (or the FCR-D droop) when ``lfsm``. ``mode_shift`` allows FCR-D performance mode.
    """

    load_gv: float
    fcr_n_droop: float = 0.0
    fcr_d_droop: float = 0.0
    lfsm: bool = False
    mode_shift: bool = True

    def __post_init__(self):
        if not 0.0 < self.load_gv < 1.0:
            raise ValueError(f'load: {self.load_gv:g} pu GV opening, expected between 0 and 1')
        for name in ('fcr_n_droop', 'fcr_d_droop'):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f'{name}: {value:g} pu, expected 0 (off) to 1 (0.04 = 4 %)')

    def to_dict(self):
        return {'load_gv': self.load_gv, 'fcr_n_droop': self.fcr_n_droop,
                'fcr_d_droop': self.fcr_d_droop, 'lfsm': self.lfsm,
                'mode_shift': self.mode_shift}


@lru_cache(maxsize=64)
def _cam(characteristic, head_ratio):
    """Combination polynomial and cam power curve of a characteristic at a head (read-only:
    shared by every UnitModel at that head)."""
    combination = characteristic.combination_coefficients(head_ratio)
    cam_power = np.maximum.accumulate(characteristic.cam_power(AXIS, head_ratio, combination))
    cam_gv = AXIS.copy()
    for arr in (combination, cam_power, cam_gv):
        arr.flags.writeable = False
    return combination, cam_gv, cam_power


class UnitModel:
    """A :class:`~kaplan_fcr_ros.unit_config.UnitConfig` with its characteristic loaded."""

    def __init__(self, config):
        self.config = config
        self.characteristic = _characteristic(str(config.characteristic_path),
                                              config.get('unit.nominal_head_m'))
        self.head_ratio = config.get('unit.head_m') / config.get('unit.nominal_head_m')
        self.combination, self.cam_gv, self.cam_power_pu = _cam(self.characteristic,
                                                                self.head_ratio)
        self.rated_power_mw = config.get('unit.rated_power_mw')

    def cam_power_mw(self, gv):
        """Steady-state power (MW) along the cam at GV opening(s) ``gv``."""
        p = self.characteristic.cam_power(gv, self.head_ratio, self.combination)
        return p * self.rated_power_mw

    def cam_steps_mw(self, load_gv, d_y):
        """``(P(Y0 + dY) - P(Y0), P(Y0) - P(Y0 - dY))`` along the cam (MW): the power of a
        GV step ``d_y`` up and down from ``load_gv``."""
        p = self.cam_power_mw
        return (float((p(load_gv + d_y) - p(load_gv))[0]),
                float((p(load_gv) - p(load_gv - d_y))[0]))

    def lfsm_droop(self, op):
        droop = self.config.get('governor.lfsm_droop')
        return droop if droop > 0 else op.fcr_d_droop

    def controller_droops(self, op):
        """``(droop (5,), enabled (5,))`` in the governor's column order."""
        lfsm = self.lfsm_droop(op) if op.lfsm else 0.0
        droop = np.array([op.fcr_n_droop, op.fcr_d_droop, op.fcr_d_droop, lfsm, lfsm])
        return droop, droop > 0

    def capacity_mw(self, product, load_gv, droop, fcr_n_droop=0.0):
        """Theoretical capacity ``|dP_theo|`` (MW) of ``product`` at ``load_gv``."""
        if product not in FULL_BAND_HZ:
            raise ValueError(f'product {product!r}: expected one of {", ".join(FULL_BAND_HZ)}')
        if not droop > 0:
            raise ValueError(f'droop: {droop!r} pu, expected > 0 (0.04 = 4 %)')
        d_y = gv_travel_pu(product, droop)
        if self.config.get('governor.feedback') != 'guide_vane':
            return d_y * self.rated_power_mw
        p = self.cam_power_mw
        if product == 'fcr-n':
            up, down = self.cam_steps_mw(load_gv, d_y)
            if self.config.get('capacity.fcr_n_method') == 'min':
                return min(up, down)
            return (up + down) / 2.0
        offset = gv_travel_pu('fcr-n', fcr_n_droop) if fcr_n_droop > 0 else 0.0
        if product == 'fcr-d-up':
            return float((p(load_gv + offset + d_y) - p(load_gv + offset))[0])
        return float((p(load_gv - offset) - p(load_gv - offset - d_y))[0])
