"""
The compiled core (sim/kernel.py) against the numpy reference blocks of model/, and the
per-tick path (what the governor and plant nodes call, one lane and one message at a time)
against the trajectory path (simulate(): one compiled call over all ticks and lanes).

Expected values come from the numpy blocks themselves (model/governor.py, plant.py, servo.py,
waterway.py, characteristic.py), stepped through the same protocol (sim/stepper.py with
``compiled=False``).
"""

import numpy as np
import pytest

from kaplan_fcr_ros.model import waterway
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.runner import SIGNALS, build_lanes
from kaplan_fcr_ros.sim.stepper import PLANT_OUTPUTS, GovernorSide, Lockstep, PlantSide
from kaplan_fcr_ros.signals.sequences import Signal
from kaplan_fcr_ros.unit_config import UnitConfig

FEEDBACKS = ('guide_vane', 'active_power', 'tabulated_guide_vane')


def short(request, seconds):
    n = int(seconds * 100)
    request.signal = Signal(request.signal.t[:n], request.signal.f[:n], request.signal.events)
    return request


@pytest.fixture(scope='module')
def replay_csv(tmp_path_factory):
    # A recorded-looking frequency: slow wander plus a 0.15 Hz dip, 33 s at 100 Hz.
    path = tmp_path_factory.mktemp('replay') / 'grid.csv'
    t = np.arange(3300) * 0.01
    f = 50.0 + 0.04 * np.sin(2 * np.pi * t / 17.0) - 0.15 * ((t > 20) & (t < 28))
    np.savetxt(path, np.column_stack([t, f]), delimiter=',', header='time_s,frequency_hz',
               comments='', fmt='%.6f')
    return path


def lanes_for(feedback, replay_csv):
    """Every test kind, compensation filter on, lanes of different lengths and parameters."""
    unit = UnitConfig.load().with_overrides({
        'governor.feedback': feedback, 'waterway.compensation_time_constant_s': 1.2387})
    other = unit.with_overrides({
        'waterway.water_time_constant_s': 0.6, 'guide_vane_servo.delay_s': 0.35,
        'runner_servo.dead_band_pu': 0.009, 'governor.performance.gain': 0.45,
        'governor.mode_shift.max_on_s': 4.0})
    return [
        short(make_request('fcr-n-step', 0.6, 0.04, unit=unit), 42),  # step at 30 s
        # Mode shift on at 30.71 s, expiring after max_on (4 s here: K differs -> rebase).
        short(make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04, unit=other), 38),
        short(make_request('fcr-d-down-ramp', 0.7, 0.08, fcr_n_droop=0.04, unit=unit), 36),
        short(make_request('fcr-n-sine:10', 0.75, 0.04, unit=other), 25),
        short(make_request('fcr-d-up-sine:20', 0.5, 0.04, unit=unit), 30),
        make_request(f'replay:{replay_csv}', 0.6, 0.0133, unit=other),
    ]


def reference(requests):
    """The numpy blocks through the same protocol, all lanes in one batch (last f held)."""
    governor, plant, _ = build_lanes(requests)
    lengths = [len(r.signal.f) for r in requests]
    steps = max(lengths)
    freq = np.empty((steps, len(requests)))
    for i, r in enumerate(requests):
        freq[:lengths[i], i] = r.signal.f
        freq[lengths[i]:, i] = r.signal.f[-1]
    rec = {name: np.empty((steps, len(requests))) for name in SIGNALS}
    Lockstep(governor, plant, compiled=False).run(freq, rec)
    return [{name: rec[name][:n, i] for name in SIGNALS} for i, n in enumerate(lengths)]


def graph_like(request):
    """One lane as the nodes run it: one GovernorSide and one PlantSide, message by message,
    values crossing as Python floats (as in a Float64 message)."""
    governor = GovernorSide.from_requests([request])
    plant = PlantSide.from_requests([request])
    rec = {name: [] for name in SIGNALS}
    power = None
    for f in request.signal.f:
        u, performance = governor.tick(np.array([float(f)]),
                                       None if power is None else np.array([power]))
        out = plant.tick(np.array([float(u[0])]))
        power = float(out['power_mw'][0])
        for name, value in (('frequency', f), ('gv_setpoint', u[0]),
                            ('performance_up', performance[0, 0]),
                            ('performance_down', performance[0, 1])):
            rec[name].append(value)
        for name in PLANT_OUTPUTS:
            rec[name].append(out[name][0])
    return {name: np.array(v, dtype=float) for name, v in rec.items()}


