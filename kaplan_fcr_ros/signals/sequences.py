"""
Test frequency sequences (docs/requirements.md) as small pure generators over edition data.

Each generator returns a :class:`~kaplan_fcr_ros.signals.signal.Signal` (defined in
``signals/signal.py``, importable from here as before): the 100 Hz time base, the frequency and
the event times the evaluation needs (hold windows, ramp starts and ends, sine timing). Which
generator a test uses is in its kind's record (:mod:`kaplan_fcr_ros.kinds`).
"""

import numpy as np

from .. import DT, F_NOMINAL
from .editions import DEFAULT_EDITION, load_edition
from .signal import Signal

__all__ = ['Signal', 'fcr_n_step', 'fcr_d_ramp', 'sine', 'sine_periods']


def _time_base(duration_s):
    n = int(round(duration_s / DT))
    return np.arange(n) * DT


def fcr_n_step(edition=DEFAULT_EDITION, endurance=False):
    """The FCR-N step sequence (Requirement 1), with 15-minute holds when ``endurance``."""
    holds = load_edition(edition)['sequences']['fcr_n_step']['holds']
    windows, start = {}, 0.0
    for hold in holds:
        duration = hold.get('endurance_s', hold['duration_s']) if endurance \
            else hold['duration_s']
        windows[hold['label']] = (start, start + duration, float(hold['f_hz']))
        start += duration
    t = _time_base(start)
    f = np.empty_like(t)
    for begin, end, f_hz in windows.values():
        f[(t >= begin - DT / 2) & (t < end - DT / 2)] = f_hz
    return Signal(t, f, {'kind': 'step', 'windows': windows, 'endurance': endurance})


def fcr_d_ramp(direction, edition=DEFAULT_EDITION, endurance=False, combination=False):
    """
    The FCR-D ramp sequence for ``direction`` ``up`` or ``down``.

    Ramps 7 and 8 (FCR-N + FCR-D combination) are included only when ``combination``.
    Down mirrors the up frequencies about 50 Hz.
    """
    if direction not in ('up', 'down'):
        raise ValueError(f'direction: expected up or down, got {direction!r}')
    seq = load_edition(edition)['sequences']['fcr_d_ramp']
    sign = 1.0 if direction == 'up' else -1.0

    def mirror(f_up):
        return F_NOMINAL - sign * (F_NOMINAL - f_up)

    ramps, shift = [], 0.0
    level = mirror(seq['start_hz'])
    points = [(0.0, level)]
    for ramp in seq['ramps']:
        if ramp.get('combination') and not combination:
            continue
        start = ramp['start_s'] + shift
        target = mirror(ramp['target_hz'])
        end = start + abs(target - level) / ramp['rate_hz_s']
        points += [(start, level), (end, target)]
        ramps.append({'ramp': ramp['ramp'], 'start_s': start, 'end_s': end,
                      'from_hz': level, 'target_hz': target, 'rate_hz_s': ramp['rate_hz_s']})
        level = target
        if endurance:
            shift += ramp.get('hold_extra_endurance_s', 0.0)
    end_s = (seq['end_s'] if combination else seq['end_without_combination_s']) + shift
    for this, after in zip(ramps, ramps[1:] + [None]):
        this['hold_until_s'] = after['start_s'] if after else end_s
    t = _time_base(end_s)
    times, values = zip(*points, (end_s, level))
    f = np.interp(t, times, values)
    return Signal(t, f, {'kind': 'ramp', 'direction': direction, 'ramps': ramps,
                         'endurance': endurance, 'combination': combination})


def sine_periods(edition=DEFAULT_EDITION):
    """The sine-test period table: list of dicts with period_s, stationary, total."""
    return list(load_edition(edition)['sequences']['sine']['periods'])


def sine(product, period_s, edition=DEFAULT_EDITION, periods=None):
    """
    A sine test: ``centre + amplitude * sin(2 pi t / T)`` for the recommended number of periods
    (or ``periods``), starting at the centre frequency.
    """
    data = load_edition(edition)['sequences']['sine']
    table = {row['period_s']: row for row in data['periods']}
    row = table.get(period_s, {'period_s': period_s, 'stationary': 5, 'total': 7})
    total = int(periods or row['total'])
    stationary = min(int(row['stationary']), total)
    centre = float(data['centre_hz'][product])
    amplitude = float(data['amplitude_hz'])
    t = _time_base(total * period_s)
    f = centre + amplitude * np.sin(2.0 * np.pi * t / period_s)
    return Signal(t, f, {'kind': 'sine', 'product': product, 'period_s': float(period_s),
                         'centre_hz': centre, 'amplitude_hz': amplitude, 'periods': total,
                         'stationary_periods': stationary,
                         'stationary_start_s': (total - stationary) * period_s})

