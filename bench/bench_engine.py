"""
Engine benchmark, in one run:

(a) a 1650 s FCR-D combination ramp test (fcr-d-up-ramp, load 0.45, droop 0.04, fcr_n_droop
    0.04) in-process with its bag (``simulate`` + ``write_run``), against a plain per-step
    Python loop of the same model (the numpy blocks of model/, one lane, tick by tick) that
    records the same nine 100 Hz topics with the mcap writer (mcap + mcap_ros2 ``Writer``,
    one ``write_message`` per sample), and the ratio;
(b) lane-steps per second at 1, 32, 1000 and 10 000 lanes (a load sweep of that test, power
    recorded): end to end (``simulate``: lanes built, metadata, results) and of the compiled
    loop alone, per wall second and per CPU second of this process;
(c) memory per lane: the compiled state, and the traced peak of a 10 000-lane ``simulate``;
(d) bag write rate (``write_run``): MB/s, messages/s, MB per hour of test;
and the per-call cost of one tick from Python (what a node pays per 10 ms message).

    python bench/bench_engine.py [--baseline-s 1650] [--compile]

``--baseline-s`` runs the plain loop over the first seconds only and scales its time to
1650 s (its cost is linear in the ticks); ``--compile`` also measures the cold compilation
of the kernel (in a subprocess with an empty numba cache) and the warm import + first call.
Prints numbers; no pass/fail (targets: (a) >= 5x, aim 20x; one lane 1 M steps/s, 1000 lanes
5 M lane-steps/s on one core). CPU-second rates are the useful ones on a loaded machine.
"""

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim import kernel
from kaplan_fcr_ros.sim.runner import SIGNALS, build_lanes
from kaplan_fcr_ros.sim.stepper import GovernorSide, Lockstep, PlantSide
from kaplan_fcr_ros.signals.sequences import Signal
from kaplan_fcr_ros.topics import BOOL, SIGNAL_TOPICS


def combination_ramp():
    return make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04)


def cut(request, seconds):
    n = int(round(seconds * 100))
    s = request.signal
    return dataclasses.replace(request, signal=Signal(s.t[:n], s.f[:n], s.events))


def timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def plain_loop(request, path):
    """The numpy blocks, one lane, tick by tick in Python, nine topics via mcap_ros2."""
    from mcap_ros2.writer import Writer
    governor, plant, _ = build_lanes([request])
    step = Lockstep(governor, plant, compiled=False)
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        schemas = {BOOL: writer.register_msgdef(BOOL, 'bool data'),
                   'std_msgs/msg/Float64': writer.register_msgdef('std_msgs/msg/Float64',
                                                                  'float64 data')}
        topics = [('/' + t.name, schemas[t.msgtype], t.msgtype == BOOL)
                  for t in SIGNAL_TOPICS]
        for k, f in enumerate(request.signal.f):
            u, perf, out = step.tick(np.array([f]))
            values = (f, u[0], perf[0, 0], perf[0, 1], out['gv_position'][0],
                      out['runner_angle'][0], out['power_mw'][0], out['flow'][0],
                      out['head'][0])
            stamp = k * 10_000_000
            for (topic, schema, is_bool), value in zip(topics, values):
                writer.write_message(topic, schema, {'data': bool(value) if is_bool
                                                     else float(value)}, stamp, stamp)
        writer.finish()


def part_a(tmp, baseline_s):
    request = combination_ramp()
    simulate(cut(request, 1), progress=False)  # load the compiled code outside the timing

    def in_process():
        result = simulate(request, progress=False)[0]
        write_run(tmp / 'bag_a', result)
        return result

    result, wall, _cpu = timed(in_process)
    sim_only = timed(lambda: simulate(request, progress=False))[1]
    base = cut(request, baseline_s)
    _, base_wall, _ = timed(lambda: plain_loop(base, tmp / 'plain.mcap'))
    scale = len(request.signal.f) / len(base.signal.f)
    base_full = base_wall * scale
    print('(a) 1650 s FCR-D combination ramp test, in-process with its bag: '
          f'{wall:.2f} s ({sim_only:.2f} s of it simulating)')
    note = '' if scale == 1 else f', measured over {baseline_s:g} s and scaled x{scale:.1f}'
    print(f'    plain per-step Python loop + mcap_ros2 writer: {base_full:.1f} s{note}')
    print(f'    ratio: {base_full / wall:.1f}x faster')
    return result


