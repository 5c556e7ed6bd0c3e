"""
Lanes of one batch: the batched governor and plant built from run requests, and what the
lanes of one batch must share. Used by the in-process runner and by the lockstep sides the
graph's nodes run (``sim/stepper.py``), below both.
"""

from .. import DT
from ..model.governor import FcrGovernor, GovernorParams
from ..model.plant import KaplanPlant, PlantParams
from ..model.unit import UnitModel


BATCH_KEYS = ('unit.characteristic', 'unit.nominal_head_m', 'unit.head_m')


def batch_key(unit):
    """
    What the lanes of one ``simulate`` batch share, for ``unit``: lanes whose keys are equal
    may run in one call (:func:`build_lanes` refuses others).

    Parameters
    ----------
    unit : UnitConfig

    Returns
    -------
    tuple
        ``(characteristic path, nominal head (m), head ratio)``: the resolved characteristic
        file, the head it is loaded at and ``h_act / h_nom`` (``BATCH_KEYS``).
    """
    nominal = unit.get('unit.nominal_head_m')
    return (str(unit.characteristic_path), float(nominal),
            float(unit.get('unit.head_m') / nominal))


def build_lanes(requests):
    """
    Build the batched governor and plant for ``requests`` (shared characteristic), each
    block from its parameter object (:class:`~kaplan_fcr_ros.model.governor.GovernorParams`,
    :class:`~kaplan_fcr_ros.model.plant.PlantParams`) read from the units by key name.
    The lanes must share their :func:`batch_key`.
    """
    keys = [batch_key(r.unit) for r in requests]
    for r, key in zip(requests, keys):
        if key != keys[0]:
            raise ValueError(f'lanes: {r.test.name} uses characteristic {key[0]} (nominal head '
                             f'{key[1]:g} m) at head ratio {key[2]:g}; all lanes of a batch '
                             f'must share {keys[0][0]} ({keys[0][1]:g} m) at {keys[0][2]:g} '
                             f'(sim.lanes.BATCH_KEYS: {", ".join(BATCH_KEYS)})')
    models = [UnitModel(r.unit) for r in requests]
    first = models[0]
    n = len(requests)
    plant = KaplanPlant.from_params(PlantParams.from_unit([r.unit for r in requests]), n,
                                    first.characteristic, first.head_ratio, first.combination,
                                    DT)
    governor = FcrGovernor.from_params(GovernorParams.from_requests(requests, models), n, DT)
    return governor, plant, models


def start_setpoint(request, model=None):
    """
    The GV setpoint (pu) the run starts from: the model governor's at the first frequency of
    the signal, in the steady state of the run's operating point, which is where
    ``simulate()`` settles the plant on its first tick. The graph's plant starts there too,
    whichever governor drives it (``sim.stepper.PlantSide.settle``), and a governor's own
    start is judged against it (``evaluation/setpoints.py``).
    """
    import numpy as np
    model = model or UnitModel(request.unit)
    governor = FcrGovernor.from_params(GovernorParams.from_requests([request], [model]), 1, DT)
    f0 = np.array([float(request.signal.f[0])])
    governor.reset(f0)
    return float(governor.step(f0)[0])


__all__ = ['BATCH_KEYS', 'batch_key', 'build_lanes', 'start_setpoint']
