"""
Recorded tests as fit cases: the frequency to replay through the model (on the 10 ms grid),
the measured power at the log's own sample times, the test and the operating point.

Where the operating point comes from (recorded in ``FitLog.op_source``):

* a bag: its ``run/metadata`` test and operating point (never its unit: the fit starts from
  the unit it is given); options only for a bag that records no operating point;
* a TSO CSV: the test from the file name (or ``test``), the droop(s) from the caller, and the
  load setpoint ``Y0`` from the first ``ContSetP`` (else ``GuideVane``) sample, less the
  governor's steady-state output at the first frequency sample (the log is taken to start in
  steady state, as every simulated run does); ``load`` overrides it;
* ``test`` names the test of a CSV whose name does not say it.

Frequency reconstruction: linear interpolation between samples, except that a jump (a change
over one sample interval of more than 0.02 Hz and three times the neighbouring changes: a step
of the test signal) is placed at the first sample that shows the new value. Test signals are
steps, ramps and sines; a step between two samples is thus timed to within one interval.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import DT
from ..errors import InputError
from ..kinds import names_a_set
from ..model.governor import band_errors
from ..model.unit import OperatingPoint, UnitModel
from ..signals.catalog import parse_test
from ..signals.sequences import Signal
from ..sim.runner import operating_point_for
from ..signals.editions import DEFAULT_EDITION

#: A frequency change over one sample larger than this (Hz) may be a step.
JUMP_HZ = 0.02
#: TSO CSV position columns (in %) and the model signal each is compared with.
POSITION_COLUMNS = {'GuideVane': 'gv_position', 'BladeAng': 'runner_angle'}


@dataclass
class FitLog:
    """One recorded test, ready to be simulated and compared."""

    name: str
    path: Path
    test: object  # TestSpec
    op: OperatingPoint
    signal: Signal  # frequency on the 10 ms grid from the first sample
    t: np.ndarray  # measured sample times (s from the first sample)
    power_mw: np.ndarray  # measured power at t
    edition: str = DEFAULT_EDITION
    op_source: str = ''
    frequency_raw: tuple = field(default_factory=tuple)  # (t, f) as recorded
    #: Measured servo positions at ``t`` (pu), where the log has them: ``gv_position`` (a
    #: CSV's ``GuideVane``, a bag's plant/gv_position) and ``runner_angle`` (``BladeAng``,
    #: plant/runner_angle). The fit compares them with the model's like the power.
    positions: dict = field(default_factory=dict)

    def channels(self):
        """``{signal: measured values at t}``: power first, then the positions."""
        return {'power_mw': self.power_mw, **self.positions}

    @property
    def rate_hz(self):
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def duration_s(self):
        return float(self.t[-1] - self.t[0])

    def to_dict(self):
        return {'name': self.name, 'path': str(self.path), 'test': self.test.name,
                'kind': self.test.kind, 'product': self.test.product,
                'period_s': self.test.period_s or None, 'edition': self.edition,
                'operating_point': self.op.to_dict(), 'operating_point_source': self.op_source,
                'samples': int(len(self.t)), 'rate_hz': round(self.rate_hz, 3),
                'duration_s': round(self.duration_s, 3), 'positions': sorted(self.positions)}


def reconstruct(t, f, source='log'):
    """The frequency ``(t, f)`` on the 10 ms grid from ``t[0]`` (time re-based to 0)."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    if t.ndim != 1 or t.shape != f.shape or len(t) < 3:
        raise InputError(f'{source}: expected at least three (time, frequency) samples, '
                         f'got {len(t)}')
    bad = ~(np.isfinite(t) & np.isfinite(f))
    if bad.any():
        raise InputError(f'{source}: frequency sample {int(np.argmax(bad)) + 1} is NaN or '
                         'blank; expected a value in every record')
    step = np.diff(t)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise InputError(f'{source}: time at sample {i + 1} ({t[i]:.3f} s) does not increase; '
                         'expected strictly increasing time stamps')
    if step.max() > 1.0 + 1e-9:
        i = int(np.argmax(step))
        raise InputError(f'{source}: gap of {step[i]:.3f} s after t = {t[i] - t[0]:.3f} s; '
                         'expected at most 1 s between samples')
    t = t - t[0]
    n = int(np.floor(t[-1] / DT + 1e-9)) + 1
    grid = np.arange(n) * DT
    out = np.interp(grid, t, f)
    d = np.abs(np.diff(f))
    before = np.concatenate([[0.0], d[:-1]])
    after = np.concatenate([d[1:], [0.0]])
    jumps = np.flatnonzero((d > JUMP_HZ) & (d > 3.0 * np.maximum(before, after)))
    for j in jumps:  # the step between samples j and j + 1 is placed at sample j + 1
        inside = (grid > t[j] + 1e-9) & (grid < t[j + 1] - 1e-9)
        out[inside] = f[j]
    return grid, out