def part_b():
    base = combination_ramp()
    simulate(cut(base, 1), progress=False)
    print('(b) lane-steps/s (load sweep of the combination ramp, power recorded):')
    print('    lanes  seconds  simulate(wall)  simulate(cpu)  loop(wall)  loop(cpu)')
    for lanes, seconds in ((1, 1650), (32, 200), (1000, 20), (10000, 4)):
        short = cut(base, seconds)
        loads = np.linspace(0.40, 0.70, lanes)
        requests = [dataclasses.replace(short, op=dataclasses.replace(short.op, load_gv=x))
                    for x in loads]
        steps = lanes * len(short.signal.f)
        _, wall, cpu = timed(lambda: simulate(requests, progress=False, record=('power_mw',)))
        governor, plant, _ = build_lanes(requests)
        step = Lockstep(governor, plant)
        _, lwall, lcpu = timed(lambda: step.run_signals([short.signal.f] * lanes,
                                                        ('power_mw',)))
        print(f'    {lanes:5d}  {seconds:7g}  {steps / wall / 1e6:10.2f} M  '
              f'{steps / cpu / 1e6:10.2f} M  {steps / lwall / 1e6:8.2f} M  '
              f'{steps / lcpu / 1e6:7.2f} M')


def part_c():
    base = cut(combination_ramp(), 4)
    governor, plant, _ = build_lanes([base])
    g, p = GovernorSide(governor, plant.rated_power_mw), PlantSide(plant)
    state = sum(a[0].nbytes for a in (g.gf, g.gi, p.pf, p.pi, p.ring))
    lanes = 10000
    requests = [dataclasses.replace(base, op=dataclasses.replace(base.op, load_gv=x))
                for x in np.linspace(0.40, 0.70, lanes)]
    tracemalloc.start()
    results = simulate(requests, progress=False, record=('power_mw',))
    _current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del results
    per_signal_hour = 360000 * 8
    print(f'(c) memory per lane: compiled state {state} B (governor + plant + delay lines); '
          f'each recorded signal {per_signal_hour / 1e6:.1f} MB per hour of test; '
          f'traced peak of a {lanes}-lane simulate (4 s, power recorded, metadata included): '
          f'{peak / lanes / 1e3:.1f} kB per lane')


def part_d(tmp, result):
    _, wall, _ = timed(lambda: write_run(tmp / 'bag_d', result))
    size = sum(f.stat().st_size for f in (tmp / 'bag_d').rglob('*') if f.is_file())
    messages = len(result.t) * (len(SIGNALS) + 1)
    hours = len(result.t) * 0.01 / 3600
    print(f'(d) bag write (write_run, 1650 s, {messages} messages): {wall:.2f} s, '
          f'{size / 1e6 / wall:.1f} MB/s, {messages / wall / 1e6:.2f} M messages/s, '
          f'{size / 1e6 / hours:.1f} MB per hour of test')


def per_tick():
    request = cut(combination_ramp(), 1)
    g, p = GovernorSide.from_requests([request]), PlantSide.from_requests([request])
    f, power, u = np.array([49.95]), np.array([20.0]), np.array([0.6])
    g.tick(f), p.tick(u)
    n = 20000
    _, gw, _ = timed(lambda: [g.tick(f, power) for _ in range(n)])
    _, pw, _ = timed(lambda: [p.tick(u) for _ in range(n)])
    print(f'per call from Python (one lane): GovernorSide.tick {gw / n * 1e6:.1f} us, '
          f'PlantSide.tick {pw / n * 1e6:.1f} us')


def compile_times():
    code = ('import time; t = time.perf_counter()\n'
            'from kaplan_fcr_ros.sim import make_request, simulate\n'
            'from kaplan_fcr_ros.sim.stepper import Lockstep\n'
            "r = make_request('fcr-n-step', 0.6, 0.04)\n"
            'import numpy as np\n'
            'a = time.perf_counter(); simulate(r, progress=False)\n'
            "s = Lockstep.from_requests([r]); s.tick(np.array([50.0])); s.tick(np.array([50.0]))\n"
            "print(a - t, time.perf_counter() - a)\n")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache,
                   NUMBA_CACHE_LOCATOR_CLASSES='UserProvidedCacheLocator')
        for label in ('cold (empty cache)', 'warm (cached)'):
            out = subprocess.run([sys.executable, '-c', code], env=env, check=True,
                                 capture_output=True, text=True).stdout.split()
            print(f'compile, {label}: import {float(out[0]):.2f} s, first run + first ticks '
                  f'{float(out[1]):.2f} s')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--baseline-s', type=float, default=1650.0,
                        help='seconds of the plain loop to run (scaled to 1650 s)')
    parser.add_argument('--compile', action='store_true',
                        help='also measure cold compilation and warm start')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        result = part_a(tmp, args.baseline_s)
        part_b()
        part_c()
        part_d(tmp, result)
    per_tick()
    if args.compile:
        compile_times()
    print(f'(kernel layout: {kernel.NGF} + {kernel.NGI} governor, {kernel.NPF} + {kernel.NPI} '
          'plant values per lane)')


if __name__ == '__main__':
    main()
