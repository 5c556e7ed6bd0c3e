"""FCR-N step Requirement 1 on synthetic data, and data checks."""

import numpy as np
import pytest

from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.events import detect_ramp_events, detect_step_windows
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp, fcr_n_step

D = 3.0


def step_data(gain_up=1.0, gain_down=1.0):
    sig = fcr_n_step()
    d = np.clip(50.0 - sig.f, -0.1, 0.1) / 0.1
    p = 25.0 + D * np.where(d > 0, gain_up * d, gain_down * d)
    meta = {'test': 'fcr-n-step', 'kind': 'step', 'product': 'fcr-n', 'direction': 'both',
            'capacity_mw': D, 'edition': '2025',
            'events': {'windows': {k: list(v) for k, v in sig.events['windows'].items()}}}
    return sig.t, {'frequency': sig.f, 'power_mw': p}, meta


@pytest.mark.parametrize('gain_up,gain_down,up_ok,down_ok', [
    (1.0, 1.0, True, True),     # exact theoretical response
    (0.96, 1.19, True, True),   # inside -5 % .. +20 % (up) and -20 % .. +5 % (down, mirrored)
    (0.94, 1.0, False, True),   # 6 % short up
    (1.0, 0.94, True, False),   # 6 % short down: (dP_ss,2 + D)/D = +0.06 > 0.05
])
def test_requirement_1_limits(gain_up, gain_down, up_ok, down_ok):
    t, signals, meta = step_data(gain_up, gain_down)
    result = score_run(t, signals, meta)
    q = {r.quantity: r for r in result.results}
    assert q['dP_ss_up'].value == pytest.approx(gain_up * D, rel=1e-9)
    assert q['dP_ss_down'].value == pytest.approx(-gain_down * D, rel=1e-9)
    assert (q['dP_ss_up'].passed, q['dP_ss_down'].passed) == (up_ok, down_ok)


def test_reduction_factor_is_the_largest_that_passes():
    # 6 % short down: (x + K D)/(K D) <= 0.05 needs K <= 0.94 D / (0.95 D) = 0.98947.
    t, signals, meta = step_data(1.0, 0.94)
    result = score_run(t, signals, meta)
    assert result.reduction['k_red_ss'] == pytest.approx(0.989, abs=0.001)


def test_nan_and_gaps_are_not_evaluable_never_a_pass():
    t, signals, meta = step_data()
    signals['power_mw'] = signals['power_mw'].copy()
    signals['power_mw'][5000] = np.nan
    result = score_run(t, signals, meta)
    assert not result.evaluable and not result.passed
    assert 'NaN' in result.notes[0]
    t, signals, meta = step_data()
    keep = (t < 400) | (t > 405)
    result = score_run(t[keep], {k: v[keep] for k, v in signals.items()}, meta)
    assert not result.evaluable and 'gap of 5.02 s' in result.notes[0]


def test_missing_capacity_is_not_evaluable():
    t, signals, meta = step_data()
    meta['capacity_mw'] = None
    result = score_run(t, signals, meta)
    assert not result.evaluable and 'capacity_mw' in result.notes[0]


def test_events_found_in_stretched_field_data():
    # A measured step test with the 49.9 Hz hold stretched by 90 s and 10 mHz noise.
    sig = fcr_n_step()
    t = sig.t
    f = np.where(t < 600, sig.f, np.interp(t - 90, t, sig.f))
    f[(t >= 600) & (t < 690)] = 49.9
    f = f + 0.003 * np.random.default_rng(2).standard_normal(len(t))
    windows = detect_step_windows(t, f)
    assert windows['P_ss1'][0] == pytest.approx(360.0, abs=0.3)
    assert windows['P_ss1'][1] == pytest.approx(750.0, abs=0.3)


def test_ramp_events_found_and_wrong_sequence_rejected():
    sig = fcr_d_ramp('down', combination=True)
    found = detect_ramp_events(sig.t, sig.f, 'down')
    for got, want in zip(found, sig.events['ramps']):
        assert got['start_s'] == pytest.approx(want['start_s'], abs=0.02)
        assert got['hold_until_s'] == pytest.approx(want['hold_until_s'], abs=0.02)
    from kaplan_fcr_ros.evaluation.series import NotEvaluable
    with pytest.raises(NotEvaluable, match='fcr-d-up-ramp'):
        detect_ramp_events(sig.t, sig.f, 'up')


def test_reduction_search_on_averaged_levels_matches_rescoring_the_data():
    # The K_red,ss search re-checks the limits on levels averaged once (steady.step_rows);
    # it must give exactly the rows score_fcr_n_step gives when it averages the data again.
    from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
    from kaplan_fcr_ros.evaluation.steady import score_fcr_n_step, step_rows
    from kaplan_fcr_ros.signals.editions import edition_limits
    t, signals, meta = step_data(0.93, 1.02)  # 7 % short up: passes only with K_red < 1
    windows = {k: tuple(v) for k, v in meta['events']['windows'].items()}
    limits, settings = edition_limits('2025')['fcr_n_step'], EvaluationSettings()
    _rows, levels = score_fcr_n_step(t, signals['power_mw'], windows, D, limits, settings)
    for k in (1.0, 0.99, 0.979, 0.95, 0.9):
        again, _ = score_fcr_n_step(t, signals['power_mw'], windows, D, limits, settings, k)
        fast, _ = step_rows(levels, D, limits, k)
        assert [r.to_dict() for r in fast] == [r.to_dict() for r in again], k
    # And the factor found: dP_ss,up = 0.93 D passes -5 % when 0.93 >= 0.95 k, k <= 0.97894.
    result = score_run(t, signals, meta)
    assert result.reduction['k_red_ss'] == pytest.approx(0.978, abs=1e-9)
