"""
One verdict, whichever way it is reached (issue 14): the same recordings through ``prequal``,
``score`` of the bags, a campaign manifest over them, a one-set sweep and ``compare`` give
identical requirement rows, summaries and verdicts (to 1e-9); the bags' 10 Hz TSO CSV exports
through ``score`` and through a campaign agree with each other to 1e-9 and prequalify as
``prequal`` does; an incomplete campaign names each missing test.

The programme: FCR-N complete (steps at 1.33 % and 4 % droop, each at a low and a high load,
one of them the endurance variant, and the sine set with every period of the table) and one
FCR-D up ramp (an incomplete product beside it). Edition 2023, T_FME 0: the study's own
evaluation (docs/requirements.md).
"""

import json
import math
import re

import numpy as np
import pytest
import yaml

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.prequal.programme import load_programme
from kaplan_fcr_ros.study.compare import compare_cases
from kaplan_fcr_ros.study.evaluate import evaluate_sets
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT, UnitConfig

OPTIONS = ['--edition', '2023', '--t-fme', '0']
PERIODS = [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]
PROGRAMME = {'name': 'matrix', 'tests': [
    {'id': 1, 'test': 'fcr-n-step', 'initial_gv': 0.60, 'droop': 0.0133},
    {'id': 2, 'test': 'fcr-n-step', 'initial_gv': 0.50, 'droop': 0.04},
    {'id': 3, 'test': 'fcr-n-step', 'initial_gv': 0.70, 'droop': 0.0133, 'endurance': True},
    {'id': 4, 'test': 'fcr-n-step', 'initial_gv': 0.65, 'droop': 0.04},
    {'id': 'sines', 'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04,
     'periods': PERIODS},
    {'id': 6, 'test': 'fcr-d-up-ramp', 'initial_gv': 0.45, 'droop': 0.04}]}
TOL = 1e-9


def _key(test):
    op = test.get('operating_point') or {}
    return (test['test'], round(op.get('load_gv') or 0.0, 4), op.get('fcr_n_droop'),
            op.get('fcr_d_droop'))


def _rows(tests):
    """Test key -> its requirement rows and its verdict."""
    return {_key(t): ([(r['requirement'], r['quantity'], r['value'], r['passed'], r['margin'])
                       for r in t['results']], t['passed'], t['evaluable']) for t in tests}


def _summary(document):
    """What a product's verdict is made of (ids and file names left out)."""
    out = {}
    for product, s in document['summary'].items():
        out[product] = {k: s[k] for k in ('requirements', 'failed_without_reduction',
                                          'not_evaluated', 'k_red_ss', 'k_red_dyn',
                                          'k_granted', 'prequalified',
                                          'prequalified_capacity_mw', 'status', 'complete')}
        out[product]['missing'] = sorted(m['what'] for m in s['missing'])
        out[product]['points'] = [(p['test'], p['dP_theo_mw'], p['k_red'], p['capacity_mw'])
                                  for p in s['points']]
    return out


def _differences(a, b, where=''):
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and \
            not isinstance(a, bool) and not isinstance(b, bool):
        return [] if math.isclose(a, b, rel_tol=0, abs_tol=TOL) else [f'{where}: {a} != {b}']
    if type(a) is not type(b):
        return [f'{where}: {a!r} != {b!r}']
    if isinstance(a, dict):
        out = [f'{where}/{k}: only in one' for k in set(a) ^ set(b)]
        for k in sorted(set(a) & set(b), key=str):
            out += _differences(a[k], b[k], f'{where}/{k}')
        return out
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return [f'{where}: {len(a)} != {len(b)} items']
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y,
                                                                            f'{where}[{i}]')]
    return [] if a == b else [f'{where}: {a!r} != {b!r}']


def _add_measurement_noise(path, sigma_mw=0.01, seed=3):
    """
    The power of a TSO CSV with measurement noise of ``sigma_mw`` (the TSOs' resolution is
    0.01 MW). A simulated unit standing still in its dead band gives a perfectly constant
    power that the plausibility checks take for a frozen logger (evaluation/plausibility.py);
    a measured one never does.
    """
    rng = np.random.default_rng(seed)
    lines = path.read_text().splitlines()
    header = lines[0].split(',')
    column = next(i for i, name in enumerate(header) if name.startswith('InsAcPow'))
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(',')
        if cells[column]:
            cells[column] = f'{float(cells[column]) + sigma_mw * rng.standard_normal():.3f}'
        out.append(','.join(cells))
    path.write_text('\r\n'.join(out) + '\r\n')


@pytest.fixture(scope='module')
def matrix(tmp_path_factory):
    root = tmp_path_factory.mktemp('matrix')
    programme = root / 'programme.yaml'
    programme.write_text(yaml.safe_dump(PROGRAMME))
    assert main(['prequal', '--programme', str(programme), *OPTIONS, '--out',
                 str(root / 'prequal')]) == 0
    document = json.loads((root / 'prequal' / 'results.json').read_text())
    return root, programme, document


