"""``kaplan-fcr check-governor``: a conformance sequence against a governor on the graph."""

from ..errors import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_OK
from .options import DOMAIN_ID, SECONDS, add_strict, namespace, number


def configure(subparsers):
    """Add the ``check-governor`` parser and its options."""
    p = subparsers.add_parser('check-governor',
                              help='run a conformance sequence against the governor on the '
                                   'graph')
    p.add_argument('--namespace', default='', type=namespace)
    p.add_argument('--domain-id', type=DOMAIN_ID, default=None)
    p.add_argument('--timeout', type=SECONDS, default=10.0, metavar='S',
                   help='how long to wait for a governor to appear')
    p.add_argument('--droop', type=number(0.0, 1.0, low_open=True, unit=' pu'), default=None,
                   metavar='PU', help="the governor's configured droop: the measured static "
                   'droop must match it within 5 %%')
    p.add_argument('--hold-max', type=SECONDS, default=300.0, metavar='S',
                   help='longest hold at 49.9 and at 50.1 Hz waiting for the setpoint to '
                   'settle (default 300 s of sim time)')
    add_strict(p, 'exit 1 when the governor does not conform')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr check-governor``; returns the exit code."""
    from ..ros.check import check_governor
    problems, stats = check_governor(args.namespace, args.domain_id, args.timeout,
                                     droop=args.droop, hold_max_s=args.hold_max)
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
    print('governor conforms: one finite setpoint in [0, 1] per frequency message, '
          'rising when frequency falls; left in the steady state it started from')
    return EXIT_OK