def steady_output(unit, op, f0):
    """The governor's steady-state GV output ``sum y`` (pu) at frequency ``f0``."""
    droop, enabled = UnitModel(unit).controller_droops(op)
    e = band_errors(np.array([f0]))[0]
    return float(np.sum(np.where(enabled, e / np.where(enabled, droop, 1.0), 0.0)))


def _operating_point(test, load, droop, fcr_n_droop, unit):
    try:
        return operating_point_for(test, load, droop, fcr_n_droop, unit)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _from_bag(path, unit, options):
    from ..bag.reader import read_bag
    from ..topics import FREQUENCY, GV_POSITION, POWER, RUNNER_ANGLE
    bag = read_bag(path)
    meta = bag.metadata
    if meta is None:
        raise InputError(f'bag {path}: holds no run/metadata (test and operating point); '
                         'import field data with `kaplan-fcr import-csv` or give a CSV')
    t, f = bag.series(FREQUENCY.name)
    tp, p = bag.series(POWER.name)
    test = parse_test(meta['test'])
    recorded = dict(meta.get('operating_point') or {})
    source = 'bag metadata'
    if 'load_gv' in recorded:
        op = OperatingPoint(**{k: recorded[k] for k in
                               ('load_gv', 'fcr_n_droop', 'fcr_d_droop', 'lfsm', 'mode_shift')
                               if k in recorded})
    else:  # e.g. a bag made by import-csv: no operating point recorded
        if options.get('load') is None or options.get('droop') is None:
            raise InputError(f'bag {path}: run/metadata has no operating_point.load_gv; give '
                             '--load and --droop')
        op = _operating_point(test, options['load'], options['droop'],
                              options.get('fcr_n_droop'), unit)
        source = 'options (--load, --droop): the bag records no operating point'
    common = min(len(t), len(tp))
    tp, p = tp[:common], np.asarray(p[:common], dtype=float)
    positions = {}
    for topic in (GV_POSITION, RUNNER_ANGLE):
        try:
            tx, x = bag.series(topic.name)
        except (KeyError, ValueError):
            continue
        if len(tx) >= 3 and np.isfinite(x).all():
            positions[topic.key] = np.interp(tp, tx, np.asarray(x, dtype=float))
    return test, op, (t[:common], f[:common]), tp, p, str(meta.get('edition', DEFAULT_EDITION)), \
        source, positions


def _csv_test(log, name):
    from ..evaluation.recordings import _test_from_name
    if name:
        text = name
        if names_a_set(name) and log.period_s:
            text = f'{name}:{log.period_s:g}'
        return parse_test(text)
    found = _test_from_name(log)
    if found is None and log.product == 'fcr-n' and 'normal' in log.test_type.lower():
        found = f'replay:{log.path}'
    if found is None:
        raise InputError(f'{log.path}: cannot tell the test from the file name (service '
                         f'{log.service!r}, test type {log.test_type!r}); give --test')
    return parse_test(found)


def _check_consistency(path, log, signals, test, options):
    """The field-log consistency checks of ``score`` (evaluation/consistency.py): a log that
    fails them is not fitted (InputError with the reason and the times)."""
    from ..evaluation.recordings import csv_metadata, field_log_consistency
    from ..evaluation.series import NotEvaluable
    if test.kind not in ('step', 'ramp'):
        meta = {'kind': test.kind, 'events': {}}
    else:
        try:
            meta = csv_metadata(log, log.t, signals, test.name, 1.0,
                                edition=str(options.get('edition') or DEFAULT_EDITION))
        except (NotEvaluable, ValueError):
            meta = {'kind': test.kind, 'events': {}}  # no events: only the interval checked
    reason = field_log_consistency(log, signals, meta)['not_evaluable']
    if reason:
        raise InputError(f'{path}: {reason}')


