"""
Run a prequalification programme (``config/programmes/*.yaml``): every test as one lane of
one in-process batch, one bag per run, every requirement scored, and a summary per product
and direction with reduction factors and prequalified capacity.
"""

import itertools
import json
import math
import re
import sys
import time
from pathlib import Path

from .. import safe_yaml
from ..bag.writer import write_run
from ..core.document import build_document, governor_entry, score_recordings
from ..core.recording import Recording
from ..core.summary import HARD, summarise  # noqa: F401 (their old home)
from ..evaluation.settings import EvaluationSettings
from ..errors import InputError
from ..kinds import kind_of, names_a_set
from ..output_files import write_atomic
from ..procs import forked_map, interrupt_deferred
from ..provenance import origin_of, origins_text, provenance
from ..progress import format_duration as _duration
from ..signals.catalog import MAX_PERIOD_S, MIN_PERIOD_S, parse_test
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..sim.runner import make_request, simulate_all
from ..unit_config import PACKAGE_ROOT, UnitConfig

DEFAULT_PROGRAMME = PACKAGE_ROOT / 'config' / 'programmes' / 'study.yaml'
ENTRY_KEYS = {'id', 'test', 'load', 'droop_level', 'initial_gv', 'droop', 'fcr_n_droop',
              'endurance', 'periods', 'note'}
ID_PATTERN = re.compile(r'[A-Za-z0-9][A-Za-z0-9._-]{0,63}')


def _number(where, key, value, low, high, unit=''):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f'{where}: {key} is {_short(value)}, expected a number')
    number = float(value)
    if not (math.isfinite(number) and low <= number <= high):
        raise InputError(f'{where}: {key} is {number:g}{unit}, expected {low:g} to '
                         f'{high:g}{unit}')
    return number


