"""``kaplan-fcr identify``: fit unit parameters to recorded tests (bags, CSVs)."""

from pathlib import Path

from ..errors import EXIT_OK
from ..paths import unique_dir
from ..signals.editions import available_editions
from .options import DROOP, LOAD, check_out_dir, integer, slug, unit_from_args


def configure(subparsers):
    """Add the ``identify`` parser and its options."""
    p = subparsers.add_parser('identify',
                              help='fit unit parameters to recorded tests (bags, CSVs)')
    p.add_argument('paths', nargs='*', metavar='PATH',
                   help='bags, TSO CSV files, or folders of them (steps, ramps, sines)')
    p.add_argument('--report', default=None, metavar='FILE',
                   help='fit to a test report instead of logs: a results JSON (prequal, score '
                        '--json) or a CSV of per-test quantities (docs/identify.md)')
    p.add_argument('--manifest', default=None, metavar='FILE',
                   help='a campaign manifest (as for score): file, test, initial_gv, droop '
                        'per log')
    p.add_argument('--unit', default=None, metavar='BASE',
                   help='the unit the fit starts from (default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a start value')
    p.add_argument('--fit', default=None, metavar='KEY,...',
                   help='dotted unit keys to fit (default: servo time constants, delays, dead '
                        'bands and backlash, water and compensation time constants)')
    p.add_argument('--droop', type=DROOP, action='append', default=None, metavar='EP',
                   help="the CSVs' tested droop in pu: once for all PATHs or once per PATH, "
                        'in order (bags say theirs)')
    p.add_argument('--fcr-n-droop', type=DROOP, default=None, metavar='EP',
                   help='FCR-N droop beside FCR-D in combination ramp CSVs')
    p.add_argument('--load', type=LOAD, default=None, metavar='Y0',
                   help='load setpoint (default: from ContSetP / GuideVane, or the bag)')
    p.add_argument('--test', default=None, help='the test a CSV holds (default: its name)')
    p.add_argument('--edition', default=None, choices=available_editions())
    p.add_argument('--no-offset', action='store_true',
                   help='do not remove a constant power offset per log')
    p.add_argument('--no-positions', action='store_true',
                   help='fit the power only: leave the GuideVane and BladeAng columns (a '
                        "bag's GV and runner positions) out")
    p.add_argument('--profile-points', type=integer(0, 1000), default=10, metavar='N',
                   help='profile points per parameter for the intervals (default 10; 0 = '
                        'intervals from the Jacobian only)')
    p.add_argument('--max-nfev', type=integer(1, 100000), default=30, metavar='N',
                   help='most least-squares evaluations (default 30)')
    p.add_argument('--global-samples', type=integer(0, 100000), default=16, metavar='N',
                   help='parameter sets tried for the global start (default 16; 0 = off)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default identify/<unit>)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr identify``; returns the exit code."""
    from ..identify import identify
    unit = unit_from_args(args)
    keys = [k for k in args.fit.split(',') if k.strip()] if args.fit else None
    out = Path(args.out) if args.out else unique_dir('identify', slug(unit.get('unit.name')))
    check_out_dir(out)
    if args.report:
        return _report(args, unit, keys, out)
    result, (unit_path, json_path, html_path) = identify(
        args.paths, unit, keys, out, droop=args.droop, fcr_n_droop=args.fcr_n_droop,
        load=args.load, test=args.test, edition=args.edition, offset=not args.no_offset,
        max_nfev=args.max_nfev, global_samples=args.global_samples, manifest=args.manifest,
        positions=not args.no_positions, profile_points=args.profile_points)
    _print_parameters(result)
    for t in result['tests']:
        ratios = ', '.join(f'{name} {c["ratio"]:.2f}' for name, c in t['check'].items())
        print(f'{t["name"]}: {t["test"]}, rms error {t["rms_start_mw"]:.3f} -> '
              f'{t["rms_mw"]:.3f} MW (noise {t["noise_mw"]:.3f} MW); residual / noise: '
              f'{ratios}')
    print(result['model_check']['text'])
    print(f'{result["simulate_calls"]} simulations in {result["timing_s"]["total"]:.0f} s')
    print(f'unit: {unit_path}')
    print(f'results: {json_path}')
    print(f'report: {html_path}')
    return EXIT_OK


def _print_parameters(result):
    """One line per fitted parameter: value, interval, determined or why not."""
    for key, p in result['parameters'].items():
        state = 'determined' if p['determined'] else f'NOT determined ({p["value_rule"]})'
        print(f'{key:<40} {p["value"]:>10.4g} {p["unit"]:<3} CI '
              f'[{p["ci"][0]:.4g}, {p["ci"][1]:.4g}]  {state}')
        if p.get('reason'):
            print(f'    why: {p["reason"]}')


def _report(args, unit, keys, out):
    """``identify --report FILE``."""
    from ..errors import InputError
    from ..identify import identify_report
    if args.paths or args.manifest:
        raise InputError('--report: fits to a test report alone; expected no PATH and no '
                         '--manifest with it')
    result, (unit_path, json_path, html_path) = identify_report(
        args.report, unit, keys, out, edition=args.edition, max_nfev=args.max_nfev,
        global_samples=args.global_samples, profile_points=args.profile_points)
    _print_parameters(result)
    inside = sum(q['within_uncertainty'] for q in result['quantities'])
    print(f'{inside} of {len(result["quantities"])} quantities within their uncertainty')
    print(result['model_check']['text'])
    if result.get('comparison'):
        c = result['comparison']
        print(f'predicted verdicts agree with the report on {c["agree"]} of {c["compared"]} '
              'requirements' + (f'; differ: {", ".join(c["differ"])}' if c['differ'] else ''))
    print(f'unit: {unit_path}')
    print(f'results: {json_path}')
    print(f'report: {html_path}')
    return EXIT_OK
