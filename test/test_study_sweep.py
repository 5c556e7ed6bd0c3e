"""
``kaplan-fcr sweep`` (issue 10, items 1, 4 and 5): a 3 x 3 tuning grid on an FCR-N sine set
gives, for every set, the margins of ``kaplan-fcr run --set ...`` runs of that set scored as one
sine set; the same sweep through a Dask scheduler on loopback, and a sweep killed after its
first chunk and resumed, give the identical table; a spec is checked like a programme file.

Expected values come from the existing commands, not from numbers written here: the
reference for every set is ``kaplan-fcr run`` (one lane per run, its bag read back with
``load_bag``) scored with ``score_sine_group``, the function ``kaplan-fcr score`` uses for a
sine set. 1e-9 is the issue's tolerance; the values are in fact bit-identical (a lane's result
does not depend on the lanes beside it, sim/runner.py).

Short periods (10 and 40 s, not the edition's ten) keep this file under a minute.
"""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from kaplan_fcr_ros import cli
from kaplan_fcr_ros.errors import EXIT_INPUT, InputError
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.score import score_sine_group
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.sim.runner import make_request, simulate
from kaplan_fcr_ros.study.evaluate import column_labels, evaluate_sets
from kaplan_fcr_ros.study.spec import load_spec, parse_spec
from kaplan_fcr_ros.study.sweep import read_table
from kaplan_fcr_ros.unit_config import UnitConfig, parse_set

ROOT = Path(__file__).resolve().parent.parent
GAIN, FEEDBACK = 'governor.stability.gain', 'governor.stability.feedback_time_s'
PERIODS = [10, 40]
TEST = {'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04, 'periods': PERIODS}
GRID = {  # the study's tuning axes (docs/model.md: K 0.1-1.0, T_feedback 2-50 s), 3 points
    'name': 'grid3', 'edition': 2025, 't_fme': 1, 'tests': [TEST],
    'grid': {GAIN: {'from': 0.1, 'to': 1.0, 'points': 3},
             FEEDBACK: {'from': 2, 'to': 50, 'points': 3}}}


def _spec_file(folder, data, name='spec.yaml'):
    path = Path(folder) / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope='module')
def local(tmp_path_factory):
    """The 3 x 3 sweep in this process (one chunk), with each set's results kept."""
    folder = tmp_path_factory.mktemp('sweep')
    spec = _spec_file(folder, GRID)
    out = folder / 'local'
    code = cli.main(['sweep', str(spec), '--out', str(out), '--workers', '1',
                     '--keep-results'])
    assert code == 0
    return folder, spec, out


def test_grid_sets_are_the_cartesian_product_in_spec_order(local):
    _folder, _spec, out = local
    rows = read_table(out / 'table.csv')
    gains = np.linspace(0.1, 1.0, 3)
    times = np.linspace(2.0, 50.0, 3)
    assert [r['set'] for r in rows] == list(range(9))
    assert [(r[GAIN], r[FEEDBACK]) for r in rows] == [(g, t) for g in gains for t in times]


def _reference(gain, feedback):
    """
    The set's sine tests built as ``kaplan-fcr run --set`` builds them (cli._unit: the study
    unit with ``parse_set`` overrides; ``make_request``), one lane each, scored as one set.
    """
    unit = UnitConfig.load().with_overrides(parse_set([f'{GAIN}={gain!r}',
                                                       f'{FEEDBACK}={feedback!r}']))
    return [make_request(f'fcr-n-sine:{p}', 0.75, 0.04, None, unit, '2025') for p in PERIODS]


def _assert_same_margins(row, reference):
    expected = {r.quantity: r for r in reference.results}
    for quantity in ('stability_margin', 'performance_margin'):
        assert row[f'fcr-n-sine.{quantity}'] == pytest.approx(
            expected[quantity].value, abs=1e-9, rel=0)
        assert row[f'fcr-n-sine.{quantity}.margin'] == pytest.approx(
            expected[quantity].margin, abs=1e-9, rel=0)
    assert row['fcr-n-sine.R8.passed'] is expected['stability_margin'].passed
    assert row['fcr-n-sine.R9.passed'] is expected['performance_margin'].passed
    assert row['fcr-n-sine.passed'] is reference.passed


