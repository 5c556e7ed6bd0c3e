"""FCR-D ramp requirements on synthetic signals with closed-form answers."""

import numpy as np
import pytest

from kaplan_fcr_ros.evaluation.ramp import score_fcr_d_ramp
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.signals.editions import load_edition
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp

D = 10.0     # dP_theo (MW)
P0 = 30.0    # power at zero FCR-D activation (MW)
TAU = 2.0    # first-order time constant of the synthetic unit (s)
TR = 0.4 / 0.24  # ramp 5 reaches full FCR-D activation (49.5 Hz) after 1.667 s


def first_order_ramp(t):
    """Closed-form response of 1/(1 + TAU s) to u = min(t/TR, 1), t >= 0."""
    t = np.asarray(t, dtype=float)
    rising = (t - TAU * (1 - np.exp(-t / TAU))) / TR
    held = 1 - (TAU / TR) * (np.exp(-(t - TR) / TAU) - np.exp(-t / TAU))
    return np.where(t < TR, rising, held)


def first_order_energy(t):
    """Closed-form integral of ``first_order_ramp`` from 0 to t (t >= TR)."""
    part1 = (TR ** 2 / 2 - TAU * TR + TAU ** 2 * (1 - np.exp(-TR / TAU))) / TR
    part2 = (t - TR) - (TAU / TR) * (TAU * (1 - np.exp(-(t - TR) / TAU))
                                     - TAU * (np.exp(-TR / TAU) - np.exp(-t / TAU)))
    return part1 + part2


def synthetic(direction='up', overshoot=True, tau=None):
    sig = fcr_d_ramp(direction)
    t, f = sig.t, sig.f
    sign = 1.0 if direction == 'up' else -1.0
    activation = np.clip((sign * (50.0 - f) - 0.1) / 0.4, 0.0, 1.0)
    p = P0 + sign * D * activation
    ramps = {r['ramp']: r for r in sig.events['ramps']}
    t0 = ramps[5]['start_s']
    fast = (t >= t0) & (t < ramps[6]['start_s'])
    p[fast] = P0 + sign * D * first_order_ramp(t[fast] - t0)
    if overshoot:
        # After ramp 1 (t1 = 30 s): dP = D g(tau), tau = t - t_nadir, t_nadir = t1 + 4.4 s:
        # g = 0.8 + 0.1 tau (0..2 s), then 1.0 - 0.1 (tau - 2) down to 0 at tau = 12 s.
        t1 = ramps[1]['start_s']
        tn = t1 + 4.4
        tau_ = t - tn
        g = np.where(tau_ < 2, 0.8 + 0.1 * tau_, np.maximum(1.0 - 0.1 * (tau_ - 2), 0.0))
        g = np.where(tau_ < 0, np.clip(0.8 * (t - t1) / 4.4, 0, None), g)
        window = (t >= t1) & (t < ramps[3]['start_s'])
        p[window] = P0 + sign * D * g[window]
    modes = np.zeros_like(t, dtype=bool)
    for start in (ramps[1]['start_s'] + 0.75, ramps[5]['start_s'] + 0.5):
        modes[(t >= start) & (t < start + 10.0)] = True
    return t, f, p, sig.events['ramps'], modes


def rows_by_quantity(rows):
    return {r.quantity: r for r in rows}


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_first_order_activation_has_closed_form_dp_and_energy(direction):
    t, f, p, ramps, modes = synthetic(direction)
    rows, info = score_fcr_d_ramp(t, f, p, ramps, direction, D, load_edition('2025')['limits'],
                                  EvaluationSettings(), modes=modes)
    q = rows_by_quantity(rows)
    # dP_7.5s = D y(7.5), E_7.5s = D int_0^7.5 y dt (closed form above).
    assert q['dP_7.5s'].value == pytest.approx(D * first_order_ramp(7.5), rel=1e-6)
    assert q['E_7.5s'].value == pytest.approx(D * first_order_energy(7.5), rel=1e-4)
    # 0.86 D and 3.2 s D: y(7.5) = 0.96 passes; E = 6.0 D passes.
    assert q['dP_7.5s'].passed and q['E_7.5s'].passed
    assert q['dP_ss'].value == pytest.approx((1 if direction == 'up' else -1) * D, rel=1e-9)
    assert q['dP_ss'].passed


