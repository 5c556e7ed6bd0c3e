"""
FCR-D ramp sequence requirements (docs/requirements.md, "FCR-D ramp sequence"):
1 (steady state), 1b (FCR-N + FCR-D combination), 2 and 3 (ramp 5, at 7.5 s), the no-drop-back
rule after 7.5 s, 4 (deactivation overshoot energy), 12 (activation retained) and 13 (mode
shifting). Down-direction formulas mirror the up ones with ``dP -> -dP``.
"""

import numpy as np

from .. import F_NOMINAL
from ..signals.editions import product_band, reduction_range
from .reduction import largest_factor
from .results import Result, at_least, at_most, bounded
from .series import (NotEvaluable, coverage_slack, integral, meta_capacity, running_integral,
                     value_at, window_mean)


def _by_number(ramps):
    return {int(r['ramp']): r for r in ramps}


def steady_state_rows(x, d, sign, limits, requirement, quantity):
    """``x`` = power change (MW) against theoretical ``d`` (> 0) with edition limits."""
    lo, hi = limits['up'] if sign > 0 else limits['down']
    low, high = (d * (1 + lo), d * (1 + hi)) if sign > 0 else (d * (lo - 1), d * (hi - 1))
    return bounded(requirement, quantity, x, low, high, 'MW', d)


def _intervals(t, flags):
    """``[(on_s, off_s or None)]`` of True runs in a boolean series."""
    flags = np.asarray(flags, dtype=bool)
    edges = np.diff(flags.astype(np.int8), prepend=0, append=0)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return [(float(t[s]), float(t[e]) if e < len(t) else None) for s, e in zip(starts, ends)]


def _refused_block(t, f, modes, spans, sign, threshold):
    """
    The longest time after a switch-off at which a new deviation beyond ``threshold`` found
    performance mode still blocked: a lower bound of the unit's block time (0 when no
    deviation came while blocked).
    """
    modes = np.asarray(modes, dtype=bool)
    beyond = sign * (F_NOMINAL - np.asarray(f)) >= threshold
    events = np.flatnonzero(beyond[1:] & ~beyond[:-1]) + 1
    inside = np.flatnonzero(~beyond)  # where each run beyond the threshold ends
    longest = 0.0
    offs = [off for _on, off in spans if off is not None]
    for off in offs:
        later_on = [on for on, _ in spans if on > off]
        until = min(later_on) if later_on else np.inf
        for i in events:
            if not off < t[i] < until:
                continue
            # Refused: the mode stays off while the deviation is beyond the threshold.
            k = np.searchsorted(inside, i)
            j = int(inside[k]) if k < len(inside) else len(t)
            if not modes[i:j].any():
                longest = max(longest, float(t[i] - off))
    return longest


def score_mode_shifting(t, f, modes, ramps, sign, limits, mode_shift_enabled):
    """
    Requirement 13 rows from the recorded performance-mode flags of the tested direction.

    Edition keys (``limits.mode_shift``): ``max_on_s`` (switch off within), ``block_min_s``
    and ``block_max_s`` (blocked 5-15 min), ``threshold_hz`` (switch on only beyond).
    ``performance_block_max_s`` is the longest time after a switch-off at which a new
    deviation beyond the threshold was refused (a lower bound of the block time, 0 when the
    sequence brought no deviation while blocked); it must not exceed ``block_max_s``.
    """
    if modes is None:
        return [Result('13', 'mode_sequence', None, 0, 'violations', None,
                       note='no performance-mode signal recorded', bound='<=')]
    spans = _intervals(t, modes)
    if not mode_shift_enabled and not spans:
        return [Result('13', 'mode_sequence', 0, 0, 'violations', None,
                       note='mode shifting disabled on this unit: not applicable', bound='<=')]
    r = _by_number(ramps)
    dt = float(np.median(np.diff(t)))
    rows = []
    durations = [(off if off is not None else t[-1]) - on for on, off in spans]
    longest = max(durations) if durations else 0.0
    rows.append(at_most('13', 'performance_on_max_s', longest, limits['max_on_s'] + dt, 's',
                        limits['max_on_s']))
    gaps = [spans[i + 1][0] - spans[i][1] for i in range(len(spans) - 1)
            if spans[i][1] is not None]
    if gaps:
        rows.append(at_least('13', 'performance_block_min_s', min(gaps), limits['block_min_s'],
                             's', limits['block_min_s']))
    threshold = limits['threshold_hz']
    refused = _refused_block(t, f, modes, spans, sign, threshold)
    block_max = at_most('13', 'performance_block_max_s', refused, limits['block_max_s'] + dt,
                        's', limits['block_max_s'])
    if refused == 0.0:
        block_max.note = 'no deviation came while blocked: the maximum block time is not tested'
    rows.append(block_max)
    worst = min((sign * (F_NOMINAL - np.interp(on, t, f)) for on, _ in spans),
                default=threshold)
    rows.append(at_least('13', 'switch_on_deviation_hz', worst, threshold - 0.005, 'Hz',
                         threshold))

    def any_on(a, b):
        mask = (t >= a) & (t < b)
        return bool(np.asarray(modes)[mask].any())

    violations = []
    if not any_on(r[1]['start_s'], r[2]['hold_until_s']):
        violations.append('not on in ramp 1')
    if any_on(r[3]['start_s'], r[5]['start_s']):
        violations.append('not in stability mode in ramps 3-4')
    if not any_on(r[5]['start_s'], r[5]['start_s'] + 15.0):
        violations.append('not on in ramp 5')
    if any_on(r[6]['start_s'], r[6]['hold_until_s']):
        violations.append('not in stability mode in ramp 6')
    rows.append(Result('13', 'mode_sequence', len(violations), 0, 'violations',
                       not violations, None, '; '.join(violations), bound='<='))
    return rows


