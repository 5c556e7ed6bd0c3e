"""
Issue 16, item 5: a write that fails after the work is an output error (exit 4), not an input
error; it names the file, says what was completed and how to go on, and leaves no temporary
file; a standard output closed by its reader is not an error of the run.

The attack (issue 16): under ``ulimit -f 20`` (or a full disk) ``sweep`` and ``run`` ended,
after ``36 of 36 sets done``, in ``kaplan-fcr: error: [errno 27] File too large`` with no file
named, exit 2 ("input error, nothing was run"), and left ``.table.csv.tmp``,
``.table.parquet.tmp`` and ``.000023.json.28519.tmp`` behind; ``| head`` gave exit 1 or 2.
The file size limit is set here in the test process itself (``RLIMIT_FSIZE``, what ``ulimit
-f`` sets; Python ignores SIGXFSZ, so a write past it fails with EFBIG) around one in-process
command, with one worker so that nothing runs outside this process.
"""

import os
import resource
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import EXIT_INPUT, EXIT_OK, EXIT_OUTPUT

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / 'examples' / 'sweep_quick.yaml'


@contextmanager
def file_size_limit(limit):
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def leftovers(folder):
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob('*')
                  if '.tmp' in p.name or '.writing-' in p.name or p.name.endswith('.tmp'))


@pytest.fixture(scope='module')
def warm():
    # One sweep without a limit first: compiled kernels and their numba cache exist before
    # any limit is set (a cache write under the limit would be the first failure instead).
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        assert main(['sweep', str(QUICK), '--workers', '1', '--out', f'{tmp}/s']) == EXIT_OK
        return (Path(tmp) / 's' / 'table.csv').read_text()


def test_sweep_table_past_the_size_limit_is_an_output_error(tmp_path, capsys, warm):
    out = tmp_path / 's'
    # 4000 bytes: the chunk (about 1.9 kB) and table.csv (the same) fit, table.parquet
    # (about 9 kB) does not.
    with file_size_limit(4000):
        code = main(['sweep', str(QUICK), '--workers', '1', '--out', str(out)])
    err = capsys.readouterr().err
    assert code == EXIT_OUTPUT, err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f'kaplan-fcr: error: cannot write {out / "table.parquet"}: File too '
                           'large'), line
    assert '4 of 4 sets done' in line and '--resume' in line
    assert leftovers(out) == []  # .table.csv.tmp, .table.parquet.tmp removed
    assert (out / 'chunks' / '0000.csv').is_file()  # what was completed is kept
    # ... and --resume finishes it without running a set again
    assert main(['sweep', str(QUICK), '--workers', '1', '--out', str(out), '--resume']) == 0
    assert '1 chunks kept from before' in capsys.readouterr().out
    assert (out / 'table.csv').read_text() == warm


def test_sweep_results_past_the_size_limit_name_the_file(tmp_path, capsys, warm):
    out = tmp_path / 's'
    # A set's results JSON is about 5.6 kB: the first one fails.
    with file_size_limit(4000):
        code = main(['sweep', str(QUICK), '--workers', '1', '--out', str(out),
                     '--keep-results'])
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == EXIT_OUTPUT, line
    assert f'cannot write {out / "results" / "000000.json"}: File too large' in line
    assert '0 of 4 sets written' in line and '--resume' in line
    assert leftovers(out) == []  # no .000000.json.PID.tmp


def test_run_bag_past_the_size_limit_is_an_output_error(tmp_path, capsys, warm):
    out = tmp_path / 'o'
    with file_size_limit(20 * 1024):  # `ulimit -f 20`
        code = main(['run', 'fcr-n-sine:10', '--out', str(out)])
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == EXIT_OUTPUT, line
    assert 'cannot write' in line and str(out) in line and 'File too large' in line
    assert 'fcr-n-sine:10 was simulated and scored' in line and 'run it again' in line
    assert list(out.iterdir()) == []  # neither the bag nor its staging folder


def test_a_write_without_a_file_name_names_the_last_file_opened(tmp_path, capsys,
                                                                monkeypatch):
    # The fallback for a write that no command wraps: ENOSPC from a bare write() has no file
    # name; the error names the last file opened for writing (output_files' audit hook) and
    # exits 4, not 2.
    import errno

    import kaplan_fcr_ros.cli.unit as unit_cli
    target = tmp_path / 'x.txt'

    def full(_args):
        with open(target, 'w'):
            raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(unit_cli, 'execute', full)  # configure() reads it at parse time
    assert main(['unit', 'show']) == EXIT_OUTPUT
    err = capsys.readouterr().err
    assert f'cannot write {target}: No space left on device' in err


def _closed_stdout(args, cwd):
    """``kaplan-fcr ARGS`` with a standard output whose reader is gone (``| head`` that has
    exited): ``(exit code, stderr)``."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            [sys.executable, '-c', 'import sys; from kaplan_fcr_ros.cli import main; '
             'sys.exit(main())', *map(str, args)], cwd=cwd, stdout=write,
            stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write)
    return proc.returncode, proc.stderr


def test_a_closed_stdout_is_not_an_error_of_the_run(tmp_path, cli_run):
    # Before: `unit show | head` with head gone gave "kaplan-fcr: error: Broken pipe", exit 2.
    code, err = _closed_stdout(['unit', 'show'], tmp_path)
    assert (code, err) == (EXIT_OK, '')
    # score prints its results, then writes them: all of it is still written, and it ends
    # with the code it gives with its output read (3 here: one sine period alone is not
    # evaluable, the same as main() gives in this process)
    bag, _online = cli_run('fcr-n-sine:10')
    expected = main(['score', str(bag), '--out', str(tmp_path / 'a')])
    code, err = _closed_stdout(['score', bag, '--out', tmp_path / 'sc', '--json',
                                tmp_path / 'r.json'], tmp_path)
    assert code == expected, err
    assert 'Broken pipe' not in err and (tmp_path / 'r.json').stat().st_size > 100
    assert (tmp_path / 'sc' / 'results.json').is_file()
    # an input error stays one (its line goes to stderr, which is open)
    code, err = _closed_stdout(['unit', 'show', '--unit', tmp_path / 'none.yaml'], tmp_path)
    assert code == EXIT_INPUT and 'no such file' in err