def test_the_programme_is_complete_for_fcr_n_and_not_for_fcr_d_up(matrix):
    _root, _programme, doc = matrix
    assert doc['summary']['fcr-n']['complete'] is True
    assert doc['summary']['fcr-n']['missing'] == []
    up = doc['summary']['fcr-d-up']
    assert up['status'] == 'incomplete' and up['prequalified'] is False
    # One ramp at one point: the other droop, the second load, endurance, a sine set.
    assert sorted(m['what'] for m in up['missing']) == [
        'endurance', 'operating point', 'operating point', 'sine set']
    assert doc['completeness']['complete'] is False
    assert 'fcr-d-up lacks 4 required test(s)' in doc['completeness']['text']


def test_bags_through_score_a_campaign_a_sweep_and_compare_give_the_same_verdicts(matrix):
    root, programme, doc = matrix
    bags = sorted((root / 'prequal' / 'bags').iterdir())
    assert len(bags) == 15
    # score of the bags named alone: the same rows, test by test.
    scored = root / 'scored.json'
    main(['score', *map(str, bags), *OPTIONS, '--json', str(scored)])
    assert _differences(_rows(json.loads(scored.read_text())), _rows(doc['tests'])) == []
    # A campaign manifest over the same bags: the same rows, summary and verdicts.
    manifest = root / 'bags.yaml'
    manifest.write_text(yaml.safe_dump({'name': 'bags', 'tests': [
        {'file': str(b)} for b in bags]}))
    main(['score', '--manifest', str(manifest), *OPTIONS, '--out', str(root / 'campaign')])
    campaign = json.loads((root / 'campaign' / 'results.json').read_text())
    assert _differences(_rows(campaign['tests']), _rows(doc['tests'])) == []
    assert _differences(_summary(campaign), _summary(doc)) == []
    # A sweep of one set without overrides, and compare of the same unit.
    _name, entries = load_programme(programme)
    settings = EvaluationSettings(t_fme_s=0.0)
    rows, documents = evaluate_sets(UnitConfig.load(), [{}], entries, '2023',
                                    keep_results=True, settings=settings)
    assert _differences(_rows(documents[0]['tests']), _rows(doc['tests'])) == []
    assert _differences(_summary(documents[0]), _summary(doc)) == []
    for product, s in doc['summary'].items():
        assert rows[0][f'{product}.status'] == s['status']
        assert rows[0][f'{product}.prequalified'] == s['prequalified']
    unit_file = PACKAGE_ROOT / 'config' / 'units' / 'study_unit.yaml'
    compared = compare_cases([str(unit_file)], programme, '2023', settings,
                             out=root / 'compare', progress=False)
    (case,) = compared['documents'].values()
    assert _differences(_rows(case['tests']), _rows(doc['tests'])) == []
    assert _differences(_summary(case), _summary(doc)) == []


def test_the_10_hz_exports_score_alike_on_every_path_and_prequalify_as_prequal(matrix):
    root, _programme, doc = matrix
    bags = sorted((root / 'prequal' / 'bags').iterdir())
    csv_dir = root / 'csv'
    assert main(['export-csv', *map(str, bags), '--rate', '10', '--out', str(csv_dir)]) == 0
    files = sorted(csv_dir.glob('*.csv'))
    assert len(files) == 15
    for f in files:
        _add_measurement_noise(f)
    unit = str(PACKAGE_ROOT / 'config' / 'units' / 'study_unit.yaml')
    # The droop of each log (a log does not carry it): the export's file name says it.
    lines = [{'file': str(f), 'droop': float(re.search(r'_Ep([0-9.]+)\.csv$', f.name)[1])}
             for f in files]
    manifest = root / 'csv.yaml'
    manifest.write_text(yaml.safe_dump({'name': 'csv', 'tests': lines}))
    main(['score', '--manifest', str(manifest), '--unit', unit, *OPTIONS, '--out',
          str(root / 'csv_campaign')])
    campaign = json.loads((root / 'csv_campaign' / 'results.json').read_text())
    # The same logs as paths with --unit/--droop per product group: FCR-N at 4 % cannot be
    # given per file on the command line, so the paths path is checked on the 4 % logs.
    at_4 = [str(f) for f, line in zip(files, lines) if line['droop'] == 0.04]
    paths_json = root / 'csv_paths.json'
    main(['score', *at_4, '--unit', unit, '--droop', '0.04', *OPTIONS, '--json',
          str(paths_json), '--out', str(root / 'csv_paths')])
    by_paths = _rows(json.loads(paths_json.read_text()))
    by_manifest = _rows(campaign['tests'])
    assert by_paths and _differences(by_paths, {k: by_manifest[k] for k in by_paths}) == []
    # At 10 Hz the numbers move a little; the verdicts do not: statuses, completeness and
    # every requirement's pass or fail per product are prequal's.
    for product, s in doc['summary'].items():
        c = campaign['summary'][product]
        assert (c['status'], c['complete'], c['prequalified']) == \
            (s['status'], s['complete'], s['prequalified']), product
        assert c['requirements'] == s['requirements'], product
        assert sorted(m['what'] for m in c['missing']) == \
            sorted(m['what'] for m in s['missing'])


