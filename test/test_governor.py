"""PI-with-droop controllers, bands, mode shifting and feedback variants (docs/model.md)."""

import numpy as np
import pytest

from kaplan_fcr_ros.model.governor import FcrGovernor, band_errors

DT = 0.01
CAM_GV = np.linspace(0, 1, 101)
CAM_P = np.linspace(0, 1, 101) ** 1.5  # any increasing curve


def governor(n=1, droop=(0.04, 0.04, 0.04, 0.04, 0.04), enabled=(1, 0, 0, 0, 0), k=0.25,
             t_stab=31.0, k_perf=None, t_perf=1.9, mode_shift=False, feedback='guide_vane',
             setpoint=0.6):
    return FcrGovernor(n, setpoint, droop, np.array(enabled, dtype=bool), k, t_stab,
                       k if k_perf is None else k_perf, t_perf, mode_shift, 0.2, 10.0, 300.0,
                       feedback, 30.0, CAM_GV, CAM_P, DT)


def test_bands_follow_the_products():
    # docs/model.md band table; errors are Hz / 50.
    e = band_errors(np.array([50.0, 49.95, 49.7, 49.3, 50.3, 50.7])) * 50
    np.testing.assert_allclose(e[:, 0], [0, 0.05, 0.1, 0.1, -0.1, -0.1], atol=1e-12)
    np.testing.assert_allclose(e[:, 1], [0, 0, 0.2, 0.4, 0, 0], atol=1e-12)
    np.testing.assert_allclose(e[:, 2], [0, 0, 0, 0, -0.2, -0.4], atol=1e-12)
    np.testing.assert_allclose(e[:, 3], [0, 0, 0, 0.2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(e[:, 4], [0, 0, 0, 0, 0, -0.2], atol=1e-12)


@pytest.mark.parametrize('droop', [0.0133, 0.04])
def test_steady_state_gain_is_inverse_droop(droop):
    g = governor(droop=(droop,) * 5)
    g.reset(np.array([50.0]))
    for _ in range(60000):  # 600 s >> (1 + K) T = 38.75 s
        u = g.step(np.array([49.95]))
    # dY = (0.05 Hz / 50 Hz) / Ep
    assert u[0] - 0.6 == pytest.approx(0.001 / droop, rel=1e-6)


@pytest.mark.parametrize('period', [10.0, 40.0, 150.0])
def test_frequency_response_matches_transfer_function(period):
    # y/e = (1/Ep)(K T s + 1)/((K + 1) T s + 1), K = 0.25, T = 31 s, Ep = 0.04.
    ep, k, t = 0.04, 0.25, 31.0
    g = governor()
    g.reset(np.array([50.0]))
    n = int(round(6 * period / DT))
    time = np.arange(n) * DT
    f = 50.0 - 0.05 * np.sin(2 * np.pi * time / period)
    y = np.array([g.step(np.array([fk]))[0] for fk in f]) - 0.6
    w = 2 * np.pi / period
    last = time >= 3 * period  # fit the last three periods
    basis = np.column_stack([np.sin(w * time), np.cos(w * time), np.ones(n)])[last]
    a, b, _ = np.linalg.lstsq(basis, y[last], rcond=None)[0]
    measured = complex(a, b) / (0.05 / 50.0)
    expected = (1 / ep) * (k * t * 1j * w + 1) / ((k + 1) * t * 1j * w + 1)
    assert abs(measured) == pytest.approx(abs(expected), rel=0.02)
    assert np.angle(measured) == pytest.approx(np.angle(expected), abs=np.radians(1.0))


def _dip(times, depth_hz, direction=1, duration_s=3.0, total_s=700.0):
    t = np.arange(int(total_s / DT)) * DT
    f = np.full_like(t, 50.0)
    for start in times:
        f[(t >= start) & (t < start + duration_s)] = 50.0 - direction * depth_hz
    return t, f


def _modes(g, f):
    out = []
    for fk in f:
        g.step(np.array([fk]))
        out.append(g.performance[0].copy())
    return np.array(out)


def test_performance_mode_lasts_10_s_then_blocks_300_s_per_direction():
    g = governor(enabled=(0, 1, 1, 0, 0), mode_shift=True)
    g.reset(np.array([50.0]))
    # Up dips at 10 s (switches on, off at 20 s, blocked until 320 s), at 100 s (blocked) and
    # at 330 s (on again); a down dip at 150 s switches down on, whatever up's block.
    t, f = _dip([10.0, 100.0, 330.0], 0.25)
    f[(t >= 150.0) & (t < 153.0)] = 50.25
    modes = _modes(g, f)
    up, down = modes[:, 0], modes[:, 1]
    on = np.flatnonzero(np.diff(up.astype(int)) == 1) + 1
    off = np.flatnonzero(np.diff(up.astype(int)) == -1) + 1
    assert t[on[0]] == pytest.approx(10.0, abs=DT)
    assert t[off[0]] - t[on[0]] == pytest.approx(10.0, abs=DT)  # at most 10 s on
    assert not up[(t >= 100) & (t < 103)].any()  # blocked 300 s after switching off
    assert t[on[1]] == pytest.approx(330.0, abs=DT)  # unblocked at 320 s
    assert down[(t >= 150.0) & (t < 160.0)].all()  # down is independent of up's block


def test_mode_switch_is_bumpless():
    # A different performance gain (K 0.25 -> 0.45) must not make the output jump.
    g = governor(enabled=(0, 1, 1, 0, 0), mode_shift=True, k_perf=0.45, t_perf=0.2)
    g.reset(np.array([49.9]))
    t = np.arange(int(60 / DT)) * DT
    f = np.where(t < 1.0, 49.9, np.maximum(49.9 - 0.24 * (t - 1.0), 49.5))  # ramp 0.24 Hz/s
    u = np.array([g.step(np.array([fk]))[0] for fk in f])
    du = np.abs(np.diff(u))
    switch_on = int(np.argmax(t >= 1.0 + 0.1 / 0.24)) + 1
    switch_off = switch_on + 1000
    ramp_step = 0.24 * DT / 50 / 0.04 * 2  # a generous bound on one ramp tick's change
    assert du[switch_on - 2:switch_on + 2].max() < ramp_step
    assert du[switch_off - 2:switch_off + 2].max() < ramp_step


def test_active_power_feedback_reaches_power_target():
    # With dz/dt = (dY* - dP)/T_P the measured power change settles at dY* pu.
    g = governor(feedback='active_power')
    u0 = g.reset(np.array([50.0]))
    base = np.interp(0.6, CAM_GV, CAM_P)
    assert u0[0] == pytest.approx(0.6)
    for _ in range(100000):  # 1000 s, plant modelled as an ideal steady-state curve
        u = g.step(np.array([49.95]), np.interp(g.setpoint, CAM_GV, CAM_P))
    assert np.interp(u[0], CAM_GV, CAM_P) - base == pytest.approx(0.025, rel=1e-3)


def test_tabulated_feedback_inverts_the_cam_curve():
    g = governor(feedback='tabulated_guide_vane')
    g.reset(np.array([49.95]))
    u = g.step(np.array([49.95]))
    assert np.interp(u[0], CAM_GV, CAM_P) - np.interp(0.6, CAM_GV, CAM_P) == \
        pytest.approx(0.025, rel=1e-9)


def test_zero_droop_on_active_controller_is_an_error():
    with pytest.raises(ValueError, match='droop of fcr_n'):
        governor(droop=(0.0, 0.04, 0.04, 0.04, 0.04))


def test_governor_params_from_requests_match_the_operating_point():
    # A combination ramp (docs/requirements.md test rules): FCR-N and FCR-D at their droops,
    # LFSM at the FCR-D droop (lfsm_droop 0), mode shifting from the unit.
    from kaplan_fcr_ros.model.governor import GovernorParams
    from kaplan_fcr_ros.sim import make_request
    from kaplan_fcr_ros.unit_config import UnitConfig
    unit = UnitConfig.load().with_overrides({'governor.performance.gain': 0.4})
    requests = [make_request('fcr-d-up-ramp', 0.45, 0.08, fcr_n_droop=0.04, unit=unit),
                make_request('fcr-n-step', 0.6, 0.0133)]
    p = GovernorParams.from_requests(requests)
    np.testing.assert_array_equal(p.droop, [[0.04, 0.08, 0.08, 0.08, 0.08],
                                            [0.0133, 0, 0, 0, 0]])
    assert p.mode_shift == [True, False] and p.setpoint_gv == [0.45, 0.6]
    assert p.performance_gain.tolist() == [0.4, 0.25]
    g = FcrGovernor.from_params(p, 2, DT)
    assert g.enabled.tolist() == [[True] * 5, [True, False, False, False, False]]
