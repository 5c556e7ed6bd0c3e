"""Unit YAML validation and overrides."""

import pytest

from kaplan_fcr_ros.unit_config import UnitConfig, parse_set


def test_shipped_unit_holds_the_study_values():
    # docs/model.md servo table and base tuning; T_W defaults to 1.2 s.
    u = UnitConfig.load()
    assert u.get('unit.rated_power_mw') == 48.0
    assert u.get('guide_vane_servo.delay_s') == 0.2
    assert u.get('runner_servo.dead_band_pu') == 0.0065
    assert u.get('runner_servo.rate_open_pu_s') == 0.03
    assert u.get('governor.stability.feedback_time_s') == 31.0
    assert u.get('governor.performance.feedback_time_s') == 1.9
    assert u.get('waterway.water_time_constant_s') == 1.2
    assert u.characteristic_path.is_file()


def test_unknown_key_is_named(tmp_path):
    path = tmp_path / 'unit.yaml'
    path.write_text('waterway:\n  water_time_constant: 1.0\n')
    with pytest.raises(ValueError, match=r'waterway\.water_time_constant: unknown key'):
        UnitConfig.load(path)


def test_out_of_range_value_names_field_value_and_range(tmp_path):
    path = tmp_path / 'unit.yaml'
    path.write_text('guide_vane_servo:\n  backlash_pu: 0.5\n')
    with pytest.raises(ValueError, match=r'guide_vane_servo\.backlash_pu: 0\.5 pu is outside '
                                         r'the allowed range \[0, 0\.1\] pu'):
        UnitConfig.load(path)


def test_wrong_type_and_choice_are_named():
    with pytest.raises(ValueError, match='governor.mode_shift.enabled: expected true or false'):
        UnitConfig({'governor': {'mode_shift': {'enabled': 'maybe'}}})
    with pytest.raises(ValueError, match='governor.feedback: expected one of guide_vane'):
        UnitConfig({'governor': {'feedback': 'speed'}})


def test_set_overrides_dotted_keys():
    u = UnitConfig.load().with_overrides(parse_set(['waterway.water_time_constant_s=0.8']))
    assert u.get('waterway.water_time_constant_s') == 0.8
    with pytest.raises(ValueError, match='KEY=VALUE'):
        parse_set(['waterway.water_time_constant_s'])
    with pytest.raises(ValueError, match='waterway.nope: unknown unit key'):
        parse_set(['waterway.nope=1'])


def test_partial_file_keeps_defaults(tmp_path):
    path = tmp_path / 'unit.yaml'
    path.write_text('unit:\n  characteristic: ' +
                    str(UnitConfig.load().characteristic_path) + '\n')
    u = UnitConfig.load(path)
    assert u.get('runner_servo.delay_s') == 1.0
