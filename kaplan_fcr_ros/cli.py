"""
The ``kaplan-fcr`` command line.

``run`` simulates one test in-process and records it; ``unit`` shows a unit and its
theoretical capacities. Later subcommands (score, prequal, launch) build on the same pieces.

Every command ends with one exit code of :mod:`kaplan_fcr_ros.errors`: 0 work completed and
scored (whatever the verdict), 1 with ``--strict`` a requirement failed, 2 usage or input error
(one line on stderr), 3 run incomplete (interrupted, failed, crashed) or not evaluable.
"""

import argparse
import json
import math
import re
import sys
import time
import traceback
from pathlib import Path

from . import __version__
from .errors import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OK, InputError
from .paths import claim_dir, unique_dir  # noqa: F401  (kaplan_fcr_ros.cli.unique_dir, as before)
from .signals.catalog import MAX_PERIOD_S, MIN_PERIOD_S
from .signals.editions import DEFAULT_EDITION, available_editions
from .unit_config import UnitConfig, parse_set

#: ROS 2 namespace: tokens of letters, digits and '_' (not starting with a digit), '/'
#: between them, an optional leading '/'.
NAMESPACE = re.compile(r'/?([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?')
AREA = re.compile(r'[A-Za-z0-9]{1,16}')


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (exit 2)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def number(low=-math.inf, high=math.inf, low_open=False, unit=''):
    """An argparse type: a finite float in [low, high] (``(low, high]`` with ``low_open``)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            bound = (f'more than {low:g} and at most {high:g}{unit}' if low_open
                     else f'{low:g} to {high:g}{unit}')
            raise argparse.ArgumentTypeError(f'{text!r}: expected a finite number, {bound}')
        return value
    return parse


def integer(low, high):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f'{value}: expected {low} to {high}')
        return value
    return parse


def namespace(text):
    """An argparse type: a ROS 2 namespace (``g1``, ``/lab/g1``; empty = the root)."""
    if len(text) > 200 or not NAMESPACE.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f'{text[:60]!r}: expected a ROS namespace: letters, digits and _ in tokens that do '
            "not start with a digit, separated by single '/' (e.g. g1 or /lab/g1)")
    return text


def area(text):
    if not AREA.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f'{text[:60]!r}: expected a bidding area of letters and digits, e.g. SE3')
    return text


LOAD = number(0.0, 1.0, low_open=True, unit=' pu')
DROOP = number(0.0, 1.0, unit=' pu')
SECONDS = number(0.0, 86400.0, low_open=True, unit=' s')
T_FME = number(0.0, 60.0, unit=' s')
PERIOD = number(MIN_PERIOD_S, MAX_PERIOD_S, unit=' s')
DOMAIN_ID = integer(0, 232)


def _capacity(text):
    value = number(-1e5, 1e5, unit=' MW')(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f'{text!r}: expected a non-zero capacity in MW')
    return value


CAPACITY = _capacity


def _add_strict(p, what='exit 1 when a requirement fails'):
    p.add_argument('--strict', action='store_true',
                   help=f'{what} (default: 0 whatever the verdict; 3 when incomplete or not '
                        'evaluable in any case)')


def check_out_dir(path, option='--out', shown=None):
    """Refuse an output folder that is a file or lies under one (before any work is done)."""
    path = Path(path)
    shown = shown or path
    for candidate in [path, *path.parents]:
        if candidate.exists():
            if not candidate.is_dir():
                where = 'is a file' if candidate == shown else f'lies under the file {candidate}'
                what = 'a directory' if shown == path else 'a file name in a directory'
                raise InputError(f'{option} {shown}: {where}; expected {what}')
            break
    return path


def check_out_file(path, option='--json'):
    """Refuse an output file that is a directory or lies under a file."""
    if path is None:
        return None
    path = Path(path)
    if path.is_dir():
        raise InputError(f'{option} {path}: is a directory; expected a file name')
    check_out_dir(path.parent, option, shown=path)
    return path


def _unit(args):
    unit = UnitConfig.load(args.unit)
    overrides = parse_set(getattr(args, 'set', None))
    return unit.with_overrides(overrides) if overrides else unit


def _slug(text):
    return re.sub(r'[^A-Za-z0-9.]+', '_', text).strip('_')


def bag_name(unit, test, op):
    from .sim.spec import tested_droop
    droop = tested_droop(test, op)
    from .kinds import kind_of
    kind = kind_of(test)
    name = f'{unit.get("unit.name")}_{kind.name if kind.from_file else test.name}'
    return _slug(f'{name}_Y{op.load_gv:g}_Ep{droop:g}')


#: Test options and their defaults when no ``--spec`` is given (``None`` in argparse, so that
#: an option given beside ``--spec`` can be refused).
TEST_DEFAULTS = {'load': 0.6, 'droop': 0.04, 'edition': DEFAULT_EDITION}


def _add_test_options(p):
    p.add_argument('test', nargs='?', default=None,
                   help='fcr-n-step, fcr-d-up-ramp, fcr-d-down-ramp, fcr-n-sine:PERIOD, '
                        'fcr-d-up-sine:PERIOD, fcr-d-down-sine:PERIOD or replay:PATH (or '
                        '--spec)')
    p.add_argument('--spec', default=None, metavar='FILE|BAG',
                   help='the whole run from a run spec JSON or a recorded bag (re-run it '
                        'exactly); only --set and --stop may change it')
    p.add_argument('--stop', type=SECONDS, default=None, metavar='S',
                   help='cut the test signal after S seconds of sim time (a short run)')
    p.add_argument('--load', type=LOAD, default=None, metavar='Y0',
                   help='load setpoint as GV opening (pu), default 0.6')
    p.add_argument('--droop', type=DROOP, default=None, metavar='EP',
                   help="the tested product's droop in pu (0.04 = 4 %%), default 0.04")
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='enable FCR-N beside FCR-D at this droop (the combination tests)')
    p.add_argument('--endurance', action='store_true',
                   help='the endurance variant (15 min FCR-N holds, 900 s FCR-D hold)')
    p.add_argument('--unit', default=None, metavar='FILE', help='unit YAML (default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a dotted unit key, e.g. waterway.water_time_constant_s=0.8')
    p.add_argument('--edition', default=None, choices=available_editions(),
                   help=f'requirements edition (default {DEFAULT_EDITION})')
    p.add_argument('--out', default='runs', metavar='DIR', help='where bags go (default runs/)')
    _add_strict(p)


def _request(args):
    """
    The run ``run`` / ``launch`` are asked for: a test with its options, or ``--spec`` (a
    spec JSON or a bag: the recorded run, with ``--set`` and ``--stop`` applied). Fills in
    the options' defaults and the edition on ``args``.
    """
    from .sim.runner import make_request
    if args.spec is None:
        if args.test is None:
            raise InputError('name a test (e.g. fcr-n-step) or give --spec FILE|BAG')
        for key, value in TEST_DEFAULTS.items():
            if getattr(args, key) is None:
                setattr(args, key, value)
        return make_request(args.test, args.load, args.droop, args.fcr_n_droop, _unit(args),
                            args.edition, args.endurance, stop_s=args.stop)
    from .sim.spec import RunSpec
    given = [name for name, value in (
        ('TEST', args.test), ('--load', args.load), ('--droop', args.droop),
        ('--fcr-n-droop', args.fcr_n_droop), ('--endurance', args.endurance or None),
        ('--unit', args.unit), ('--edition', args.edition)) if value is not None]
    if given:
        raise InputError(f'--spec {args.spec} gives the whole run; {", ".join(given)} cannot '
                         'change it (only --set and --stop can)')
    spec = RunSpec.load(args.spec)
    if args.set:
        unit = spec.unit_config().with_overrides(parse_set(args.set))
        spec = spec.with_(unit=unit.to_dict(), characteristic=str(unit.characteristic_path))
    if args.stop is not None:
        spec = spec.with_(options={'stop_s': args.stop})
    request = spec.to_request()
    args.edition = request.edition
    return request


def _settings(args):
    from .errors import InputError
    from .evaluation.settings import EvaluationSettings
    in_loop = bool(getattr(args, 'fme_in_loop', False))
    t_fme = getattr(args, 't_fme', None)
    if in_loop and t_fme:
        raise InputError(f'--fme-in-loop with --t-fme {t_fme:g}: the FME is either in the '
                         'loop (no F_FME correction) or bypassed (T_FME applied), not both')
    return EvaluationSettings().with_(t_fme_s=t_fme, fme_in_loop=in_loop or None)


def status_of(test):
    """One verdict word for a results dict: incomplete, not evaluable, informational, pass,
    FAIL. A result that is partial or from a run that did not complete is ``incomplete``."""
    if test.get('status') == 'incomplete' or test.get('complete') is False \
            or test.get('partial') is True:
        return 'incomplete'
    if not test.get('evaluable', False):
        return 'not evaluable'
    if test.get('passed') is None:
        return 'informational'
    if test['passed'] and unchecked(test):
        return 'partly evaluable'
    return 'pass' if test['passed'] else 'FAIL'


def unchecked(test):
    """Requirement rows of a results dict that the data could not check (``passed`` null
    with a "not evaluable" note, e.g. 1b without the FCR-N capacity, 13 without the mode
    signal), as ``'1b dP_ss_ramp7'`` strings."""
    return [f'{r["requirement"]} {r["quantity"]}' for r in test.get('results', [])
            if r.get('passed') is None and str(r.get('note') or '').startswith('not evaluable')]


def with_status(test):
    """The results dict with ``status`` (and ``complete``) added; a partial one stays
    partial: its ``passed`` is withdrawn (null), as no verdict can be drawn from it."""
    status = status_of(test)
    out = dict(test, status=status, complete=status != 'incomplete')
    if status == 'incomplete':
        out['passed'] = None
    return out


def incomplete_result(test, edition, reason, partial=None):
    """The record written for a run that did not complete (keeps any partial rows)."""
    base = dict(partial or {'test': test, 'edition': str(edition), 'evaluable': False,
                            'passed': None, 'results': []})
    base.update(status='incomplete', complete=False, passed=None,
                notes=list(base.get('notes', [])) + [f'incomplete: {reason}'])
    if partial:
        base['partial'] = True
    return base


def exit_code(tests, strict=False):
    """The convention for a list of result dicts: 3 when any is incomplete or not evaluable,
    else 1 with ``strict`` when any failed, else 0. With ``strict``, a test that passes what
    was checked but could not check every requirement (``partly evaluable``) is no pass for a
    gate either: 3."""
    statuses = [status_of(t) for t in tests]
    if not statuses or any(s in ('incomplete', 'not evaluable') for s in statuses):
        return EXIT_INCOMPLETE
    if strict and 'partly evaluable' in statuses:
        return EXIT_INCOMPLETE
    if strict and 'FAIL' in statuses:
        return EXIT_FAILED
    return EXIT_OK


def _print_result(test):
    status = status_of(test)
    print(f'{test["test"]} ({test.get("source") or test.get("edition", "")}): {status}')
    if status == 'partly evaluable':
        print(f'  passes what was checked; not checked: {", ".join(unchecked(test))}')
    for note in test.get('notes', []):
        print(f'  note: {note}')
    fme = (test.get('assumptions') or {}).get('fme')
    if fme:
        print(f'  assumed: {fme["note"]}')
    if status == 'incomplete' and test.get('results'):
        print('  partial rows so far (no verdict can be drawn from them):')
    for r in test.get('results', []):
        verdict = {True: 'pass', False: 'FAIL', None: '-'}[r['passed']]
        limit = r['limit'] if r['limit'] is not None else '-'
        print(f'  {r["requirement"]:>9} {r["quantity"]:<26} {r["value"]!s:>12} {r["unit"]:<10}'
              f' limit {limit!s:<26} {verdict}')
    if test.get('sine'):
        from .prequal.diagnosis import sine_lines
        for line in sine_lines(test):
            print('  ' + line)


def _write_json(path, data):
    path = check_out_file(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))


def _edition_arg(text):
    """A shipped edition name or an edition YAML file (argparse type)."""
    if text in available_editions():
        return text
    if Path(text).suffix.lower() in ('.yaml', '.yml') and Path(text).is_file():
        return text
    raise argparse.ArgumentTypeError(f'{text!r}: expected one of '
                                     f'{", ".join(available_editions())} or an edition YAML file')


def _add_csv_options(p):
    p.add_argument('--test', default=None, help='the test a CSV holds (default: from its name)')
    p.add_argument('--capacity', type=CAPACITY, default=None, metavar='MW',
                   help="the unit's dP_theo for a CSV's test (MW)")
    p.add_argument('--period', type=PERIOD, default=None, metavar='S',
                   help='sine period of a CSV when its name and headers do not say')
    p.add_argument('--fcr-n-capacity', type=CAPACITY, default=None, metavar='MW',
                   help='FCR-N dP_theo for Requirement 1b of a combination ramp CSV')
    p.add_argument('--power-unit', default=None, choices=('MW', 'kW'),
                   help='unit of a CSV\'s power columns without a units row (default MW)')
    p.add_argument('--timezone', default=None, metavar='TZ',
                   help="time zone of a CSV's DateTime, overriding the file name's (UTC, "
                        'UTC+01:00, CET...)')
    p.add_argument('--implausible', default='reject', choices=('reject', 'exclude'),
                   help='implausible samples make the test not evaluable (reject, default) '
                        'or are left out of scoring (exclude); either way they are listed')
    p.add_argument('--rated-power', type=float, default=None, metavar='MW',
                   help='the most power the unit delivers; samples beyond 1.1 x are '
                        'implausible')


def _csv_read_options(args):
    from .evaluation.plausibility import PlausibilitySettings
    return {'power_unit': args.power_unit, 'timezone': args.timezone,
            'plausibility': PlausibilitySettings(action=args.implausible,
                                                 rated_power_mw=args.rated_power)}


def _check_run_args(args):
    """Paths and names a run writes to, checked before anything runs."""
    check_out_dir(args.out)
    check_out_file(getattr(args, 'json', None))


def cmd_run(args):
    if getattr(args, 'backend', 'inprocess') == 'ros':
        return cmd_launch(args)
    from .bag.writer import write_run
    from .evaluation.score import score_run
    from .sim.runner import simulate
    _check_run_args(args)
    request = _request(args)
    unit = request.unit
    started = time.monotonic()
    path = None
    try:
        result = simulate(request, label=request.test.name)[0]
        score = with_status(score_run(result.t, result.signals, result.metadata,
                                      _settings(args)).to_dict())
        # Claimed (created) before writing: another run at once takes the next name.
        path = claim_dir(args.out, bag_name(unit, request.test, request.op))
        try:
            write_run(path, result, results=score)
        except BaseException:  # (a Ctrl-C after the bag was finished leaves it whole)
            if not any(path.iterdir()):
                path.rmdir()  # write_run removed the part it wrote: no empty bag left
            raise
    except KeyboardInterrupt:
        # write_run finishes a bag it has begun (or removes it on a second Ctrl-C)
        where = f'; the bag {path} is written whole' if path is not None and path.exists() \
            else ''
        return _incomplete(args, request.test.name, args.edition, 'interrupted' + where)
    elapsed = time.monotonic() - started
    print(f'{request.test.name}: {result.t[-1] + 0.01:.0f} s simulated in {elapsed:.1f} s, '
          f'dP_theo {result.metadata["capacity_mw"]:.3f} MW')
    _print_result(score)
    if args.json:
        _write_json(args.json, [score])
    print(f'bag: {path}')
    return exit_code([score], args.strict)


def _incomplete(args, test, edition, reason, partial=None):
    """Say and write (``--json``) that a run did not complete; exit code 3."""
    record = incomplete_result(test, edition, reason, partial)
    _print_result(record)
    if getattr(args, 'json', None):
        _write_json(args.json, [record])
    print(f'kaplan-fcr: {test}: incomplete ({reason})', file=sys.stderr)
    return EXIT_INCOMPLETE


def cmd_score(args):
    if args.manifest or args.unit or args.set or args.droop is not None or args.out:
        return cmd_score_campaign(args)
    if not args.paths:
        raise InputError('score: name bags or CSV files, or give --manifest FILE')
    from .evaluation.recordings import expand, load_recording
    from .evaluation.score import score_run, score_sine_group
    from .kinds import KIND_RECORDS
    check_out_file(args.json)
    settings = _settings(args)
    options = {'test': args.test, 'capacity_mw': args.capacity, 'period_s': args.period,
               'fcr_n_capacity_mw': args.fcr_n_capacity, 'edition': args.edition or '2025',
               **_csv_read_options(args)}
    singles, sines = [], {}
    for path in expand(args.paths):
        t, signals, meta, notes = load_recording(path, **options)
        record = KIND_RECORDS.get(meta.get('kind'))
        if record is not None and record.grouped:
            sines.setdefault(meta['product'], []).append((t, signals, meta, notes))
        else:
            singles.append((t, signals, meta, notes))
    out = []
    for t, signals, meta, notes in singles:
        result = score_run(t, signals, meta, settings, args.edition)
        result.notes = notes + result.notes
        out.append(with_status(result.to_dict()))
    for product, items in sines.items():
        if len(items) == 1:
            t, signals, meta, notes = items[0]
            result = score_run(t, signals, meta, settings, args.edition)
        else:
            result = score_sine_group([i[:3] for i in items], settings, args.edition)
        result.notes = [n for i in items for n in i[3]] + result.notes
        out.append(with_status(result.to_dict()))
    for test in out:
        _print_result(test)
    if args.json:
        _write_json(args.json, out)
    return exit_code(out, args.strict)


def cmd_score_campaign(args):
    """Score a field campaign (manifest and/or paths) into one results document and report."""
    from .prequal.campaign import entries_from_paths, load_manifest, score_campaign
    from .prequal.diagnosis import summary_lines
    from .prequal.report import write_report
    check_out_file(args.json)
    if args.out:
        check_out_dir(args.out)
    name, entries = load_manifest(args.manifest) if args.manifest else ('campaign', [])
    if args.paths:
        extra = entries_from_paths(args.paths)
        for i, e in enumerate(extra):
            e.id = str(len(entries) + i + 1)
        entries += extra
    if not entries:
        raise InputError('score: no files to score (name paths or give --manifest FILE)')
    unit = _unit(args) if (args.unit or args.set) else None
    document, figures, groups = score_campaign(
        entries, name, unit, args.edition or '2025', _settings(args), manifest=args.manifest,
        test=args.test, period=args.period, capacity=args.capacity,
        fcr_n_capacity=args.fcr_n_capacity, droop=args.droop, fcr_n_droop=args.fcr_n_droop,
        **_csv_read_options(args))
    for test in document['tests']:
        _print_result(test)
        source = test.get('capacity_source')
        if source:
            print(f'  dP_theo {test["capacity_mw"]} MW: {source["text"]}')
    for line in summary_lines(document, sines=False):
        print(line)
    if args.json:
        _write_json(args.json, document['tests'])
    out = Path(args.out) if args.out else (
        unique_dir('campaign', _slug(name)) if args.manifest else None)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'results.json').write_text(json.dumps(document, indent=1))
        report = write_report(document, figures, groups, out)
        print(f'results: {out / "results.json"}')
        print(f'report: {report}')
    return exit_code(document['tests'], args.strict)


def cmd_prequal(args):
    from .prequal.programme import run_programme
    from .prequal.report import write_report
    if getattr(args, 'measured', None):
        from .identify.compare import load_measured
        load_measured(args.measured)  # a bad file is an input error before anything runs
    unit = _unit(args)
    out = Path(args.out) if args.out else unique_dir('prequal', _slug(
        f'{unit.get("unit.name")}_{args.edition}'))
    check_out_dir(out)
    try:
        document, scored, groups = run_programme(args.programme, unit, args.edition, out,
                                                 _settings(args), workers=args.workers)
    except KeyboardInterrupt:
        print(f'prequal: incomplete (interrupted); what {out} holds is kept')
        if not (out / 'results.json').exists():
            out.mkdir(parents=True, exist_ok=True)
            (out / 'results.json').write_text(json.dumps(
                {'status': 'incomplete', 'complete': False, 'reason': 'interrupted',
                 'edition': str(args.edition), 'tests': [], 'summary': {}}, indent=1))
        print('kaplan-fcr: prequal: incomplete (interrupted)', file=sys.stderr)
        return EXIT_INCOMPLETE
    try:
        report = write_report(document, scored, groups, out)
    except KeyboardInterrupt:
        print(f'prequal: report interrupted; {out / "results.json"} is complete, the report '
              f'in {out / "report"} is not')
        print('kaplan-fcr: prequal: incomplete (interrupted while drawing the report)',
              file=sys.stderr)
        return EXIT_INCOMPLETE
    if getattr(args, 'measured', None):
        from .identify.compare import add_to_report
        comparison = add_to_report(out, document, args.measured)
        print(f'model against measured ({args.measured}): agree on {comparison["agree"]} of '
              f'{comparison["compared"]} requirements; differ: '
              f'{", ".join(comparison["differ"]) or "none"}')
    from .prequal.diagnosis import summary_lines
    for line in summary_lines(document):
        print(line)
    print(f'{len(document["tests"])} results in {document["timing_s"]["total"]:.0f} s')
    print(f'results: {out / "results.json"}')
    print(f'report: {report}')
    return prequal_exit_code(document, args.strict)


def cmd_sweep(args):
    from .study.spec import load_spec
    from .study.sweep import run_sweep
    spec = load_spec(args.spec)
    out = Path(args.out) if args.out else Path('sweeps') / spec.name
    try:
        outcome = run_sweep(spec, out, args.workers, args.scheduler, args.resume,
                            args.keep_results, args.record)
    except KeyboardInterrupt:
        print(f'sweep {spec.name}: incomplete (interrupted); the finished chunks are kept in '
              f'{out / "chunks"}: run the same command with --resume to finish')
        print(f'kaplan-fcr: sweep {spec.name}: incomplete (interrupted)', file=sys.stderr)
        return EXIT_INCOMPLETE
    if outcome.failed:
        for chunk, message in outcome.failed:
            print(f'sweep {spec.name}: chunk {chunk} failed: {message}')
        print(f'sweep {spec.name}: incomplete ({len(outcome.failed)} of {outcome.chunks} chunks '
              'failed); the finished chunks are kept: run again with --resume')
        return EXIT_INCOMPLETE
    kept = f' ({outcome.skipped} chunks kept from before)' if outcome.skipped else ''
    print(f'{outcome.sets} sets in {outcome.elapsed_s:.0f} s{kept}: {outcome.passed} pass every '
          f'test, {outcome.not_evaluable} not evaluable')
    print(f'table: {outcome.table}' + (f' (and {outcome.parquet.name})' if outcome.parquet
                                        else ''))
    from .study.report import write_study_report
    print(f'report: {write_study_report(out)}')
    return EXIT_OK


def prequal_exit_code(document, strict=False):
    """3 when a test is not evaluable, else 1 with ``strict`` when a product did not
    prequalify, else 0."""
    summary = document.get('summary') or {}
    if not summary or any(s.get('not_evaluable') for s in summary.values()) or \
            not all(t.get('evaluable', False) for t in document.get('tests', [])):
        return EXIT_INCOMPLETE
    if strict and not all(s.get('prequalified') for s in summary.values()):
        return EXIT_FAILED
    return EXIT_OK


def cmd_compare(args):
    from .study.compare import compare_cases, format_table, resolve_case
    cases = [resolve_case(c) for c in args.cases]  # bad cases are input errors up front
    out = Path(args.out) if args.out else unique_dir('compare', _slug('_'.join(
        label for label, _u in cases)))
    check_out_dir(out)
    result = compare_cases([label for label, _u in cases], args.programme, args.edition,
                           _settings(args), out, units=[u for _l, u in cases])
    print(format_table(result['rows'], result['labels']))
    for path in result['files']:
        print(f'wrote {path}')
    return EXIT_OK


def cmd_tune(args):
    from .study.tune import parse_parameters, tune
    parameters = parse_parameters(args.parameters)
    unit = _unit(args)
    out = Path(args.out) if args.out else unique_dir('tune', _slug(unit.get('unit.name')))
    check_out_dir(out)
    document = tune(unit, args.programme, parameters, args.edition, _settings(args), out,
                    seed=args.seed, maxiter=args.maxiter, popsize=args.popsize)
    for p in document['parameters']:
        print(f'{p["key"]:<40} {p["start"]:>10.4g} -> {p["tuned"]:<10.4g} '
              f'(bounds {p["low"]:g}..{p["high"]:g})')
    margins = document['smallest_margin']
    print(f'smallest margin: start {margins["start"]:+.4f}, tuned {margins["tuned"]:+.4f}; '
          f'{document["optimizer"]["evaluations"]} sets in {document["wall_time_s"]:.0f} s')
    if document['lost_requirements']:
        print('tuned fails what the start passes: ' + ', '.join(
            f'{p} {r}' for p, r in document['lost_requirements']))
    print(document['table'])
    print(f'tuned unit: {document["tuned_unit"]}')
    print(f'comparison: {out / "compare.html"}')
    return EXIT_OK


def cmd_identify(args):
    from .identify import identify
    unit = _unit(args)
    keys = [k for k in args.fit.split(',') if k.strip()] if args.fit else None
    out = Path(args.out) if args.out else unique_dir('identify', _slug(unit.get('unit.name')))
    check_out_dir(out)
    result, (unit_path, json_path, html_path) = identify(
        args.paths, unit, keys, out, droop=args.droop, fcr_n_droop=args.fcr_n_droop,
        load=args.load, test=args.test, edition=args.edition, offset=not args.no_offset,
        max_nfev=args.max_nfev, global_samples=args.global_samples, manifest=args.manifest)
    for key, p in result['parameters'].items():
        state = 'determined' if p['determined'] else 'NOT determined (start value kept)'
        print(f'{key:<40} {p["value"]:>10.4g} {p["unit"]:<3} CI '
              f'[{p["ci"][0]:.4g}, {p["ci"][1]:.4g}]  {state}')
    for t in result['tests']:
        print(f'{t["name"]}: {t["test"]}, rms error {t["rms_start_mw"]:.3f} -> '
              f'{t["rms_mw"]:.3f} MW (noise {t["noise_mw"]:.3f} MW)')
    print(f'{result["simulate_calls"]} simulations in {result["timing_s"]["total"]:.0f} s')
    print(f'unit: {unit_path}')
    print(f'results: {json_path}')
    print(f'report: {html_path}')
    return 0


def cmd_import_csv(args):
    from .evaluation.recordings import import_csv
    check_out_dir(args.out)
    path = unique_dir(args.out, _slug(Path(args.csv).stem) or 'csv')
    import_csv(args.csv, path, test=args.test, capacity_mw=args.capacity,
               period_s=args.period, fcr_n_capacity_mw=args.fcr_n_capacity,
               edition=args.edition or '2025', **_csv_read_options(args))
    print(f'bag: {path}')
    return EXIT_OK


def cmd_export_csv(args):
    from .bag.tso_csv import export_bag
    from .evaluation.recordings import expand
    check_out_dir(args.out)
    for bag in expand(args.bags):
        print(export_bag(bag, args.out, args.rate, args.area))
    return EXIT_OK


def cmd_bag_recover(args):
    from .bag.recover import recover_bag
    for path in args.bags:
        print(recover_bag(path).describe())
    return 0


def cmd_launch(args):
    from .ros.launcher import launch
    _check_run_args(args)
    request = _request(args)
    unit = request.unit
    result = launch(request, mode=args.mode, layout=args.layout, governor=args.governor,
                    namespace=args.namespace, domain_id=args.domain_id, out=args.out,
                    bag_name='ros_' + bag_name(unit, request.test, request.op),
                    watchdog_s=args.watchdog,
                    start_timeout_s=args.start_timeout,
                    t_fme_s=args.t_fme if args.t_fme is not None else 1.0,
                    network_interface=args.network_interface)
    status = result.status or {}
    if status.get('real_time_factor'):
        print(f'{request.test.name}: {status["ticks"]} ticks, {args.mode} {args.layout}, '
              f'{status["real_time_factor"]:.1f}x real time')
    timing = (result.metadata or {}).get('timing')
    if timing:
        print(f'real time: {timing["late_ticks"]} of {timing["ticks"]} ticks more than '
              f'{timing["late_threshold_s"] * 1000:g} ms late, max lateness '
              f'{timing["lateness_max_s"] * 1000:.1f} ms')
    if not launch_complete(result):
        reason = result.message or ('interrupted' if result.returncode == 130 else
                                    'the final result never arrived')
        reason = reason.strip().splitlines()[0] if reason.strip() else 'failed'
        if result.returncode:
            print(f'kaplan-fcr: launch failed: {result.message}', file=sys.stderr)
        code = _incomplete(args, request.test.name, args.edition, reason,
                           partial=result.results)
        print(f'bag: {result.bag}')
        return code
    final = with_status(result.results)
    _print_result(final)
    if args.json:
        _write_json(args.json, [final])
    print(f'bag: {result.bag}')
    return exit_code([final], args.strict)


def launch_complete(result):
    """True when the launched run ended well and its final, non-partial result arrived."""
    if result.returncode or not result.results:
        return False
    complete = getattr(result, 'complete', None)
    if complete is not None:
        return bool(complete)
    return result.results.get('partial') is False


def cmd_check_governor(args):
    from .ros.check import check_governor
    problems, stats = check_governor(args.namespace, args.domain_id, args.timeout,
                                     droop=args.droop, hold_max_s=args.hold_max)
    for key, value in stats.items():
        print(f'{key}: {value:.4g}' if isinstance(value, float) else f'{key}: {value}')
    if problems:
        for problem in problems:
            print(f'FAIL: {problem}')
        if not stats:  # no governor to check: nothing could be judged
            print('governor check: not evaluable (no governor answered)')
            return EXIT_INCOMPLETE
        print('governor does not conform')
        return EXIT_FAILED if args.strict else EXIT_OK
    print('governor conforms: one finite setpoint in [0, 1] per frequency message, '
          'rising when frequency falls; left in the steady state it started from')
    return EXIT_OK


def _add_graph_options(p):
    p.add_argument('--mode', default='stepped', choices=('stepped', 'realtime'))
    p.add_argument('--layout', default='single', choices=('single', 'multi'),
                   help='all nodes in one process, or one process per node')
    p.add_argument('--governor', default='builtin', choices=('builtin', 'external'),
                   help='external: wait for your own governor node instead')
    p.add_argument('--namespace', default='', type=namespace,
                   help='namespace isolating this run')
    p.add_argument('--domain-id', type=DOMAIN_ID, default=None, help='ROS_DOMAIN_ID of this run')
    p.add_argument('--watchdog', type=SECONDS, default=5.0, metavar='S',
                   help='fail when a peer does not answer a tick for this long (stepped)')
    p.add_argument('--start-timeout', type=SECONDS, default=30.0, metavar='S',
                   help='fail when the graph is not complete after this long')
    p.add_argument('--network-interface', default='loopback', metavar='ADDR|all',
                   help='DDS sockets on loopback only (default), also on the interface with '
                   'this IPv4 address (a governor on another machine), or "all"')


def cmd_unit_show(args):
    sys.stdout.write(_unit(args).to_yaml())
    return 0


def cmd_unit_capacity(args):
    from .model.unit import UnitModel
    model = UnitModel(_unit(args))
    capacity = model.capacity_mw(args.product, args.load, args.droop, args.fcr_n_droop or 0.0)
    print(json.dumps({'product': args.product, 'load_gv': args.load, 'droop': args.droop,
                      'fcr_n_droop': args.fcr_n_droop, 'capacity_mw': round(capacity, 6)}))
    return 0


def build_parser():
    parser = _Parser(
        prog='kaplan-fcr', description='Nordic FCR prequalification test bench for a '
        'simulated Kaplan unit.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    p = sub.add_parser('run', help='simulate one test in-process and record it to a bag')
    _add_test_options(p)
    p.add_argument('--json', metavar='FILE', help='write the results JSON here')
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S',
                   help='FME time constant for sine scoring (default 1 s)')
    p.set_defaults(func=cmd_run)

    p.add_argument('--backend', default='inprocess', choices=('inprocess', 'ros'),
                   help='ros: the same as `kaplan-fcr launch`')
    _add_graph_options(p)

    p = sub.add_parser('launch', help='run one test on the ROS 2 node graph')
    _add_test_options(p)
    _add_graph_options(p)
    p.add_argument('--json', metavar='FILE', help='write the final results JSON here')
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S')
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser('check-governor',
                       help='run a conformance sequence against the governor on the graph')
    p.add_argument('--namespace', default='', type=namespace)
    p.add_argument('--domain-id', type=DOMAIN_ID, default=None)
    p.add_argument('--timeout', type=SECONDS, default=10.0, metavar='S',
                   help='how long to wait for a governor to appear')
    p.add_argument('--droop', type=number(0.0, 1.0, low_open=True, unit=' pu'), default=None,
                   metavar='PU', help="the governor's configured droop: the measured static "
                   'droop must match it within 5 %%')
    p.add_argument('--hold-max', type=SECONDS, default=300.0, metavar='S',
                   help='longest hold at 49.9 and at 50.1 Hz waiting for the setpoint to '
                   'settle (default 300 s of sim time)')
    _add_strict(p, 'exit 1 when the governor does not conform')
    p.set_defaults(func=cmd_check_governor)

    p = sub.add_parser('score', help='score recorded runs (bags) or TSO CSV files')
    p.add_argument('paths', nargs='*', metavar='PATH',
                   help='bags, TSO CSV files, or folders of them (a sine set scores as one)')
    p.add_argument('--manifest', default=None, metavar='FILE',
                   help='a field campaign: YAML or CSV listing file, test, initial_gv, droop, '
                        'fcr_n_droop, capacity... per test (paths relative to it)')
    p.add_argument('--unit', default=None, metavar='FILE',
                   help="compute each CSV's dP_theo from this unit at the log's operating point")
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a dotted key of --unit')
    p.add_argument('--droop', type=float, default=None, metavar='EP',
                   help="the tested product's droop for computed capacities (pu)")
    p.add_argument('--fcr-n-droop', type=float, default=None, metavar='EP',
                   help='FCR-N droop beside FCR-D in combination ramps (computed 1b capacity)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='write results.json (with summary) and report.html here (default '
                        'with --manifest: campaign/<name>)')
    p.add_argument('--json', metavar='FILE', help='write the results JSON here')
    p.add_argument('--edition', default=None, type=_edition_arg, metavar='EDITION',
                   help=f"requirements edition: {', '.join(available_editions())} or an "
                        "edition YAML file (default: the bag's, or 2025)")
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S',
                   help='FME time constant multiplied into F(jw) (default 1 s; 0 = off)')
    p.add_argument('--fme-in-loop', action='store_true',
                   help='the test signal went through the frequency measurement equipment: '
                        'no F_FME correction of sine results (field tests injecting at the '
                        'FME input)')
    _add_csv_options(p)
    _add_strict(p)
    p.set_defaults(func=cmd_score)

    p = sub.add_parser('prequal', help='run, score and report a whole programme')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default prequal/<unit>_<edition>)')
    p.add_argument('--workers', type=integer(1, 64), default=2,
                   help='processes writing bags (default 2)')
    p.add_argument('--measured', default=None, metavar='RESULTS.json',
                   help='results scored from the real unit (score --json): the report '
                        'compares them with this prediction')
    _add_strict(p, 'exit 1 when a product does not prequalify')
    p.set_defaults(func=cmd_prequal)

    p = sub.add_parser('compare', help='run tuning cases side by side (margins per requirement)')
    p.add_argument('cases', nargs='+', metavar='CASE',
                   help='a shipped case (base, t1, t2, t3: the study\'s tunings) or a unit file')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default compare/<cases>)')
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser('tune', help='optimise governor settings for the largest smallest margin')
    p.add_argument('--unit', default=None, metavar='FILE', help='starting unit (default study)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--parameters', default=None, metavar='KEY[=LOW:HIGH],...',
                   help='unit keys to tune (default: K and T_feedback of both governor modes)')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default tune/<unit>)')
    p.add_argument('--seed', type=integer(0, 2**32 - 1), default=1)
    p.add_argument('--maxiter', type=integer(1, 10000), default=10, metavar='N',
                   help='generations of differential evolution (default 10)')
    p.add_argument('--popsize', type=integer(2, 1000), default=6, metavar='N',
                   help='sets per generation per parameter (default 6)')
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser('sweep', help='run and score a grid or a sample of unit parameter sets '
                       '(one table row per set)')
    p.add_argument('spec', metavar='SPEC.yaml',
                   help='unit, edition, t_fme, tests, and a grid or a sample (README, Studies)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default sweeps/<spec name>)')
    p.add_argument('--workers', type=integer(1, 256), default=None, metavar='N',
                   help='local worker processes (default: all cores)')
    p.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run the chunks on this Dask scheduler (tcp://HOST:PORT) instead')
    p.add_argument('--resume', action='store_true',
                   help='finish the sweep in --out: chunks already written are not run again')
    p.add_argument('--keep-results', action='store_true',
                   help="also write each set's results JSON to DIR/results/")
    p.add_argument('--record', action='store_true', help='also write every run\'s bag '
                   '(DIR/bags/; large)')
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser('identify', help='fit unit parameters to recorded tests (bags, CSVs)')
    p.add_argument('paths', nargs='*', metavar='PATH',
                   help='bags, TSO CSV files, or folders of them (steps, ramps, sines)')
    p.add_argument('--manifest', default=None, metavar='FILE',
                   help='a campaign manifest (as for score): file, test, initial_gv, droop '
                        'per log')
    p.add_argument('--unit', default=None, metavar='BASE',
                   help='the unit the fit starts from (default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a start value')
    p.add_argument('--fit', default=None, metavar='KEY,...',
                   help='dotted unit keys to fit (default: servo time constants, delays, dead '
                        'bands and backlash, water and compensation time constants)')
    p.add_argument('--droop', type=DROOP, action='append', default=None, metavar='EP',
                   help="the CSVs' tested droop in pu: once for all PATHs or once per PATH, "
                        'in order (bags say theirs)')
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='FCR-N droop beside FCR-D in combination ramp CSVs')
    p.add_argument('--load', type=LOAD, default=None, metavar='Y0',
                   help='load setpoint (default: from ContSetP / GuideVane, or the bag)')
    p.add_argument('--test', default=None, help='the test a CSV holds (default: its name)')
    p.add_argument('--edition', default=None, choices=available_editions())
    p.add_argument('--no-offset', action='store_true',
                   help='do not remove a constant power offset per log')
    p.add_argument('--max-nfev', type=integer(1, 100000), default=30, metavar='N',
                   help='most least-squares evaluations (default 30)')
    p.add_argument('--global-samples', type=integer(0, 100000), default=16, metavar='N',
                   help='parameter sets tried for the global start (default 16; 0 = off)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default identify/<unit>)')
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser('import-csv', help='convert a TSO CSV file to a bag')
    p.add_argument('csv', metavar='FILE')
    p.add_argument('--out', default='runs', metavar='DIR')
    p.add_argument('--edition', default=None, choices=available_editions())
    _add_csv_options(p)
    p.set_defaults(func=cmd_import_csv)

    p = sub.add_parser('export-csv', help='write bags as TSO CSV files (TSO file names)')
    p.add_argument('bags', nargs='+', metavar='BAG')
    p.add_argument('--out', default='csv', metavar='DIR')
    p.add_argument('--rate', type=number(0.0, 1000.0, low_open=True, unit=' Hz'), default=None,
                   metavar='HZ', help='downsample to this rate (default: every sample)')
    p.add_argument('--area', default='SE3', type=area,
                   help='bidding area in the file name (letters and digits)')
    p.set_defaults(func=cmd_export_csv)

    bag = sub.add_parser('bag', help='bag maintenance')
    bag_sub = bag.add_subparsers(dest='bag_command', required=True)
    p = bag_sub.add_parser('recover', help='repair bags cut short by a crash (summary, footer, '
                           'metadata.yaml) so that every MCAP tool opens them')
    p.add_argument('bags', nargs='+', metavar='PATH', help='bag directories or .mcap files')
    p.set_defaults(func=cmd_bag_recover)

    unit = sub.add_parser('unit', help='show a unit or its theoretical capacity')
    unit_sub = unit.add_subparsers(dest='unit_command', required=True, parser_class=_Parser)
    p = unit_sub.add_parser('show', help='print the resolved unit YAML')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=cmd_unit_show)
    p = unit_sub.add_parser('capacity', help='theoretical capacity dP_theo as JSON')
    p.add_argument('--product', required=True, choices=('fcr-n', 'fcr-d-up', 'fcr-d-down'))
    p.add_argument('--load', required=True, type=LOAD, metavar='Y0')
    p.add_argument('--droop', required=True, type=DROOP, metavar='EP')
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='FCR-N active beside FCR-D at this droop')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=cmd_unit_capacity)
    return parser


def main(argv=None):
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (2), or --help / --version (0)
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    try:
        return args.func(args)
    except ValueError as exc:  # InputError and the modules' own checks
        print(f'kaplan-fcr: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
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
        traceback.print_exc()
        print(f'kaplan-fcr: internal error (a bug, please report it): '
              f'{type(exc).__name__}: {_one_line(exc)}', file=sys.stderr)
        return EXIT_INCOMPLETE


def _one_line(exc):
    text = ' '.join(str(exc).split())
    return text if len(text) <= 500 else text[:497] + '...'


if __name__ == '__main__':
    sys.exit(main())