def test_every_set_has_the_margins_of_its_own_runs_scored_as_a_set(local):
    _folder, _spec, out = local
    rows = read_table(out / 'table.csv')
    requests = [r for row in rows for r in _reference(row[GAIN], row[FEEDBACK])]
    results = simulate(requests, progress=False)  # lanes do not affect each other
    settings = EvaluationSettings(t_fme_s=1.0)
    for k, row in enumerate(rows):
        mine = results[k * len(PERIODS):(k + 1) * len(PERIODS)]
        reference = score_sine_group([(r.t, r.signals, r.metadata) for r in mine], settings,
                                     '2025')
        _assert_same_margins(row, reference)
    # The grid spans both verdicts of Requirement 9 (else the comparison proves little).
    assert {row['fcr-n-sine.R9.passed'] for row in rows} == {True, False}


def test_kaplan_fcr_run_of_a_set_gives_its_margins(local, tmp_path):
    """The command itself for the centre set (K 0.55, T_feedback 26 s): bags read back."""
    _folder, _spec, out = local
    row = read_table(out / 'table.csv')[4]
    assert (row[GAIN], row[FEEDBACK]) == (0.55, 26.0)
    items = []
    for period in PERIODS:
        bags = tmp_path / f'run{period}'
        code = cli.main(['run', f'fcr-n-sine:{period}', '--load', '0.75', '--droop', '0.04',
                         '--set', f'{GAIN}={row[GAIN]!r}', '--set',
                         f'{FEEDBACK}={row[FEEDBACK]!r}', '--t-fme', '1', '--out', str(bags)])
        assert code == 0
        t, signals, meta, _notes = load_bag(next(bags.iterdir()))
        items.append((t, signals, meta))
    _assert_same_margins(row, score_sine_group(items, EvaluationSettings(t_fme_s=1.0),
                                               '2025'))


def test_kept_results_hold_the_rows_values(local):
    _folder, _spec, out = local
    rows = read_table(out / 'table.csv')
    for row in rows:
        doc = yaml.safe_load((out / 'results' / f'{row["set"]:06d}.json').read_text())
        assert doc['parameters'] == {GAIN: row[GAIN], FEEDBACK: row[FEEDBACK]}
        results = {r['quantity']: r for r in doc['tests'][0]['results']}
        # The results JSON rounds to 6 decimals (evaluation/results.py).
        assert results['stability_margin']['value'] == pytest.approx(
            row['fcr-n-sine.stability_margin'], abs=5e-7)


def test_a_dask_scheduler_on_loopback_gives_the_identical_table(local):
    distributed = pytest.importorskip('distributed')
    folder, spec, out = local
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol='tcp', host='127.0.0.1',
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith('tcp://127.0.0.1:')
        code = cli.main(['sweep', str(spec), '--out', str(folder / 'dask'), '--scheduler',
                         address])
    assert code == 0
    assert (folder / 'dask' / 'table.csv').read_bytes() == (out / 'table.csv').read_bytes()


