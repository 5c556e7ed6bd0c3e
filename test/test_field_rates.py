"""
Field files at the TSOs' logging rates (5 Hz minimum for FCR-N, 10 Hz for FCR-D) score to the
same values as the 100 Hz original, within the sampling error.

The files are made from our own runs: `export-csv --rate R` of a bag (power written to
0.01 MW, frequency to 0.001 Hz, as the TSO resolution) and direct decimation of the bag's
arrays (no rounding, first sample dropped so the grid is not aligned with the events). The
reference is the bag scored with its own event times (run metadata).

Tolerances, derived per quantity (dt = 1/R, dt0 = 0.01 s of the original, q = 0.005 MW half
the written resolution, 0 for direct decimation; S = max |dP/dt| of the original over the
relevant interval, computed from the 100 Hz data):

- a mean over a window (``P_ss``, baselines): the window ends are found in the file to within
  one sample and the mean is a sample sum: ``q + (dt + dt0) S``; a difference of two means
  (Requirements 1, 1b) twice that;
- a value at a time (``dP_7.5s``, ``dP_nadir``): the event time is found to within a sample,
  interpolation adds at most ``dt S``: ``q + 2 dt S`` plus the baseline's mean error;
- an integral over ``T`` (``E_7.5s``, ``E_overshoot``): ``T`` times the level error, plus the
  start time error times the integrand at both ends, plus ``T (dt + dt0) S`` for the sum;
- a minimum over an interval (drop-back): the sampled minimum misses the true one by at most
  ``dt S``;
- times of the performance-mode flags (Requirement 13): one sample of each, ``dt + dt0``; the
  deviation at switch-on moves with the ramp-1 rate over that time, plus 0.0005 Hz rounding.
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.events import detect_ramp_events, detect_step_windows
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.signals.editions import load_edition

RATES = [5, 10, 25, 100]
DT0 = 0.01


def _run(tmp, *args):
    out, js = tmp / 'runs', tmp / 'run.json'
    assert main(['run', *args, '--out', str(out), '--json', str(js)]) == 0
    (bag,) = [p for p in out.iterdir() if p.is_dir()]
    return bag, json.loads(js.read_text())[0]


@pytest.fixture(scope='module')
def step(tmp_path_factory):
    return _run(tmp_path_factory.mktemp('step'), 'fcr-n-step', '--load', '0.6',
                '--droop', '0.0133')


@pytest.fixture(scope='module')
def ramp(tmp_path_factory):
    # With FCR-N beside FCR-D: combination ramps 7 and 8 (Requirement 1b).
    return _run(tmp_path_factory.mktemp('ramp'), 'fcr-d-up-ramp', '--load', '0.45',
                '--droop', '0.08', '--fcr-n-droop', '0.04')


def _values(result):
    return {(r['requirement'], r['quantity']): r['value'] for r in result['results']}


class Slope:
    """max |dP/dt| of the 100 Hz original over intervals."""

    def __init__(self, bag):
        t, signals, meta, _ = load_bag(bag)
        self.t, self.p, self.meta = t, signals['power_mw'], meta
        self.dp = np.abs(np.gradient(self.p, t))

    def over(self, a, b):
        mask = (self.t >= a - 1.0) & (self.t <= b + 1.0)
        return float(self.dp[mask].max())

    def at(self, time):
        return float(np.interp(time, self.t, self.p))


def step_tolerances(slope, dt, q, window_s=60.0):
    windows = slope.meta['events']['windows']

    def mean_tol(label):
        end = windows[label][1]
        return q + (dt + DT0) * slope.over(end - window_s, end)
    base = 0.5 * (mean_tol('P_ss0') + mean_tol('P_ss3'))
    return {('1', 'dP_ss_up'): mean_tol('P_ss1') + base,
            ('1', 'dP_ss_down'): mean_tol('P_ss2') + base}


def ramp_tolerances(slope, dt, q, edition='2025'):
    limits = load_edition(edition)['limits']
    r = {x['ramp']: x for x in slope.meta['events']['ramps']}
    w, base_w = 60.0, 10.0
    st = DT0 + dt

    def mean_tol(end, length):
        return q + st * slope.over(end - length, end)

    def hold(n):
        return mean_tol(r[n]['hold_until_s'], w)
    tol = {('1', 'dP_ss'): hold(3) + hold(4)}
    for n in (7, 8):
        tol[('1b', f'dP_ss_ramp{n}')] = hold(n) + hold(6)
    act = limits['fcr_d_activation']
    t0, at = r[5]['start_s'], act['at_s']
    b5 = mean_tol(t0, base_w)
    point = q + 2 * dt * slope.over(t0 + at - dt, t0 + at + dt) + b5
    tol[('2', 'dP_7.5s')] = point
    ends = abs(slope.at(t0) - slope.at(t0 - 1)) + abs(slope.at(t0 + at) - slope.at(t0 - 1))
    tol[('3', 'E_7.5s')] = at * (q + b5) + dt * ends + at * st * slope.over(t0, t0 + at)
    tol[('drop-back', 'dP_min_after_7.5s')] = (q + b5 + dt * slope.over(t0 + at, r[6]['start_s']))
    deact = limits['fcr_d_deactivation']
    t1 = r[1]['start_s']
    tn = t1 + deact['nadir_after_s']
    b1 = mean_tol(t1, base_w)
    nadir = q + 2 * dt * slope.over(tn - dt, tn + dt) + b1
    tol[('4', 'dP_nadir')] = nadir
    window = deact['window_s']
    tol[('4', 'E_overshoot')] = window * (nadir + q + b1) + window * st * slope.over(tn, tn + window)
    # Ratio of two means to the activation (about |P_ss,3 - baseline|, here > 4 MW).
    activation = abs(slope.at(r[3]['hold_until_s'] - 1) - slope.at(r[3]['start_s'] - 1))
    tol[('12', 'activation_retained')] = 4 * (q + st * slope.over(r[3]['end_s'],
                                                                   r[3]['hold_until_s'])) / activation
    for quantity in ('performance_on_max_s', 'performance_block_min_s',
                     'performance_block_max_s'):
        tol[('13', quantity)] = st + 1e-6
    tol[('13', 'switch_on_deviation_hz')] = r[1]['rate_hz_s'] * st + 0.0005 + 1e-6
    tol[('13', 'mode_sequence')] = 0.0
    return tol


def _compare(reference, got, tolerances, label):
    want, have = _values(reference), _values(got)
    assert got['evaluable'], (label, got['notes'])
    assert set(want) == set(have), label
    for key, tol in tolerances.items():
        assert abs(have[key] - want[key]) <= tol, (label, key, have[key], want[key], tol)
    # Every quantity with a number is covered by a tolerance above (or is exact).
    assert {k for k, v in want.items() if v is not None} <= set(tolerances), label
    # Same verdicts where the original is not within the sampling error of its limit.
    for row_want, row_have in zip(reference['results'], got['results']):
        key = (row_want['requirement'], row_want['quantity'])
        limit = row_want['limit']
        if limit is None or row_want['passed'] is None:
            continue
        bounds = limit if isinstance(limit, list) else [limit]
        distance = min(abs(row_want['value'] - b) for b in bounds)
        if distance > 2 * tolerances[key]:
            assert row_have['passed'] == row_want['passed'], (label, key)


def _export_and_score(tmp_path, bag, rate, *score_args):
    csv_dir = tmp_path / f'csv{rate}'
    assert main(['export-csv', str(bag), '--out', str(csv_dir), '--rate', str(rate)]) == 0
    (csv,) = csv_dir.glob('*.csv')
    assert f'_{rate}Hz_' in csv.name
    js = tmp_path / f'score{rate}.json'
    code = main(['score', str(csv), *score_args, '--json', str(js)])
    return code, json.loads(js.read_text())[0], csv


@pytest.mark.parametrize('rate', RATES)
def test_exported_step_file_scores_as_the_original(tmp_path, step, rate):
    bag, online = step
    slope = Slope(bag)
    code, got, _ = _export_and_score(tmp_path, bag, rate, '--capacity',
                                     repr(online['capacity_mw']))
    assert code == 0
    _compare(online, got, step_tolerances(slope, 1.0 / rate, 0.005), f'{rate} Hz')


@pytest.mark.parametrize('rate', RATES)
def test_exported_ramp_file_scores_as_the_original(tmp_path, ramp, rate):
    bag, online = ramp
    slope = Slope(bag)
    fcr_n = slope.meta['fcr_n_capacity_mw']
    code, got, _ = _export_and_score(tmp_path, bag, rate, '--capacity',
                                     repr(online['capacity_mw']), '--fcr-n-capacity',
                                     repr(fcr_n))
    assert code == 0
    _compare(online, got, ramp_tolerances(slope, 1.0 / rate, 0.005), f'{rate} Hz')
    assert got['reduction']['k_red_ss'] == pytest.approx(online['reduction']['k_red_ss'],
                                                         abs=0.002)


def test_export_at_10_hz_round_trips_through_score_and_import(tmp_path, ramp):
    # The report: `export-csv --rate 10` of our own bag gave a file `score` rejected
    # ("data cover only 0.0-1649.9 s"). Now it scores, directly and through import-csv.
    bag, online = ramp
    fcr_n = Slope(bag).meta['fcr_n_capacity_mw']
    args = ['--capacity', repr(online['capacity_mw']), '--fcr-n-capacity', repr(fcr_n)]
    code, direct, csv = _export_and_score(tmp_path, bag, 10, *args)
    assert code == 0 and direct['evaluable'], direct['notes']
    assert main(['import-csv', str(csv), *args, '--out', str(tmp_path / 'imported')]) == 0
    (bag2,) = list((tmp_path / 'imported').iterdir())
    js = tmp_path / 'again.json'
    assert main(['score', str(bag2), '--json', str(js)]) == 0
    again = json.loads(js.read_text())[0]
    assert again['evaluable'] and _values(again) == _values(direct)


def _decimate(bag, rate, offset=1):
    t, signals, meta, _ = load_bag(bag)
    step = int(round(100 / rate))
    idx = slice(offset, None, step)
    t = t[idx]
    signals = {k: v[idx] for k, v in signals.items()}
    meta = dict(meta)
    f = signals['frequency']
    if meta['kind'] == 'step':
        meta['events'] = {'windows': {k: list(v) for k, v in
                                      detect_step_windows(t, f, meta['edition']).items()}}
    else:
        meta['events'] = {'ramps': detect_ramp_events(t, f, meta['direction'],
                                                      meta['edition'])}
    return t, signals, meta


@pytest.mark.parametrize('rate', RATES)
def test_directly_decimated_data_score_as_the_original(step, ramp, rate):
    for (bag, online), tolerances in ((step, step_tolerances), (ramp, ramp_tolerances)):
        slope = Slope(bag)
        t, signals, meta = _decimate(bag, rate)
        got = score_run(t, signals, meta).to_dict()
        _compare(online, got, tolerances(slope, 1.0 / rate, 0.0), f'{meta["test"]} {rate} Hz')
