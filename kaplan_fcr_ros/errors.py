"""
Errors and exit codes shared by every command.

Every command of ``kaplan-fcr`` ends with one of these exit codes (documented in the README):

- ``EXIT_OK`` (0): the work completed and was scored, whatever the verdict;
- ``EXIT_FAILED`` (1): with ``--strict``, a requirement failed (or a product did not prequalify);
- ``EXIT_INPUT`` (2): a usage or input error (bad option, bad file); nothing was run;
- ``EXIT_INCOMPLETE`` (3): a run is incomplete (interrupted, crashed, watchdog) or its data are
  not evaluable; never 0.

Modules raise :class:`InputError` (a ``ValueError``) with a message that names the file, line or
key, the value found and what was expected; the CLI prints it on one line and exits 2.
"""

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INPUT = 2
EXIT_INCOMPLETE = 3


class InputError(ValueError):
    """Bad input from a user: a file, an option or a key; the message says where and why."""
