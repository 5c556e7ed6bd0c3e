"""
``kaplan-fcr sweep``: a spec's parameter sets evaluated in chunks, each chunk's rows written
as it finishes, then one table sorted by set.

The output folder holds ``spec.yaml`` (the resolved spec), ``chunks/NNNN.csv`` (the rows of
chunk N, written atomically when it finishes) with its seal ``chunks/NNNN.seal.json`` (the
spec's SHA-256, the sets, the columns and the file's SHA-256: ``resume`` keeps a chunk only
when file, seal and spec agree, and names and runs again any other), ``table.csv`` (and ``table.parquet`` when pyarrow is installed),
``results/NNNNNN.json`` per set with ``keep_results`` and ``bags/set_NNNNNN/`` with
``record``. The table is assembled from the chunk files in set order, one chunk in memory at a
time, so neither the run nor the table needs memory that grows with the number of sets beyond
the rows themselves (the main process keeps none: they go to disk as chunks finish). One
sweep runs in a folder at a time (:class:`FolderLock`, ``.sweep.lock``).
"""

import csv
import fcntl
import hashlib
import io
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import InputError
from ..input_files import CONFIG_BYTES, RESULTS_BYTES, read_bytes, read_text
from ..output_files import write_atomic, writing
from ..prequal.programme import build_requests
from ..progress import format_duration
from ..unit_config import field as unit_field
from .analysis import parse_cell, read_table  # noqa: F401 (read_table: importable here)
from .evaluate import evaluate_sets
from .execute import check_scheduler, connect, default_workers, run_tasks

CHUNKS = 'chunks'
TABLE = 'table.csv'
PARQUET = 'table.parquet'
LOCK = '.sweep.lock'


@dataclass
class SweepOutcome:
    """What a sweep did: counts, time, where the table is, and the chunks that failed."""

    out: Path
    sets: int
    chunks: int
    skipped: int = 0
    failed: list = field(default_factory=list)  # [(chunk, message)]
    elapsed_s: float = 0.0
    lane_steps: int = 0
    table: Path = None
    parquet: Path = None
    passed: int = 0
    not_evaluable: int = 0

    @property
    def complete(self):
        return not self.failed and self.table is not None


def evaluate_chunk(unit, sets, tests, edition, t_fme, keep_results, first_index, bags,
                   progress=None):
    """One chunk (what a worker runs): ``(rows, documents or None)``."""
    out = evaluate_sets(unit, sets, tests, edition, t_fme, keep_results,
                        first_index=first_index, bags=bags, progress=progress)
    return out if keep_results else (out, None)


def _cell(value):
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    return str(value)


def chunk_path(out, chunk):
    return Path(out) / CHUNKS / f'{chunk:04d}.csv'


