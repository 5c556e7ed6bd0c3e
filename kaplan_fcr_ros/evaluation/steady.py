"""
Requirement 1 for the FCR-N step sequence (docs/requirements.md, "FCR-N step sequence").

``dP_ss,1 = P_ss,1 - (P_ss,0 + P_ss,3)/2``, ``dP_ss,2 = P_ss,2 - (P_ss,0 + P_ss,3)/2``; up:
``lo <= (dP_ss,1 - |dP_theo|)/|dP_theo| <= hi``, down: ``lo <= (dP_ss,2 + |dP_theo|)/|dP_theo|
<= hi`` with the edition's limits. Each ``P_ss`` is the mean over the last
``steady_state_window_s`` of its hold.
"""

from ..signals.editions import reduction_range
from .reduction import largest_factor
from .results import bounded
from .series import NotEvaluable, coverage_slack, meta_capacity, window_mean


def steady_levels(t, p, windows, length_s):
    """
    ``P_ss`` of each hold label (mean over the last ``length_s`` of the hold). Holds may be
    stretched by any amount and shortened as long as the averaging window still fits in the
    hold (within one sample interval); a shorter hold is NotEvaluable, naming it.
    """
    levels = {}
    slack = coverage_slack(t)  # one median over the series, not one per hold
    for label, (start, end, *_f) in windows.items():
        if not label.startswith('P_ss'):
            continue
        if end - start < length_s - slack:
            raise NotEvaluable(f'hold {label} ({start:.1f}-{end:.1f} s): {end - start:.1f} s, '
                               f'shorter than the {length_s:g} s averaging window')
        levels[label] = window_mean(t, p, end, length_s, slack=slack)
    return levels


def score_fcr_n_step(t, p, windows, capacity_mw, limits, settings, k_red=1.0):
    """
    Requirement 1 rows for an FCR-N step test.

    Parameters
    ----------
    t, p : arrays
        Time (s) and power (MW).
    windows : dict
        Hold label -> ``(start_s, end_s, f_hz)``, labels ``P_ss0`` .. ``P_ss3``.
    capacity_mw : float
        ``|dP_theo|``.
    limits : dict
        Edition ``limits.fcr_n_step`` (``up``, ``down``: ``[lo, hi]``).
    k_red : float
        Reduction factor applied to ``dP_theo``.

    Returns
    -------
    rows : list of Result
    levels : dict of the ``P_ss`` values (MW)
    """
    levels = steady_levels(t, p, windows, settings.steady_state_window_s)
    return step_rows(levels, capacity_mw, limits, k_red)


def step_rows(levels, capacity_mw, limits, k_red=1.0):
    """
    The rows of :func:`score_fcr_n_step` from already averaged ``levels`` (``P_ss0`` ..
    ``P_ss3``): the reduction-factor search re-checks the limits with ``dP_theo`` scaled by
    each ``k_red`` without averaging the data again.
    """
    base = (levels['P_ss0'] + levels['P_ss3']) / 2.0
    d = abs(capacity_mw) * k_red
    up = levels['P_ss1'] - base
    down = levels['P_ss2'] - base
    lo_u, hi_u = limits['up']
    lo_d, hi_d = limits['down']
    rows = [
        bounded('1', 'dP_ss_up', up, d * (1 + lo_u), d * (1 + hi_u), 'MW', d),
        bounded('1', 'dP_ss_down', down, d * (lo_d - 1), d * (hi_d - 1), 'MW', d),
    ]
    return rows, dict(levels, dP_ss_up=up, dP_ss_down=down)


def score_step_run(result, t, f, p, signals, meta, settings, data, partial=False):
    """
    Score an FCR-N step run into ``result`` (the step kind's scorer, :mod:`kaplan_fcr_ros.kinds`):
    Requirement 1 and ``K_red,ss``, the largest factor on ``dP_theo`` with which both rows pass
    (searched on the levels averaged once).
    """
    capacity = meta_capacity(meta)
    limits = data['limits']['fcr_n_step']
    windows = {k: tuple(v) for k, v in (meta.get('events') or {})['windows'].items()}
    rows, levels = score_fcr_n_step(t, p, windows, capacity, limits, settings)
    result.results += rows
    k_min, k_max = reduction_range('fcr-n', data)
    k_ss = largest_factor(lambda k: all(r.passed for r in step_rows(
        levels, capacity, limits, k)[0]), k_min, k_max, step=settings.reduction_step)
    result.reduction = {'k_red_ss': k_ss}
    result.info = {'levels': levels, 'windows': windows,
                   'window_s': settings.steady_state_window_s}
