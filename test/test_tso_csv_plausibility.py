"""
Implausible samples (issue 7, "a single implausible sample changes a verdict"): flagged with
their time and CSV line, the test not evaluable (default) or the samples excluded (option),
never averaged in. The step log and its reference values are those of test_tso_csv.py
(dP_ss_up = 0.94 * 3 MW = 2.82 MW < 2.85 MW: FAIL).
"""

import json
import re

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.plausibility import (PlausibilitySettings, apply_plausibility,
                                                    find_implausible)
from kaplan_fcr_ros.evaluation.recordings import import_csv, load_bag, load_csv
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.errors import InputError
from test_tso_csv import D, P0, csv_bytes, rows, step_log, write

EXCLUDE = PlausibilitySettings(action='exclude')


def spiked(t, columns, at_s=1100.0, value=126.0, column='InsAcPow'):
    """The log with one sample replaced (index, CSV line = index + 2)."""
    i = int(np.searchsorted(t, at_s))
    columns = {k: v.copy() for k, v in columns.items()}
    columns[column][i] = value
    return columns, i


def score_file(path, **options):
    t, signals, meta, notes = load_csv(path, capacity_mw=D, **options)
    result = score_run(t, signals, meta)
    result.notes = notes + result.notes
    return result


@pytest.fixture(scope='module')
def log():
    return step_log()


def test_one_126_mw_sample_no_longer_turns_a_fail_into_a_pass(tmp_path, log):
    # The "Why" case: a 48 MW unit's FCR-N step log that FAILs Requirement 1 up (2.82 MW <
    # 2.85 MW). One sample of 126 MW in the P_ss1 averaging window (600-660 s at 25 Hz:
    # 1500 samples) lifts the mean by (126 - 32.82)/1500 = 0.062 MW to 2.88 MW: a pass before.
    t, columns = log
    columns, i = spiked(t, columns, at_s=630.0)
    path = write(tmp_path, csv_bytes(t, columns))
    result = score_file(path)
    assert not result.evaluable and result.passed is False
    reason = result.notes[-1]
    assert reason.startswith('not evaluable: 1 implausible samples (first: power outside the '
                             "unit's range: power 126 MW at t = 630.000 s (line "
                             f'{i + 2}); expected ')
    assert any(n.startswith('implausible: power outside') and f'line {i + 2}' in n
               for n in result.notes)
    # Excluding the sample instead: the FAIL stays, at the value without the spike.
    result = score_file(path, plausibility=EXCLUDE)
    assert result.evaluable and result.passed is False
    q = rows(result)
    assert q['dP_ss_up'].value == pytest.approx(2.82, abs=0.005)
    assert q['dP_ss_up'].passed is False
    assert 'implausible: 1 samples excluded from scoring (--implausible exclude)' in result.notes


def test_cli_score_of_the_spiked_log_is_not_evaluable_never_pass(tmp_path, log, capsys):
    t, columns = log
    columns, _i = spiked(t, columns, at_s=630.0)
    path = write(tmp_path, csv_bytes(t, columns))
    js = tmp_path / 'r.json'
    code = main(['score', str(path), '--capacity', str(D), '--json', str(js)])
    (result,) = json.loads(js.read_text())
    assert code != 0 and result['evaluable'] is False and result['passed'] is False
    assert 'not evaluable' in capsys.readouterr().out
    code = main(['score', str(path), '--capacity', str(D), '--json', str(js),
                 '--implausible', 'exclude'])
    (result,) = json.loads(js.read_text())
    assert code == 0 and result['evaluable'] is True and result['passed'] is False


def test_rated_power_sets_the_range(tmp_path, log):
    t, columns = log
    # 50 MW: outside the median +- (3 dP_theo + 5 %) = 30 +- 10.5 MW band a response reaches,
    # inside the rated range -0.1 .. 1.1 * 48 MW.
    columns, i = spiked(t, columns, at_s=630.0, value=50.0)
    signals = {'frequency': columns['GridFreq'], 'power_mw': columns['InsAcPow']}
    meta = {'capacity_mw': D, 'product': 'fcr-n'}
    (flag,) = find_implausible(t, signals, meta)
    median = float(np.median(columns['InsAcPow']))
    assert median == pytest.approx(P0, abs=0.02)
    half = 3 * D + 0.05 * median
    assert flag['index'] == i
    assert flag['expected'].startswith(f'{median - half:.2f}-{median + half:.2f} MW')
    # Without a capacity only the rated range applies: 50 MW is inside 1.1 * 48 MW.
    assert find_implausible(t, signals, {}, PlausibilitySettings(rated_power_mw=48.0)) == []
    columns, i = spiked(t, columns, at_s=10.0, value=-6.0)
    signals['power_mw'] = columns['InsAcPow']
    (flag,) = find_implausible(t, signals, {}, PlausibilitySettings(rated_power_mw=48.0))
    assert flag['index'] == i and flag['expected'] == '-4.80-52.80 MW (rated 48 MW)'
    with pytest.raises(InputError, match='rated power nan MW'):
        PlausibilitySettings(rated_power_mw=float('nan'))


