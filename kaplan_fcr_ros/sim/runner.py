"""
The in-process loop: injector -> governor -> plant at 100 Hz, for one lane or a batch.

Tick ``k`` (time ``k * 10 ms``) follows the node graph's lockstep exactly
(docs/architecture.md): the injector emits ``f_k``; the governor answers with ``Y*_k`` using
the latest plant feedback it holds (the plant outputs of tick ``k - 1``, none at tick 0, where
the governor starts from its own steady state); the plant publishes
its outputs of tick ``k`` (Moore form: from state only) and then advances with ``Y*_k``.
Every run starts in steady state at its first frequency sample (docs/model.md, Simulation).

Lanes may be different tests, operating points and unit parameters; they share one turbine
characteristic and head. Lanes are independent, so each runs in the compiled core to its own
length (the same numbers as holding its last frequency until the longest ends and cutting it
back, which ``Lockstep.run`` over a padded ``(steps, n)`` trajectory does).
"""

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .. import DT, __version__
from ..kinds import build_signal, operating_point_for  # noqa: F401 (both importable here)
from ..model.governor import FcrGovernor, GovernorParams
from ..model.plant import KaplanPlant, PlantParams
from ..model.unit import OperatingPoint, UnitModel
from ..signals.catalog import parse_test
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..topics import SIGNAL_KEYS
from ..unit_config import UnitConfig
from .spec import cut_signal, tested_capacity_mw
from .stepper import Lockstep

#: Recorded signals per tick, in topic order: the ``key`` of each of
#: kaplan_fcr_ros.topics.SIGNAL_TOPICS (the one place the names are written).
SIGNALS = SIGNAL_KEYS


@dataclass
class RunRequest:
    """Everything one lane needs: unit, test, operating point, signal and edition."""

    unit: UnitConfig
    test: object  # TestSpec
    op: OperatingPoint
    signal: object  # Signal
    edition: str = DEFAULT_EDITION
    endurance: bool = False
    #: Run options (sim/spec.py OPTIONS, e.g. ``stop_s``); recorded in the metadata when set.
    options: dict = field(default_factory=dict)

    def capacity_mw(self, model=None):
        """``|dP_theo|`` of the tested product (MW); for replay, of FCR-N."""
        return tested_capacity_mw(model or UnitModel(self.unit), self.test, self.op)

    def metadata(self, model=None, mode='in-process'):
        """The run's ``run/metadata`` record (JSON-serialisable; deterministic)."""
        model = model or UnitModel(self.unit)
        fcr_n_capacity = (model.capacity_mw('fcr-n', self.op.load_gv, self.op.fcr_n_droop)
                          if self.op.fcr_n_droop > 0 else None)
        meta = {
            'software': {'name': 'kaplan_fcr_ros', 'version': __version__},
            'test': self.test.name,
            'kind': self.test.kind,
            'product': self.test.product,
            'direction': self.test.direction,
            'period_s': self.test.period_s or None,
            'edition': str(self.edition),
            'endurance': self.endurance,
            'operating_point': self.op.to_dict(),
            'capacity_mw': self.capacity_mw(model),
            'fcr_n_capacity_mw': fcr_n_capacity,
            'baseline_mw': float(model.cam_power_mw(self.op.load_gv)[0]),
            'unit': self.unit.to_dict(),
            'unit_source': self.unit.source,
            'characteristic': str(self.unit.characteristic_path),
            'mode': mode,
            'dt_s': DT,
            'events': _jsonable(self.signal.events),
        }
        if self.options:
            meta['options'] = _jsonable(dict(self.options))
        return meta


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


@dataclass
class RunResult:
    """One lane's recorded signals (arrays of one sample per tick) and metadata.

    Unpacks as ``t, f, P``: time (s), frequency (Hz), power (MW).
    """

    t: np.ndarray
    signals: dict
    metadata: dict = field(default_factory=dict)

    def __iter__(self):
        return iter((self.t, self.signals['frequency'], self.signals['power_mw']))

    def __getitem__(self, name):
        return self.signals[name]


