"""
Scoring field data as the TSOs would (issue 8, item 1), on synthetic signals with answers
from docs/requirements.md's equations: Requirement 1b never silent and reduced by K_red,ss,
holds stretched and shortened at 10 Hz, sine period from the file, edition values read from
the edition file, the FME assumption, Requirement 9 beyond the tested periods.
"""

import json

import numpy as np
import pytest
import yaml

from kaplan_fcr_ros.bag.tso_csv import write_tso_csv
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.events import detect_step_windows
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.evaluation.sine import score_sine_set
from kaplan_fcr_ros.prequal.programme import HARD, summarise
from kaplan_fcr_ros.signals.catalog import parse_test
from kaplan_fcr_ros.signals.editions import EDITIONS_DIR, load_edition
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp

D = 10.0      # FCR-D dP_theo (MW)
DN = 2.0      # FCR-N dP_theo (MW)
P0 = 30.0


def combination_ramp(direction='up', short_1b=0.0, rate_hz=10.0):
    """
    A unit with an instantaneous static response: FCR-D on its band (49.9-49.5 Hz up) and
    FCR-N on 49.9-50.1 Hz, sampled at ``rate_hz``. ``short_1b`` removes that fraction of the
    expected change in the combination holds (ramps 7, 8) only.
    """
    sig = fcr_d_ramp(direction, combination=True)
    step = int(round(100 / rate_hz))
    t, f = sig.t[::step], sig.f[::step]
    sign = 1.0 if direction == 'up' else -1.0
    dev = sign * (50.0 - f)
    act_d = np.clip((dev - 0.1) / 0.4, 0, 1)
    act_n = np.clip(dev / 0.1, -1, 1)
    ramps = {r['ramp']: r for r in sig.events['ramps']}
    p = P0 + sign * (D * act_d + DN * act_n)
    comb = t >= ramps[7]['start_s']
    p6 = P0 + sign * (D * 0 + DN * 0)  # at 50.0 Hz (ramp-6 hold) nothing is activated
    p[comb] = p6 + (1 - short_1b) * (p[comb] - p6)
    return t, f, p, sig.events['ramps']


def signals_with_modes(t, f, p, ramps, direction='up'):
    """Power, frequency and a well-behaved performance mode: on 10 s in ramps 1, 5 and 7."""
    r = {x['ramp']: x for x in ramps}
    modes = np.zeros_like(t, dtype=bool)
    for n, delay in ((1, 0.75), (5, 0.5), (7, 1.0)):  # each beyond the 0.2 Hz threshold
        modes[(t >= r[n]['start_s'] + delay) & (t < r[n]['start_s'] + delay + 10.0)] = True
    return {'frequency': f, 'power_mw': p, f'performance_{direction}': modes}


def ramp_meta(ramps, direction='up', fcr_n=None):
    return {'test': f'fcr-d-{direction}-ramp', 'kind': 'ramp', 'product': f'fcr-d-{direction}',
            'direction': direction, 'capacity_mw': D, 'edition': '2025',
            'fcr_n_capacity_mw': fcr_n, 'events': {'ramps': ramps},
            'operating_point': {'mode_shift': True}}


def rows(result):
    return {(r.requirement, r.quantity): r for r in result.results}


# --- Requirement 1b -------------------------------------------------------------------------


def test_1b_without_fcr_n_capacity_is_a_row_marked_not_evaluable_with_a_note():
    # The issue: a combination-ramp file scored `passed: true` with no 1b row and no note.
    t, f, p, ramps = combination_ramp()
    result = score_run(t, signals_with_modes(t, f, p, ramps), ramp_meta(ramps))
    q = rows(result)
    for n in (7, 8):
        row = q[('1b', f'dP_ss_ramp{n}')]
        assert row.passed is None and row.limit is None
        assert row.note.startswith('not evaluable') and '--fcr-n-capacity' in row.note
    # The measured change is still reported: ramp 7 at 49.7 Hz activates all of FCR-N and
    # half of FCR-D ((0.3 - 0.1)/0.4): DN + 0.5 D.
    assert q[('1b', 'dP_ss_ramp7')].value == pytest.approx(DN + 0.5 * D, abs=1e-9)
    assert any('1b' in n and 'FCR-N capacity' in n for n in result.notes)
    # A summary never prequalifies on a requirement it could not check.
    summary = summarise([result], [], '2025')['fcr-d-up']
    assert summary['not_evaluated'] == ['1b'] and not summary['prequalified']