def test_frequency_outside_45_55_hz_is_flagged_with_its_line(tmp_path, log):
    t, columns = log
    columns, i = spiked(t, columns, at_s=500.0, value=60.0, column='ApplFreqSig')
    result = score_file(write(tmp_path, csv_bytes(t, columns)))
    assert not result.evaluable
    assert any(n.startswith('implausible: frequency outside range: frequency 60 Hz at t = '
                            f'500.000 s (line {i + 2}); expected 45-55 Hz') for n in result.notes)


def test_frozen_logger_is_flagged_from_when_to_when(tmp_path, log):
    # The power channel repeats one value (27.05 MW, unlike its noisy neighbours) for 20 s
    # from just before the step from 50.1 Hz back to 50.0 Hz (at 960 s: activation -1 -> 0)
    # while the frequency keeps its test course.
    t, columns = log
    columns = {k: v.copy() for k, v in columns.items()}
    i0 = int(np.searchsorted(t, 959.0))
    i1 = int(np.searchsorted(t, 979.0))
    columns['InsAcPow'][i0:i1 + 1] = 27.05
    result = score_file(write(tmp_path, csv_bytes(t, columns)))
    assert not result.evaluable
    (note,) = [n for n in result.notes if n.startswith('implausible: frozen logger')]
    assert f't = 959.000-979.000 s (line {i0 + 2} to line {i1 + 2})' in note
    assert 'the frequency asks for 100% of full activation, the power stays at 27.05 MW for ' \
        '20.0 s' in note
    # Excluding it leaves a 20 s gap: not evaluable by the gap rule, never scored.
    result = score_file(write(tmp_path, csv_bytes(t, columns)), plausibility=EXCLUDE)
    assert not result.evaluable and any('gap of 20.04 s' in n for n in result.notes)


def test_identical_values_while_the_frequency_holds_are_not_frozen(log):
    # A steady hold at 0.01 MW resolution may repeat a value: not a frozen logger when the
    # frequency asks for nothing new (P_ss0 hold, 50.0 Hz, 300 s).
    t, columns = log
    p = columns['InsAcPow'].copy()
    hold = (t >= 360.0) & (t < 660.0)
    p[hold] = 30.0
    signals = {'frequency': columns['GridFreq'], 'power_mw': p}
    meta = {'capacity_mw': D, 'product': 'fcr-n', 'mode': 'field data'}
    assert find_implausible(t, signals, meta) == []
    # ... while 300 s that keep the value of 900 s over the step from 50.1 Hz back to 50.0 Hz
    # are (activation -1 -> 0).
    p = columns['InsAcPow'].copy()
    p[(t >= 900.0) & (t < 1200.0)] = p[np.searchsorted(t, 900.0)]
    (flag,) = find_implausible(t, dict(signals, power_mw=p), meta)
    assert flag['kind'] == 'frozen logger'
    # Simulated data (noise-free) are never judged frozen: a unit that does not respond FAILs.
    assert find_implausible(t, dict(signals, power_mw=p), dict(meta, mode='simulation')) == []


def test_imported_bag_is_checked_the_same_way(tmp_path, log):
    t, columns = log
    columns, i = spiked(t, columns, at_s=630.0)
    path = write(tmp_path, csv_bytes(t, columns))
    bag = import_csv(path, tmp_path / 'bag', capacity_mw=D)
    bt, signals, meta, notes = load_bag(bag)
    assert meta['plausibility']['flagged'] == 1
    assert any(f'power 126 MW at t = 630.000 s (sample {i})' in n for n in notes)
    result = score_run(bt, signals, meta)
    assert not result.evaluable and result.passed is False
    # Imported with exclusion: the bag holds the clean data and says what was left out.
    bag = import_csv(path, tmp_path / 'bag2', capacity_mw=D, plausibility=EXCLUDE)
    bt, signals, meta, notes = load_bag(bag)
    assert meta['plausibility']['flagged'] == 0 and len(bt) == len(t) - 1
    assert 'implausible: 1 samples excluded from scoring (--implausible exclude)' in notes
    result = score_run(bt, signals, meta)
    assert result.evaluable and rows(result)['dP_ss_up'].value == pytest.approx(2.82, abs=0.005)


def test_clean_log_flags_nothing(log):
    t, columns = log
    signals = {'frequency': columns['GridFreq'], 'power_mw': columns['InsAcPow']}
    meta = {'capacity_mw': D, 'product': 'fcr-n', 'mode': 'field data',
            'unit': {'unit': {'rated_power_mw': 48.0}}}
    out_t, out, _lines, notes, report = apply_plausibility(t, signals, meta)
    assert notes == [] and report == {'action': 'reject', 'flagged': 0, 'excluded': 0,
                                      'not_evaluable': None}
    assert np.array_equal(out_t, t) and out is signals


