"""
`kaplan-fcr identify` (issue 8, items 5 and 6): logs made by our own model at parameters the
fit does not know, exported at 10 Hz with power-transducer noise, must give those parameters
back within the reported intervals; what the logs cannot tell is reported as such.

Expected values come from the model itself (the "truth" unit the logs were generated with)
and from the governor's steady-state law y = e / Ep (docs/model.md, Governor).
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros import DT
from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.identify import identify
from kaplan_fcr_ros.identify.compare import compare, verdicts
from kaplan_fcr_ros.identify.fit import parameters
from kaplan_fcr_ros.identify.logs import load_log, reconstruct
from kaplan_fcr_ros.identify.synthetic import steps_signal, write_log
from kaplan_fcr_ros.signals.sequences import Signal, fcr_n_step
from kaplan_fcr_ros.signals.sequences import sine as sine_signal
from kaplan_fcr_ros.sim.runner import make_request, simulate
from kaplan_fcr_ros.unit_config import UnitConfig

from conftest import reuse_first_result

BASE = UnitConfig.load()
#: The unit the logs are generated with (the fit starts from BASE, the study unit).
TRUTH = {'guide_vane_servo.time_constant_s': 0.6, 'guide_vane_servo.delay_s': 0.3,
         'waterway.water_time_constant_s': 1.5, 'guide_vane_servo.backlash_pu': 0.006}


@pytest.fixture(scope='module')
def field_logs(tmp_path_factory):
    """An FCR-N step log at 1.33 % droop (80 s) and four periods of an FCR-N 25 s sine at 4 %,
    10 Hz, +-0.5 % power noise (short, to keep the tests fast; tools/identify_demo.py runs the
    full-length tests)."""
    out = tmp_path_factory.mktemp('field')
    truth = BASE.with_overrides(TRUTH)
    step = write_log(out / 'steps', 'replay:steps', 0.6, 0.0133, truth, signal=steps_signal(),
                     seed=1)
    sine = write_log(out / 'sines', 'fcr-n-sine:25', 0.6, 0.04, truth,
                     signal=sine_signal('fcr-n', 25.0, periods=4), seed=2)
    return out, step, sine


def test_record_keeps_only_the_named_signals_and_the_same_numbers():
    request = make_request('fcr-n-sine:10', 0.6, 0.04)
    request.signal = Signal(request.signal.t[:1500], request.signal.f[:1500],
                            request.signal.events)
    full = simulate(request, progress=False)[0]
    power = simulate(request, progress=False, record=('power_mw',))[0]
    assert list(power.signals) == ['power_mw']
    assert np.array_equal(power['power_mw'], full['power_mw'])  # bit-identical
    with pytest.raises(ValueError, match='unknown signal'):
        simulate(request, progress=False, record=('torque',))


def test_reconstruct_puts_steps_at_the_sample_and_interpolates_sines():
    signal = fcr_n_step()
    t10, f10 = signal.t[::10], signal.f[::10]
    grid, f = reconstruct(t10, f10)
    # the step sequence changes only at whole seconds, so 10 Hz samples carry it exactly
    assert np.array_equal(f, signal.f[:len(f)])
    t = np.arange(0, 100, 0.1)
    sine = 50 + 0.1 * np.sin(2 * np.pi * t / 10)
    grid, f = reconstruct(t, sine)
    exact = 50 + 0.1 * np.sin(2 * np.pi * grid / 10)
    # linear interpolation error bound A (w h)^2 / 8 = 0.1 (2 pi / 10 * 0.1)^2 / 8 = 4.9e-5 Hz
    assert np.max(np.abs(f - exact)) < 5e-5


@pytest.mark.parametrize('test, load, droop, fcr_n, f0', [
    ('replay:steps', 0.55, 0.04, None, 50.0),
    ('fcr-d-up-ramp', 0.45, 0.08, 0.04, 49.9),   # FCR-N active at 49.9 Hz: y = 0.1/50/0.04
])
def test_operating_point_from_the_first_contsetp_sample(tmp_path, test, load, droop, fcr_n, f0):
    t = np.arange(3000) * DT
    signal = Signal(t, np.full_like(t, f0), {'kind': 'replay'})
    path = write_log(tmp_path, test, load, droop, BASE, fcr_n_droop=fcr_n, signal=signal,
                     test_type='Ramp' if 'ramp' in test else 'Normal')
    log = load_log(path, BASE, droop=droop, fcr_n_droop=fcr_n)
    # ContSetP has 3 decimals of %: 1e-5 pu
    assert log.op.load_gv == pytest.approx(load, abs=2e-5)
    assert log.op.fcr_n_droop == pytest.approx(fcr_n if fcr_n else droop)
    assert 'ContSetP' in log.op_source
    assert log.rate_hz == pytest.approx(10.0)


def test_a_bag_gives_its_operating_point_but_never_its_unit(tmp_path):
    recorded_unit = BASE.with_overrides({'waterway.water_time_constant_s': 2.5})
    request = make_request('fcr-n-sine:10', 0.7, 0.0133, unit=recorded_unit)
    request.signal = Signal(request.signal.t[:4000], request.signal.f[:4000],
                            request.signal.events)
    result = simulate(request, progress=False)[0]
    bag = write_run(tmp_path / 'bag', result)
    log = load_log(bag, BASE)
    assert log.op.load_gv == 0.7 and log.op.fcr_n_droop == 0.0133
    assert log.op_source == 'bag metadata'
    (p,) = parameters(BASE, ['waterway.water_time_constant_s'])
    assert p.start == 1.2  # the start unit's value, not the bag's 2.5
    result, _paths = identify([bag], BASE, [p.key], tmp_path / 'out', global_samples=0,
                              max_nfev=10)
    (test,) = result['tests']
    # simulated from the start unit, so it misses the bag's power before the fit ...
    assert test['rms_start_mw'] > 0.01
    # ... and the noise-free 100 Hz bag gives the recorded T_W back
    assert result['parameters'][p.key]['value'] == pytest.approx(2.5, rel=0.01)
    assert result['parameters'][p.key]['determined']


def test_identify_recovers_the_parameters_the_logs_determine(tmp_path, field_logs):
    folder, step, sine = field_logs
    result, (unit_path, json_path, html_path) = identify(
        [step, folder / 'sines'], BASE, list(TRUTH), tmp_path / 'out', droop=[0.0133, 0.04],
        global_samples=8, max_nfev=15)
    params = result['parameters']
    determined = [k for k, p in params.items() if p['determined']]
    # the step at 1.33 % droop (9 MW) and the sine fix the GV servo and the water column
    assert {'guide_vane_servo.time_constant_s', 'guide_vane_servo.delay_s',
            'waterway.water_time_constant_s'} <= set(determined)
    for key in determined:
        low, high = params[key]['ci']
        truth = TRUTH[key]
        assert low <= truth <= high, (key, params[key], truth)
        tolerance = 0.0015 if key.endswith('_pu') else 0.15 * truth
        assert abs(params[key]['value'] - truth) <= tolerance, (key, params[key], truth)
    for t in result['tests']:
        # the fitted model follows the log within twice the noise (done criterion)
        assert t['rms_mw'] <= 2 * t['noise_mw'], t
        assert t['rms_mw'] < t['rms_start_mw']
    document = json.loads(json_path.read_text())
    assert set(document['parameters']) == set(TRUTH)
    fitted = UnitConfig.load(unit_path)
    for key in determined:
        assert fitted.get(key) == pytest.approx(params[key]['value'])


def test_a_parameter_the_logs_cannot_see_keeps_its_start_value(tmp_path, field_logs):
    # FCR-N tests never switch FCR-D performance mode: its threshold has no effect on power,
    # so its Jacobian column is zero and no interval can be given
    _folder, step, _sine = field_logs
    key = 'governor.mode_shift.threshold_hz'
    result, _paths = identify([step], BASE, [key], tmp_path / 'out', droop=0.0133,
                              global_samples=0, max_nfev=2)
    p = result['parameters'][key]
    assert p['determined'] is False
    assert p['value'] == BASE.get(key)
    assert p['std'] is None and p['ci'] == p['bounds']


def test_cli_writes_a_unit_file_that_loads_from_any_folder(tmp_path, field_logs, monkeypatch):
    _folder, step, _sine = field_logs
    out = tmp_path / 'id'
    code = main(['identify', str(step), '--droop', '0.0133', '--fit',
                 'waterway.water_time_constant_s', '--global-samples', '0', '--max-nfev', '3',
                 '--out', str(out)])
    assert code == 0
    document = json.loads((out / 'identify.json').read_text())
    p = document['parameters']['waterway.water_time_constant_s']
    assert set(p) >= {'value', 'ci', 'determined'}
    assert document['tests'][0]['test'].startswith('replay:')
    page = (out / 'identify.html').read_text()
    assert page.count('data:image/png;base64,') == 1
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    unit = UnitConfig.load(out / 'unit.yaml')
    assert unit.characteristic_path.exists()
    assert unit.get('waterway.water_time_constant_s') == pytest.approx(p['value'])
    assert main(['unit', 'capacity', '--product', 'fcr-n', '--load', '0.6', '--droop', '0.04',
                 '--unit', str(out / 'unit.yaml')]) == 0


@pytest.mark.parametrize('args, message', [
    (['--fit', 'waterway.no_such_key'], 'waterway.no_such_key'),
    (['--fit', 'unit.head_m'], 'unit.head_m'),
    (['--droop', '0.04', '--droop', '0.04', '--droop', '0.04'], '--droop'),
])
def test_cli_input_errors_exit_2_naming_the_key(tmp_path, field_logs, capsys, args, message):
    _folder, step, _sine = field_logs
    code = main(['identify', str(step), *(args if '--droop' in args else
                                          ['--droop', '0.0133', *args]),
                 '--out', str(tmp_path / 'x')])
    assert code == 2
    assert message in capsys.readouterr().err


def test_a_csv_without_droop_is_an_input_error(tmp_path, field_logs, capsys):
    _folder, step, _sine = field_logs
    assert main(['identify', str(step), '--out', str(tmp_path / 'x')]) == 2
    err = capsys.readouterr().err
    assert str(step) in err and '--droop' in err


def row(requirement, passed, margin):
    return {'requirement': requirement, 'quantity': 'q', 'passed': passed, 'margin': margin}


def test_comparison_aggregates_both_sides_alike():
    predicted = [{'product': 'fcr-n', 'results': [row('1', True, 0.2), row('1', True, 0.1),
                                                  row('9', None, None)]},
                 {'product': 'fcr-d-up', 'results': [row('2', False, -0.3)]}]
    measured = [{'product': 'fcr-n', 'results': [row('1', False, -0.05)]},
                {'product': 'fcr-d-up', 'results': [row('2', True, 0.01), row('4', True, 1)]}]
    assert verdicts(predicted) == {('fcr-n', '1'): (True, 0.1), ('fcr-d-up', '2'): (False, -0.3)}
    c = compare(predicted, measured)
    assert c['compared'] == 2 and c['agree'] == 0
    assert c['differ'] == ['fcr-d-up 2', 'fcr-n 1']
    (only_measured,) = [r for r in c['rows'] if r['requirement'] == '4']
    assert only_measured['agree'] is None and only_measured['predicted_passed'] is None


def test_prequal_measured_compares_the_prediction_with_the_measured_results(tmp_path, capsys):
    # Both prequals run the tiny programme whole (two sine periods, about 2 s each): the
    # second writes its own report, to which the comparison is added (until issue 22 the
    # second reused the first's programme result, which since then draws the report too).
    programme = tmp_path / 'p.yaml'
    programme.write_text('name: tiny\ntests:\n  - {test: fcr-n-sine, initial_gv: 0.6, '
                         'droop: 0.04, periods: [10, 15]}\n')
    bad = tmp_path / 'bad.json'
    bad.write_text('{"tests": 3}')
    assert main(['prequal', '--programme', str(programme), '--measured', str(bad),
                 '--out', str(tmp_path / 'never')]) == 2
    assert not (tmp_path / 'never').exists()  # rejected before anything ran
    measured = tmp_path / 'measured.json'
    first = tmp_path / 'first'
    assert main(['prequal', '--programme', str(programme), '--out', str(first),
                 '--workers', '1']) == 0
    tests = json.loads((first / 'results.json').read_text())['tests']
    measured.write_text(json.dumps(tests))
    out = tmp_path / 'second'
    assert main(['prequal', '--programme', str(programme), '--measured', str(measured),
                 '--out', str(out), '--workers', '1']) == 0
    document = json.loads((out / 'results.json').read_text())
    c = document['comparison']
    # the same model on both sides: every requirement scored agrees
    assert c['compared'] > 0 and c['agree'] == c['compared'] and c['differ'] == []
    assert 'Fitted model against the measured results' in (out / 'report.html').read_text()
    assert f'agree on {c["agree"]} of {c["compared"]}' in capsys.readouterr().out
    assert (out / 'report.pdf').is_file() and (out / 'bags').is_dir()  # its own run


def test_a_campaign_manifest_gives_each_log_its_droop_and_load(tmp_path, field_logs):
    from kaplan_fcr_ros.identify import collect_logs
    folder, step, sine = field_logs
    manifest = folder / 'campaign.yaml'
    manifest.write_text(f'name: G1\ntests:\n'
                        f'  - {{file: {step.relative_to(folder)}, droop: 0.0133}}\n'
                        f'  - {{file: {sine.relative_to(folder)}, droop: 0.04, '
                        f'initial_gv: 0.6}}\n')
    files, logs = collect_logs([], BASE, manifest=manifest)
    assert [log.op.fcr_n_droop for log in logs] == [0.0133, 0.04]
    assert logs[0].op.load_gv == pytest.approx(0.6, abs=2e-5)  # from ContSetP
    assert logs[1].op.load_gv == 0.6 and 'initial_gv' in logs[1].op_source
    assert [log.test.kind for log in logs] == ['replay', 'sine']
    bad = folder / 'bad.yaml'
    bad.write_text(f'tests:\n  - {{file: {step.relative_to(folder)}}}\n')
    with pytest.raises(ValueError, match=r'bad.yaml, line 2: .*--droop'):
        collect_logs([], BASE, manifest=bad)


def test_the_bode_plot_prints_plain_numbers_when_model_and_data_agree_closely():
    # One period, measured and simulated gains 1e-5 apart: matplotlib's default axis spans
    # 1e-5 and prints its offset notation (1e-5+1.922e-1) instead of numbers (issue 14).
    import matplotlib.pyplot as plt

    from kaplan_fcr_ros.identify.report import bode_plot
    responses = [{'name': 'sine25', 'product': 'fcr-n', 'period_s': 25.0,
                  'measured': {'gain_normalized': 0.19221, 'phase_deg': -88.213},
                  'simulated': {'gain_normalized': 0.19222, 'phase_deg': -88.214}}]
    fig = bode_plot(responses)
    fig.canvas.draw()
    gain, phase = fig.axes
    for axis in (gain.yaxis, phase.yaxis, phase.xaxis):  # the gain's x is the phase's
        assert axis.get_offset_text().get_text() == ''
        labels = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
        assert labels and not any('e' in text for text in labels), labels
    low, high = gain.get_ylim()
    assert high - low >= 0.2 * 0.19221 - 1e-12  # MIN_GAIN_SPAN of the gain
    plt.close(fig)
