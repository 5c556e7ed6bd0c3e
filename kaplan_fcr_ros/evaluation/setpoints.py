"""
The governor's setpoints judged against the run: the contract's range, the start, a response.

Three rules, checked on the GV setpoints a governor published in one run (in the order
published), the same for a live run, ``score`` of its bag and an in-process run:

- **Range.** A setpoint is a GV opening from 0 to 1 pu (docs/governor.md); one outside
  ``[-SETPOINT_RANGE_TOLERANCE_PU, 1 + SETPOINT_RANGE_TOLERANCE_PU]`` makes the run not
  evaluable, naming the first such setpoint, its tick and value (the servo's end stops would
  otherwise hide it in the physics).
- **Start.** The plant starts in the steady state of the run's operating point (the setpoint
  the model governor gives at the first frequency of the signal: ``expected_pu``, in the run's
  metadata ``start``). Every setpoint of the start window (the ticks before the test signal's
  frequency first moves more than ``START_FREQUENCY_BAND_HZ`` from its first value, at most
  ``START_WINDOW_MAX_S``, at least one tick) must lie within
  ``EvaluationSettings.start_setpoint_tolerance_pu`` of it: a governor that starts elsewhere
  (a PLC whose register still holds 0.0, one ramping in) or drifts while the frequency holds
  would turn the plant away from the point the test assumes, and its scores would not be the
  unit's.
- **Response.** A test signal demands activation: a governor whose setpoint never moves more
  than ``EvaluationSettings.response_min_setpoint_pu`` from its first value over the whole run
  did not respond (a PLC left in local mode) and is named so, instead of scored as a unit
  with no response. Replay runs (grid frequency) demand nothing in particular, nor does a
  run cut before its frequency first moved (``--stop``): they are not judged on it.

:func:`setpoint_record` makes the figures (``meta['setpoints']``); :func:`check_setpoints`
judges them in ``score_run``.
"""

import math

import numpy as np

from .. import DT
from .series import NotEvaluable
from .settle import settle_ticks

#: How far outside 0..1 pu a setpoint may lie (rounding only: the contract's range is 0..1).
SETPOINT_RANGE_TOLERANCE_PU = 1e-6
#: The start window ends when the frequency first leaves its first value by more than this.
START_FREQUENCY_BAND_HZ = 0.01
#: ... and is at most this long (s): long enough to see a governor drift while it holds.
START_WINDOW_MAX_S = 10.0
#: Kinds whose test signal demands a response (replay runs are not judged on it).
RESPONSE_KINDS = ('step', 'ramp', 'sine')


def start_window_ticks(frequency):
    """The ticks of the start window of a frequency signal (see the module's doc)."""
    return start_window(frequency)[1]


def start_window(frequency, first=0):
    """``(first tick, end tick)`` of the start window of a frequency signal from tick
    ``first`` (the end of a settle phase's steady window's start; 0 without one): until the
    frequency first moves, at most ``START_WINDOW_MAX_S`` and at least one tick."""
    f = np.asarray(frequency, dtype=float)
    if not len(f):
        return 0, 0
    first = min(int(first), len(f) - 1)
    moved = np.flatnonzero(np.abs(f - f[0]) > START_FREQUENCY_BAND_HZ)
    end = int(moved[0]) if len(moved) else len(f)
    return first, max(first + 1, min(end, first + int(round(START_WINDOW_MAX_S / DT))))


def setpoint_record(setpoints, frequency, meta):
    """
    The figures of the three rules for one run: ``setpoints`` in the order published (pu),
    ``frequency`` the run's frequency per tick (Hz), ``meta`` its metadata (``start``:
    ``expected_pu``; ``kind``). None when there are no setpoints to judge.
    """
    u = np.asarray(setpoints, dtype=float)
    if not len(u):
        return None
    record = {'schema': 1, 'count': int(len(u))}
    finite = np.isfinite(u)
    bad = np.flatnonzero(~finite | (u < -SETPOINT_RANGE_TOLERANCE_PU)
                         | (u > 1.0 + SETPOINT_RANGE_TOLERANCE_PU))
    record['range'] = {'min_pu': _num(np.min(u[finite])) if finite.any() else None,
                       'max_pu': _num(np.max(u[finite])) if finite.any() else None,
                       'outside': int(len(bad)),
                       'first_outside_tick': int(bad[0]) if len(bad) else None,
                       'first_outside_pu': _num(u[bad[0]]) if len(bad) else None}
    start = (meta.get('start') or {}) if isinstance(meta, dict) else {}
    expected = start.get('expected_pu')
    if isinstance(expected, (int, float)) and math.isfinite(expected):
        # With a settle phase, the window starts at its steady window: the governor may use
        # the phase to get to the operating point (evaluation/settle.py).
        n_settle, n_steady = settle_ticks(meta)
        first, end = start_window(frequency, n_settle - n_steady)
        first, end = min(first, len(u) - 1), min(len(u), end)
        deviation = np.abs(u[first:end] - float(expected))
        worst = first + (int(np.nanargmax(deviation)) if np.isfinite(deviation).any() else 0)
        record['start'] = {'expected_pu': float(expected), 'window_ticks': int(end - first),
                           'first_tick': int(first), 'first_pu': _num(u[first]),
                           'worst_tick': worst, 'worst_pu': _num(u[worst]),
                           'max_deviation_pu': _num(abs(u[worst] - float(expected)))}
    f = np.asarray(frequency, dtype=float)
    demanded = bool(len(f)) and bool(np.nanmax(np.abs(f - f[0])) > START_FREQUENCY_BAND_HZ)
    if isinstance(meta, dict) and meta.get('kind') in RESPONSE_KINDS and finite.any() \
            and demanded:
        moved = np.abs(u[finite] - u[finite][0])
        record['response'] = {'max_movement_pu': _num(np.max(moved))}
    return record


