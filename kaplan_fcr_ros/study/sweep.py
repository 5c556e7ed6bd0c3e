"""
``kaplan-fcr sweep``: a spec's parameter sets evaluated in chunks, each chunk's rows written
as it finishes, then one table sorted by set.

The output folder holds ``spec.yaml`` (the resolved spec), ``chunks/NNNN.csv`` (the rows of
chunk N, written atomically when it finishes: a chunk file that exists is complete, and
``resume`` skips it), ``table.csv`` (and ``table.parquet`` when pyarrow is installed),
``results/NNNNNN.json`` per set with ``keep_results`` and ``bags/set_NNNNNN/`` with
``record``. The table is assembled from the chunk files in set order, one chunk in memory at a
time, so neither the run nor the table needs memory that grows with the number of sets beyond
the rows themselves (the main process keeps none: they go to disk as chunks finish).
"""

import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import InputError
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


def _write_atomic(path, text):
    write_atomic(path, text)  # the temporary file is removed when the write fails


def chunk_path(out, chunk):
    return Path(out) / CHUNKS / f'{chunk:04d}.csv'


def write_chunk(path, rows):
    """The rows of one chunk as CSV (columns in first-seen order), written atomically."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    lines = [columns] + [[_cell(row.get(c)) for c in columns] for row in rows]
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        with open(tmp, 'w', newline='') as fh:
            csv.writer(fh, lineterminator='\n').writerows(lines)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_csv(path):
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        return header or [], list(reader)


def _chunk_finished(path, start, stop):
    """A chunk file is finished when it holds exactly sets ``start`` to ``stop - 1``."""
    if not path.is_file():
        return False
    try:
        header, rows = _read_csv(path)
        k = header.index('set')
        return [int(r[k]) for r in rows] == list(range(start, stop))
    except (OSError, ValueError, IndexError, csv.Error):
        return False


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


def _check_resume(out, spec, resume):
    """Refuse an output folder in use (without ``resume``) or holding another spec."""
    for candidate in [out, *out.parents]:
        if candidate.exists():
            if not candidate.is_dir():
                raise InputError(f'--out {out}: {"is" if candidate == out else "lies under"} '
                                 f'a file; expected a directory')
            break
    stored = out / 'spec.yaml'
    if not out.is_dir() or not any(out.iterdir()):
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
        _write_atomic(stored, yaml.safe_dump(spec.resolved(), sort_keys=False))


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
    _check_resume(out, spec, resume)
    client = connect(scheduler) if scheduler else None  # before anything is written
    try:
        return _run(spec, out, workers, client, scheduler, keep_results, record, progress,
                    stream, started)
    finally:
        if client is not None:
            client.close()


def _run(spec, out, workers, client, scheduler, keep_results, record, progress, stream,
         started):
    _prepare_out(out, spec)
    chunks = spec.chunks()
    todo = [(k, a, b) for k, a, b in chunks if not _chunk_finished(chunk_path(out, k), a, b)]
    skipped = len(chunks) - len(todo)
    lane_steps = sum(len(r.signal.f) for _e, r in build_requests(spec.tests, spec.unit,
                                                                  spec.edition))
    report = SweepProgress(spec.name, enabled=progress, stream=stream)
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
    results = run_tasks(evaluate_chunk, tasks, workers, client, report.update)
    then = 'free space (or raise the file size limit) and run the same command with --resume'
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
            with writing(chunk_path(out, key), done(), then):
                write_chunk(chunk_path(out, key), rows)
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
