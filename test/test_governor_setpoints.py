"""
The governor's setpoints judged against the run (issue 24 items 3 and 5, issue 27 item 2):
the plant starts at the operating point whatever the governor sends first, and a governor
that starts elsewhere, drifts while the frequency holds, does not respond to the test signal
or leaves 0..1 pu makes the run not evaluable, named, in-process and in ``score`` of its bag
alike (the graph's live evaluator: test_ros_governors.py, test_ros_plc.py).

Expected values: the operating point's setpoint is the load Y0 for the FCR-N sine at 50 Hz
(the model governor's steady state, no deviation: model.md); the tolerances are the
EvaluationSettings defaults (0.01 pu at the start, 0.001 pu of movement, 0..1 pu +- 1e-6).
"""

import copy
import json

import numpy as np
import pytest

from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.evaluation.setpoints import (run_setpoint_count, setpoint_record,
                                                 start_window_ticks)
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.lanes import start_setpoint
from kaplan_fcr_ros.sim.stepper import GovernorSide, PlantSide


@pytest.fixture(scope='module')
def runs():
    """The model governor's own runs: the FCR-N 10 s sine at Y0 0.6 (200 s, a pass) and 40 s
    of an FCR-D up ramp at Y0 0.5 (its ramp starts at 30 s)."""
    requests = [make_request('fcr-n-sine:10', 0.6, 0.04),
                make_request('fcr-d-up-ramp', 0.5, 0.08, stop_s=40)]
    return requests, simulate(requests, progress=False)


def _score(result, setpoints):
    signals = dict(result.signals, gv_setpoint=np.asarray(setpoints, dtype=float))
    return score_run(result.t, signals, result.metadata)


def test_the_model_governor_keeps_every_rule_with_its_figures(runs):
    requests, results = runs
    for request, result in zip(requests, results):
        assert result.metadata['start']['expected_pu'] == pytest.approx(request.op.load_gv,
                                                                         abs=1e-12)
        score = score_run(result.t, result.signals, result.metadata)
        record = score.setpoints
        assert record['within_limits'] is True, score.notes
        assert score.evaluable == (request.test.kind == 'sine'), score.notes  # ramp: cut
        assert record['start']['within_limits'] and record['response']['responded']
        assert record['range']['outside'] == 0
        assert record['count'] == len(result.t)
    # The sine moves 0.16 s in (0.01 Hz of its 0.1 Hz amplitude): a 16-tick window; the ramp
    # holds 49.9 Hz for 30 s before it starts: the window's 10 s cap.
    assert start_window_ticks(results[0].signals['frequency']) == 16
    assert start_window_ticks(results[1].signals['frequency']) == 1000


@pytest.mark.parametrize('fault,words', [
    ('offset', ['did not start at the operating point', 'setpoint 0.6500 pu at t = 0.00 s',
                "operating point's 0.6000 pu", 'its first setpoint was 0.6500 pu']),
    ('ramp_in', ['did not start at the operating point', 'setpoint 0.0000 pu at t = 0.00 s',
                 'its first setpoint was 0.0000 pu']),
    ('zero_until_moves', ['did not start at the operating point',
                          'its first setpoint was 0.0000 pu']),
    ('drift', ['did not start at the operating point',
               'it started there and moved while the frequency held']),
    ('local', ['did not respond to the test signal', 'moved at most 0 pu']),
    ('serve5', ['published 19700 setpoint(s) outside 0..1 pu', 'the first 5 pu at setpoint '
                '300 (t = 3.00 s)']),
])
def test_a_governor_breaking_a_rule_is_named_in_process_and_in_score_of_its_bag(
        runs, tmp_path, fault, words):
    # Before: each scored as the unit: "FAIL linearity 1.0, |F| 0.000" for a governor in
    # local mode, exit 0; a 5.0 pu setpoint hidden by the servo's end stop.
    result = runs[1][0]  # the sine at Y0 0.6
    u = result.signals['gv_setpoint'].copy()
    t = result.t
    if fault == 'offset':
        u += 0.05
    elif fault == 'ramp_in':
        u = np.where(t < 5, u * t / 5, u)
    elif fault == 'zero_until_moves':
        u[:16] = 0.0
    elif fault == 'drift':  # from the operating point, 0.001 pu down per tick: 0.015 pu
        u = u - 0.001 * np.minimum(np.arange(len(u)), 15)  # off by the window's end (16)
    elif fault == 'local':
        u[:] = 0.6
    elif fault == 'serve5':
        u[300:] = 5.0
    score = _score(result, u)
    assert score.evaluable is False and score.passed is False
    note = ' '.join(score.notes)
    for w in words:
        assert w in note, note
    # The same words from the bag (its setpoints as recorded), exit 3: not evaluable.
    doctored = copy.deepcopy(result)
    doctored.signals['gv_setpoint'] = u
    bag = write_run(tmp_path / 'bag', doctored)
    js = tmp_path / 'score.json'
    assert cli_main(['score', str(bag), '--json', str(js)]) == 3
    (offline,) = json.loads(js.read_text())
    assert offline['evaluable'] is False and offline['setpoints'] == \
        json.loads(json.dumps(score.to_dict()))['setpoints']
    for w in words:
        assert w in ' '.join(offline['notes'])