def _short(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _check_entry(where, entry):
    """Types and ranges of one programme entry; raises InputError naming the key."""
    if not isinstance(entry, dict):
        raise InputError(f'{where}: expected a mapping of test keys, got {_short(entry)}')
    unknown = {str(k) for k in entry} - ENTRY_KEYS
    if unknown:
        raise InputError(f'{where}: unknown key(s) {", ".join(sorted(unknown))} '
                         f'(expected {", ".join(sorted(ENTRY_KEYS))})')
    for key in ('test', 'initial_gv', 'droop'):
        if key not in entry:
            raise InputError(f'{where}: missing {key}')
    if not isinstance(entry['test'], str):
        raise InputError(f'{where}: test is {_short(entry["test"])}, expected a test name '
                         'such as fcr-n-step or fcr-n-sine')
    _number(where, 'initial_gv', entry['initial_gv'], 0.0, 1.0, ' pu')
    _number(where, 'droop', entry['droop'], 1e-4, 1.0, ' pu')
    if entry.get('fcr_n_droop') is not None:
        _number(where, 'fcr_n_droop', entry['fcr_n_droop'], 0.0, 1.0, ' pu')
    if 'endurance' in entry and not isinstance(entry['endurance'], bool):
        raise InputError(f'{where}: endurance is {_short(entry["endurance"])}, expected true '
                         'or false')
    for key in ('load', 'droop_level', 'note'):
        if key in entry and not isinstance(entry[key], (str, int, float)):
            raise InputError(f'{where}: {key} is {_short(entry[key])}, expected a word')
    if 'id' in entry:
        ident = entry['id']
        if isinstance(ident, bool) or not isinstance(ident, (str, int)) or \
                not ID_PATTERN.fullmatch(str(ident)):
            raise InputError(f'{where}: id is {_short(ident)}, expected letters, digits, '
                             "'.', '_' or '-' (it names the bag), at most 64")
    name = entry['test']
    if names_a_set(name):
        periods = entry.get('periods')
        if not isinstance(periods, list) or not periods:
            raise InputError(f'{where}: {name} needs a list of periods (s), got '
                             f'{_short(periods)}')
        for period in periods:
            _number(where, 'a period', period, MIN_PERIOD_S, MAX_PERIOD_S, ' s')
            try:
                parse_test(f'{name}:{period}')
            except ValueError as exc:
                raise InputError(f'{where}: {exc}') from None
        if len(set(map(float, periods))) != len(periods):
            raise InputError(f'{where}: periods {periods} list a period twice')
    else:
        if 'periods' in entry:
            raise InputError(f'{where}: periods given for {name}, which is not a sine test')
        try:
            spec = parse_test(name)
        except ValueError as exc:
            raise InputError(f'{where}: {exc}') from None
        if not kind_of(spec).prequalification:
            raise InputError(f'{where}: {name}: replay is not a prequalification test')


def load_programme(path=None):
    """Load and check a programme file; returns ``(name, entries)``."""
    path = Path(path or DEFAULT_PROGRAMME)
    data = safe_yaml.load(path, 'programme')
    if not isinstance(data, dict) or not isinstance(data.get('tests'), list) \
            or not data['tests']:
        raise InputError(f'programme {path}: expected a mapping with a non-empty list under '
                         '"tests"')
    if 'name' in data and not isinstance(data['name'], (str, int)):
        raise InputError(f'programme {path}: name is {_short(data["name"])}, expected a word')
    return str(data.get('name', path.stem)), check_entries(data['tests'], f'programme {path}')


def check_entries(entries, where):
    """
    Check every programme entry of the list ``entries`` (errors name ``where`` and the test's
    number) and that ids are unique; returns copies with ``id`` set (``1``, ``2``... where
    none is given).
    """
    out, seen = [], {}
    for i, entry in enumerate(entries):
        here = f'{where}, test {i + 1}'
        _check_entry(here, entry)
        ident = str(entry.get('id', i + 1))
        if ident in seen:
            raise InputError(f'{here}: id {ident} is already used by test {seen[ident]}')
        seen[ident] = i + 1
        out.append(dict(entry, id=ident))
    return out


def build_requests(entries, unit, edition, stop_s=None, settle_s=None):
    """``[(entry, request)]``, one per run (a sine entry gives one per period); ``stop_s``:
    every signal cut after that many seconds (a dry run on the graph); ``settle_s``: a
    settle phase before each (the programme against a governor under test)."""
    out = []
    for entry in entries:
        tests = ([f'{entry["test"]}:{p}' for p in entry['periods']]
                 if names_a_set(entry['test']) else [entry['test']])
        for test in tests:
            out.append((entry, make_request(test, float(entry['initial_gv']),
                                            float(entry['droop']), entry.get('fcr_n_droop'),
                                            unit, edition, bool(entry.get('endurance')),
                                            stop_s=stop_s, settle_s=settle_s)))
    return out


def bag_dir_name(entry, request):
    """The bag folder of one run of a programme entry: ``<id>_<test>`` (``:`` as ``_``)."""
    return f'{entry["id"]}_{request.test.name.replace(":", "_")}'


def _write(job):
    path, result, score = job
    write_run(path, result, results=score)
    return str(path)


def _work(job):
    """One task of the programme's worker pool: a bag to write or a report figure to draw."""
    what, payload = job
    if what == 'bag':
        return _write(payload)
    from .report import draw_one
    return draw_one(payload)


def _prepare_report():
    """Import the report's modules (matplotlib, fpdf2) and warm matplotlib's font caches, once
    here rather than in each worker that draws."""
    from . import pdf, plots, report  # noqa: F401
    plots.warm()


class ReportInterrupted(KeyboardInterrupt):
    """Ctrl-C after ``results.json`` was written, while the report was being drawn."""


class Progress:
    """
    Progress of a programme on stderr: the expected wall time up front, then counts and an
    ETA at most every ``every_s`` seconds (simulation steps, scored runs, bags written).

    The up-front figure uses costs measured with the study programme on the shared 2-core
    development machine with the compiled core (32 runs, 2.69 M lane-steps, 26 930 simulated
    seconds: 1.3-1.4 s simulating, the cached core's load included, 1.9 s scoring and writing
    552 MB of bags, 1.8 s for the report; 5.5-6.3 s in all, issue 22); a faster machine
    finishes sooner. The first run on a machine adds the one-off compilation of the model.
    The ETAs use the rates measured during the run.
    """

    #: Wall time of one lane-step of the compiled core, set-up included (s).
    STEP_COST_S = 5.0e-7
    #: Scoring and writing one run's bag, per simulated second (s).
    RUN_COST_S = 1.0e-4
    #: The report's figures of one run (s).
    FIGURE_COST_S = 0.06

    def __init__(self, name, stream=None, every_s=10.0, enabled=True):
        self.name, self.every_s, self.enabled = name, every_s, enabled
        self.stream = stream or sys.stderr
        self.started = time.monotonic()
        self.last = self.started
        self.sim_started = None
        self.phases = {}

    def say(self, text):
        if self.enabled:
            print(f'{self.name}: {text}', file=self.stream, flush=True)

    def estimate(self, requests):
        lanes = len(requests)
        steps = max(len(r.signal.f) for r in requests)
        sim_s = sum(len(r.signal.f) for r in requests) * 0.01
        expected = (sim_s * 100 * self.STEP_COST_S + sim_s * self.RUN_COST_S
                    + lanes * self.FIGURE_COST_S)
        self.say(f'{lanes} runs ({sim_s / 3600:.1f} h simulated, the longest {steps} '
                 f'steps); expected wall time about {_duration(expected)}')
        return expected

    def _due(self, final=False):
        now = time.monotonic()
        if final or now - self.last >= self.every_s:
            self.last = now
            return True
        return False

    def simulation(self, k, total):
        now = time.monotonic()
        if self.sim_started is None:
            self.sim_started = now
        if not self._due(k >= total) or k <= 0:
            return
        rate = k / max(now - self.sim_started, 1e-9)
        eta = (total - k) / rate if k < total else 0.0
        self.say(f'simulated {k} of {total} steps ({100 * k / total:.0f} %), '
                 f'{_duration(now - self.started)} elapsed'
                 + (f', ETA {_duration(eta)} for the simulation' if k < total else ''))

    def count(self, what, k, total):
        now = time.monotonic()
        phase = self.phases.setdefault(what, now)
        if k <= 0 or not self._due(k >= total):
            return
        eta = (now - phase) / k * (total - k)
        self.say(f'{what} {k} of {total}, {_duration(now - self.started)} elapsed'
                 + (f', ETA {_duration(eta)}' if k < total else ''))


def run_programme(programme=None, unit=None, edition=DEFAULT_EDITION, out='prequal',
                  settings=None, workers=2, progress=True, bags=True, report=False):
    """
    Run, record, score and summarise a whole programme.

    Returns ``(document, runs, sine_groups)``: the results document (also written to
    ``out/results.json``), each run as a ``(Recording, TestResult)`` pair (its signals and its
    own score; what :func:`~kaplan_fcr_ros.prequal.report.write_report` draws) and the sine
    sets. Bags go to ``out/bags/`` (none with ``bags=False``: each test's ``bag`` is then
    None).
    ``timing_s`` gives the wall time of each phase (``simulation``, ``scoring``, ``bags``,
    ``summary``: summary and diagnosis; with ``report``, ``report``: the figures left to
    draw once results.json was written, and the HTML and PDF) and the ``total``.

    ``report=True`` also writes the report (``out/report.html``, ``report.pdf``,
    ``report/*.png``, :func:`~kaplan_fcr_ros.prequal.report.write_report`): its figures are
    drawn by the same worker processes as the bags, right after them, so that neither waits
    for the other. ``results.json`` is written as soon as the bags are (a Ctrl-C while the
    figures are drawn then raises :class:`ReportInterrupted` and leaves it complete), and
    again at the end with the report's time.
    """
    write_bags = bags
    started = time.monotonic()
    settings = settings or EvaluationSettings()
    unit = unit or UnitConfig.load()
    name, entries = load_programme(programme)
    out = Path(out)
    bags = out / 'bags'
    if bags.exists() and any(bags.iterdir()):
        raise ValueError(f'--out {out}: already holds bags; choose a new directory')
    pairs = build_requests(entries, unit, edition)
    shown = progress if isinstance(progress, Progress) else \
        Progress(f'prequal {name}', enabled=bool(progress))
    from ..sim import kernel  # noqa: F401 (numba's import, before the run is said to start:
    # a Ctrl-C once the expected wall time is shown then stops simulating, not an import)
    shown.estimate([r for _e, r in pairs])
    results = simulate_all([r for _e, r in pairs], progress=shown.simulation if shown.enabled
                           else False, label=f'{name}: {len(pairs)} runs')
    simulated = time.monotonic() - started
    phase = time.monotonic()
    recordings = [Recording.from_run(result, id=entry['id'],
                                     group=entry['id'] if kind_of(request.test).grouped
                                     else '')
                  for (entry, request), result in zip(pairs, results)]
    singles, sine_groups, members = score_recordings(recordings, settings, edition, unit=unit)
    runs, jobs = [], []
    for i, ((entry, request), result, rec) in enumerate(zip(pairs, results, recordings)):
        shown.count('scored runs:', i, len(pairs))
        score = rec.result
        if write_bags:
            jobs.append((bags / bag_dir_name(entry, request), result, score.to_dict()))
        runs.append((rec, score))
    scoring = time.monotonic() - phase
    figures = []
    if report:
        _prepare_report()
        from .report import figure_jobs
        figures = figure_jobs(runs, sine_groups, out, edition)[0]
    shown.say(f'scored {len(pairs)} runs, {_duration(time.monotonic() - started)} '
              f'elapsed' + (f'; writing {len(jobs)} bags' if write_bags else '')
              + (f', then drawing {len(figures)} figures' if figures else ''))
    phase = time.monotonic()
    paths = [None] * len(pairs)
    # One pool for the bags and then the figures: a worker done with its last bag draws.
    work = forked_map(_work, [('bag', j) for j in jobs] + [('figure', j) for j in figures],
                      workers)
    try:
        if write_bags:
            shown.count('bags written:', 0, len(jobs))  # starts the phase's clock
            paths = []
            for path in itertools.islice(work, len(jobs)):
                paths.append(path)
                shown.count('bags written:', len(paths), len(jobs))
        writing = time.monotonic() - phase
        shown.say(f'done in {_duration(time.monotonic() - started)}')
        phase = time.monotonic()
        with interrupt_deferred():  # results.json whole, even with a Ctrl-C meanwhile
            document = _document(name, programme, unit, edition, settings, singles,
                                 sine_groups, members, recordings, paths)
            summarised = time.monotonic() - phase
            document['timing_s'] = {'simulation': round(simulated, 1),
                                    'total': round(time.monotonic() - started, 1),
                                    'scoring': round(scoring, 2), 'bags': round(writing, 2),
                                    'summary': round(summarised, 2)}
            out.mkdir(parents=True, exist_ok=True)
            _write_results(out, document)
        if report:
            phase = time.monotonic()
            if figures:
                shown.say(f'drawing the report: {len(figures)} figures, then report.html '
                          'and report.pdf')
            try:
                from .report import write_report
                write_report(document, runs, sine_groups, out, drawn=work)
            except KeyboardInterrupt:
                raise ReportInterrupted() from None
            document['timing_s'].update(report=round(time.monotonic() - phase, 2),
                                        total=round(time.monotonic() - started, 1))
            _write_results(out, document)
            shown.say(f'report written, {_duration(time.monotonic() - started)} in all')
    finally:
        work.close()
    return document, runs, sine_groups


def programme_document(name, programme, unit, edition, settings, recordings, paths,
                       head=None):
    """
    A programme's results document from its runs' Recordings (each with its entry's ``id``
    and, for a sine period, ``group``; scored by the results core) and their bags: what the
    in-process programme and the graph's (:mod:`kaplan_fcr_ros.ros.programme`) both write.
    ``head``: keys the document gains at its top (``device_under_test``). Returns
    ``(document, runs, sine_groups)`` (``runs``: ``(Recording, TestResult)`` pairs, for the
    report). ``timing_s`` is left for the caller.
    """
    settings = settings or EvaluationSettings()
    singles, sine_groups, members = score_recordings(recordings, settings, edition, unit=unit)
    document = _document(name, programme, unit, edition, settings, singles, sine_groups,
                         members, recordings, paths, head)
    return document, [(rec, rec.result) for rec in recordings], sine_groups


def _document(name, programme, unit, edition, settings, singles, sine_groups, members,
              recordings, paths, head=None):
    """The programme's results document, with each test's bag (or bags, for a sine set)."""
    bag_of = {id(rec): p for rec, p in zip(recordings, paths)}
    for test, (rec,) in zip(singles, members):
        test.extra.update(bag=bag_of[id(rec)], origin=origin_of(rec.metadata),
                          **governor_entry([rec]))
    for group, recs in zip(sine_groups, members[len(singles):]):
        group.extra.update(bags=[bag_of[id(r)] for r in recs],
                           origin=origins_text(origin_of(r.metadata) for r in recs),
                           **governor_entry(recs))
    series = {test.id: {'t': rec.t, 'gv': rec.signals.get('gv_position'), 'info': test.info}
              for test, (rec,) in zip(singles, members)}
    return build_document(
        singles, sine_groups, edition, settings, unit=unit,
        head=dict({'programme': name, 'edition': str(edition), 'unit': unit.to_dict(),
                   'unit_source': unit.source}, **(head or {})),
        series=series, tail={'timing_s': {}},  # timing filled in by the caller
        provenance=provenance('programme', unit=unit, edition=edition,
                              programme=Path(programme or DEFAULT_PROGRAMME),
                              settings=settings))


def write_results(out, document):
    """``out/results.json``, replaced whole (:func:`~kaplan_fcr_ros.output_files.write_atomic`)."""
    write_atomic(Path(out) / 'results.json', json.dumps(document, indent=1))


_write_results = write_results