def run_setpoint_count(ticks, plant_timing=None):
    """
    How many of the setpoints a reader received belong to the run itself: stepped (no
    ``plant_timing``), one per tick, the first ``ticks``; real time, those the plant had
    received by its last tick (``plant/timing``'s ``used``: the setpoint index each plant tick
    ran with; a governor publishes on after the run's end, and those are not the run's).
    None: all of them (a real-time run without the plant's record). A live evaluator and
    ``score`` of the bag cut at the same place.
    """
    if isinstance(plant_timing, dict):
        used = [i for i in (plant_timing.get('used') or []) if isinstance(i, int) and i >= 0]
        return max(used) + 1 if used else None
    return None if ticks is None else int(ticks)


def run_setpoints(setpoints, ticks, plant_timing=None):
    """The run's own setpoints of all received (:func:`run_setpoint_count`)."""
    n = run_setpoint_count(ticks, plant_timing)
    return setpoints if n is None else setpoints[:n]  # a list or an array, not copied


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def check_setpoints(result, meta, settings, partial=False, _signals=None):
    """
    Judge ``meta['setpoints']`` (:func:`setpoint_record`): its figures, with the limits and
    ``within_limits``, go to ``result.setpoints``; NotEvaluable names every rule broken.
    A run without the record (a field log, a bag of a bench that did not record setpoints)
    is not judged; the response, not in a ``partial`` result (a run still going).
    """
    record = meta.get('setpoints')
    if not isinstance(record, dict):
        return
    name = (meta.get('governor') or {}).get('name') or 'the governor'
    figures = {k: dict(v) for k, v in record.items() if isinstance(v, dict)}
    figures['count'] = record.get('count')
    problems = []
    rng = figures.get('range') or {}
    if rng.get('outside'):
        k = rng['first_outside_tick']
        value = rng['first_outside_pu']
        problems.append(
            f'{name} published {rng["outside"]} setpoint(s) outside 0..1 pu, the first '
            f'{"NaN or inf" if value is None else f"{value:.6g} pu"} at setpoint {k} '
            f'(t = {k * DT:.2f} s): a setpoint is a GV opening from 0 to 1 pu')
    rng['tolerance_pu'] = SETPOINT_RANGE_TOLERANCE_PU
    start = figures.get('start')
    if start is not None:
        tol = settings.start_setpoint_tolerance_pu
        start['tolerance_pu'] = tol
        start['within_limits'] = bool(start['max_deviation_pu'] is not None
                                      and start['max_deviation_pu'] <= tol)
        if not start['within_limits']:
            k = start['worst_tick']
            moving = abs((start['first_pu'] or 0.0) - start['expected_pu']) <= tol
            problems.append(
                f'{name} did not start at the operating point: setpoint '
                f'{_pu(start["worst_pu"])} at t = {k * DT:.2f} s (setpoint {k}), the '
                f'operating point\'s {start["expected_pu"]:.4f} pu (at most {tol:g} pu off '
                f'while the frequency holds, {_window(start)}); '
                + ('it started there and moved while the frequency held'
                   if moving else f'its first setpoint was {_pu(start["first_pu"])}')
                + ': the governor must start from the operating point it is handed '
                '(run/operating_point, or the PLC\'s set-up registers)')
    response = figures.get('response')
    if partial:  # a run still going may not have reached its first event yet
        figures.pop('response', None)
    elif response is not None:
        least = settings.response_min_setpoint_pu
        response['min_movement_pu'] = least
        response['responded'] = bool((response['max_movement_pu'] or 0.0) > least)
        if not response['responded']:
            problems.append(
                f'{name} did not respond to the test signal: its setpoint moved at most '
                f'{response["max_movement_pu"] or 0.0:.2g} pu over the run (more than '
                f'{least:g} pu expected; a governor in local mode, or not fed the frequency?)')
    figures['within_limits'] = not problems
    result.setpoints = figures
    if problems:
        raise NotEvaluable('; '.join(problems))


def _window(start):
    first = start.get('first_tick') or 0
    span = start['window_ticks'] * DT
    if not first:
        return f'the first {span:.2f} s'
    return f'the {span:.2f} s from t = {first * DT:.2f} s, the end of the settle phase on'


def _pu(value):
    return 'NaN or inf' if value is None else f'{value:.4f} pu'
