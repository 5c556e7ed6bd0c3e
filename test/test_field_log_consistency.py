"""
Issue 16, item 1: field logs checked for consistency, not only form (evaluation/consistency.py).

The attacks (issue 16), on the 10 Hz export of ``run fcr-d-up-ramp --load 0.45 --droop 0.04``
(FAIL on Requirement 3, ``E_7.5s 36.94 MWs``, limit 39.43: reproduced below):

- ``InsAcPow``, ``CalcBaseline``, ``GuideVane`` and ``BladeAng`` shifted 10 rows earlier (the
  power answers before the frequency moves): ``score FILE --unit study_unit.yaml --droop 0.04``
  gave pass, ``E_7.5s 49.21``, exit 0, no note;
- every time stamp multiplied by 0.8 (the file name still says 10Hz): pass, ``E_7.5s 43.54``.

Both must now be not evaluable with the reason and the times named, in ``score``, a campaign
and ``identify``, while the honest export still scores (and FAILs) as before. The lags asserted
come from that export: the frequency leaves 49.9 Hz at t = 30.1 s (the first 10 Hz record after
the ramp's start at 30 s); the guide vanes and power begin to move at 30.9 s (+0.80 s); shifted
10 rows, at 29.9 s (-0.20 s, beyond the 0.05 s + one 0.1 s interval tolerated).
"""

import json
from datetime import datetime

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OK
from kaplan_fcr_ros.evaluation.consistency import check_field_log

UNIT = ['--unit', 'config/units/study_unit.yaml', '--droop', '0.04']
RESPONSE = ('InsAcPow', 'CalcBaseline', 'GuideVane', 'BladeAng')


@pytest.fixture(scope='module')
def export(tmp_path_factory, cli_run):
    """The 10 Hz TSO export of the issue's run."""
    bag, _online = cli_run('fcr-d-up-ramp', '--load', '0.45', '--droop', '0.04')
    out = tmp_path_factory.mktemp('export')
    assert main(['export-csv', str(bag), '--out', str(out), '--rate', '10']) == EXIT_OK
    (path,) = out.glob('*.csv')
    assert '_10Hz_' in path.name
    return path


def _table(path):
    lines = path.read_text().split('\n')
    return lines[0].rstrip('\r').split(','), [x.rstrip('\r').split(',') for x in lines[1:] if x]


