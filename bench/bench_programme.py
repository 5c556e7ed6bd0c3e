"""
Programme benchmark: the wall time of each phase of ``kaplan-fcr prequal`` (simulation,
scoring, bags, summary and diagnosis, the report's figures, PDF and HTML) and the total, for
the study programme (32 tests) or ``--programme FILE``, and the total as a ratio to the
simulation time of the same run; ``--command`` times the command itself too.

Prints times; no pass/fail (speed targets live here, not in timed tests). On a machine shared
with other work the wall times vary; the CPU time (this process and its workers) varies less.

    python bench/bench_programme.py                    # study programme, 2025 edition
    python bench/bench_programme.py --command          # and `kaplan-fcr prequal` as a process
    python bench/bench_programme.py --profile 25       # plus the 25 costliest functions
"""

import argparse
import cProfile
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros.prequal.programme import run_programme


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
    parser.add_argument('--command', action='store_true',
                        help='also time `kaplan-fcr prequal` as a user runs it (a new '
                             'process: imports, the compiled core loaded, exit)')
    args = parser.parse_args(argv)
    profile = cProfile.Profile() if args.profile else None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'prequal'
        wall, cpu = time.perf_counter(), _cpu()
        if profile:
            profile.enable()
        document, scored, groups = run_programme(args.programme, edition=args.edition, out=out,
                                                 workers=args.workers, progress=False,
                                                 report=True)
        if profile:
            profile.disable()
        total_s = time.perf_counter() - wall
        cpu_s = _cpu() - cpu
        bag_mb = sum(f.stat().st_size for f in (out / 'bags').rglob('*') if f.is_file()) / 1e6
        command_s = None
        if args.command:
            cmd = [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'prequal', '--edition',
                   args.edition, '--workers', str(args.workers), '--out', str(Path(tmp) / 'c')]
            if args.programme:
                cmd += ['--programme', args.programme]
            start = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            command_s = time.perf_counter() - start
    timing = document['timing_s']
    runs = len(scored)
    print(f'programme {document["programme"]!r}: {runs} runs, edition {args.edition}, '
          f'{args.workers} worker(s)')
    for label, seconds in (('simulation', timing['simulation']),
                           ('scoring (every run, sine sets)', timing.get('scoring')),
                           (f'bags ({bag_mb:.0f} MB)', timing.get('bags')),
                           ('summary, diagnosis, results.json', timing.get('summary')),
                           ('report (figures left, PDF, HTML)', timing.get('report'))):
        if seconds is not None:
            print(f'  {label:<38} {seconds:7.2f} s')
    print(f'  {"total (run_programme, report=True)":<38} {total_s:7.2f} s wall, '
          f'{cpu_s:.1f} s CPU (with workers)')
    sim = max(timing['simulation'], 1e-9)
    print(f'  ratio: the whole programme took {total_s / sim:.1f}x its simulation time '
          f'(target: 5 s wall on a quiet 2-core machine)')
    if command_s is not None:
        print(f'  {"kaplan-fcr prequal (new process)":<38} {command_s:7.2f} s wall, '
              f'{command_s / sim:.1f}x the simulation time above')
    if profile:
        pstats.Stats(profile).sort_stats('cumulative').print_stats(args.profile)


if __name__ == '__main__':
    main()
