"""
Engine benchmark: simulated steps per second for one lane and for 32 lanes, and the time of
a full 1650 s FCR-D ramp test (with combination ramps) in-process, bag writing included.

Prints rates; no pass/fail (speed targets live here, not in timed tests).
"""

import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.signals.sequences import Signal


def cut(request, seconds):
    n = int(seconds * 100)
    s = request.signal
    request.signal = Signal(s.t[:n], s.f[:n], s.events)
    return request


def rate(lanes, seconds=120.0):
    requests = [cut(make_request('fcr-d-up-ramp', 0.45 + 0.01 * i, 0.04), seconds)
                for i in range(lanes)]
    start = time.perf_counter()
    simulate(requests, progress=False)
    elapsed = time.perf_counter() - start
    steps = seconds * 100
    return steps / elapsed, steps * lanes / elapsed


def main():
    for lanes in (1, 32):
        steps, lane_steps = rate(lanes)
        print(f'{lanes:2d} lane(s): {steps:8.0f} steps/s, {lane_steps:9.0f} lane-steps/s, '
              f'{steps * 0.01:6.0f}x real time')
    request = make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04)
    start = time.perf_counter()
    result = simulate(request, progress=False)[0]
    simulated = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        write_run(Path(tmp) / 'bag', result)
    total = time.perf_counter() - start
    print(f'1650 s FCR-D ramp test: {simulated:.1f} s to simulate, {total:.1f} s with its bag '
          f'({1650 / total:.0f}x real time)')


if __name__ == '__main__':
    main()
