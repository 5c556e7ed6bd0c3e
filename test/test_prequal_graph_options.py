"""
prequal's graph options refused before anything runs (issue 24 item 1): they apply to a
programme on the node graph only; --tests names the programme's ids; --resume needs the folder
of the runs and the same command. No graph is started here (the runs: test_ros_programme.py).
"""

import json

import pytest

from kaplan_fcr_ros.cli import main as cli_main


@pytest.mark.parametrize('args,words', [
    (['--tests', '1'], 'prequal --tests: applies to a programme on the node graph; add '
     '--governor external|modbus (your governor) or --on-graph (the built-in one)'),
    (['--mode', 'realtime'], 'prequal --mode realtime: applies to a programme on the node'),
    (['--on-graph', '--resume'], 'prequal --resume: expected --out DIR, the folder of the '
     'runs to continue'),
    (['--on-graph', '--tests', '1,99', '--out', '{tmp}/o'], "--tests '1,99': no test 99 in "
     'the programme; expected its ids (1, 2, 3, 4, 5-14, 15-24, 25, 26, 27, 28, 29, 30, 31, '
     '32), comma-separated'),
    (['--on-graph', '--resume', '--out', '{tmp}/empty'], '--resume: {tmp}/empty/graph_run.json '
     'missing or unreadable'),
    (['--governor', 'modbus', '--mode', 'realtime', '--out', '{tmp}/o'],
     '--governor modbus: expected --map FILE'),
])
def test_a_graph_option_that_cannot_apply_is_refused_before_anything_runs(
        tmp_path, capsys, args, words):
    args = [a.replace('{tmp}', str(tmp_path)) for a in args]
    assert cli_main(['prequal', *args]) == 2
    err = capsys.readouterr().err
    assert words.replace('{tmp}', str(tmp_path)) in err, err
    assert not (tmp_path / 'o' / 'bags').exists()


def test_resume_with_another_command_names_what_differs(tmp_path, capsys):
    # A folder of a dry run of test 1: resumed with another --stop, it is refused.
    out = tmp_path / 'o'
    out.mkdir()
    from kaplan_fcr_ros.prequal.programme import DEFAULT_PROGRAMME
    from kaplan_fcr_ros.ros.launcher import LaunchOptions
    from kaplan_fcr_ros.ros.programme import RUN_FILE, run_record
    from kaplan_fcr_ros.unit_config import UnitConfig
    record = run_record(DEFAULT_PROGRAMME, UnitConfig.load(), '2025', '1', 30.0,
                        LaunchOptions(governor='builtin'))
    (out / RUN_FILE).write_text(json.dumps(record))
    assert cli_main(['prequal', '--on-graph', '--tests', '1', '--stop', '40', '--resume',
                     '--out', str(out)]) == 2
    assert 'holds runs of another programme or governor (stop_s differ' in \
        capsys.readouterr().err
