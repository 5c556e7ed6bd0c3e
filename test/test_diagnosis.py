"""
Why a unit fails: the console summary and the diagnosis name, per failing requirement, the test,
direction, value, limit and margin (numbers from the results themselves), what can still be
claimed with the reduction factors (or plainly that no factor in range passes), and hints
computed from the data; sine sets print gain and phase per period; the Bode magnitude axis is
labelled.
"""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.results import TestResult
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.evaluation.sine import score_sine_set
from kaplan_fcr_ros.prequal import plots
from kaplan_fcr_ros.core.diagnosis import diagnose, summary_lines
from kaplan_fcr_ros.prequal.programme import summarise
from kaplan_fcr_ros.signals.editions import load_edition
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp, fcr_n_step
from kaplan_fcr_ros.unit_config import UnitConfig

EDITION = '2025'
#: A unit whose GV dead band + backlash is 0.0035 pu: 7 % of the 0.05 pu travel of the FCR-N
#: band at 4 % droop (0.1 Hz / (0.04 * 50 Hz)).
UNIT = UnitConfig.load().with_overrides({'guide_vane_servo.dead_band_pu': 0.002,
                                         'guide_vane_servo.backlash_pu': 0.0015,
                                         'guide_vane_servo.rate_open_pu_s': 0.02})


def _document(results, sine_groups=(), series=None, unit=UNIT):
    tests = [dict(r.to_dict(), id=str(i + 1)) for i, r in enumerate(results)]
    tests += [dict(g.to_dict(), id=f's{i + 1}') for i, g in enumerate(sine_groups)]
    document = {'edition': EDITION, 'tests': tests, 'unit': unit.to_dict() if unit else None,
                'unit_source': unit.source if unit else None,
                'settings': EvaluationSettings().to_dict(),
                'summary': summarise(list(results), list(sine_groups), EDITION)}
    document['diagnosis'] = diagnose(document, series)
    return document


def _step(delivered_up, delivered_down, capacity=10.0, droop=0.04):
    """A step test whose power answers each hold instantly with the given fractions."""
    signal = fcr_n_step(EDITION)
    t, f = signal.t, signal.f
    dev = (50.0 - f) / 0.1
    p = 30.0 + capacity * np.where(dev > 0, delivered_up, delivered_down) * dev
    meta = {'test': 'fcr-n-step', 'kind': 'step', 'product': 'fcr-n', 'direction': 'both',
            'capacity_mw': capacity, 'events': signal.events,
            'operating_point': {'load_gv': 0.6, 'fcr_n_droop': droop, 'fcr_d_droop': 0.0}}
    return score_run(t, {'frequency': f, 'power_mw': p}, meta, edition=EDITION)


def test_steady_state_shortfall_names_test_direction_value_limit_and_dead_band():
    result = _step(0.93, 0.93)
    document = _document([result])
    rows = {r['quantity']: r for r in result.to_dict()['results']}
    assert not rows['dP_ss_up']['passed'] and not rows['dP_ss_down']['passed']
    lines = summary_lines(document)
    text = '\n'.join(lines)
    for quantity, direction in (('dP_ss_up', 'up'), ('dP_ss_down', 'down')):
        r = rows[quantity]
        low, high = r['limit']
        assert (f'FAIL Requirement 1: test 1 fcr-n-step, {direction}: {quantity} = '
                f'{r["value"]:.4g} MW, limit {low:.4g} .. {high:.4g} MW, margin '
                f'{100 * r["margin"]:+.1f} % of dP_theo') in text
    # 7 % short both ways (0.93 of 10 MW against [0.95, 1.2] x 10 MW): margin -2 %.
    assert rows['dP_ss_up']['margin'] == pytest.approx(-0.02, abs=1e-6)
    hint = next(h for h in document['diagnosis']['fcr-n']['hints'] if 'shortfall' in h)
    assert 'shortfall of 7.0 % in both directions' in hint
    assert '0.0035 pu of guide-vane travel' in hint and 'full band is 0.0500 pu' in hint
    assert "the size of the unit's GV dead band + backlash (0.0035 pu, 1.0 x)" in hint
    # K_red,ss = 0.93 / 0.95 = 0.9789..., on the 0.001 grid: 0.978; capacity claimable 9.78 MW.
    summary = document['summary']['fcr-n']
    assert summary['k_red_ss'] == pytest.approx(0.978, abs=1e-9)
    assert lines[0].startswith('fcr-n ') and 'K_red,ss 0.978' in lines[0]


