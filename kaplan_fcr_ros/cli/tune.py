"""``kaplan-fcr tune``: optimise governor settings for the largest smallest margin."""

from pathlib import Path

from ..errors import EXIT_OK
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import (FME_HELP, T_FME, check_out_dir, evaluation_settings, integer, slug,
                      unit_from_args)


def configure(subparsers):
    """Add the ``tune`` parser and its options."""
    p = subparsers.add_parser('tune',
                              help='optimise governor settings for the largest smallest margin')
    p.add_argument('--unit', default=None, metavar='FILE', help='starting unit (default study)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--parameters', default=None, metavar='KEY[=LOW:HIGH],...',
                   help='unit keys to tune (default: K and T_feedback of both governor modes)')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default tune/<unit>)')
    p.add_argument('--seed', type=integer(0, 2**32 - 1), default=1)
    p.add_argument('--maxiter', type=integer(1, 10000), default=10, metavar='N',
                   help='generations of differential evolution (default 10)')
    p.add_argument('--popsize', type=integer(2, 1000), default=6, metavar='N',
                   help='sets per generation per parameter (default 6)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr tune``; returns the exit code."""
    from ..study.tune import parse_parameters, tune
    parameters = parse_parameters(args.parameters)
    unit = unit_from_args(args)
    out = Path(args.out) if args.out else unique_dir('tune', slug(unit.get('unit.name')))
    check_out_dir(out)
    document = tune(unit, args.programme, parameters, args.edition, evaluation_settings(args),
                    out, seed=args.seed, maxiter=args.maxiter, popsize=args.popsize)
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
