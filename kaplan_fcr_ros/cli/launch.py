"""``kaplan-fcr launch``: run one test on the ROS 2 node graph (also ``run --backend ros``)."""

import argparse
import sys

from ..core.status import exit_code, with_status
from ..live import DEFAULT_HOST, DEFAULT_PORT
from .options import (FME_HELP, T_FME, add_graph_options, add_test_options, bag_name,
                      check_run_outputs, run_request, write_json)
from .output import print_result, report_incomplete


def configure(subparsers):
    """Add the ``launch`` parser and its options."""
    p = subparsers.add_parser('launch', help='run one test on the ROS 2 node graph')
    add_test_options(p)
    add_graph_options(p, plc=True)
    p.add_argument('--json', metavar='FILE', help='write the final results JSON here')
    p.add_argument('--t-fme', type=T_FME, default=None, metavar='S', help=FME_HELP)
    p.add_argument('--live', type=live_port, nargs='?', const=DEFAULT_PORT, default=0,
                   metavar='PORT', help='serve every topic to Foxglove over its WebSocket '
                   f'protocol while the run goes on (default port {DEFAULT_PORT})')
    p.add_argument('--live-host', default=DEFAULT_HOST, metavar='ADDR',
                   help=f'address the live view listens on (default {DEFAULT_HOST}: this '
                   'machine only; 0.0.0.0 opens it to the network)')
    p.set_defaults(func=execute)


def live_port(text):
    """``--live PORT``: a TCP port, 1 to 65535."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f'{text!r}: expected a TCP port from 1 to 65535')
    return port


def execute(args):
    """Run ``kaplan-fcr launch``; returns the exit code."""
    from ..ros.launcher import launch
    check_run_outputs(args)
    request = run_request(args)
    unit = request.unit
    result = launch(request, mode=args.mode, layout=args.layout, governor=args.governor,
                    namespace=args.namespace, domain_id=args.domain_id, out=args.out,
                    bag_name='ros_' + bag_name(unit, request.test, request.op),
                    watchdog_s=args.watchdog,
                    governor_timeout_s=args.governor_timeout,
                    start_timeout_s=args.start_timeout,
                    t_fme_s=args.t_fme if args.t_fme is not None else 1.0,
                    network_interface=args.network_interface,
                    **live_options(args), **plc_options(args))
    status = result.status or {}
    if status.get('real_time_factor'):
        print(f'{request.test.name}: {status["ticks"]} ticks, {args.mode} {args.layout}, '
              f'{status["real_time_factor"]:.1f}x real time')
    timing = (result.metadata or {}).get('timing')
    if timing:
        print(f'real time: {timing["late_ticks"]} of {timing["ticks"]} ticks more than '
              f'{timing["late_threshold_s"] * 1000:g} ms late, max lateness '
              f'{timing["lateness_max_s"] * 1000:.1f} ms')
    loop = (result.results or {}).get('timing') or {}
    if loop.get('plant'):
        p = loop['plant']
        print(f'plant: {p["late_ticks"]} of {p["ticks"]} ticks more than '
              f'{p["late_threshold_s"] * 1000:g} ms late, max lateness '
              f'{(p["lateness_max_s"] or 0.0) * 1000:.1f} ms')
    if loop.get('governor'):
        g = loop['governor']

        def ms(x):
            return 'n/a' if x is None else f'{x * 1000:.1f} ms'
        print(f'governor {g.get("name")}: setpoint latency median {ms(g["latency_median_s"])}, '
              f'p99 {ms(g["latency_p99_s"])}, max {ms(g["latency_max_s"])} (paired by '
              f'{g["pairing"]}); setpoint age max {ms(g["age_max_s"])}; '
              f'{g["setpoints"]} setpoints for {g["ticks"]} ticks, '
              f'{g["ticks_without_fresh_setpoint"]} plant ticks without a fresh one, '
              f'{g["duplicates"]} duplicates')
    plc = ((result.results or {}).get('timing') or {}).get('latency', {}).get('plc_io')
    if plc and plc.get('median_s') is not None:
        print(f'PLC I/O round trip: median {plc["median_s"] * 1000:.2f} ms, p99 '
              f'{plc["p99_s"] * 1000:.2f} ms, max {plc["max_s"] * 1000:.2f} ms over '
              f'{plc["count"]} ticks ({plc["failed"]} unanswered)')
    if not launch_complete(result):
        reason = result.message or ('interrupted' if result.returncode == 130 else
                                    'the final result never arrived')
        reason = reason.strip().splitlines()[0] if reason.strip() else 'failed'
        if result.returncode:
            print(f'kaplan-fcr: launch failed: {result.message}', file=sys.stderr)
        code = report_incomplete(args, request.test.name, args.edition, reason,
                                 partial=result.results)
        print(f'bag: {result.bag}')
        return code
    final = with_status(result.results)
    print_result(final)
    if args.json:
        write_json(args.json, [final])
    print(f'bag: {result.bag}')
    return exit_code([final], args.strict)


def live_options(args):
    """The ``--live`` options of ``launch`` (``run --backend ros`` has none: no live view)."""
    return {'live_port': getattr(args, 'live', None) or 0,
            'live_host': getattr(args, 'live_host', None) or '127.0.0.1'}


def plc_options(args):
    """The ``--governor modbus`` options of ``launch`` (``run --backend ros`` has none)."""
    if getattr(args, 'governor', None) != 'modbus':
        return {}
    return {'plc_map': args.map, 'plc_host': args.plc_host, 'plc_port': args.plc_port,
            'plc_timeout_s': args.plc_timeout, 'plc_limits': args.plc_io_limits}


def launch_complete(result):
    """True when the launched run ended well and its final, non-partial result arrived."""
    if result.returncode or not result.results:
        return False
    complete = getattr(result, 'complete', None)
    if complete is not None:
        return bool(complete)
    return result.results.get('partial') is False