def _covers(t, end_s, what):
    if t[-1] < end_s - coverage_slack(t):
        raise NotEvaluable(f'{what}: needs data up to {end_s:.1f} s, have {t[-1]:.1f} s')


def _hold_mean(t, p, ramp, length_s):
    """``P_ss`` after a ramp: mean over the last ``length_s`` of its hold."""
    end = ramp['hold_until_s']
    if end - ramp['end_s'] < length_s - coverage_slack(t):
        raise NotEvaluable(f'hold after ramp {ramp["ramp"]}: {end - ramp["end_s"]:.1f} s from '
                           f'the end of the ramp, shorter than the {length_s:g} s averaging '
                           'window')
    return window_mean(t, p, end, length_s)


def score_fcr_d_ramp(t, f, p, ramps, direction, capacity_mw, limits, settings,
                     fcr_n_capacity_mw=0.0, modes=None, mode_shift_enabled=True,
                     k_min=0.75, partial=False, k_max=1.0, band=None):
    """
    Score an FCR-D ramp test.

    Parameters
    ----------
    t, f, p : arrays
        Time (s), frequency (Hz), power (MW).
    ramps : list of dict
        Ramp events (``ramp``, ``start_s``, ``end_s``, ``hold_until_s``, ``target_hz``).
    direction : ``up`` or ``down``
    capacity_mw : float
        ``|dP_theo|`` of FCR-D.
    limits : dict
        The edition's ``limits``.
    fcr_n_capacity_mw : float
        ``|dP_N|`` for Requirement 1b (combination ramps 7 and 8, when present). Missing
        (0 or None) with combination ramps in the data: 1b rows carry the measured change,
        ``passed`` None and a note saying what is missing (never silently left out).
    modes : bool array or None
        Recorded performance mode of this direction.
    partial : bool
        Data of a run still going: requirements whose windows are not yet covered are left
        out (listed in ``info['pending']``) instead of making the whole test not evaluable.
    k_min, k_max : float
        Range of the reduction factors (edition ``limits.reduction``). ``K_red,ss`` is the
        largest factor for which Requirement 1 and every evaluated 1b row pass with
        ``dP_theo`` (and, in 1b, the combined theoretical change) scaled by it.
    band : (start_hz, width_hz)
        The FCR-D band of this direction (edition ``bands``), for 1b's expected change.

    Returns
    -------
    rows : list of Result
    info : dict
        Levels, times and curves for plots, plus ``k_red_ss`` and ``k_red_dyn``.
    """
    sign = 1.0 if direction == 'up' else -1.0
    d = abs(capacity_mw)
    if not d > 0:
        raise NotEvaluable(f'capacity: {capacity_mw!r} MW, expected > 0')
    r = _by_number(ramps)
    missing = [n for n in range(1, 7) if n not in r]
    if missing:
        raise NotEvaluable(f'ramp sequence: ramps {missing} missing')
    w = settings.steady_state_window_s
    band_start, band_width = band or product_band(f'fcr-d-{direction}')
    rows, info = [], {'direction': direction, 'windows': {}, 'pending': [], 'notes': [],
                      'k_red_ss': None, 'k_red_dyn': None, 'window_s': w}
    checks_ss = []  # (x, theoretical, limits, requirement, quantity) scaled by K_red,ss

    def steady_state():  # Requirement 1: P_ss,3 - P_ss,4.
        p3 = _hold_mean(t, p, r[3], w)
        p4 = _hold_mean(t, p, r[4], w)
        info['windows'].update({'P_ss3': (r[3]['hold_until_s'] - w, r[3]['hold_until_s'], p3),
                                'P_ss4': (r[4]['hold_until_s'] - w, r[4]['hold_until_s'], p4)})
        x = p3 - p4
        lim1 = limits['fcr_d_steady_state']
        rows.append(steady_state_rows(x, d, sign, lim1, '1', 'dP_ss'))
        checks_ss.append((x, d, lim1, '1', 'dP_ss'))

    def combination():  # Requirement 1b: ramps present in the data, checked by this edition.
        comb = limits['fcr_d_combination']
        present = [n for n in comb['ramps'] if n in r]
        if not present:
            if fcr_n_capacity_mw:
                info['notes'].append('Requirement 1b: an FCR-N capacity was given but the data '
                                     'hold no combination ramps (7, 8): 1b not checked')
            return
        p6 = _hold_mean(t, p, r[6], w)
        info['windows']['P_ss6'] = (r[6]['hold_until_s'] - w, r[6]['hold_until_s'], p6)
        for number in present:
            px = _hold_mean(t, p, r[number], w)
            info['windows'][f'P_ss{number}'] = (r[number]['hold_until_s'] - w,
                                                r[number]['hold_until_s'], px)
            quantity = f'dP_ss_ramp{number}'
            if not fcr_n_capacity_mw:
                why = ('not evaluable: the FCR-N capacity |dP_N| is missing (give '
                       '--fcr-n-capacity MW, or fcr_n_capacity_mw in the run metadata)')
                rows.append(Result('1b', quantity, px - p6, None, 'MW', None, None, why))
                if why not in info['notes']:
                    info['notes'].append(f'Requirement 1b {why}')
                continue
            df = abs(r[number]['target_hz'] - r[6]['target_hz'])
            theo = abs(fcr_n_capacity_mw) + (df - band_start) / band_width * d
            rows.append(steady_state_rows(px - p6, theo, sign, comb, '1b', quantity))
            checks_ss.append((px - p6, theo, comb, '1b', quantity))

    def reduction_ss():
        # K_red,ss scales dP_theo in Requirement 1 and the combined theoretical change in
        # 1b (the combination test belongs to Requirement 1: docs/requirements.md names only
        # 4, 8 and 10 as having no reduction factor).
        if not checks_ss:
            return
        info['k_red_ss'] = largest_factor(
            lambda k: all(steady_state_rows(x, theo * k, sign, lim, req, q).passed
                          for x, theo, lim, req, q in checks_ss), k_min, k_max,
            step=settings.reduction_step)
        combined = [c for c in checks_ss if c[3] == '1b']
        if combined:
            info['k_red_ss_1b'] = largest_factor(
                lambda k: all(steady_state_rows(x, theo * k, sign, lim, req, q).passed
                              for x, theo, lim, req, q in combined), k_min, k_max,
                step=settings.reduction_step)

    def activation():  # Requirements 2 and 3 and the drop-back rule: ramp 5.
        act = limits['fcr_d_activation']
        t0 = r[5]['start_s']
        _covers(t, r[6]['start_s'], 'activation (ramp 5)')
        base5 = window_mean(t, p, t0, settings.baseline_window_s)
        dp = sign * (p - base5)
        dp75 = value_at(t, dp, t0 + act['at_s'])
        e75 = integral(t, dp, t0, t0 + act['at_s'])
        rows.append(at_least('2', 'dP_7.5s', dp75, act['power_fraction'] * d, 'MW', d))
        rows.append(at_least('3', 'E_7.5s', e75, act['energy_s'] * d, 'MWs',
                             act['energy_s'] * d))
        after = (t > t0 + act['at_s']) & (t < r[6]['start_s'])
        low_after = float(dp[after].min()) if after.any() else dp75
        rows.append(at_least('drop-back', 'dP_min_after_7.5s', low_after,
                             dp75 - settings.drop_back_tolerance * d, 'MW', d))
        info['k_red_dyn'] = largest_factor(
            lambda k: dp75 >= act['power_fraction'] * d * k and e75 >= act['energy_s'] * d * k,
            k_min, k_max, step=settings.reduction_step)
        info.update(t_activation=t0, baseline_activation=base5, dP_7_5s=dp75, E_7_5s=e75)

    def deactivation():  # Requirement 4: after ramps 1 and 2.
        deact = limits['fcr_d_deactivation']
        t1 = r[1]['start_s']
        t_nadir = t1 + deact['nadir_after_s']
        _covers(t, t_nadir + deact['window_s'], 'deactivation (ramps 1-2)')
        base1 = window_mean(t, p, t1, settings.baseline_window_s)
        dp1 = sign * (p - base1)
        dp_nadir = value_at(t, dp1, t_nadir)
        level = min(abs(dp_nadir), deact['nadir_cap_fraction'] * d)
        times, cumulative = running_integral(t, dp1 - level, t_nadir,
                                             t_nadir + deact['window_s'])
        e_over = float(cumulative.max())
        rows.append(Result('4', 'dP_nadir', dp_nadir, None, 'MW', None))
        rows.append(at_most('4', 'E_overshoot', e_over, deact['energy_s'] * d, 'MWs',
                            deact['energy_s'] * d))
        info.update(t_deactivation=t1, baseline_deactivation=base1, t_nadir=t_nadir,
                    dP_nadir=dp_nadir, overshoot_level=level, E_overshoot=e_over,
                    t_overshoot_peak=float(times[int(np.argmax(cumulative))]))

    def retention():
        # Requirement 12: activation held while the deviation persists (ramp-3 hold): the
        # activation at the end of the hold against the highest 10 s mean reached in it.
        _covers(t, r[3]['hold_until_s'], 'activation retained (ramp-3 hold)')
        base3 = window_mean(t, p, r[3]['start_s'], settings.baseline_window_s)
        p3 = _hold_mean(t, p, r[3], w)
        hold = (t >= r[3]['end_s'] + settings.retention_settle_s) & (t < r[3]['hold_until_s'])
        if hold.sum() > 2:
            a = sign * (p[hold] - base3)
            n = max(1, int(round(10.0 / float(np.median(np.diff(t))))))
            means = np.convolve(a, np.ones(n) / n, mode='valid') if len(a) > n else a
            peak = float(means.max())
            retained = sign * (p3 - base3) / peak if peak > 0 else 0.0
            rows.append(at_least('12', 'activation_retained', retained,
                                 settings.retention_min_fraction, '', 1.0))

    def mode_shifting():  # Requirement 13.
        _covers(t, r[6]['hold_until_s'], 'mode shifting (ramps 1-6)')
        rows.extend(score_mode_shifting(t, f, modes, ramps, sign, limits['mode_shift'],
                                        mode_shift_enabled))

    for block in (steady_state, combination, reduction_ss, activation, deactivation, retention,
                  mode_shifting):
        try:
            block()
        except NotEvaluable as exc:
            if not partial:
                raise
            info['pending'].append(str(exc))
    rows.sort(key=lambda row: _ORDER.get(row.requirement, 99))
    return rows, info