def write_chunk(path, rows):
    """The rows of one chunk as CSV (columns in first-seen order), written atomically."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    lines = [columns] + [[_cell(row.get(c)) for c in columns] for row in rows]
    text = io.StringIO()
    csv.writer(text, lineterminator='\n').writerows(lines)
    write_atomic(path, text.getvalue().encode('utf-8'))


def _read_csv(path):
    text = read_text(path, f'chunk {path}', RESULTS_BYTES, 'a chunk CSV of this sweep')
    reader = csv.reader(io.StringIO(text, newline=''))
    header = next(reader, None)
    return header or [], list(reader)


def spec_digest(spec):
    """SHA-256 of the resolved spec (what ``spec.yaml`` holds): the sweep a chunk belongs to."""
    text = json.dumps(spec.resolved(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def seal_path(path):
    """The seal of the chunk file ``path`` (``chunks/NNNN.seal.json``)."""
    return path.with_name(path.name.removesuffix('.csv') + '.seal.json')


def seal_chunk(path, spec, start, stop):
    """
    Write the seal of a finished chunk file: the spec's digest, the sets it holds, its columns
    and the SHA-256 of its bytes. ``resume`` keeps a chunk only when its seal agrees with the
    spec and with the file (:func:`check_chunk`); the seal is written after the file, so a
    crash between the two leaves a chunk that is run again.
    """
    data = path.read_bytes()
    header = next(csv.reader(io.StringIO(data.decode(), newline='')), [])
    seal = {'schema': 'kaplan_fcr_ros/sweep-chunk/1', 'spec_sha256': spec_digest(spec),
            'sets': [start, stop], 'columns': header,
            'sha256': hashlib.sha256(data).hexdigest()}
    write_atomic(seal_path(path), json.dumps(seal, indent=1))


def check_chunk(path, spec, start, stop):
    """
    ``None`` when the chunk file ``path`` is a finished chunk of ``spec`` holding sets
    ``start`` to ``stop - 1``; else why not (``'not written'`` when there is no file).

    A finished chunk has a seal (:func:`seal_chunk`) naming this spec and these sets, its
    bytes hash to the seal's, its columns are the seal's, its ``set`` column counts
    ``start`` .. ``stop - 1`` and every parameter column holds the spec's values for the set.
    """
    if not path.exists():
        return 'not written'
    seal_file = seal_path(path)
    if not seal_file.exists():
        return 'it has no seal (written by an older version, or cut off before its seal)'
    try:
        seal = json.loads(read_text(seal_file, f'seal {seal_file}', CONFIG_BYTES))
        data = read_bytes(path, f'chunk {path}', RESULTS_BYTES, 'a chunk CSV of this sweep')
    except (InputError, ValueError) as exc:
        return f'not readable ({exc})'
    if not isinstance(seal, dict):
        return 'its seal is not a seal'
    if seal.get('spec_sha256') != spec_digest(spec):
        return "its seal is another spec's (another sweep wrote it)"
    if seal.get('sets') != [start, stop]:
        return f'its seal is for the sets {seal.get("sets")}, expected [{start}, {stop}]'
    if seal.get('sha256') != hashlib.sha256(data).hexdigest():
        return 'its content changed after it was written (the SHA-256 of its seal differs)'
    try:
        rows = list(csv.reader(io.StringIO(data.decode(), newline='')))
    except (UnicodeDecodeError, csv.Error) as exc:
        return f'not a CSV ({type(exc).__name__})'
    header, rows = (rows[0], rows[1:]) if rows else ([], [])
    if header != seal.get('columns'):
        return 'its columns are not those of its seal'
    missing = [k for k in ['set', *spec.keys] if k not in header]
    if missing:
        return f'it lacks the column(s) {", ".join(missing)} of this sweep'
    if any(len(r) != len(header) for r in rows):
        return 'a row has another number of fields than the header'
    at = {c: i for i, c in enumerate(header)}
    if [r[at['set']] for r in rows] != [str(i) for i in range(start, stop)]:
        return f'its sets are not {start} to {stop - 1}'
    for row, values in zip(rows, spec.sets(start, stop)):
        for key, value in values.items():
            if row[at[key]] != _cell(value):
                return (f'set {row[at["set"]]}: {key} is {row[at[key]][:40]!r}, the spec '
                        f'gives {_cell(value)}')
    return None


def write_table(out, spec):
    """
    ``table.csv`` from the chunk files in set order (columns: the union, in first-seen order),
    and ``table.parquet`` when pyarrow is installed. Returns ``(table, parquet or None,
    sets passing every test, sets not evaluable)``.
    """
    out = Path(out)
    table, parquet = out / TABLE, out / PARQUET
    tmps = [table.with_name(f'.{TABLE}.tmp'), out / f'.{PARQUET}.tmp']
    try:
        return _write_table(out, spec, tmps)
    except BaseException:  # a full disk, a file size limit, Ctrl-C: no temporary file left
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
        raise


def _write_table(out, spec, tmps):
    paths = [chunk_path(out, k) for k, _a, _b in spec.chunks()]
    columns, kinds = {}, {}
    text_keys = {k for k in spec.keys if unit_field(k).kind is str}
    for path in paths:  # first pass: columns and each column's type
        header, rows = _read_csv(path)
        for c in header:
            columns.setdefault(c, None)
        for row in rows:
            for c, text in zip(header, row):
                if text != '':
                    kinds.setdefault(c, set()).add(_kind(c, text, text_keys))
    order = list(columns)
    table = out / TABLE
    tmp, parquet_tmp = tmps
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pa = pq = None
    schema = writer = None
    if pa is not None:
        schema = pa.schema([(c, _arrow_type(pa, kinds.get(c, set()))) for c in order])
        with _naming(out / PARQUET):
            writer = pq.ParquetWriter(parquet_tmp, schema)
    try:
        passed, not_evaluable = _fill_table(tmp, order, paths, writer, schema, pa, out)
    except BaseException:
        if writer is not None:
            try:
                writer.close()
            except OSError:
                pass
        raise
    os.replace(tmp, table)
    if writer is not None:
        with _naming(out / PARQUET):
            writer.close()
        os.replace(parquet_tmp, out / PARQUET)
        return table, out / PARQUET, passed, not_evaluable
    return table, None, passed, not_evaluable


class _naming:
    """Mark an OSError in the block as a failure to write ``path`` (output_files.writing)."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, _tb):
        if isinstance(exc, OSError) and not hasattr(exc, 'output_path'):
            exc.output_path = self.path
        return False


