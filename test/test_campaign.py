"""
Field campaigns: a manifest of TSO CSV files (made from our own runs) scores into one results
document and report whose numbers equal scoring each file alone with its capacity; capacities
computed from a unit file at the log's own operating point; manifest errors name line and key.
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros.bag.tso_csv import export_bag, read_tso_csv, write_tso_csv
from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.prequal.campaign import load_manifest, pre_test_state, whole_periods_mean
from kaplan_fcr_ros.sim.runner import make_request, simulate
from kaplan_fcr_ros.unit_config import DEFAULT_UNIT

TESTS = [('fcr-n-step', 0.6, 0.0133), ('fcr-d-up-ramp', 0.45, 0.04),
         ('fcr-n-sine:10', 0.75, 0.04), ('fcr-n-sine:25', 0.75, 0.04),
         ('fcr-n-sine:60', 0.75, 0.04)]


@pytest.fixture(scope='module')
def field(tmp_path_factory):
    """Our own runs as TSO CSV files (100 Hz, export-csv's format) in ``field/logs``."""
    root = tmp_path_factory.mktemp('campaign')
    requests = [make_request(t, load, droop) for t, load, droop in TESTS]
    results = simulate(requests, label='campaign fixture')
    logs = root / 'field' / 'logs'
    files = {}
    for (name, load, droop), result in zip(TESTS, results):
        bag = root / 'bags' / name.replace(':', '_')
        write_run(bag, result)
        files[name] = (export_bag(bag, logs), result.metadata)
    return root, files


def _score_json(tmp_path, *args):
    js = tmp_path / f'score_{len(list(tmp_path.glob("score_*")))}.json'
    code = main(['score', *args, '--json', str(js)])
    return code, json.loads(js.read_text())


def _rows(test):
    return [(r['requirement'], r['quantity'], r['value'], r['limit'], r['passed'])
            for r in test['results']]


def test_manifest_campaign_equals_scoring_each_file_alone(tmp_path, field):
    root, files = field
    manifest = root / 'field' / 'campaign.yaml'
    lines = ['name: G1 spring', 'tests:']
    for name, (path, meta) in files.items():
        # Relative to the manifest's folder.
        lines.append(f'  - {{file: logs/{path.name}, capacity: {meta["capacity_mw"]!r}}}')
    manifest.write_text('\n'.join(lines) + '\n')
    out = tmp_path / 'report'
    code, tests = _score_json(tmp_path, '--manifest', str(manifest), '--out', str(out))
    assert code == 0
    document = json.loads((out / 'results.json').read_text())
    assert document['kind'] == 'campaign' and document['programme'] == 'G1 spring'
    assert tests == document['tests']
    by_test = {t['test']: t for t in document['tests']}
    # Each file alone, with its own capacity (the sine set as one call, one F(jw)).
    for name in ('fcr-n-step', 'fcr-d-up-ramp'):
        path, meta = files[name]
        code, (alone,) = _score_json(tmp_path, str(path), '--capacity',
                                     repr(meta['capacity_mw']))
        assert code == 0
        assert _rows(by_test[name]) == _rows(alone)
        assert by_test[name]['reduction'] == alone['reduction']
        assert by_test[name]['capacity_source']['kind'] == 'manifest'
        assert 'campaign.yaml, line' in by_test[name]['capacity_source']['text']
    sines = [files[n][0] for n in ('fcr-n-sine:10', 'fcr-n-sine:25', 'fcr-n-sine:60')]
    capacity = files['fcr-n-sine:10'][1]['capacity_mw']
    code, (alone,) = _score_json(tmp_path, *map(str, sines), '--capacity', repr(capacity))
    group = by_test['fcr-n-sine']
    assert [r['period_s'] for r in group['sine']] == [10, 25, 60]
    assert _rows(group) == _rows(alone) and group['sine'] == alone['sine']
    # The summary is prequal's: the reduction factors are the smallest of the tests'.
    summary = document['summary']['fcr-n']
    assert summary['k_red_ss'] == by_test['fcr-n-step']['reduction']['k_red_ss']
    assert summary['k_red_dyn'] == group['reduction']['k_red_dyn']
    (point,) = summary['points']
    assert point['dP_theo_mw'] == pytest.approx(files['fcr-n-step'][1]['capacity_mw'], abs=1e-6)
    assert point['capacity_source'].startswith('manifest value')
    assert document['summary']['fcr-d-up']['k_red_dyn'] == \
        by_test['fcr-d-up-ramp']['reduction']['k_red_dyn']
    html = (out / 'report.html').read_text()
    assert 'Field campaign <b>G1 spring</b>' in html and 'dP_theo from' in html
    assert html.count('manifest value') >= 3
    assert (out / 'report' / 'bode.png').exists()


def test_capacity_computed_from_the_unit_at_the_logs_operating_point(tmp_path, field):
    root, files = field
    step, meta = files['fcr-n-step']
    ramp, ramp_meta = files['fcr-d-up-ramp']
    sine, sine_meta = files['fcr-n-sine:25']
    manifest = tmp_path / 'campaign.csv'
    # CSV manifest, semicolons, absolute paths, droop per line (the step's) and --droop (others).
    manifest.write_text('# G1\nfile;test;droop\n'
                        f'{step};fcr-n-step;0.0133\n{ramp};;\n{sine};;\n')
    code, tests = _score_json(tmp_path, '--manifest', str(manifest), '--unit',
                              str(DEFAULT_UNIT), '--droop', '0.04', '--out',
                              str(tmp_path / 'out'))
    # One sine period is no Nyquist curve: the set is not evaluable (exit 3), as prequal has it.
    assert code == 3
    by_test = {t['test']: t for t in tests}
    assert not by_test['fcr-n-sine']['evaluable']
    assert any('1 period(s), expected at least 2' in n for n in by_test['fcr-n-sine']['notes'])
    # The simulator computed dP_theo from the same unit at the requested Y0; the log's GV
    # (written to 0.001 %) gives the same Y0 to 1e-5 pu, so the same capacity to 1e-4 MW.
    for name, m in (('fcr-n-step', meta), ('fcr-d-up-ramp', ramp_meta)):
        test = by_test[name]
        assert test['capacity_mw'] == pytest.approx(m['capacity_mw'], abs=1e-4)
        source = test['capacity_source']
        assert source['kind'] == 'unit' and source['unit_file'] == str(DEFAULT_UNIT)
        assert 'GuideVane' in source['text'] and 'pre-test steady state' in source['text']
        assert test['operating_point']['load_gv'] == pytest.approx(
            m['operating_point']['load_gv'], abs=1e-5)
    assert 'droop 0.0133 (manifest)' in by_test['fcr-n-step']['capacity_source']['text']
    assert 'droop 0.04 (--droop)' in by_test['fcr-d-up-ramp']['capacity_source']['text']
    # A sine test has no pre-test steady state: Y0 is the GV's mean over whole periods, which
    # backlash and the cam's curvature move by less than 0.002 pu from the centre 0.75.
    single = by_test['fcr-n-sine']  # a set of one period
    assert 'whole sine periods' in single['capacity_source']['text']
    assert single['operating_point']['load_gv'] == pytest.approx(0.75, abs=2e-3)
    assert single['capacity_mw'] == pytest.approx(sine_meta['capacity_mw'], rel=0.01)
    html = (tmp_path / 'out' / 'report.html').read_text()
    assert f'computed from unit file {DEFAULT_UNIT}' in html


def test_contsetp_is_used_when_the_log_has_no_guide_vane_column(tmp_path, field):
    _root, files = field
    step, meta = files['fcr-n-step']
    log = read_tso_csv(step)
    columns = {k: v for k, v in log.columns.items() if k != 'GuideVane'}
    path = write_tso_csv(tmp_path / step.name, log.t, columns)
    code, (test,) = _score_json(tmp_path, str(path), '--unit', str(DEFAULT_UNIT), '--droop',
                                '0.0133')
    assert code == 0
    assert 'ContSetP' in test['capacity_source']['text']
    assert test['capacity_mw'] == pytest.approx(meta['capacity_mw'], abs=1e-4)


def test_manifest_errors_name_line_and_key(tmp_path, field, capsys):
    _root, files = field
    step = files['fcr-n-step'][0]
    cases = [
        (f'tests:\n  - {{file: {step}, capacity: 3}}\n  - {{file: {step}, droop: four}}\n',
         ['line 3', 'key droop', "'four'", 'not a number']),
        (f'tests:\n  - {{file: {step}, capcity: 3}}\n', ['line 2', "unknown key 'capcity'"]),
        ('tests:\n  - {file: nowhere.csv, capacity: 3}\n',
         ['line 2', 'key file', 'nowhere.csv', str(tmp_path / 'nowhere.csv')]),
        (f'tests:\n  - {{file: {step}, initial_gv: 1.5}}\n',
         ['line 2', 'key initial_gv', '1.5', 'between 0 and 1']),
        (f'tests:\n  - {{file: {step}}}\n', ['line 2', 'no capacity', '--unit']),
    ]
    for text, expected in cases:
        manifest = tmp_path / 'm.yaml'
        manifest.write_text(text)
        assert main(['score', '--manifest', str(manifest), '--out', str(tmp_path / 'o')]) == 2
        err = capsys.readouterr().err
        assert f'manifest {manifest}' in err
        for part in expected:
            assert part in err, (part, err)
    manifest = tmp_path / 'm.csv'
    manifest.write_text(f'file,capacity\n{step},3\n{step},-1\n')
    with pytest.raises(InputError, match=r'm\.csv, line 3, key capacity: .-1., expected a '
                                         r'number > 0'):
        load_manifest(manifest)


def test_pre_test_state_is_the_mean_before_the_frequency_moves():
    # Independent: GV 0.6 with +/-0.001 noise for 40 s, then the step; the window is the last
    # 30 s before the frequency leaves 50 Hz by 5 mHz.
    t = np.arange(0, 100, 0.1)
    f = np.where(t < 40, 50.0, 49.9)
    rng = np.random.default_rng(1)
    gv = 60.0 + rng.uniform(-0.1, 0.1, len(t)) + np.where(t < 40, 0.0, 5.0)
    value, (start, end) = pre_test_state(t, f, gv, 'GuideVane', 'x.csv')
    assert (start, end) == (pytest.approx(10.0), pytest.approx(40.0))
    assert value == pytest.approx(gv[(t >= 10) & (t < 40)].mean(), abs=1e-12)
    with pytest.raises(InputError, match='x.csv.*1.0 s after the first record.*initial_gv'):
        pre_test_state(t, np.where(t < 1, 50.0, 49.9), gv, 'GuideVane', 'x.csv')
    # Sine: whole periods at the end (2 of 40 s in 100 s: 20-100 s).
    value, (start, end) = whole_periods_mean(t, 60 + np.sin(2 * np.pi * t / 40), 40.0,
                                             'GuideVane', 'x.csv')
    assert (start, end) == (pytest.approx(20.0), pytest.approx(100.0))
    assert value == pytest.approx(60.0, abs=1e-3)


def test_a_bag_in_a_manifest_keeps_its_own_capacity(tmp_path, field):
    root, files = field
    bag = root / 'bags' / 'fcr-d-up-ramp'
    manifest = tmp_path / 'm.yaml'
    manifest.write_text(f'- {{file: {bag}, id: G1 ramp/1}}\n')
    code, (test,) = _score_json(tmp_path, '--manifest', str(manifest), '--out',
                                str(tmp_path / 'o'))
    assert code == 0
    assert test['id'] == 'G1 ramp/1' and test['capacity_source']['kind'] == 'bag'
    # An id that is no file name still names its figure.
    assert (tmp_path / 'o' / 'report' / 'test_G1_ramp_1_fcr-d-up-ramp.png').exists()
    assert test['capacity_mw'] == pytest.approx(files['fcr-d-up-ramp'][1]['capacity_mw'],
                                                abs=1e-6)


def test_a_log_that_cannot_be_scored_is_named_and_exits_3(tmp_path, field, capsys):
    _root, files = field
    step, meta = files['fcr-n-step']
    log = read_tso_csv(step)
    keep = log.t < 800.0  # the logger stopped in the P_ss2 hold: holds P_ss2, P_ss3 missing
    cut = write_tso_csv(tmp_path / step.name, log.t[keep],
                        {k: v[keep] for k, v in log.columns.items()})
    manifest = tmp_path / 'm.csv'
    manifest.write_text(f'file,capacity\n{cut},{meta["capacity_mw"]!r}\n')
    code = main(['score', '--manifest', str(manifest), '--out', str(tmp_path / 'o')])
    out = capsys.readouterr().out
    document = json.loads((tmp_path / 'o' / 'results.json').read_text())
    (test,) = document['tests']
    assert code == 3 and not test['evaluable']
    assert f'NOT EVALUABLE test 1 fcr-n-step could not be scored: {test["notes"][0]}' in out
    assert 'not evaluable: fcr-n-step' in document['diagnosis']['fcr-n']['capacity']['text']
    assert document['summary']['fcr-n']['prequalified'] is False
