"""Small helpers on sampled series: windows, values at times, integrals, data checks."""

import numpy as np


class NotEvaluable(ValueError):
    """The data cannot answer the requirement (gap, NaN, too short, wrong sequence)."""


def check_series(t, *values, names=('f', 'P'), max_gap_s=1.0):
    """Validate sampled arrays: same length, increasing time, no NaN, no long gap."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 10:
        raise NotEvaluable(f'time: expected at least 10 samples, got {len(t)}')
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        raise NotEvaluable(f'time: not increasing at sample {i} (t = {t[i]:.3f} s)')
    gaps = np.diff(t)
    if gaps.max() > max_gap_s:
        i = int(np.argmax(gaps))
        raise NotEvaluable(f'time: gap of {gaps[i]:.2f} s at t = {t[i]:.2f} s (expected at '
                           f'most {max_gap_s} s between samples)')
    out = [t]
    for name, v in zip(names, values):
        v = np.asarray(v, dtype=float)
        if v.shape != t.shape:
            raise NotEvaluable(f'{name}: {v.shape[0]} samples, time has {t.shape[0]}')
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            raise NotEvaluable(f'{name}: {int(bad.sum())} samples are NaN or missing (first at'
                               f' t = {t[i]:.2f} s)')
        out.append(v)
    return out


def sample_interval(t):
    """The typical sample interval of ``t`` (s): the median spacing."""
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def coverage_slack(t):
    """
    How far a window may reach past the first or last record and still count as covered:
    one sample interval (a record stands for the interval up to the next one), so 0.01 s at
    100 Hz and 0.2 s at 5 Hz, plus a rounding allowance of 1 microsecond.
    """
    return sample_interval(t) + 1e-6


def window_mean(t, y, end_s, length_s, slack=None):
    """
    Mean of ``y`` over ``[end - length, end)``; NotEvaluable if the data do not cover it
    (within one sample interval at either end, see :func:`coverage_slack`; ``slack``: that
    value when the caller already has it).
    """
    start = end_s - length_s
    slack = coverage_slack(t) if slack is None else slack
    if t[0] > start + slack or t[-1] < end_s - slack:
        raise NotEvaluable(f'window {start:.1f}-{end_s:.1f} s: data cover only '
                           f'{t[0]:.1f}-{t[-1]:.1f} s')
    mask = (t >= start - 1e-9) & (t < end_s - 1e-9)
    if not mask.any():
        raise NotEvaluable(f'window {start:.1f}-{end_s:.1f} s: no samples')
    return float(y[mask].mean())


def value_at(t, y, time_s):
    """Linear interpolation of ``y`` at ``time_s`` (NotEvaluable outside the data)."""
    if not t[0] - 1e-9 <= time_s <= t[-1] + 1e-9:
        raise NotEvaluable(f'time {time_s:.2f} s: outside the data ({t[0]:.1f}-{t[-1]:.1f} s)')
    return float(np.interp(time_s, t, y))


def integral(t, y, start_s, end_s):
    """Trapezoidal integral of ``y`` over ``[start, end]``, end points interpolated."""
    if t[0] > start_s + 1e-9 or t[-1] < end_s - 1e-9:
        raise NotEvaluable(f'integral {start_s:.1f}-{end_s:.1f} s: outside the data')
    inside = (t > start_s) & (t < end_s)
    tt = np.concatenate([[start_s], t[inside], [end_s]])
    yy = np.concatenate([[np.interp(start_s, t, y)], y[inside], [np.interp(end_s, t, y)]])
    return float(np.trapezoid(yy, tt))


def running_integral(t, y, start_s, end_s):
    """``(times, cumulative integral from start)`` over ``[start, end]`` (trapezoid)."""
    inside = (t > start_s) & (t <= end_s)
    tt = np.concatenate([[start_s], t[inside]])
    yy = np.concatenate([[np.interp(start_s, t, y)], y[inside]])
    steps = 0.5 * (yy[1:] + yy[:-1]) * np.diff(tt)
    return tt, np.concatenate([[0.0], np.cumsum(steps)])


def meta_capacity(meta):
    """``dP_theo`` (MW) from a run's metadata; NotEvaluable when missing or not positive."""
    capacity = meta.get('capacity_mw')
    if capacity is None or not np.isfinite(capacity) or capacity <= 0:
        raise NotEvaluable(f'capacity_mw: {capacity!r}, expected dP_theo > 0 MW '
                           '(give --capacity for field data)')
    return float(capacity)
