"""
Sine tests (docs/requirements.md, "Sine tests"): the sine fit, the normalised response
``F(jw)``, Requirement 8 (stability margin on an interpolated Nyquist curve), 9 (disturbance
suppression, performance margin) and 10 (linearity).

``F(jw) = (A_P / A_f) * (df_X / |dP_theo|) * exp(j phase)``, phase of power against the
frequency control error ``e = f_ref - f`` (negative when power lags). If the test signal
bypasses the FME, ``F`` is multiplied by ``1/(T_FME s + 1)``.
Power system model: ``G(jw) = (dP_X/df_X)(f0/S_n) / (2 H jw + K_f f0)``.

Requirement 9 holds "for all w". ``F`` is measured only at the tested periods, so its verdict
(and ``K_red,dyn``) is evaluated on the same curve as Requirement 8, between the shortest and
the longest tested period, as the study evaluates it. Beyond that range ``F`` is an
extrapolation: with ``performance_extension_decades`` > 0 (settings; default 0) the check is
also made that many decades on either side, reported as advice (rows
``performance_margin_extended`` and ``performance_worst_period_extended_s``, ``passed`` None)
that never changes the verdict:

* beyond the shortest period ``F`` is held at its measured value there (magnitude and phase):
  a lagging unit's real magnitude falls further, so the held value is the harder case for
  ``|1 + F G|`` while ``G`` is small;
* beyond the longest period a governor with droop tends to its static gain, and the response
  there is that of a first-order lag: ``F = K/(1 + jwT)`` through the measured value
  ``|F| e^(j phi)`` at the longest period (``K = |F|/cos phi``, ``T = tan(-phi)/w``), when that
  phase is a lag of 0 to 75 degrees; otherwise ``F`` is held there too.

The worst period of the advice is reported wherever it lies.
"""

import numpy as np

from ..signals.editions import full_band_hz, product_band
from .reduction import largest_factor
from .results import Result, at_most
from .series import NotEvaluable, meta_capacity


def fit_sine(t, y, period_s):
    """
    Least-squares fit ``y = c + A sin(w t + phi)`` with the known period.

    Returns ``(A, phi, c, fitted)``.
    """
    return fit_sines(t, [y], period_s)[0]


def fit_sines(t, ys, period_s):
    """
    :func:`fit_sine` of each series of ``ys`` (equal lengths, sampled at ``t``) in one
    least-squares solve: the basis is built and decomposed once for all of them (a sine test
    fits its frequency and its power over the same samples). Returns a list of
    ``(A, phi, c, fitted)``, one per series.
    """
    w = 2.0 * np.pi / period_s
    wt = w * t
    basis = np.empty((len(t), 3))
    basis[:, 0] = np.sin(wt)
    basis[:, 1] = np.cos(wt)
    basis[:, 2] = 1.0
    coef, *_ = np.linalg.lstsq(basis, np.column_stack(ys), rcond=None)
    fitted = basis @ coef
    return [(float(np.hypot(a, b)), float(np.arctan2(b, a)), float(c), fitted[:, k])
            for k, (a, b, c) in enumerate(coef.T)]


def _wrap(angle):
    """Wrap a phase (rad) into (-3 pi / 2, pi / 2]: lags continue past -180 degrees."""
    return (angle - np.pi / 2) % (-2 * np.pi) + np.pi / 2


