"""
Find a test sequence's event times in recorded frequency (field data, imported CSV).

Simulated bags carry their event times in ``run/metadata``; measured data do not, and their
holds may be stretched (endurance, waiting for mode shift to unblock). Each transition of the
nominal sequence is found in order: the first time after the previous one at which the
smoothed frequency has left the previous level by half the step toward the next (a ramp's
start is then placed back along its rate). Every hold is checked against its nominal level;
a sequence that does not match the named test raises NotEvaluable naming the hold.
"""

import numpy as np

from .. import F_NOMINAL
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..signals.sequences import fcr_d_ramp, fcr_n_step
from .series import NotEvaluable

LEVEL_TOLERANCE_HZ = 0.015


def _smooth(t, f, seconds=0.5):
    dt = float(np.median(np.diff(t)))
    half = int(round(seconds / dt / 2))
    if half < 1:
        return f
    n = 2 * half + 1  # odd, centred: no time shift on a ramp
    padded = np.concatenate([np.full(half, f[0]), f, np.full(half, f[-1])])
    return np.convolve(padded, np.ones(n) / n, mode='valid')


def _crossing(t, fs, after_s, level, target):
    """Time (interpolated between samples) at which ``fs`` passes half-way to ``target``."""
    threshold = level + 0.5 * (target - level)
    beyond = (fs - threshold) * np.sign(target - level) > 0
    idx = np.flatnonzero(beyond & (t > after_s))
    if not len(idx):
        return None
    i = int(idx[0])
    if i == 0 or fs[i] == fs[i - 1]:
        return float(t[i])
    share = (threshold - fs[i - 1]) / (fs[i] - fs[i - 1])
    return float(t[i - 1] + min(max(share, 0.0), 1.0) * (t[i] - t[i - 1]))


def _check_level(t, f, start, end, expected, label, test):
    mask = (t >= start + 0.6 * (end - start)) & (t < end)
    if not mask.any():
        raise NotEvaluable(f'{test}: hold {label} ({start:.1f}-{end:.1f} s) holds no samples')
    level = float(np.median(f[mask]))
    if abs(level - expected) > LEVEL_TOLERANCE_HZ:
        raise NotEvaluable(f'{test}: hold {label} at {level:.3f} Hz, expected {expected:.3f} Hz '
                           '(the recorded sequence does not match the named test)')


def detect_step_windows(t, f, edition=DEFAULT_EDITION):
    """Hold windows ``label -> (start_s, end_s, f_hz)`` of an FCR-N step test in data."""
    nominal = fcr_n_step(edition).events['windows']
    labels = list(nominal)
    fs = _smooth(t, f)
    times = [float(t[0])]
    for prev, nxt in zip(labels, labels[1:]):
        crossing = _crossing(t, fs, times[-1] + 1.0, nominal[prev][2], nominal[nxt][2])
        if crossing is None:
            raise NotEvaluable(f'fcr-n-step: no step from {nominal[prev][2]} to '
                               f'{nominal[nxt][2]} Hz found after t = {times[-1]:.1f} s')
        times.append(crossing)
    times.append(float(t[-1]))  # the last hold ends with the last record
    windows = {label: (times[i], times[i + 1], nominal[label][2])
               for i, label in enumerate(labels)}
    for label, (start, end, level) in windows.items():
        _check_level(t, f, start, end, level, label, 'fcr-n-step')
    return windows


def detect_ramp_events(t, f, direction, edition=DEFAULT_EDITION):
    """Ramp events (as :func:`~kaplan_fcr_ros.signals.sequences.fcr_d_ramp`) found in data."""
    sign = 1.0 if direction == 'up' else -1.0
    nominal = fcr_d_ramp(direction, edition, combination=True).events['ramps']
    fs = _smooth(t, f)
    level = F_NOMINAL - sign * 0.1
    found, after = [], float(t[0])
    for ramp in nominal:
        crossing = _crossing(t, fs, after + 0.5, level, ramp['target_hz'])
        if crossing is None:
            if ramp['ramp'] >= 7:
                break  # no combination ramps in this test
            raise NotEvaluable(f'fcr-d-{direction}-ramp: ramp {ramp["ramp"]} to '
                               f'{ramp["target_hz"]:.2f} Hz not found after t = {after:.1f} s')
        half = 0.5 * abs(ramp['target_hz'] - level) / ramp['rate_hz_s']
        start = crossing - half
        end = start + 2 * half
        found.append(dict(ramp, start_s=start, end_s=end, from_hz=level))
        level, after = ramp['target_hz'], end
    end_of_data = float(t[-1])
    for this, nxt in zip(found, found[1:] + [None]):
        this['hold_until_s'] = nxt['start_s'] if nxt else end_of_data
        _check_level(t, f, this['end_s'], this['hold_until_s'], this['target_hz'],
                     f'after ramp {this["ramp"]}', f'fcr-d-{direction}-ramp')
    return found


def endurance_of(meta, edition=DEFAULT_EDITION):
    """
    Whether a run is the endurance variant: ``meta['endurance']`` when it says, else from
    the event times of its frequency (field logs carry no such flag). None when the events
    do not tell.
    """
    if isinstance(meta.get('endurance'), bool):
        return meta['endurance']
    events = meta.get('events') or {}
    if isinstance(events.get('endurance'), bool):
        return events['endurance']
    data = edition if isinstance(edition, dict) else load_edition(edition)
    windows = events.get('windows')
    if isinstance(windows, dict) and windows.get('P_ss1'):
        start, end = windows['P_ss1'][:2]
        holds = {h['label']: h for h in data['sequences']['fcr_n_step']['holds']}
        hold = holds.get('P_ss1', {})
        normal, longer = hold.get('duration_s', 300), hold.get('endurance_s', 900)
        return bool(end - start > 0.5 * (normal + longer))
    ramps = events.get('ramps')
    if isinstance(ramps, list):
        table = {r['ramp']: r for r in data['sequences']['fcr_d_ramp']['ramps']}
        found = {r.get('ramp'): r for r in ramps if isinstance(r, dict)}
        if 3 in found and 4 in found and 3 in table and 4 in table:
            normal = table[4]['start_s'] - table[3]['start_s']
            extra = table[3].get('hold_extra_endurance_s', 600)
            return bool(found[4]['start_s'] - found[3]['start_s'] > normal + 0.5 * extra)
    return None