def make_request(test, load=0.6, droop=0.04, fcr_n_droop=None, unit=None,
                 edition=DEFAULT_EDITION, endurance=False, stop_s=None):
    """Build a :class:`RunRequest` from command-line style arguments (``stop_s``: cut the
    signal after that many seconds, recorded as the run option ``stop_s``)."""
    test = parse_test(test) if isinstance(test, str) else test
    unit = unit or UnitConfig.load()
    load_edition(edition)
    op = operating_point_for(test, load, droop, fcr_n_droop, unit)
    signal = build_signal(test, edition, endurance, combination=op.fcr_n_droop > 0)
    options = {}
    if stop_s is not None:
        signal = cut_signal(signal, stop_s)
        options['stop_s'] = float(stop_s)
    return RunRequest(unit, test, op, signal, str(edition), endurance, options)


#: The unit keys every lane of one ``simulate`` batch must share: the compiled kernel holds
#: one turbine characteristic table (``unit.characteristic``, loaded at
#: ``unit.nominal_head_m``), one combination polynomial and one cam power curve for all lanes
#: of a call, both fitted at the head ratio ``unit.head_m / unit.nominal_head_m``
#: (sim/kernel.py: ``tables``, ``comb``, ``cam``). Every other unit key may differ per lane.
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
                             f'(sim.runner.BATCH_KEYS: {", ".join(BATCH_KEYS)})')
    models = [UnitModel(r.unit) for r in requests]
    first = models[0]
    n = len(requests)
    plant = KaplanPlant.from_params(PlantParams.from_unit([r.unit for r in requests]), n,
                                    first.characteristic, first.head_ratio, first.combination,
                                    DT)
    governor = FcrGovernor.from_params(GovernorParams.from_requests(requests, models), n, DT)
    return governor, plant, models


class _Progress:
    """A small progress bar on stderr, shown for runs longer than a few seconds on a TTY."""

    def __init__(self, total, label, enabled):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.monotonic()
        self.shown = -1

    def update(self, k):
        if not self.enabled or time.monotonic() - self.start < 2.0:
            return
        pct = int(100 * k / self.total)
        if pct != self.shown:
            self.shown = pct
            bar = '#' * (pct // 4)
            sys.stderr.write(f'\r{self.label} [{bar:<25}] {pct:3d} %')
            sys.stderr.flush()

    def close(self):
        if self.enabled and self.shown >= 0:
            sys.stderr.write('\n')


def simulate(requests, progress=True, label='simulating', record=None):
    """
    Run one or more requests as lanes of one batch; returns a list of :class:`RunResult`.

    Deterministic: the same requests give bit-identical results, and a lane's result does
    not depend on which other lanes run beside it. ``record`` (names from ``SIGNALS``) keeps
    only those signals in the results; the others are not stored at all, which saves memory
    for many long lanes (default: all). The whole run is one compiled loop per chunk of
    ticks (sim/kernel.py); each lane runs to its own length.
    """
    if not isinstance(requests, (list, tuple)):
        requests = [requests]
    keep = SIGNALS if record is None else tuple(record)
    unknown = [name for name in keep if name not in SIGNALS]
    if unknown:
        raise ValueError(f'record: unknown signal(s) {", ".join(unknown)} '
                         f'(expected some of {", ".join(SIGNALS)})')
    governor, plant, models = build_lanes(requests)
    lengths = [len(r.signal.f) for r in requests]
    steps = max(lengths)
    # ``progress`` may be a callable ``progress(done_steps, total_steps)`` (prequal's report).
    report = progress if callable(progress) else None
    bar = _Progress(steps, label, progress and report is None)

    def tick_progress(k):
        bar.update(k)
        if report is not None:
            report(k, steps)

    stored = [name for name in SIGNALS if name in keep]
    buf, slot, starts = Lockstep(governor, plant).run_signals(
        [r.signal.f for r in requests], stored, tick_progress)
    bar.close()
    if report is not None:
        report(steps, steps)
    results = []
    for i, (r, m) in enumerate(zip(requests, models)):
        length, a = lengths[i], int(starts[i])
        signals = {name: buf[slot[SIGNALS.index(name)], a:a + length] for name in keep}
        for name in ('performance_up', 'performance_down'):
            if name in signals:
                signals[name] = signals[name].astype(bool)
        results.append(RunResult(np.arange(length) * DT, signals, r.metadata(m)))
    return results
