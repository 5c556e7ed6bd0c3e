"""``kaplan-fcr plc check``: every entry of a register map read or written once on the PLC."""

import sys

from ..errors import EXIT_INCOMPLETE, EXIT_OK
from .options import DROOP, LOAD, SECONDS


def configure(subparsers):
    """Add the ``plc`` parser and its ``check`` command."""
    p = subparsers.add_parser('plc', help='a governor PLC over Modbus TCP: check its map')
    commands = p.add_subparsers(dest='plc_command', required=True, metavar='COMMAND')
    check = commands.add_parser(
        'check', help='read or write every entry of the register map once (the remote-mode '
        'handshake where mapped, the set-up, then one tick at 50 Hz, then the release), naming '
        'the first that fails')
    check.add_argument('--map', required=True, metavar='FILE', help='the register map')
    check.add_argument('--plc-host', default='127.0.0.1', metavar='ADDR')
    check.add_argument('--plc-port', type=int, default=None, metavar='N',
                       help="the PLC's Modbus TCP port (default: the map's)")
    check.add_argument('--timeout', type=SECONDS, default=0.1, metavar='S',
                       help='timeout of each request (default 0.1 s, as the bridge\'s)')
    check.add_argument('--load', type=LOAD, default=0.6, metavar='Y0',
                       help='the set-up\'s initial GV opening written (pu)')
    check.add_argument('--droop', type=DROOP, default=0.04, metavar='EP',
                       help='the set-up\'s FCR-N droop written (pu)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr plc check``; returns the exit code (3 when the PLC fails it)."""
    from ..plc.link import PlcError, check_plc
    from ..plc.regmap import load_map
    regmap = load_map(args.map)
    op = {'initial_gv': args.load, 'droop': args.droop, 'droops': {'fcr-n': args.droop},
          'fcr_n': True, 'fcr_d': False}
    port = args.plc_port or regmap.port
    try:
        name, done = check_plc(regmap, args.plc_host, port, args.timeout, op)
    except PlcError as exc:
        print(f'kaplan-fcr: plc check: {exc}', file=sys.stderr)
        return EXIT_INCOMPLETE
    for what, took in done:
        print(f'{name}: {what}: ok, {took * 1000:.2f} ms')
    print(f'{name}: every entry of {args.map} answered ({len(done)} steps)')
    return EXIT_OK
