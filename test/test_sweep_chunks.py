"""
Issue 16, item 3: ``--resume`` keeps only chunks that prove themselves, and one sweep runs in
a folder at a time.

The attacks (issue 16): rewriting ``chunks/0000.csv`` of ``examples/sweep_quick.yaml`` so that
every ``*passed`` is True and every margin 0.5, ``--resume`` printed ``4 sets in 0 s (1 chunks
kept from before): 4 pass every test`` (the honest run: 0 pass); a chunk of only
``set,passed,evaluable`` rows, or one with another sweep's parameter column, was kept too; two
sweeps of different specs started at once into one folder with ``--resume`` both exited 0 and
the folder held one spec's sets. Each chunk now has a seal (spec SHA-256, sets, columns, file
SHA-256, study/sweep.py) and the folder a lock (``.sweep.lock``).
"""

import csv
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kaplan_fcr_ros import cli
from kaplan_fcr_ros.errors import EXIT_INPUT, EXIT_OK
from kaplan_fcr_ros.study.spec import load_spec
from kaplan_fcr_ros.study.sweep import FolderLock, check_chunk

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / 'examples' / 'sweep_quick.yaml'
SMALL = """name: {name}
tests:
  - {{test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [10]}}
grid:
  {key}: {values}
"""


@pytest.fixture(scope='module')
def honest(tmp_path_factory):
    """``sweep examples/sweep_quick.yaml`` run once: ``(folder, table.csv text)``."""
    out = tmp_path_factory.mktemp('honest') / 'q'
    assert cli.main(['sweep', str(QUICK), '--workers', '1', '--out', str(out)]) == EXIT_OK
    return out, (out / 'table.csv').read_text()


def _copy(src, dst):
    import shutil
    shutil.copytree(src, dst)
    return dst


def _rows(path):
    with open(path, newline='') as fh:
        return list(csv.reader(fh))


def _write_rows(path, rows):
    with open(path, 'w', newline='') as fh:
        csv.writer(fh, lineterminator='\n').writerows(rows)


def _resume(out, capsys, spec=QUICK):
    code = cli.main(['sweep', str(spec), '--workers', '1', '--out', str(out), '--resume'])
    return code, capsys.readouterr()


def test_a_rewritten_chunk_is_rejected_and_run_again(tmp_path, honest, capsys):
    out = _copy(honest[0], tmp_path / 'q')
    chunk = out / 'chunks' / '0000.csv'
    rows = _rows(chunk)
    header = rows[0]
    for row in rows[1:]:  # the doctoring: every verdict True, every margin 0.5
        for i, name in enumerate(header):
            if name.endswith('passed'):
                row[i] = 'True'
            elif name.endswith('margin'):
                row[i] = '0.5'
    _write_rows(chunk, rows)
    code, io = _resume(out, capsys)
    assert code == EXIT_OK
    assert f'chunk {chunk} rejected: its content changed after it was written' in io.err
    assert '4 sets in' in io.out and '0 pass every test' in io.out  # the honest count
    assert 'kept from before' not in io.out
    assert (out / 'table.csv').read_text() == honest[1]


def test_a_chunk_of_only_verdicts_without_its_seal_is_run_again(tmp_path, honest, capsys):
    out = _copy(honest[0], tmp_path / 'q')
    chunk = out / 'chunks' / '0000.csv'
    _write_rows(chunk, [['set', 'passed', 'evaluable']] + [[str(i), 'True', 'True']
                                                          for i in range(4)])
    (out / 'chunks' / '0000.seal.json').unlink()
    code, io = _resume(out, capsys)
    assert code == EXIT_OK and f'chunk {chunk} rejected: it has no seal' in io.err
    assert '0 pass every test' in io.out
    assert (out / 'table.csv').read_text() == honest[1]