def test_overshoot_energy_matches_hand_integral():
    # Excess over min(|dP_nadir|, 0.5 D) = 0.5 D: int_0^2 (0.3 + 0.1 tau) + int_2^7
    # (0.5 - 0.1 (tau - 2)) = 0.8 + 1.25 = 2.05 (x D) MWs.
    t, f, p, ramps, modes = synthetic()
    rows, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, load_edition('2025')['limits'],
                               EvaluationSettings(), modes=modes)
    q = rows_by_quantity(rows)
    assert q['dP_nadir'].value == pytest.approx(0.8 * D, rel=1e-6)
    assert q['E_overshoot'].value == pytest.approx(2.05 * D, rel=1e-3)
    assert q['E_overshoot'].passed  # C = 2.5 s in 2025
    rows, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, load_edition('2023')['limits'],
                               EvaluationSettings(), modes=modes)
    assert not rows_by_quantity(rows)['E_overshoot'].passed  # C = 1.7 s in 2023


def test_slow_unit_fails_activation_and_gets_a_reduction_factor():
    # Scaling the whole response to 80 %: dP_7.5s = 0.8 * 0.96 D < 0.86 D fails; the largest
    # K_red,dyn is then dP_7.5s / (0.86 D) = 0.893 (energy limit 3.2 s is far away).
    t, f, p, ramps, modes = synthetic(overshoot=False)
    p = P0 + 0.8 * (p - P0)
    rows, info = score_fcr_d_ramp(t, f, p, ramps, 'up', D, load_edition('2025')['limits'],
                                  EvaluationSettings(), modes=modes)
    q = rows_by_quantity(rows)
    assert not q['dP_7.5s'].passed
    assert not q['dP_ss'].passed  # 0.8 D < 0.95 D
    expected = 0.8 * first_order_ramp(7.5) / 0.86
    assert info['k_red_dyn'] == pytest.approx(expected, abs=0.001)
    assert info['k_red_ss'] == pytest.approx(0.8 / 0.95, abs=0.001)


def test_mode_shift_rules_are_checked():
    t, f, p, ramps, modes = synthetic()
    limits = load_edition('2025')['limits']
    rows, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, limits, EvaluationSettings(),
                               modes=modes)
    q = rows_by_quantity(rows)
    assert q['mode_sequence'].passed and q['performance_on_max_s'].passed
    long_on = modes.copy()
    long_on[(t >= 30.75) & (t < 45.0)] = True  # 14 s on: breaks the 10 s rule
    long_on[(t >= 100.0) & (t < 101.0)] = True  # on again in ramp 3: not blocked
    rows, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, limits, EvaluationSettings(),
                               modes=long_on)
    q = rows_by_quantity(rows)
    assert not q['performance_on_max_s'].passed
    assert not q['performance_block_min_s'].passed
    assert not q['mode_sequence'].passed and 'ramps 3-4' in q['mode_sequence'].note


def test_decaying_activation_fails_requirement_12():
    t, f, p, ramps, modes = synthetic()
    r = {x['ramp']: x for x in ramps}
    hold = (t >= r[3]['end_s']) & (t < r[3]['hold_until_s'])
    p = p.copy()
    p[hold] -= D * 0.3 * (t[hold] - r[3]['end_s']) / 300.0  # loses 30 % over the hold
    rows, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, load_edition('2025')['limits'],
                               EvaluationSettings(), modes=modes)
    assert not rows_by_quantity(rows)['activation_retained'].passed


def test_partial_data_gives_the_requirements_already_determinable():
    # 400 s into the sequence: deactivation (needs 74.4 s) and the ramp-3 hold (390 s) are
    # determinable; Requirement 1 (P_ss,4 ends at 690 s), 2 and 3 (ramp 5) and 13 (ramps 1-6)
    # are pending: three blocks (no combination ramps in this test).
    t, f, p, ramps, modes = synthetic()
    cut = t < 400.0
    limits = load_edition('2025')['limits']
    rows, info = score_fcr_d_ramp(t[cut], f[cut], p[cut], ramps, 'up', D, limits,
                                  EvaluationSettings(), modes=modes[cut], partial=True)
    assert {r.requirement for r in rows} == {'4', '12'}
    assert len(info['pending']) == 3
    full, _ = score_fcr_d_ramp(t, f, p, ramps, 'up', D, limits, EvaluationSettings(),
                               modes=modes)
    early = {r.quantity: r.value for r in rows}
    assert early['E_overshoot'] == next(r.value for r in full if r.quantity == 'E_overshoot')
    from kaplan_fcr_ros.evaluation.series import NotEvaluable
    with pytest.raises(NotEvaluable):
        score_fcr_d_ramp(t[cut], f[cut], p[cut], ramps, 'up', D, limits,
                         EvaluationSettings(), modes=modes[cut])
