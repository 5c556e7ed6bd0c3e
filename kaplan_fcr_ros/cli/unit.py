"""``kaplan-fcr unit``: show a unit (``unit show``) or its theoretical capacity
(``unit capacity``)."""

import json
import sys

from ..errors import EXIT_OK
from .options import DROOP, LOAD, Parser, unit_from_args


def configure(subparsers):
    """Add the ``unit`` parser and its subcommands."""
    unit = subparsers.add_parser('unit', help='show a unit or its theoretical capacity')
    unit_sub = unit.add_subparsers(dest='unit_command', required=True, parser_class=Parser)
    p = unit_sub.add_parser('show', help='print the resolved unit YAML')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=execute)
    p = unit_sub.add_parser('capacity', help='theoretical capacity dP_theo as JSON')
    p.add_argument('--product', required=True, choices=('fcr-n', 'fcr-d-up', 'fcr-d-down'))
    p.add_argument('--load', required=True, type=LOAD, metavar='Y0')
    p.add_argument('--droop', required=True, type=DROOP, metavar='EP')
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='FCR-N active beside FCR-D at this droop')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr unit SUBCOMMAND``; returns the exit code."""
    return SUBCOMMANDS[args.unit_command](args)


def show(args):
    """``unit show``: the resolved unit YAML on stdout."""
    sys.stdout.write(unit_from_args(args).to_yaml())
    return EXIT_OK


def capacity(args):
    """``unit capacity``: dP_theo of a product at an operating point, as one JSON line."""
    from ..model.unit import UnitModel
    model = UnitModel(unit_from_args(args))
    mw = model.capacity_mw(args.product, args.load, args.droop, args.fcr_n_droop or 0.0)
    print(json.dumps({'product': args.product, 'load_gv': args.load, 'droop': args.droop,
                      'fcr_n_droop': args.fcr_n_droop, 'capacity_mw': round(mw, 6)}))
    return EXIT_OK


SUBCOMMANDS = {'show': show, 'capacity': capacity}