def _fill_table(tmp, order, paths, writer, schema, pa, out):
    passed = not_evaluable = 0
    with open(tmp, 'w', newline='') as fh:
        w = csv.writer(fh, lineterminator='\n')
        w.writerow(order)
        for path in paths:
            header, rows = _read_csv(path)
            index = {c: i for i, c in enumerate(header)}
            cells = [[row[index[c]] if c in index else '' for c in order] for row in rows]
            w.writerows(cells)
            if 'passed' in order:
                passed += sum(parse_cell(r[order.index('passed')]) is True for r in cells)
            if 'evaluable' in order:
                not_evaluable += sum(parse_cell(r[order.index('evaluable')]) is False
                                     for r in cells)
            if writer is not None:
                arrays = [pa.array([_typed(r[i], schema.field(c).type, pa) for r in cells],
                                   type=schema.field(c).type) for i, c in enumerate(order)]
                with _naming(out / PARQUET):
                    writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
    return passed, not_evaluable


def _kind(column, text, text_keys):
    """The parquet type of a cell: its value's type by the table's cell rule (parse_cell)."""
    if column == 'set':
        return 'int'
    if column in text_keys:
        return 'str'
    value = parse_cell(text)
    if isinstance(value, bool):
        return 'bool'
    return 'str' if isinstance(value, str) else 'float'  # None: a NaN cell, a float


def _arrow_type(pa, kinds):
    if kinds == {'int'}:
        return pa.int64()
    if kinds == {'bool'}:
        return pa.bool_()
    if kinds and kinds <= {'float'}:
        return pa.float64()
    if not kinds:
        return pa.float64()  # a column without values
    return pa.string()


def _typed(text, kind, pa):
    if text == '':
        return None
    if kind == pa.int64():
        return int(text)
    if kind in (pa.bool_(), pa.float64()):
        return parse_cell(text)
    return text