def test_1b_with_fcr_n_capacity_matches_the_equation():
    t, f, p, ramps = combination_ramp('down')
    q = rows(score_run(t, {'frequency': f, 'power_mw': p}, ramp_meta(ramps, 'down', DN)))
    # requirements.md 1b: expected |dP_N| + (|df_X| - 0.1)/0.4 |dP_D|, df_7 = 0.3, df_8 = 0.11.
    for n, df in ((7, 0.3), (8, 0.11)):
        theo = DN + (df - 0.1) / 0.4 * D
        row = q[('1b', f'dP_ss_ramp{n}')]
        assert row.value == pytest.approx(-theo, abs=1e-9)
        assert row.limit == pytest.approx([theo * (-0.2 - 1), theo * (0.05 - 1)], abs=1e-9)
        assert row.passed


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_1b_shortfall_is_reduced_by_k_red_ss_not_a_hard_fail(direction):
    # 7 % short in the combination holds only: (0.93 theo) >= 0.95 theo K needs
    # K <= 0.93/0.95 = 0.97894 -> 0.978 on the 0.001 grid (Requirement 1 itself passes).
    t, f, p, ramps = combination_ramp(direction, short_1b=0.07)
    result = score_run(t, signals_with_modes(t, f, p, ramps, direction),
                       ramp_meta(ramps, direction, DN))
    q = rows(result)
    assert q[('1', 'dP_ss')].passed and q[('13', 'mode_sequence')].passed
    assert not q[('1b', 'dP_ss_ramp7')].passed
    assert result.reduction['k_red_ss'] == pytest.approx(0.978, abs=1e-9)
    assert result.reduction['k_red_ss_1b'] == pytest.approx(0.978, abs=1e-9)
    assert '1b' not in HARD
    summary = summarise([result], [], '2025')[f'fcr-d-{direction}']
    assert summary['requirements']['1b'] is False
    assert summary['failed_without_reduction'] == []
    # One ramp test is no complete set (core/completeness.py): not prequalified, but the
    # point's capacity is what the reduction gives it.
    assert summary['status'] == 'incomplete' and not summary['prequalified']
    assert summary['points'][0]['capacity_mw'] == pytest.approx(0.978 * D, abs=1e-9)


# --- holds at field rates ---------------------------------------------------------------------


def step_file_data(durations, rate_hz=10.0, up=1.0, down=1.0):
    """An FCR-N step sequence with the given hold durations (s) and a static response."""
    levels = [50.0, 49.95, 50.0, 49.9, 50.1, 50.0]
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    t = np.arange(0.0, edges[-1], 1.0 / rate_hz)
    f = np.empty_like(t)
    for level, a, b in zip(levels, edges, edges[1:]):
        f[(t >= a - 1e-9) & (t < b - 1e-9)] = level
    act = np.clip((50.0 - f) / 0.1, -1, 1)
    p = 25.0 + 3.0 * np.where(act > 0, up * act, down * act)
    return t, f, p


@pytest.mark.parametrize('durations', [
    [30, 30, 300, 300, 300, 300],      # nominal
    [30, 30, 300, 900, 900, 300],      # endurance holds
    [45, 30, 337, 410, 300, 255],      # stretched and shortened
    [30, 30, 65, 62, 61, 61],          # just over the 60 s averaging window
])
def test_step_holds_stretched_or_shortened_score_exactly_at_10_hz(durations):
    t, f, p = step_file_data(durations, up=0.97, down=1.1)
    windows = detect_step_windows(t, f)
    meta = {'test': 'fcr-n-step', 'kind': 'step', 'product': 'fcr-n', 'capacity_mw': 3.0,
            'edition': '2025', 'events': {'windows': {k: list(v) for k, v in windows.items()}}}
    result = score_run(t, {'frequency': f, 'power_mw': p}, meta)
    assert result.evaluable, result.notes
    q = rows(result)
    # The last hold ends with the last record, not one sample past it.
    assert windows['P_ss3'][1] == pytest.approx(t[-1], abs=1e-9)
    assert q[('1', 'dP_ss_up')].value == pytest.approx(0.97 * 3.0, abs=1e-9)
    assert q[('1', 'dP_ss_down')].value == pytest.approx(-1.1 * 3.0, abs=1e-9)


