"""
Honest identification (issue 18, items 1 and 2): a parameter is determined only when the data
excite it and the model explains them; the residual is set against the logs' own noise; a
misfit names its tests and time ranges and gives no narrow interval.

The logs are made by our own model at a "truth" unit the fit does not know (as in
test_identify.py: an 80 s FCR-N step log at 1.33 % droop and four periods of the 25 s FCR-N
sine at 4 %, 10 Hz, power noise +-0.5 % of the reading, GV and blade noise +-0.1 % of travel),
so every expected value is the truth unit's own. The noise-level checks use numpy noise of a
stated sigma.
"""

import math

import numpy as np
import pytest

from kaplan_fcr_ros.identify import identify
from kaplan_fcr_ros.identify.honesty import (check_log, ljung_box, misfit_ranges,
                                             noise_estimate)
from kaplan_fcr_ros.identify.synthetic import steps_signal, write_log
from kaplan_fcr_ros.signals.sequences import sine as sine_signal
from kaplan_fcr_ros.unit_config import UnitConfig

BASE = UnitConfig.load()


def logs_of(folder, truth):
    unit = BASE.with_overrides(truth)
    step = write_log(folder / 'steps', 'replay:steps', 0.6, 0.0133, unit, signal=steps_signal(),
                     seed=1)
    sine = write_log(folder / 'sines', 'fcr-n-sine:25', 0.6, 0.04, unit,
                     signal=sine_signal('fcr-n', 25.0, periods=4), seed=2)
    return step, sine


class _Log:
    """The parts of a FitLog the noise and misfit checks read."""

    def __init__(self, t, f):
        self.t = t
        self.frequency_raw = (t, f)
        self.rate_hz = 1.0 / (t[1] - t[0])


def test_noise_comes_from_the_steady_holds():
    # 10 Hz, three 30 s holds; power settles exponentially after each step (tau 4 s) with
    # white noise sigma 0.05 MW: the later half of each hold, less a quadratic, gives sigma
    # back (360 samples: the standard error of a sigma estimate is sigma / sqrt(2 n) = 4 %).
    rng = np.random.default_rng(3)
    t = np.arange(900) * 0.1
    f = np.where(t < 30, 50.0, np.where(t < 60, 49.9, 50.1))
    level = np.where(t < 30, 30.0, np.where(t < 60, 34.0, 26.0))
    since = t - np.where(t < 30, 0.0, np.where(t < 60, 30.0, 60.0))
    power = level - 3.0 * np.exp(-since / 4.0) * (t >= 30) + rng.normal(0, 0.05, t.size)
    est = noise_estimate(_Log(t, f), 'power_mw', power)
    assert est['sigma'] == pytest.approx(0.05, rel=0.12)
    assert est['source'].startswith('steady holds') and len(est['holds']) == 3
    # no hold (a sine): the second-difference estimate, for white noise also sigma
    f_sine = 50 + 0.1 * np.sin(2 * np.pi * t / 25)
    est = noise_estimate(_Log(t, f_sine), 'power_mw', 30 + 5 * np.sin(2 * np.pi * t / 25)
                         + rng.normal(0, 0.05, t.size))
    assert est['source'].startswith('second differences')
    assert est['sigma'] == pytest.approx(0.05, rel=0.15)


def test_whiteness_and_misfit_ranges():
    rng = np.random.default_rng(4)
    t = np.arange(1000) * 0.1
    white = rng.normal(0, 1, t.size)
    assert ljung_box(white)[1] > 0.01
    # a 3-sigma bump of 4 s at 40-44 s: named within one window (2 s) of where it is
    bumped = white + np.where((t >= 40) & (t < 44), 3.0, 0.0)
    (start, stop, mean), = misfit_ranges(t, bumped, 10.0)
    assert 38 <= start <= 41 and 43 <= stop <= 46 and mean > 1.5
    assert misfit_ranges(t, white, 10.0) == []
    c = check_log(_Log(t, np.full_like(t, 50.0)), 'power_mw', 0.1 * bumped, 0.1)
    assert not c['explained'] and not c['white'] and c['misfits']


@pytest.fixture(scope='module')
def mismatch_logs(tmp_path_factory):
    # The GV closing rate differs (0.03 pu/s, the start unit's 0.05) and is not fitted.
    truth = {'guide_vane_servo.time_constant_s': 0.5, 'waterway.water_time_constant_s': 1.6,
             'guide_vane_servo.rate_close_pu_s': 0.03}
    return truth, logs_of(tmp_path_factory.mktemp('mismatch'), truth)


def test_a_structure_mismatch_is_flagged_and_no_interval_excludes_the_truth(tmp_path,
                                                                           mismatch_logs):
    truth, (step, sine) = mismatch_logs
    keys = ['guide_vane_servo.time_constant_s', 'guide_vane_servo.delay_s',
            'waterway.water_time_constant_s', 'guide_vane_servo.backlash_pu']
    result, _paths = identify([step, sine], BASE, keys, tmp_path / 'out', droop=[0.0133, 0.04],
                              global_samples=8, max_nfev=15)
    check = result['model_check']
    assert check['explained'] is False
    # The step log (the closing rate bites after the 50.1 Hz step at 32 s and the return to
    # 50 Hz at 56 s) is named with time ranges there; the power residual is well above noise.
    step_test = next(t for t in result['tests'] if t['name'] == step.stem)
    assert not step_test['explained']
    power = step_test['check']['power_mw']
    assert power['ratio'] > 1.3 and not power['white']
    assert any(30 <= a <= 40 for a, _b, _m in power['misfits'])
    assert any(step.stem in text and 'misfits at' in text for text in check['misfits'])
    for key in keys:
        p = result['parameters'][key]
        value = truth.get(key, BASE.get(key))
        assert p['determined'] is False and 'does not explain' in p['reason']
        assert p['ci'][0] <= value <= p['ci'][1], (key, p['ci'], value)


def test_an_unexcited_rate_limit_is_undetermined(tmp_path):
    # The GV opens at 0.03 pu/s at most in these logs (the truth's limit 0.08 is never
    # reached); the fit starts from 0.015, where the limit bites. Before issue 18 this gave
    # rate_open 0.0393, "determined", CI [0.0277, 0.0509].
    truth = {'guide_vane_servo.time_constant_s': 0.6, 'guide_vane_servo.rate_open_pu_s': 0.08}
    step, _sine = logs_of(tmp_path / 'logs', truth)
    start = BASE.with_overrides({'guide_vane_servo.rate_open_pu_s': 0.015})
    keys = ['guide_vane_servo.time_constant_s', 'guide_vane_servo.rate_open_pu_s']
    result, _paths = identify([step], start, keys, tmp_path / 'out', droop=0.0133,
                              global_samples=0, max_nfev=15)
    assert result['model_check']['explained'] is True
    rate = result['parameters']['guide_vane_servo.rate_open_pu_s']
    assert rate['determined'] is False
    assert 'not reached' in rate['reason'] and 'above' in rate['reason']
    assert rate['excitation']['peak_speed_pu_s'] < 0.9 * rate['fitted_value']
    assert rate['ci'][0] <= 0.08 <= rate['ci'][1]
    assert rate['profile']['high'] is None  # flat upwards: unbounded
    tc = result['parameters']['guide_vane_servo.time_constant_s']
    assert tc['determined'] and tc['ci'][0] <= 0.6 <= tc['ci'][1]
    assert math.isfinite(tc['ci'][1] - tc['ci'][0])
