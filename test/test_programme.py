"""
The study programme end to end (docs/requirements.md test programme; issue: the qualitative
picture the study found for its base tuning under the 2023 edition).
"""

import json

import pytest

from kaplan_fcr_ros.cli import main


@pytest.fixture(scope='module')
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp('prequal') / 'study'
    assert main(['prequal', '--edition', '2023', '--t-fme', '0', '--out', str(out)]) == 0
    return out, json.loads((out / 'results.json').read_text())


def rows(doc, test_id):
    test = next(t for t in doc['tests'] if t['id'] == test_id)
    return {r['quantity']: r for r in test['results']}


def test_all_32_tests_run_and_are_recorded(study):
    out, doc = study
    assert len(list((out / 'bags').iterdir())) == 32
    ids = [t['id'] for t in doc['tests']]
    assert ids == ['1', '2', '3', '4', '25', '26', '27', '28', '29', '30', '31', '32',
                   '5-14', '15-24']
    assert all(t['evaluable'] for t in doc['tests'])


def test_deactivation_fails_at_high_load_in_both_directions(study):
    _out, doc = study
    for test_id in ('27', '28', '31', '32'):  # high load, down and up
        assert rows(doc, test_id)['E_overshoot']['passed'] is False, test_id
    # ... and low-load down passes: it is the load, not the requirement, that decides.
    assert rows(doc, '25')['E_overshoot']['passed'] is True


def test_stability_margins_fcr_n_near_limit_fcr_d_comfortable(study):
    _out, doc = study
    fcr_n = rows(doc, '5-14')['stability_margin']['value']
    fcr_d = rows(doc, '15-24')['stability_margin']['value']
    assert 0.33 < fcr_n < 0.53  # near 0.43
    assert fcr_d > 0.53


def test_summary_and_report(study):
    out, doc = study
    assert set(doc['summary']) == {'fcr-n', 'fcr-d-up', 'fcr-d-down'}
    for s in doc['summary'].values():
        assert s['requirements']['4' if s['product'] != 'fcr-n' else '1'] is False
        assert s['prequalified'] is False and s['prequalified_capacity_mw'] == 0.0
    html = (out / 'report.html').read_text()
    assert html.count('<img') >= 15 and 'data:image/png;base64,' in html
    assert (out / 'report' / 'nyquist.png').stat().st_size > 10000


def test_compensation_filter_makes_every_ramp_fail_deactivation(tmp_path):
    programme = tmp_path / 'low_load_ramps.yaml'
    programme.write_text(
        'name: low-load ramps\ntests:\n'
        '  - {id: 25, test: fcr-d-down-ramp, initial_gv: 0.65, droop: 0.04}\n'
        '  - {id: 26, test: fcr-d-down-ramp, initial_gv: 0.60, droop: 0.08, fcr_n_droop: 0.04}\n'
        '  - {id: 29, test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.04}\n')
    out = tmp_path / 'out'
    assert main(['prequal', '--programme', str(programme), '--edition', '2023', '--set',
                 'waterway.compensation_time_constant_s=1.2387', '--out', str(out)]) == 0
    doc = json.loads((out / 'results.json').read_text())
    for test in doc['tests']:
        e = next(r for r in test['results'] if r['quantity'] == 'E_overshoot')
        assert e['passed'] is False, test['id']


def test_bad_programme_entry_is_named(tmp_path, capsys):
    programme = tmp_path / 'bad.yaml'
    programme.write_text('tests:\n  - {test: fcr-n-step, initial_gv: 0.6, drop: 0.04}\n')
    assert main(['prequal', '--programme', str(programme), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert 'test 1: unknown key(s) drop' in err
