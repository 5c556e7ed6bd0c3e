"""
The ``kaplan-fcr`` command line.

``run`` simulates one test in-process and records it; ``unit`` shows a unit and its
theoretical capacities. Later subcommands (score, prequal, launch) build on the same pieces.
"""

import argparse
import json
import re
import sys
import time
from pathlib import Path

from . import __version__
from .signals.editions import DEFAULT_EDITION, available_editions
from .unit_config import UnitConfig, parse_set


def _unit(args):
    unit = UnitConfig.load(args.unit)
    overrides = parse_set(getattr(args, 'set', None))
    return unit.with_overrides(overrides) if overrides else unit


def _slug(text):
    return re.sub(r'[^A-Za-z0-9.]+', '_', text).strip('_')


def unique_dir(parent, name):
    """A path ``parent/name`` that does not exist yet (``_2``, ``_3``... appended if needed)."""
    parent = Path(parent)
    candidate = parent / name
    i = 2
    while candidate.exists():
        candidate = parent / f'{name}_{i}'
        i += 1
    return candidate


def bag_name(unit, test, op):
    droop = op.fcr_n_droop if test.product == 'fcr-n' and test.kind != 'ramp' else op.fcr_d_droop
    name = f'{unit.get("unit.name")}_{test.name if test.kind != "replay" else "replay"}'
    return _slug(f'{name}_Y{op.load_gv:g}_Ep{droop:g}')


def _add_test_options(p):
    p.add_argument('test', help='fcr-n-step, fcr-d-up-ramp, fcr-d-down-ramp, fcr-n-sine:PERIOD, '
                                'fcr-d-up-sine:PERIOD, fcr-d-down-sine:PERIOD or replay:PATH')
    p.add_argument('--load', type=float, default=0.6, metavar='Y0',
                   help='load setpoint as GV opening (pu), default 0.6')
    p.add_argument('--droop', type=float, default=0.04, metavar='EP',
                   help="the tested product's droop in pu (0.04 = 4 %%), default 0.04")
    p.add_argument('--fcr-n-droop', type=float, default=None, metavar='EP',
                   help='enable FCR-N beside FCR-D at this droop (the combination tests)')
    p.add_argument('--endurance', action='store_true',
                   help='the endurance variant (15 min FCR-N holds, 900 s FCR-D hold)')
    p.add_argument('--unit', default=None, metavar='FILE', help='unit YAML (default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a dotted unit key, e.g. waterway.water_time_constant_s=0.8')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions(),
                   help=f'requirements edition (default {DEFAULT_EDITION})')
    p.add_argument('--out', default='runs', metavar='DIR', help='where bags go (default runs/)')


def cmd_run(args):
    from .bag.writer import write_run
    from .sim.runner import make_request, simulate
    unit = _unit(args)
    request = make_request(args.test, args.load, args.droop, args.fcr_n_droop, unit,
                           args.edition, args.endurance)
    started = time.monotonic()
    result = simulate(request, label=request.test.name)[0]
    path = unique_dir(args.out, bag_name(unit, request.test, request.op))
    write_run(path, result)
    elapsed = time.monotonic() - started
    print(f'{request.test.name}: {result.t[-1] + 0.01:.0f} s simulated in {elapsed:.1f} s, '
          f'dP_theo {result.metadata["capacity_mw"]:.3f} MW')
    print(f'bag: {path}')
    return 0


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
    parser = argparse.ArgumentParser(
        prog='kaplan-fcr', description='Nordic FCR prequalification test bench for a '
        'simulated Kaplan unit.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('run', help='simulate one test in-process and record it to a bag')
    _add_test_options(p)
    p.set_defaults(func=cmd_run)

    unit = sub.add_parser('unit', help='show a unit or its theoretical capacity')
    unit_sub = unit.add_subparsers(dest='unit_command', required=True)
    p = unit_sub.add_parser('show', help='print the resolved unit YAML')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=cmd_unit_show)
    p = unit_sub.add_parser('capacity', help='theoretical capacity dP_theo as JSON')
    p.add_argument('--product', required=True, choices=('fcr-n', 'fcr-d-up', 'fcr-d-down'))
    p.add_argument('--load', required=True, type=float, metavar='Y0')
    p.add_argument('--droop', required=True, type=float, metavar='EP')
    p.add_argument('--fcr-n-droop', type=float, default=None, metavar='EP',
                   help='FCR-N active beside FCR-D at this droop')
    p.add_argument('--unit', default=None, metavar='FILE')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.set_defaults(func=cmd_unit_capacity)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f'kaplan-fcr: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('kaplan-fcr: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
