"""Sine fit, F(jw), and Requirements 8, 9, 10 against independent computations."""

import numpy as np
import pytest

from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.evaluation.sine import (fit_sine, power_system, score_sine_set,
                                            sine_period)
from kaplan_fcr_ros.signals.editions import load_edition

PERIODS = [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]
D = 4.0  # dP_theo (MW), FCR-N


def synthetic_period(period, F, centre=50.0, amplitude_hz=0.1, periods=7, noise=0.0):
    """Frequency sine and the power a unit with normalised response F would give."""
    t = np.arange(int(periods * period * 100)) * 0.01
    w = 2 * np.pi / period
    f = centre + amplitude_hz * np.sin(w * t)
    # e = f_ref - f = -amplitude sin(w t); P responds to e with gain |F| D/0.1 and phase arg F.
    gain = abs(F) * D / 0.1
    p = 30.0 + gain * amplitude_hz * np.sin(w * t + np.pi + np.angle(F))
    if noise:
        p = p + noise * np.random.default_rng(1).standard_normal(len(t))
    return t, f, p


def test_fit_recovers_a_known_sine():
    t = np.arange(0, 200, 0.01)
    y = 3.0 + 1.7 * np.sin(2 * np.pi * t / 40 + 0.6)
    a, phi, c, _ = fit_sine(t, y, 40.0)
    assert (a, phi, c) == pytest.approx((1.7, 0.6, 3.0), abs=1e-9)


@pytest.mark.parametrize('F', [0.8 * np.exp(-1j * np.radians(35)),
                               0.3 * np.exp(-1j * np.radians(150))])
def test_period_fit_gives_normalised_response(F):
    t, f, p = synthetic_period(40.0, F)
    row = sine_period(t, f, p, 40.0, 80.0, 'fcr-n', D)
    assert row['gain_normalized'] == pytest.approx(abs(F), rel=1e-9)
    assert row['phase_deg'] == pytest.approx(np.degrees(np.angle(F)), abs=1e-6)
    assert row['amplitude_mw'] == pytest.approx(abs(F) * D, rel=1e-9)
    assert row['linearity'] < 1e-6  # a pure sine is perfectly linear


def test_fme_correction_multiplies_first_order_lag():
    t, f, p = synthetic_period(25.0, 1.0 + 0j)
    row = sine_period(t, f, p, 25.0, 50.0, 'fcr-n', D, t_fme_s=1.0)
    w = 2 * np.pi / 25.0
    assert row['F'] == pytest.approx(1 / (1 + 1j * w), rel=1e-9)


def test_noisy_response_fails_linearity():
    t, f, p = synthetic_period(40.0, 0.05 + 0j, noise=0.5)
    row = sine_period(t, f, p, 40.0, 80.0, 'fcr-n', D)
    assert row['linearity'] > 1.0


def rows_for(F_of_s):
    rows = []
    for period in PERIODS:
        F = F_of_s(2j * np.pi / period)
        t, f, p = synthetic_period(period, F, periods=3)
        rows.append(sine_period(t, f, p, period, period, 'fcr-n', D))
    return rows


