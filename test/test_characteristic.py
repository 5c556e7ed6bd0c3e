"""The default synthetic characteristic against reference/calibration.md, and file loading."""

import numpy as np
import pytest

from kaplan_fcr_ros.model.characteristic import TurbineCharacteristic, load_characteristic
from kaplan_fcr_ros.model.synthetic import STUDY_CAM, synthetic_kaplan
from kaplan_fcr_ros.model.unit import UnitModel
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT, UnitConfig


@pytest.fixture(scope='module')
def unit():
    return UnitModel(UnitConfig.load())


def p(unit, y):
    return unit.cam_power_mw(y)[0]


# reference/calibration.md, FCR-D table: (interval from, to, capacity MW); within 6 %.
FCR_D = [(0.45, 0.65, 12.485), (0.45, 0.55, 6.132), (0.62, 0.82, 14.968), (0.70, 0.80, 7.963),
         (0.45, 0.65, 12.485), (0.50, 0.60, 5.978), (0.55, 0.75, 13.587), (0.65, 0.75, 6.728)]


@pytest.mark.parametrize('a,b,capacity', FCR_D)
def test_fcr_d_capacities_within_6_percent(unit, a, b, capacity):
    assert p(unit, b) - p(unit, a) == pytest.approx(capacity, rel=0.06)


# reference/calibration.md, FCR-N table (Y0, droop, capacity MW; high load: 11.17 to 11.70);
# within 10 %, computed the TSO way (mean of up and down).
@pytest.mark.parametrize('y0,droop,low,high', [(0.60, 0.0133, 10.465, 10.465),
                                                (0.50, 0.04, 3.011, 3.011),
                                                (0.70, 0.0133, 11.17, 11.70),
                                                (0.65, 0.04, 3.343, 3.343)])
def test_fcr_n_capacities_within_10_percent(unit, y0, droop, low, high):
    capacity = unit.capacity_mw('fcr-n', y0, droop)
    assert 0.9 * low <= capacity <= 1.1 * high


@pytest.mark.parametrize('y,power', [(0.45, 17.0), (0.50, 19.7), (0.60, 27.2), (0.65, 29.9),
                                     (0.70, 33.4)])
def test_absolute_power_within_8_percent(unit, y, power):
    # reference/calibration.md, measured absolute power at about 33.4 m.
    assert p(unit, y) == pytest.approx(power, rel=0.08)


def test_combination_curve_within_005_of_study_polynomial(unit):
    y = np.linspace(0.45, 0.85, 81)
    fitted = np.clip(np.polyval(unit.combination, y), 0, 1)
    assert np.abs(fitted - np.polyval(STUDY_CAM, y)).max() < 0.05


def test_combined_fcr_n_and_d_points_within_10_percent(unit):
    # reference/calibration.md: |dP_N| + 0.01/0.4 |dP_D| at 49.89 Hz (up LH, HH).
    for y0, fcr_d_droop, expected in ((0.45, 0.08, 3.120), (0.70, 0.08, 3.936)):
        value = unit.capacity_mw('fcr-n', y0, 0.04) + 0.025 * unit.capacity_mw(
            'fcr-d-up', y0, fcr_d_droop, 0.04)
        assert value == pytest.approx(expected, rel=0.10)


def test_power_falls_off_smoothly_away_from_the_cam(unit):
    c, hr = unit.characteristic, unit.head_ratio
    y = np.array([0.6])
    cam = np.clip(np.polyval(unit.combination, y), 0, 1)
    on = c.power(y, cam, hr)[0]
    offsets = np.linspace(-0.1, 0.1, 21)
    off = np.array([c.power(y, cam + d, hr)[0] for d in offsets])
    assert off.max() == pytest.approx(on, rel=1e-3)
    assert off[0] > 0.95 * on and off[-1] > 0.95 * on  # 0.1 off the cam costs under 5 %
    assert np.all(np.diff(off[:10]) > 0) and np.all(np.diff(off[11:]) < 0)


def test_shipped_tables_are_the_generated_ones():
    shipped = load_characteristic(PACKAGE_ROOT / 'config/characteristics/synthetic_kaplan.npz',
                                  33.0)
    fresh = synthetic_kaplan()
    np.testing.assert_array_equal(shipped.M, fresh.M)
    np.testing.assert_array_equal(shipped.P0, fresh.P0)


