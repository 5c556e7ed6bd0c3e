"""
Sweep benchmark: the study's tuning grid (examples/sweep_tuning.yaml: K 0.1-1.0 x T_feedback
2-50 s, 19 points each = 361 sets, on the FCR-N and FCR-D sine sets) through
``kaplan-fcr sweep``'s engine; prints wall time, sets/s, lane-steps/s and peak memory.

    python bench/bench_sweep.py                  # the full 361-set grid
    python bench/bench_sweep.py --points 3       # a 3 x 3 cut (a loaded machine)
    python bench/bench_sweep.py --spec examples/sweep_sensitivity.yaml --n 20

Peak memory is ``ru_maxrss`` of this process and of the largest worker process (Linux: kB).
Then the compiled core's own rate on the same lanes (``simulate`` alone, batched as a sweep
batches them) and the sweep's rate per worker as a ratio to it. Prints numbers; no pass/fail.
"""

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros import safe_yaml
from kaplan_fcr_ros.study.spec import parse_spec
from kaplan_fcr_ros.study.execute import default_workers
from kaplan_fcr_ros.study.sweep import run_sweep

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--spec', default=str(ROOT / 'examples' / 'sweep_tuning.yaml'))
    parser.add_argument('--points', type=int, default=None,
                        help="points per grid axis (default: the spec's)")
    parser.add_argument('--n', type=int, default=None, help="sample size (default: the spec's)")
    parser.add_argument('--workers', type=int, default=None, help='default: all cores')
    parser.add_argument('--scheduler', default=None, help='a Dask scheduler tcp://HOST:PORT')
    parser.add_argument('--chunk-size', type=int, default=None, help='sets per chunk')
    parser.add_argument('--core-sets', type=int, default=16,
                        help='sets whose lanes time the core alone (default 16)')
    args = parser.parse_args(argv)
    path = Path(args.spec)
    data = safe_yaml.load(path, 'sweep spec')
    if args.points and 'grid' in data:
        for key, axis in data['grid'].items():
            if isinstance(axis, dict):
                axis['points'] = args.points
    if args.n and 'sample' in data:
        data['sample']['n'] = args.n
    if args.chunk_size:
        data['chunk_size'] = args.chunk_size
    spec = parse_spec(data, path)
    with tempfile.TemporaryDirectory(prefix='bench_sweep_') as tmp:
        start = time.perf_counter()
        outcome = run_sweep(spec, Path(tmp) / 'out', args.workers, args.scheduler,
                            progress=True)
        elapsed = time.perf_counter() - start
    if not outcome.complete:
        print(f'incomplete: {outcome.failed}', file=sys.stderr)
        return 3
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    lanes = len(spec) * sum(len(e['periods']) if e['test'].endswith('-sine') else 1
                            for e in spec.tests)
    print(f'{spec.name}: {len(spec)} sets, {lanes} runs, {outcome.lane_steps / 1e6:.1f} M '
          f'lane-steps in {len(spec.chunks())} chunks of up to {spec.chunk_size} sets')
    print(f'wall time {elapsed:.1f} s: {len(spec) / elapsed:.2f} sets/s, '
          f'{outcome.lane_steps / elapsed / 1e6:.2f} M lane-steps/s')
    print(f'peak memory: {me / 1024:.0f} MB this process, {workers / 1024:.0f} MB the largest '
          'worker process (0 when the chunks ran here)')
    if not args.scheduler:
        core = core_rate(spec, args.core_sets)
        workers_used = args.workers or default_workers()
        rate = outcome.lane_steps / elapsed / 1e6
        print(f'the compiled core alone on the same lanes (simulate of {args.core_sets} sets, '
              f'the signals a sweep records, one process): {core:.2f} M lane-steps/s')
        print(f'ratio: the sweep, scoring and tables included, ran at {rate / workers_used:.2f} '
              f'M lane-steps/s per worker ({workers_used}), {rate / workers_used / core:.2f} of '
              'the core\'s own rate (target: at least 0.5)')
    return 0


def core_rate(spec, n_sets):
    """
    Lane-steps per second of ``simulate`` alone over the lanes of ``n_sets`` of ``spec``'s
    sets, batched as a sweep batches them (one call per test length, the signals a sweep
    records): the core's own rate, to compare the sweep's end-to-end rate with.
    """
    from kaplan_fcr_ros.prequal.programme import build_requests
    from kaplan_fcr_ros.sim.runner import simulate
    from kaplan_fcr_ros.study.evaluate import SCORING_SIGNALS, _lane_request, check_tests
    entries = check_tests(list(spec.tests))
    templates = build_requests(entries, spec.unit, spec.edition)
    units = [spec.unit.with_overrides(values) if values else spec.unit
             for values in list(spec.sets())[:n_sets]]
    by_length = {}
    for entry, template in templates:
        by_length.setdefault(len(template.signal.f), []).append((entry, template))
    simulate([_lane_request(templates[0][1], templates[0][0], units[0])], progress=False,
             record=SCORING_SIGNALS)  # the core loaded, outside the timing
    steps, start = 0, time.perf_counter()
    for length, members in by_length.items():
        requests = [_lane_request(t, e, u) for e, t in members for u in units]
        simulate(requests, progress=False, record=SCORING_SIGNALS)
        steps += length * len(requests)
    return steps / (time.perf_counter() - start) / 1e6


if __name__ == '__main__':
    sys.exit(main())