def test_no_factor_in_range_is_said_plainly_with_the_factor_needed():
    result = _step(0.85, 0.88)
    document = _document([result])
    summary = document['summary']['fcr-n']
    assert summary['k_red_ss'] is None
    lines = summary_lines(document)
    assert 'K_red,ss none in [0.9, 1]' in lines[0] and 'None' not in lines[0]
    capacity = document['diagnosis']['fcr-n']['capacity']['text']
    # Up delivers 8.5 MW against a lower bound of 0.95 x K x 10 MW: K <= 8.5 / 9.5 = 0.895.
    assert 'no K_red,ss in [0.9, 1] makes Requirement 1 pass' in capacity
    assert 'test 1 up would need K <= 0.895' in capacity
    assert 'test 1 down would need K <= 0.926' not in capacity  # 0.926 >= 0.9: not "needed"
    assert any(line.startswith('  capacity: ') for line in lines)


def test_asymmetric_step_is_compared_with_the_cam():
    result = _step(1.05, 0.90)
    hint = next(h for h in _document([result])['diagnosis']['fcr-n']['hints'] if 'fcr-n-step'
                in h)
    assert 'delivers up 105.0 %, down 90.0 % of |dP_theo|' in hint
    assert 'asymmetric by +/-7.5 % (up larger)' in hint
    assert "the unit's cam around Y0 = 0.6 gives" in hint
    # The common part: 1 - (1.05 + 0.90) / 2 = 2.5 %.
    assert 'shortfall of 2.5 % in both directions' in hint


def _slow_ramp(rate_pu_s=0.02, capacity=10.0, droop=0.04, y0=0.45):
    """FCR-D up ramp test of a unit whose GV runs at ``rate_pu_s`` toward its droop target."""
    signal = fcr_d_ramp('up', EDITION)
    t, f = signal.t, signal.f
    travel = 0.4 / (droop * 50.0)
    target = y0 + travel * np.clip((49.9 - f) / 0.4, 0.0, 1.0)
    gv = np.empty_like(t)
    gv[0] = y0
    dt = t[1] - t[0]
    for k in range(1, len(t)):
        gv[k] = gv[k - 1] + np.clip(target[k - 1] - gv[k - 1], -rate_pu_s * dt,
                                    rate_pu_s * dt)
    p = 20.0 + capacity * (gv - y0) / travel
    meta = {'test': 'fcr-d-up-ramp', 'kind': 'ramp', 'product': 'fcr-d-up', 'direction': 'up',
            'capacity_mw': capacity, 'events': signal.events,
            'operating_point': {'load_gv': y0, 'fcr_d_droop': droop, 'fcr_n_droop': 0.0}}
    result = score_run(t, {'frequency': f, 'power_mw': p, 'gv_position': gv}, meta,
                       edition=EDITION)
    return result, {'1': {'t': t, 'gv': gv, 'info': result.info}}


