"""Test sequences of docs/requirements.md, both editions, and the replay source."""

import numpy as np
import pytest

from kaplan_fcr_ros.signals import parse_test
from kaplan_fcr_ros.signals.replay import resample
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp, fcr_n_step, sine

DT = 0.01


def at(signal, t):
    return signal.f[int(round(t / DT))]


@pytest.mark.parametrize('edition', ['2023', '2025'])
def test_fcr_n_step_sequence_levels_and_length(edition):
    s = fcr_n_step(edition)
    # requirements.md: 0 50.0, 0.5 min 49.95, 1 min 50.0, 6 min 49.9, 11 min 50.1, 16 min 50.0,
    # end 21 min.
    assert len(s.t) == 21 * 60 * 100
    for t, f in [(10, 50.0), (45, 49.95), (100, 50.0), (400, 49.9), (700, 50.1), (1000, 50.0)]:
        assert at(s, t) == f
    assert at(s, 360.0) == 49.9 and at(s, 359.99) == 50.0  # the step is at exactly 6 min


def test_fcr_n_endurance_holds_are_15_minutes():
    s = fcr_n_step(endurance=True)
    assert len(s.t) == 41 * 60 * 100  # requirements.md endurance column: end at 41 min
    assert s.events['windows']['P_ss2'][:2] == (1260.0, 2160.0)


def test_fcr_d_up_ramps_follow_rates_and_targets():
    s = fcr_d_ramp('up', combination=True)
    ramps = {r['ramp']: r for r in s.events['ramps']}
    assert at(s, 10.0) == pytest.approx(49.9)
    assert at(s, 34.0) == pytest.approx(49.45)
    assert at(s, 300.0) == pytest.approx(49.5)
    assert at(s, 720.0) == pytest.approx(49.0)
    assert at(s, 1200.0) == pytest.approx(49.7)
    assert at(s, 1600.0) == pytest.approx(49.89)
    # Ramp 5 runs at 0.24 Hz/s from 690 s: 49.9 - 0.24 * 2 s at 692 s.
    assert at(s, 692.0) == pytest.approx(49.9 - 0.48, abs=1e-9)
    # Ramps 7 and 8 by the rate, not the published end times.
    assert ramps[7]['end_s'] - ramps[7]['start_s'] == pytest.approx(0.3 / 0.24)
    assert ramps[8]['end_s'] - ramps[8]['start_s'] == pytest.approx(0.19 / 0.24)
    assert len(s.t) == 1650 * 100


def test_fcr_d_down_mirrors_up_about_50_hz():
    up, down = fcr_d_ramp('up'), fcr_d_ramp('down')
    np.testing.assert_allclose(down.f - 50.0, 50.0 - up.f, atol=1e-12)
    assert len(up.t) == 1050 * 100  # without the combination ramps


def test_fcr_d_endurance_stretches_ramp_3_hold_to_900_s():
    s = fcr_d_ramp('up', endurance=True)
    ramps = {r['ramp']: r for r in s.events['ramps']}
    assert ramps[4]['start_s'] - ramps[3]['start_s'] == 900.0
    assert len(s.t) == (1050 + 600) * 100


@pytest.mark.parametrize('product,centre', [('fcr-n', 50.0), ('fcr-d-up', 49.7),
                                            ('fcr-d-down', 50.3)])
def test_sine_centre_amplitude_and_periods(product, centre):
    s = sine(product, 40.0)
    assert s.events['periods'] == 7 and s.events['stationary_periods'] == 5
    assert len(s.t) == 7 * 40 * 100
    assert s.f.max() == pytest.approx(centre + 0.1, abs=1e-9)
    assert s.f.min() == pytest.approx(centre - 0.1, abs=1e-9)


def test_test_names_parse_and_bad_names_say_what_is_expected():
    assert parse_test('fcr-d-down-sine:25').period_s == 25.0
    assert parse_test('fcr-d-up-ramp').direction == 'up'
    with pytest.raises(ValueError, match='expected one of fcr-n-step'):
        parse_test('fcr-n-ramp')
    with pytest.raises(ValueError, match='expected fcr-n-sine:PERIOD'):
        parse_test('fcr-n-sine:abc')


def test_resample_to_100_hz_is_linear_interpolation():
    t = np.arange(0, 10, 0.1)  # 10 Hz
    f = 50 + 0.01 * t
    grid, values = resample(t, f)
    assert grid[1] - grid[0] == pytest.approx(DT)
    np.testing.assert_allclose(values, 50 + 0.01 * grid, atol=1e-12)


def test_resample_rejects_gaps_nan_and_non_hz():
    t = np.array([0.0, 0.1, 5.0])
    with pytest.raises(ValueError, match='gap of 4.900 s'):
        resample(t, np.full(3, 50.0))
    with pytest.raises(ValueError, match='NaN'):
        resample(np.array([0.0, 0.1]), np.array([50.0, np.nan]))
    with pytest.raises(ValueError, match='outside 45-55 Hz'):
        resample(np.array([0.0, 0.1]), np.array([0.0, 0.1]))
