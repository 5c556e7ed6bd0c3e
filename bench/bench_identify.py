"""
Identification honesty and the runner servo (issue 18, items 1 and 2): the cases of the issue
on logs made by our own model at a "truth" unit the fit does not know (an 80 s FCR-N step log
at 1.33 % droop and four periods of the 25 s FCR-N sine at 4 %, 10 Hz, power noise +-0.5 % of
the reading, GV and blade noise +-0.1 % of travel; test_identify_honesty.py uses the same),
each fitted with and without the GV and blade columns. Prints per parameter the truth, value,
interval, verdict and reason, per log and signal the residual against the noise, and the
model check; plus timings.

    python bench/bench_identify.py                    # all cases
    python bench/bench_identify.py --case runner      # one: correct, mismatch, unexcited, runner
    python bench/bench_identify.py --case runner --all-keys   # the default key set (slow)

Prints numbers; no pass/fail.
"""

import argparse
import tempfile
import time
from pathlib import Path

from kaplan_fcr_ros.identify import identify
from kaplan_fcr_ros.identify.synthetic import steps_signal, write_log
from kaplan_fcr_ros.signals.sequences import sine as sine_signal
from kaplan_fcr_ros.unit_config import UnitConfig

BASE = UnitConfig.load()
GV = 'guide_vane_servo.'
CASES = {
    # keys fitted, truth, start overrides, global samples, logs
    'correct': ([GV + 'time_constant_s', GV + 'delay_s', 'waterway.water_time_constant_s',
                 GV + 'backlash_pu'],
                {GV + 'time_constant_s': 0.6, GV + 'delay_s': 0.3,
                 'waterway.water_time_constant_s': 1.5, GV + 'backlash_pu': 0.006}, {}, 8,
                'both'),
    'mismatch': ([GV + 'time_constant_s', GV + 'delay_s', 'waterway.water_time_constant_s',
                  GV + 'backlash_pu'],
                 {GV + 'time_constant_s': 0.5, 'waterway.water_time_constant_s': 1.6,
                  GV + 'rate_close_pu_s': 0.03}, {}, 8, 'both'),
    'unexcited': ([GV + 'time_constant_s', GV + 'rate_open_pu_s'],
                  {GV + 'time_constant_s': 0.6, GV + 'rate_open_pu_s': 0.08},
                  {GV + 'rate_open_pu_s': 0.015}, 0, 'step'),
    'runner': ([GV + 'time_constant_s', GV + 'delay_s', 'runner_servo.time_constant_s',
                'runner_servo.delay_s', 'waterway.water_time_constant_s'],
               {GV + 'time_constant_s': 0.6, GV + 'delay_s': 0.3,
                'runner_servo.time_constant_s': 1.1, 'runner_servo.delay_s': 0.8,
                'waterway.water_time_constant_s': 1.5}, {}, 8, 'both'),
}


def run_case(name, folder, all_keys=False):
    keys, truth, start, samples, which = CASES[name]
    if all_keys:
        keys = None
    unit = BASE.with_overrides(truth)
    step = write_log(folder / 'steps', 'replay:steps', 0.6, 0.0133, unit, signal=steps_signal(),
                     seed=1)
    sine = write_log(folder / 'sines', 'fcr-n-sine:25', 0.6, 0.04, unit,
                     signal=sine_signal('fcr-n', 25.0, periods=4), seed=2)
    paths, droops = ([step, sine], [0.0133, 0.04]) if which == 'both' else ([step], 0.0133)
    for positions in (True, False):
        started = time.monotonic()
        result, _paths = identify(paths, BASE.with_overrides(start), keys,
                                  folder / f'out_{positions}', droop=droops,
                                  global_samples=samples, max_nfev=15, positions=positions)
        print(f'\n== {name}, {"power + GV + blade" if positions else "power only"}: '
              f'{time.monotonic() - started:.1f} s, {result["simulate_calls"]} simulate calls,'
              f' {result["lanes"]} lanes')
        for key, p in result['parameters'].items():
            t = truth.get(key, BASE.get(key))
            inside = p['ci'][0] <= t <= p['ci'][1]
            error = f'{100 * (p["fitted_value"] - t) / t:+.2f} %' if t else \
                f'{p["fitted_value"] - t:+.3g}'
            print(f'  {key:<36} truth {t:<7.4g} value {p["value"]:<8.4g} (fitted '
                  f'{p["fitted_value"]:.4g}, {error}) ci '
                  f'[{p["ci"][0]:.4g}, {p["ci"][1]:.4g}] {"holds" if inside else "EXCLUDES"}'
                  f' truth; profile [{p["ci_profile"][0]:.4g}, {p["ci_profile"][1]:.4g}],'
                  f' Jacobian [{p["ci_jacobian"][0]:.4g}, {p["ci_jacobian"][1]:.4g}]; '
                  f'{"determined" if p["determined"] else "NOT determined: " + p["reason"]}')
        for test in result['tests']:
            for signal, c in test['check'].items():
                print(f'  {test["name"][:24]:<24} {signal:<13} rms {c["rms"]:.4g} noise '
                      f'{c["noise"]:.4g} ratio {c["ratio"]:.2f} Ljung-Box p '
                      f'{c["ljung_box_p"]:.2g} misfits {c["misfits"] or "-"}')
            print(f'    noise from {test["noise_source"]}')
        print(f'  model check: {result["model_check"]["text"][:400]}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--case', choices=list(CASES), action='append')
    parser.add_argument('--all-keys', action='store_true',
                        help='fit the default key set (both servos, waterway)')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.case or list(CASES):
            run_case(name, Path(tmp) / name, args.all_keys)


if __name__ == '__main__':
    main()
