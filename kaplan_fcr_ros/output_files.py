"""
Writing results: a failed write after the work is an :class:`~kaplan_fcr_ros.errors.OutputError`
(exit 4) naming the file, never an input error, and leaves no temporary file behind.

:func:`writing` turns an ``OSError`` inside its block into that error (removing the paths it
is given); :func:`write_atomic` writes a file under a temporary name and renames it, removing
the temporary file when the write fails. :func:`output_errno` says whether an ``OSError`` is
one that only a write raises (no space, file too large, quota, read-only file system): the
command line reports those as output errors too, naming the last file opened for writing when
the error names none (:func:`last_written`).
"""

import errno
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

#: errno values only a write gives.
OUTPUT_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS}

_LAST = {'path': None}


def _remove(paths):
    for path in paths:
        try:
            Path(path).unlink()
        except OSError:
            pass


def reason(exc):
    """The system's word for an OSError (``File too large``), also from a library that puts
    ``[errno 27]`` in a longer message (pyarrow)."""
    found = re.search(r'\[errno (\d+)\]', str(exc), re.IGNORECASE)
    if found:
        return os.strerror(int(found[1]))
    if exc.strerror:
        return exc.strerror
    return os.strerror(exc.errno) if exc.errno else str(exc)


@contextmanager
def writing(path, done='', then='', remove=()):
    """Run the block; an ``OSError`` in it removes ``remove`` and becomes an OutputError for
    ``path`` (or the exception's ``output_path``, set where several files are written; with
    ``path`` None, the file the error names or the last one opened for writing) with ``done``
    and ``then``."""
    try:
        yield
    except OSError as exc:
        _remove(remove)
        path = getattr(exc, 'output_path', None) or path or exc.filename or last_written()
        raise OutputError(path or 'a result file', reason(exc), done, then) from None


def write_atomic(path, data, done='', then=''):
    """Write ``data`` (str or bytes) to ``path`` through a temporary file in its folder."""
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    with writing(path, done, then, remove=[tmp]):
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)
        os.replace(tmp, path)
    return path


def output_errno(exc):
    """True when ``exc`` is an OSError that only writing gives."""
    return isinstance(exc, OSError) and exc.errno in OUTPUT_ERRNOS


def _hook(event, args):
    if event == 'open' and len(args) >= 3:
        path, mode, flags = args[0], args[1], args[2]
        if isinstance(path, (str, bytes, os.PathLike)) and (
                (isinstance(mode, str) and any(c in mode for c in 'wax+'))
                or (isinstance(flags, int) and flags & (os.O_WRONLY | os.O_RDWR))):
            _LAST['path'] = os.fsdecode(path)


def track_writes():
    """Remember the last file opened for writing (for :func:`last_written`); once a process."""
    if not _LAST.get('hooked'):
        _LAST['hooked'] = True
        sys.addaudithook(_hook)


def last_written():
    """The last file this process opened for writing (after :func:`track_writes`), or None."""
    return _LAST['path']


__all__ = ['OUTPUT_ERRNOS', 'last_written', 'output_errno', 'reason', 'track_writes',
           'write_atomic', 'writing']
