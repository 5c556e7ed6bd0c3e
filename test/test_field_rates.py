"""
Field files at the TSOs' logging rates (5 Hz minimum for FCR-N, 10 Hz for FCR-D) score to the
same values as the 100 Hz original, within the sampling error.

The files are made from our own runs: `export-csv --rate R` of a bag (power written to
0.01 MW, frequency to 0.001 Hz, the TSO resolution) and direct decimation of the bag's arrays
(no rounding, first sample dropped so the grid is not aligned with the events). The reference
is the bag scored with its own event times (run metadata).

Tolerances, derived per quantity from the 100 Hz original (dt = 1/R, dt0 = 0.01 s, q = 0.005 MW
half the written power resolution, 0 for direct decimation; over an interval: S = max |dP/dt|,
C = max |d2P/dt2|, TV = total variation sum |dP|, A = max |P - mean P|):

- event times: a window end (a step, or a ramp start ending the previous hold; the last hold
  ends with the last record) moves by at most d = dt; a ramp start is found where the sampled,
  centred-smoothed frequency crosses half-way, exact on a linear ramp but for the 0.0005 Hz
  rounding of the frequency: d0 = 0.0005 Hz / rate + 1 ms;
- a mean over a window of length L (``P_ss``, baselines): q + ((dt + dt0) TV + 2 d A) / L (the
  sample sums differ by at most a step's variation per sample; the ends move by d); a
  difference of two means (Requirements 1, 1b) the sum of both;
- a value at a time after a ramp start (``dP_7.5s``, ``dP_nadir``): q + S d0 plus the linear
  interpolation error min(S dt/2, C dt^2/8), plus the baseline mean's error;
- an integral over T (``E_7.5s``, ``E_overshoot`` up to its running maximum): T times the
  level error (q, the baseline's, and for ``E_overshoot`` the nadir level's), plus d0 times the
  integrand at both ends, plus (dt + dt0) TV / 2 for the two trapezoid sums;
- the minimum after 7.5 s (drop-back): the sampled minimum misses the true one by S dt;
- the retained activation (a ratio of means near 1): the two means' errors over the activation;
- times of the performance-mode flags (Requirement 13): one sample of each, dt + dt0; the
  deviation at switch-on moves with the ramp-1 rate over that time, plus 0.0005 Hz rounding.
"""

import functools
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


# `kaplan-fcr run ... --out DIR --json FILE`, each run once per session (conftest.py cli_run):
# (bag, the run's own results). The tests only read the bags.

@pytest.fixture
def step(cli_run):
    return cli_run('fcr-n-step', '--load', '0.6', '--droop', '0.0133')


@pytest.fixture
def ramp(cli_run):
    # With FCR-N beside FCR-D: combination ramps 7 and 8 (Requirement 1b).
    return cli_run('fcr-d-up-ramp', '--load', '0.45', '--droop', '0.08', '--fcr-n-droop', '0.04')


def _values(result):
    return {(r['requirement'], r['quantity']): r['value'] for r in result['results']}


@functools.lru_cache(maxsize=None)
def _loaded(bag):
    """load_bag(bag), read once per bag (the session's bags: nothing writes them; callers
    do not change what it returns)."""
    return load_bag(bag)


@functools.lru_cache(maxsize=None)
def slope_of(bag):
    """Slope(bag), computed once per bag (17 tests ask for the same two)."""
    return Slope(bag)


class Slope:
    """Derivatives, variation and spread of the 100 Hz original's power over intervals."""

    def __init__(self, bag):
        t, signals, meta, _ = _loaded(bag)
        self.t, self.p, self.meta = t, signals['power_mw'], meta
        self.dp = np.abs(np.gradient(self.p, t))
        self.d2p = np.abs(np.gradient(np.gradient(self.p, t), t))

    def _mask(self, a, b):
        return (self.t >= a - 1e-9) & (self.t <= b + 1e-9)

    def S(self, a, b):
        return float(self.dp[self._mask(a, b)].max())

    def C(self, a, b):
        return float(self.d2p[self._mask(a, b)].max())

    def TV(self, a, b):
        return float(np.abs(np.diff(self.p[self._mask(a, b)])).sum())

    def A(self, a, b):
        seg = self.p[self._mask(a, b)]
        return float(np.abs(seg - seg.mean()).max())

    def at(self, time):
        return float(np.interp(time, self.t, self.p))

    def mean_tol(self, a, b, dt, q, d):
        return q + ((dt + DT0) * self.TV(a - d, b + d) + 2 * d * self.A(a - d, b + d)) / (b - a)

    def point_tol(self, time, dt, q, d0):
        s = self.S(time - dt, time + dt)
        return q + s * d0 + min(s * dt / 2, self.C(time - dt, time + dt) * dt ** 2 / 8)


