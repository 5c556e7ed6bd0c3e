"""
The real-time pairing rule, in one place: sample i of every per-tick topic of a real-time run
belongs to tick i (stamps are arrival times). ``score`` of a bag and the live evaluator score
what it pairs (evaluation/recordings.py), and ``export-csv`` writes it (bag/tso_csv.py).
"""

import numpy as np

from ..topics import PLANT_SIGNAL_KEYS, TOPIC_OF_SIGNAL


def pair_by_count(series, ticks_run=None, plant_skip=0):
    """
    Real time: sample i of every per-tick topic belongs to tick i (stamps are arrival
    times), the rule the live evaluator and ``score`` of the bag share.

    ``series`` maps signal keys to their samples in arrival order. ``plant_skip``: plant
    ticks that ran before the first frequency (``plant_ticks_before_run``); that many first
    samples of every plant output are not the run's and are dropped. Scored: the first ``n``
    ticks, ``n`` the smaller count of frequency and power, and at most ``ticks_run``, the
    plant's ticks by the end of the run (``plant_ticks``, less ``plant_skip``; the plant keeps
    ticking after it, so what a reader holds beyond it depends on when it stopped listening).
    A topic with at least ``n`` samples is cut to ``n``; an optional one with fewer is left
    out, with a note. Returns ``(n, signals, notes)``.
    """
    notes = []
    if plant_skip:
        series = {k: (v[plant_skip:] if k in PLANT_SIGNAL_KEYS else v)
                  for k, v in series.items()}
        notes.append(f'real time: the plant ran {plant_skip} tick(s) before the first '
                     'frequency (the governor published before the run); their outputs are '
                     'not scored')
        if ticks_run is not None:
            ticks_run = max(0, ticks_run - plant_skip)
    n_freq = len(series['frequency'])
    n_power = len(series['power_mw']) if 'power_mw' in series else n_freq
    target = n_freq if ticks_run is None else min(n_freq, ticks_run)
    n = min(target, n_power)
    if n_power < target:
        notes.append(f'{TOPIC_OF_SIGNAL["power_mw"].name}: {n_power} samples, frequency has '
                     f'{n_freq}; scoring the first {n} (real time: paired by index; samples '
                     'lost or the run cut short)')
    signals = {}
    for key, values in series.items():
        if len(values) >= n:
            arr = np.asarray(values[:n])
            signals[key] = arr.astype(bool) if key.startswith('performance') else arr
        elif len(values):
            notes.append(f'{TOPIC_OF_SIGNAL[key].name}: {len(values)} messages for {n} '
                         'scored ticks (expected one per tick): not scored')
    return n, signals, notes
