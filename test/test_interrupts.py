"""
Ctrl-C while results are being written: what is on disk is whole (a bag at its name holds
the whole run), and the command says "incomplete" and exits 3, never an internal error.

Found in CI: Ctrl-C reached the workers that write a programme's bags; they died mid-bag,
the programme ended with `internal error ... BrokenProcessPool` and no results.json, and a
bag closed by the interrupt held `run/metadata` but no `fcr/frequency` samples.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import message_counts, metadata_counts

from kaplan_fcr_ros.bag import writer
from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.errors import EXIT_INCOMPLETE, EXIT_OUTPUT
from kaplan_fcr_ros.sim.runner import make_request, simulate
from kaplan_fcr_ros.topics import SIGNAL_TOPICS


@pytest.fixture(scope='module')
def short_run():
    return simulate(make_request('fcr-n-sine:10'))[0]


def _columns_then(monkeypatch, action):
    """write_columns does ``action()`` once, in the middle of writing the columns."""
    real = writer.BagWriter.write_columns

    def patched(self, columns):
        half = len(columns) // 2
        real(self, columns[:half])
        action()
        real(self, columns[half:])
    monkeypatch.setattr(writer.BagWriter, 'write_columns', patched)


def _leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith('.'))


def test_ctrl_c_while_a_bag_is_written_finishes_the_bag_then_stops(tmp_path, monkeypatch,
                                                                  short_run):
    _columns_then(monkeypatch, lambda: os.kill(os.getpid(), signal.SIGINT))
    path = tmp_path / 'bag'
    with pytest.raises(KeyboardInterrupt):
        writer.write_run(path, short_run)
    counts, _duration, _total = metadata_counts(path)
    ticks = len(short_run.t)  # 20 periods of 10 s at 100 Hz (make_request's default)
    assert ticks == 20_000
    assert {counts['/' + t.name] for t in SIGNAL_TOPICS} == {ticks}
    by_rosbags, by_mcap = message_counts(path)
    assert by_rosbags == by_mcap == counts
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize('stop', ['second ctrl-c', 'error'])
def test_a_bag_not_finished_is_not_left_behind(tmp_path, monkeypatch, short_run, stop):
    def second_ctrl_c():
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)

    def error():
        raise OSError(28, 'No space left on device')
    _columns_then(monkeypatch, second_ctrl_c if stop == 'second ctrl-c' else error)
    with pytest.raises(KeyboardInterrupt if stop == 'second ctrl-c' else OSError):
        writer.write_run(tmp_path / 'bag', short_run)
    assert list(tmp_path.iterdir()) == []  # neither the bag nor its hidden part
    # Ctrl-C works as before once the bag is done.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_write_run_keeps_refusing_a_bag_that_exists(tmp_path, short_run):
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'other.txt').write_text('mine')
    with pytest.raises(ValueError, match='already exists'):
        writer.write_run(tmp_path / 'bag', short_run)
    assert (tmp_path / 'bag' / 'other.txt').read_text() == 'mine'
    writer.write_run(tmp_path / 'empty', short_run)  # an empty directory is taken
    (tmp_path / 'again').mkdir()
    assert read_bag(writer.write_run(tmp_path / 'again', short_run)).series(
        'fcr/frequency')[1].size == 20_000


# The CLI in a child process, with bag writing or figure drawing slowed down so that the
# Ctrl-C lands while they work (the forked workers inherit the patch).
SLOWED = """
import sys, time
from kaplan_fcr_ros.bag import writer
from kaplan_fcr_ros.prequal import plots
what = sys.argv.pop(1)
if what == 'bags':
    real_columns = writer.BagWriter.write_columns
    def slow_columns(self, columns):
        real_columns(self, columns[:1])
        time.sleep(0.4)  # mid-bag
        real_columns(self, columns[1:])
    writer.BagWriter.write_columns = slow_columns
else:
    real_save = plots.save
    def slow_save(fig, path):
        time.sleep(0.4)
        return real_save(fig, path)
    plots.save = slow_save
