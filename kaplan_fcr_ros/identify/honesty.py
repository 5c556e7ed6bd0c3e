"""
Whether a fit can be believed: the noise of every logged signal, the residual against it,
the residual's whiteness, where the model misfits, and profile intervals.

Noise (per log and signal, :func:`noise_estimate`): the scatter of the signal in the log's
own **steady holds** (the frequency constant for at least ``HOLD_MIN_S``; the later half of
each hold, less a quadratic trend, pooled), else, in a log without holds (sines, normal
operation), the robust second-difference estimate (white noise). Never below the floor of
``NOISE_FLOOR`` (a noise-free, simulated log).

The model explains a log (:func:`check_log`) when, for every signal fitted:

* the RMS residual is at most ``RATIO_MAX`` times the noise (below ``NEGLIGIBLE`` times the
  noise, possible only under the floor, nothing more is judged);
* the residual is white: the Ljung-Box statistic over lags 1..``LB_LAGS`` has a p-value of at
  least ``WHITE_P_MIN`` (a misfit leaves correlated, slow residuals; noise does not);
* no stretch of it misfits: the residual, in units of the noise and averaged over
  ``WINDOW_S``, stays within ``WINDOW_Z`` standard errors (``WINDOW_Z / sqrt(samples)``);
  the stretches that do not are named, with their time ranges, as ``misfits``.

Profiles (:func:`profile`): for each parameter a grid of values about the fit; at each, the
other parameters are re-optimised (the linearised optimum from the solution's Jacobian, then
one Gauss-Newton step from a Jacobian at that point) and the objective is simulated. The
interval is where the objective rises by less than ``Z_CI**2`` times the residual variance
(the same 3-sigma level as the Jacobian interval, but following the real, nonlinear
objective); a side on which it never rises that far within the search range is unbounded.
"""

import math

import numpy as np
from scipy.stats import chi2

#: Shortest steady hold (s) whose later half gives a noise estimate.
HOLD_MIN_S = 10.0
#: Frequency change (Hz) still counted as the same hold (a logger's resolution is 0.001 Hz).
HOLD_TOLERANCE_HZ = 0.0015
#: Lowest noise level per signal (MW for power, pu for positions).
NOISE_FLOOR = {'power_mw': 1e-3, 'gv_position': 1e-5, 'runner_angle': 1e-5}
RATIO_MAX = 1.3
LB_LAGS = 10
WHITE_P_MIN = 1e-3
WINDOW_S = 2.0
WINDOW_Z = 4.5
#: A residual below this fraction of the noise (possible only under the floor, a noise-free
#: log) is not judged for whiteness or misfits: there is no noise left to compare it with.
NEGLIGIBLE = 0.5
SIGNAL_NAMES = {'power_mw': 'power', 'gv_position': 'GV position',
                'runner_angle': 'blade angle'}
UNITS = {'power_mw': 'MW', 'gv_position': 'pu', 'runner_angle': 'pu'}


def second_difference_noise(x):
    """Robust white-noise level of a series from its second differences (MAD)."""
    d2 = np.diff(np.asarray(x, dtype=float), 2)
    if len(d2) < 3:
        return float('nan')
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / math.sqrt(6.0))


def steady_holds(t, f, min_s=HOLD_MIN_S):
    """``[(t0, t1)]`` where the frequency ``f`` (at times ``t``) stays within tolerance."""
    holds, start = [], 0
    for i in range(1, len(f) + 1):
        if i == len(f) or abs(f[i] - f[start]) > HOLD_TOLERANCE_HZ:
            if t[i - 1] - t[start] >= min_s:
                holds.append((float(t[start]), float(t[i - 1])))
            start = i
    return holds


def noise_estimate(log, signal, values):
    """``{'sigma', 'source', 'holds_sigma', 'second_difference_sigma'}`` of one signal."""
    tf, ff = log.frequency_raw
    f_at = np.interp(log.t, tf, ff)
    ssr, dof, used = 0.0, 0, []
    for t0, t1 in steady_holds(log.t, f_at):
        inside = (log.t >= 0.5 * (t0 + t1)) & (log.t <= t1)
        n = int(inside.sum())
        if n < 10:
            continue
        tt = log.t[inside] - log.t[inside].mean()
        y = values[inside]
        coeffs = np.polyfit(tt, y, 2)
        ssr += float(np.sum((y - np.polyval(coeffs, tt)) ** 2))
        dof += n - 3
        used.append([round(0.5 * (t0 + t1), 2), round(t1, 2)])
    holds = math.sqrt(ssr / dof) if dof >= 30 else None
    diff = second_difference_noise(values)
    floor = NOISE_FLOOR[signal]
    if holds is not None:
        sigma, source = holds, f'steady holds ({dof + 3 * len(used)} samples in ' \
                               f'{len(used)} holds)'
    elif math.isfinite(diff):
        sigma, source = diff, 'second differences (no steady hold of ' \
                              f'{HOLD_MIN_S:g} s in the log)'
    else:
        sigma, source = floor, 'floor'
    if sigma < floor:
        sigma, source = floor, f'floor ({source} gave {sigma:.3g})'
    return {'sigma': float(sigma), 'source': source, 'holds_sigma': holds,
            'holds': used, 'second_difference_sigma': diff if math.isfinite(diff) else None}