def _from_csv(path, unit, options):
    from ..bag.tso_csv import read_tso_csv
    from ..evaluation.recordings import csv_signals
    try:
        log = read_tso_csv(path)
        signals = csv_signals(log)
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from None
    test = _csv_test(log, options.get('test'))
    _check_consistency(path, log, signals, test, options)
    droop = options.get('droop')
    if droop is None:
        raise InputError(f'{path}: a CSV does not say the droop; give --droop EP (the tested '
                         "product's droop, 0.04 = 4 %)")
    f = np.asarray(signals['frequency'], dtype=float)
    p = np.asarray(signals['power_mw'], dtype=float)
    if not np.isfinite(p).all():
        i = int(np.argmax(~np.isfinite(p)))
        raise InputError(f'{path}, line {i + 2}, column InsAcPow: blank or not a number; '
                         'expected the active power in every record')
    load = options.get('load')
    if load is not None:
        source = '--load'
    else:
        column = None
        for name in ('ContSetP', 'GuideVane'):
            values = log.columns.get(name)
            if values is not None and np.isfinite(values[0]):
                column = name
                break
        if column is None:
            raise InputError(f'{path}: no ContSetP or GuideVane value in the first record to '
                             'find the load setpoint from; give --load Y0')
        trial = _operating_point(test, 0.5, droop, options.get('fcr_n_droop'), unit)
        gv0 = float(log.columns[column][0]) / 100.0
        load = gv0 - steady_output(unit, trial, f[0])
        if not 0.0 < load < 1.0:
            raise InputError(f'{path}, line 2, column {column}: {gv0 * 100:g} % gives a load '
                             f'setpoint of {load:g} pu; expected between 0 and 1 (% of opening)')
        source = f'first {column} sample ({gv0 * 100:.3f} %) less the droop response at ' \
                 f'{f[0]:.3f} Hz'
    op = _operating_point(test, float(load), droop, options.get('fcr_n_droop'), unit)
    positions = {}
    for name, key in POSITION_COLUMNS.items():
        values = log.columns.get(name)
        if values is not None and np.isfinite(values).all() \
                and log.units.get(name, '%') == '%':
            positions[key] = np.asarray(values, dtype=float) / 100.0
    edition = str(options.get('edition') or DEFAULT_EDITION)
    return test, op, (log.t, f), log.t, p, edition, source, positions


def load_log(path, unit, **options):
    """
    A :class:`FitLog` from a bag or a TSO CSV. ``options``: ``test``, ``load``, ``droop``,
    ``fcr_n_droop``, ``edition`` (see the module docstring for which apply where);
    ``positions=False`` leaves the GV and blade columns out.
    """
    from ..evaluation.recordings import is_bag
    path = Path(path)
    if not path.exists():
        raise InputError(f'{path}: no such file or bag')
    if path.suffix.lower() == '.csv':
        parts = _from_csv(path, unit, options)
    elif is_bag(path):
        parts = _from_bag(path, unit, options)
    else:
        raise InputError(f'{path}: expected a bag directory, an .mcap file or a TSO .csv')
    test, op, (tf, f), t, p, edition, source, positions = parts
    grid, values = reconstruct(tf, f, source=str(path))
    t = np.asarray(t, dtype=float) - float(tf[0])
    inside = (t >= -1e-9) & (t <= grid[-1] + 1e-9)
    signal = Signal(grid, values, {'kind': test.kind, 'source': str(path)})
    if not options.get('positions', True):
        positions = {}
    return FitLog(path.stem if path.suffix else path.name, path, test, op, signal, t[inside],
                  p[inside], edition, source, (np.asarray(tf) - tf[0], np.asarray(f)),
                  {k: v[inside] for k, v in positions.items()})


def expand_logs(paths):
    """Bags and CSV files named by ``paths`` (folders expanded)."""
    from ..evaluation.recordings import expand
    try:
        return expand(paths)
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from None
