"""``kaplan-fcr soft-plc``: a soft governor PLC (Modbus TCP server, PI-droop, 100 Hz scan)."""

import sys

from ..errors import EXIT_OK
from .options import DROOP, LOAD, SECONDS


def configure(subparsers):
    """Add the ``soft-plc`` parser and its options."""
    p = subparsers.add_parser('soft-plc', help='serve a soft governor PLC over Modbus TCP '
                              '(for --governor modbus without hardware)')
    p.add_argument('--map', default=None, metavar='FILE',
                   help='register map (default: the shipped config/plc/example_map.yaml)')
    p.add_argument('--host', default='127.0.0.1', metavar='ADDR',
                   help='address to listen on (this machine only unless given)')
    p.add_argument('--port', type=int, default=None, metavar='N',
                   help="TCP port (default: the map's port)")
    p.add_argument('--load', type=LOAD, default=0.6, metavar='Y0',
                   help='GV opening until the bench writes load_gv (pu)')
    p.add_argument('--droop', type=DROOP, default=0.04, metavar='EP',
                   help='FCR-N droop until the bench writes droop (pu)')
    p.add_argument('--gain', type=float, default=0.25, metavar='K',
                   help='PI gain K (the study unit\'s stability tuning)')
    p.add_argument('--feedback-time', type=SECONDS, default=31.0, metavar='S',
                   help='PI T_feedback (s)')
    p.add_argument('--duration', type=SECONDS, default=None, metavar='S',
                   help='stop after this long (default: until Ctrl-C or SIGTERM)')
    p.set_defaults(func=execute)


def execute(args):
    """Run ``kaplan-fcr soft-plc``; returns the exit code."""
    import signal

    from ..plc.regmap import load_map
    from ..plc.softplc import SoftPlc, serve
    from ..unit_config import PACKAGE_ROOT
    args.map = args.map or str(PACKAGE_ROOT / 'config' / 'plc' / 'example_map.yaml')
    regmap = load_map(args.map)
    plc = SoftPlc(regmap, args.load, args.droop, args.gain, args.feedback_time)
    port = args.port or regmap.port

    def ready():
        print(f'soft PLC: {args.map} on {args.host}:{port} (unit {regmap.unit_id}); FCR-N '
              f'PI-droop K {args.gain:g}, T_feedback {args.feedback_time:g} s, load '
              f'{args.load:g} pu and droop {args.droop:g} until the bench writes them; scan '
              f'{plc.scan_s * 1000:g} ms', flush=True)

    def stop(_signum, _frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, stop)
    try:
        serve(plc, args.host, port, ready, args.duration)
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f'kaplan-fcr: soft-plc: {exc}', file=sys.stderr)
        return 2
    print(f'soft PLC: {plc.scans} scans, {plc.late_scans} more than one scan late (worst '
          f'{plc.max_lateness_s * 1000:.1f} ms), {plc.requests} requests served', flush=True)
    return EXIT_OK
