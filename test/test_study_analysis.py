"""
Study analyses (kaplan_fcr_ros.study.analysis): standardized regression coefficients, the
Wilson interval of a pass probability, grid heat maps and the HTML report, on synthetic
tables whose answers are known.
"""

import math

import numpy as np
import pytest

from kaplan_fcr_ros.study import analysis
from kaplan_fcr_ros.study.analysis import (classify, grid_axes, grid_matrix, pass_probability,
                                           read_table, sensitivity, standardized_regression,
                                           wilson_interval, with_summary_columns, write_csv)

KEYS = ('waterway.water_time_constant_s', 'guide_vane_servo.backlash_pu',
        'guide_vane_servo.delay_s')


def _linear_table(n=200, noise=0.0, seed=3):
    """y = 2 + 3 T_W - 50 BL + 0 T_del (+ noise): SRC_j = c_j sd(x_j) / sd(y) exactly."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0.01, 2.0, n), rng.uniform(0.0, 0.012, n),
                         rng.uniform(0.0, 1.0, n)])
    coef = np.array([3.0, -50.0, 0.0])
    y = 2.0 + x @ coef + noise * rng.standard_normal(n)
    rows = [dict(zip(KEYS, xi), **{'fcr-n-sine.stability_margin.margin': yi})
            for xi, yi in zip(x, y)]
    return rows, x, y, coef


def test_src_of_a_noise_free_linear_output_is_exact():
    rows, x, y, coef = _linear_table()
    expected = coef * x.std(axis=0, ddof=1) / y.std(ddof=1)  # definition of the SRC
    src, r2 = standardized_regression(x, y)
    np.testing.assert_allclose(src, expected, rtol=0, atol=1e-9)
    assert r2 == pytest.approx(1.0, abs=1e-9)
    records = sensitivity(rows)
    assert [r['parameter'] for r in records] == list(KEYS)
    np.testing.assert_allclose([r['src'] for r in records], expected, rtol=0, atol=1e-9)
    assert all(r['output'] == 'fcr-n-sine.stability_margin.margin' and r['n'] == 200
               for r in records)


def test_src_with_noise_keeps_order_and_r2_drops():
    rows, x, y, coef = _linear_table(noise=0.3)
    src, r2 = standardized_regression(x, y)
    # The noise-free output has sd about 3 * 0.574 ~ 1.75 (T_W) and 50 * 0.0035 ~ 0.17 (BL);
    # noise of sd 0.3 leaves R^2 about 1 - 0.09 / 3.2 ~ 0.97: clearly below 1, above 0.9.
    assert 0.9 < r2 < 0.995
    assert abs(src[0]) > abs(src[1]) > abs(src[2])
    assert abs(src[2]) < 0.05


def test_a_constant_parameter_gets_no_coefficient_and_a_constant_output_is_skipped():
    rows, x, y, _ = _linear_table(n=50)
    for row in rows:
        row['runner_servo.delay_s'] = 1.0
        row['fcr-n-step_Y0.6_Ep0.0133.dP_ss_up.margin'] = 0.07
    src, r2 = standardized_regression(np.column_stack([x, np.ones(50)]), y)
    assert math.isnan(src[3]) and r2 == pytest.approx(1.0, abs=1e-9)
    outputs = {r['output'] for r in sensitivity(rows)}
    assert outputs == {'fcr-n-sine.stability_margin.margin'}
    assert sensitivity(rows, outputs=['fcr-n-step_Y0.6_Ep0.0133.dP_ss_up.margin']) == []


def test_wilson_interval_matches_a_hand_computation():
    # 8 of 10 at z = 1.96: p = 0.8, centre 0.8 + 3.8416/20, half-width
    # 1.96 sqrt(0.016 + 3.8416/400), divided by 1 + 3.8416/10 -> 0.4902 .. 0.9433.
    z = 1.96
    p, low, high = wilson_interval(8, 10, z)
    centre, half = 0.8 + z * z / 20, z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400)
    assert p == 0.8
    assert low == pytest.approx((centre - half) / (1 + z * z / 10), abs=1e-12)
    assert high == pytest.approx((centre + half) / (1 + z * z / 10), abs=1e-12)
    assert (low, high) == pytest.approx((0.4902, 0.9433), abs=5e-5)


@pytest.mark.parametrize('k, n, low, high', [
    # Newcombe, Stat. Med. 17 (1998) 857-872, Table I, method 3 (Wilson score, no correction).
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718)])
def test_wilson_interval_reproduces_newcombes_table(k, n, low, high):
    _, lo, hi = wilson_interval(k, n)
    assert (lo, hi) == pytest.approx((low, high), abs=5e-5)


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError, match='11 passes of 10'):
        wilson_interval(11, 10)
    with pytest.raises(ValueError):
        wilson_interval(0, 0)


def test_pass_probability_per_requirement_per_product_and_all():
    # 10 sets: FCR-N Req 8 passes in 8, FCR-N Req 9 in 6 (the first 6), FCR-D up Req 2 in
    # all, one FCR-D up Req 13 blank (not evaluated: counts as not passed), the FCR-D down
    # sine set's Req 8 (it counts for both FCR-D products, as prequal's summary counts it)
    # fails in set 0; FCR-N prequalifies in 9 (a reduction factor may grant what fails).
    rows = []
    for i in range(10):
        rows.append({'set': i, 'governor.stability.gain': 0.1 * i,
                     'fcr-n-sine.R8.passed': i < 8, 'fcr-n-sine.R9.passed': i < 6,
                     'fcr-d-up-ramp_Y0.45_Ep0.04.R2.passed': True,
                     'fcr-d-up-ramp_Y0.45_Ep0.04.R13.passed': math.nan if i == 9 else True,
                     'fcr-d-down-sine.R8.passed': i > 0, 'fcr-n.prequalified': i < 9,
                     'fcr-n-sine.passed': i < 6, 'fcr-n-sine.evaluable': True})
    got = {r['what']: r for r in pass_probability(rows)}
    assert set(got) == {'fcr-n-sine.R8.passed', 'fcr-n-sine.R9.passed',
                        'fcr-d-up-ramp_Y0.45_Ep0.04.R2.passed',
                        'fcr-d-up-ramp_Y0.45_Ep0.04.R13.passed', 'fcr-d-down-sine.R8.passed',
                        'fcr-n', 'fcr-n.prequalified', 'fcr-d-up', 'fcr-d-down', 'all'}
    assert got['fcr-n-sine.R8.passed']['passed'] == 8
    assert got['fcr-n']['passed'] == 6          # both FCR-N requirements: sets 0..5
    assert got['fcr-n.prequalified']['passed'] == 9
    assert got['fcr-d-up']['passed'] == 8       # set 0 (sine Req 8), set 9 (Req 13 blank)
    assert got['fcr-d-down']['passed'] == 9
    assert got['all']['passed'] == 5            # sets 1..5
    assert (got['fcr-n']['low'], got['fcr-n']['high']) == pytest.approx(
        wilson_interval(6, 10)[1:], abs=1e-12)
    rows[0]['passed'] = True  # the engine's own verdict of the set is used when present
    assert {r['what']: r for r in pass_probability(rows)}['all']['passed'] == 1


def test_classify_and_summary_columns():
    rows = [{'set': 0, 'governor.stability.gain': 0.25, 'passed': False, 'evaluable': True,
             'min_margin': -0.02, 'min_margin_at': 'fcr-n-sine.stability_margin.margin',
             'fcr-n.prequalified': True, 'fcr-n.k_red_dyn': 0.915,
             'fcr-n-sine.passed': False, 'fcr-n-sine.evaluable': True,
             'fcr-n-sine.stability_margin': 0.41, 'fcr-n-sine.stability_margin.margin': -0.02,
             'fcr-n-sine.R8.passed': True, 'fcr-n-step_Y0.6_Ep0.0133.dP_ss_up': 9.9,
             'fcr-n-step_Y0.6_Ep0.0133.dP_ss_up.margin': 0.07,
             'fcr-n-step_Y0.6_Ep0.0133.R1.passed': False}]
    assert classify(rows) == {
        'parameters': ['governor.stability.gain'],
        'margins': ['fcr-n-sine.stability_margin.margin',
                    'fcr-n-step_Y0.6_Ep0.0133.dP_ss_up.margin'],
        'passes': ['fcr-n-sine.R8.passed', 'fcr-n-step_Y0.6_Ep0.0133.R1.passed'],
        'tests': ['fcr-n-sine.passed'], 'products': ['fcr-n.prequalified'],
        'quantities': ['fcr-n.k_red_dyn', 'fcr-n-sine.stability_margin',
                       'fcr-n-step_Y0.6_Ep0.0133.dP_ss_up']}
    row = with_summary_columns([{k: v for k, v in rows[0].items()
                                 if k not in ('min_margin', 'passed')}])[0]
    assert row['min_margin'] == -0.02 and row['passed'] is False
    assert analysis.pass_column_for('fcr-n-step_Y0.6_Ep0.0133.R1.dP_ss_up.margin',
                                    classify(rows)['passes']) == \
        'fcr-n-step_Y0.6_Ep0.0133.R1.passed'


def _grid_rows():
    """3 x 4 grid: margin = K - T/50 (zero on the line T = 50 K)."""
    rows = []
    for k in (0.2, 0.5, 0.8):
        for t in (2.0, 18.0, 34.0, 50.0):
            m = k - t / 50
            rows.append({'governor.stability.gain': k, 'governor.stability.feedback_time_s': t,
                         'fcr-n-sine.stability_margin.margin': m, 'fcr-n-sine.R8.passed': m >= 0})
    return rows


def test_grid_axes_and_matrix_recover_the_grid():
    rows = _grid_rows()
    assert grid_axes(rows) == ['governor.stability.gain', 'governor.stability.feedback_time_s']
    assert grid_axes(rows[:-1]) == []  # not a full grid
    xs, ys, z = grid_matrix(rows, 'governor.stability.feedback_time_s',
                            'governor.stability.gain', 'fcr-n-sine.stability_margin.margin')
    assert list(xs) == [2.0, 18.0, 34.0, 50.0] and list(ys) == [0.2, 0.5, 0.8]
    assert z[1, 2] == pytest.approx(0.5 - 34 / 50, abs=1e-12)


def test_grid_maps_and_report_are_written(tmp_path):
    from kaplan_fcr_ros.study.report import write_study_report
    rows = _grid_rows()
    write_csv(tmp_path / 'table.csv', rows)
    back = read_table(tmp_path / 'table.csv')
    assert back[5] == rows[5]  # floats written with repr() read back exactly
    maps = analysis.grid_maps(back, tmp_path / 'maps')
    assert [name for name, _ in maps] == ['fcr-n-sine.stability_margin.margin', 'min_margin']
    # min_margin of a set is its smallest margin, passed whether every requirement passed.
    summary = analysis.with_summary_columns(back)
    assert [r['min_margin'] for r in summary] == [r['fcr-n-sine.stability_margin.margin']
                                                  for r in rows]
    assert [r['passed'] for r in summary] == [r['fcr-n-sine.R8.passed'] for r in rows]
    assert all(p.stat().st_size > 5000 for _, p in maps)
    report = write_study_report(tmp_path)
    text = report.read_text()
    assert 'governor.stability.gain' in text and text.count('<img') == 2
    assert 'pass probability' not in text.lower()  # a grid is not a distribution


def test_a_real_grid_table_is_classified_and_mapped(tmp_path):
    # A 2 x 2 grid of the study engine (evaluate_sets) on the FCR-N sine set (10 s, 25 s).
    from kaplan_fcr_ros.study.evaluate import evaluate_sets
    from kaplan_fcr_ros.study.report import write_study_report
    from kaplan_fcr_ros.unit_config import UnitConfig
    sets = [{'governor.stability.gain': k, 'governor.stability.feedback_time_s': t}
            for k in (0.25, 0.5) for t in (10.0, 31.0)]
    tests = [{'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04, 'periods': [10, 25]}]
    rows = evaluate_sets(UnitConfig.load(), sets, tests, '2023', 0.0)
    kinds = classify(rows)
    assert kinds['parameters'] == list(sets[0])
    assert kinds['passes'] == ['fcr-n-sine.R8.passed', 'fcr-n-sine.R9.passed',
                               'fcr-n-sine.R10.passed']
    assert kinds['products'] == ['fcr-n.prequalified']  # an FCR-N test only
    assert 'fcr-n-sine.stability_margin.margin' in kinds['margins']
    xs, ys, z = grid_matrix(rows, 'governor.stability.feedback_time_s',
                            'governor.stability.gain', 'fcr-n-sine.stability_margin.margin')
    assert list(xs) == [10.0, 31.0] and list(ys) == [0.25, 0.5]
    for row in rows:  # each cell is its set's margin, exactly
        i = list(ys).index(row['governor.stability.gain'])
        j = list(xs).index(row['governor.stability.feedback_time_s'])
        assert z[i, j] == row['fcr-n-sine.stability_margin.margin']
    write_csv(tmp_path / 'table.csv', rows)
    report = write_study_report(tmp_path, spec={'grid': {}, 'edition': '2023', 't_fme': 0})
    maps = sorted(p.name for p in (tmp_path / 'maps').glob('*.png'))
    assert len(maps) == len(kinds['margins']) + 1 and 'map_min_margin.png' in maps
    assert report.read_text().count('<img') == len(maps)


# -- the one table reader (analysis.read_table, also study.sweep.read_table) -------------------

def test_the_table_reader_reads_blanks_booleans_nan_numbers_and_text_by_one_rule(tmp_path):
    from kaplan_fcr_ros.study import sweep
    path = tmp_path / 'table.csv'
    path.write_text(
        'set,governor.feedback,unit.name,governor.stability.gain,passed,fcr-n.capacity_mw,'
        'min_margin_at,x.margin\n'
        '0,guide_vane,True,0.5,True,4.25,fcr-n-step.R1.margin,\n'
        '1,active_power,1,1e-3,FALSE,nan,,inf\n'
        '2,guide_vane,unit 7,  ,false, 2 ,text here\n')
    assert sweep.read_table is read_table  # one function, importable from both modules
    rows = read_table(path)
    assert rows[0] == {'set': 0, 'governor.feedback': 'guide_vane', 'unit.name': 'True',
                       'governor.stability.gain': 0.5, 'passed': True,
                       'fcr-n.capacity_mw': 4.25, 'min_margin_at': 'fcr-n-step.R1.margin',
                       'x.margin': None}
    assert rows[1]['unit.name'] == '1'  # a text parameter stays text
    assert rows[1]['passed'] is False  # any case
    assert rows[1]['fcr-n.capacity_mw'] is None  # NaN: no value
    assert rows[1]['x.margin'] == math.inf and rows[1]['governor.stability.gain'] == 1e-3
    assert rows[2]['governor.stability.gain'] is None  # only spaces: blank
    assert rows[2]['fcr-n.capacity_mw'] == 2.0 and rows[2]['min_margin_at'] == 'text here'
    assert rows[2]['x.margin'] is None  # a cell missing from its row
    assert isinstance(rows[2]['set'], int)


def test_the_table_reader_refuses_a_table_without_rows(tmp_path):
    from kaplan_fcr_ros.errors import InputError
    path = tmp_path / 'table.csv'
    path.write_text('set,passed\n')
    with pytest.raises(InputError, match='no rows'):
        read_table(path)