def test_hold_shorter_than_the_averaging_window_is_not_evaluable_naming_it():
    t, f, p = step_file_data([30, 30, 300, 50, 300, 300])
    windows = detect_step_windows(t, f)
    meta = {'test': 'fcr-n-step', 'kind': 'step', 'product': 'fcr-n', 'capacity_mw': 3.0,
            'edition': '2025', 'events': {'windows': {k: list(v) for k, v in windows.items()}}}
    result = score_run(t, {'frequency': f, 'power_mw': p}, meta)
    assert not result.evaluable
    assert 'hold P_ss1' in result.notes[0] and 'shorter than the 60 s' in result.notes[0]


@pytest.mark.parametrize('rate', [5, 10, 25])
def test_ramp_file_at_field_rate_is_evaluable_with_exact_steady_states(tmp_path, rate):
    # The issue: a 10 Hz FCR-D ramp file was not evaluable at all.
    t, f, p, _ = combination_ramp('up', rate_hz=rate)
    path = tmp_path / f'G1_FcrdUp_Ramp_SE3_UTC_000000-002730_{rate}Hz_20260101.csv'
    write_tso_csv(path, t, {'InsAcPow': p, 'GridFreq': f, 'ApplFreqSig': f})
    js = tmp_path / 'r.json'
    assert main(['score', str(path), '--capacity', str(D), '--fcr-n-capacity', str(DN),
                 '--json', str(js)]) == 0
    (result,) = json.loads(js.read_text())
    assert result['evaluable'], result['notes']
    values = {(r['requirement'], r['quantity']): r['value'] for r in result['results']}
    assert values[('1', 'dP_ss')] == pytest.approx(D, abs=1e-6)
    assert values[('1b', 'dP_ss_ramp7')] == pytest.approx(DN + 0.5 * D, abs=1e-6)


# --- sine period from the file ----------------------------------------------------------------


def sine_file(tmp_path, period, rate=10.0, gain=1.0, name_period=None, periods=4):
    t = np.arange(0, periods * period, 1.0 / rate)
    f = 50.0 + 0.1 * np.sin(2 * np.pi * t / period)
    p = 20.0 + gain * DN * (50.0 - f) / 0.1
    label = name_period if name_period is not None else period
    path = tmp_path / f'G1_Fcrn_Sine{label:g}_SE3_UTC_000000-000400_{rate:g}Hz_20260101.csv'
    write_tso_csv(path, t, {'InsAcPow': p, 'GridFreq': f, 'ApplFreqSig': f},
                  period_s=period)
    return path


def test_sine_test_named_without_period_takes_it_from_the_file(tmp_path):
    # The issue: `--test fcr-n-sine` on a file carrying its period was refused.
    path = sine_file(tmp_path, 40)
    js = tmp_path / 's.json'
    assert main(['score', str(path), '--test', 'fcr-n-sine', '--capacity', str(DN),
                 '--json', str(js), '--t-fme', '0']) == 0
    (result,) = json.loads(js.read_text())
    assert result['test'] == 'fcr-n-sine:40'
    # A pure droop response: |F| = (A_P/A_f)(0.1 Hz/|dP_theo|) = 1, in phase with e.
    assert result['sine'][0]['period_s'] == 40
    assert result['sine'][0]['gain_normalized'] == pytest.approx(1.0, abs=1e-4)


def test_sine_period_conflicting_with_the_file_is_an_input_error(tmp_path, capsys):
    path = sine_file(tmp_path, 40)
    assert main(['score', str(path), '--test', 'fcr-n-sine:60', '--capacity', '2']) == 2
    err = capsys.readouterr().err
    assert 'period of 60 s' in err and 'say 40 s' in err


def test_sine_period_message_names_the_test_not_a_placeholder():
    with pytest.raises(ValueError) as exc:
        parse_test('fcr-d-up-sine:abc')
    assert 'e.g. fcr-d-up-sine:40' in str(exc.value) and '{name}' not in str(exc.value)