def ljung_box(residual, lags=LB_LAGS):
    """``(Q, p)``: the Ljung-Box statistic of ``residual`` over lags 1..``lags``."""
    r = np.asarray(residual, dtype=float)
    r = r - r.mean()
    n = len(r)
    denominator = float(r @ r)
    if n <= lags + 2 or denominator == 0:
        return 0.0, 1.0
    rho = np.array([float(r[k:] @ r[:-k]) / denominator for k in range(1, lags + 1)])
    q = float(n * (n + 2) * np.sum(rho ** 2 / (n - np.arange(1, lags + 1))))
    return q, float(chi2.sf(q, lags))


def misfit_ranges(t, z, rate_hz):
    """Stretches ``[t0, t1, mean z]`` where the noise-normalised residual ``z`` misfits."""
    w = max(3, int(round(WINDOW_S * rate_hz)))
    if len(z) < w:
        return []
    kernel = np.ones(w) / w
    mean = np.convolve(z, kernel, mode='same')
    flagged = np.flatnonzero(np.abs(mean) > WINDOW_Z / math.sqrt(w))
    if not len(flagged):
        return []
    # flagged samples less than a window apart are one stretch, padded by half a window
    groups = np.split(flagged, np.flatnonzero(np.diff(flagged) > w) + 1)
    out = []
    for g in groups:
        lo, hi = max(0, g[0] - w // 2), min(len(z) - 1, g[-1] + w // 2)
        out.append([round(float(t[lo]), 2), round(float(t[hi]), 2),
                    round(float(np.mean(z[lo:hi + 1])), 2)])
    return out


def check_log(log, signal, residual, sigma):
    """Residual against noise, whiteness and misfit ranges of one signal of one log."""
    z = np.asarray(residual, dtype=float) / sigma
    rms = float(np.sqrt(np.mean(z * z)))
    q, p = ljung_box(z)
    ranges = misfit_ranges(log.t, z, log.rate_hz)
    problems = []
    if rms < NEGLIGIBLE:  # below the noise floor (a noise-free log): nothing left to judge
        ranges = []
    elif rms > RATIO_MAX:
        problems.append(f'residual {rms:.2f} times the noise (at most {RATIO_MAX:g})')
    if p < WHITE_P_MIN and rms >= NEGLIGIBLE:
        problems.append(f'residual not white (Ljung-Box p = {p:.1e} over {LB_LAGS} lags)')
    if ranges:
        problems.append('misfits at ' + ', '.join(f'{a:g}-{b:g} s' for a, b, _m in ranges))
    return {'signal': signal, 'rms': rms * sigma, 'noise': sigma, 'ratio': rms,
            'ljung_box_q': q, 'ljung_box_p': p, 'white': p >= WHITE_P_MIN,
            'misfits': ranges, 'explained': not problems, 'problems': problems}


def crossing(values, delta, level, centre, side):
    """
    Where the profile ``delta`` (sorted by ``values``) first exceeds ``level`` going from
    ``centre`` to one ``side`` (-1 low, +1 high): linear between grid points; None when it
    never does (unbounded on that side).
    """
    order = np.argsort(values)
    v, d = np.asarray(values)[order], np.asarray(delta)[order]
    if side > 0:
        keep = v >= centre
        v, d = v[keep], d[keep]
    else:
        keep = v <= centre
        v, d = v[keep][::-1], d[keep][::-1]
    for k in range(1, len(v)):
        if d[k] > level:
            d0, d1 = max(d[k - 1], 0.0), d[k]
            f = (level - d0) / (d1 - d0) if d1 > d0 else 1.0
            return float(v[k - 1] + min(max(f, 0.0), 1.0) * (v[k] - v[k - 1]))
    return None
