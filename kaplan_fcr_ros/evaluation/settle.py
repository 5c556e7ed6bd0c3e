"""
The settle phase of a run: before the test signal the bench holds its first frequency for
``settle_s`` seconds (the run option; ``prequal --governor`` gives every test one), as a
test engineer holds a real unit until it is steady before a step. The unit must be steady by
its end: over the last ``STEADY_WINDOW_S`` of it the GV position within ``GV_BAND_PU`` and the
power within ``POWER_BAND_SHARE`` of the unit's power at the operating point (at least
``POWER_BAND_MIN_MW``), peak to peak. A unit that is not makes the run not evaluable, naming
how far each moved; the figures (when the unit was steady from, where it settled) are the
result's ``settle``.

The settle phase is part of the run: it is recorded in the bag as the first ``settle_s`` of
every per-tick topic, the events of the test (holds, ramps, the sine's stationary part) come
that much later, and the start rule of the governor's setpoints (evaluation/setpoints.py)
looks at its last ``STEADY_WINDOW_S``, not at its first tick: a governor may take the settle
phase to get to the operating point, as long as it is there, steady, when the test starts.
Its length is fixed before the run (the bag, the live evaluator and ``score`` of the bag
must agree on where the test signal starts), so the bench holds it whole, steady early or
not.
"""

import math

import numpy as np

from .. import DT
from .series import NotEvaluable

#: The end of the settle phase over which the unit must be steady (s).
STEADY_WINDOW_S = 3.0
#: Steady: GV position peak to peak at most this (pu) ...
GV_BAND_PU = 0.002
#: ... and power peak to peak at most this share of the power at the operating point,
POWER_BAND_SHARE = 0.005
#: ... or this, whichever is larger (MW).
POWER_BAND_MIN_MW = 0.05
#: Where the unit settled: its mean over the phase's last this many seconds.
END_LEVEL_S = 0.1


def settle_spec(settle_s, meta):
    """The run metadata's ``settle``: the phase's length, frequency and the steadiness rule,
    its power band from the metadata's ``baseline_mw``."""
    baseline = meta.get('baseline_mw') or 0.0
    return {'settle_s': float(settle_s),
            'frequency_hz': (meta.get('start') or {}).get('frequency_hz'),
            'steady_window_s': min(STEADY_WINDOW_S, float(settle_s)),
            'gv_band_pu': GV_BAND_PU,
            'power_band_mw': max(POWER_BAND_MIN_MW, POWER_BAND_SHARE * abs(float(baseline)))}


def settle_ticks(meta):
    """``(ticks of the settle phase, ticks of its steady window)`` of a run's metadata;
    ``(0, 0)`` without one."""
    spec = meta.get('settle') if isinstance(meta, dict) else None
    if not isinstance(spec, dict) or not spec.get('settle_s'):
        return 0, 0
    n = int(round(float(spec['settle_s']) / DT))
    return n, min(n, int(round(float(spec.get('steady_window_s') or STEADY_WINDOW_S) / DT)))


def settle_record(power, gv_position, meta):
    """
    The settle phase's figures from the run's per-tick ``power`` (MW) and ``gv_position``
    (pu; None when not recorded): peak to peak over the steady window, where the unit
    settled (its means over the last ``END_LEVEL_S``) and ``steady_from_s``, the time from
    which both stayed within half their bands of those values up to the end of the phase.
    None without a phase.
    """
    n, window = settle_ticks(meta)
    if not n:
        return None
    spec = meta['settle']
    p = np.asarray(power if power is not None else [], dtype=float)[:n]
    record = dict(spec, ticks=n)
    if len(p) < n or window < 1:
        record['complete'] = False  # a run cut inside its settle phase
        return record
    record['complete'] = True
    series = [('power', p, float(spec['power_band_mw']), 'MW')]
    if gv_position is not None and len(gv_position) >= n:
        series.append(('gv', np.asarray(gv_position, dtype=float)[:n], float(spec['gv_band_pu']),
                       'pu'))
    first_steady = 0
    end = max(1, int(round(END_LEVEL_S / DT)))
    for name, values, band, unit in series:
        tail = values[n - window:]
        level = float(np.mean(values[n - min(end, window):]))  # where it is at the end
        record[f'{name}_{unit.lower()}'] = _num(level)
        record[f'{name}_ptp_{unit.lower()}'] = _num(np.ptp(tail))
        outside = np.flatnonzero(~(np.abs(values - level) <= band / 2))
        first_steady = max(first_steady, int(outside[-1]) + 1 if len(outside) else 0)
    record['steady_from_s'] = first_steady * DT
    return record


def check_settle(result, meta, power, gv_position):
    """Judge the settle phase (:func:`settle_record`): its figures go to ``result.settle``;
    NotEvaluable when the unit was not steady over the end of it."""
    record = settle_record(power, gv_position, meta)
    if record is None:
        return
    result.settle = record
    if not record['complete']:
        record['steady'] = None
        return  # a run cut inside its settle phase: nothing of the test to score anyway
    problems = []
    if record['power_ptp_mw'] is None or record['power_ptp_mw'] > record['power_band_mw']:
        problems.append(f'power moved {_fmt(record["power_ptp_mw"])} MW (at most '
                        f'{record["power_band_mw"]:.3g} MW)')
    if 'gv_ptp_pu' in record and (record['gv_ptp_pu'] is None or
                                  record['gv_ptp_pu'] > record['gv_band_pu']):
        problems.append(f'the GV position moved {_fmt(record["gv_ptp_pu"])} pu (at most '
                        f'{record["gv_band_pu"]:g} pu)')
    record['steady'] = not problems
    if problems:
        raise NotEvaluable(
            f'the unit was not steady at the end of the {record["settle_s"]:g} s settle phase: '
            f'in its last {record["steady_window_s"]:g} s ' + ' and '.join(problems)
            + ': the test signal started on a unit still moving')


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _fmt(value):
    return 'NaN' if value is None else f'{value:.4g}'


__all__ = ['STEADY_WINDOW_S', 'check_settle', 'settle_record', 'settle_spec', 'settle_ticks']