@pytest.mark.parametrize('T', [2.0, 8.0])
def test_margins_match_independent_computation_for_rational_F(T):
    # F(s) = 1/(1 + T s): margins from the exact F on the tested frequency range versus the
    # scorer's interpolated curve; tolerance 1 % (interpolation between tested periods).
    def F(s):
        return 1 / (1 + T * s)
    edition = load_edition('2025')
    settings = EvaluationSettings(t_fme_s=0.0)
    results, info = score_sine_set(rows_for(F), 'fcr-n', edition['limits'],
                                   edition['power_system'], settings, 0.9)
    q = {r.quantity: r for r in results}
    w = np.logspace(np.log10(2 * np.pi / 300), np.log10(2 * np.pi / 10), 20000)
    ps = edition['power_system']
    stab = dict(ps['cases']['fcr-n']['stability'], f0_hz=50.0, k_f_pu_hz=0.01)
    perf = dict(ps['cases']['fcr-n']['performance'], f0_hz=50.0, k_f_pu_hz=0.01)
    # Independent: G(jw) written out from requirements.md, not via power_system().
    g_stab = (600 / 0.1) * (50 / 23000) / (2 * 5.2174 * 1j * w + 0.01 * 50)
    np.testing.assert_allclose(g_stab, power_system(stab, w), rtol=1e-12)
    margin = np.min(np.abs(1 + F(1j * w) * g_stab))
    assert q['stability_margin'].value == pytest.approx(margin, rel=0.01)
    g_perf = (600 / 0.1) * (50 / 42000) / (2 * 4.5238 * 1j * w + 0.01 * 50)
    np.testing.assert_allclose(g_perf, power_system(perf, w), rtol=1e-12)
    inv_d_in = np.abs(1 + 70j * w)
    # Requirement 9's verdict: "for all w" between the tested periods, where F is measured
    # (the study's evaluation; requirements.md, Requirement 9): the exact F on 300 s .. 10 s.
    exact_in = np.min((inv_d_in - 0.95 * np.abs(g_perf / (1 + F(1j * w) * g_perf))) / inv_d_in)
    assert q['performance_margin'].value == pytest.approx(exact_in, abs=0.005)
    assert q['performance_margin'].passed == (exact_in > 0)
    assert q['performance_margin_tested_range'].value == q['performance_margin'].value
    assert 'performance_margin_extended' not in q  # no extrapolation by default
    # The advice beyond the tested periods (performance_extension_decades = 1): one decade
    # each side (3000 s .. 1 s). Below 2 pi/300 s the first-order extension through F(300 s)
    # is exact for this F; above 2 pi/10 s F is held at F(10 s). Independent: the exact F up
    # to w_hi, the held value beyond; 0.005 for the interpolation between periods.
    advised, _ = score_sine_set(rows_for(F), 'fcr-n', edition['limits'],
                                edition['power_system'],
                                settings.with_(performance_extension_decades=1.0), 0.9)
    a = {r.quantity: r for r in advised}
    w9 = np.logspace(np.log10(2 * np.pi / 3000), np.log10(2 * np.pi / 1), 40000)
    w_hi = 2 * np.pi / 10
    held = F(1j * np.minimum(w9, w_hi))
    g_perf = (600 / 0.1) * (50 / 42000) / (2 * 4.5238 * 1j * w9 + 0.01 * 50)
    inv_d = np.abs(1 + 70j * w9)

    def margin9(F_w):
        return np.min((inv_d - 0.95 * np.abs(g_perf / (1 + F_w * g_perf))) / inv_d)
    assert a['performance_margin_extended'].value == pytest.approx(margin9(held), abs=0.005)
    assert a['performance_margin_extended'].passed is None  # advice: never the verdict
    assert a['performance_margin'].value == q['performance_margin'].value
    assert a['performance_margin'].passed == q['performance_margin'].passed
    # Holding the short-period end value is the conservative side for this F: never above
    # the margin of the exact F over the same grid.
    assert a['performance_margin_extended'].value <= margin9(F(1j * w9)) + 0.005
    assert q['stability_margin'].passed == (margin >= 0.4085)


def test_slow_unit_fails_stability_and_is_reported_failing():
    # A large lag (T = 40 s) with gain 1 and a transport delay swings G0 round -1.
    def F(s):
        return np.exp(-3 * s) / (1 + 40 * s)
    edition = load_edition('2025')
    results, _ = score_sine_set(rows_for(F), 'fcr-n', edition['limits'],
                                edition['power_system'], EvaluationSettings(t_fme_s=0), 0.9)
    q = {r.quantity: r for r in results}
    assert not q['stability_margin'].passed or not q['performance_margin'].passed


def test_sine_group_from_given_period_results_equals_scoring_them_again():
    # A programme scores every run first and hands the sine periods' results to the group
    # (score_sine_group(singles=...)); the group must be what scoring them again gives.
    from kaplan_fcr_ros.evaluation.score import score_run, score_sine_group
    items = []
    for period in (10, 25, 40, 90, 300):
        F = 0.9 * np.exp(-1j * 2 * np.pi / period * 2.0)  # 2 s of delay
        t, f, p = synthetic_period(period, F)
        meta = {'test': f'fcr-n-sine:{period}', 'kind': 'sine', 'product': 'fcr-n',
                'direction': 'both', 'period_s': period, 'capacity_mw': D, 'edition': '2025',
                'events': {'stationary_periods': 5}}
        items.append((t, {'frequency': f, 'power_mw': p}, meta))
    settings = EvaluationSettings()
    singles = [score_run(*item, settings, '2025') for item in items]
    given = score_sine_group(items, settings, '2025', singles=singles).to_dict()
    again = score_sine_group(items, settings, '2025').to_dict()
    assert given == again
    assert len(given['sine']) == 5 and given['reduction']['k_red_dyn'] is not None
    with pytest.raises(ValueError, match='2 results for 5 periods'):
        score_sine_group(items, settings, '2025', singles=singles[:2])
