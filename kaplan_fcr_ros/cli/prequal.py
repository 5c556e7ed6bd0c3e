"""``kaplan-fcr prequal``: run, score and report a whole programme."""

import json
import sys
from pathlib import Path

from ..core.status import prequal_exit_code
from ..errors import EXIT_INCOMPLETE
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import (T_FME, add_strict, check_out_dir, evaluation_settings, integer, slug,
                      unit_from_args)


def configure(subparsers):
    """Add the ``prequal`` parser and its options."""
    p = subparsers.add_parser('prequal', help='run, score and report a whole programme')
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
    add_strict(p, 'exit 1 when a product does not prequalify')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr prequal``; returns the exit code."""
    from ..prequal.programme import run_programme
    if getattr(args, 'measured', None):
        from ..identify.compare import load_measured
        load_measured(args.measured)  # a bad file is an input error before anything runs
    unit = unit_from_args(args)
    out = Path(args.out) if args.out else unique_dir('prequal', slug(
        f'{unit.get("unit.name")}_{args.edition}'))
    check_out_dir(out)
    from ..prequal.programme import ReportInterrupted
    try:
        document, scored, groups = run_programme(args.programme, unit, args.edition, out,
                                                 evaluation_settings(args),
                                                 workers=args.workers, report=True)
    except ReportInterrupted:
        print(f'prequal: report interrupted; {out / "results.json"} is complete, the report '
              f'in {out / "report"} is not')
        print('kaplan-fcr: prequal: incomplete (interrupted while drawing the report)',
              file=sys.stderr)
        return EXIT_INCOMPLETE
    except KeyboardInterrupt:
        print(f'prequal: incomplete (interrupted); what {out} holds is kept')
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