# --- the FME assumption -----------------------------------------------------------------------


@pytest.mark.parametrize('options,gain_factor,in_loop', [
    ([], None, False),                 # default T_FME = 1 s: |F| x 1/|1 + j w|
    (['--fme-in-loop'], 1.0, True),    # FME in the loop: no correction
    (['--t-fme', '0'], 1.0, False),
])
def test_fme_assumption_is_chosen_written_and_printed(tmp_path, capsys, options, gain_factor,
                                                      in_loop):
    paths = [str(sine_file(tmp_path, period)) for period in (40, 60)]
    js = tmp_path / 'fme.json'
    assert main(['score', *paths, '--capacity', str(DN), '--json', str(js), *options]) == 0
    (group,) = json.loads(js.read_text())
    fme = group['assumptions']['fme']
    assert fme['fme_in_loop'] is in_loop
    for row in group['sine']:
        w = 2 * np.pi / row['period_s']
        want = gain_factor if gain_factor is not None else 1 / np.hypot(1, w * 1.0)
        assert row['gain_normalized'] == pytest.approx(want, abs=1e-4)
    assert fme['t_fme_s'] == (1.0 if gain_factor is None else 0.0)
    assert f'assumed: {fme["note"]}' in capsys.readouterr().out


def test_fme_in_loop_with_a_t_fme_is_an_input_error(tmp_path, capsys):
    path = sine_file(tmp_path, 40)
    assert main(['score', str(path), '--capacity', '2', '--fme-in-loop', '--t-fme', '1']) == 2
    assert '--fme-in-loop' in capsys.readouterr().err


# --- Requirement 9 for all w ------------------------------------------------------------------

PERIODS = [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]


def constant_rows(F):
    return [{'period_s': float(T), 'F': complex(F), 'linearity': 0.1} for T in PERIODS]


def independent_margin(F, k=1.0, decades=0.0, points=200000):
    """requirements.md Requirement 9 written out: between the tested periods (the verdict's
    range), or ``decades`` beyond them with F held there (F is constant here, so holding is
    exact)."""
    w = np.logspace(np.log10(2 * np.pi / 300) - decades, np.log10(2 * np.pi / 10) + decades,
                    points)
    g = (600 / 0.1) * (50 / 42000) / (2 * 4.5238 * 1j * w + 0.01 * 50)
    inv_d = np.abs(1 + 70j * w)
    m = (inv_d - 0.95 * np.abs(g / (1 + (F / k) * g))) / inv_d
    return m, w


def test_requirement_9_is_judged_between_the_tested_periods_and_beyond_them_only_as_advice():
    # F = 0.5: fine between 10 and 300 s, but at long periods |G/(1 + F G)| tends to
    # 14.29/(1 + 7.14) = 1.75 > 1/0.95 |1/D| -> 1: the worst point is beyond 300 s. The
    # verdict is the tested range's (requirements.md, Requirement 9: as the study evaluates
    # it); the extrapolated check is advice beside it and never changes it.
    edition = load_edition('2025')
    results, _info = score_sine_set(constant_rows(0.5), 'fcr-n', edition['limits'],
                                    edition['power_system'], EvaluationSettings(t_fme_s=0),
                                    0.9)
    q = {r.quantity: r for r in results}
    m_in, _w = independent_margin(0.5)
    m, w = independent_margin(0.5, decades=1.0)
    assert m_in.min() > 0 > m.min()
    assert q['performance_margin'].value == pytest.approx(m_in.min(), abs=1e-3)
    assert q['performance_margin'].passed
    assert 10 <= q['performance_worst_period_s'].value <= 300
    assert 'performance_margin_extended' not in q
    advised, _ = score_sine_set(constant_rows(0.5), 'fcr-n', edition['limits'],
                                edition['power_system'],
                                EvaluationSettings(t_fme_s=0, performance_extension_decades=1),
                                0.9)
    a = {r.quantity: r for r in advised}
    assert a['performance_margin'].passed and \
        a['performance_margin'].value == q['performance_margin'].value
    extended = a['performance_margin_extended']
    assert extended.value == pytest.approx(m.min(), abs=1e-3) and extended.passed is None
    assert 'not part of the verdict' in extended.note
    worst = a['performance_worst_period_extended_s']
    assert worst.value == pytest.approx(2 * np.pi / w[np.argmin(m)], rel=0.01)
    assert worst.value > 300 and 'outside the tested periods 10-300 s' in worst.note
    assert a['performance_margin_tested_range'].value == pytest.approx(m_in.min(), abs=1e-3)


