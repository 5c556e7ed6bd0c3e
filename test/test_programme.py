"""
The study programme end to end (docs/requirements.md test programme; issue: the qualitative
picture the study found for its base tuning under the 2023 edition).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main

#: results.json of this fixture's programme (study, 2023 edition, T_FME 0) written by the code
#: before scoring and the report were made fast (main at 09c618a), with the run's own paths
#: cut to their names and its timing left out: the faster code must give the same document.
#: Changed since on purpose, and only there (issue 14): Requirement 9 is judged between the
#: tested periods (the two sine sets' performance_margin and worst period, 0.326593 and
#: 0.339147 at 300 s, were the one-decade extension's 0.092274 and 0.108313 at 3000 s), and
#: the document gained the completeness of its test set (summary complete, missing,
#: borrowed, status, sine_sets; completeness; each step and ramp's endurance).
REFERENCE = Path(__file__).parent / 'data' / 'prequal_study_2023_results.json'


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


def _normalised(document):
    doc = json.loads(json.dumps(document))
    doc.pop('timing_s', None)
    # Added after the reference was written: where the result comes from (a run's date and
    # commit differ from run to run; test_provenance.py checks them).
    doc.pop('provenance')
    doc['unit_source'] = Path(doc['unit_source']).name
    # Added after the reference too: the real-time gates' limits (a PLC's I/O round trip,
    # the setpoint's age and latency; issue 15), settings a simulated programme never applies.
    for key in [k for k in doc['settings'] if k.startswith(('plc_io_max_',
                                                             'realtime_max_setpoint_'))]:
        doc['settings'].pop(key)
    # And the governor's setpoint rules (issue 24: range, start, response), which the model
    # governor always keeps: their figures are checked here, then left out.
    doc['settings'].pop('start_setpoint_tolerance_pu')
    doc['settings'].pop('response_min_setpoint_pu')
    for test in doc['tests']:
        assert test.pop('origin') == 'simulation', test['id']
        judged = test.pop('setpoints', None) or [
            s for p in test.get('periods') or [] for s in [p.get('setpoints')] if s]
        for record in judged if isinstance(judged, list) else [judged]:
            assert record['within_limits'] is True, test['id']
        if 'bag' in test:
            test['bag'] = Path(test['bag']).name
        if 'bags' in test:
            test['bags'] = [Path(b).name for b in test['bags']]
        # And which way each limit goes (issue 25): checked against the limit's shape, then
        # left out.
        for row in test.get('results') or []:
            bound = row.pop('bound', None)
            if bound is not None:
                assert (bound == 'within') is isinstance(row['limit'], list), row
                assert bound in ('>=', '<=', '>', 'within'), row
    for product in (doc.get('diagnosis') or {}).values():
        for failure in product.get('failures') or []:
            assert failure.pop('bound', None) in (None, '>=', '<=', '>', 'within'), failure
    return doc


def _differences(a, b, where='', tol=1e-9):
    """Where two JSON documents differ (numbers by more than ``tol``)."""
    if isinstance(a, bool) or isinstance(b, bool) or not (
            isinstance(a, (int, float)) and isinstance(b, (int, float))):
        if type(a) is not type(b):
            return [f'{where}: {a!r} != {b!r}']
        if isinstance(a, dict):
            out = [f'{where}/{k}: only in one' for k in set(a) ^ set(b)]
            for k in sorted(set(a) & set(b)):
                out += _differences(a[k], b[k], f'{where}/{k}', tol)
            return out
        if isinstance(a, list):
            if len(a) != len(b):
                return [f'{where}: {len(a)} items != {len(b)}']
            return [d for i, (x, y) in enumerate(zip(a, b))
                    for d in _differences(x, y, f'{where}[{i}]', tol)]
        return [] if a == b else [f'{where}: {a!r} != {b!r}']
    return [] if math.isclose(a, b, rel_tol=0, abs_tol=tol) else [f'{where}: {a!r} != {b!r}']


def test_results_equal_those_before_scoring_and_report_were_made_fast(study):
    _out, doc = study
    reference = json.loads(REFERENCE.read_text())
    assert _differences(_normalised(doc), reference) == []
    assert _differences({'x': [1.0, 2.0]}, {'x': [1.0, 2.0 + 1e-6]}) == \
        ['/x[1]: 2.0 != 2.000001']  # the comparison can fail
    timing = doc['timing_s']  # every phase timed (bench/bench_programme.py prints them)
    assert set(timing) == {'simulation', 'scoring', 'bags', 'summary', 'report', 'total'}
    assert timing['total'] >= timing['simulation'] + timing['bags'] - 0.2


def test_plotted_series_keep_every_pixel_columns_extremes():
    from kaplan_fcr_ros.prequal.plots import decimate
    rng = np.random.default_rng(7)
    t = np.arange(165_000) * 0.01  # a 1650 s ramp test at 100 Hz
    y = np.cumsum(rng.standard_normal(len(t)))
    y[12_345] = 1e3  # a one-sample spike must survive
    tt, yy = decimate(t, y, 1100)
    assert len(tt) <= 2 * 1100 + 2 and np.all(np.diff(tt) > 0)
    assert tt[0] == t[0] and tt[-1] == t[-1]
    per = 150  # ceil(165000 / 1100) samples per column
    for column in (0, 82, 500, 1099):
        part = slice(column * per, (column + 1) * per)
        inside = (tt >= t[part][0]) & (tt <= t[part][-1])
        assert yy[inside].min() == y[part].min() and yy[inside].max() == y[part].max()
    assert 1e3 in yy
    short_t, short_y = decimate(t[:4000], y[:4000], 1100)
    assert np.array_equal(short_t, t[:4000]) and np.array_equal(short_y, y[:4000])  # as is
