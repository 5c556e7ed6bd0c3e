"""
Consistency of a field log (TSO CSV), checked where field logs are read (``score``, campaigns,
``identify``) beside the plausibility checks (:mod:`.plausibility`): not only is each sample
well formed, the log as a whole must be a test that could have happened.

- **Causality**: the guide vanes and the power must not answer the test's first frequency
  event before it happens. The event's time is where the frequency leaves its pre-event level
  (the steady 20 s ending 5 s before the first step or ramp the loader found); each response
  channel's time is where it begins to leave its own pre-event level: the first sample beyond
  ``max(6 noise sigma, floor)`` (floors: 2 % of ``dP_theo`` for power, 0.001 pu for the guide
  vanes, 2 mHz for the frequency), walked back over the samples before it that already differ
  from the level by more than 2 sigma (a noise-free channel: by anything), so that a slow start
  is not read as a late one. The lag (response onset less frequency onset) is reported for
  each; a lag below ``-(CAUSALITY_TOLERANCE_S + one sampling interval)`` (0.05 s + 0.1 s at
  10 Hz) makes the test not evaluable, naming both times and CSV lines. Step and ramp tests
  only (a sine test moves from its first record). A shift of the response by less than its
  natural lag cannot be told from a faster unit: the check catches a response that begins
  before the frequency moves, not every doctored time axis.
- **Sampling interval against the file name**: the mean regular interval may be off the file
  name's rate by at most ``INTERVAL_TOLERANCE`` (1 %: logger clocks drift by far less); beyond
  that the time axis and the name disagree (a time axis rescaled by hand) and the test is not
  evaluable. Within it the reader's note stands (scored on the actual time stamps).
- **The test's timing against the edition's sequence**: each FCR-D ramp found must run at the
  edition's ``rate_hz_s`` within ``RAMP_RATE_TOLERANCE`` (10 %), measured as the slope of the
  frequency between 20 % and 80 % of the ramp's change.

:func:`check_field_log` gives a report for ``meta['consistency']``: ``not_evaluable`` (the
reason, or None), ``lag_s`` (``power``, ``gv_position``: seconds, or None), ``event_s``,
``interval_s``, ``ramp_rates_hz_s`` and ``notes``. The scorer (:mod:`.score`) marks a test
with a reason not evaluable, as it does for implausible samples; the verdict then follows from
the results core.
"""

import numpy as np

#: How much earlier than the frequency event a response may begin (s), plus one sampling
#: interval (channels of one record may be sampled up to an interval apart).
CAUSALITY_TOLERANCE_S = 0.05
#: Largest relative difference of the sampling interval from the file name's rate.
INTERVAL_TOLERANCE = 0.01
#: Largest relative difference of a ramp's rate from the edition's.
RAMP_RATE_TOLERANCE = 0.10
#: Pre-event window: ``PRE_S`` long, ending ``GUARD_S`` before the first event found (s).
PRE_S, GUARD_S = 20.0, 5.0
#: Search for the departures up to this long after the first event (s).
AFTER_S = 30.0


def _where(t, i, lines):
    line = f', line {int(lines[i])}' if lines is not None and i < len(lines) else ''
    return f't = {t[i]:.3f} s{line}'


def _departure(t, x, start, end, floor):
    """
    Index of the onset of the first departure in ``[end, end + AFTER_S]`` from the level of
    ``[start, end)``: the first sample beyond ``max(6 sigma, floor)``, walked back over the
    samples just before it that already differ from the level by more than ``2 sigma`` (by
    anything, for a noise-free channel). None if none, or no level to depart from.
    """
    pre = (t >= start) & (t < end) & np.isfinite(x)
    if pre.sum() < 5:
        return None
    level = float(np.median(x[pre]))
    sigma = 1.4826 * float(np.median(np.abs(x[pre] - level)))
    threshold = max(6.0 * sigma, floor)
    away = np.abs(x - level)
    search = np.flatnonzero((t >= end) & (t <= end + GUARD_S + AFTER_S) & (away > threshold))
    if not len(search):
        return None
    i = int(search[0])
    quiet = max(2.0 * sigma, 1e-9 * max(1.0, abs(level)))
    first = int(np.flatnonzero(pre)[-1]) + 1
    while i > first and away[i - 1] > quiet:
        i -= 1
    return i


def _first_event_s(meta):
    events = meta.get('events') or {}
    if meta.get('kind') == 'ramp' and events.get('ramps'):
        return float(events['ramps'][0]['start_s'])
    windows = events.get('windows')
    if meta.get('kind') == 'step' and windows:
        starts = sorted(float(w[0]) for w in windows.values())
        return starts[1] if len(starts) > 1 else None  # the first hold starts the record
    return None


