"""
The in-process loop: injector -> governor -> plant at 100 Hz, for one lane or a batch.

Tick ``k`` (time ``k * 10 ms``) follows the node graph's lockstep exactly
(docs/architecture.md): the injector emits ``f_k``; the governor answers with ``Y*_k`` using
the latest plant feedback it holds (the plant outputs of tick ``k - 1``, none at tick 0, where
the governor starts from its own steady state); the plant publishes
its outputs of tick ``k`` (Moore form: from state only) and then advances with ``Y*_k``.
Every run starts in steady state at its first frequency sample (docs/model.md, Simulation).

Lanes may be different tests, operating points and unit parameters; they share one turbine
characteristic and head. Shorter lanes hold their last frequency until the longest ends and
are then cut back to their own length.
"""

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .. import DT, __version__
from ..model.governor import FcrGovernor
from ..model.plant import KaplanPlant
from ..model.unit import OperatingPoint, UnitModel
from ..signals.catalog import parse_test
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..signals.sequences import build_signal
from ..topics import SIGNAL_KEYS
from ..unit_config import UnitConfig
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

    def capacity_mw(self, model=None):
        """``|dP_theo|`` of the tested product (MW); for replay, of FCR-N."""
        model = model or UnitModel(self.unit)
        droop = self.op.fcr_n_droop if self.test.product == 'fcr-n' else self.op.fcr_d_droop
        return model.capacity_mw(self.test.product, self.op.load_gv, droop,
                                 self.op.fcr_n_droop if self.test.product != 'fcr-n' else 0.0)

    def metadata(self, model=None, mode='in-process'):
        """The run's ``run/metadata`` record (JSON-serialisable; deterministic)."""
        model = model or UnitModel(self.unit)
        fcr_n_capacity = (model.capacity_mw('fcr-n', self.op.load_gv, self.op.fcr_n_droop)
                          if self.op.fcr_n_droop > 0 else None)
        return {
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


def operating_point_for(test, load, droop, fcr_n_droop=None, unit=None):
    """The operating point a test runs at (docs/requirements.md test rules)."""
    unit = unit or UnitConfig.load()
    mode_shift = unit.get('governor.mode_shift.enabled')
    if test.kind in ('step', 'replay') or (test.kind == 'sine' and test.product == 'fcr-n'):
        return OperatingPoint(load, fcr_n_droop=droop, mode_shift=False)
    if test.kind == 'sine':  # FCR-D sine: the other product off, mode shifting blocked
        return OperatingPoint(load, fcr_d_droop=droop, mode_shift=False)
    # FCR-D ramps: LFSM on; FCR-N beside it for the combination tests.
    return OperatingPoint(load, fcr_n_droop=fcr_n_droop or 0.0, fcr_d_droop=droop, lfsm=True,
                          mode_shift=mode_shift)


def make_request(test, load=0.6, droop=0.04, fcr_n_droop=None, unit=None,
                 edition=DEFAULT_EDITION, endurance=False):
    """Build a :class:`RunRequest` from command-line style arguments."""
    test = parse_test(test) if isinstance(test, str) else test
    unit = unit or UnitConfig.load()
    load_edition(edition)
    op = operating_point_for(test, load, droop, fcr_n_droop, unit)
    signal = build_signal(test, edition, endurance, combination=op.fcr_n_droop > 0)
    return RunRequest(unit, test, op, signal, str(edition), endurance)


def _stack(requests, key):
    return np.array([r.unit.get(key) for r in requests], dtype=float)


def build_lanes(requests):
    """Build the batched governor and plant for ``requests`` (shared characteristic)."""
    models = [UnitModel(r.unit) for r in requests]
    first = models[0]
    for r, m in zip(requests, models):
        if m.characteristic is not first.characteristic or m.head_ratio != first.head_ratio:
            raise ValueError(f'lanes: {r.test.name} uses characteristic {m.characteristic.source}'
                             f' at head ratio {m.head_ratio:g}; all lanes of a batch must share '
                             f'{first.characteristic.source} at {first.head_ratio:g}')
    n = len(requests)
    droops = np.array([m.controller_droops(r.op)[0] for r, m in zip(requests, models)])

    def servo(prefix):
        return {name: _stack(requests, f'{prefix}.{key}') for name, key in (
            ('time_constant_s', 'time_constant_s'), ('delay_s', 'delay_s'),
            ('backlash_pu', 'backlash_pu'), ('dead_band_pu', 'dead_band_pu'),
            ('rate_open_pu_s', 'rate_open_pu_s'), ('rate_close_pu_s', 'rate_close_pu_s'))}

    plant = KaplanPlant(
        n, first.characteristic, first.head_ratio, first.combination,
        _stack(requests, 'unit.rated_power_mw'), servo('guide_vane_servo'),
        servo('runner_servo'), _stack(requests, 'waterway.water_time_constant_s'),
        _stack(requests, 'waterway.compensation_time_constant_s'), DT)
    governor = FcrGovernor(
        n, [r.op.load_gv for r in requests], droops, droops > 0,
        _stack(requests, 'governor.stability.gain'),
        _stack(requests, 'governor.stability.feedback_time_s'),
        _stack(requests, 'governor.performance.gain'),
        _stack(requests, 'governor.performance.feedback_time_s'),
        [r.op.mode_shift for r in requests],
        _stack(requests, 'governor.mode_shift.threshold_hz'),
        _stack(requests, 'governor.mode_shift.max_on_s'),
        _stack(requests, 'governor.mode_shift.block_s'),
        [r.unit.get('governor.feedback') for r in requests],
        _stack(requests, 'governor.power_feedback_time_s'),
        first.cam_gv, first.cam_power_pu, DT)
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


def _scratch(steps, n):
    """A writable ``(steps, n)`` view of one row: every tick overwrites it (signals not kept)."""
    return np.lib.stride_tricks.as_strided(np.empty(n), shape=(steps, n),
                                           strides=(0, np.dtype(float).itemsize))


def simulate(requests, progress=True, label='simulating', record=None):
    """
    Run one or more requests as lanes of one batch; returns a list of :class:`RunResult`.

    Deterministic: the same requests give bit-identical results, and a lane's result does
    not depend on which other lanes run beside it. ``record`` (names from ``SIGNALS``) keeps
    only those signals in the results, which saves memory for many long lanes (default: all).
    """
    if not isinstance(requests, (list, tuple)):
        requests = [requests]
    keep = SIGNALS if record is None else tuple(record)
    unknown = [name for name in keep if name not in SIGNALS]
    if unknown:
        raise ValueError(f'record: unknown signal(s) {", ".join(unknown)} '
                         f'(expected some of {", ".join(SIGNALS)})')
    governor, plant, models = build_lanes(requests)
    n = len(requests)
    lengths = [len(r.signal.f) for r in requests]
    steps = max(lengths)
    freq = np.empty((steps, n))
    for i, r in enumerate(requests):
        freq[:lengths[i], i] = r.signal.f
        freq[lengths[i]:, i] = r.signal.f[-1]
    rec = {name: np.empty((steps, n)) if name in keep else _scratch(steps, n)
           for name in SIGNALS}
    # ``progress`` may be a callable ``progress(done_steps, total_steps)`` (prequal's report).
    report = progress if callable(progress) else None
    bar = _Progress(steps, label, progress and report is None)

    def tick_progress(k):
        bar.update(k)
        if report is not None:
            report(k, steps)

    Lockstep(governor, plant).run(freq, rec, tick_progress)
    bar.close()
    if report is not None:
        report(steps, steps)
    results = []
    for i, (r, m) in enumerate(zip(requests, models)):
        length = lengths[i]
        signals = {name: rec[name][:length, i].copy() for name in keep}
        for name in ('performance_up', 'performance_down'):
            if name in signals:
                signals[name] = signals[name].astype(bool)
        results.append(RunResult(np.arange(length) * DT, signals, r.metadata(m)))
    return results
