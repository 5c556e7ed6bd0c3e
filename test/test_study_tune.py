"""
``kaplan-fcr compare`` (the study's tuning cases side by side) and ``kaplan-fcr tune``
(differential evolution over governor settings), on a short programme: the FCR-N sine set
with two periods (10 s and 25 s: 250 s of simulation per set), so that both run in seconds.
"""

import csv
import json
import re

import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.study.compare import CASES, resolve_case, smallest_margin
from kaplan_fcr_ros.study.tune import DEFAULT_BOUNDS, parse_parameters

PROGRAMME = """name: sines
tests:
  - {id: n, test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [10, 25]}
"""
#: The study's settings (edition 2023, no FME correction), as the issue's "Done when" asks.
OPTIONS = ['--edition', '2023', '--t-fme', '0']


@pytest.fixture(scope='module')
def programme(tmp_path_factory):
    path = tmp_path_factory.mktemp('programme') / 'sines.yaml'
    path.write_text(PROGRAMME)
    return path


def _csv(path):
    with open(path, newline='') as handle:
        return list(csv.DictReader(handle))


def _margins(results_json):
    """{(test id, requirement, quantity): margin} of the checked rows of a results.json."""
    doc = json.loads(results_json.read_text())
    return {(t['id'], r['requirement'], r['quantity']): r['margin'] for t in doc['tests']
            for r in t['results'] if r['passed'] is not None}


@pytest.mark.parametrize('case, k, t_stab, t_perf, t_servo', [
    # docs/model.md, "Tuning cases from the study": K (both modes), T_feedback stability and
    # performance, T_s of both servos.
    ('base', 0.25, 31.0, 1.9, 0.8), ('t1', 0.35, 31.0, 0.2, 0.8),
    ('t2', 0.25, 31.0, 1.9, 0.2), ('t3', 0.45, 21.0, 0.2, 0.2)])
def test_shipped_cases_hold_the_studys_tunings(case, k, t_stab, t_perf, t_servo):
    label, unit = resolve_case(case.upper())
    assert label == case and CASES[case].name == f'tuning_{case}.yaml'
    assert unit.get('governor.stability.gain') == k == unit.get('governor.performance.gain')
    assert unit.get('governor.stability.feedback_time_s') == t_stab
    assert unit.get('governor.performance.feedback_time_s') == t_perf
    assert unit.get('guide_vane_servo.time_constant_s') == t_servo
    assert unit.get('runner_servo.time_constant_s') == t_servo
    # Everything else is the study unit's (config/units/study_unit.yaml).
    assert unit.get('waterway.water_time_constant_s') == 1.2
    assert unit.get('guide_vane_servo.delay_s') == 0.2


def test_a_case_may_be_a_unit_file(tmp_path):
    path = tmp_path / 'my_tuning.yaml'
    path.write_text('governor:\n  stability: {gain: 0.4}\n')
    label, unit = resolve_case(str(path))
    assert label == 'my_tuning' and unit.get('governor.stability.gain') == 0.4


def test_compare_rejects_an_unknown_case(capsys):
    assert main(['compare', 'base', 't9']) == 2
    assert "case 't9'" in capsys.readouterr().err


