"""
Issue 16, item 6 (the small ones, beside test_launcher_messages.py): errors never quote a
foreign file's contents, a manifest listing one log twice is refused, and a stopped sweep
worker is reported (and does not hold the sweep up once every chunk is done).

The attacks (issue 16): an error on ``unit: /etc/passwd`` or ``replay:/etc/passwd`` quoted a
line of that file; a manifest listing one file twice scored it twice without a word; a
SIGSTOPped sweep worker left the parent printing "24 of 24 sets done" with no table until
SIGCONT (the pool's shutdown waits for every worker to take its exit sentinel). Now the sweep
says which worker is stopped while chunks run, and continues it once every chunk is done. A stand-in for /etc/passwd with a made-up secret is used (the real one need not
exist or hold anything).
"""

import subprocess
import sys
import textwrap

import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import EXIT_INPUT

SECRET = 'hunter2'
PASSWD = f'root:x:0:0:root:/root:/bin/bash\nsvc: {SECRET} token\nuser:{SECRET}:1000\n'


@pytest.fixture
def passwd(tmp_path):
    path = tmp_path / 'passwd'
    path.write_text(PASSWD)
    return path


def test_errors_never_quote_a_foreign_file(tmp_path, passwd, capsys):
    unit = tmp_path / 'u.yaml'
    unit.write_text(f'unit: {passwd}\n')
    sweep = tmp_path / 'sw.yaml'
    sweep.write_text(f'name: x\nunit: {passwd}\ntests: [{{test: fcr-n-sine, initial_gv: 0.75, '
                     'droop: 0.04, periods: [10]}]\ngrid: {governor.stability.gain: [0.25]}\n')
    log = tmp_path / 'G1_Fcrn_Step_SE3_UTC_000000-001000_10Hz_20240101.csv'
    log.write_text(PASSWD)
    manifest_csv = tmp_path / 'm.csv'
    manifest_csv.write_text(PASSWD)
    out = tmp_path / 'o'
    cases = [['unit', 'show', '--unit', passwd],
             ['unit', 'show', '--unit', unit],
             ['run', f'replay:{passwd}', '--out', out],
             ['run', '--spec', passwd, '--out', out],
             ['sweep', sweep, '--out', out],
             ['prequal', '--programme', passwd, '--out', out],
             ['score', '--manifest', passwd, '--out', out],
             ['score', '--manifest', manifest_csv, '--out', out],
             ['score', log, '--capacity', '1', '--out', out]]
    for args in cases:
        assert main(list(map(str, args))) == EXIT_INPUT, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, (args, err)
        assert SECRET not in err and 'root:x' not in err and '/bin/bash' not in err, (args, err)


def test_a_manifest_listing_one_log_twice_is_refused(tmp_path, capsys):
    log = tmp_path / 'G1_Fcrn_Step_SE3_UTC_000000-001000_10Hz_20240101.csv'
    log.write_text('DateTime,InsAcPow\n')
    (tmp_path / 'sub').mkdir()
    manifest = tmp_path / 'sub' / 'm.yaml'
    manifest.write_text(f'tests:\n  - {{file: ../{log.name}, capacity: 1}}\n'
                        f'  - {{file: {log}, capacity: 1}}\n')  # the same file, spelt twice
    assert main(['score', '--manifest', str(manifest), '--out', str(tmp_path / 'o')]) == \
        EXIT_INPUT
    err = capsys.readouterr().err
    assert f'manifest {manifest}, line 3, key file: {log} is already listed (line 2) for the ' \
           'same test; list each log once' in err
    assert not (tmp_path / 'o').exists()


#: Two chunks on two local workers: the first returns its worker's pid, which the parent
#: then stops (SIGSTOP) while the second chunk still runs. Before issue 16 the sweep
#: never ended (the pool's shutdown waited for the stopped worker).
STOPPED_WORKER = textwrap.dedent('''
    import os, signal, sys, time
    from kaplan_fcr_ros.study.execute import run_tasks

    def chunk(key, progress=None):
        # 'a' lasts long enough for the second worker to start and take 'b' (so that the
        # worker stopped after 'a' is idle), 'b' long enough to be running when it is stopped
        time.sleep(2.0 if key == 'a' else 8.0)
        return os.getpid()

    if __name__ == '__main__':
        notes = []
        for key, pid, error in run_tasks(chunk, [('a', ('a',)), ('b', ('b',))], workers=2,
                                         on_note=notes.append):
            assert error is None, error
            if key == 'a':  # once it is idle (not inside the result queue's write)
                time.sleep(1.0)
                os.kill(pid, signal.SIGSTOP)
                stopped = pid
        print('\\n'.join(notes))
        print('done', stopped)
''')


def test_a_stopped_sweep_worker_is_reported_and_does_not_hold_up_the_end(tmp_path):
    script = tmp_path / 'stopped_worker.py'
    script.write_text(STOPPED_WORKER)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    pid = lines[-1].split()[1]
    assert lines[-1] == f'done {pid}'
    assert (f'worker process {pid} is stopped (SIGSTOP?): the sweep waits for it to be '
            f'continued (kill -CONT {pid})') in lines
    assert (f'worker process {pid} is stopped (SIGSTOP?) with no chunk left: continued so '
            'that it can exit') in lines
