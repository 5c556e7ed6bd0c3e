"""``kaplan-fcr bag``: bag maintenance (``bag recover``)."""

from ..errors import EXIT_OK


def configure(subparsers):
    """Add the ``bag`` parser and its subcommands."""
    bag = subparsers.add_parser('bag', help='bag maintenance')
    bag_sub = bag.add_subparsers(dest='bag_command', required=True)
    p = bag_sub.add_parser('recover', help='repair bags cut short by a crash (summary, footer, '
                           'metadata.yaml) so that every MCAP tool opens them')
    p.add_argument('bags', nargs='+', metavar='PATH', help='bag directories or .mcap files')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr bag SUBCOMMAND``; returns the exit code."""
    return SUBCOMMANDS[args.bag_command](args)


def recover(args):
    """``bag recover``: repair each bag and say what was done."""
    from ..bag.recover import recover_bag
    for path in args.bags:
        print(recover_bag(path).describe())
    return EXIT_OK


SUBCOMMANDS = {'recover': recover}