class SweepProgress:
    """
    Progress on stderr: what will run up front, then sets done, elapsed and an ETA at most
    every ``every_s`` seconds (from the lane-steps done, also within running chunks when they
    run locally).
    """

    def __init__(self, name, enabled=True, stream=None, every_s=10.0):
        self.name, self.enabled, self.every_s = name, enabled, every_s
        self.stream = stream or sys.stderr
        self.started = time.monotonic()
        self.last = self.started
        self.weights, self.partial, self.finished = {}, {}, set()
        self.sets = {}

    def say(self, text):
        if self.enabled:
            print(f'sweep {self.name}: {text}', file=self.stream, flush=True)

    def start(self, chunks, lane_steps_per_set, where, skipped):
        """``chunks``: ``[(key, first set, stop)]`` to run."""
        for key, start, stop in chunks:
            self.weights[key] = (stop - start) * lane_steps_per_set
            self.sets[key] = stop - start
        total = sum(self.weights.values())
        sets = sum(self.sets.values())
        if not chunks:
            self.say(f'all {skipped} chunks finished before; writing the table')
            return
        self.say(f'{sets} sets to run in {len(chunks)} chunks ({total / 1e6:.1f} M lane-steps) '
                 f'on {where}' + (f'; {skipped} finished chunks kept' if skipped else ''))

    def update(self, key, done, _total):
        self.partial[key] = done
        if done < self.weights.get(key, 0):  # a chunk's end is reported by chunk_done
            self._report()

    def chunk_done(self, key):
        self.finished.add(key)
        self.partial[key] = self.weights.get(key, 0)
        self._report(final=len(self.finished) == len(self.weights))

    def _report(self, final=False):
        now = time.monotonic()
        if not final and now - self.last < self.every_s:
            return
        self.last = now
        total = sum(self.weights.values()) or 1
        done = sum(self.partial.values())
        elapsed = now - self.started
        sets = sum(self.sets[k] for k in self.finished)
        eta = elapsed / done * (total - done) if done else math.nan
        self.say(f'{sets} of {sum(self.sets.values())} sets done ({len(self.finished)} of '
                 f'{len(self.weights)} chunks, {100 * done / total:.0f} % of the lane-steps), '
                 f'{format_duration(elapsed)} elapsed'
                 + ('' if final else f', ETA {format_duration(eta)}'))


def _check_out_path(out):
    for candidate in [out, *out.parents]:
        if candidate.exists():
            if not candidate.is_dir():
                raise InputError(f'--out {out}: {"is" if candidate == out else "lies under"} '
                                 f'a file; expected a directory')
            break


class FolderLock:
    """
    One sweep per output folder at a time: an exclusive ``flock`` on ``DIR/.sweep.lock``, held
    from before the folder is checked until the sweep ends (released by the system however
    the process ends). A second sweep into the folder, with or without ``--resume``, is an
    input error naming the process that holds it. A folder this lock created and nothing else
    was written to is removed again on release.
    """

    def __init__(self, out):
        self.out = Path(out)
        self.created = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        self.path = self.out / LOCK
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, 'O_CLOEXEC', 0),
                          0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(self.fd, 32, 0).decode(errors='replace').strip()
            except OSError:
                holder = ''
            os.close(self.fd)
            raise InputError(f'--out {self.out}: another sweep is running in this folder'
                             + (f' (process {holder})' if holder.isdigit() else '')
                             + '; wait for it to end, or choose another --out') from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f'{os.getpid()}\n'.encode(), 0)

    def release(self):
        if self.fd is None:
            return
        if self.created and [p.name for p in self.out.iterdir()] == [LOCK]:
            self.path.unlink(missing_ok=True)
            try:
                self.out.rmdir()
            except OSError:
                pass
        os.close(self.fd)
        self.fd = None


def _check_resume(out, spec, resume):
    """Refuse an output folder in use (without ``resume``) or holding another spec."""
    _check_out_path(out)
    stored = out / 'spec.yaml'
    if not out.is_dir() or not any(p.name != LOCK for p in out.iterdir()):
        return
    if not resume:
        raise InputError(f'--out {out}: already holds files; add --resume to finish the '
                         'sweep it holds, or choose a new folder')
    if not stored.is_file():
        raise InputError(f'--out {out}: --resume, but it holds no spec.yaml of a sweep')
    try:
        before = yaml.safe_load(stored.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f'{stored}: not readable ({exc})') from None
    resolved = spec.resolved()
    if before != resolved:
        keys = [k for k in sorted(set(before or {}) | set(resolved), key=str)
                if (before or {}).get(k) != resolved.get(k)]
        raise InputError(f'--resume: {stored} is another sweep (it differs in '
                         f'{", ".join(map(str, keys))}); choose a new --out for this one')


def _prepare_out(out, spec):
    (out / CHUNKS).mkdir(parents=True, exist_ok=True)
    stored = out / 'spec.yaml'
    if not stored.is_file():
        write_atomic(stored, yaml.safe_dump(spec.resolved(), sort_keys=False))


