"""
PLC link benchmark: the Modbus TCP round trip of one tick's exchange (write the inputs, read
the setpoint) between the bench's client and ``kaplan-fcr soft-plc`` on loopback, at the tick
rate, without ROS; and the soft PLC's scan lateness.

    python bench/bench_plc.py [--seconds 60] [--map FILE]

Prints median, p99 and max of the round trip (the figures the run's I/O gate judges, with
defaults 5, 20 and 100 ms) and the load average it ran under; no pass/fail (target on a quiet
2-core machine: median below 1 ms, p99 below 5 ms).
"""

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kaplan_fcr_ros.evaluation.latency import summarize  # noqa: E402
from kaplan_fcr_ros.plc.link import PlcError, PlcLink  # noqa: E402
from kaplan_fcr_ros.plc.regmap import load_map  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--map', default=str(ROOT / 'config' / 'plc' / 'example_map.yaml'))
    args = parser.parse_args()
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    plc = subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'soft-plc', '--map',
                            args.map, '--port', str(port)], cwd=ROOT, stdout=subprocess.PIPE,
                           text=True)
    plc.stdout.readline()
    try:
        link = PlcLink(load_map(args.map), '127.0.0.1', port)
        link.connect()
        link.setup({'load_gv': 0.75, 'droop': 0.04, 'fcr-n': True, 'fcr-d-up': False,
                    'fcr-d-down': False})
        samples = []
        first = time.monotonic()
        k = 0
        while time.monotonic() - first < args.seconds:
            due = first + k * 0.01
            time.sleep(max(0.0, due - time.monotonic()))
            f = 50.0 + 0.1 * np.sin(2 * np.pi * k * 0.01 / 20.0)
            try:
                exchange = link.exchange({'frequency': f, 'power': 30.0, 'gv_position': 0.75,
                                          'runner_angle': 0.5})
                samples.append(exchange.round_trip_s)
            except PlcError:
                samples.append(float('nan'))  # no answer within the request timeout
            k += 1
        link.close()
    finally:
        plc.terminate()
    tail = plc.communicate(timeout=10)[0].strip().splitlines()
    s = summarize(samples)
    print(f'Modbus round trip, {s["count"]} ticks at 100 Hz, {len(link.tick_requests)} '
          f'requests a tick: median {s["median_s"] * 1000:.3f} ms, p99 '
          f'{s["p99_s"] * 1000:.3f} ms, max {s["max_s"] * 1000:.3f} ms, {s["failed"]} '
          f'without an answer within {link.timeout_s * 1000:g} ms')
    print(tail[-1] if tail else 'soft PLC: no report')
    print(f'load average: {" ".join(f"{x:.2f}" for x in os.getloadavg())} on '
          f'{os.cpu_count()} CPUs')


if __name__ == '__main__':
    main()