def sine_period(t, f, p, period_s, start_s, product, capacity_mw, t_fme_s=0.0, band_hz=None):
    """
    Fit one sine-test period file over its stationary part (``t >= start_s``).

    Returns a dict: ``period_s``, ``amplitude_mw``, ``amplitude_hz``, ``phase_deg``,
    ``gain_normalized``, ``F`` (complex, FME-corrected), ``linearity``, ``periods_fitted``.
    ``band_hz``: the product's full band ``df_X`` (default: the default edition's ``bands``).
    """
    mask = t >= start_s - 1e-9
    fitted_periods = (t[mask][-1] - t[mask][0] + (t[1] - t[0])) / period_s if mask.any() else 0
    if fitted_periods < 2.0 - 1e-6:
        raise NotEvaluable(f'sine {period_s:g} s: {fitted_periods:.2f} stationary periods, '
                           'expected at least 2')
    tt, ff, pp = t[mask], f[mask], p[mask]
    (a_f, phi_f, _cf, _), (a_p, phi_p, _cp, p_est) = fit_sines(tt, [ff, pp], period_s)
    if a_f < 1e-4:
        raise NotEvaluable(f'sine {period_s:g} s: frequency amplitude {a_f * 1000:.2f} mHz, '
                           'expected a sine test signal')
    phase = _wrap(phi_p - (phi_f + np.pi))  # against e = f_ref - f
    band = band_hz if band_hz is not None else full_band_hz()[product]
    gain = a_p / a_f * band / abs(capacity_mw)
    w = 2 * np.pi / period_s
    F = gain * np.exp(1j * phase) / (1 + 1j * w * t_fme_s)
    residual = np.sqrt(np.sum((pp - p_est) ** 2))
    spread = np.sqrt(np.sum((p_est - p_est.mean()) ** 2))
    return {'period_s': float(period_s), 'amplitude_mw': a_p, 'amplitude_hz': a_f,
            'phase_deg': float(np.degrees(np.angle(F))), 'gain_normalized': float(abs(F)),
            'F': complex(F), 'linearity': float(residual / spread) if spread > 0 else np.inf,
            'periods_fitted': float(fitted_periods)}


def score_sine_run(result, t, f, p, signals, meta, settings, data, partial=False):
    """
    Score one sine-test period into ``result`` (the sine kind's scorer,
    :mod:`kaplan_fcr_ros.kinds`): the fit over its stationary part and Requirement 10 for this
    period; the set of periods is scored together by ``score_sine_group``.
    """
    capacity = meta_capacity(meta)
    events = meta.get('events') or {}
    period = float(meta.get('period_s') or 0)
    start = events.get('stationary_start_s')
    if start is None:
        stationary = events.get('stationary_periods', 5)
        start = max(t[0], t[-1] + (t[1] - t[0]) - stationary * period)
    row = sine_period(t, f, p, period, start, result.product, capacity,
                      settings.applied_t_fme_s, product_band(result.product, data)[1])
    result.sine = [row]
    result.assumptions['fme'] = settings.fme_assumption()
    lin = data['limits']['linearity']['max_ratio']
    r = at_most('10', 'linearity', row['linearity'], lin, '', lin)
    r.passed = bool(row['linearity'] < lin)
    result.results.append(r)
    result.info = {'stationary_start_s': start}


def power_system(case, w):
    """``G(jw)`` of a power-system case dict (dP_mw, df_hz, S_n_mw, H_s) and f0, K_f."""
    return (case['dP_mw'] / case['df_hz']) * (case['f0_hz'] / case['S_n_mw']) / (
        2 * case['H_s'] * 1j * w + case['k_f_pu_hz'] * case['f0_hz'])


def interpolate_response(periods, responses, points):
    """
    ``F`` on a log-spaced frequency grid between the tested periods: log-magnitude and
    unwrapped phase linear in log frequency. Returns ``(w, F)``.
    """
    w_tested = 2 * np.pi / np.asarray(periods, dtype=float)
    order = np.argsort(w_tested)
    w_tested = w_tested[order]
    resp = np.asarray(responses)[order]
    w = np.logspace(np.log10(w_tested[0]), np.log10(w_tested[-1]), points)
    log_mag = np.interp(np.log(w), np.log(w_tested), np.log(np.abs(resp)))
    phase = np.interp(np.log(w), np.log(w_tested), np.unwrap(np.angle(resp)))
    return w, np.exp(log_mag) * np.exp(1j * phase)


