"""
Errors and exit codes shared by every command.

Every command of ``kaplan-fcr`` ends with one of these exit codes (documented in the README):

- ``EXIT_OK`` (0): the work completed and was scored, whatever the verdict;
- ``EXIT_FAILED`` (1): with ``--strict``, a requirement failed (or a product did not prequalify);
- ``EXIT_INPUT`` (2): a usage or input error (bad option, bad file); nothing was run;
- ``EXIT_INCOMPLETE`` (3): a run is incomplete (interrupted, crashed, watchdog) or its data are
  not evaluable; never 0;
- ``EXIT_OUTPUT`` (4): the work ran but writing its results failed (a full disk, a file size
  limit, a read-only or vanished folder): the message names the file, what was completed and
  how to go on; the command's temporary files are removed.

Modules raise :class:`InputError` (a ``ValueError``) with a message that names the file, line or
key, the value found and what was expected; the CLI prints it on one line and exits 2.
"""

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INPUT = 2
EXIT_INCOMPLETE = 3
EXIT_OUTPUT = 4


class InputError(ValueError):
    """Bad input from a user: a file, an option or a key; the message says where and why."""


class OutputError(Exception):
    """
    Writing a result failed after the work (``EXIT_OUTPUT``): ``path`` the file, ``reason``
    the system's word for it (``No space left on device``), ``done`` what was completed and is
    kept, ``then`` how to go on (free space and ``--resume``...).
    """

    def __init__(self, path, reason, done='', then=''):
        self.path, self.reason, self.done, self.then = path, reason, done, then
        parts = [f'cannot write {path}: {reason}'] + [p for p in (done, then) if p]
        super().__init__('; '.join(parts))