_ORDER = {'1': 0, '1b': 1, '2': 2, '3': 3, 'drop-back': 4, '4': 5, '12': 6, '13': 7}


def score_ramp_run(result, t, f, p, signals, meta, settings, data, partial=False):
    """
    Score an FCR-D ramp run into ``result`` (the ramp kind's scorer, :mod:`kaplan_fcr_ros.kinds`):
    :func:`score_fcr_d_ramp` with the run's events, capacities and performance-mode signal.
    """
    capacity = meta_capacity(meta)
    events = meta.get('events') or {}
    direction = meta.get('direction')
    modes = signals.get(f'performance_{direction}')
    op = meta.get('operating_point') or {}
    k_min, k_max = reduction_range('fcr-d', data)
    rows, info = score_fcr_d_ramp(
        t, f, p, events['ramps'], direction, capacity, data['limits'], settings,
        fcr_n_capacity_mw=meta.get('fcr_n_capacity_mw') or 0.0, modes=modes,
        mode_shift_enabled=op.get('mode_shift', True), k_min=k_min, k_max=k_max,
        partial=partial, band=product_band(f'fcr-d-{direction}', data))
    if modes is None:
        mode_signal_missing(rows, result, meta, direction)
    result.results += rows
    result.notes += info['notes']
    result.notes += [f'pending: {x}' for x in info['pending']]
    result.reduction = {'k_red_ss': info['k_red_ss'], 'k_red_dyn': info['k_red_dyn']}
    if 'k_red_ss_1b' in info:
        result.reduction['k_red_ss_1b'] = info['k_red_ss_1b']
    result.info = info


def mode_signal_missing(rows, result, meta, direction):
    """
    Requirement 13 without the performance-mode signal (optional in the plug-in contract,
    optional in TSO CSV files): its row stays, not evaluable (``passed`` None), saying why.
    """
    if meta.get('mode') == 'field data':
        what = f'the file has no PerfMode{direction.capitalize()} values'
    else:
        from ..topics import PERF_DOWN, PERF_UP
        topic = PERF_UP.name if direction == 'up' else PERF_DOWN.name
        what = f'the governor did not publish {topic} (optional)'
    note = f'not evaluable: {what}'
    for row in rows:
        if row.requirement == '13':
            row.value, row.passed, row.margin, row.note = None, None, None, note
    if any(row.requirement == '13' for row in rows):
        result.notes.append(f'Requirement 13 {note}; every other requirement scored')