def test_another_sweeps_chunk_with_its_seal_is_rejected(tmp_path, honest, capsys):
    # A chunk (and its seal) of another spec with another parameter column, put in place of
    # this sweep's: its seal names another spec.
    other = tmp_path / 'other.yaml'
    other.write_text(SMALL.format(name='quick', key='governor.stability.feedback_time_s',
                                  values='[10, 20, 30, 31]'))
    assert cli.main(['sweep', str(other), '--workers', '1', '--out',
                     str(tmp_path / 'o')]) == EXIT_OK
    out = _copy(honest[0], tmp_path / 'q')
    for name in ('0000.csv', '0000.seal.json'):
        (out / 'chunks' / name).write_bytes((tmp_path / 'o' / 'chunks' / name).read_bytes())
    capsys.readouterr()
    code, io = _resume(out, capsys)
    assert code == EXIT_OK
    assert "rejected: its seal is another spec's (another sweep wrote it)" in io.err
    assert (out / 'table.csv').read_text() == honest[1]


def test_check_chunk_names_each_disagreement(tmp_path, honest):
    # The checks behind the rejections, one by one (a seal rewritten to match the doctored
    # bytes still leaves the parameter values to disagree with the spec).
    import hashlib
    import json
    out = _copy(honest[0], tmp_path / 'q')
    spec = load_spec(QUICK)
    chunk, seal = out / 'chunks' / '0000.csv', out / 'chunks' / '0000.seal.json'
    assert check_chunk(chunk, spec, 0, 4) is None
    assert check_chunk(chunk, spec, 0, 3) == 'its seal is for the sets [0, 4], expected [0, 3]'
    rows = _rows(chunk)
    gain = rows[0].index('governor.stability.gain')
    rows[1][gain] = '0.3'
    _write_rows(chunk, rows)
    record = json.loads(seal.read_text())
    record['sha256'] = hashlib.sha256(chunk.read_bytes()).hexdigest()
    seal.write_text(json.dumps(record))
    assert check_chunk(chunk, spec, 0, 4) == ("set 0: governor.stability.gain is '0.3', the "
                                              'spec gives 0.25')
    assert check_chunk(out / 'chunks' / '0001.csv', spec, 4, 8) == 'not written'


def test_a_folder_in_use_by_another_sweep_is_refused(tmp_path, capsys):
    out = tmp_path / 'busy'
    spec = tmp_path / 's.yaml'
    spec.write_text(SMALL.format(name='s', key='governor.stability.gain', values='[0.25]'))
    lock = FolderLock(out)
    try:
        for extra in ([], ['--resume']):
            code = cli.main(['sweep', str(spec), '--workers', '1', '--out', str(out), *extra])
            err = capsys.readouterr().err
            assert code == EXIT_INPUT
            assert f'--out {out}: another sweep is running in this folder (process ' in err
            assert [p.name for p in out.iterdir()] == ['.sweep.lock']  # nothing written
    finally:
        lock.release()
    assert not out.exists()  # the lock made the folder, nothing else wrote to it


def test_two_sweeps_started_at_once_into_one_folder(tmp_path):
    # The race: two specs, --resume, one folder, started together. Exactly one runs;
    # the other is refused (the folder in use, or, if it starts after the first has ended,
    # holding another spec); the folder holds the one that ran.
    specs = []
    for name, value in (('a', 0.25), ('b', 0.5)):
        path = tmp_path / f'{name}.yaml'
        path.write_text(SMALL.format(name=name, key='governor.stability.gain',
                                     values=f'[{value}]'))
        specs.append(path)
    out = tmp_path / 'race'
    procs = [subprocess.Popen([sys.executable, '-c', 'import sys; from kaplan_fcr_ros.cli '
                               'import main; sys.exit(main())', 'sweep', str(s), '--out',
                               str(out), '--resume', '--workers', '1'],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for s in specs]
    results = [(p.wait(timeout=300), p.stdout.read(), p.stderr.read()) for p in procs]
    codes = sorted(r[0] for r in results)
    assert codes == [EXIT_OK, EXIT_INPUT], results
    ran = [i for i, r in enumerate(results) if r[0] == EXIT_OK][0]
    refused = results[1 - ran][2]
    assert ('another sweep is running in this folder' in refused
            or 'is another sweep' in refused), refused
    assert f'name: {"ab"[ran]}' in (out / 'spec.yaml').read_text()
    assert [r[0] for r in _rows(out / 'table.csv')[1:]] == ['0']
