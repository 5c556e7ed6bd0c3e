"""
Reading the files a user names: only regular files, and never more than a stated size.

Every reader of a user's file (unit, run spec, sweep spec, programme, manifest, edition,
characteristic, TSO CSV, bag ``.mcap`` and ``metadata.yaml``) goes through here, so that
``/dev/zero``, a FIFO, a socket or a directory given as a file is refused with one line
instead of being read without end (a character device never ends, a FIFO without a writer
blocks the open), and a regular file larger than its kind's limit is refused before it is
read. The limits bound what a command holds in memory: a reader keeps at most its file's bytes
plus what it decodes from them (docs/field_data.md, "Limits").

Files are opened with ``O_NONBLOCK`` (an open of a FIFO that appears between the check and the
open returns at once) and checked again on the open descriptor.
"""

import fcntl
import os
import stat
from pathlib import Path

from .errors import InputError

#: Largest configuration file (YAML or JSON: unit, spec, programme, manifest, edition).
CONFIG_BYTES = 1_000_000
#: Largest results JSON read back (``--measured``; a full programme's is a few MB).
RESULTS_BYTES = 200_000_000
#: Largest TSO CSV log (about 28 h at 10 Hz with every column).
CSV_BYTES = 100_000_000
#: Largest characteristic file (NPZ or CSV; the shipped one is a few kB).
CHARACTERISTIC_BYTES = 20_000_000
#: Largest ``.mcap`` file of a bag (an hour at 100 Hz of the five nodes' topics is ~100 MB).
MCAP_BYTES = 500_000_000

_KINDS = ((stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'),
          (stat.S_ISFIFO, 'a FIFO (named pipe)'), (stat.S_ISSOCK, 'a socket'),
          (stat.S_ISDIR, 'a directory'))


def _kind(mode):
    for test, name in _KINDS:
        if test(mode):
            return name
    return 'not a regular file'


def _check(source, st, max_bytes, expected):
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f'{source}: is {_kind(st.st_mode)}, not a regular file; expected '
                         f'{expected}')
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f'{source}: {st.st_size} bytes, expected {expected} of at most '
                         f'{max_bytes} bytes')
    return st.st_size


def check_file(path, source, max_bytes=None, expected='a file'):
    """
    The size of ``path`` when it is a regular file (symbolic links followed) of at most
    ``max_bytes``; else :class:`InputError` ``"{source}: ..."`` saying what it is.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f'{source}: no such file') from None
    except OSError as exc:
        raise InputError(f'{source}: cannot be read ({exc.strerror})') from None
    return _check(source, st, max_bytes, expected)


def open_file(path, source, max_bytes=None, expected='a file'):
    """A binary file object of the regular file ``path`` (checked as :func:`check_file`)."""
    check_file(path, source, max_bytes, expected)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except OSError as exc:
        raise InputError(f'{source}: cannot be read ({exc.strerror})') from None
    try:
        _check(source, os.fstat(fd), max_bytes, expected)
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return os.fdopen(fd, 'rb')
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path, source, max_bytes, expected='a file'):
    """The bytes of the regular file ``path``, at most ``max_bytes`` (else InputError)."""
    with open_file(path, source, max_bytes, expected) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise InputError(f'{source}: cannot be read ({exc.strerror})') from None
    if len(data) > max_bytes:  # grew since the check
        raise InputError(f'{source}: more than {max_bytes} bytes, expected {expected} of at '
                         f'most {max_bytes} bytes')
    return data


def read_text(path, source, max_bytes=CONFIG_BYTES, expected='a text file'):
    """The UTF-8 text (a byte-order mark dropped) of ``path``; InputError when not UTF-8,
    naming the line but not quoting it (the file may be anyone's)."""
    raw = read_bytes(path, source, max_bytes, expected)
    try:
        return raw.decode('utf-8-sig')
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b'\n') + 1
        raise InputError(f'{source}, line {line}: not UTF-8 text (byte '
                         f'0x{raw[exc.start]:02x}); expected {expected}') from None


def shown_name(text):
    """`` 'text'`` when ``text`` looks like a column or key name (a letter, then letters,
    digits or ``_.-``, at most 30), else ``''``: error messages quote a name a user wrote, never
    a line of a file that is not ours (``/etc/passwd`` given as a manifest or a log)."""
    import re
    return f' {text!r}' if re.fullmatch(r'[A-Za-z][A-Za-z0-9_.\-]{0,29}', text or '') else ''


__all__ = ['CHARACTERISTIC_BYTES', 'CONFIG_BYTES', 'CSV_BYTES', 'MCAP_BYTES', 'RESULTS_BYTES', 'check_file',
           'open_file', 'read_bytes', 'read_text', 'shown_name']
