"""``kaplan-fcr prequal``: run, score and report a whole programme."""

import json
import sys
from pathlib import Path

from ..core.status import prequal_exit_code
from ..errors import EXIT_INCOMPLETE, InputError
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import (FME_HELP, SECONDS, T_FME, add_graph_options, add_strict,
                      check_out_dir, evaluation_settings, integer, slug, unit_from_args)


def configure(subparsers):
    """Add the ``prequal`` parser and its options."""
    p = subparsers.add_parser('prequal', help='run, score and report a whole programme')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default prequal/<unit>_<edition>)')
    p.add_argument('--workers', type=integer(1, 64), default=2,
                   help='processes writing bags (default 2)')
    p.add_argument('--measured', default=None, metavar='RESULTS.json',
                   help='results scored from the real unit (score --json): the report '
                        'compares them with this prediction')
    add_strict(p, 'exit 1 when a product does not prequalify')
    graph = p.add_argument_group(
        'the programme against the governor under test (on the node graph, one run after '
        'another; docs/governor.md)')
    add_graph_options(graph, plc=True)
    graph.add_argument('--on-graph', action='store_true',
                       help='run on the node graph with the built-in governor (implied by '
                       '--governor external or modbus)')
    graph.add_argument('--tests', default=None, metavar='IDS',
                       help="run only these tests of the programme (its ids, comma-separated: "
                       "'1,5-14')")
    graph.add_argument('--stop', type=SECONDS, default=None, metavar='S',
                       help='cut every test signal after S seconds (a dry run)')
    graph.add_argument('--resume', action='store_true',
                       help='continue the runs of the same command in --out after the last '
                       'complete one')
    p.set_defaults(func=execute)


def on_graph(args):
    """Whether ``prequal`` runs on the node graph (against the governor under test); the
    graph-only options are refused without it."""
    graph = args.governor != 'builtin' or args.on_graph
    if not graph:
        given = [flag for flag, value in (('--tests', args.tests), ('--stop', args.stop),
                                          ('--settle', args.settle is not None),
                                          ('--resume', args.resume),
                                          ('--mode realtime', args.mode == 'realtime'),
                                          ('--layout multi', args.layout == 'multi'))
                 if value]
        if given:
            raise InputError(f'prequal {" ".join(given)}: applies to a programme on the node '
                             'graph; add --governor external|modbus (your governor) or '
                             '--on-graph (the built-in one)')
    return graph


def _run_on_graph(args, unit, out):
    from ..ros.launcher import LaunchOptions
    from ..ros.programme import DEFAULT_SETTLE_S, run_on_graph
    from .launch import plc_options
    options = LaunchOptions(
        mode=args.mode, layout=args.layout, governor=args.governor, namespace=args.namespace,
        domain_id=args.domain_id, watchdog_s=args.watchdog, start_timeout_s=args.start_timeout,
        network_interface=args.network_interface, governor_timeout_s=args.governor_timeout,
        **{key: value for key, value in plc_options(args).items()})
    settle = args.settle if args.settle is not None else \
        (DEFAULT_SETTLE_S if args.governor != 'builtin' else 0.0)
    return run_on_graph(args.programme, unit, args.edition, out, evaluation_settings(args),
                        options, tests=args.tests, stop_s=args.stop, resume=args.resume,
                        t_fme_s=args.t_fme if args.t_fme is not None else 1.0,
                        settle_s=settle)


def execute(args):
    """Run ``kaplan-fcr prequal``; returns the exit code."""
    from ..prequal.programme import run_programme
    if getattr(args, 'measured', None):
        from ..identify.compare import load_measured
        load_measured(args.measured)  # a bad file is an input error before anything runs
    unit = unit_from_args(args)
    graph = on_graph(args)
    if graph and args.resume and not args.out:
        raise InputError('prequal --resume: expected --out DIR, the folder of the runs to '
                         'continue')
    out = Path(args.out) if args.out else unique_dir('prequal', slug(
        f'{unit.get("unit.name")}_{args.edition}'))
    if not (graph and args.resume):
        check_out_dir(out)
    from ..prequal.programme import ReportInterrupted
    from ..ros.programme import ProgrammeAborted
    try:
        if graph:
            document, scored, groups = _run_on_graph(args, unit, out)
        else:
            document, scored, groups = run_programme(args.programme, unit, args.edition, out,
                                                     evaluation_settings(args),
                                                     workers=args.workers, report=True)
    except ProgrammeAborted as exc:  # a run could not start: the rest would not either
        print(f'kaplan-fcr: prequal: incomplete: {exc}', file=sys.stderr)
        return EXIT_INCOMPLETE
    except ReportInterrupted:
        print(f'prequal: report interrupted; {out / "results.json"} is complete, the report '
              f'in {out / "report"} is not')
        print('kaplan-fcr: prequal: incomplete (interrupted while drawing the report)',
              file=sys.stderr)
        return EXIT_INCOMPLETE
    except KeyboardInterrupt:
        print(f'prequal: incomplete (interrupted); what {out} holds is kept'
              + ('; continue with the same command and --resume' if graph else ''))
        if not (out / 'results.json').exists():
            from ..core.status import incomplete_document
            from ..output_files import write_atomic
            out.mkdir(parents=True, exist_ok=True)
            write_atomic(out / 'results.json',
                         json.dumps(incomplete_document(args.edition, 'interrupted'), indent=1))
        print('kaplan-fcr: prequal: incomplete (interrupted)', file=sys.stderr)
        return EXIT_INCOMPLETE
    report = out / 'report.html'
    if getattr(args, 'measured', None):
        from ..identify.compare import add_to_report
        comparison = add_to_report(out, document, args.measured)
        print(f'model against measured ({args.measured}): agree on {comparison["agree"]} of '
              f'{comparison["compared"]} requirements; differ: '
              f'{", ".join(comparison["differ"]) or "none"}')
        for row in comparison.get('products', []):
            if row['agree'] is not None:
                print(f'  {row["product"]}: model {row["predicted"]}, measured '
                      f'{row["measured"]}' + ('' if row['agree'] else ' (verdicts differ)'))
    from ..core.diagnosis import summary_lines
    for line in summary_lines(document):
        print(line)
    print(f'{len(document["tests"])} results in {document["timing_s"]["total"]:.0f} s')
    print(f'results: {out / "results.json"}')
    print(f'report: {report}')
    return prequal_exit_code(document, args.strict)
