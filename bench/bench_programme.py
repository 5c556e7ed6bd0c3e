"""
Programme benchmark: the wall time of each phase of ``kaplan-fcr prequal`` (simulation,
scoring, bag writing, summary and diagnosis, results.json, the report's figures and HTML) and
the total, for the study programme (32 tests) or ``--programme FILE``.

Prints times; no pass/fail (speed targets live here, not in timed tests). On a machine shared
with other work the wall times vary; the CPU time (this process and its workers) varies less.

    python bench/bench_programme.py                    # study programme, 2025 edition
    python bench/bench_programme.py --profile 25       # plus the 25 costliest functions
"""

import argparse
import cProfile
import json
import os
import pstats
import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros.prequal.programme import run_programme
from kaplan_fcr_ros.prequal.report import write_report


def _cpu():
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--programme', help='programme YAML (default: the study programme)')
    parser.add_argument('--edition', default='2025')
    parser.add_argument('--workers', type=int, default=2, help='bag and figure processes')
    parser.add_argument('--profile', type=int, default=0, metavar='N',
                        help='profile this process and print the N costliest functions')
    args = parser.parse_args(argv)
    profile = cProfile.Profile() if args.profile else None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'prequal'
        wall, cpu = time.perf_counter(), _cpu()
        if profile:
            profile.enable()
        document, scored, groups = run_programme(args.programme, edition=args.edition, out=out,
                                                 workers=args.workers, progress=False)
        programme_s = time.perf_counter() - wall
        phase = time.perf_counter()
        json.dumps(document, indent=1)  # as run_programme writes results.json
        results_json_s = time.perf_counter() - phase
        phase, report_cpu = time.perf_counter(), _cpu()
        write_report(document, scored, groups, out, workers=args.workers)
        report_s = time.perf_counter() - phase
        report_cpu = _cpu() - report_cpu
        if profile:
            profile.disable()
        total_s = time.perf_counter() - wall
        cpu_s = _cpu() - cpu
        bag_mb = sum(f.stat().st_size for f in (out / 'bags').rglob('*') if f.is_file()) / 1e6
    timing = document['timing_s']
    runs = len(scored)
    rest = max(0.0, programme_s - sum(timing.get(k, 0.0) for k in (  # (rounded phases)
        'simulation', 'scoring', 'bags', 'summary')))
    print(f'programme {document["programme"]!r}: {runs} runs, edition {args.edition}, '
          f'{args.workers} worker(s)')
    for label, seconds in (('simulation', timing['simulation']),
                           ('scoring (every run, sine sets)', timing.get('scoring')),
                           (f'bags ({bag_mb:.0f} MB)', timing.get('bags')),
                           ('summary and diagnosis', timing.get('summary')),
                           ('results.json (encoding)', results_json_s),
                           ('set-up, checks, writing results.json', rest),
                           ('report (figures and HTML)', report_s)):
        if seconds is not None:
            print(f'  {label:<38} {seconds:7.2f} s'
                  + (f' ({report_cpu:.2f} s CPU with workers)' if label.startswith('report')
                     else ''))
    print(f'  {"total":<38} {total_s:7.2f} s wall, {cpu_s:.1f} s CPU (with workers)')
    print(f'  {"not simulation, not bags":<38} '
          f'{total_s - timing["simulation"] - timing.get("bags", 0.0):7.2f} s')
    if profile:
        pstats.Stats(profile).sort_stats('cumulative').print_stats(args.profile)


if __name__ == '__main__':
    main()