def test_a_record_without_an_expected_start_judges_the_range_and_the_response_only(runs):
    result = runs[1][0]
    meta = {k: v for k, v in result.metadata.items() if k != 'start'}  # a bag before it
    record = setpoint_record(result.signals['gv_setpoint'], result.signals['frequency'], meta)
    assert 'start' not in record and 'response' in record and 'range' in record
    replay = setpoint_record([0.6] * 100, [50.0] * 100, {'kind': 'replay'})
    assert 'response' not in replay  # a replay demands nothing in particular
    held = setpoint_record([0.6] * 100, [50.0] * 100, {'kind': 'step'})
    assert 'response' not in held  # nor a step cut before its step (--stop 1)
    moved = setpoint_record([0.6] * 100, [50.0] * 50 + [49.9] * 50, {'kind': 'step'})
    assert moved['response'] == {'max_movement_pu': 0.0}
    assert setpoint_record([], [], meta) is None


def test_the_run_s_setpoints_are_cut_where_the_live_evaluator_cuts_them():
    assert run_setpoint_count(500) == 500  # stepped: one per tick
    assert run_setpoint_count(500, {'used': [-1, 0, 0, 1, 3, 3]}) == 4  # real time: used
    assert run_setpoint_count(500, {}) is None  # real time, no plant record: all


def test_the_plant_starts_at_the_operating_point_whatever_the_first_setpoint(runs):
    # Before: the plant settled at the governor's first setpoint; a PLC whose register still
    # held 0.0 started it with the guide vanes closed (0.005 MW against 37 MW).
    request, result = runs[0][0], runs[1][0]
    u0 = start_setpoint(request)
    assert u0 == result.signals['gv_setpoint'][0]  # what simulate() starts from, exactly
    settled = PlantSide.from_requests([request]).settle(np.array([u0]))
    out = settled.tick(np.array([0.0]))
    for key in ('gv_position', 'power_mw', 'flow'):
        assert out[key][0] == result.signals[key][0], key  # simulate()'s first tick
    assert settled.ticks == 1
    with pytest.raises(RuntimeError, match='ticked already'):
        settled.settle(np.array([u0]))
    # A plant settled where the model governor starts, then driven by it, is simulate().
    plant = PlantSide.from_requests([request]).settle(np.array([u0]))
    governor = GovernorSide.from_requests([request])
    power = None
    f = result.signals['frequency']
    for k in range(300):
        u, _perf = governor.tick(f[k:k + 1], power)
        power = plant.tick(u)['power_mw']
        assert power[0] == result.signals['power_mw'][k]
    # The readable (numpy) plant settles the same way.
    ref = PlantSide.from_requests([request], compiled=False).settle(np.array([u0]))
    assert ref.tick(np.array([0.0]))['power_mw'][0] == pytest.approx(
        result.signals['power_mw'][0], rel=1e-12)


def test_the_start_and_response_limits_are_settings():
    settings = EvaluationSettings()
    assert settings.start_setpoint_tolerance_pu == 0.01
    assert settings.response_min_setpoint_pu == 0.001
