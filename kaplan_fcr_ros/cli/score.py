"""
``kaplan-fcr score``: score recorded runs (bags) or TSO CSV files.

Bags and CSVs named alone are scored one by one (a sine set as one); a field campaign
(``--manifest``, or ``--unit``/``--set``/``--droop``/``--out``) becomes one results document
with a summary and an HTML report.
"""

import json
from pathlib import Path

from ..core.status import document_exit_code, exit_code, with_status
from ..errors import InputError
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import (FME_HELP, T_FME, add_csv_options, add_strict, check_out_dir,
                      check_out_file, csv_read_options, edition_arg, evaluation_settings, slug,
                      unit_from_args, write_json)
from .output import print_result


def configure(subparsers):
    """Add the ``score`` parser and its options."""
    p = subparsers.add_parser('score', help='score recorded runs (bags) or TSO CSV files')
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
    p.add_argument('--edition', default=None, type=edition_arg, metavar='EDITION',
                   help=f"requirements edition: {', '.join(available_editions())} or an "
                        "edition YAML file (default: the bag's, or 2025)")
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.add_argument('--fme-in-loop', action='store_true',
                   help='the test signal went through the frequency measurement equipment: '
                        'no F_FME correction of sine results (field tests injecting at the '
                        'FME input)')
    add_csv_options(p)
    add_strict(p)
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr score``; returns the exit code."""
    if args.manifest or args.unit or args.set or args.droop is not None or args.out:
        return execute_campaign(args)
    if not args.paths:
        raise InputError('score: name bags or CSV files, or give --manifest FILE')
    from ..core.document import score_recordings
    from ..core.recording import Recording
    from ..evaluation.recordings import expand
    check_out_file(args.json)
    options = {'test': args.test, 'capacity_mw': args.capacity, 'period_s': args.period,
               'fcr_n_capacity_mw': args.fcr_n_capacity,
               'edition': args.edition or DEFAULT_EDITION,
               **csv_read_options(args)}
    recordings = [Recording.from_file(path, **options) for path in expand(args.paths)]
    singles, sets, _members = score_recordings(recordings, evaluation_settings(args),
                                               args.edition, lone_periods_as_runs=True)
    out = [with_status(r.to_dict()) for r in singles + sets]
    for test in out:
        print_result(test)
    if args.json:
        write_json(args.json, out)
    return exit_code(out, args.strict)


def execute_campaign(args):
    """Score a field campaign (manifest and/or paths) into one results document and report."""
    from ..prequal.campaign import entries_from_paths, load_manifest, score_campaign
    from ..core.diagnosis import summary_lines
    from ..prequal.report import write_report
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
    unit = unit_from_args(args) if (args.unit or args.set) else None
    document, figures, groups = score_campaign(
        entries, name, unit, args.edition or DEFAULT_EDITION, evaluation_settings(args),
        manifest=args.manifest, test=args.test, period=args.period, capacity=args.capacity,
        fcr_n_capacity=args.fcr_n_capacity, droop=args.droop, fcr_n_droop=args.fcr_n_droop,
        **csv_read_options(args))
    for test in document['tests']:
        print_result(test)
        source = test.get('capacity_source')
        if source:
            print(f'  dP_theo {test["capacity_mw"]} MW: {source["text"]}')
    for line in summary_lines(document, sines=False):
        print(line)
    if args.json:
        write_json(args.json, document['tests'])
    out = Path(args.out) if args.out else (
        unique_dir('campaign', slug(name)) if args.manifest else None)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'results.json').write_text(json.dumps(document, indent=1))
        report = write_report(document, figures, groups, out)
        print(f'results: {out / "results.json"}')
        print(f'report: {report}')
    return document_exit_code(document, args.strict)