#: The sweep command with its chunk writer slowed down: the second chunk's file is cut short
#: (a part written under a temporary name) and the process then waits to be killed, so the
#: kill below always lands after the first chunk and before the others, however fast.
KILLED_SWEEP = """
import sys, time
from kaplan_fcr_ros import cli
from kaplan_fcr_ros.study import sweep
real, calls = sweep.write_chunk, []
def write_chunk(path, rows):
    calls.append(path)
    if len(calls) == 2:
        path.with_name('.' + path.name + '.cut.tmp').write_text('set,governor.stab')
        time.sleep(600)
    real(path, rows)
sweep.write_chunk = write_chunk
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_killed_sweep_resumes_without_redoing_finished_chunks(local, capfd):
    folder, _spec, out = local
    spec = _spec_file(folder, dict(GRID, chunk_size=3), 'chunked.yaml')  # 3 chunks of 3 sets
    target = folder / 'resumed'
    proc = subprocess.Popen([sys.executable, '-c', KILLED_SWEEP, 'sweep', str(spec),
                             '--out', str(target), '--workers', '1'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = target / 'chunks' / '0000.csv'
    cut = target / 'chunks' / '.0001.csv.cut.tmp'
    try:
        deadline = time.monotonic() + 300
        while not cut.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert first.exists() and cut.exists(), 'the sweep did not get to its second chunk'
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert not (target / 'table.csv').exists()
    stat = first.stat()
    capfd.readouterr()
    # Resumed on two local worker processes (one chunk each).
    assert cli.main(['sweep', str(spec), '--out', str(target), '--workers', '2',
                     '--resume']) == 0
    err = capfd.readouterr().err
    assert '6 sets to run in 2 chunks' in err and '1 finished chunks kept' in err
    assert '2 local worker process(es)' in err
    assert (first.stat().st_ino, first.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    # Chunked differently, killed and resumed: the same table as the one-chunk sweep.
    assert (target / 'table.csv').read_bytes() == (out / 'table.csv').read_bytes()


def test_record_writes_each_runs_bag_and_the_bags_score_to_the_row(tmp_path):
    data = dict(GRID, grid={GAIN: [0.25]}, tests=[dict(TEST, periods=[10, 15])])
    spec = _spec_file(tmp_path, data)
    out = tmp_path / 'out'
    assert cli.main(['sweep', str(spec), '--out', str(out), '--record']) == 0
    row = read_table(out / 'table.csv')[0]
    bags = sorted((out / 'bags' / 'set_000000').iterdir())
    assert [b.name for b in bags] == ['1_fcr-n-sine_10', '1_fcr-n-sine_15']
    items = [load_bag(b)[:3] for b in bags]
    _assert_same_margins(row, score_sine_group(items, EvaluationSettings(t_fme_s=1.0), '2025'))


def test_a_failed_chunk_exits_3_keeps_the_others_and_resume_runs_it(tmp_path, monkeypatch,
                                                                     capsys):
    from kaplan_fcr_ros.study import sweep
    data = dict(GRID, grid={GAIN: [0.25, 0.5, 0.75]}, tests=[dict(TEST, periods=[10])],
                chunk_size=1)
    spec = _spec_file(tmp_path, data)
    out = tmp_path / 'out'
    real = sweep.evaluate_chunk

    def failing(*args, **kwargs):
        if args[6] == 1:  # first_index: the second chunk
            raise RuntimeError('worker lost')
        if args[6] == 2:  # the third: finished before (its file is kept, not run again)
            rows = [{'set': 2, GAIN: 0.75}]
            return rows, None
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep, 'evaluate_chunk', failing)
    assert cli.main(['sweep', str(spec), '--out', str(out), '--workers', '1']) == 3
    assert 'chunk 1 failed: RuntimeError: worker lost' in capsys.readouterr().out
    assert sorted(p.name for p in (out / 'chunks').iterdir()) == [
        '0000.csv', '0000.seal.json', '0002.csv', '0002.seal.json']  # each with its seal
    assert not (out / 'table.csv').exists()
    monkeypatch.setattr(sweep, 'evaluate_chunk', real)
    assert cli.main(['sweep', str(spec), '--out', str(out), '--workers', '1',
                     '--resume']) == 0
    rows = read_table(out / 'table.csv')
    assert [r['set'] for r in rows] == [0, 1, 2]
    assert rows[1]['fcr-n-sine.evaluable'] is not None  # run now
    assert rows[2]['fcr-n-sine.evaluable'] is None  # the kept chunk's row, not run again


def test_an_output_folder_in_use_needs_resume_and_the_same_spec(local, capsys):
    folder, spec, out = local
    assert cli.main(['sweep', str(spec), '--out', str(out)]) == EXIT_INPUT
    assert 'add --resume' in capsys.readouterr().err
    other = _spec_file(folder, dict(GRID, t_fme=0), 'other.yaml')
    assert cli.main(['sweep', str(other), '--out', str(out), '--resume']) == EXIT_INPUT
    assert 'is another sweep (it differs in t_fme)' in capsys.readouterr().err
    # The same spec resumed: every chunk is finished, nothing runs, the table is rewritten.
    before = (out / 'table.csv').read_bytes()
    assert cli.main(['sweep', str(spec), '--out', str(out), '--resume']) == 0
    assert (out / 'table.csv').read_bytes() == before


BAD_SPECS = [
    ({'grids': {}}, 'unknown key(s) grids'),
    ({'grid': {'governor.stability.gian': [0.1]}}, 'governor.stability.gian: unknown unit key'),
    ({'grid': {GAIN: {'from': 0.1, 'to': 1.0, 'points': 1}}},
     'points is 1, expected an integer from 2 to 10000'),
    ({'grid': {GAIN: [0.1, -1]}}, 'is outside the allowed range [0, 100]'),
    ({'grid': {GAIN: [0.1, 0.1]}}, 'lists a value twice'),
    ({'grid': {'governor.feedback': {'from': 0, 'to': 1, 'points': 2}}}, 'needs a numeric key'),
    ({'sample': {'n': 10, 'seed': 1, 'parameters': {GAIN: {'uniform': [0.1, 1.0]}}}},
     'give either grid or sample, not both'),
    ({'edition': 2024}, 'edition is 2024, expected one of 2023, 2025'),
    ({'t_fme': -1}, 't_fme is -1, expected a number of seconds from 0 to 60'),
    ({'tests': [{'test': 'fcr-n-sine', 'initial_gv': 0.75, 'periods': [10]}]},
     'tests, test 1: missing droop'),
    ({'tests': [dict(TEST, periods=[0.5])]}, 'a period is 0.5 s, expected 1 to 1000 s'),
    ({'tests': [dict(TEST, initial_gv=1.5)]}, 'initial_gv is 1.5 pu, expected 0 to 1 pu'),
    ({'unit': 'no_such_unit.yaml'}, 'unit no_such_unit.yaml: no such file'),
    ({'set': {GAIN: 0.3}}, 'given under set and under grid'),
    ({'chunk_size': 0}, 'chunk_size is 0, expected an integer from 1'),
]


@pytest.mark.parametrize('change, message', BAD_SPECS)
def test_a_bad_spec_is_an_input_error_naming_key_value_and_expectation(change, message,
                                                                        tmp_path, capsys):
    data = dict(GRID, **change)
    path = _spec_file(tmp_path, data)
    with pytest.raises(InputError) as err:
        load_spec(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)
    assert cli.main(['sweep', str(path), '--out', str(tmp_path / 'out')]) == EXIT_INPUT
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()  # nothing was run or written


SAMPLE = {'n': 400, 'seed': 7, 'parameters': {
    'waterway.water_time_constant_s': {'uniform': [0.01, 2.0]},
    'guide_vane_servo.backlash_pu': {'normal': [0.0035, 0.004], 'bounds': [0.0, 0.012]},
    'guide_vane_servo.delay_s': {'lognormal': [math.log(0.2), 0.5]}}}


def _sample_spec(sample):
    data = dict(GRID, sample=sample)
    del data['grid']
    return parse_spec(data)


def test_a_sample_is_seeded_bounded_and_follows_its_distributions():
    spec = _sample_spec(SAMPLE)
    again = _sample_spec(SAMPLE)
    assert spec.columns == again.columns and len(spec) == 400
    other = _sample_spec(dict(SAMPLE, seed=8))
    assert other.columns != spec.columns
    tw = np.array(spec.columns['waterway.water_time_constant_s'])
    bl = np.array(spec.columns['guide_vane_servo.backlash_pu'])
    delay = np.array(spec.columns['guide_vane_servo.delay_s'])
    assert tw.min() >= 0.01 and tw.max() <= 2.0
    # Uniform on [0.01, 2]: mean 1.005, sd 0.574; the mean of 400 draws is within 4 sd/sqrt(n).
    assert abs(tw.mean() - 1.005) < 4 * 0.574 / 20
    assert bl.min() >= 0.0 and bl.max() <= 0.012  # truncated to its bounds
    # lognormal [ln 0.2, 0.5]: the median is exp(mu) = 0.2 s; within 4 sd of a sample median.
    assert abs(np.median(np.log(delay)) - math.log(0.2)) < 4 * 0.5 * 1.2533 / 20
    assert spec.set_values(3) == {k: v[3] for k, v in spec.columns.items()}


def test_a_normal_outside_the_allowed_range_needs_bounds():
    sample = dict(SAMPLE, parameters={'guide_vane_servo.backlash_pu':
                                      {'normal': [0.0035, 0.004]}})
    with pytest.raises(InputError, match=r'draws of normal \[0.0035, 0.004\] fall outside the '
                                         r'allowed range \[0, 0.1\] pu; give bounds'):
        _sample_spec(sample)


def test_rows_do_not_depend_on_how_the_lanes_are_split_into_calls():
    """The memory bound (max_lane_steps) only changes how many lanes run per simulate call."""
    tests = [dict(TEST, periods=[10, 15])]
    sets = [{GAIN: 0.25}, {GAIN: 0.5}]
    unit = UnitConfig.load()
    together = evaluate_sets(unit, sets, tests, '2025', 1.0)
    apart = evaluate_sets(unit, sets, tests, '2025', 1.0, max_lane_steps=1)  # a lane a call
    assert together == apart
    assert together[0]['fcr-n-sine.evaluable'] and together[1]['fcr-n-sine.evaluable']
    assert together[0]['fcr-n-sine.stability_margin'] != \
        together[1]['fcr-n-sine.stability_margin']


def test_column_labels_name_the_operating_point_of_single_tests():
    entries = [{'id': '1', 'test': 'fcr-d-up-ramp', 'initial_gv': 0.45, 'droop': 0.04},
               {'id': '2', 'test': 'fcr-d-up-ramp', 'initial_gv': 0.45, 'droop': 0.08,
                'fcr_n_droop': 0.04},
               {'id': '3', 'test': 'fcr-n-step', 'initial_gv': 0.7, 'droop': 0.0133,
                'endurance': True},
               {'id': '4', 'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04,
                'periods': [10]},
               {'id': '5', 'test': 'fcr-d-down-sine', 'initial_gv': 0.65, 'droop': 0.04,
                'periods': [10]},
               {'id': '6', 'test': 'fcr-d-down-sine', 'initial_gv': 0.75, 'droop': 0.04,
                'periods': [10]}]
    assert column_labels(entries) == [
        'fcr-d-up-ramp_Y0.45_Ep0.04', 'fcr-d-up-ramp_Y0.45_Ep0.08_EpN0.04',
        'fcr-n-step_Y0.7_Ep0.0133_endurance', 'fcr-n-sine',
        'fcr-d-down-sine_Y0.65_Ep0.04', 'fcr-d-down-sine_Y0.75_Ep0.04']


def test_shipped_sweep_specs_load():
    for path in sorted((ROOT / 'examples').glob('sweep_*.yaml')):
        spec = load_spec(path)
        assert len(spec) >= 1, path


def _children(pid):
    out = subprocess.run(['ps', '-o', 'pid=', '--ppid', str(pid)], capture_output=True,
                         text=True).stdout
    return [int(x) for x in out.split()]


def _cmdline(pid):
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().decode(errors='replace')
    except OSError:
        return ''  # gone meanwhile


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split()[2] != 'Z'
    except OSError:
        return False


def _tuning_sweep_with_two_workers(out, stderr=subprocess.DEVNULL, **popen):
    """``kaplan-fcr sweep examples/sweep_tuning.yaml --workers 2`` once both workers run:
    ``(process, worker pids)``."""
    proc = subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'sweep',
                             str(ROOT / 'examples' / 'sweep_tuning.yaml'), '--out', str(out),
                             '--workers', '2'], stdout=subprocess.DEVNULL, stderr=stderr,
                            **popen)
    deadline = time.monotonic() + 60
    workers = []
    while proc.poll() is None and time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.2)
        workers = [p for p in _children(proc.pid) if 'spawn_main' in _cmdline(p)]
    if len(workers) < 2:
        proc.kill()
        proc.wait()
        raise AssertionError('the sweep did not start its two workers')
    return proc, workers


def test_killing_a_sweep_leaves_no_worker_processes(tmp_path):
    # Before: SIGKILL of `kaplan-fcr sweep --workers 2` left both worker processes (and the
    # resource tracker) running as orphans until they had finished their chunks.
    proc, _workers = _tuning_sweep_with_two_workers(tmp_path / 'killed')
    try:
        children = _children(proc.pid)
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.2)
    left = [p for p in children if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f'processes of the killed sweep still running: {left}'


def test_ctrl_c_stops_a_sweep_and_its_workers_at_once(tmp_path):
    # Before: after Ctrl-C the sweep waited for its workers to finish their chunks (22 s
    # here), whose rows it then did not keep: the compiled loop sees no KeyboardInterrupt.
    err = tmp_path / 'stderr.log'
    with open(err, 'w') as stream:
        proc, workers = _tuning_sweep_with_two_workers(tmp_path / 'cut', stream,
                                                       start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and 'sets done' not in err.read_text():
            time.sleep(0.2)  # the workers are in their chunks
        os.killpg(proc.pid, signal.SIGINT)  # as the terminal does
        proc.wait(timeout=15)  # the tuning chunks take 20 s or more each here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = err.read_text()
    assert proc.returncode == 3, text[-3000:]
    assert 'sweep tuning: incomplete (interrupted)' in text
    assert 'Traceback' not in text, text[-3000:]
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not [p for p in workers if _alive(p)]
