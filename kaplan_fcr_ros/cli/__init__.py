"""
The ``kaplan-fcr`` command line.

One module per command, each with ``configure(subparsers)`` (its parser and options) and
``execute(args)`` (runs it, returns the exit code): ``run``, ``launch``, ``check_governor``,
``score``, ``prequal``, ``compare``, ``tune``, ``sweep``, ``identify``, ``characteristic``,
``import_csv``, ``export_csv``, ``bag`` and ``unit``. The options they share are in :mod:`.options`, what
several print in :mod:`.output`; the verdict of a results dict and the exit code come from the
results core, :mod:`kaplan_fcr_ros.core.status`.

Every command ends with one exit code of :mod:`kaplan_fcr_ros.errors`: 0 work completed and
scored (whatever the verdict), 1 with ``--strict`` a requirement failed, 2 usage or input error
(one line on stderr), 3 run incomplete (interrupted, failed, crashed) or not evaluable, 4 the
work ran but writing its results failed (full disk, file size limit, read-only). A standard
output closed by its reader (``| head``) is not an error of the run: what is still printed is
dropped and the command ends with its own code.

The names that code outside the command line imports from ``kaplan_fcr_ros.cli`` (``main``,
the verdict functions, ``launch_complete``, ``bag_name``, ``unique_dir``...) stay importable
from here.
"""

import gc
import io
import os
import sys
import traceback
import warnings
from pathlib import Path

from .. import __version__
from ..core.status import (exit_code, incomplete_result, prequal_exit_code,  # noqa: F401
                           status_of, unchecked, with_status)
from ..errors import EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OUTPUT, OutputError
from ..output_files import last_written, output_errno, track_writes
from ..paths import claim_dir, unique_dir  # noqa: F401  (kaplan_fcr_ros.cli.unique_dir)
from ..unit_config import UnitConfig, parse_set  # noqa: F401
from . import (bag, characteristic, check_governor, compare, export_csv, identify, import_csv,
               launch, live, plc, prequal, run, score, soft_plc, sweep, tune, unit)
from .launch import launch_complete  # noqa: F401
from .options import (AREA, CAPACITY, DOMAIN_ID, DROOP, LOAD, NAMESPACE,  # noqa: F401
                      PERIOD, SECONDS, T_FME, TEST_DEFAULTS, Parser, area, bag_name,
                      check_out_dir, check_out_file, integer, namespace, number)
from .output import print_result  # noqa: F401

#: The command modules in the order ``kaplan-fcr --help`` lists them.
COMMANDS = (run, launch, check_governor, score, prequal, compare, tune, sweep, identify,
            characteristic, import_csv, export_csv, bag, unit, live, soft_plc, plc)


def build_parser():
    """The ``kaplan-fcr`` parser: every command module's parser and options."""
    parser = Parser(
        prog='kaplan-fcr', description='Nordic FCR prequalification test bench for a '
        'simulated Kaplan unit.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    subparsers = parser.add_subparsers(dest='command', required=True, parser_class=Parser)
    for command in COMMANDS:
        command.configure(subparsers)
    return parser


def main(argv=None):
    """
    Run ``kaplan-fcr`` with ``argv`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code (:mod:`kaplan_fcr_ros.errors`): an input error, an ``OSError`` or a
        too deeply nested input is one line on stderr and 2; Ctrl-C is 3; a bug prints its
        traceback and is 3.
    """
    if sys.stdout is sys.__stdout__ and sys.stdout is not None:
        sys.stdout = ClosedPipeTolerant(sys.stdout)
    track_writes()
    warnings.formatwarning = _one_line_warning
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (2), or --help / --version (0)
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    code = _execute(args)
    if argv is None:
        # The program ends now: its objects need no collecting on the way out (a programme's
        # results are some 2 * 10^5 of them; the interpreter's final collections took ~0.8 s).
        gc.freeze()
    return code


_FORMAT_WARNING = warnings.formatwarning
_PACKAGE = str(Path(__file__).resolve().parents[1])


def _one_line_warning(message, category, filename, lineno, line=None):
    """The tool's own warnings (a bag cut short...) as one line, ``kaplan-fcr: warning:
    ...``, not Python's two with a file name and source line; others as Python shows them."""
    if issubclass(category, UserWarning) and str(filename).startswith(_PACKAGE):
        return f'kaplan-fcr: warning: {message}\n'
    return _FORMAT_WARNING(message, category, filename, lineno, line)


def _execute(args):
    """``args.func(args)`` with the exit code of each kind of failure (see :func:`main`)."""
    try:
        return args.func(args)
    except OutputError as exc:
        print(f'kaplan-fcr: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_OUTPUT
    except ValueError as exc:  # InputError and the modules' own checks
        print(f'kaplan-fcr: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        if output_errno(exc):  # only a write gives these: the work ran, its output failed
            path = exc.filename or last_written() or 'a result file'
            print(f'kaplan-fcr: error: cannot write {path}: {exc.strerror or exc}; the '
                  'results of this command are not complete: free space (or raise the file '
                  'size limit) and run it again', file=sys.stderr)
            return EXIT_OUTPUT
        where = f'{exc.filename}: ' if exc.filename else ''
        print(f'kaplan-fcr: error: {where}{exc.strerror or exc}', file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print('kaplan-fcr: interrupted', file=sys.stderr)
        return EXIT_INCOMPLETE
    except RecursionError:
        print('kaplan-fcr: error: input nested too deeply', file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # a bug: keep it visible
        if _from_interrupt(exc):  # Ctrl-C inside a library that re-raised it as its own error
            print('kaplan-fcr: interrupted', file=sys.stderr)
            return EXIT_INCOMPLETE
        traceback.print_exc()
        print(f'kaplan-fcr: internal error (a bug, please report it): '
              f'{type(exc).__name__}: {_one_line(exc)}', file=sys.stderr)
        return EXIT_INCOMPLETE


def _from_interrupt(exc):
    """Whether a KeyboardInterrupt is in the chain of ``exc`` (numba, interrupted while it
    imports, raises ImportError 'numba._devicearray failed to import' from it)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class ClosedPipeTolerant(io.TextIOBase):
    """
    ``sys.stdout`` that a reader closing the pipe (``kaplan-fcr ... | head``) does not stop:
    the first ``BrokenPipeError`` points the descriptor at ``/dev/null`` (so that the
    interpreter's last flush cannot fail either) and everything after it is dropped.
    """

    def __init__(self, stream):
        super().__init__()
        self._stream = stream
        self._gone = False

    def _closed_by_reader(self):
        self._gone = True
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())
            os.close(null)
        except (OSError, ValueError, io.UnsupportedOperation):
            pass

    def write(self, text):
        if not self._gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._closed_by_reader()
        return len(text)

    def flush(self):
        if not self._gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._closed_by_reader()

    def writable(self):
        return True

    def isatty(self):
        return self._stream.isatty()

    def fileno(self):
        return self._stream.fileno()

    @property
    def encoding(self):
        return self._stream.encoding

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _one_line(exc):
    text = ' '.join(str(exc).split())
    return text if len(text) <= 500 else text[:497] + '...'
