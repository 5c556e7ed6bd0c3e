"""
Where a result comes from, for a report a TSO can be shown: the software (version and git
commit of this package's checkout), when it ran, the SHA-256 of every file it read (unit,
characteristic, programme or manifest, each input log), whether each run is a simulation or
a field measurement, and the evaluation assumptions (edition, FME, Requirement 9's range).

Pure Python (no rclpy). Hashes:

* a file: SHA-256 of its bytes;
* a bag directory: one SHA-256 over its ``metadata.yaml`` and ``*.mcap`` files in sorted
  order of name; for each file the digest takes its name (UTF-8), a NUL byte, its size in
  bytes as decimal digits, a NUL byte, then its bytes (the size keeps the boundary between
  two files unambiguous). Other files in the folder are not part of the bag and not hashed.

``sha256sum FILE`` gives the same digest as a file's here.
"""

import functools
import hashlib
import os
import subprocess
from datetime import datetime, timezone
from pathlib import Path

from . import __version__

PACKAGE_DIR = Path(__file__).resolve().parent
#: Seconds one git command may take before the commit is reported as unknown.
GIT_TIMEOUT_S = 5.0
_CHUNK = 1 << 20
#: ``run/metadata`` mode of recorded data (a TSO CSV log, or one imported into a bag by
#: ``kaplan-fcr import-csv``); every other mode is one of our simulations (in-process,
#: stepped, realtime).
FIELD_MODE = 'field data'


def _git(*args):
    """Output of ``git -C <package dir> ARGS`` (stripped), or None when it fails."""
    try:
        done = subprocess.run(['git', '-C', str(PACKAGE_DIR), *args], capture_output=True,
                              text=True, timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _read_git_head(root=PACKAGE_DIR.parent):
    """
    HEAD's commit read from ``.git`` itself (no git program), or None: only a ``.git`` in
    the folder holding the package (the checkout's root), never one further up.
    """
    for folder in (root,):
        dot = folder / '.git'
        if not dot.exists():
            continue
        try:
            if dot.is_file():  # a worktree or submodule: 'gitdir: PATH'
                text = dot.read_text().strip()
                if not text.startswith('gitdir:'):
                    return None
                gitdir = (folder / text.split(':', 1)[1].strip()).resolve()
            else:
                gitdir = dot
            head = (gitdir / 'HEAD').read_text().strip()
            if not head.startswith('ref:'):
                return head if _is_commit(head) else None
            ref = head.split(':', 1)[1].strip()
            common = gitdir
            if (gitdir / 'commondir').exists():
                common = (gitdir / (gitdir / 'commondir').read_text().strip()).resolve()
            for base in (gitdir, common):
                if (base / ref).exists():
                    value = (base / ref).read_text().strip()
                    return value if _is_commit(value) else None
            packed = common / 'packed-refs'
            if packed.exists():
                for line in packed.read_text().splitlines():
                    parts = line.split()
                    if len(parts) == 2 and parts[1] == ref and _is_commit(parts[0]):
                        return parts[0]
        except OSError:
            return None
        return None
    return None


def _is_commit(text):
    return len(text) == 40 and all(c in '0123456789abcdef' for c in text)


@functools.lru_cache(maxsize=1)
def software():
    """
    Name, version and git state of this package.

    Returns
    -------
    dict
        ``{'name': 'kaplan_fcr_ros', 'version', 'commit', 'dirty'}``: ``commit`` is the HEAD
        of the git checkout this package's files are tracked in (None when it is not one,
        e.g. an installed copy, or git does not answer within ``GIT_TIMEOUT_S``), ``dirty``
        whether tracked files differ from it (None when unknown).
    """
    commit, dirty = None, None
    # The package's own files must be tracked there: an installed copy inside some other
    # checkout (a venv in a repository) is not that checkout's commit.
    if _git('ls-files', '--error-unmatch', '__init__.py') is not None:
        commit = _git('rev-parse', 'HEAD')
        if commit is not None:
            status = _git('status', '--porcelain', '--untracked-files=no')
            dirty = None if status is None else bool(status)
    elif _git('--version') is None:  # no git program: read .git by hand
        commit = _read_git_head()
    return {'name': 'kaplan_fcr_ros', 'version': __version__,
            'commit': commit if commit and _is_commit(commit) else None, 'dirty': dirty}


def _file_digest(path, digest):
    with open(path, 'rb') as handle:
        while True:
            block = handle.read(_CHUNK)
            if not block:
                break
            digest.update(block)


def bag_files(path):
    """The files of a bag directory that :func:`sha256_input` hashes, in their order."""
    path = Path(path)
    files = sorted([p for p in path.glob('*.mcap') if p.is_file()] +
                   ([path / 'metadata.yaml'] if (path / 'metadata.yaml').is_file() else []),
                   key=lambda p: p.name)
    return files


def _stamp(path):
    """What makes a cached hash stale: every hashed file's size and modification time."""
    files = bag_files(path) if path.is_dir() else [path]
    return tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files)


@functools.lru_cache(maxsize=512)
def _sha256_cached(path, stamp):
    digest = hashlib.sha256()
    if path.is_dir():
        files = bag_files(path)
        if not files:
            raise ValueError(f'{path}: a folder without metadata.yaml or .mcap files is not a '
                             'bag; expected a file or a bag directory')
        for f in files:
            digest.update(f.name.encode('utf-8') + b'\0' +
                          str(f.stat().st_size).encode('ascii') + b'\0')
            _file_digest(f, digest)
    else:
        _file_digest(path, digest)
    return digest.hexdigest()


