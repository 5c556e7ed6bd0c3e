"""Servo nonlinearities, each on its own (docs/model.md, "Servos")."""

import numpy as np
import pytest

from kaplan_fcr_ros.model.servo import Servo

DT = 0.01


def servo(**kw):
    params = dict(time_constant_s=0.8, delay_s=0.0, backlash_pu=0.0, dead_band_pu=0.0,
                  rate_open_pu_s=10.0, rate_close_pu_s=10.0)
    params.update(kw)
    s = Servo(1, dt=DT, **params)
    s.reset(np.array([0.5]))
    return s


def run(s, setpoints):
    out = []
    for u in setpoints:
        s.step(np.array([u]))
        out.append((s.position[0], s.measured[0]))
    return np.array(out)


def test_lag_matches_first_order_step_response():
    # Exact discretization: x(k dt) = x0 + du (1 - exp(-k dt / T_s)), T_s = 0.8 s.
    trace = run(servo(), [0.6] * 300)
    k = np.arange(1, 301)
    expected = 0.5 + 0.1 * (1 - np.exp(-k * DT / 0.8))
    np.testing.assert_allclose(trace[:, 0], expected, atol=1e-12)


def test_dead_band_holds_position_for_small_errors():
    # Total width DB = 0.01: errors below DB/2 = 0.005 do not move the piston.
    trace = run(servo(dead_band_pu=0.01), [0.504] * 500)
    assert np.all(trace[:, 0] == 0.5)


def test_dead_band_leaves_half_width_offset():
    # A 0.02 step settles DB/2 short of the setpoint: 0.5 + 0.02 - 0.005.
    trace = run(servo(dead_band_pu=0.01), [0.52] * 3000)
    assert trace[-1, 0] == pytest.approx(0.515, abs=1e-9)


def test_rate_limit_caps_speed():
    # RL_open = 0.05 pu/s and RL_close = 0.03 pu/s: a large step moves exactly at that rate.
    up = run(servo(rate_open_pu_s=0.05, rate_close_pu_s=0.03), [0.9] * 100)
    assert up[-1, 0] == pytest.approx(0.5 + 0.05 * 1.0, abs=1e-12)
    down = run(servo(rate_open_pu_s=0.05, rate_close_pu_s=0.03), [0.1] * 100)
    assert down[-1, 0] == pytest.approx(0.5 - 0.03 * 1.0, abs=1e-12)


def test_backlash_width_between_piston_and_measured_position():
    s = servo(backlash_pu=0.012)
    up = run(s, [0.6] * 400)
    # Moving up, the measured position trails the piston by BL/2 = 0.006.
    assert up[-1, 0] - up[-1, 1] == pytest.approx(0.006, abs=1e-9)
    # Reversing by less than BL does not move the measured position at all.
    piston = up[-1, 0]
    back = run(s, [piston - 0.010] * 800)
    assert back[-1, 1] == pytest.approx(up[-1, 1], abs=1e-12)


def test_delay_shifts_response_by_whole_samples():
    # T_del = 0.2 s = 20 samples of 10 ms: the first 20 outputs do not move, the 21st does.
    trace = run(servo(delay_s=0.2), [0.6] * 40)
    assert np.all(trace[:20, 0] == 0.5)
    assert trace[20, 0] > 0.5
    undelayed = run(servo(), [0.6] * 20)
    np.testing.assert_array_equal(trace[20:40, 0], undelayed[:, 0])


def test_per_lane_parameters_are_independent():
    s = Servo(2, time_constant_s=[0.8, 0.2], delay_s=[0.0, 0.1], backlash_pu=0.0,
              dead_band_pu=0.0, rate_open_pu_s=1.0, rate_close_pu_s=1.0, dt=DT)
    s.reset(np.array([0.5, 0.5]))
    for _ in range(5):
        s.step(np.array([0.6, 0.6]))
    assert s.position[0] > 0.5 and s.position[1] == 0.5  # lane 1 still inside its delay


def test_bad_time_constant_is_named():
    with pytest.raises(ValueError, match='time_constant_s'):
        servo(time_constant_s=0.0)


def test_servo_params_are_read_from_the_unit_by_block_name():
    # config/units/study_unit.yaml (docs/model.md servo table): runner delay 1.0 s, GV 0.2 s.
    from kaplan_fcr_ros.model.servo import ServoParams
    from kaplan_fcr_ros.unit_config import UnitConfig
    unit = UnitConfig.load()
    runner = ServoParams.from_unit(unit, 'runner_servo')
    assert runner.delay_s.tolist() == [1.0] and runner.dead_band_pu.tolist() == [0.0065]
    lanes = [unit, unit.with_overrides({'guide_vane_servo.delay_s': 0.35})]
    gv = ServoParams.from_unit(lanes, 'guide_vane_servo')
    s = Servo.from_params(gv, 2, DT)
    assert s.delay.tolist() == [20, 35]
    assert s.max_close.tolist() == [-0.05 * DT, -0.05 * DT]
