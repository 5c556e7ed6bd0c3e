"""The in-process runner: steady start, lanes, determinism."""

import numpy as np
import pytest

from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.signals.sequences import Signal
from kaplan_fcr_ros.unit_config import UnitConfig


def short(request, seconds):
    n = int(seconds * 100)
    request.signal = Signal(request.signal.t[:n], request.signal.f[:n], request.signal.events)
    return request


@pytest.mark.parametrize('direction', ['up', 'down'])
def test_combination_test_starts_in_steady_state(direction):
    # The FCR-D combination tests start at 49.9 / 50.1 Hz with FCR-N active (docs/model.md,
    # Simulation): the stabilisation period must hold no start-up transient.
    r = short(make_request(f'fcr-d-{direction}-ramp', 0.6, 0.08, fcr_n_droop=0.04), 29.0)
    res = simulate(r, progress=False)[0]
    for name in ('power_mw', 'gv_position', 'runner_angle', 'flow', 'gv_setpoint'):
        assert np.ptp(res[name]) < 1e-9, name
    # FCR-N fully activated from the first sample: GV = 0.6 +- 0.1 Hz / (50 Hz * 4 %).
    sign = 1 if direction == 'up' else -1
    assert res['gv_setpoint'][0] == pytest.approx(0.6 + sign * 0.05, abs=1e-12)


def test_lanes_give_the_same_result_one_by_one_or_together():
    unit = UnitConfig.load()
    requests = [
        short(make_request('fcr-n-sine:10', 0.75, 0.04, unit=unit), 40),
        short(make_request('fcr-d-up-ramp', 0.45, 0.04,
                           unit=unit.with_overrides({'waterway.water_time_constant_s': 0.5})),
              60),
        short(make_request('fcr-d-down-ramp', 0.7, 0.08, fcr_n_droop=0.04,
                           unit=unit.with_overrides({'governor.feedback': 'active_power'})),
              50),
    ]
    together = simulate(requests, progress=False)
    for request, batched in zip(requests, together):
        alone = simulate(request, progress=False)[0]
        assert len(alone.t) == len(batched.t)
        for name in alone.signals:
            np.testing.assert_allclose(batched[name], alone[name], rtol=0, atol=1e-12,
                                       err_msg=name)


def test_repeated_run_is_bit_identical():
    a = simulate(short(make_request('fcr-d-up-ramp', 0.62, 0.04), 60), progress=False)[0]
    b = simulate(short(make_request('fcr-d-up-ramp', 0.62, 0.04), 60), progress=False)[0]
    for name in a.signals:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_ramp_activates_power_up_and_mode_shift_runs():
    res = simulate(short(make_request('fcr-d-up-ramp', 0.45, 0.04), 60), progress=False)[0]
    t, f, p = res
    assert p[int(38 * 100)] > p[0] + 5.0  # ramp 1 activates several MW
    assert res['performance_up'].any() and not res['performance_down'].any()


def test_fcr_n_step_settles_near_theoretical_capacity():
    r = make_request('fcr-n-step', 0.6, 0.04)
    res = simulate(r, progress=False)[0]
    t, f, p = res
    window = lambda a, b: p[(t >= a) & (t < b)].mean()  # noqa: E731
    p0, p1, p3 = window(300, 360), window(600, 660), window(1200, 1260)
    dp1 = p1 - (p0 + p3) / 2
    # Dead band and backlash cost a little activation; within 10 % of dP_theo.
    assert dp1 == pytest.approx(res.metadata['capacity_mw'], rel=0.10)


# -- the batching rule (sim.runner.BATCH_KEYS / batch_key): one rule for every caller ----------

def _two_units(tmp_path, key):
    """The shipped unit and one differing from it in ``key`` only."""
    import shutil
    unit = UnitConfig.load()
    if key == 'unit.characteristic':
        copy = tmp_path / 'same_tables_other_file.npz'
        shutil.copy(unit.characteristic_path, copy)
        other = unit.with_overrides({key: str(copy)})
    elif key == 'unit.name':
        other = unit.with_overrides({key: 'another_unit'})
    else:
        other = unit.with_overrides({key: unit.get(key) * 1.05})
    return unit, other