def sha256_input(path):
    """
    SHA-256 (hex) of an input: a file's bytes, or a bag directory's files (module docstring).

    Parameters
    ----------
    path : str or Path
        A file (CSV, unit YAML, ``.mcap``...) or a bag directory.

    Returns
    -------
    str
        64 hex digits. Cached per process while the files keep their size and mtime.
    """
    path = Path(path).resolve()
    if not path.exists():
        raise ValueError(f'{path}: no such file or bag directory to hash')
    return _sha256_cached(path, _stamp(path))


def _sha_or_none(path):
    if path is None:
        return None
    path = Path(path)
    return sha256_input(path) if path.is_file() or path.is_dir() else None


def _input_kind(path):
    path = Path(path)
    return 'bag' if path.is_dir() or path.suffix.lower() == '.mcap' else 'csv'


def _absolute(path):
    """A path as the report names it: absolute, so that it means the same from anywhere."""
    return str(Path(path).absolute())


def _file_record(path):
    return {'path': _absolute(path), 'sha256': _sha_or_none(path)}


def requirement_9_range(decades):
    """Text of the range Requirement 9 is judged on (``performance_extension_decades``)."""
    decades = float(decades or 0.0)
    if decades == 0:
        return 'between the tested periods'
    return (f'between the tested periods; advice: {decades:g} '
            f'decade{"" if decades == 1 else "s"} beyond')


def _setting(settings, key, default=None):
    if isinstance(settings, dict):
        return settings.get(key, default)
    return getattr(settings, key, default)


def provenance(kind, *, unit=None, inputs=(), programme=None, manifest=None, edition,
               settings, created=None):
    """
    The provenance record of one results document.

    Parameters
    ----------
    kind : str
        What was run: ``'programme'``, ``'campaign'``...
    unit : UnitConfig, optional
        The unit; its ``source`` (a path, or ``'defaults'``) and characteristic are hashed.
    inputs : iterable of path
        The recorded logs read (bags or TSO CSV files), in order; named by absolute path.
    programme, manifest : path, optional
        The programme or campaign manifest file (absolute path in the record).
    edition : str
        Requirements edition.
    settings : EvaluationSettings or dict
        Evaluation settings (``t_fme_s``, ``fme_in_loop``, ``performance_extension_decades``).
    created : datetime or str, optional
        Time of the run (default: now); a naive datetime is taken as UTC.

    Returns
    -------
    dict
        ``software``, ``created`` (UTC, ISO 8601), ``kind``, ``unit``, ``programme`` and/or
        ``manifest`` when given, ``inputs`` and ``assumptions``.
    """
    if created is None:
        created = datetime.now(timezone.utc)
    if isinstance(created, datetime):
        if created.tzinfo is None:
            created = created.replace(tzinfo=timezone.utc)
        created = created.astimezone(timezone.utc).isoformat(timespec='seconds')
    record = {'software': dict(software()), 'created': str(created), 'kind': str(kind)}
    if unit is not None:
        source = str(unit.source)
        characteristic = unit.characteristic_path
        record['unit'] = {
            'source': source if os.path.isfile(source) else None,
            'sha256': _sha_or_none(source) if os.path.isfile(source) else None,
            'characteristic': str(characteristic),
            'characteristic_sha256': _sha_or_none(characteristic)}
    else:
        record['unit'] = None
    if programme is not None:
        record['programme'] = _file_record(programme)
    if manifest is not None:
        record['manifest'] = _file_record(manifest)
    record['inputs'] = [{'path': _absolute(p), 'kind': _input_kind(p),
                         'sha256': _sha_or_none(p)} for p in inputs]
    fme_in_loop = bool(_setting(settings, 'fme_in_loop', False))
    decades = _setting(settings, 'performance_extension_decades', 0.0)
    record['assumptions'] = {
        'edition': str(edition),
        't_fme_s': 0.0 if fme_in_loop else float(_setting(settings, 't_fme_s', 0.0)),
        'fme_in_loop': fme_in_loop,
        'performance_extension_decades': float(decades or 0.0),
        'requirement_9_range': requirement_9_range(decades)}
    return record


#: The origin of a graph run whose governor was not the built-in one (a node or a PLC).
GOVERNOR_UNDER_TEST = 'governor under test, simulated plant'


def origin_of(metadata):
    """
    ``'field measurement'``, ``'simulation'`` or, for a graph run against a governor other
    than the built-in one (``governor.kind`` external: a node or a PLC through the bridge),
    ``GOVERNOR_UNDER_TEST`` for one run's ``run/metadata``.

    Recorded data carry mode ``'field data'`` (a TSO CSV log read by ``score``, or imported
    into a bag by ``kaplan-fcr import-csv``); the bench's own runs carry ``'in-process'``,
    ``'stepped'`` or ``'realtime'`` (a bag from before the mode was recorded is in-process).
    """
    metadata = metadata or {}
    if metadata.get('mode') == FIELD_MODE:
        return 'field measurement'
    if (metadata.get('governor') or {}).get('kind') == 'external':
        return GOVERNOR_UNDER_TEST
    return 'simulation'


def origins_text(origins):
    """One origin for several runs (a sine set): the common one, else both, sorted."""
    found = sorted(set(origins))
    return ' and '.join(found) if found else None
