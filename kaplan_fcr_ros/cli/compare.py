"""``kaplan-fcr compare``: run tuning cases side by side (margins per requirement)."""

from pathlib import Path

from ..errors import EXIT_OK
from ..paths import unique_dir
from ..signals.editions import DEFAULT_EDITION, available_editions
from .options import FME_HELP, T_FME, check_out_dir, evaluation_settings, slug


def configure(subparsers):
    """Add the ``compare`` parser and its options."""
    p = subparsers.add_parser('compare',
                              help='run tuning cases side by side (margins per requirement)')
    p.add_argument('cases', nargs='+', metavar='CASE',
                   help='a shipped case (base, t1, t2, t3: the study\'s tunings) or a unit file')
    p.add_argument('--programme', default=None, metavar='FILE',
                   help='programme YAML (default config/programmes/study.yaml)')
    p.add_argument('--edition', default=DEFAULT_EDITION, choices=available_editions())
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.add_argument('--out', default=None, metavar='DIR',
                   help='output folder (default compare/<cases>)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr compare``; returns the exit code."""
    from ..study.compare import compare_cases, format_table, resolve_case
    cases = [resolve_case(c) for c in args.cases]  # bad cases are input errors up front
    out = Path(args.out) if args.out else unique_dir('compare', slug('_'.join(
        label for label, _u in cases)))
    check_out_dir(out)
    result = compare_cases([label for label, _u in cases], args.programme, args.edition,
                           evaluation_settings(args), out, units=[u for _l, u in cases])
    print(format_table(result['rows'], result['labels']))
    for path in result['files']:
        print(f'wrote {path}')
    return EXIT_OK
