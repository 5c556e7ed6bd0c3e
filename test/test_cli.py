"""The command line: run, unit show, unit capacity, errors."""

import json
import time
from pathlib import Path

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


# --- issue 7: one verdict and the exit-code convention (kaplan_fcr_ros/errors.py) ---------

from kaplan_fcr_ros.errors import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OK


@pytest.fixture(scope='module')
def failing_ramp(tmp_path_factory):
    """fcr-d-up-ramp at Y0 0.45, Ep 4 %: fails Requirement 3 under the 2025 edition (the study
    programme's test 29, whose results.json lists exactly that failure)."""
    tmp = tmp_path_factory.mktemp('failing')
    js = tmp / 'run.json'
    code = main(['run', 'fcr-d-up-ramp', '--load', '0.45', '--droop', '0.04',
                 '--out', str(tmp / 'runs'), '--json', str(js)])
    (bag,) = (tmp / 'runs').iterdir()
    return code, bag, json.loads(js.read_text())[0]


def test_a_failed_verdict_exits_0_and_1_only_with_strict(failing_ramp, tmp_path, capsys):
    code, bag, result = failing_ramp
    assert code == EXIT_OK  # `make demo` and scripts keep working whatever the verdict
    assert result['status'] == 'FAIL' and result['complete'] is True
    assert [r['requirement'] for r in result['results'] if r['passed'] is False] == ['3']
    assert main(['run', 'fcr-d-up-ramp', '--load', '0.45', '--droop', '0.04', '--strict',
                 '--out', str(tmp_path)]) == EXIT_FAILED
    # score of the same bag: the same convention
    assert main(['score', str(bag)]) == EXIT_OK
    assert main(['score', str(bag), '--strict']) == EXIT_FAILED
    assert 'fcr-d-up-ramp (2025): FAIL' in capsys.readouterr().out


def test_not_evaluable_exits_3_with_or_without_strict(failing_ramp, tmp_path, capsys):
    # A TSO CSV of the run with 3 s of power blank (NaN) cannot answer: "not evaluable".
    # Before issue 7 this exited 1 (the code now reserved for a failed requirement).
    _code, bag, result = failing_ramp
    assert main(['export-csv', str(bag), '--out', str(tmp_path)]) == EXIT_OK
    (csv,) = tmp_path.glob('*.csv')
    lines = csv.read_bytes().decode().split('\r\n')
    for i in range(40000, 40300):
        fields = lines[i].split(',')
        fields[1] = ''
        lines[i] = ','.join(fields)
    csv.write_bytes('\r\n'.join(lines).encode())
    capsys.readouterr()
    js = tmp_path / 'score.json'
    args = ['score', str(csv), '--capacity', str(result['capacity_mw']), '--json', str(js)]
    assert main(args) == EXIT_INCOMPLETE
    assert main(args + ['--strict']) == EXIT_INCOMPLETE
    (scored,) = json.loads(js.read_text())
    assert scored['evaluable'] is False and scored['status'] == 'not evaluable'
    assert ': not evaluable' in capsys.readouterr().out