from kaplan_fcr_ros.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _interrupt_prequal(tmp_path, what, ready):
    """``kaplan-fcr prequal`` with ``what`` slowed, in its own process group, Ctrl-C to the
    group once ``ready(stderr text)``; returns ``(exit code, stdout, stderr)``."""
    out_log, err_log = tmp_path / 'stdout.log', tmp_path / 'stderr.log'
    argv = [sys.executable, '-c', SLOWED, what, 'prequal', '--out', str(tmp_path / 'p')]
    with open(out_log, 'w') as out, open(err_log, 'w') as err:
        proc = subprocess.Popen(argv, cwd=tmp_path, stdout=out, stderr=err,
                                env=dict(os.environ, PYTHONUNBUFFERED='1'),
                                start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not ready(err_log.read_text()):
            assert proc.poll() is None, err_log.read_text()[-3000:]
            assert time.monotonic() < deadline, err_log.read_text()[-3000:]
            time.sleep(0.05)
        time.sleep(1.0)  # a few bags or figures along
        os.killpg(proc.pid, signal.SIGINT)  # as the terminal does
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, out_log.read_text(), err_log.read_text()


def test_ctrl_c_while_a_programme_writes_its_bags(tmp_path):
    # The study programme: 32 runs, bags written by 2 forked workers, 0.4 s per bag added.
    code, stdout, stderr = _interrupt_prequal(
        tmp_path, 'bags', lambda err: re.search(r'writing 32 bags', err))
    assert code == EXIT_INCOMPLETE, stderr[-3000:]
    assert 'prequal: incomplete (interrupted)' in stderr
    assert 'Traceback' not in stderr and 'internal error' not in stderr, stderr[-3000:]
    out = tmp_path / 'p'
    doc = json.loads((out / 'results.json').read_text())
    assert doc['status'] == 'incomplete' and doc['complete'] is False
    bags = sorted(p for p in (out / 'bags').iterdir())
    assert [b.name for b in bags if b.name.startswith('.')] == []  # no bag half written
    assert 1 <= len(bags) < 32, [b.name for b in bags]  # stopped: no new bag begun
    for bag in bags:  # each whole: every signal topic has the run's samples
        counts, duration_ns, _total = metadata_counts(bag)
        ticks = round(duration_ns / 1e7) + 1  # stamps 0 .. (ticks-1) * 10 ms
        assert {counts['/' + t.name] for t in SIGNAL_TOPICS} == {ticks}, bag
        assert counts['/evaluator/results'] == counts['/run/metadata'] == 1, bag  # the last
        assert read_bag(bag).series('fcr/frequency')[1].size == ticks


def test_ctrl_c_while_a_programme_draws_its_report(tmp_path):
    code, stdout, stderr = _interrupt_prequal(
        tmp_path, 'figures', lambda err: 'done in' in err)
    assert code == EXIT_INCOMPLETE, stderr[-3000:]
    assert 'Traceback' not in stderr and 'internal error' not in stderr, stderr[-3000:]
    assert 'interrupted while drawing the report' in stderr
    out = tmp_path / 'p'
    assert 'results.json is complete' in stdout.replace(str(out / 'results.json'),
                                                        'results.json')
    doc = json.loads((out / 'results.json').read_text())
    assert len(doc['tests']) == 14 and doc['summary']  # the study programme's 14 entries
    figures = sorted((out / 'report').glob('*.png'))
    assert figures, 'no figure finished before the Ctrl-C'
    for figure in figures:  # each whole: a PNG ends with its IEND chunk
        assert figure.read_bytes()[-8:-4] == b'IEND', figure


def test_ctrl_c_while_kaplan_fcr_run_writes_its_bag(tmp_path, monkeypatch, capsys):
    # `kaplan-fcr run`: the bag begun is finished, the run says incomplete (exit 3).
    from kaplan_fcr_ros.cli import main
    _columns_then(monkeypatch, lambda: os.kill(os.getpid(), signal.SIGINT))
    out = tmp_path / 'runs'
    assert main(['run', 'fcr-n-sine:10', '--out', str(out)]) == EXIT_INCOMPLETE
    (bag,) = list(out.iterdir())
    assert not bag.name.startswith('.')
    captured = capsys.readouterr()
    assert f'interrupted; the bag {bag} is written whole' in captured.err
    counts, _duration, _total = metadata_counts(bag)
    assert {counts['/' + t.name] for t in SIGNAL_TOPICS} == {20_000}  # 200 s at 100 Hz
    assert counts['/evaluator/results'] == 1


def test_two_runs_at_once_get_two_bags(tmp_path):
    # Attack on this change: two `kaplan-fcr run fcr-n-sine:10 --out two` started together
    # both chose the same free bag name; the second one's rename then failed (exit 2, its
    # run lost). A name is now claimed with one mkdir: the second run gets `_2`.
    from kaplan_fcr_ros.paths import claim_dir
    assert claim_dir(tmp_path / 'x', 'bag') == tmp_path / 'x' / 'bag'
    assert claim_dir(tmp_path / 'x', 'bag') == tmp_path / 'x' / 'bag_2'
    argv = [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'run', 'fcr-n-sine:10', '--out',
            str(tmp_path / 'two')]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outputs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _out, err in outputs]
    bags = sorted(p.name for p in (tmp_path / 'two').iterdir())
    assert bags == ['study_unit_fcr_n_sine_10_Y0.6_Ep0.04',
                    'study_unit_fcr_n_sine_10_Y0.6_Ep0.04_2']
    for name in bags:
        counts, _duration, _total = metadata_counts(tmp_path / 'two' / name)
        assert {counts['/' + t.name] for t in SIGNAL_TOPICS} == {20_000}


def test_a_run_whose_bag_fails_leaves_no_empty_folder(tmp_path, monkeypatch, capsys):
    from kaplan_fcr_ros.cli import main

    def full_disk():
        raise OSError(28, 'No space left on device')
    _columns_then(monkeypatch, full_disk)
    # A write that fails after the work is an output error, exit 4 (issue 16; errors.py).
    assert main(['run', 'fcr-n-sine:10', '--out', str(tmp_path / 'runs')]) == EXIT_OUTPUT
    assert 'No space left on device' in capsys.readouterr().err
    assert list((tmp_path / 'runs').iterdir()) == []