@pytest.mark.parametrize('feedback', FEEDBACKS)
def test_graph_ticks_and_trajectory_are_bit_identical(feedback, replay_csv):
    requests = lanes_for(feedback, replay_csv)
    batch = simulate(requests, progress=False)
    assert len({len(r.t) for r in batch}) == len(batch)  # all lengths differ
    for request, result in zip(requests, batch):
        ticked = graph_like(request)
        for name in SIGNALS:
            assert np.array_equal(result[name].astype(float), ticked[name]), \
                (feedback, request.test.name, name)
    # The modes did switch, so the mode-shift and rebase paths were compared too.
    assert batch[1]['performance_up'].any() and not batch[1]['performance_up'][-1]


@pytest.mark.parametrize('feedback', FEEDBACKS)
def test_kernel_matches_numpy_blocks(feedback, replay_csv, monkeypatch):
    requests = lanes_for(feedback, replay_csv)
    compiled = simulate(requests, progress=False)
    # The same IEEE operations in the same order, the C library's tanh in both: bit-identical.
    for request, result, ref in zip(requests, compiled, reference(requests)):
        for name in SIGNALS:
            assert np.array_equal(result[name].astype(float), ref[name]), \
                (request.test.name, name)
    # numpy's SIMD tanh in the water column differs from libm's by <= 1 ulp for about a third
    # of the arguments: the signals then stay within 1e-12 relative (measured: < 2e-14).
    monkeypatch.setattr(waterway, '_tanh', np.tanh)
    for result, ref in zip(compiled, reference(requests)):
        for name in SIGNALS:
            np.testing.assert_allclose(result[name].astype(float), ref[name], rtol=1e-12,
                                       atol=0, err_msg=name)


def test_lockstep_run_equals_ticks_and_continues():
    # Lockstep.run over a (steps, n) trajectory, then more ticks: same as ticking throughout.
    requests = [short(make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04), 40),
                short(make_request('fcr-n-sine:10', 0.7, 0.04), 40)]
    freq = np.column_stack([r.signal.f for r in requests])
    a = Lockstep.from_requests(requests)
    rec = {name: np.empty((3000, 2)) for name in ('power_mw', 'gv_setpoint')}
    a.run(freq[:3000], rec)
    b = Lockstep.from_requests(requests)
    for k in range(3000):
        u, _perf, out = b.tick(freq[k])
        assert np.array_equal(rec['gv_setpoint'][k], u)
        assert np.array_equal(rec['power_mw'][k], out['power_mw'])
    for k in range(3000, 4000):
        ua, _pa, oa = a.tick(freq[k])
        ub, _pb, ob = b.tick(freq[k])
        assert np.array_equal(ua, ub) and np.array_equal(oa['power_mw'], ob['power_mw'])


def test_record_stores_only_the_named_signals():
    requests = [short(make_request('fcr-n-step', 0.6, 0.04), 30),
                short(make_request('fcr-n-step', 0.5, 0.04), 20)]
    full = simulate(requests, progress=False)
    some = simulate(requests, progress=False, record=('power_mw', 'performance_up'))
    for a, b in zip(full, some):
        assert set(b.signals) == {'power_mw', 'performance_up'}
        assert np.array_equal(a['power_mw'], b['power_mw'])
        assert b['performance_up'].dtype == bool
    # One buffer of two signals x (3000 + 2000) samples holds everything recorded.
    assert some[0]['power_mw'].base.shape == (2, 5000)
    assert some[1]['power_mw'].base is some[0]['power_mw'].base


def test_per_lane_state_layout_matches_the_blocks():
    # The packed parameters are the numpy blocks' own derived values (one source of truth).
    request = make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04)
    governor, plant, _ = build_lanes([request])
    side = PlantSide(plant)
    from kaplan_fcr_ros.sim import kernel
    assert side.pf[0, kernel.P_GV] == plant.gv.gain[0]
    assert side.pi[0, kernel.PI_RU_DELAY] == 100  # 1.0 s runner delay at 10 ms
    g = GovernorSide(governor, plant.rated_power_mw)
    assert g.gf[0, kernel.G_DEC_PERF + 1] == governor._decay[1][0, 1]
    assert g.uses_power is False


