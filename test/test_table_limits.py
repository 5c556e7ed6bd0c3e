"""
Tables with limits (issue 27 item 8): ``characteristic`` refuses more points than it fits,
and ``identify --report`` refuses unknown columns, a quantity given twice, values and
uncertainties out of range and more runs than it simulates together, each at once, naming the
line and column. Before: a 141 x 141 grid (19 881 points, 600 KB) ran over 300 s at 2.1 GB;
1 000 report rows at distinct loads asked for 148 GiB; 1 M identical rows ran 113 s and
exited 0; an uncertainty of 1e-300 failed with "array must not contain infs or NaNs" naming no
cell; 1e300 was accepted.
"""

import time

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main as cli_main

HEADER = 'test,load_gv,droop,fcr_n_droop,period_s,quantity,value,uncertainty\n'
ROW = 'fcr-n-step,0.6,0.04,,,dP_ss,{value},{unc}\n'


def test_characteristic_refuses_a_grid_of_19881_points_at_once(tmp_path, capsys):
    g, b = np.meshgrid(np.linspace(0.3, 1, 141), np.linspace(0.2, 0.9, 141))
    table = tmp_path / 'grid.csv'
    np.savetxt(table, np.column_stack([g.ravel(), b.ravel(), 40 * g.ravel()]), delimiter=',',
               header='gv_pu,blade_pu,power_mw', comments='', fmt='%.6f')
    started = time.monotonic()
    assert cli_main(['characteristic', str(table), '--out', str(tmp_path / 'o')]) == 2
    assert time.monotonic() - started < 5.0
    err = capsys.readouterr().err
    assert f'{table}: 19881 points; at most 5000 are fitted' in err
    assert 'keep one point in 4' in err


@pytest.mark.parametrize('body,words', [
    (HEADER.replace(',uncertainty', ',uncertainty,colour') + 'fcr-n-step,0.6,0.04,,,dP_ss,3,'
     '0.1,red\n', 'line 1: unknown column(s) colour; expected test, load_gv, droop'),
    (HEADER + ROW.format(value=3, unc=0.1) * 2, 'line 3: dP_ss of fcr-n-step at Y0 0.6 is given '
     'on line 2 too; expected each quantity of a test once'),
    (HEADER + ROW.format(value=3, unc=1e-300), 'line 2, column uncertainty: 1e-300; expected '
     '1e-6 to 1e6'),
    (HEADER + ROW.format(value=1e300, unc=0.1), 'line 2, column value: 1e+300; expected at '
     'most 1e6 in size'),
    (HEADER + ''.join(f'fcr-n-step,{0.3 + i * 0.0005:.4f},0.04,,,dP_ss,3,0.1\n'
                      for i in range(1000)),
     '1000 tests, 1000 runs (a sine period is one); at most 64 are fitted'),
])
def test_identify_report_refuses_what_it_cannot_fit_naming_the_cell(tmp_path, capsys, body,
                                                                     words):
    table = tmp_path / 'report.csv'
    table.write_text(body)
    started = time.monotonic()
    assert cli_main(['identify', '--report', str(table), '--out', str(tmp_path / 'o')]) == 2
    assert time.monotonic() - started < 10.0
    err = capsys.readouterr().err
    assert words in err, err