def test_the_fits_fixed_keys_are_exactly_those_the_runner_will_not_mix(tmp_path):
    # identify/fit.SHARED_KEYS held unit.name too, which lanes may differ in: the fit refused
    # a key for a reason the runner does not have. Each key the fit holds fixed must be one
    # that build_lanes refuses to mix in one batch.
    from kaplan_fcr_ros.identify.fit import SHARED_KEYS
    from kaplan_fcr_ros.sim.runner import BATCH_KEYS, batch_key, build_lanes
    assert set(SHARED_KEYS) == set(BATCH_KEYS)
    for key in SHARED_KEYS:
        unit, other = _two_units(tmp_path, key)
        assert batch_key(unit) != batch_key(other), key
        with pytest.raises(ValueError, match='all lanes of a batch must share'):
            build_lanes([make_request('fcr-n-step', 0.6, 0.04, unit=u) for u in (unit, other)])


def test_units_differing_in_other_keys_run_in_one_batch_as_alone(tmp_path):
    from kaplan_fcr_ros.sim.runner import batch_key
    unit, other = _two_units(tmp_path, 'unit.name')
    other = other.with_overrides({'unit.rated_power_mw': 60.0})
    assert batch_key(unit) == batch_key(other)
    requests = [short(make_request('fcr-n-step', 0.6, 0.04, unit=u), 20) for u in (unit, other)]
    together = simulate(requests, progress=False)
    for request, batched in zip(requests, together):
        alone = simulate(request, progress=False)[0]
        for name in alone.signals:
            np.testing.assert_array_equal(batched[name], alone[name], err_msg=name)


def test_the_study_batches_every_two_units_the_runner_may_batch(monkeypatch):
    # Heads 33.9 m and the next double above it give the same head ratio at 33 m nominal
    # (33.9 / 33 == 33.900000000000006 / 33 in IEEE doubles): the runner shares one
    # characteristic, cam and head ratio for both. study/evaluate keyed its batches by the
    # head itself and split them into two simulate calls. (It batches by the runner's one
    # rule now, simulate_batched, whose simulate calls are counted.)
    from kaplan_fcr_ros.sim import runner
    from kaplan_fcr_ros.study import evaluate
    from kaplan_fcr_ros.sim.runner import batch_key
    heads = (33.9, float(np.nextafter(33.9, np.inf)))
    assert heads[0] != heads[1] and heads[0] / 33.0 == heads[1] / 33.0
    unit = UnitConfig.load().with_overrides({'unit.nominal_head_m': 33.0})
    units = [unit.with_overrides({'unit.head_m': h}) for h in heads]
    assert batch_key(units[0]) == batch_key(units[1])
    calls = []

    def counted(requests, **kwargs):
        calls.append([r.unit.get('unit.head_m') for r in requests])
        return simulate(requests, **kwargs)

    monkeypatch.setattr(runner, 'simulate', counted)
    tests = [{'test': 'fcr-n-sine', 'initial_gv': 0.75, 'droop': 0.04, 'periods': [10]}]
    rows = evaluate.evaluate_sets(unit, [{'unit.head_m': h} for h in heads], tests, '2023', 0.0)
    assert calls == [list(heads)]
    assert len(rows) == 2 and rows[0]['fcr-n.capacity_mw'] == rows[1]['fcr-n.capacity_mw']


def test_the_batching_rule_bounds_each_call_keeps_keys_apart_and_changes_no_number(tmp_path):
    # sim.runner.batches / simulate_batched: the one rule for programme, sweeps and fits
    # (issue 23). Lanes of one batch_key, at most max_lane_steps lane-steps a call (a longer
    # lane alone), in order; the results equal one simulate call's, bit for bit.
    from kaplan_fcr_ros.sim.runner import batches, simulate_all, simulate_batched
    unit, other = _two_units(tmp_path, 'unit.head_m')
    lengths = (300, 500, 200, 900, 100)
    requests = [short(make_request('fcr-n-step', 0.6, 0.04, unit=u), n / 100)
                for u, n in zip((unit, unit, other, unit, other), lengths)]
    assert [len(r.signal.f) for r in requests] == list(lengths)
    assert batches(requests, 800) == [[0, 1], [3], [2, 4]]
    assert batches(requests, 10 ** 9) == [[0, 1, 3], [2, 4]]
    assert batches(requests, 1) == [[0], [1], [3], [2], [4]]
    with pytest.raises(ValueError, match='max_lane_steps'):
        batches(requests, 0)
    seen = []
    together = simulate_all(requests, 800, progress=lambda k, n: seen.append((k, n)))
    assert seen[-1] == (500 + 900 + 200, 500 + 900 + 200)  # the longest lane of each call
    assert [b for b, _r in simulate_batched(requests, 800)] == [[0, 1], [3], [2, 4]]
    for request, batched in zip(requests, together):
        alone = simulate(request, progress=False)[0]
        for name in alone.signals:
            np.testing.assert_array_equal(batched[name], alone[name], err_msg=name)