def test_slow_activation_names_the_fraction_reached_and_the_gv_rate_limit():
    result, series = _slow_ramp()
    document = _document([result], series=series)
    rows = {r['requirement']: r for r in result.to_dict()['results']}
    assert rows['2']['passed'] is False and rows['3']['passed'] is False
    # GV at 0.02 pu/s from the ramp start, travel 0.2 pu for 10 MW: 0.75 of dP_theo at 7.5 s.
    assert rows['2']['value'] == pytest.approx(7.5, abs=0.05)
    text = '\n'.join(summary_lines(document))
    r2 = rows['2']
    assert (f'FAIL Requirement 2: test 1 fcr-d-up-ramp, up: dP_7.5s = {r2["value"]:.4g} MW, '
            f'limit >= {r2["limit"]:.4g} MW, margin {100 * r2["margin"]:+.1f} % of dP_theo'
            ) in text
    hint = next(h for h in document['diagnosis']['fcr-d-up']['hints'] if 'activation' in h)
    assert f'dP_7.5s reaches {100 * r2["value"] / 10:.1f} % of |dP_theo| (86 % required)' \
        in hint
    assert f'E_7.5s is {rows["3"]["value"] / 10:.2f} s x |dP_theo| (3.2 s required)' in hint
    assert 'reach the GV rate limit (0.0200 of 0.02 pu/s' in hint
    # K_red,dyn: 0.75 / 0.86 = 0.872 passes Requirement 2, but E_7.5s / 3.2 is lower.
    k_dyn = document['summary']['fcr-d-up']['k_red_dyn']
    assert k_dyn == pytest.approx(min(r2['value'] / r2['limit'],
                                      rows['3']['value'] / rows['3']['limit']), abs=1e-3)


def test_activation_below_the_rate_limit_is_not_blamed_on_it():
    unit = UNIT.with_overrides({'guide_vane_servo.rate_open_pu_s': 0.05})
    result, series = _slow_ramp(rate_pu_s=0.02)
    document = _document([result], series=series, unit=unit)
    hint = next(h for h in document['diagnosis']['fcr-d-up']['hints'] if 'activation' in h)
    assert 'below the GV rate limit (0.05 pu/s)' in hint and 'reach the GV rate' not in hint


def _sine_group(gain, lag_s, delay_s, periods=(10, 15, 25, 40, 60, 90, 150, 300)):
    """An FCR-N sine set with F = K exp(-jw tau) / (1 + jw T) at each tested period."""
    data = load_edition(EDITION)
    rows = []
    for period in periods:
        w = 2 * np.pi / period
        F = gain * np.exp(-1j * w * delay_s) / (1 + 1j * w * lag_s)
        rows.append({'period_s': float(period), 'amplitude_mw': abs(F) * 10.0,
                     'amplitude_hz': 0.1, 'phase_deg': float(np.degrees(np.angle(F))),
                     'gain_normalized': float(abs(F)), 'F': complex(F), 'linearity': 0.05,
                     'periods_fitted': 5.0})
    results, info = score_sine_set(rows, 'fcr-n', data['limits'], data['power_system'],
                                   EvaluationSettings(), 0.9)
    group = TestResult('fcr-n-sine', 'fcr-n', '', EDITION, {'load_gv': 0.75}, 10.0,
                       results=results, sine=rows, reduction={'k_red_dyn': info['k_red_dyn']},
                       info=info)
    return group


def test_stability_margin_is_limited_at_the_nearest_tested_period():
    group = _sine_group(0.5, 10.0, 1.0)
    document = _document([], [group])
    r8 = next(r for r in group.to_dict()['results'] if r['requirement'] == '8')
    assert r8['passed'] is False
    # Independent: |1 + F G| of the exact F on a dense grid, with G of requirements.md's
    # FCR-N stability case (600 MW per 0.1 Hz, S_n 23 000 MW, H 5.2174 s, K_f 0.01).
    w = np.logspace(np.log10(2 * np.pi / 300), np.log10(2 * np.pi / 10), 20000)
    F = 0.5 * np.exp(-1j * w) / (1 + 10j * w)
    G = (600 / 0.1) * (50 / 23000) / (2 * 5.2174 * 1j * w + 0.01 * 50)
    worst = 2 * np.pi / w[np.argmin(np.abs(1 + F * G))]
    assert worst == pytest.approx(24.05, abs=0.3)
    nearest = 25  # of the tested 10, 15, 25, 40, ... s
    hint = next(h for h in document['diagnosis']['fcr-n']['hints'] if 'stability' in h)
    assert f'stability margin R = {r8["value"]:.3f} (limit 0.43) limited at the {nearest} s ' \
           'period' in hint
    text = '\n'.join(summary_lines(document))
    assert (f'FAIL Requirement 8: test s1 fcr-n-sine, both: stability_margin = '
            f'{r8["value"]:.4g}, limit >= 0.43, margin {100 * r8["margin"]:+.1f} % of the '
            'limit') in text
    assert 'passes left of -1' not in hint
    # Gain and phase per period, from the rows.
    for row in group.sine:
        assert (f'{row["period_s"]:>6g} s  |F| {row["gain_normalized"]:7.3f}  phase '
                f'{row["phase_deg"]:8.1f} deg') in text


