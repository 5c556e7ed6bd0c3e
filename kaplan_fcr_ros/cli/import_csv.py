"""``kaplan-fcr import-csv``: convert a TSO CSV file to a bag."""

from pathlib import Path

from ..errors import EXIT_OK
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import add_csv_options, check_out_dir, csv_read_options, slug


def configure(subparsers):
    """Add the ``import-csv`` parser and its options."""
    p = subparsers.add_parser('import-csv', help='convert a TSO CSV file to a bag')
    p.add_argument('csv', metavar='FILE')
    p.add_argument('--out', default='runs', metavar='DIR')
    p.add_argument('--edition', default=None, choices=available_editions())
    add_csv_options(p)
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr import-csv``; returns the exit code."""
    from ..evaluation.recordings import import_csv
    check_out_dir(args.out)
    path = unique_dir(args.out, slug(Path(args.csv).stem) or 'csv')
    import_csv(args.csv, path, test=args.test, capacity_mw=args.capacity,
               period_s=args.period, fcr_n_capacity_mw=args.fcr_n_capacity,
               edition=args.edition or DEFAULT_EDITION, **csv_read_options(args))
    print(f'bag: {path}')
    return EXIT_OK
