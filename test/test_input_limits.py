"""
Issue 16, item 2: every path a command reads is a regular file within a size limit.

The attack (issue 16): ``kaplan-fcr unit show --unit /dev/zero`` and ``bag recover`` on a bag
whose ``.mcap`` links to ``/dev/zero`` grew to about 24 GB until the kernel killed them; under
``ulimit -v 2500000`` the unit, spec, sweep spec, programme and manifest readers ended in
``internal error ... MemoryError`` (exit 3), and a FIFO as a bag's ``.mcap`` made ``score`` and
``bag recover`` hang. Each reader is run here as a subprocess under the same address-space
limit (``RLIMIT_AS`` = 2.5 GB, the issue's ``ulimit -v 2500000``) and a 60 s timeout (the
commands of one test in one subprocess, one after the other: ``kaplan_many``), with
``/dev/zero``, a FIFO without a writer and a sparse file larger than its kind's limit
(kaplan_fcr_ros/input_files.py): each must end in exit 2 with one line naming the file and
what it is.
"""

import json
import os
import re
import resource
import subprocess
import sys

import pytest

from kaplan_fcr_ros.errors import EXIT_INPUT
from kaplan_fcr_ros.input_files import (CHARACTERISTIC_BYTES, CONFIG_BYTES, CSV_BYTES,
                                        MCAP_BYTES, RESULTS_BYTES)

LIMIT_BYTES = 2_500_000 * 1024  # the issue's `ulimit -v 2500000` (KiB)
TIMEOUT_S = 60


def _limited():
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


def kaplan(args, cwd):
    """``kaplan-fcr ARGS`` under the memory limit: ``(exit code, stderr)``."""
    return kaplan_many([(args, cwd)])[0]


#: Runs ``kaplan-fcr`` once per command of a JSON list ``[[args, cwd], ...]`` in this one
#: process, each with its own stderr, and prints ``[[code, stderr], ...]`` as JSON (the line
#: before each command names it, so a command that hangs is named by the timeout's output).
_MANY = """
import io, json, os, sys
from kaplan_fcr_ros.cli import main
out = []
for args, cwd in json.loads(sys.argv[1]):
    print('running', json.dumps(args), file=sys.__stdout__, flush=True)
    os.chdir(cwd)
    sys.stderr = err = io.StringIO()
    try:
        code = main(args)
    finally:
        sys.stderr = sys.__stderr__
    out.append([code, err.getvalue()])
print('RESULTS ' + json.dumps(out), file=sys.__stdout__, flush=True)
"""


def kaplan_many(commands):
    """
    Each ``(args, cwd)`` of ``commands`` as ``kaplan-fcr ARGS`` from ``cwd``, all in one
    subprocess under the memory limit (one interpreter start, not one per command: the
    readers refuse before reading, so a command costs milliseconds, its start ~1 s); returns
    ``[(exit code, stderr)]`` in order.
    """
    batch = json.dumps([[list(map(str, args)), str(cwd)] for args, cwd in commands])
    try:
        proc = subprocess.run([sys.executable, '-c', _MANY, batch], capture_output=True,
                              text=True, timeout=TIMEOUT_S, preexec_fn=_limited)
    except subprocess.TimeoutExpired as exc:
        started = (exc.stdout or b'').decode(errors='replace').strip().splitlines()
        raise AssertionError(f'timed out after {TIMEOUT_S} s in: '
                             f'{started[-1] if started else "the start"}') from None
    results = [line for line in proc.stdout.splitlines() if line.startswith('RESULTS ')]
    assert results, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    return [tuple(r) for r in json.loads(results[-1][len('RESULTS '):])]


@pytest.fixture
def targets(tmp_path):
    """name -> ``(path, what the error says it is)``: /dev/zero, a FIFO, oversized files."""
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    out = {'zero': ('/dev/zero', 'is a character device, not a regular file'),
           'fifo': (fifo, 'is a FIFO (named pipe), not a regular file')}
    for name, size in (('big.yaml', CONFIG_BYTES), ('big.csv', CSV_BYTES),
                       ('big.npz', CHARACTERISTIC_BYTES), ('big.mcap', MCAP_BYTES),
                       ('big.json', RESULTS_BYTES)):
        path = tmp_path / name
        with open(path, 'wb') as fh:  # sparse: no disk used
            fh.truncate(size + 1)
        out[name] = (path, f'{size + 1} bytes, expected')
    return out


def linked(tmp_path, name, target):
    """``tmp_path/name`` as a symbolic link to ``target`` (a name with the reader's suffix)."""
    link = tmp_path / name
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target)
    return link


