"""``kaplan-fcr export-csv``: write bags as TSO CSV files (TSO file names)."""

from ..errors import EXIT_OK
from .options import area, check_out_dir, number


def configure(subparsers):
    """Add the ``export-csv`` parser and its options."""
    p = subparsers.add_parser('export-csv', help='write bags as TSO CSV files (TSO file names)')
    p.add_argument('bags', nargs='+', metavar='BAG')
    p.add_argument('--out', default='csv', metavar='DIR')
    p.add_argument('--rate', type=number(0.0, 1000.0, low_open=True, unit=' Hz'), default=None,
                   metavar='HZ', help='downsample to this rate (default: every sample)')
    p.add_argument('--area', default='SE3', type=area,
                   help='bidding area in the file name (letters and digits)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr export-csv``; returns the exit code."""
    from ..bag.tso_csv import export_bag
    from ..evaluation.recordings import expand
    check_out_dir(args.out)
    for bag in expand(args.bags):
        print(export_bag(bag, args.out, args.rate, args.area))
    return EXIT_OK