def step_tolerances(slope, dt, q, window_s=60.0):
    windows = slope.meta['events']['windows']

    def mean_tol(label):
        end = windows[label][1]
        return slope.mean_tol(end - window_s, end, dt, q, dt)
    base = 0.5 * (mean_tol('P_ss0') + mean_tol('P_ss3'))
    return {('1', 'dP_ss_up'): mean_tol('P_ss1') + base,
            ('1', 'dP_ss_down'): mean_tol('P_ss2') + base}


def ramp_tolerances(slope, dt, q, edition='2025'):
    limits = load_edition(edition)['limits']
    r = {x['ramp']: x for x in slope.meta['events']['ramps']}
    w, base_w = 60.0, 10.0
    st = DT0 + dt

    def d0(n):
        return 0.0005 / r[n]['rate_hz_s'] + 1e-3

    def hold(n):
        end = r[n]['hold_until_s']
        return slope.mean_tol(end - w, end, dt, q, dt)

    def baseline(n):
        return slope.mean_tol(r[n]['start_s'] - base_w, r[n]['start_s'], dt, q, d0(n))
    tol = {('1', 'dP_ss'): hold(3) + hold(4)}
    for n in (7, 8):
        tol[('1b', f'dP_ss_ramp{n}')] = hold(n) + hold(6)
    act = limits['fcr_d_activation']
    t0, at = r[5]['start_s'], act['at_s']
    b5 = baseline(5)
    tol[('2', 'dP_7.5s')] = slope.point_tol(t0 + at, dt, q, d0(5)) + b5
    base5 = slope.at(t0 - base_w / 2)
    ends = abs(slope.at(t0) - base5) + abs(slope.at(t0 + at) - base5)
    tol[('3', 'E_7.5s')] = (at * (q + b5) + d0(5) * ends
                            + st * slope.TV(t0 - d0(5), t0 + at + d0(5)) / 2)
    tol[('drop-back', 'dP_min_after_7.5s')] = (q + b5
                                               + dt * slope.S(t0 + at, r[6]['start_s']))
    deact = limits['fcr_d_deactivation']
    t1 = r[1]['start_s']
    tn = t1 + deact['nadir_after_s']
    b1 = baseline(1)
    nadir = slope.point_tol(tn, dt, q, d0(1)) + b1
    tol[('4', 'dP_nadir')] = nadir
    span = deact['window_s']
    tol[('4', 'E_overshoot')] = (span * (nadir + q + b1) + d0(1) * 2 * abs(slope.at(tn) - slope.at(t1 - 5))
                                 + st * slope.TV(tn, tn + span) / 2)
    # A ratio near 1 of two means to the activation |P_ss,3 - baseline|.
    activation = abs(slope.at(r[3]['hold_until_s'] - 1) - slope.at(r[3]['start_s'] - 1))
    hold3 = slope.mean_tol(r[3]['end_s'] + 60, r[3]['hold_until_s'], dt, q, dt)
    tol[('12', 'activation_retained')] = 2 * (hold3 + hold(3) + baseline(3)) / activation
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
    slope = slope_of(bag)
    code, got, _ = _export_and_score(tmp_path, bag, rate, '--capacity',
                                     repr(online['capacity_mw']))
    assert code == 0
    _compare(online, got, step_tolerances(slope, 1.0 / rate, 0.005), f'{rate} Hz')


@pytest.mark.parametrize('rate', RATES)
def test_exported_ramp_file_scores_as_the_original(tmp_path, ramp, rate):
    bag, online = ramp
    slope = slope_of(bag)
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
    fcr_n = slope_of(bag).meta['fcr_n_capacity_mw']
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
    t, signals, meta, _ = _loaded(bag)
    step = int(round(100 / rate))
    idx = slice(offset, None, step)
    t = t[idx].copy()  # copies: the loaded arrays are shared (_loaded)
    signals = {k: v[idx].copy() for k, v in signals.items()}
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
        slope = slope_of(bag)
        t, signals, meta = _decimate(bag, rate)
        got = score_run(t, signals, meta).to_dict()
        _compare(online, got, tolerances(slope, 1.0 / rate, 0.0), f'{meta["test"]} {rate} Hz')
