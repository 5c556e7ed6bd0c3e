"""
Node-graph benchmark: stepped-mode speed as a multiple of real time for the single and
multi layouts, the message deliveries per tick that set its ceiling, and the real-time
mode's late-tick share over a run of several minutes.

    python bench/bench_graph.py [--realtime-s 300]

Prints numbers; no pass/fail (targets on this 2-core machine: single >= 30x, multi >= 10x,
real time < 0.1 % of ticks more than 5 ms late).
"""

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request
from kaplan_fcr_ros.topics import ALL_TOPICS

DOMAIN = 90 + os.getpid() % 10  # within 0-101: no DDS port in the ephemeral range


def deliveries_per_tick(namespace, domain_id, stop):
    """Sum of subscribers over the per-tick topics, sampled while the graph runs."""
    import rclpy
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    # Outside the run's namespace: the launcher refuses a namespace with a node already there.
    node = Node('bench_probe', namespace=f'{namespace}_probe', context=context)
    best = 0
    names = [f'/{namespace}/{t.name}' for t in ALL_TOPICS if not t.latched]
    for _ in range(3):  # sample a few times early on, then stay out of the way (GIL)
        if stop.wait(1.5):
            break
        best = max(best, sum(node.count_subscribers(n) for n in names))
    stop.wait()
    node.destroy_node()
    rclpy.shutdown(context=context)
    return best


def stepped(layout, out, offset):
    request = make_request('fcr-n-sine:10', 0.75, 0.04)
    stop = threading.Event()
    counts = []
    probe = threading.Thread(target=lambda: counts.append(
        deliveries_per_tick(f'bench_{layout}', DOMAIN + offset, stop)))
    probe.start()
    result = launch(request, layout=layout, namespace=f'bench_{layout}',
                    domain_id=DOMAIN + offset, out=out)
    stop.set()
    probe.join()
    status = result.status or {}
    return status.get('real_time_factor'), counts[0] if counts else None, result


def realtime(seconds, out):
    from kaplan_fcr_ros.bag.reader import read_bag
    root = Path(__file__).resolve().parent.parent
    t, f = read_bag(root / 'bags' / 'grid_frequency_1h').series('fcr/frequency')
    csv = Path(out) / 'grid.csv'
    keep = t < seconds
    np.savetxt(csv, np.column_stack([t[keep], f[keep]]), delimiter=',')
    result = launch(make_request(f'replay:{csv}', 0.6, 0.04), mode='realtime',
                    namespace='bench_rt', domain_id=DOMAIN + 5, out=out)
    return result.metadata.get('timing'), result


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--realtime-s', type=float, default=300.0)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory() as out:
        for offset, layout in enumerate(('single', 'multi')):
            started = time.perf_counter()
            factor, deliveries, result = stepped(layout, out, offset)
            wall = time.perf_counter() - started
            print(f'stepped {layout:<6}: {factor:6.1f}x real time (200 s sine test, '
                  f'{wall:.1f} s wall with start-up), {deliveries} message deliveries per tick '
                  f'({factor * 100 * deliveries:,.0f} deliveries/s), rc {result.returncode}')
        timing, result = realtime(args.realtime_s, out)
        if timing:
            print(f'realtime      : {timing["late_ticks"]} of {timing["ticks"]} ticks more than '
                  f'5 ms late ({100 * timing["late_share"]:.3f} %), p99 lateness '
                  f'{timing["lateness_p99_s"] * 1000:.2f} ms, max '
                  f'{timing["lateness_max_s"] * 1000:.1f} ms, jitter std '
                  f'{timing["jitter_std_s"] * 1000:.2f} ms, rc {result.returncode}')


if __name__ == '__main__':
    main()