def test_interrupted_in_process_run_says_incomplete_and_exits_3(tmp_path, capsys,
                                                               monkeypatch):
    import kaplan_fcr_ros.sim.runner as runner

    def interrupted(*_args, **_kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(runner, 'simulate', interrupted)
    js = tmp_path / 'r.json'
    code = main(['run', 'fcr-n-sine:10', '--out', str(tmp_path / 'runs'), '--json', str(js)])
    assert code == EXIT_INCOMPLETE  # was 130, and no JSON
    captured = capsys.readouterr()
    assert 'fcr-n-sine:10 (2025): incomplete' in captured.out
    assert 'pass' not in captured.out
    (record,) = json.loads(js.read_text())
    assert record['status'] == 'incomplete' and record['passed'] is None
    assert record['complete'] is False


def _fake_launch(monkeypatch, returncode, results, message=''):
    from kaplan_fcr_ros.ros import launcher

    def fake(request, out='runs', **_kwargs):
        result = launcher.LaunchResult(Path(out) / 'bag', returncode, message,
                                       results=results, status={}, metadata={})
        # As the launcher judges it: a clean end with the final, non-partial result.
        result.complete = returncode == 0 and results.get('partial') is False
        return result
    monkeypatch.setattr(launcher, 'launch', fake)


PARTIAL_PASS = {'test': 'fcr-d-up-ramp', 'edition': '2025', 'evaluable': True, 'passed': True,
                'partial': True, 'notes': ['pending: Requirement 2, 3'],
                'results': [{'requirement': '4', 'quantity': 'dP_5s', 'value': 6.1,
                             'limit': 5.0, 'unit': 'MW', 'passed': True, 'margin': 0.2}]}


@pytest.mark.parametrize('returncode,message', [(130, 'interrupted'),
                                                (1, 'kaplan_plant exited with code 1'),
                                                (0, '')])
def test_launch_with_only_a_partial_result_is_incomplete_never_pass(
        tmp_path, capsys, monkeypatch, returncode, message):
    # The issue: after a crash or Ctrl-C, console and --json said "fcr-d-up-ramp (2025): pass"
    # from a partial result. Also when the launcher returned 0 but no final result came.
    _fake_launch(monkeypatch, returncode, dict(PARTIAL_PASS), message)
    js = tmp_path / 'l.json'
    code = main(['launch', 'fcr-d-up-ramp', '--load', '0.45', '--out', str(tmp_path),
                 '--json', str(js)])
    assert code == EXIT_INCOMPLETE
    out = capsys.readouterr().out
    assert 'fcr-d-up-ramp (2025): incomplete' in out and ': pass' not in out
    (record,) = json.loads(js.read_text())
    assert record['status'] == 'incomplete' and record['passed'] is None
    assert record['partial'] is True and record['results'] == PARTIAL_PASS['results']


def test_launch_final_result_follows_the_convention(tmp_path, capsys, monkeypatch):
    final = dict(PARTIAL_PASS, partial=False, passed=False,
                 results=[dict(PARTIAL_PASS['results'][0], passed=False)])
    _fake_launch(monkeypatch, 0, final)
    args = ['launch', 'fcr-d-up-ramp', '--load', '0.45', '--out', str(tmp_path)]
    assert main(args) == EXIT_OK
    assert main(args + ['--strict']) == EXIT_FAILED
    assert main(['run', 'fcr-d-up-ramp', '--backend', 'ros', '--strict',
                 '--out', str(tmp_path)]) == EXIT_FAILED
    _fake_launch(monkeypatch, 0, dict(final, evaluable=False, passed=False))
    assert main(args) == EXIT_INCOMPLETE


def test_launcher_complete_flag_is_honoured(tmp_path, monkeypatch):
    from kaplan_fcr_ros.cli import launch_complete
    from kaplan_fcr_ros.ros.launcher import LaunchResult
    result = LaunchResult(tmp_path, 0, results=dict(PARTIAL_PASS, partial=False))
    result.complete = True
    assert launch_complete(result)
    result.complete = False  # the graph's own judgement wins (e.g. the run was not 'done')
    assert not launch_complete(result)
    from types import SimpleNamespace  # an older result without the flag: judged from it
    older = SimpleNamespace(returncode=0, results=dict(PARTIAL_PASS, partial=False))
    assert launch_complete(older)
    older.results = dict(PARTIAL_PASS)
    assert not launch_complete(older)


def test_interrupt_and_internal_error_exit_codes(capsys, monkeypatch):
    import kaplan_fcr_ros.cli as cli

    def interrupt(_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(cli.UnitConfig, 'load', classmethod(lambda cls, p=None: interrupt(p)))
    assert main(['unit', 'show']) == EXIT_INCOMPLETE  # was 130
    assert 'interrupted' in capsys.readouterr().err

    def bug(cls, p=None):
        return 1 / 0
    monkeypatch.setattr(cli.UnitConfig, 'load', classmethod(bug))
    assert main(['unit', 'show']) == EXIT_INCOMPLETE
    err = capsys.readouterr().err
    assert 'Traceback' in err and 'internal error' in err and 'ZeroDivisionError' in err

    # Ctrl-C while numba imports: numba turns the KeyboardInterrupt into its own ImportError
    # (seen in the README test under load: 'internal error ... numba._devicearray failed to
    # import'). It is an interrupt, exit 3 without a traceback.
    def interrupted_import(cls, p=None):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ImportError('numba._devicearray failed to import')
    monkeypatch.setattr(cli.UnitConfig, 'load', classmethod(interrupted_import))
    assert main(['unit', 'show']) == EXIT_INCOMPLETE
    err = capsys.readouterr().err
    assert 'interrupted' in err and 'Traceback' not in err and 'internal error' not in err


# --- issue 7: every non-CSV input path ends in one line and exit 2 -------------------------

BOMB = ''.join(f'{c}: &{c} [{", ".join(["*" + p] * 9 if p else ["lol"] * 9)}]\n'
               for p, c in zip([''] + list('abcdefgh'), 'abcdefghi'))


@pytest.mark.parametrize('args,expected', [
    (['run', 'fcr-n-sine:inf'], "period inf s, expected 1 to 1000 s"),
    (['run', 'fcr-n-sine:1e-9'], 'period 1e-09 s, expected 1 to 1000 s'),
    (['run', 'fcr-n-sine:1e9'], 'period 1e+09 s, expected 1 to 1000 s'),
    (['run', 'fcr-n-sine:nan'], 'period nan s'),
    (['run', 'fcr-n-sine:10', '--set', 'waterway.water_time_constant_s={'],
     "waterway.water_time_constant_s: expected a number in s, got '{'"),
    (['run', 'fcr-n-sine:10', '--t-fme', 'nan'], "argument --t-fme: 'nan'"),
    (['run', 'fcr-n-sine:10', '--t-fme', 'inf'], "argument --t-fme: 'inf'"),
    (['launch', 'fcr-n-sine:10', '--watchdog', 'nan'], "argument --watchdog: 'nan'"),
    (['launch', 'fcr-n-sine:10', '--watchdog', '0'], "argument --watchdog: '0'"),
    (['launch', 'fcr-n-sine:10', '--start-timeout', 'inf'], 'argument --start-timeout'),
    (['launch', 'fcr-n-sine:10', '--namespace', 'a//b'], 'expected a ROS namespace'),
    (['launch', 'fcr-n-sine:10', '--namespace', '1abc'], 'expected a ROS namespace'),
    (['launch', 'fcr-n-sine:10', '--namespace', 'a-b'], 'expected a ROS namespace'),
    (['launch', 'fcr-n-sine:10', '--namespace', 'g1/'], 'expected a ROS namespace'),
    (['launch', 'fcr-n-sine:10', '--domain-id', '999'], 'argument --domain-id: 999'),
    (['import-csv', 'x.csv', '--capacity', 'nan'], "argument --capacity: 'nan'"),
    (['score', 'x.csv', '--capacity', '0'], 'non-zero capacity'),
    (['score', 'x.csv', '--period', 'inf'], "argument --period: 'inf'"),
    (['export-csv', 'x', '--area', 'a/../../x'], "argument --area: 'a/../../x'"),
    (['export-csv', 'x', '--rate', '-1'], "argument --rate: '-1'"),
    (['unit', 'capacity', '--product', 'fcr-n', '--load', 'nan', '--droop', '0.04'],
     "argument --load: 'nan'"),
    (['prequal', '--workers', '0'], 'argument --workers: 0'),
    (['run'], 'name a test (e.g. fcr-n-step) or give --spec FILE|BAG'),
    (['launch'], 'name a test (e.g. fcr-n-step) or give --spec FILE|BAG'),
    (['run', '--spec', 'missing.json'], '--spec missing.json: no such file or bag'),
    (['launch', '--spec', 'missing'], '--spec missing: no such file or bag'),
    (['run', 'fcr-n-step', '--stop', '0'], "argument --stop: '0'"),
    (['run', 'fcr-n-step', '--stop', 'inf'], "argument --stop: 'inf'"),
])
def test_bad_options_are_one_line_exit_2(args, expected, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args + (['--out', str(tmp_path / 'o')] if args[0] in ('run', 'launch')
                        else [])) == EXIT_INPUT
    err = capsys.readouterr().err
    assert expected in err, err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err
    assert not (tmp_path / 'o').exists()  # nothing ran


def _user_file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


@pytest.mark.parametrize('name,text,expected', [
    ('deep.yaml', '[' * 5000 + ']' * 5000, 'line 1: nested deeper than 32 levels'),
    ('deepmap.yaml', ''.join('  ' * i + f'k{i}:\n' for i in range(200)),
     'nested deeper than 32 levels'),
    ('bomb.yaml', BOMB, 'more than 100000 YAML nodes'),
    ('broken.yaml', 'unit: {name: [\n', 'not valid YAML'),
    ('binary.yaml', b'unit:\n  name: \xff\xfe\n', 'line 2: not UTF-8 text'),
    ('list.yaml', '- 1\n- 2\n', 'unit file: expected a mapping'),
    ('nan.yaml', 'waterway: {water_time_constant_s: .nan}\n', 'outside the allowed range'),
    ('huge.yaml', 'waterway: {water_time_constant_s: ' + '9' * 400 + '}\n',
     'expected a number in s'),
])
def test_bad_unit_files_are_one_line_exit_2(name, text, expected, tmp_path, capsys):
    path = _user_file(tmp_path, name, text)
    started = time.monotonic()
    code = main(['run', 'fcr-n-sine:10', '--unit', str(path), '--out', str(tmp_path / 'o')])
    assert time.monotonic() - started < 10  # the alias bomb hung for minutes (2.8 GB)
    err = capsys.readouterr().err
    assert code == EXIT_INPUT, err
    assert expected in err and str(path) in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'o').exists()


def test_corrupt_characteristic_npz_is_named(tmp_path, capsys):
    from kaplan_fcr_ros.unit_config import DEFAULT_UNIT
    good = (DEFAULT_UNIT.parent / '../characteristics/synthetic_kaplan.npz').resolve()
    bad = tmp_path / 'cut.npz'
    bad.write_bytes(good.read_bytes()[:300])  # a truncated download
    unit = _user_file(tmp_path, 'u.yaml', f'unit:\n  characteristic: {bad.name}\n')
    assert main(['run', 'fcr-n-sine:10', '--unit', str(unit),
                 '--out', str(tmp_path / 'o')]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert f'characteristic {bad}: not a readable NPZ file' in err
    assert len(err.strip().splitlines()) == 1


def test_out_and_json_paths_are_checked_before_running(tmp_path, capsys):
    a_file = tmp_path / 'a_file'
    a_file.write_text('keep me')
    cases = [(['--out', str(a_file)], '--out', 'is a file'),
             (['--out', str(a_file / 'sub')], '--out', f'lies under the file {a_file}'),
             (['--out', str(tmp_path / 'o'), '--json', str(tmp_path)], '--json',
              'is a directory'),
             (['--out', str(tmp_path / 'o'), '--json', str(a_file / 'r.json')], '--json',
              f'lies under the file {a_file}')]
    for extra, option, expected in cases:
        assert main(['run', 'fcr-n-sine:10', *extra]) == EXIT_INPUT
        err = capsys.readouterr().err
        assert option in err and expected in err, err
        assert len(err.strip().splitlines()) == 1
    assert a_file.read_text() == 'keep me' and not (tmp_path / 'o').exists()
    for cmd in (['prequal', '--out', str(a_file)], ['export-csv', str(tmp_path), '--out',
                                                    str(a_file / 'x')],
                ['import-csv', str(a_file), '--out', str(a_file)]):
        assert main(cmd) == EXIT_INPUT
        assert 'a_file' in capsys.readouterr().err


# --- issue 7 item 8: a unit file that works from any folder ------------------------------

def test_partial_unit_file_works_from_any_folder(tmp_path, monkeypatch, capsys):
    # A file giving only what it changes inherits unit.characteristic
    # (../characteristics/...), which must resolve against the shipped unit that set it,
    # not against the user's folder (it did: "characteristic ...: no such file").
    folder = tmp_path / 'mine'
    folder.mkdir()
    unit = _user_file(folder, 'u.yaml', 'waterway:\n  water_time_constant_s: 0.8\n')
    monkeypatch.chdir(tmp_path)
    args = ['unit', 'capacity', '--product', 'fcr-d-up', '--load', '0.45', '--droop', '0.04']
    assert main(args + ['--unit', str(unit)]) == EXIT_OK, capsys.readouterr().err
    mine = json.loads(capsys.readouterr().out)['capacity_mw']
    assert main(args + ['--set', 'waterway.water_time_constant_s=0.8']) == EXIT_OK
    same = json.loads(capsys.readouterr().out)['capacity_mw']
    assert mine == same


def test_unit_show_output_is_a_unit_file_that_works_anywhere(tmp_path, monkeypatch, capsys):
    # `unit show` printed `characteristic: ../characteristics/synthetic_kaplan.npz`: saved
    # elsewhere it was no unit file. Saved in a tmp dir and used as --unit, the same results.
    monkeypatch.chdir(tmp_path)
    assert main(['unit', 'show', '--set', 'waterway.water_time_constant_s=0.9']) == EXIT_OK
    saved = _user_file(tmp_path, 'shown.yaml', capsys.readouterr().out)
    js_a, js_b = tmp_path / 'a.json', tmp_path / 'b.json'
    assert main(['run', 'fcr-n-sine:10', '--load', '0.75', '--unit', str(saved),
                 '--out', str(tmp_path / 'a'), '--json', str(js_a)]) == EXIT_OK
    assert main(['run', 'fcr-n-sine:10', '--load', '0.75', '--set',
                 'waterway.water_time_constant_s=0.9', '--out', str(tmp_path / 'b'),
                 '--json', str(js_b)]) == EXIT_OK
    (a,), (b,) = json.loads(js_a.read_text()), json.loads(js_b.read_text())
    assert a['results'] == b['results'] and a['sine'] == b['sine']
    assert a['capacity_mw'] == b['capacity_mw']


def test_check_governor_follows_the_convention(monkeypatch, capsys):
    from kaplan_fcr_ros.ros import check
    answers = {'faulty': (['setpoint falls when frequency falls: wrong sign'], {'answers': 50}),
               'absent': (['no node publishes /governor/gv_setpoint (waited 2 s)'], {}),
               'good': ([], {'answers': 50})}
    for name, expected in (('faulty', (EXIT_OK, EXIT_FAILED)),
                           ('absent', (EXIT_INCOMPLETE, EXIT_INCOMPLETE)),
                           ('good', (EXIT_OK, EXIT_OK))):
        monkeypatch.setattr(check, 'check_governor', lambda *a, _r=answers[name], **kw: _r)
        assert (main(['check-governor']), main(['check-governor', '--strict'])) == expected
    assert 'FAIL: setpoint falls' in capsys.readouterr().out


def test_launch_spec_hands_the_recorded_run_to_the_launcher(tmp_path, monkeypatch, capsys):
    # `launch --spec FILE` runs the spec's request on the graph (here a fake launcher that
    # records what it was given); a spec that is not JSON, or options beside it, exit 2.
    from kaplan_fcr_ros.ros import launcher
    from kaplan_fcr_ros.sim import make_request
    from kaplan_fcr_ros.sim.spec import RunSpec
    from kaplan_fcr_ros.unit_config import UnitConfig
    unit = UnitConfig.load().with_overrides({'waterway.water_time_constant_s': 0.8})
    spec = RunSpec.from_request(make_request('fcr-d-up-ramp', 0.45, 0.08, 0.04, unit=unit))
    path = tmp_path / 'spec.json'
    path.write_text(spec.to_json())
    given = []
    final = dict(PARTIAL_PASS, partial=False)

    def fake(request, out='runs', **_kwargs):
        given.append(request)
        result = launcher.LaunchResult(Path(out) / 'bag', 0, '', results=final, status={},
                                       metadata={})
        result.complete = True
        return result
    monkeypatch.setattr(launcher, 'launch', fake)
    assert main(['launch', '--spec', str(path), '--stop', '20', '--out', str(tmp_path)]) == 0
    (request,) = given
    assert RunSpec.from_request(request) == spec.with_(options={'stop_s': 20.0})
    assert request.unit.get('waterway.water_time_constant_s') == 0.8
    assert len(request.signal.f) == 2000
    capsys.readouterr()
    assert main(['launch', '--spec', str(path), '--droop', '0.04',
                 '--out', str(tmp_path)]) == EXIT_INPUT
    assert '--droop cannot change it' in capsys.readouterr().err
    path.write_text('{"unit": ')
    assert main(['run', '--spec', str(path), '--out', str(tmp_path)]) == EXIT_INPUT
    assert 'not valid JSON' in capsys.readouterr().err
    assert len(given) == 1
