"""Rigid nonlinear water column (docs/model.md, "Waterway")."""

import numpy as np
import pytest

from kaplan_fcr_ros.model.waterway import WaterColumn

DT = 0.01


@pytest.mark.parametrize('t_w', [0.01, 1.2, 2.0])
def test_steady_state_power_equals_gate(t_w):
    # In steady state Q = G, h = 1 and P = P_ss = G.
    w = WaterColumn(1, t_w, 0.0, DT)
    w.reset(np.array([0.3]))
    for _ in range(2000):
        w.step(np.array([0.62]))
    assert w.power()[0] == pytest.approx(0.62, rel=1e-9)
    assert w.head()[0] == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize('g0,t_w', [(0.6, 1.2), (0.4, 2.0), (0.8, 0.5)])
def test_small_step_follows_linearization(g0, t_w):
    # Linearized (1 - G0 T_W s)/(1 + 0.5 G0 T_W s): step response dG (1 - 3 exp(-t/tau)),
    # tau = 0.5 G0 T_W (docs/model.md). The gate changes at the first step; output sample
    # j >= 1 is then (j - 1) dt after the change.
    dg = 1e-4
    w = WaterColumn(1, t_w, 0.0, DT)
    w.reset(np.array([g0]))
    p0 = w.power()[0]
    out = []
    for _ in range(1000):
        w.step(np.array([g0 + dg]))
        out.append(w.power()[0] - p0)
    t = np.arange(1000) * DT
    expected = dg * (1 - 3 * np.exp(-t / (0.5 * g0 * t_w)))
    # Nonlinearity is second order in dg: 1 % of the step covers it.
    np.testing.assert_allclose(out, expected, atol=0.01 * dg)
    assert out[0] == pytest.approx(-2 * dg, rel=0.01)  # non-minimum phase: wrong way first


def test_compensation_filter_delays_gate():
    # T_comp = 1.2387 s (the study's Sim C): after one time constant 63 % of a gate step.
    w = WaterColumn(1, 1.2, 1.2387, DT)
    w.reset(np.array([0.5]))
    for _ in range(124):
        w.step(np.array([0.6]))
    assert (w.gate[0] - 0.5) / 0.1 == pytest.approx(1 - np.exp(-1.24 / 1.2387), abs=1e-3)


def test_gate_near_zero_is_guarded():
    w = WaterColumn(1, 1.2, 0.0, DT)
    w.reset(np.array([0.5]))
    for _ in range(100):
        w.step(np.array([0.0]))
    assert np.isfinite(w.power()).all() and np.isfinite(w.flow).all()
