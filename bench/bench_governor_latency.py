"""
Setpoint latency and age of the three kinds of governor in real time (issue 15): the built-in
governor, the README's per-message example and an own-clock 100 Hz governor
(test/governors/own_clock_governor.py), each on a replay of ``--seconds`` of frequency, in
the single-process layout (the external ones in a process of their own). Prints, per kind,
the figures of the result's ``timing.governor`` and ``timing.plant`` (milliseconds).

    .venv/bin/python bench/bench_governor_latency.py --seconds 20 --domain-id 90
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kaplan_fcr_ros.ros.launcher import launch  # noqa: E402
from kaplan_fcr_ros.sim import make_request  # noqa: E402

KINDS = {'built-in': None, 'per-message (example)': ROOT / 'examples' / 'simple_governor.py',
         'own clock 100 Hz': ROOT / 'test' / 'governors' / 'own_clock_governor.py'}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--domain-id', type=int, default=90)
    parser.add_argument('--layout', default='single', choices=('single', 'multi'))
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_gov_'))
    csv = tmp / 'freq.csv'
    t = np.arange(0, args.seconds + 0.05, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.6, 0.04)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    print(f'{"governor":24} {"lat med":>8} {"p99":>7} {"max":>7} {"age med":>8} {"p99":>7} '
          f'{"max":>7} {"stale":>6} {"dup":>5} {"plant late max":>15}  pairing')
    for i, (kind, script) in enumerate(KINDS.items()):
        ns = f'bench_gov_{i}'
        proc = None
        if script is not None:
            proc = subprocess.Popen([sys.executable, str(script), '--ros-args', '-r',
                                     f'__ns:=/{ns}'], env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
        try:
            result = launch(request, mode='realtime', layout=args.layout,
                            governor='builtin' if script is None else 'external',
                            namespace=ns, domain_id=args.domain_id, out=tmp / ns,
                            bag_name='bag', progress=False)
        finally:
            if proc is not None:
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=10)
        timing = (result.results or {}).get('timing') or {}
        g, p = timing.get('governor'), timing.get('plant')
        if not g:
            print(f'{kind:24} no timing: {result.message}')
            continue

        def ms(x):
            return f'{x * 1000:7.2f}' if x is not None else '    n/a'
        print(f'{kind:24} {ms(g["latency_median_s"]):>8} {ms(g["latency_p99_s"])} '
              f'{ms(g["latency_max_s"])} {ms(g["age_median_s"]):>8} {ms(g["age_p99_s"])} '
              f'{ms(g["age_max_s"])} {g["ticks_without_fresh_setpoint"]:6d} '
              f'{g["duplicates"]:5d} {ms(p["lateness_max_s"]):>15}  {g["pairing"]}')


if __name__ == '__main__':
    main()
