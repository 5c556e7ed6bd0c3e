"""``kaplan-fcr sweep``: run and score a grid or a sample of unit parameter sets."""

import sys
from pathlib import Path

from ..errors import EXIT_INCOMPLETE, EXIT_OK
from .options import integer


def configure(subparsers):
    """Add the ``sweep`` parser and its options."""
    p = subparsers.add_parser('sweep', help='run and score a grid or a sample of unit parameter '
                              'sets (one table row per set)')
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
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr sweep``; returns the exit code."""
    from ..study.spec import load_spec
    from ..study.sweep import run_sweep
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
    from ..output_files import writing
    from ..study.report import write_study_report
    with writing(None, f'the table is written ({outcome.table}), its report is not',
                 'free space (or raise the file size limit) and run the same command with '
                 '--resume (nothing is run again, the report is made anew)'):
        report = write_study_report(out)
    print(f'report: {report}')
    return EXIT_OK