def test_requirement_9_reduction_factor_on_a_0_001_grid():
    # F = 0.45 fails between the tested periods; F/K passes for K <= K*, found by bisection
    # on the independent margin. The search is on 0.001 steps (README), not 0.005.
    F = 0.45
    lo, hi = 0.5, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if independent_margin(F, mid)[0].min() > 0 else (lo, mid)
    k_star = lo
    assert 0.9 < k_star < 1.0 and (k_star % 0.005) > 0.0015   # 0.005 steps would miss it
    edition = load_edition('2025')
    _, info = score_sine_set(constant_rows(F), 'fcr-n', edition['limits'],
                             edition['power_system'], EvaluationSettings(t_fme_s=0), 0.9)
    assert k_star - 0.0011 <= info['k_red_dyn'] <= k_star + 1e-4


# --- edition values read from the edition file ------------------------------------------------


def edition_file(tmp_path, change):
    data = yaml.safe_load((EDITIONS_DIR / '2025.yaml').read_text())
    change(data)
    path = tmp_path / 'edition.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_changed_edition_values_change_the_evaluation(tmp_path):
    t, f, p, ramps = combination_ramp('up')
    signals = {'frequency': f, 'power_mw': p}

    def score(edition):
        return score_run(t, signals, ramp_meta(ramps, 'up', DN), edition=edition)
    base = rows(score('2025'))

    def bands(d):
        d['bands']['fcr-d-up']['to_hz'] = 0.7   # FCR-D band 0.6 Hz wide
    q = rows(score(edition_file(tmp_path, bands)))
    # 1b expected: DN + (0.3 - 0.1)/0.6 D.
    assert q[('1b', 'dP_ss_ramp7')].limit[0] == pytest.approx(0.95 * (DN + D / 3), abs=1e-9)
    assert base[('1b', 'dP_ss_ramp7')].limit[0] == pytest.approx(0.95 * (DN + D / 2), abs=1e-9)

    def reduction_max(d):
        d['limits']['reduction']['fcr-d']['max'] = 0.9
    assert score(edition_file(tmp_path, reduction_max)).reduction['k_red_ss'] == 0.9

    def combination_ramps(d):
        d['limits']['fcr_d_combination']['ramps'] = [8]
    q = rows(score(edition_file(tmp_path, combination_ramps)))
    assert ('1b', 'dP_ss_ramp7') not in q and ('1b', 'dP_ss_ramp8') in q


def test_edition_block_max_is_checked_in_requirement_13(tmp_path):
    t, f, p, ramps = combination_ramp('up')
    r = {x['ramp']: x for x in ramps}
    modes = np.zeros_like(t, dtype=bool)
    for start in (r[1]['start_s'] + 0.75, r[5]['start_s'] + 0.5, r[7]['start_s'] + 0.5):
        modes[(t >= start) & (t < start + 10.0)] = True
    signals = {'frequency': f, 'power_mw': p, 'performance_up': modes}
    meta = ramp_meta(ramps, 'up', DN)
    # Off at 30.75 + 10 s; ramp 3 crosses 49.8 Hz at 90 + 0.1/0.24 s and is refused: the
    # block lasted at least 90.4167 - 40.75 = 49.67 s (to a sample, 0.1 s). Ramps 5 and 7
    # (after 300 s) switch it on again.
    q = rows(score_run(t, signals, meta))
    row = q[('13', 'performance_block_max_s')]
    assert row.value == pytest.approx(90 + 0.1 / 0.24 - 40.75, abs=0.1)
    assert row.passed and row.limit == pytest.approx(900.0 + 0.1)

    def short_block(d):
        d['limits']['mode_shift']['block_max_s'] = 30.0
    q = rows(score_run(t, signals, meta, edition=edition_file(tmp_path, short_block)))
    assert not q[('13', 'performance_block_max_s')].passed