def test_a_unit_held_at_its_limit_is_not_a_frozen_logger():
    # Power (10 mW noise, 0.01 MW resolution) that rises into a limiter holding it exactly
    # while the FCR-D up ramp still asks for more, holds there 60 s, and follows the ramp
    # back down. (200 s of noisy steady power before: a log that shows its noise.)
    t = np.arange(-200, 77, 0.1)
    f = np.interp(t, [0, 10, 13.2, 70, 73.2, 120], [49.9, 49.9, 49.45, 49.45, 49.9, 49.9])
    demand = np.clip((49.9 - f) / 0.4, 0, 1)
    noise = np.random.default_rng(3).normal(0, 0.01, len(t))
    p = np.round(20.0 + 5.0 * demand + noise, 2)
    p = np.where(20.0 + 5.0 * demand >= 23.5, 23.5, p)  # the limit at 70 % of 5 MW
    meta = {'capacity_mw': 5.0, 'product': 'fcr-d-up', 'mode': 'field data'}
    signals = {'frequency': f, 'power_mw': p}
    assert find_implausible(t, signals, meta) == []
    # The same hold with a frozen power channel: the power stays although the demand falls.
    frozen = p.copy()
    frozen[t >= 20.0] = 23.5
    (flag,) = find_implausible(t, dict(signals, power_mw=frozen), meta)
    # Demand falls from 1 to 0.49 by 5 s before the end (f = 49.73 Hz at 72 s): 51 %.
    assert flag['kind'] == 'frozen logger'
    assert flag['expected'].startswith('a response: the frequency asks for 51% of full '
                                       'activation, the power stays at 23.5 MW')


def test_noise_free_recording_is_not_judged_frozen_and_says_so(log):
    # An exported simulation: no noise. A frozen channel cannot be told from a unit held in
    # its dead band or backlash (slow sines of the study unit: up to 30 s at one value while
    # the demand reverses by 46 %), so the check is skipped with a note.
    t, columns = step_log(noise=0.0)
    p = columns['InsAcPow'].copy()
    p[(t >= 900.0) & (t < 1200.0)] = p[np.searchsorted(t, 900.0)]
    signals = {'frequency': columns['GridFreq'], 'power_mw': p}
    meta = {'capacity_mw': D, 'product': 'fcr-n', 'mode': 'field data'}
    _t, _s, _l, notes, report = apply_plausibility(t, signals, meta)
    assert report['flagged'] == 0
    (note,) = notes
    assert re.fullmatch(r'power repeats one value for up to \d+\.\d s and shows no '
                        r'measurement noise: not checked for a frozen logger', note)


def test_a_frequency_column_that_is_not_in_hz_is_an_input_error(tmp_path):
    # A logger writing the deviation (Hz) or mHz instead of the frequency: not a few odd
    # samples but a wrong column.
    lines = ['DateTime,InsAcPow,GridFreq'] + [
        f'20260101T0000{i // 10:02d}.{i % 10}00,10.0,0.0{i % 3}' for i in range(300)]
    path = tmp_path / 'G3_Fcrn_Step_SE3_UTC_x_10Hz_20260101.csv'
    path.write_text('\r\n'.join(lines) + '\r\n')
    with pytest.raises(InputError, match=r'line 2: 300 of 300 frequency samples outside '
                                         r'45-55 Hz \(first: 0\): expected the frequency in Hz'):
        load_csv(path, capacity_mw=D)


def test_a_campaign_checks_its_csvs_as_score_does(tmp_path, log, monkeypatch):
    # The same spiked log scored as a field campaign (`score --manifest`) must not pass either:
    # the campaign path reads CSVs itself (prequal/campaign.py) and must apply the same checks.
    # Run from tmp_path: without --out a campaign writes campaign/<name> in the current folder
    # (it wrote into the repository, which test_readme's session checks stays as it was).
    monkeypatch.chdir(tmp_path)
    t, columns = log
    columns, i = spiked(t, columns, at_s=630.0)
    path = write(tmp_path, csv_bytes(t, columns))
    manifest = tmp_path / 'campaign.yaml'
    manifest.write_text(f'tests:\n  - file: {path.name}\n    capacity: {D}\n')
    js = tmp_path / 'c.json'
    code = main(['score', '--manifest', str(manifest), '--json', str(js)])
    (result,) = json.loads(js.read_text())
    assert code == 3 and result['evaluable'] is False and result['passed'] is False
    assert any(f'line {i + 2}' in n for n in result['notes'])
    code = main(['score', '--manifest', str(manifest), '--json', str(js),
                 '--implausible', 'exclude'])
    (result,) = json.loads(js.read_text())
    assert code == 0 and result['evaluable'] is True and result['passed'] is False
