"""Scoring recorded data: offline equals online, TSO CSV round trip, sine sets, bad input."""

import json
import shutil

import pytest

from kaplan_fcr_ros.cli import main


def score(tmp_path, *args):
    js = tmp_path / 'score.json'
    code = main(['score', *args, '--json', str(js)])
    return code, json.loads(js.read_text())


def values(result):
    return {(r['requirement'], r['quantity']): r['value'] for r in result['results']}


@pytest.fixture
def ramp(cli_run):
    # `kaplan-fcr run fcr-d-up-ramp --load 0.45 --droop 0.08`, run once per session
    # (conftest.py); the tests only read its bag.
    return cli_run('fcr-d-up-ramp', '--load', '0.45', '--droop', '0.08')


def test_scoring_a_bag_offline_gives_the_runs_numbers(tmp_path, ramp):
    bag, online = ramp
    code, (offline,) = score(tmp_path, str(bag))
    assert code == 0
    assert offline['results'] == online['results']


def test_tso_csv_round_trip_scores_within_resolution(tmp_path, ramp):
    bag, online = ramp
    csv_dir = tmp_path / 'csv'
    assert main(['export-csv', str(bag), '--out', str(csv_dir)]) == 0
    (csv,) = csv_dir.glob('*.csv')
    # TSO file name: Resource_Service_TestType_Area_Timezone_Interval_Rate_Date.
    assert csv.name.startswith('studyunit_FcrdUp_Ramp_SE3_UTC_')
    raw = csv.read_bytes()
    assert raw.count(b'\r\n') == 105001 and raw.startswith(b'DateTime,InsAcPow,')
    imported = tmp_path / 'imported'
    assert main(['import-csv', str(csv), '--capacity', str(online['capacity_mw']),
                 '--out', str(imported)]) == 0
    (bag2,) = list(imported.iterdir())
    code, (again,) = score(tmp_path, str(bag2))
    assert code == 0
    want, got = values(online), values(again)
    assert set(want) <= set(got)
    for key, value in want.items():
        # Power is written to 0.01 MW (TSO resolution): levels agree to that, energies to
        # 0.01 MW * 7.5 s, times to a sample.
        assert got[key] == pytest.approx(value, rel=2e-3, abs=0.1), key
    # Scoring the CSV directly gives the same as its imported bag.
    code, (direct,) = score(tmp_path, str(csv), '--capacity', str(online['capacity_mw']))
    assert values(direct) == got


def test_sine_set_in_a_folder_scores_into_one_response(tmp_path, cli_run):
    # The three runs of `kaplan-fcr run fcr-n-sine:P --load 0.75` (the session's, conftest.py)
    # copied into one folder, as `run --out` puts them.
    for period in ('10', '15', '25'):
        bag, _online = cli_run(f'fcr-n-sine:{period}', '--load', '0.75')
        shutil.copytree(bag, tmp_path / 'runs' / bag.name)
    code, results = score(tmp_path, str(tmp_path / 'runs'), '--t-fme', '0')
    assert code == 0
    (group,) = results
    assert [row['period_s'] for row in group['sine']] == [10, 15, 25]
    quantities = {r['quantity'] for r in group['results']}
    assert {'stability_margin', 'performance_margin', 'performance_worst_period_s',
            'linearity'} <= quantities
    for row in group['sine']:
        assert {'period_s', 'amplitude_mw', 'phase_deg', 'gain_normalized'} <= set(row)


def test_csv_missing_power_column_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / 'u_FcrdUp_Ramp_SE3_UTC_x_10Hz_20260101.csv'
    lines = ['DateTime,GridFreq'] + [f'20260101T0000{i // 10:02d}.{i % 10}00,50.0'
                                     for i in range(300)]
    path.write_text('\r\n'.join(lines) + '\r\n')
    assert main(['score', str(path), '--capacity', '10']) == 2
    assert "no column 'InsAcPow'" in capsys.readouterr().err


def test_csv_of_another_test_is_rejected(tmp_path, ramp, capsys):
    bag, online = ramp
    csv_dir = tmp_path / 'csv'
    main(['export-csv', str(bag), '--out', str(csv_dir), '--rate', '10'])
    (csv,) = csv_dir.glob('*.csv')
    code = main(['score', str(csv), '--test', 'fcr-d-down-ramp', '--capacity', '6'])
    assert code == 2
    assert 'fcr-d-down-ramp' in capsys.readouterr().err


def test_bag_without_metadata_is_a_clear_error(tmp_path, capsys):
    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.bag.writer import BagWriter
    with BagWriter(tmp_path / 'bare') as bag:
        bag.add_topic('/fcr/frequency', 'std_msgs/msg/Float64')
        bag.write('/fcr/frequency', 0, cdr.encode_float64(50.0))
    assert main(['score', str(tmp_path / 'bare')]) == 2
    assert 'holds no run/metadata' in capsys.readouterr().err