def _ramp_rates(t, f, ramps, lines, problems):
    rates, off = [], []
    for ramp in ramps:
        change = float(ramp['target_hz']) - float(ramp['from_hz'])
        if abs(change) < 0.05:  # too small a ramp to measure its slope
            continue
        lo = float(ramp['from_hz']) + 0.2 * change
        hi = float(ramp['from_hz']) + 0.8 * change
        margin = 0.25 * (float(ramp['end_s']) - float(ramp['start_s'])) + 0.05
        window = (t >= ramp['start_s'] - margin) & (t <= ramp['end_s'] + margin)
        inside = window & (np.minimum(lo, hi) <= f) & (f <= np.maximum(lo, hi))
        idx = np.flatnonzero(inside)
        if len(idx) < 3:
            continue
        slope = abs(float(np.polyfit(t[idx], f[idx], 1)[0]))
        rates.append(slope)
        nominal = float(ramp['rate_hz_s'])
        if abs(slope / nominal - 1.0) > RAMP_RATE_TOLERANCE:
            off.append(
                f'ramp {ramp["ramp"]} runs at {slope:.3f} Hz/s from {_where(t, idx[0], lines)} '
                f'to {_where(t, idx[-1], lines)}; the edition\'s sequence has {nominal:g} Hz/s '
                f'(+-{RAMP_RATE_TOLERANCE:.0%}): the time axis or the test is not the '
                "edition's")
    problems += off[:2]
    if len(off) > 2:
        problems.append(f'{len(off) - 2} more ramp(s) off the edition\'s rate likewise')
    return rates


def check_field_log(t, signals, meta, lines=None, name_rate=None):
    """
    The consistency report of a field log (see the module docstring): ``t`` its time stamps
    (s), ``signals`` the loader's (``frequency``, ``power_mw``, ``gv_position``), ``meta`` its
    run metadata (``kind``, ``events``, ``capacity_mw``), ``lines`` the CSV line of each
    record, ``name_rate`` the file name's rate (Hz; 0 or None: none).
    """
    t = np.asarray(t, dtype=float)
    report = {'not_evaluable': None, 'lag_s': {'power': None, 'gv_position': None},
              'event_s': None, 'interval_s': None, 'ramp_rates_hz_s': [], 'notes': []}
    problems = []
    dt = np.diff(t)
    interval = float(np.median(dt)) if len(dt) else None
    if interval:
        regular = dt[dt <= 1.5 * interval]
        interval = float(np.mean(regular)) if len(regular) else interval
        report['interval_s'] = interval
    if interval and name_rate:
        off = interval * float(name_rate) - 1.0
        if abs(off) > INTERVAL_TOLERANCE:
            problems.append(f'sampling interval {interval:.6g} s is {off:+.1%} off the '
                            f'{float(name_rate):g} Hz of the file name (at most '
                            f'+-{INTERVAL_TOLERANCE:.0%}): the time axis and the file name '
                            'disagree')
    f = np.asarray(signals.get('frequency'), dtype=float) if 'frequency' in signals else None
    event = _first_event_s(meta)
    if f is not None and event is not None and interval:
        i_f = _departure(t, f, event - GUARD_S - PRE_S, event - GUARD_S, 0.002)
        if i_f is not None:
            t_e = float(t[i_f])
            report['event_s'] = t_e
            capacity = abs(float(meta.get('capacity_mw') or 0.0))
            floors = {'power': ('power_mw', max(0.02 * capacity, 0.01), 'power'),
                      'gv_position': ('gv_position', 0.001, 'guide-vane opening')}
            lags = []
            for name, (key, floor, label) in floors.items():
                x = signals.get(key)
                if x is None:
                    continue
                i_x = _departure(t, np.asarray(x, dtype=float), event - GUARD_S - PRE_S,
                                 event - GUARD_S, floor)
                if i_x is None:
                    continue
                lag = float(t[i_x]) - t_e
                report['lag_s'][name] = lag
                lags.append(f'{label} {lag:+.2f} s')
                if lag < -(CAUSALITY_TOLERANCE_S + interval):
                    problems.append(
                        f'the {label} answers the frequency event before it happens: it leaves '
                        f'its pre-event level at {_where(t, i_x, lines)}, {-lag:.2f} s before '
                        f'the frequency does (at {_where(t, i_f, lines)}; at most '
                        f'{CAUSALITY_TOLERANCE_S:g} s + one sampling interval earlier)')
            if lags:
                report['notes'].append(f'response lag after the frequency event at '
                                       f't = {t_e:.3f} s: ' + ', '.join(lags))
    elif meta.get('kind') in ('step', 'ramp'):
        report['notes'].append('causality not checked: no steady pre-event frequency found')
    if f is not None and meta.get('kind') == 'ramp':
        report['ramp_rates_hz_s'] = _ramp_rates(t, f, (meta.get('events') or {})
                                                .get('ramps') or [], lines, problems)
    if problems:
        report['not_evaluable'] = 'not evaluable: inconsistent field log: ' + '; '.join(
            problems)
    return report


__all__ = ['CAUSALITY_TOLERANCE_S', 'INTERVAL_TOLERANCE', 'RAMP_RATE_TOLERANCE',
           'check_field_log']
