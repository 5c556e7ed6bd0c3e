"""
Demonstration of `kaplan-fcr identify` on a realistic test set (issue 8, item 5, "Done when").

Generates field logs with our own model at parameters the fit does not know (servo time
constants, delays, backlash and T_W differ from the study unit), adds power-transducer noise
(uniform, +-0.5 % of the reading), exports them at 10 Hz as TSO CSVs, runs `identify` from
the study unit with the default parameter set, and prints per parameter the truth, the fitted
value, the interval and whether it was recovered; per log the fit error against the noise.

    .venv/bin/python tools/identify_demo.py --out /tmp/identify_demo          # full set
    .venv/bin/python tools/identify_demo.py --out /tmp/identify_demo --quick  # short logs

The full set simulates about 40 CPU-minutes; --quick (a 200 s FCR-N step log, six periods of
the 25 s FCR-N sine, a 90 s FCR-D up ramp log) a few.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from kaplan_fcr_ros import DT
from kaplan_fcr_ros.identify import identify
from kaplan_fcr_ros.identify.synthetic import write_log
from kaplan_fcr_ros.signals.sequences import Signal, sine
from kaplan_fcr_ros.unit_config import UnitConfig

TRUTH = {
    'guide_vane_servo.time_constant_s': 0.6, 'guide_vane_servo.delay_s': 0.3,
    'guide_vane_servo.backlash_pu': 0.005,
    'runner_servo.time_constant_s': 1.1, 'runner_servo.delay_s': 0.8,
    'runner_servo.backlash_pu': 0.002,
    'waterway.water_time_constant_s': 1.5,
}


def logs(out, truth, quick):
    """(path, droop) of each generated log."""
    made = []
    if quick:
        t = np.arange(int(200 / DT)) * DT
        f = np.where(t < 20, 50.0, np.where(t < 80, 49.9, np.where(t < 140, 50.1, 50.0)))
        made.append((write_log(out / 'n_step', 'replay:steps', 0.6, 0.0133, truth,
                               signal=Signal(t, f, {'kind': 'replay'}), seed=1), 0.0133))
        s = sine('fcr-n', 25.0, periods=6)
        made.append((write_log(out / 'n_sine', 'fcr-n-sine:25', 0.6, 0.04, truth, signal=s,
                               seed=2), 0.04))
        # FCR-D up: 49.9 Hz, ramp at 0.24 Hz/s to 49.5 Hz, hold, back to 49.9 Hz (LFSM and
        # mode shifting on, as in the TSOs' ramp test)
        t = np.arange(int(90 / DT)) * DT
        f = np.interp(t, [0, 10, 10 + 0.4 / 0.24, 50, 50 + 0.4 / 0.24, 90],
                      [49.9, 49.9, 49.5, 49.5, 49.9, 49.9])
        made.append((write_log(out / 'd_up_ramp', 'fcr-d-up-ramp', 0.45, 0.04, truth,
                               signal=Signal(t, f, {'kind': 'ramp'}), test_type='Ramp',
                               seed=3), 0.04))
        return made
    made.append((write_log(out / 'n_step', 'fcr-n-step', 0.6, 0.0133, truth, seed=1), 0.0133))
    made.append((write_log(out / 'd_up_ramp', 'fcr-d-up-ramp', 0.45, 0.04, truth, seed=2),
                 0.04))
    for i, period in enumerate((10, 25, 60)):
        made.append((write_log(out / f'n_sine_{period}', f'fcr-n-sine:{period}', 0.6, 0.04,
                               truth, seed=3 + i), 0.04))
    return made


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--out', default='/tmp/identify_demo')
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--max-nfev', type=int, default=25)
    args = parser.parse_args()
    out = Path(args.out)
    base = UnitConfig.load()
    truth = base.with_overrides(TRUTH)
    started = time.monotonic()
    made = logs(out / 'logs', truth, args.quick)
    generated = time.monotonic() - started
    result, (unit_path, json_path, _html) = identify(
        [p for p, _ in made], base, None, out / 'fit', droop=[d for _, d in made],
        max_nfev=args.max_nfev)
    print(f'logs generated in {generated:.0f} s; identify took {result["timing_s"]["total"]:.0f}'
          f' s ({result["simulate_calls"]} simulate calls, {result["lanes"]} lanes)')
    print(f'{"key":<40}{"start":>9}{"truth":>9}{"value":>9}  {"CI":<21} det  in CI  '
          'within tol  determined by one log')
    summary = {}
    for key, p in result['parameters'].items():
        t = truth.get(key)
        in_ci = p['ci'][0] - 1e-12 <= t <= p['ci'][1] + 1e-12
        tol = 0.0015 if key.endswith('_pu') else 0.15 * abs(t)
        ok = abs(p['value'] - t) <= tol + 1e-12
        summary[key] = {'truth': t, 'in_ci': in_ci, 'within_tolerance': ok}
        ci = f'[{p["ci"][0]:.4g}, {p["ci"][1]:.4g}]'
        print(f'{key:<40}{p["start"]:>9.4g}{t:>9.4g}{p["value"]:>9.4g}  {ci:<21} '
              f'{"yes" if p["determined"] else "no ":<4} {"yes" if in_ci else "NO ":<5} '
              f'{"yes" if ok else "NO ":<11} {", ".join(p["determined_by_one_log"]) or "-"}')
    for t in result['tests']:
        print(f'{t["test"]:<28} rms {t["rms_start_mw"]:.3f} -> {t["rms_mw"]:.3f} MW, noise '
              f'{t["noise_mw"]:.3f} MW, within twice the noise: {t["within_twice_noise"]}')
    (out / 'demo_summary.json').write_text(json.dumps(summary, indent=1))
    print(f'fitted unit: {unit_path}\nresults: {json_path}')


if __name__ == '__main__':
    main()