def test_head_scaling_is_m_times_head_ratio_plus_p0():
    m = np.full((101, 101), 0.5)
    c = TurbineCharacteristic(m, np.full((101, 101), -0.1))
    assert c.power(np.array([0.3]), np.array([0.7]), 1.2)[0] == pytest.approx(0.5)


def test_csv_and_pss_npz_load(tmp_path):
    table = np.outer(np.linspace(0, 1, 101), np.ones(101))
    csv = tmp_path / 'char.csv'
    np.savetxt(csv, table, delimiter=',', header='P_ss pu at nominal head')
    loaded = load_characteristic(csv, 33.0)
    assert loaded.power(np.array([0.5]), np.array([0.5]), 1.0)[0] == pytest.approx(0.5)
    npz = tmp_path / 'pss.npz'
    np.savez(npz, P_ss=table, head_m=30.0)
    # P_ss measured at 30 m, used at 30 m on a 33 m nominal-head unit: reproduced.
    loaded = load_characteristic(npz, 33.0)
    assert loaded.power(np.array([0.5]), np.array([0.5]), 30.0 / 33.0)[0] == \
        pytest.approx(0.5)


@pytest.mark.parametrize('content,message', [
    ('1,2,3\n4,5,6\n', r'shape \(2, 3\), expected \(101, 101\)'),
    ('a,b\n', 'not a table of numbers'),
])
def test_malformed_csv_is_named(tmp_path, content, message):
    path = tmp_path / 'bad.csv'
    path.write_text(content)
    with pytest.raises(ValueError, match=message):
        load_characteristic(path, 33.0)


def test_npz_without_tables_is_named(tmp_path):
    path = tmp_path / 'bad.npz'
    np.savez(path, foo=np.zeros(3))
    with pytest.raises(ValueError, match='expected M and P0, or P_ss and head_m'):
        load_characteristic(path, 33.0)
    nan = tmp_path / 'nan.npz'
    m = np.zeros((101, 101))
    m[3, 4] = np.nan
    np.savez(nan, M=m, P0=np.zeros((101, 101)))
    with pytest.raises(ValueError, match='table M holds NaN'):
        load_characteristic(nan, 33.0)


def test_scalar_cam_power_is_bit_identical_to_the_array_path():
    # One GV value takes a plain-float path (capacities for every run's metadata): it must
    # give exactly the numbers of the vectorised path (np.polyval, clip, bilinear table).
    model = UnitModel(UnitConfig.load())
    ch = model.characteristic
    rng = np.random.default_rng(7)
    gv = np.concatenate([rng.uniform(-0.1, 1.1, 500), [0.0, 1.0, 0.45, 0.99]])
    for head_ratio in (model.head_ratio, 0.8, 1.17):
        coefficients = ch.combination_coefficients(head_ratio)
        alpha = np.clip(np.polyval(coefficients, gv), 0.0, 1.0)
        vector = ch.power(gv, alpha, head_ratio)
        scalar = np.array([ch.cam_power(g, head_ratio, coefficients)[0] for g in gv])
        assert np.array_equal(scalar, vector)


def test_one_cam_serves_the_plant_the_capacities_and_numpys_polyval_bit_for_bit():
    # model.characteristic.cam_angle is the numpy model's only cam: the plant block steps it,
    # cam_power (capacities, metadata baseline) evaluates it. It must equal np.polyval + clip
    # (what cam_power computed before), for arrays and for one plain float.
    from kaplan_fcr_ros.model.characteristic import cam_angle
    from kaplan_fcr_ros.sim.runner import build_lanes, make_request
    model = UnitModel(UnitConfig.load())
    rng = np.random.default_rng(11)
    gv = np.concatenate([rng.uniform(-0.1, 1.1, 500), [0.0, 1.0, 0.6]])
    for head_ratio in (model.head_ratio, 0.8, 1.17):
        c = model.characteristic.combination_coefficients(head_ratio)
        reference = np.clip(np.polyval(c, gv), 0.0, 1.0)
        assert np.array_equal(cam_angle(gv, c), reference)
        floats = [float(x) for x in c]
        assert np.array_equal([cam_angle(float(g), floats) for g in gv], reference)
    _governor, plant, _models = build_lanes([make_request('fcr-n-step', 0.6, 0.04)])
    assert np.array_equal(plant.cam(gv), cam_angle(gv, model.combination))
