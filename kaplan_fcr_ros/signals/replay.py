"""
Grid-frequency replay sources: a frequency series from a bag or a CSV, resampled to 100 Hz.

Resampling is linear interpolation onto the 10 ms grid starting at the first sample (a
recorded series of any rate, regular or not); gaps longer than ``max_gap_s`` are an error.
"""

from pathlib import Path

import numpy as np

from .. import DT
from ..topics import FREQUENCY
from .signal import Signal


def resample(t, f, max_gap_s=1.0, source='series'):
    """Resample a frequency series ``(t, f)`` to 100 Hz from ``t[0]``; time is re-based to 0."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(f, dtype=float)
    if t.shape != f.shape or t.ndim != 1 or len(t) < 2:
        raise ValueError(f'{source}: expected at least two (time, frequency) samples')
    good = np.isfinite(t) & np.isfinite(f)
    if not good.all():
        raise ValueError(f'{source}: {np.count_nonzero(~good)} samples are NaN or inf '
                         f'(first at index {int(np.argmin(good))})')
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{source}: time stamps must increase strictly '
                         f'(index {int(np.argmax(np.diff(t) <= 0)) + 1})')
    gaps = np.diff(t)
    if gaps.max() > max_gap_s:
        i = int(np.argmax(gaps))
        raise ValueError(f'{source}: gap of {gaps[i]:.3f} s at t = {t[i] - t[0]:.3f} s, '
                         f'expected at most {max_gap_s} s')
    if np.any((f < 45.0) | (f > 55.0)):
        raise ValueError(f'{source}: frequency outside 45-55 Hz (min {f.min():.3f}, max '
                         f'{f.max():.3f}): expected Hz')
    n = int(np.floor((t[-1] - t[0]) / DT + 1e-9)) + 1
    grid = np.arange(n) * DT
    return grid, np.interp(grid, t - t[0], f)


def load_frequency(path, topic=None):
    """
    Load a frequency series from a bag (topic ``fcr/frequency`` under any namespace, or
    ``topic``) or from a CSV (TSO format, ``GridFreq``/``ApplFreqSig`` column, or two columns
    time_s,frequency_hz), and resample it to 100 Hz.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f'replay source {path}: no such file or bag')
    if path.is_dir() or path.suffix == '.mcap':
        from ..bag.reader import read_bag
        bag = read_bag(path)
        name = topic or bag.find_topic(FREQUENCY.name)
        t, f = bag.series(name)
    else:
        from ..bag.tso_csv import read_frequency_csv
        t, f = read_frequency_csv(path)
    grid, values = resample(t, f, source=f'replay source {path}')
    return Signal(grid, values, {'kind': 'replay', 'source': str(path)})