def test_an_incomplete_campaign_names_each_missing_test_and_strict_exits_3(matrix, capsys):
    # The three logs: one FCR-N step at 1.33 %, one FCR-D up ramp, one FCR-N sine
    # period (25 s). Before, `score --manifest` said "fcr-n prequalified: yes".
    root, _programme, _doc = matrix
    bags = {b.name: b for b in (root / 'prequal' / 'bags').iterdir()}
    manifest = root / 'three.yaml'
    manifest.write_text(yaml.safe_dump({'name': 'three', 'tests': [
        {'file': str(bags['1_fcr-n-step'])}, {'file': str(bags['6_fcr-d-up-ramp'])},
        {'file': str(bags['sines_fcr-n-sine_25'])}]}))
    capsys.readouterr()
    code = main(['score', '--manifest', str(manifest), *OPTIONS, '--strict', '--out',
                 str(root / 'three')])
    assert code == 3
    out = capsys.readouterr().out
    assert 'prequalified: yes' not in out
    document = json.loads((root / 'three' / 'results.json').read_text())
    for product in ('fcr-n', 'fcr-d-up'):
        s = document['summary'][product]
        assert s['status'] == 'incomplete' and not s['prequalified'], product
        assert s['prequalified_capacity_mw'] == 0.0
        for m in s['missing']:
            assert f'MISSING {m["text"]}' in out
    n_missing = sorted(m['what'] for m in document['summary']['fcr-n']['missing'])
    assert n_missing == ['endurance', 'operating point', 'operating point', 'sine period']
    sine_text = next(m['text'] for m in document['summary']['fcr-n']['missing']
                     if m['what'] == 'sine period')
    assert '10, 15, 40, 50, 60, 70, 90, 150, 300 s' in sine_text
    # The 25 s period alone is no Nyquist curve: not evaluable, as prequal has it.
    sine = next(t for t in document['tests'] if t['test'] == 'fcr-n-sine')
    assert not sine['evaluable']
    # Against the programme's document, agreeing rows are no agreeing verdict: prequal
    # --measured compares the products' statuses too (the issue: "agree on 8 of 8").
    from kaplan_fcr_ros.identify.compare import product_verdicts
    rows = {r['product']: r for r in product_verdicts(_doc, document)}
    assert rows['fcr-n']['predicted'] != 'incomplete' and rows['fcr-n']['agree'] is False


@pytest.mark.parametrize('mode_shift', [True, False])
def test_the_sine_sets_note_and_completeness_ask_for_the_same_periods(tmp_path, mode_shift):
    # An FCR-D up sine set of two periods (10 and 15 s: 350 s of signal). The unit's mode
    # shifting decides whether FCR-D also needs 90, 150 and 300 s (docs/requirements.md, the
    # required test set). Before (issue 23) the set's own note took it from the sines'
    # operating point, where mode shifting is always blocked, and never named them while
    # the completeness check asked for them.
    from kaplan_fcr_ros.prequal.programme import run_programme
    programme = tmp_path / 'sines.yaml'
    programme.write_text(yaml.safe_dump({'name': 'sines', 'tests': [
        {'id': 'd', 'test': 'fcr-d-up-sine', 'initial_gv': 0.6, 'droop': 0.04,
         'periods': [10, 15]}]}))
    unit = UnitConfig.load().with_overrides({'governor.mode_shift.enabled': mode_shift})
    doc, _scored, _groups = run_programme(programme, unit, '2025', tmp_path / 'p',
                                          progress=False, bags=False)
    (test,) = doc['tests']
    (note,) = [n for n in test['notes'] if n.startswith('periods of the edition not in')]
    noted = [float(p) for p in re.findall(r'[\d.]+', note.split(':')[1])]
    (lack,) = [m['text'] for m in doc['summary']['fcr-d-up']['missing']
               if m['what'] == 'sine period']
    lacking = [float(p) for p in re.findall(r'(\d+(?:\.\d+)?)(?=,| s)', lack.split('period(s)')[1])]
    expected = [25.0, 40.0, 50.0, 60.0, 70.0] + ([90.0, 150.0, 300.0] if mode_shift else [])
    assert noted == lacking == expected, (note, lack)
    # A sweep of the same set says the same (one pipeline, issue 23).
    _rows_, (swept,) = evaluate_sets(unit, [{}], load_programme(programme)[1], '2025',
                                     keep_results=True)
    assert [n for n in swept['tests'][0]['notes'] if n.startswith('periods of')] == [note]
    assert swept['summary']['fcr-d-up']['missing'] == doc['summary']['fcr-d-up']['missing']