def test_compare_tabulates_each_cases_programme(programme, tmp_path, capsys):
    out = tmp_path / 'cmp'
    assert main(['compare', 'base', 't3', '--programme', str(programme), *OPTIONS,
                 '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'base' in printed and 't3' in printed and 'smallest margin' in printed
    # The programme is FCR-N's sine set alone: the product is incomplete (no step tests), and
    # the table says so instead of 'no 0.0MW' (a failure it is not).
    assert re.search(r'(?m)^fcr-n\s+prequalified\s+incomplete\s+incomplete$', printed), printed
    rows = {(r['product'], r['requirement']): r for r in _csv(out / 'compare.csv')}
    assert set(rows) == {('fcr-n', '8'), ('fcr-n', '9'), ('fcr-n', '10'),
                         ('fcr-n', 'prequalified'), ('all', 'smallest margin')}
    for label in ('base', 't3'):
        margins = _margins(out / 'cases' / label / 'results.json')
        for req in ('8', '9', '10'):
            expected = min(m for (_t, r, _q), m in margins.items() if r == req)
            assert float(rows[('fcr-n', req)][label]) == pytest.approx(expected, abs=1e-9)
        assert float(rows[('all', 'smallest margin')][label]) == pytest.approx(
            min(margins.values()), abs=1e-9)
    assert (out / 'compare.html').read_text().count('<table>') == 2
    assert not (out / 'cases' / 'base' / 'bags').exists()  # compare writes no bags
    # The same case through prequal (with bags) scores the same margins: the unit file is
    # the case, and leaving out the bags changes no number.
    ref = tmp_path / 'prequal_t3'
    assert main(['prequal', '--unit', str(CASES['t3']), '--programme', str(programme),
                 *OPTIONS, '--out', str(ref)]) == 0
    assert _margins(ref / 'results.json') == _margins(out / 'cases' / 't3' / 'results.json')


def test_parameters_take_default_or_given_bounds():
    assert parse_parameters(None) == [(k, lo, hi) for k, (lo, hi) in DEFAULT_BOUNDS.items()]
    assert parse_parameters('governor.stability.gain, waterway.water_time_constant_s=0.5:2') \
        == [('governor.stability.gain', 0.1, 1.0), ('waterway.water_time_constant_s', 0.5, 2.0)]
    for text, message in [('governor.nope', 'unknown unit key'),
                          ('waterway.water_time_constant_s', 'no default bounds'),
                          ('governor.stability.gain=1:0.5', 'LOW < HIGH'),
                          ('governor.stability.gain=0:200', 'allowed range'),
                          ('governor.feedback', 'is not a number'),
                          ('governor.stability.gain,governor.stability.gain', 'twice')]:
        with pytest.raises(InputError, match=message):
            parse_parameters(text)


def test_tune_improves_the_smallest_margin_and_its_unit_file_reproduces_it(programme,
                                                                           tmp_path, capsys):
    out = tmp_path / 'tune'
    keys = 'governor.stability.gain,governor.stability.feedback_time_s'
    assert main(['tune', '--programme', str(programme), *OPTIONS, '--parameters', keys,
                 '--maxiter', '2', '--popsize', '4', '--seed', '3', '--out', str(out)]) == 0
    assert 'smallest margin: start' in capsys.readouterr().out
    doc = json.loads((out / 'tune.json').read_text())
    start, tuned = doc['smallest_margin']['start'], doc['smallest_margin']['tuned']
    # The study unit on this short set fails a requirement (smallest margin -0.1065 with
    # T_FME 0, Requirement 9 judged between the tested periods; it was -1.67 when the
    # verdict extended F a decade beyond them); the tuned settings must do clearly better
    # (0.61 here: seed 3) and lose no requirement the start passes.
    assert start < -0.05, (start, tuned)
    assert tuned > start + 0.5
    assert doc['lost_requirements'] == []
    assert doc['optimizer']['evaluations'] == 8 * 3  # 4 x 2 sets: the first + 2 generations
    history = _csv(out / 'history.csv')
    # scipy puts x0 (the start) first; the batched lanes score it as prequal does.
    assert float(history[0]['governor.stability.gain']) == 0.25
    assert float(history[0]['governor.stability.feedback_time_s']) == 31.0
    assert float(history[0]['smallest_margin']) == pytest.approx(start, abs=1e-9)
    assert max(float(h['smallest_margin']) for h in history) == pytest.approx(tuned, abs=1e-9)
    rows = {(r['product'], r['requirement']): r for r in _csv(out / 'compare.csv')}
    for key, row in rows.items():
        if row['start.passed'] == 'True':
            assert row['tuned.passed'] == 'True', key
    # The tuned unit file is complete and gives the reported margins through prequal.
    ref = tmp_path / 'prequal_tuned'
    assert main(['prequal', '--unit', str(out / 'tuned_unit.yaml'), '--programme',
                 str(programme), *OPTIONS, '--out', str(ref)]) == 0
    margins = _margins(ref / 'results.json')
    assert margins == _margins(out / 'cases' / 'tuned' / 'results.json')
    assert min(margins.values()) == pytest.approx(tuned, abs=1e-9)
    tuned_doc = json.loads((ref / 'results.json').read_text())
    for p in doc['parameters']:
        node = tuned_doc['unit']
        for part in p['key'].split('.'):
            node = node[part]
        assert node == p['tuned'] and p['low'] <= node <= p['high']
    assert smallest_margin(tuned_doc) == pytest.approx(tuned, abs=1e-9)