def run_sweep(spec, out, workers=None, scheduler=None, resume=False, keep_results=False,
              record=False, progress=True, stream=None):
    """
    Run a :class:`~kaplan_fcr_ros.study.spec.SweepSpec` into ``out``; returns a
    :class:`SweepOutcome` (``complete`` False when a chunk failed: its error is in ``failed``
    and ``resume`` runs it again).
    """
    started = time.monotonic()
    scheduler = check_scheduler(scheduler)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise InputError(f'--workers {workers}: expected at least 1')
    out = Path(out)
    _check_out_path(out)
    lock = FolderLock(out)  # one sweep per folder, whatever the flags
    client = None
    try:
        _check_resume(out, spec, resume)
        client = connect(scheduler) if scheduler else None  # before anything is written
        return _run(spec, out, workers, client, scheduler, keep_results, record, progress,
                    stream, started)
    finally:
        if client is not None:
            client.close()
        lock.release()


def _run(spec, out, workers, client, scheduler, keep_results, record, progress, stream,
         started):
    _prepare_out(out, spec)
    chunks = spec.chunks()
    report = SweepProgress(spec.name, enabled=progress, stream=stream)
    todo = []
    for k, a, b in chunks:
        why = check_chunk(chunk_path(out, k), spec, a, b)
        if why is not None:
            todo.append((k, a, b))
            if why != 'not written':  # always said, with or without progress
                print(f'sweep {spec.name}: chunk {chunk_path(out, k)} rejected: {why}; it is '
                      'run again', file=stream or sys.stderr, flush=True)
    skipped = len(chunks) - len(todo)
    lane_steps = sum(len(r.signal.f) for _e, r in build_requests(spec.tests, spec.unit,
                                                                  spec.edition))
    where = (f'the Dask scheduler {scheduler}' if scheduler else
             f'{min(workers, len(todo)) or 1} local worker process(es)'
             if workers > 1 and len(todo) > 1 else 'this process')
    report.start(todo, lane_steps, where, skipped)
    bags = str((out / 'bags').resolve()) if record else None  # workers may run elsewhere
    if keep_results:
        (out / 'results').mkdir(exist_ok=True)
    tasks = [(k, (spec.unit, spec.sets(a, b), spec.tests, spec.edition, spec.t_fme,
                  keep_results, a, bags)) for k, a, b in todo]
    outcome = SweepOutcome(out, len(spec), len(chunks), skipped,
                           lane_steps=lane_steps * sum(b - a for _k, a, b in todo))
    width = max(6, len(str(len(spec) - 1)))
    results = run_tasks(evaluate_chunk, tasks, workers, client, report.update,
                        on_note=lambda text: print(f'sweep {spec.name}: {text}',
                                                   file=stream or sys.stderr, flush=True))
    then = 'free space (or raise the file size limit) and run the same command with --resume'
    bounds = {k: (a, b) for k, a, b in chunks}
    sets_done = sum(b - a for k, a, b in chunks if (k, a, b) not in todo)

    def done():
        return (f'{sets_done} of {len(spec)} sets done, their chunks kept in {out / CHUNKS}'
                if sets_done else f'0 of {len(spec)} sets written')
    try:
        for key, result, error in results:
            if error is not None:
                outcome.failed.append((key, f'{type(error).__name__}: {error}'))
                report.say(f'chunk {key} failed: {type(error).__name__}: {error}')
                continue
            rows, documents = result
            for doc in documents or ():
                target = out / 'results' / f'{doc["set"]:0{width}d}.json'
                write_atomic(target, json.dumps(doc, indent=1), done(), then)
            a, b = bounds[key]
            with writing(chunk_path(out, key), done(), then,
                         remove=[seal_path(chunk_path(out, key))]):
                seal_path(chunk_path(out, key)).unlink(missing_ok=True)  # an old chunk's
                write_chunk(chunk_path(out, key), rows)
                seal_chunk(chunk_path(out, key), spec, a, b)
            sets_done += len(rows)
            report.chunk_done(key)
    finally:
        results.close()
    if not outcome.failed:
        with writing(out / TABLE, done() + ' (the table is made from them)', then):
            outcome.table, outcome.parquet, outcome.passed, outcome.not_evaluable = \
                write_table(out, spec)
    outcome.elapsed_s = time.monotonic() - started
    return outcome