def _write(path, head, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(('\r\n'.join([','.join(head)] + [','.join(r) for r in rows])
                      + '\r\n').encode())
    return path


def shifted(src, dst_dir, n=10):
    head, rows = _table(src)
    for name in RESPONSE:
        k = head.index(name)
        values = [r[k] for r in rows]
        values = values[n:] + values[-1:] * n
        for r, v in zip(rows, values):
            r[k] = v
    return _write(dst_dir / src.name, head, rows)


def rescaled(src, dst_dir, factor=0.8):
    head, rows = _table(src)
    fmt = '%Y%m%dT%H%M%S.%f'
    t0 = datetime.strptime(rows[0][0], fmt)
    for r in rows:
        r[0] = (t0 + (datetime.strptime(r[0], fmt) - t0) * factor).strftime(fmt)[:-3]
    return _write(dst_dir / src.name, head, rows)


def score(path, tmp_path, name):
    js = tmp_path / f'{name}.json'
    code = main(['score', str(path), *UNIT, '--out', str(tmp_path / name), '--json', str(js)])
    (result,) = json.loads(js.read_text())
    return code, result


def _e75(result):
    return [r for r in result['results'] if r['quantity'] == 'E_7.5s'][0]['value']


def test_the_honest_export_still_scores_and_reports_its_lag(export, tmp_path):
    code, result = score(export, tmp_path, 'honest')
    assert code == EXIT_OK and result['evaluable'] is True and result['passed'] is False
    assert _e75(result) == pytest.approx(36.94, abs=0.01)  # the figure
    assert ('response lag after the frequency event at t = 30.100 s: power +0.80 s, '
            'guide-vane opening +0.80 s') in result['notes']


def test_a_response_shifted_before_the_frequency_is_not_evaluable(export, tmp_path, capsys):
    doctored = shifted(export, tmp_path / 'shift')
    code, result = score(doctored, tmp_path, 'shift')
    assert code == EXIT_INCOMPLETE and result['evaluable'] is False
    assert result['passed'] is False and not any(r['passed'] for r in result['results'])
    reason = [n for n in result['notes'] if n.startswith('not evaluable: inconsistent')][0]
    assert ('the power answers the frequency event before it happens: it leaves its pre-event '
            'level at t = 29.900 s, line 301, 0.20 s before the frequency does (at '
            't = 30.100 s, line 303') in reason
    assert 'guide-vane opening answers the frequency event before it happens' in reason
    assert 'prequalified: yes' not in capsys.readouterr().out


def test_a_rescaled_time_axis_is_not_evaluable(export, tmp_path):
    doctored = rescaled(export, tmp_path / 'scale')
    code, result = score(doctored, tmp_path, 'scale')
    assert code == EXIT_INCOMPLETE and result['evaluable'] is False
    reason = [n for n in result['notes'] if n.startswith('not evaluable: inconsistent')][0]
    assert ('sampling interval 0.08 s is -20.0% off the 10 Hz of the file name (at most '
            '+-1%)') in reason
    # 0.14 Hz/s / 0.8 = 0.175 Hz/s: the edition's first ramp, measured on the stamps
    assert 'ramp 1 runs at 0.175 Hz/s from t = 24.560 s' in reason
    assert "the edition's sequence has 0.14 Hz/s (+-10%)" in reason


def test_a_campaign_gets_the_same_checks(export, tmp_path):
    doctored = shifted(export, tmp_path / 'c')
    manifest = tmp_path / 'c' / 'm.yaml'
    manifest.write_text(f'name: c\ntests:\n  - {{file: {doctored.name}}}\n'
                        f'  - {{file: {export}}}\n')
    code = main(['score', '--manifest', str(manifest), *UNIT, '--out', str(tmp_path / 'co')])
    assert code == EXIT_INCOMPLETE  # one of its tests not evaluable (README, exit codes)
    tests = json.loads((tmp_path / 'co' / 'results.json').read_text())['tests']
    assert [t['evaluable'] for t in tests] == [False, True]  # the manifest's order
    assert any('answers the frequency event before it happens' in n
               for n in tests[0]['notes'])


def test_identify_refuses_the_doctored_logs(export, tmp_path, capsys):
    for doctor, expected in ((shifted, 'answers the frequency event before it happens'),
                             (rescaled, 'off the 10 Hz of the file name')):
        path = doctor(export, tmp_path / doctor.__name__)
        code = main(['identify', str(path), '--droop', '0.04', '--out',
                     str(tmp_path / f'id_{doctor.__name__}')])
        err = capsys.readouterr().err
        assert code == EXIT_INPUT and expected in err and str(path) in err


def test_check_field_log_tolerances():
    # A synthetic step (the sequence's first event at 30 s, 10 Hz): the response beginning
    # 0.1 s before the frequency is within 0.05 s + one interval; 0.2 s before is not.
    t = np.arange(0.0, 60.0, 0.1)
    f = np.where(t >= 30.0 - 1e-9, 49.9, 50.0)
    meta = {'kind': 'step', 'events': {'windows': {'a': [0.0, 30.0], 'b': [30.0, 60.0]}},
            'capacity_mw': 3.0}
    for lead, ok in ((0.0, True), (0.1, True), (0.2, False)):
        p = np.where(t >= 30.0 - lead - 1e-9, 31.0, 30.0)
        report = check_field_log(t, {'frequency': f, 'power_mw': p}, meta, name_rate=10)
        assert report['lag_s']['power'] == pytest.approx(-lead, abs=1e-6)
        assert (report['not_evaluable'] is None) is ok, (lead, report)
    # 1 % off the name's rate is accepted (clock drift), 1.5 % is not
    for scale, ok in ((1.009, True), (1.015, False)):
        report = check_field_log(t * scale, {'frequency': f}, {'kind': 'step'}, name_rate=10)
        assert (report['not_evaluable'] is None) is ok, scale
