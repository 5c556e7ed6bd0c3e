"""
The study's qualitative sensitivity findings (docs/model.md, "Parameter domains" and the
findings below it), checked on a small uniform sample over the study's domains: standardized
regression coefficients (kaplan_fcr_ros.study.analysis) of the outputs each finding is about.

    .venv/bin/python bench/bench_study_findings.py [N] [--out DIR]   # default N = 100

Prints the time, the top coefficients per output and, per finding, whether the sample shows
it (exit 0 whatever the verdicts: this is a study, not a gate). With 13 parameters a
coefficient's sampling error is about 1/sqrt(N) (0.1 at N = 100): finer distinctions need the
issue's 500 sets.
"""

import argparse
import resource
import sys
import time
from pathlib import Path

from kaplan_fcr_ros.study import analysis
from kaplan_fcr_ros.study.evaluate import evaluate_sets
from kaplan_fcr_ros.study.spec import parse_spec

GV, RUN = 'guide_vane_servo', 'runner_servo'
#: docs/model.md, "Parameter domains (the study's sensitivity analysis, uniform sampling)".
DOMAINS = {'waterway.water_time_constant_s': (0.01, 2.0)}
for servo in (GV, RUN):
    DOMAINS.update({f'{servo}.time_constant_s': (0.1, 1.0), f'{servo}.delay_s': (0.0, 1.0),
                    f'{servo}.backlash_pu': (0.0, 0.012),
                    f'{servo}.rate_open_pu_s': (0.02, 0.18),
                    f'{servo}.rate_close_pu_s': (0.02, 0.18),
                    f'{servo}.dead_band_pu': (0.0, 0.012)})
STEP = 'fcr-n-step_Y0.6_Ep0.0133'
RAMP = 'fcr-d-up-ramp_Y0.45_Ep0.04'
TESTS = [{'id': 'step', 'test': 'fcr-n-step', 'initial_gv': 0.6, 'droop': 0.0133},
         {'id': 'ramp', 'test': 'fcr-d-up-ramp', 'initial_gv': 0.45, 'droop': 0.04},
         {'id': 'sine', 'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04,
          'periods': [10, 25, 60]}]


def _top(records, output, k=3):
    items = [r for r in records if r['output'] == output and r['src'] == r['src']]
    return sorted(items, key=lambda r: -abs(r['src']))[:k]


def _src(records, output, parameter):
    return next((r['src'] for r in records if r['output'] == output and
                 r['parameter'] == parameter), float('nan'))


def findings(records):
    """``[(finding, shown, evidence)]`` for the four findings of docs/model.md."""
    out = []
    # 1. Steady-state activation: GV backlash and dead band, nearly identical effect.
    for q in ('dP_ss_up', 'dP_ss_down'):
        name = f'{STEP}.{q}.margin'
        top = {r['parameter'] for r in _top(records, name, 2)}
        bl, db = abs(_src(records, name, f'{GV}.backlash_pu')), \
            abs(_src(records, name, f'{GV}.dead_band_pu'))
        shown = top == {f'{GV}.backlash_pu', f'{GV}.dead_band_pu'} and \
            0.67 < bl / db < 1.5
        out.append((f'steady-state activation ({q}) is governed by GV backlash and dead band '
                    'alike', shown, f'|SRC| BL {bl:.2f}, DB {db:.2f}'))
    # 2. Runner parameters barely matter, except rate limits in low-droop fast ramps.
    records = [r for r in records if r['src'] == r['src']]  # NaN: too few sets to fit
    if not records:
        return [('any finding', False, 'too few sets for a fit (need more than 14)')]
    runner = [r for r in records if r['parameter'].startswith(RUN) and
              not r['parameter'].endswith(('rate_open_pu_s', 'rate_close_pu_s'))]
    worst = max(runner, key=lambda r: abs(r['src']))
    out.append(('runner T_s, delay, backlash and dead band barely matter (|SRC| < 0.2 for '
                'every output)', abs(worst['src']) < 0.2,
                f'largest {worst["parameter"]} on {worst["output"]}: {worst["src"]:+.2f}'))
    rates = max((r for r in records if r['parameter'].startswith(RUN) and
                 r['parameter'].endswith('rate_open_pu_s') and r['output'].startswith(RAMP)),
                key=lambda r: abs(r['src']))
    out.append(('runner opening rate matters in the 4 % droop FCR-D ramp (|SRC| >= 0.2 for '
                'one of its outputs)', abs(rates['src']) >= 0.2,
                f'largest on {rates["output"]}: {rates["src"]:+.2f}'))
    # 3. T_W, GV T_s and GV delay dominate the 7.5 s energy and the overshoot energy.
    wanted = {'waterway.water_time_constant_s', f'{GV}.time_constant_s', f'{GV}.delay_s'}
    for q in ('E_7.5s', 'E_overshoot'):
        name = f'{RAMP}.{q}.margin'
        top = _top(records, name, 3)
        hits = sum(r['parameter'] in wanted for r in top)
        out.append((f'{q} is dominated by T_W, GV T_s and GV delay (2 of the top 3)',
                    hits >= 2, ', '.join(f'{r["parameter"]} {r["src"]:+.2f}' for r in top)))
    # 4. Backlash and T_W dominate the frequency-domain margins.
    for q in ('stability_margin', 'performance_margin'):
        name = f'fcr-n-sine.{q}.margin'
        top = _top(records, name, 2)
        names = {r['parameter'] for r in top}
        shown = 'waterway.water_time_constant_s' in names and \
            bool(names & {f'{GV}.backlash_pu', f'{RUN}.backlash_pu', f'{GV}.dead_band_pu'})
        out.append((f'{q} is dominated by backlash and T_W (top 2)', shown,
                    ', '.join(f'{r["parameter"]} {r["src"]:+.2f}' for r in top)))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('n', nargs='?', type=int, default=100)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--out', default=None, help='write table.csv and the report here')
    args = parser.parse_args(argv)
    spec = parse_spec({'name': 'findings', 'edition': 2023, 't_fme': 0, 'tests': TESTS,
                       'sample': {'n': args.n, 'seed': args.seed, 'parameters': {
                           k: {'uniform': list(v)} for k, v in DOMAINS.items()}}})
    started = time.monotonic()
    rows = evaluate_sets(spec.unit, spec.sets(), spec.tests, spec.edition, spec.t_fme)
    elapsed = time.monotonic() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'{len(rows)} sets x {len(rows and TESTS)} tests in {elapsed:.0f} s '
          f'({len(rows) / elapsed:.2f} sets/s), peak RSS {peak:.0f} MB')
    records = analysis.sensitivity(rows)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        analysis.write_csv(out / 'table.csv', rows)
        from kaplan_fcr_ros.study.report import write_study_report
        print(f'report: {write_study_report(out, rows, spec.resolved())}')
    for name in dict.fromkeys(r['output'] for r in records):
        top = _top(records, name)
        if name.endswith('.margin') and top:
            print(f'  {name:<50} R2 {top[0]["r2"]:.2f}: ' +
                  ', '.join(f'{r["parameter"]} {r["src"]:+.2f}' for r in top))
    for text, shown, evidence in findings(records):
        print(f'{"shown    " if shown else "NOT shown"}  {text}: {evidence}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
