"""The command line: run, unit show, unit capacity, errors."""

import json

import pytest

from kaplan_fcr_ros.cli import main


def test_unit_capacity_prints_json(capsys):
    assert main(['unit', 'capacity', '--product', 'fcr-d-up', '--load', '0.45',
                 '--droop', '0.04']) == 0
    out = json.loads(capsys.readouterr().out)
    # reference/calibration.md: 12.485 MW, within 6 %.
    assert out['capacity_mw'] == pytest.approx(12.485, rel=0.06)


def test_unit_show_prints_resolved_yaml_with_overrides(capsys):
    assert main(['unit', 'show', '--set', 'waterway.water_time_constant_s=0.8']) == 0
    assert 'water_time_constant_s: 0.8' in capsys.readouterr().out


def test_bad_set_value_is_a_clear_error(capsys, tmp_path):
    code = main(['run', 'fcr-n-sine:10', '--set', 'guide_vane_servo.delay_s=-1',
                 '--out', str(tmp_path)])
    assert code == 2
    assert 'guide_vane_servo.delay_s: -1 s is outside the allowed range' in \
        capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_fcr_n_step_run_from_the_issue(capsys, tmp_path):
    # The issue's example: kaplan-fcr run fcr-n-step --load 0.6 --droop 0.0133
    assert main(['run', 'fcr-n-step', '--load', '0.6', '--droop', '0.0133',
                 '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'bag: ' in out
    bag = out.split('bag: ')[1].strip()
    from kaplan_fcr_ros.bag.reader import read_bag
    data = read_bag(bag)
    assert len(data.series('plant/power')[0]) == 1260 * 100