def commands(tmp_path, source, target):
    """The commands that read ``source`` as each kind of input (``target`` for a link)."""
    out = tmp_path / 'out'
    unit = tmp_path / 'u.yaml'
    unit.write_text(f'unit:\n  characteristic: {linked(tmp_path, "ch/c.npz", target)}\n')
    return {
        'unit': ['unit', 'show', '--unit', source],
        'run --spec': ['run', '--spec', source, '--out', out],
        'sweep spec': ['sweep', source, '--out', out],
        'programme': ['prequal', '--programme', source, '--out', out],
        'manifest': ['score', '--manifest', source, '--out', out],
        'characteristic': ['run', 'fcr-n-sine:10', '--unit', unit, '--out', out],
        'TSO CSV': ['score', linked(tmp_path, 'G1_Fcrn_Step_SE3_UTC_000000-001000_10Hz_'
                                              '20240101.csv', target), '--capacity', '10'],
        'replay': ['run', f'replay:{source}', '--out', out],
        'bag (score)': ['score', linked(tmp_path, 'bag_a/bag_a_0.mcap', target).parent],
        'bag (recover)': ['bag', 'recover', linked(tmp_path, 'bag_b/bag_b_0.mcap',
                                                    target).parent],
        'bag (run --spec)': ['run', '--spec', linked(tmp_path, 'bag_c/bag_c_0.mcap',
                                                     target).parent, '--out', out],
        # the readers merged after the attack round: index tests (issue 18), a test report
        # to fit (issue 18), a bag played to the live view (issue 17), a PLC register map
        # (issue 15)
        'index tests': ['characteristic', linked(tmp_path, 'idx/points.csv', target),
                        '--out', out],
        'report': ['identify', '--report', linked(tmp_path, 'rep/report.json', target),
                   '--out', out],
        'bag (serve)': ['serve', linked(tmp_path, 'bag_d/bag_d_0.mcap', target)],
        'register map': ['soft-plc', '--map', source, '--duration', '1'],
    }


@pytest.mark.parametrize('kind', ['zero', 'fifo'])
def test_no_reader_reads_a_device_or_a_fifo(tmp_path, targets, kind):
    path, expected = targets[kind]
    named = commands(tmp_path, path, path)
    outcomes = kaplan_many([(args, tmp_path) for args in named.values()])
    for name, (code, err) in zip(named, outcomes):
        lines = err.strip().splitlines()
        assert code == EXIT_INPUT, (name, code, err[-800:])
        assert len(lines) == 1 and expected in lines[0], (name, err)
        assert 'internal error' not in err and 'Traceback' not in err, name
        assert not (tmp_path / 'out').exists(), name


def test_every_reader_refuses_a_file_over_its_limit(tmp_path, targets):
    # Each reader against a sparse file one byte over its kind's limit (input_files.py):
    # refused from its size, before anything is read.
    kinds = {'unit': 'big.yaml', 'run --spec': 'big.yaml', 'sweep spec': 'big.yaml',
             'programme': 'big.yaml', 'manifest': 'big.yaml', 'characteristic': 'big.npz',
             'TSO CSV': 'big.csv', 'replay': 'big.csv', 'bag (score)': 'big.mcap',
             'bag (recover)': 'big.mcap', 'bag (run --spec)': 'big.mcap',
             'index tests': 'big.csv', 'report': 'big.json', 'bag (serve)': 'big.mcap',
             'register map': 'big.yaml'}
    batch, expectations = [], []
    for name, big in kinds.items():
        path, expected = targets[big]
        sub = tmp_path / name.replace(' ', '_').replace('(', '').replace(')', '')
        sub.mkdir()
        source = sub / big
        source.symlink_to(path)
        batch.append((commands(sub, source, path)[name], sub))
        expectations.append((name, expected))
    for (name, expected), (code, err) in zip(expectations, kaplan_many(batch)):
        assert code == EXIT_INPUT, (name, code, err[-800:])
        assert len(err.strip().splitlines()) == 1 and expected in err, (name, err)


def test_a_study_table_is_read_by_the_input_file_rules(tmp_path, targets):
    # study/analysis.read_table opened the file itself (issue 23): a FIFO would block it, a
    # huge file be read whole. Now refused as every reader refuses them.
    from kaplan_fcr_ros.errors import InputError
    from kaplan_fcr_ros.study.analysis import read_table
    for kind in ('fifo', 'big.json'):
        path, expected = targets[kind]
        with pytest.raises(InputError, match=re.escape(expected)):
            read_table(path)
    bad = tmp_path / 'table.csv'
    bad.write_bytes(b'set,passed\n1,\xff\n')
    with pytest.raises(InputError, match='not UTF-8'):
        read_table(bad)
    good = tmp_path / 'good.csv'
    good.write_text('set,passed\n1,True\n')
    assert read_table(good) == [{'set': 1, 'passed': True}]