def test_no_writable_cache_falls_back_to_compiling(tmp_path, monkeypatch):
    # A read-only install with no writable home: numba finds no cache location and refuses
    # cache=True; the kernel's decorator then compiles in memory instead of failing at import.
    import numba

    from kaplan_fcr_ros.sim import kernel
    blocked = tmp_path / 'file'
    blocked.write_text('')
    monkeypatch.setattr(numba.config, 'CACHE_DIR', str(blocked / 'cache'))
    monkeypatch.setattr(numba.config, 'CACHE_LOCATOR_CLASSES', 'UserProvidedCacheLocator')
    with pytest.raises(RuntimeError, match='cannot cache'):
        numba.njit(cache=True)(lambda x: x + 1)
    twice = kernel.njit(cache=True, error_model='numpy')(lambda x: 2.0 * x)
    assert twice(1.5) == 3.0


def test_a_first_call_that_compiles_says_so_and_how_long_it_took():
    # Issue 22: the first run after an install spent ~60 s compiling the core with no word.
    import io
    import time

    from kaplan_fcr_ros.sim.notice import compiling_notice

    class Fresh:  # a numba dispatcher before its first call: no signatures loaded
        signatures = []
    stream = io.StringIO()
    with compiling_notice(Fresh(), stream, after_s=0.05):
        time.sleep(0.3)  # compiling
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith('kaplan_fcr_ros: compiling the simulation core')
    took = float(lines[1].split(' in ')[1].split()[0])
    assert lines[1].startswith('kaplan_fcr_ros: simulation core compiled in')
    assert 0.25 <= took < 5, lines  # the 0.3 s it took, printed to 0.1 s
    quiet = io.StringIO()
    with compiling_notice(Fresh(), quiet, after_s=1.0):
        time.sleep(0.01)  # a cache load: shorter than the notice's delay
    time.sleep(1.1)  # the timer was cancelled, not only late
    assert quiet.getvalue() == ''

    class Loaded:
        signatures = ['(float64,)']
    with compiling_notice(Loaded(), quiet, after_s=0.0):
        time.sleep(0.05)
    assert quiet.getvalue() == ''


def test_the_trajectory_and_the_tick_functions_are_called_under_the_notice(monkeypatch):
    from kaplan_fcr_ros.sim import stepper
    from kaplan_fcr_ros.sim.runner import make_request, simulate
    wrapped = []
    real = stepper.compiling_notice

    def spy(dispatcher, *args, **kwargs):
        wrapped.append(dispatcher.__name__)
        return real(dispatcher, *args, **kwargs)
    monkeypatch.setattr(stepper, 'compiling_notice', spy)
    request = make_request('fcr-n-step', 0.6, 0.0133, stop_s=1)
    simulate([request], progress=False)
    both = stepper.Lockstep.from_requests([request])
    both.governor.warm()
    both.plant.warm()
    assert wrapped == ['run_lanes', 'governor_tick', 'plant_tick']


def test_the_notice_tells_a_compile_from_a_cache_load_by_numbas_index(tmp_path):
    # The first version timed the call: a cache load on a loaded machine (2.1 s) was
    # announced as a compile. Now numba's cache index says which it is.
    import io

    from kaplan_fcr_ros.sim import kernel
    from kaplan_fcr_ros.sim.notice import cached, compiling_notice
    assert cached(kernel.run_lanes) is True  # `make venv` compiled it (sim/warm.py)

    class Uncached:
        signatures = []

        class _cache:
            class _cache_file:
                @staticmethod
                def _load_index():
                    return {}  # numba's answer for a missing or stale index
    assert cached(Uncached()) is False
    stream = io.StringIO()
    with compiling_notice(Uncached(), stream):
        pass
    assert stream.getvalue().startswith('kaplan_fcr_ros: compiling the simulation core')
    assert 'compiled in' in stream.getvalue()

    class Unknown:
        signatures = []
    assert cached(Unknown()) is None
