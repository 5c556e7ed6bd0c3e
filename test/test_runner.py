"""The in-process runner: steady start, lanes, determinism."""

import numpy as np
import pytest

from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.signals.sequences import Signal
from kaplan_fcr_ros.unit_config import UnitConfig


def short(request, seconds):
    n = int(seconds * 100)
    request.signal = Signal(request.signal.t[:n], request.signal.f[:n], request.signal.events)
    return request


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_combination_test_starts_in_steady_state(direction):
    # The FCR-D combination tests start at 49.9 / 50.1 Hz with FCR-N active (docs/model.md,
    # Simulation): the stabilisation period must hold no start-up transient.
    r = short(make_request(f'fcr-d-{direction}-ramp', 0.6, 0.08, fcr_n_droop=0.04), 29.0)
    res = simulate(r, progress=False)[0]
    for name in ('power_mw', 'gv_position', 'runner_angle', 'flow', 'gv_setpoint'):
        assert np.ptp(res[name]) < 1e-9, name
    # FCR-N fully activated from the first sample: GV = 0.6 +- 0.1 Hz / (50 Hz * 4 %).
    sign = 1 if direction == 'up' else -1
    assert res['gv_setpoint'][0] == pytest.approx(0.6 + sign * 0.05, abs=1e-12)


def test_lanes_give_the_same_result_one_by_one_or_together():
    unit = UnitConfig.load()
    requests = [
        short(make_request('fcr-n-sine:10', 0.75, 0.04, unit=unit), 40),
        short(make_request('fcr-d-up-ramp', 0.45, 0.04,
                           unit=unit.with_overrides({'waterway.water_time_constant_s': 0.5})),
              60),
        short(make_request('fcr-d-down-ramp', 0.7, 0.08, fcr_n_droop=0.04,
                           unit=unit.with_overrides({'governor.feedback': 'active_power'})),
              50),
    ]
    together = simulate(requests, progress=False)
    for request, batched in zip(requests, together):
        alone = simulate(request, progress=False)[0]
        assert len(alone.t) == len(batched.t)
        for name in alone.signals:
            np.testing.assert_allclose(batched[name], alone[name], rtol=0, atol=1e-12,
                                       err_msg=name)


def test_repeated_run_is_bit_identical():
    a = simulate(short(make_request('fcr-d-up-ramp', 0.62, 0.04), 60), progress=False)[0]
    b = simulate(short(make_request('fcr-d-up-ramp', 0.62, 0.04), 60), progress=False)[0]
    for name in a.signals:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_ramp_activates_power_up_and_mode_shift_runs():
    res = simulate(short(make_request('fcr-d-up-ramp', 0.45, 0.04), 60), progress=False)[0]
    t, f, p = res
    assert p[int(38 * 100)] > p[0] + 5.0  # ramp 1 activates several MW
    assert res['performance_up'].any() and not res['performance_down'].any()


def test_fcr_n_step_settles_near_theoretical_capacity():
    r = make_request('fcr-n-step', 0.6, 0.04)
    res = simulate(r, progress=False)[0]
    t, f, p = res
    window = lambda a, b: p[(t >= a) & (t < b)].mean()  # noqa: E731
    p0, p1, p3 = window(300, 360), window(600, 660), window(1200, 1260)
    dp1 = p1 - (p0 + p3) / 2
    # Dead band and backlash cost a little activation; within 10 % of dP_theo.
    assert dp1 == pytest.approx(res.metadata['capacity_mw'], rel=0.10)
