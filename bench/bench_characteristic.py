"""
The characteristic rebuilt from index tests against the original (issue 18, item 4): builds
the characteristic from examples/index_tests.csv (300 points of the shipped synthetic
characteristic with 0.1 MW noise), runs `prequal` (the study programme) on the study unit and
on the rebuilt unit, and prints per product the statuses and the prequalified capacities and
per test point dP_theo and the capacity of both, with their difference. A few CPU-minutes.

    python bench/bench_characteristic.py [--programme FILE] [--keep DIR]

Prints numbers; no pass/fail.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros.cli import main as cli

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--programme', default=None)
    parser.add_argument('--keep', default=None, help='write the outputs here (kept)')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep or tmp)
        started = time.monotonic()
        assert cli(['characteristic', str(ROOT / 'examples' / 'index_tests.csv'), '--out',
                    str(out / 'characteristic')]) == 0
        print(f'characteristic built in {time.monotonic() - started:.1f} s')
        summaries = []
        for name, unit in (('original', None), ('rebuilt', out / 'characteristic' / 'unit.yaml')):
            command = ['prequal', '--out', str(out / name), '--workers', '1']
            command += ['--programme', args.programme] if args.programme else []
            command += ['--unit', str(unit)] if unit else []
            started = time.monotonic()
            cli(command)
            print(f'prequal on the {name} unit: {time.monotonic() - started:.0f} s')
            summaries.append(json.loads((out / name / 'results.json').read_text())['summary'])
        original, rebuilt = summaries
        worst = 0.0
        for product, a in original.items():
            b = rebuilt[product]
            print(f'{product}: {a["status"]} / {b["status"]}; prequalified '
                  f'{a["prequalified_capacity_mw"]:.3f} / {b["prequalified_capacity_mw"]:.3f} MW')
            for pa, pb in zip(a['points'], b['points']):
                ca, cb = pa['capacity_mw'], pb['capacity_mw']
                rel = (cb / ca - 1) if ca else 0.0
                worst = max(worst, abs(rel), abs(pb['dP_theo_mw'] / pa['dP_theo_mw'] - 1))
                print(f'  {pa["test"]:<16} Y0 {pa["operating_point"]["load_gv"]:<5g} dP_theo '
                      f'{pa["dP_theo_mw"]:.3f} / {pb["dP_theo_mw"]:.3f} MW, capacity '
                      f'{ca if ca is None else round(ca, 3)} / {cb if cb is None else round(cb, 3)}'
                      f' MW ({100 * rel:+.2f} %)')
        print(f'largest relative difference: {100 * worst:.2f} %')


if __name__ == '__main__':
    main()