def test_fcr_n_granted_fraction_applies_with_the_reduced_stability_margin(tmp_path):
    edition = load_edition('2025')
    stab = edition['limits']['stability']
    results, info = score_sine_set(constant_rows(1.0), 'fcr-n', edition['limits'],
                                   edition['power_system'], EvaluationSettings(t_fme_s=0), 0.9)
    margin = info['stability_margin']
    # Move the edition's margins so that this F is accepted only with the reduced margin.
    changed = dict(edition['limits'], stability=dict(stab, margin=margin + 0.01,
                                                     margin_reduced=margin - 0.01,
                                                     fcr_n_granted_fraction=0.6))
    results, info = score_sine_set(constant_rows(1.0), 'fcr-n', changed,
                                   edition['power_system'], EvaluationSettings(t_fme_s=0), 0.9)
    assert info['k_granted'] == 0.6
    assert 'granted 0.6' in {r.quantity: r for r in results}['stability_margin'].note


def test_live_evaluator_checkpoints_use_the_editions_activation_time(tmp_path):
    # ros/evaluator.py published a partial result at ramp start + 7.5 s, a constant of the
    # edition; it now reads limits.fcr_d_activation.at_s of the run's edition.
    from types import SimpleNamespace

    from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode

    def at_5(d):
        d['limits']['fcr_d_activation']['at_s'] = 5.0
    ramps = fcr_d_ramp('up').events['ramps']
    for edition, at in (('2025', 7.5), (edition_file(tmp_path, at_5), 5.0)):
        node = SimpleNamespace()
        msg = SimpleNamespace(data=json.dumps({'edition': edition, 'events': {'ramps': ramps}}))
        FcrEvaluatorNode._on_metadata(node, msg)
        want = sorted(int(round(x / 0.01)) for r in ramps
                      for x in (r['start_s'] + at, r['hold_until_s']))
        assert node.checkpoints == want


def test_fcr_d_mode_shift_only_periods_come_from_the_edition():
    from kaplan_fcr_ros.signals.editions import missing_sine_periods
    data = load_edition('2025')
    tested = [10, 15, 25, 40, 50, 60, 70]

    def missing(product, mode_shift=True, edition=data):
        return missing_sine_periods(product, tested, mode_shift, edition)
    # FCR-D needs 90, 150 and 300 s only with mode shifting (edition fcr_d_mode_shift_only_s).
    assert missing('fcr-d-up', mode_shift=False) == []
    assert missing('fcr-d-up', mode_shift=True) == [90, 150, 300]
    assert missing('fcr-n') == missing('fcr-n', mode_shift=False) == [90, 150, 300]
    changed = dict(data, sequences=dict(data['sequences'], sine=dict(
        data['sequences']['sine'], fcr_d_mode_shift_only_s=[150, 300])))
    assert missing('fcr-d-up', mode_shift=False, edition=changed) == [90]


def test_requirement_9_beyond_the_longest_period_follows_a_first_order_lag():
    # A slow PI with droop: F = 0.95/(1 + 30 s), still lagging at 300 s (0.804 at -32 deg).
    # Below 2 pi/300 s the scorer extends F as K/(1 + jwT) through F(300 s), exact for this F
    # (K = |F|/cos phi = 0.95), so its margin equals the exact one over the documented grid.
    # Holding F(300 s) instead would put |F(0)| at 0.804 < 0.95 - 1/14.29 and fail the unit.
    def F(w):
        return 0.95 / (1 + 30j * w)
    rows_ = [{'period_s': float(T), 'F': complex(F(2 * np.pi / T)), 'linearity': 0.1}
             for T in PERIODS]
    edition = load_edition('2025')
    # The extension is the advice beyond the tested periods (performance_extension_decades).
    results, info = score_sine_set(rows_, 'fcr-n', edition['limits'], edition['power_system'],
                                   EvaluationSettings(t_fme_s=0,
                                                      performance_extension_decades=1), 0.9)
    q = {r.quantity: r for r in results}
    w = np.logspace(np.log10(2 * np.pi / 3000), np.log10(2 * np.pi / 1), 200000)
    g = (600 / 0.1) * (50 / 42000) / (2 * 4.5238 * 1j * w + 0.01 * 50)
    inv_d = np.abs(1 + 70j * w)
    exact = F(np.minimum(w, 2 * np.pi / 10))        # held above the shortest period
    held_low = np.where(w < 2 * np.pi / 300, F(2 * np.pi / 300), exact)

    def margin(F_w):
        return np.min((inv_d - 0.95 * np.abs(g / (1 + F_w * g))) / inv_d)
    assert margin(held_low) < 0 < margin(exact)
    assert q['performance_margin_extended'].value == pytest.approx(margin(exact), abs=0.005)
    assert q['performance_margin'].passed


