"""``kaplan-fcr layout`` and ``kaplan-fcr serve``: the Foxglove live view's layout, and a
recorded bag played to the same view (docs/live_view.md)."""

import threading

from ..errors import EXIT_INCOMPLETE, EXIT_OK
from ..live import DEFAULT_HOST, DEFAULT_PORT
from ..signals.editions import DEFAULT_EDITION, available_editions
from .launch import live_port
from .options import check_out_dir, number


def configure(subparsers):
    """Add the ``layout`` and ``serve`` parsers."""
    p = subparsers.add_parser('layout', help='write the Foxglove layout of the live view')
    p.add_argument('--out', default='kaplan_fcr_layout.json', metavar='FILE',
                   help='layout JSON to write (default kaplan_fcr_layout.json)')
    p.add_argument('--namespace', default='', help="the run's namespace (launch --namespace)")
    p.add_argument('--edition', choices=available_editions(), default=DEFAULT_EDITION,
                   help='edition whose frequency limits the plot names (default '
                        f'{DEFAULT_EDITION})')
    p.set_defaults(func=execute_layout)
    p = subparsers.add_parser('serve', help='play a recorded bag to the Foxglove live view')
    p.add_argument('bag', metavar='BAG')
    p.add_argument('--port', type=live_port, default=DEFAULT_PORT,
                   help=f'WebSocket port (default {DEFAULT_PORT})')
    p.add_argument('--host', default=DEFAULT_HOST, metavar='ADDR',
                   help=f'address to listen on (default {DEFAULT_HOST}: this machine only)')
    p.add_argument('--speed', type=number(0.0, 1000.0), default=1.0, metavar='X',
                   help='playback speed, times real time (default 1; 0: no waiting)')
    p.add_argument('--wait-client', action='store_true',
                   help='start the playback when the first client has subscribed')
    p.set_defaults(func=execute_serve)


def execute_layout(args):
    """Run ``kaplan-fcr layout``; returns the exit code."""
    from pathlib import Path

    from ..live import write_layout
    check_out_dir(Path(args.out).resolve().parent, '--out', shown=args.out)
    print(write_layout(args.out, args.namespace, args.edition))
    return EXIT_OK


def execute_serve(args):
    """Run ``kaplan-fcr serve``; returns the exit code (3 when stopped by Ctrl-C)."""
    from ..live import SUBPROTOCOL, serve_bag
    stop = threading.Event()

    def ready(view):
        print(f'serving {args.bag} on {view.url} (Foxglove: Open connection, Foxglove '
              f'WebSocket; subprotocol {SUBPROTOCOL})'
              + ('; waiting for a client' if args.wait_client else '') + '; Ctrl-C stops',
              flush=True)
    try:
        sent = serve_bag(args.bag, args.port, args.host, args.speed, ready=ready, stop=stop,
                         wait_client=args.wait_client)
    except KeyboardInterrupt:
        stop.set()
        print('serve: stopped', flush=True)
        return EXIT_INCOMPLETE
    print(f'serve: {sent} messages sent', flush=True)
    return EXIT_OK