def test_bode_magnitude_axis_is_labelled_with_numbers():
    group = _sine_group(1.0, 5.0, 2.0)
    fig = plots.bode_figure([SimpleNamespace(product='fcr-n', sine=group.sine, info=group.info)])
    magnitude = fig.axes[0]
    fig.canvas.draw()
    assert magnitude.get_ylabel() == 'magnitude |F(jw)| (normalised, pu)'
    low, high = magnitude.get_ylim()
    labels = [t.get_text() for t in magnitude.get_yticklabels(minor=False) +
              magnitude.get_yticklabels(minor=True)
              if low <= t.get_position()[1] <= high and t.get_text()]
    # |F| spans 0.05 .. 0.5 here: at least three numbered ticks inside the axis.
    assert len(labels) >= 3, labels
    # The tested periods are labelled once, on the top axis (not beside each point).
    (top,) = magnitude.child_axes
    periods = [t.get_text() for t in top.get_xticklabels()]
    assert '15' in periods and '300' in periods and top.get_xlabel() == 'tested periods (s)'
    plots.plt.close(fig)


def test_bode_period_labels_do_not_overprint_with_two_products():
    # The study's periods, FCR-N and FCR-D with nearly the same response: their labels
    # beside each point overprinted (issue 14).
    periods = (10, 15, 25, 40, 50, 60, 70, 90, 150, 300)
    groups = [SimpleNamespace(product=product, sine=g.sine, info=g.info) for product, g in
              (('fcr-n', _sine_group(1.0, 5.0, 2.0, periods)),
               ('fcr-d-down', _sine_group(0.98, 5.0, 1.8, periods)))]
    fig = plots.bode_figure(groups)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    top = fig.axes[0].child_axes[0]
    labels = [t for t in [t for ax in fig.axes for t in ax.texts] + top.get_xticklabels()
              if t.get_visible() and t.get_text()]  # every label naming a period
    boxes = [t.get_window_extent(renderer) for t in labels]
    overlapping = [(labels[i].get_text(), labels[j].get_text())
                   for i in range(len(boxes)) for j in range(i + 1, len(boxes))
                   if boxes[i].overlaps(boxes[j])]
    assert overlapping == []
    assert len(labels) == 10
    plots.plt.close(fig)


def test_prequal_console_names_every_failure(tmp_path, capsys):
    programme = tmp_path / 'p.yaml'
    programme.write_text('name: one\ntests:\n  - {id: 1, test: fcr-d-up-ramp, initial_gv: 0.45,'
                         ' droop: 0.04}\n')
    assert main(['prequal', '--programme', str(programme), '--out', str(tmp_path / 'out'),
                 '--workers', '1']) == 0
    out = capsys.readouterr().out
    document = json.loads((tmp_path / 'out' / 'results.json').read_text())
    (test,) = document['tests']
    failing = [r for r in test['results'] if r['passed'] is False]
    assert failing  # the study unit's E_7.5s at Y0 = 0.45, 4 % (Requirement 3)
    for r in failing:
        limit = (f'{r["limit"][0]:.4g} .. {r["limit"][1]:.4g}' if isinstance(r['limit'], list)
                 else f'{">=" if r["value"] < r["limit"] else "<="} {r["limit"]:.4g}')
        assert (f'FAIL Requirement {r["requirement"]}: test 1 fcr-d-up-ramp, up: '
                f'{r["quantity"]} = {r["value"]:.4g} {r["unit"]}, limit {limit} {r["unit"]}, '
                f'margin {100 * r["margin"]:+.1f} %') in out
    assert document['diagnosis']['fcr-d-up']['failures']
    html = (tmp_path / 'out' / 'report.html').read_text()
    assert 'Why it fails, and what would help' in html
