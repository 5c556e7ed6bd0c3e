"""
The settle phase before a test signal (issue 24, item 4), without ROS: the run option
``settle_s`` holds the signal's first frequency that long before the test, every event time
moves by as much, the start rule looks at the end of the phase, and the unit must be steady
there (evaluation/settle.py).

Expected values: with the model governor the unit is in its steady state from the first
tick (the plant starts at the operating point's steady state, the governor at zero error),
so a settled run scores exactly as the same run without the phase (to 1e-9, rounding); the
bands are the module's (GV 0.002 pu, power 0.5 % of the operating point's power).
"""

import copy

import numpy as np
import pytest

from kaplan_fcr_ros import DT
from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main as cli_main
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.spec import RunSpec

TESTS = [('fcr-n-step', 0.6, 0.04), ('fcr-d-up-ramp', 0.45, 0.08), ('fcr-n-sine:10', 0.75, 0.04)]


@pytest.fixture(scope='module')
def pairs():
    requests = []
    for test, load, droop in TESTS:
        requests += [make_request(test, load, droop), make_request(test, load, droop,
                                                                   settle_s=10)]
    runs = simulate(requests, progress=False)
    return [(requests[i], runs[i], requests[i + 1], runs[i + 1])
            for i in range(0, len(runs), 2)]


def _numbers(value, prefix=''):
    out = {}
    if isinstance(value, dict):
        for k, v in value.items():
            out.update(_numbers(v, f'{prefix}.{k}'))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.update(_numbers(v, f'{prefix}[{i}]'))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        out[prefix] = value
    return out


def test_the_settle_phase_is_the_first_frequency_held_and_every_event_moved(pairs):
    for plain, _r, settled, _s in pairs:
        n = 1000  # 10 s of 10 ms ticks
        assert len(settled.signal.f) == len(plain.signal.f) + n
        assert np.all(settled.signal.f[:n] == plain.signal.f[0])
        assert np.array_equal(settled.signal.f[n:], plain.signal.f)
        a, b = plain.signal.events, settled.signal.events
        assert b['settle_s'] == pytest.approx(10.0)
        for name, span in (a.get('windows') or {}).items():
            assert b['windows'][name][:2] == pytest.approx((span[0] + 10, span[1] + 10))
        for ra, rb in zip(a.get('ramps') or [], b.get('ramps') or []):
            for key in ('start_s', 'end_s', 'hold_until_s'):
                assert rb[key] == pytest.approx(ra[key] + 10), key
            assert rb['target_hz'] == ra['target_hz']
        if 'stationary_start_s' in a:
            assert b['stationary_start_s'] == pytest.approx(a['stationary_start_s'] + 10)
            assert b['period_s'] == a['period_s']  # a period is no time of an event
        assert settled.options == {'settle_s': 10.0}


def test_a_settled_run_of_the_model_governor_scores_as_the_run_without(pairs):
    for plain, run, settled, srun in pairs:
        a = score_run(run.t, run.signals, run.metadata).to_dict()
        b = score_run(srun.t, srun.signals, srun.metadata).to_dict()
        assert a['passed'] == b['passed'] and a['evaluable'] == b['evaluable']
        for key in ('results', 'sine'):
            na, nb = _numbers(a.get(key)), _numbers(b.get(key))
            assert na.keys() == nb.keys()
            for k in na:
                assert nb[k] == pytest.approx(na[k], rel=1e-9, abs=1e-9), (plain.test.name, k)
        settle = b['settle']
        assert settle['steady'] is True and settle['steady_from_s'] == 0.0
        assert settle['gv_ptp_pu'] == 0.0 and settle['power_ptp_mw'] == 0.0
        assert settle['gv_pu'] == pytest.approx(plain.op.load_gv, abs=1e-9)
        assert 'settle' not in a
        # the start rule looks at the phase's last 3 s on
        assert b['setpoints']['start']['first_tick'] == 700
        assert srun.metadata['settle']['settle_s'] == 10.0


def _doctored(run, settle_ticks, ramp_ticks, until=None):
    """``run`` whose setpoints start 0.05 pu low and ramp in over ``ramp_ticks`` (a governor
    ramping in), and whose GV and power follow them (``until``: ticks they keep moving)."""
    run = copy.deepcopy(run)
    sig = run.signals
    offset = -0.05 * np.clip(1.0 - np.arange(len(sig['gv_setpoint'])) / ramp_ticks, 0, 1)
    sig['gv_setpoint'] = sig['gv_setpoint'] + offset
    moving = offset if until is None else -0.05 * np.clip(
        1.0 - np.arange(len(offset)) / until, 0, 1)
    sig['gv_position'] = sig['gv_position'] + moving
    sig['power_mw'] = sig['power_mw'] + 60.0 * moving
    return run


