"""``kaplan-fcr check-governor``: a conformance sequence against a governor on the graph."""

from ..errors import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_OK
from .options import DOMAIN_ID, LOAD, SECONDS, add_strict, namespace, number


def _products(text):
    return tuple(p.strip() for p in text.split(',') if p.strip())


def configure(subparsers):
    """Add the ``check-governor`` parser and its options."""
    p = subparsers.add_parser('check-governor',
                              help='run a conformance test of the governor contract against '
                                   'the governor on the graph')
    p.add_argument('--namespace', default='', type=namespace)
    p.add_argument('--domain-id', type=DOMAIN_ID, default=None)
    p.add_argument('--timeout', type=SECONDS, default=10.0, metavar='S',
                   help='how long to wait for a governor to appear')
    p.add_argument('--products', type=_products, default=('fcr-n',), metavar='LIST',
                   help='the products to check, in order: fcr-n, fcr-d-up, fcr-d-down, comma '
                   'separated (default fcr-n); each is a phase opened by its operating point')
    p.add_argument('--load', type=LOAD, default=0.6, metavar='Y0',
                   help='the initial GV opening handed in run/operating_point (pu, default 0.6)')
    p.add_argument('--droop', type=number(0.0, 1.0, low_open=True, unit=' pu'), default=None,
                   metavar='PU', help='the FCR-N droop handed in run/operating_point (default '
                   '0.04); when given, the measured static droop must match it within 5 %%')
    p.add_argument('--fcr-d-droop', type=number(0.0, 1.0, low_open=True, unit=' pu'),
                   default=None, metavar='PU', help='the FCR-D droop handed (default 0.08); '
                   'when given, the measured FCR-D static droop must match it within 5 %%')
    p.add_argument('--max-dead-band', type=number(0.0, 0.01, unit=' Hz'), default=0.005,
                   metavar='HZ', help='the largest FCR-N dead band accepted (default 0.005 Hz, '
                   'half the 10 mHz probe)')
    p.add_argument('--hold-max', type=SECONDS, default=300.0, metavar='S',
                   help='longest hold at 49.9 and at 50.1 Hz waiting for the setpoint to '
                   'settle (default 300 s of sim time)')
    add_strict(p, 'exit 1 when the governor does not conform')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr check-governor``; returns the exit code."""
    from ..ros.check import check_governor
    problems, stats = check_governor(args.namespace, args.domain_id, args.timeout,
                                     droop=args.droop, hold_max_s=args.hold_max,
                                     load=args.load, products=args.products,
                                     fcr_d_droop=args.fcr_d_droop,
                                     max_dead_band_hz=args.max_dead_band)
    for key, value in stats.items():
        if key == 'saturated':
            print(f'saturated: {"yes" if value else "no"}')
            for note in value:
                print(f'  saturated: {note}')
            continue
        print(f'{key}: {value:.4g}' if isinstance(value, float) else f'{key}: {value}')
    if problems:
        for problem in problems:
            print(f'FAIL: {problem}')
        if not stats:  # no governor to check: nothing could be judged
            print('governor check: not evaluable (no governor answered)')
            return EXIT_INCOMPLETE
        print('governor does not conform')
        return EXIT_FAILED if args.strict else EXIT_OK
    print(f'governor conforms ({", ".join(args.products)}): one finite setpoint in [0, 1] per '
          'frequency message, rising when frequency falls, at the static droop and thresholds '
          'of each product; left in the steady state it started from')
    return EXIT_OK
