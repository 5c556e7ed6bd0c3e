"""
`kaplan-fcr identify --report` (issue 18, item 3): a unit fitted to a test report made from a
unit it does not know reproduces the report's quantities within their uncertainties and
predicts that unit's verdicts; a report that cannot tell a parameter leaves it undetermined.

The report is `prequal`'s results.json of a short programme (the FCR-N sines at 10, 15 and
25 s and an FCR-D up ramp) run on a "truth" unit (T_W 1.5 s, GV T_s 0.6 s; the study unit,
where the fit starts, has 1.2 s and 0.8 s): expected values are the truth unit's.
"""

import json

import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.identify.report_fit import load_report

KEYS = 'waterway.water_time_constant_s,guide_vane_servo.time_constant_s'
TRUTH = {'waterway.water_time_constant_s': 1.5, 'guide_vane_servo.time_constant_s': 0.6}


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    folder = tmp_path_factory.mktemp('report')
    programme = folder / 'p.yaml'
    programme.write_text('name: report\ntests:\n'
                         '  - {id: 1, test: fcr-n-sine, initial_gv: 0.6, droop: 0.04, '
                         'periods: [10, 15, 25]}\n'
                         '  - {id: 2, test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.04}\n')
    sets = [f'--set={k}={v}' for k, v in TRUTH.items()]
    assert main(['prequal', '--programme', str(programme), *sets, '--out',
                 str(folder / 'truth'), '--workers', '1']) in (0, 1)
    return folder, folder / 'truth' / 'results.json'


def test_a_report_fit_reproduces_the_report_and_its_verdicts(report, capsys):
    folder, results = report
    out = folder / 'fit'
    assert main(['identify', '--report', str(results), '--fit', KEYS, '--global-samples', '4',
                 '--max-nfev', '10', '--profile-points', '8', '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    document = json.loads((out / 'identify.json').read_text())
    assert document['model_check']['explained'] is True
    quantities = document['quantities']
    # 4 ramp quantities + gain and phase at 3 periods
    assert len(quantities) == 10
    assert all(q['within_uncertainty'] for q in quantities), quantities
    assert any(abs(q['z_start']) > 2 for q in quantities)  # the start unit did not
    for key, truth in TRUTH.items():
        p = document['parameters'][key]
        assert p['determined'], p
        assert p['ci'][0] <= truth <= p['ci'][1], (key, p['ci'])
        assert p['value'] == pytest.approx(truth, rel=0.05)
    c = document['comparison']
    assert c['compared'] > 0 and c['agree'] == c['compared'] and c['differ'] == []
    assert f'agree with the report on {c["agree"]} of {c["compared"]}' in printed
    assert (out / 'unit.yaml').exists() and (out / 'identify.html').exists()


def test_a_report_that_cannot_tell_a_parameter_leaves_it_undetermined(report, tmp_path):
    # Only the steady-state powers: dP_ss does not depend on the water column.
    _folder, results = report
    table = tmp_path / 'report.csv'
    rows = [r for r in load_report(results)[1] if r.quantity == 'dP_ss']
    assert rows
    table.write_text('test,load_gv,droop,fcr_n_droop,period_s,quantity,value,uncertainty\n'
                     + ''.join(f'fcr-d-up-ramp,0.45,0.04,,,dP_ss,{r.value},0.1\n'
                               for r in rows)
                     + 'fcr-n-sine,0.6,0.04,,25,gain,0.168698,\n')
    out = tmp_path / 'fit'
    assert main(['identify', '--report', str(table), '--fit', 'waterway.water_time_constant_s',
                 '--global-samples', '0', '--max-nfev', '3', '--profile-points', '4', '--out',
                 str(out)]) == 0
    p = json.loads((out / 'identify.json').read_text())['parameters'][
        'waterway.water_time_constant_s']
    assert p['determined'] is False and p['reason']
    assert p['ci'][0] <= 1.5 <= p['ci'][1]


@pytest.mark.parametrize('text, message', [
    ('test,load_gv,quantity,value\n', 'expected a header'),
    ('test,load_gv,droop,quantity,value\nfcr-n-step,0.6,0.04,E_nope,1\n', 'column quantity'),
    ('test,load_gv,droop,quantity,value\nfcr-n-step,x,0.04,dP_ss,1\n', 'line 2, column load_gv'),
])
def test_bad_report_tables_are_one_line_errors(tmp_path, capsys, text, message):
    table = tmp_path / 'r.csv'
    table.write_text(text)
    assert main(['identify', '--report', str(table), '--out', str(tmp_path / 'o')]) == 2
    assert message in capsys.readouterr().err