def test_a_governor_ramping_in_over_5_s_is_settled_or_named(pairs):
    # Issue 24: a governor that starts 0.05 pu below the operating point and ramps in over
    # 5 s. With a 10 s settle phase it is at the operating point, steady, when the test
    # starts: evaluable. Without the phase its start is named, as before.
    plain, run, _settled, srun = pairs[2]  # the 10 s sine
    ok = _doctored(srun, 1000, 500)
    result = score_run(ok.t, ok.signals, ok.metadata).to_dict()
    assert result['evaluable'], result['notes']
    assert result['setpoints']['start']['within_limits'] is True
    assert result['settle']['steady'] is True
    # steady from when the ramp-in (0.01 pu/s) came within half the GV band (0.001 pu) of its
    # end at 5 s: 4.9 s
    assert result['settle']['steady_from_s'] == pytest.approx(4.9, abs=0.015)
    named = _doctored(run, 0, 500)
    result = score_run(named.t, named.signals, named.metadata).to_dict()
    assert not result['evaluable']
    assert 'did not start at the operating point: setpoint 0.7000 pu at t = 0.00 s' in \
        ' '.join(result['notes'])
    assert 'settle' not in result


def test_a_unit_still_moving_at_the_end_of_the_settle_phase_is_named(pairs):
    # The governor ramping in over 8 s (0.006 pu off at 7 s, where the start rule's window
    # begins: it passes the 0.01 pu rule), the unit moving on until 9.5 s.
    _plain, _run, _settled, srun = pairs[2]
    moving = _doctored(srun, 1000, 800, until=950)
    result = score_run(moving.t, moving.signals, moving.metadata).to_dict()
    assert not result['evaluable']
    note = ' '.join(result['notes'])
    assert 'the unit was not steady at the end of the 10 s settle phase: in its last 3 s ' \
        'power moved' in note, note
    assert 'and the GV position moved 0.0' in note and '(at most 0.002 pu)' in note
    assert result['settle']['steady'] is False
    assert result['setpoints']['start']['within_limits'] is True
    # steady from where the GV (0.0053 pu/s) came within 0.001 pu of its end value: 9.31 s
    assert result['settle']['steady_from_s'] == pytest.approx(9.31, abs=0.015)


def test_the_settle_phase_travels_with_the_bag_and_the_spec(pairs, tmp_path, capsys):
    import json
    _plain, _run, settled, srun = pairs[2]
    bag = write_run(tmp_path / 'bag', srun)
    spec = RunSpec.from_bag(bag)
    assert spec.options == {'settle_s': 10.0}
    again = spec.to_request()
    assert np.array_equal(again.signal.f, settled.signal.f)
    assert json.dumps(again.signal.events) == json.dumps(settled.signal.events)
    out = tmp_path / 'score.json'
    assert cli_main(['score', str(bag), '--json', str(out)]) == 0
    (scored,) = json.loads(out.read_text())
    assert scored['settle']['steady'] is True and scored['settle']['settle_s'] == 10.0
    # --settle on a recorded run: changed as --stop is
    assert RunSpec.from_bag(bag).with_(options={'settle_s': None}).to_request().options == {}


@pytest.mark.parametrize('value', [-1, 601, float('nan'), True])
def test_a_settle_time_out_of_range_is_refused(value):
    with pytest.raises(InputError, match='expected seconds of sim time, 0 to 600'):
        make_request('fcr-n-step', settle_s=value)


def test_prequal_refuses_settle_without_the_graph(capsys):
    assert cli_main(['prequal', '--settle', '5']) == 2
    assert 'prequal --settle: applies to a programme on the node graph' in \
        capsys.readouterr().err


def test_the_settle_ticks_are_whole():
    request = make_request('fcr-n-step', settle_s=2.345)
    assert request.signal.events['settle_s'] == pytest.approx(int(round(2.345 / DT)) * DT)
    assert len(request.signal.f) == len(make_request('fcr-n-step').signal.f) + \
        int(round(2.345 / DT))