def test_a_gate_never_passes_a_test_whose_1b_could_not_be_checked():
    # Attack on the merged product: a combination-ramp CSV scored without --fcr-n-capacity
    # printed "pass" and `score --strict` exited 0, though 1b was never checked. The verdict
    # word says so, and --strict exits 3 (not evaluable: kaplan_fcr_ros/errors.py).
    from kaplan_fcr_ros.cli import exit_code, status_of, with_status
    t, f, p, ramps = combination_ramp()
    result = score_run(t, signals_with_modes(t, f, p, ramps), ramp_meta(ramps))
    doc = with_status(result.to_dict())
    assert doc['passed'] is True  # every row that could be checked passes
    assert status_of(doc) == 'partly evaluable' and doc['status'] == 'partly evaluable'
    assert exit_code([doc]) == 0 and exit_code([doc], strict=True) == 3
    # With the FCR-N capacity given, the same data are an ordinary pass for the gate.
    checked = with_status(score_run(t, signals_with_modes(t, f, p, ramps),
                                    ramp_meta(ramps, fcr_n=DN)).to_dict())
    assert status_of(checked) in ('pass', 'FAIL')
    assert exit_code([checked], strict=True) == (0 if checked['passed'] else 1)


@pytest.mark.parametrize('change,expected', [
    (lambda d: d.pop('limits'), 'limits is missing (expected a mapping, as in the 2025 '),
    (lambda d: d['limits']['stability'].update(margin='high'),
     "limits.stability.margin is 'high', expected a number"),
    (lambda d: d['limits']['stability'].update(margin=float('nan')),
     'limits.stability.margin is nan, expected a number'),
    (lambda d: d['bands'].pop('fcr-d-down'), 'bands.fcr-d-down is missing'),
    (lambda d: d['sequences']['sine']['periods'][3].pop('period_s'),
     'sequences.sine.periods[3].period_s is missing'),
    (lambda d: d['sequences']['fcr_d_ramp']['ramps'][2].update(hold_extra_endurance_s=[1]),
     'sequences.fcr_d_ramp.ramps[2].hold_extra_endurance_s is [1], expected a number'),
    (lambda d: d['limits']['fcr_d_combination'].update(ramps=[]),
     'limits.fcr_d_combination.ramps is empty'),
])
def test_a_bad_edition_file_is_an_input_error_naming_the_key(tmp_path, capsys, sine10_run,
                                                             change, expected):
    # Issue 7 left this: `score --edition FILE` with a file of the wrong form ended in an
    # internal error (a YAML error) or a message quoting the whole parsed file.
    from kaplan_fcr_ros.bag.writer import write_run
    bag = write_run(tmp_path / 'bag', sine10_run)
    path = edition_file(tmp_path, change)
    assert main(['score', str(bag), '--edition', path]) == 2
    err = capsys.readouterr().err
    assert f'edition file {path}: {expected}' in err, err
    assert 'internal error' not in err


def test_an_edition_file_that_is_not_yaml_is_an_input_error(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('limits: [1, 2\n')
    with pytest.raises(InputError, match=rf'edition file {bad}, line 2, column 1: not valid '
                                         'YAML'):
        load_edition(str(bad))


def test_a_copy_of_a_shipped_edition_loads_and_scores_the_same(tmp_path):
    t, f, p, ramps = combination_ramp('up')
    signals = {'frequency': f, 'power_mw': p}
    copy = tmp_path / 'copy.yaml'
    copy.write_text((EDITIONS_DIR / '2023.yaml').read_text())
    shipped = score_run(t, signals, ramp_meta(ramps, 'up', DN), edition='2023').to_dict()
    own = score_run(t, signals, ramp_meta(ramps, 'up', DN), edition=str(copy)).to_dict()
    assert own['results'] == shipped['results']
