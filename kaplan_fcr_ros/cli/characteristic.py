"""``kaplan-fcr characteristic``: a unit's characteristic from its index tests (a CSV of
scattered GV, blade angle and power points)."""

import json
from pathlib import Path

from ..errors import EXIT_OK
from ..paths import unique_dir
from .options import check_out_dir, number, slug, unit_from_args


def configure(subparsers):
    """Add the ``characteristic`` parser and its options."""
    p = subparsers.add_parser('characteristic',
                              help='build the characteristic from index-test points (CSV)')
    p.add_argument('file', metavar='FILE',
                   help='CSV with a header: gv_pu (or gv_pct), blade_pu (or blade_pct), '
                        'power_mw, optionally flow')
    p.add_argument('--unit', default=None, metavar='BASE',
                   help='the unit the characteristic is for (rated power, test head; '
                        'default: study unit)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a unit key')
    p.add_argument('--head', type=number(1e-3, 1e4), default=None, metavar='M',
                   help="the head the points were measured at (default: the unit's "
                        'unit.head_m)')
    p.add_argument('--max-gap', type=number(1e-3, 1.0), default=None, metavar='PU',
                   help='largest distance (pu of GV and blade) from a grid node inside the '
                        'data, or from the cam, to the nearest point (default 0.1)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default characteristic/<unit>)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr characteristic``; returns the exit code."""
    from ..model.index_tests import MAX_GAP, build, plot, read_points, save
    unit = unit_from_args(args)
    out = Path(args.out) if args.out else unique_dir('characteristic',
                                                     slug(unit.get('unit.name')))
    check_out_dir(out)
    points = read_points(args.file)
    head = args.head if args.head is not None else unit.get('unit.head_m')
    result = build(points, unit.get('unit.rated_power_mw'), head,
                   args.max_gap if args.max_gap is not None else MAX_GAP)
    out.mkdir(parents=True, exist_ok=True)
    npz = out / 'characteristic.npz'
    save(result, npz)
    plot(result, points, out / 'characteristic.png')
    fitted = unit.with_overrides({'unit.characteristic': str(npz.resolve())})
    unit_path = out / 'unit.yaml'
    unit_path.write_text(f'# {unit.source} with the characteristic rebuilt from '
                         f'{args.file} by kaplan-fcr characteristic.\n' + fitted.to_yaml())
    summary = {k: v for k, v in result.items()
               if k not in ('characteristic', 'P_ss', 'Q_ss', 'fitted_mw', 'residual_mw',
                            'flow_fitted')}
    summary.update(file=str(args.file), unit=str(unit.source), characteristic=str(npz),
                   unit_file=str(unit_path), flow=result['Q_ss'] is not None)
    (out / 'characteristic.json').write_text(json.dumps(summary, indent=1))
    g, d = result['degrees']
    print(f'{len(points)} points; polynomial of degree {g} in GV and {d} off the cam (5-fold '
          f'CV rms {result["cv_rms_mw"]:.3f} MW), residual rms {result["rms_residual_mw"]:.3f} '
          f'MW; {100 * result["extrapolated_fraction"]:.0f} % of the grid outside the points')
    print(f'characteristic: {npz}')
    print(f'unit: {unit_path}')
    print(f'plot: {out / "characteristic.png"}')
    return EXIT_OK