MAX_LAG_FOR_FIT_DEG = 75.0


def low_frequency_extension(w, w_end, f_end):
    """
    ``F`` below the longest tested period: a first-order lag through ``f_end`` at ``w_end``
    when its phase is a lag of 0 to ``MAX_LAG_FOR_FIT_DEG``, else ``f_end`` held.
    """
    phi = float(np.angle(f_end))
    if not -np.radians(MAX_LAG_FOR_FIT_DEG) <= phi < 0:
        return np.full(len(w), complex(f_end))
    gain = abs(f_end) / np.cos(phi)
    tau = np.tan(-phi) / w_end
    return gain / (1 + 1j * np.asarray(w) * tau)


def extend_response(periods, responses, points, decades=1.0):
    """
    ``F`` on the Requirement 9 grid: :func:`interpolate_response` over the tested range plus
    ``decades`` on either side (``points // 4`` log-spaced points each): beyond the shortest
    period ``F`` is held at its measured value, beyond the longest it follows
    :func:`low_frequency_extension`. Returns ``(w, F, tested)`` with ``tested`` a boolean mask
    of the points inside the tested range.
    """
    w_in, f_in = interpolate_response(periods, responses, points)
    if not decades or decades <= 0:
        return w_in, f_in, np.ones_like(w_in, dtype=bool)
    n = max(2, points // 4)
    w_lo = np.logspace(np.log10(w_in[0]) - decades, np.log10(w_in[0]), n + 1)[:-1]
    w_hi = np.logspace(np.log10(w_in[-1]), np.log10(w_in[-1]) + decades, n + 1)[1:]
    w = np.concatenate([w_lo, w_in, w_hi])
    F = np.concatenate([low_frequency_extension(w_lo, w_in[0], f_in[0]), f_in,
                        np.full(n, f_in[-1])])
    tested = np.concatenate([np.zeros(n, bool), np.ones(len(w_in), bool), np.zeros(n, bool)])
    return w, F, tested


def _cases(power, product):
    key = 'fcr-n' if product == 'fcr-n' else 'fcr-d'
    cases = power['cases'][key]
    extra = {'f0_hz': power['f0_hz'], 'k_f_pu_hz': power['k_f_pu_hz']}
    return dict(cases['stability'], **extra), dict(cases['performance'], **extra)


def stability(w, F, case):
    """``(margin R = min|1 + G0|, right_of_minus_one, G0)`` for ``G0 = F G``."""
    g0 = F * power_system(case, w)
    margin = float(np.min(np.abs(1 + g0)))
    crossings = np.flatnonzero(np.diff(np.sign(g0.imag)) != 0)
    left = [g0.real[i] for i in crossings if g0.real[i] < -1]
    return margin, not left, g0


def performance(w, F, case, limits, k_red=1.0):
    """``(margin, worst period, curve)`` of ``0.95 |G/(1 + F G / k)| < |1/D|``."""
    g = power_system(case, w)
    gc = g / (1 + (F / k_red) * g)
    inv_d = np.abs(1 + 1j * w * limits['disturbance_time_constant_s'])
    margins = (inv_d - limits['factor'] * np.abs(gc)) / inv_d
    i = int(np.argmin(margins))
    return float(margins[i]), float(2 * np.pi / w[i]), {'abs_gc': np.abs(gc), 'inv_d': inv_d}


def score_sine_set(rows, product, limits, power, settings, k_min, k_max=1.0):
    """
    Requirements 8, 9 and 10 from fitted periods (``sine_period`` dicts of one product).

    Requirements 8 and 9 use the curve interpolated between the tested periods; with
    ``settings.performance_extension_decades`` > 0, Requirement 9 is also checked on the
    extended grid of :func:`extend_response`, as advice (rows with ``passed`` None). Returns ``(results, info)``; ``info`` holds the
    curves (``w``/``F`` of Requirement 8, ``w_performance``/``F_performance`` of 9),
    ``k_red_dyn`` and, for FCR-N accepted with the reduced stability margin, ``k_granted``
    (the edition's ``fcr_n_granted_fraction``).
    """
    if len(rows) < 2:
        raise NotEvaluable(f'sine tests of {product}: {len(rows)} period(s), expected at least '
                           '2 to build a Nyquist curve')
    periods = [r['period_s'] for r in rows]
    w, F = interpolate_response(periods, [r['F'] for r in rows], settings.nyquist_points)
    stab_case, perf_case = _cases(power, product)
    stab = limits['stability']
    margin, right, g0 = stability(w, F, stab_case)
    results = []
    row = Result('8', 'stability_margin', margin, stab['margin'], '',
                 bool(margin >= stab['margin_reduced'] and right),
                 (margin - stab['margin']) / stab['margin'], bound='>=')
    k_granted = 1.0
    if not right:
        row.note = 'Nyquist curve passes left of -1'
    elif stab['margin_reduced'] <= margin < stab['margin']:
        row.note = f'accepted with reduced margin (>= {stab["margin_reduced"]})'
        if product == 'fcr-n':
            k_granted = float(stab['fcr_n_granted_fraction'])
            row.note += f': FCR-N granted {k_granted:g} of its capacity'
    results.append(row)
    perf_limits = limits['performance']
    lo, hi = min(periods), max(periods)
    # The verdict: between the tested periods, on Requirement 8's curve (w, F).
    p_margin, worst, curves = performance(w, F, perf_case, perf_limits)
    results.append(Result('9', 'performance_margin', p_margin, 0.0, '', bool(p_margin > 0),
                          p_margin, f'between the tested periods {lo:g}-{hi:g} s', bound='>'))
    results.append(Result('9', 'performance_worst_period_s', worst, None, 's', None))
    # Kept for results read by older scripts: the same margin under its former name.
    results.append(Result('9', 'performance_margin_tested_range', p_margin, None, '', None,
                          p_margin, f'between {lo:g} and {hi:g} s, worst at {worst:.1f} s'))
    decades = float(getattr(settings, 'performance_extension_decades', 0.0) or 0.0)
    if decades > 0:
        w9, F9, _tested = extend_response(periods, [r['F'] for r in rows],
                                          settings.nyquist_points, decades)
        x_margin, x_worst, _ = performance(w9, F9, perf_case, perf_limits)
        note = (f'advice, not part of the verdict: F extrapolated {decades:g} decade(s) '
                f'beyond the tested periods {lo:g}-{hi:g} s')
        results.append(Result('9', 'performance_margin_extended', x_margin, None, '', None,
                              x_margin, note))
        worst_row = Result('9', 'performance_worst_period_extended_s', x_worst, None, 's',
                           None)
        if not lo - 1e-9 <= x_worst <= hi + 1e-9:
            how = ('F extended from the longest tested period' if x_worst > hi
                   else 'F held at the value of the shortest tested period')
            worst_row.note = f'outside the tested periods {lo:g}-{hi:g} s ({how})'
        results.append(worst_row)
    worst_lin = max(r['linearity'] for r in rows)
    worst_lin_period = rows[int(np.argmax([r['linearity'] for r in rows]))]['period_s']
    lin = at_most('10', 'linearity', worst_lin, limits['linearity']['max_ratio'], '',
                  limits['linearity']['max_ratio'])
    lin.passed = bool(worst_lin < limits['linearity']['max_ratio'])
    lin.note = f'worst at {worst_lin_period:g} s'
    results.append(lin)
    k_dyn = largest_factor(lambda k: performance(w, F, perf_case, perf_limits, k)[0] > 0,
                           k_min, k_max, step=settings.reduction_step)
    info = {'w': w, 'F': F, 'G0': g0, 'k_red_dyn': k_dyn, 'performance': curves,
            'w_performance': w, 'F_performance': F, 'stability_margin': margin,
            'k_granted': k_granted}
    return results, info
