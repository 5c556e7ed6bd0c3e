"""
Live-view benchmark: the stepped speed of one graph run (single layout) without and with
``--live`` (the recorder serving every topic over the Foxglove WebSocket protocol), with a
client subscribed to every topic as the shipped layout is, reading as fast as it can in a
process of its own (as the Foxglove app would be; in the launcher's process it would take
the GIL from the graph).

    python bench/bench_live.py [--stop 120] [--repeats 3] [--idle 200]

Prints ticks per second and the ratio; no pass/fail (target: --live slows a stepped run by
at most 10 %). Runs alternate (off, on, off, on, ...) so that the machine's load drifts
into both alike; the median of each is compared. With ``--idle N`` the "on" runs also have
N clients that subscribe to every topic and never read (issue 27's attack: before, 200 of
them took a run from 12-15x to 2.9x real time and held its end; target: at least half the
speed of the run without them, and the run ends by itself).
"""

import argparse
import multiprocessing
import os
import socket
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

from foxglove_client import FoxgloveClient  # noqa: E402

from kaplan_fcr_ros.ros.launcher import launch  # noqa: E402
from kaplan_fcr_ros.sim import make_request  # noqa: E402

DOMAIN = 90 + os.getpid() % 10  # within 0-101: no DDS port in the ephemeral range


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def watch(port, namespace, counts):
    """Subscribe to every advertised topic and read until the server goes away."""
    client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout_s=120)
    client.wait_for([f'/{namespace}/plant/power'])
    client.subscribe(*client.channels)
    client.read()
    counts.put(sum(len(v) for v in client.received.values()))


def hold_idle(port, namespace, n):
    """``n`` clients that subscribe to everything and never read, until killed."""
    import time

    from foxglove_client import idle_client
    clients = [idle_client(f'ws://127.0.0.1:{port}', [f'/{namespace}/plant/power'], 300)
               for _ in range(n)]
    while clients:
        time.sleep(1)


def one(stop_s, live, n, idle=0):
    port = free_port() if live else 0
    spawn = multiprocessing.get_context('spawn')  # a fresh interpreter, no rclpy state
    counts = spawn.Queue()
    namespace = f'bench_live_{n}'  # a namespace of its own: the last run's claim lingers
    client = spawn.Process(
        target=watch, args=(port, namespace, counts), daemon=True) if live else None
    if client:
        client.start()
    idlers = spawn.Process(target=hold_idle, args=(port, namespace, idle), daemon=True) \
        if live and idle else None
    if idlers:
        idlers.start()
    with tempfile.TemporaryDirectory() as out:
        result = launch(make_request('fcr-n-sine:40', 0.75, 0.04, stop_s=stop_s),
                        namespace=namespace, domain_id=DOMAIN, out=out, progress=False,
                        claim_wait_s=0.3, live_port=port)
    if idlers:
        idlers.kill()
        idlers.join(10)
    got = counts.get(timeout=120) if client else 0
    if client:
        client.join(60)
    status = result.status or {}
    # the injector's figure: ticks over the run's own time (graph start-up aside)
    rate = status['real_time_factor'] * 100
    print(f'run {n}: live {"on " if live else "off"}{f" +{idle} idle" if idle and live else ""}  '
          f'{status["ticks"]} ticks at '
          f'{rate:.0f} ticks/s ({result.wall_s:.1f} s with start-up)'
          + (f', client got {got} messages' if live else ''), flush=True)
    return rate


def log_cost(n=100_000):
    """CPU time of LiveView.log per message, a client in another process subscribed to the
    topic (what --live adds to the recorder's work per sample)."""
    import time

    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.live import LiveView
    view = LiveView(free_port(), namespace='bench_cost')
    view.add_topic('/bench_cost/plant/power', 'std_msgs/msg/Float64')
    spawn = multiprocessing.get_context('spawn')
    counts = spawn.Queue()
    client = spawn.Process(target=watch, args=(view.port, 'bench_cost', counts), daemon=True)
    client.start()
    data = cdr.encode_float64(1.0)
    while not view._channels['/bench_cost/plant/power'].has_sinks():
        time.sleep(0.01)
    start = time.process_time()
    for k in range(n):
        view.log('/bench_cost/plant/power', k * 10_000_000, data)
    cpu = time.process_time() - start
    view.close()
    got = counts.get(timeout=120)
    client.join(60)
    print(f'LiveView.log: {1e6 * cpu / n:.1f} us CPU per message with a client subscribed '
          f'({got} of {n} received); 10 per-tick topics: {10e6 * cpu / n:.0f} us per tick')
    return cpu / n


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--stop', type=float, default=120.0, help='sim seconds per run')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--idle', type=int, default=0,
                        help='clients that subscribe and never read, beside the reading one')
    args = parser.parse_args()
    log_cost()
    rates = {False: [], True: []}
    for n in range(args.repeats):
        for live in (False, True):
            rates[live].append(one(args.stop, live, 2 * n + live + 1, args.idle))
    off, on = statistics.median(rates[False]), statistics.median(rates[True])
    idle = f' and {args.idle} idle clients' if args.idle else ''
    print(f'stepped speed, median of {args.repeats}: without --live {off:.0f} ticks/s '
          f'({off / 100:.1f}x real time), with --live{idle} {on:.0f} ticks/s '
          f'({on / 100:.1f}x); with/without = {on / off:.3f} (slowdown '
          f'{100 * (1 - on / off):.1f} %)')


if __name__ == '__main__':
    main()
