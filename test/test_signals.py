"""Test sequences of docs/requirements.md, both editions, and the replay source."""

import numpy as np
import pytest

from kaplan_fcr_ros.signals import parse_test
from kaplan_fcr_ros.signals.replay import resample
from kaplan_fcr_ros.signals.sequences import fcr_d_ramp, fcr_n_step, sine

DT = 0.01


def at(signal, t):
    return signal.f[int(round(t / DT))]


@pytest.mark.parametrize('edition', ['2023', '2025'])
def test_fcr_n_step_sequence_levels_and_length(edition):
    s = fcr_n_step(edition)
    # requirements.md: 0 50.0, 0.5 min 49.95, 1 min 50.0, 6 min 49.9, 11 min 50.1, 16 min 50.0,
    # end 21 min.
    assert len(s.t) == 21 * 60 * 100
    for t, f in [(10, 50.0), (45, 49.95), (100, 50.0), (400, 49.9), (700, 50.1), (1000, 50.0)]:
        assert at(s, t) == f
    assert at(s, 360.0) == 49.9 and at(s, 359.99) == 50.0  # the step is at exactly 6 min


def test_fcr_n_endurance_holds_are_15_minutes():
    s = fcr_n_step(endurance=True)
    assert len(s.t) == 41 * 60 * 100  # requirements.md endurance column: end at 41 min
    assert s.events['windows']['P_ss2'][:2] == (1260.0, 2160.0)


def test_fcr_d_up_ramps_follow_rates_and_targets():
    s = fcr_d_ramp('up', combination=True)
    ramps = {r['ramp']: r for r in s.events['ramps']}
    assert at(s, 10.0) == pytest.approx(49.9)
    assert at(s, 34.0) == pytest.approx(49.45)
    assert at(s, 300.0) == pytest.approx(49.5)
    assert at(s, 720.0) == pytest.approx(49.0)
    assert at(s, 1200.0) == pytest.approx(49.7)
    assert at(s, 1600.0) == pytest.approx(49.89)
    # Ramp 5 runs at 0.24 Hz/s from 690 s: 49.9 - 0.24 * 2 s at 692 s.
    assert at(s, 692.0) == pytest.approx(49.9 - 0.48, abs=1e-9)
    # Ramps 7 and 8 by the rate, not the published end times.
    assert ramps[7]['end_s'] - ramps[7]['start_s'] == pytest.approx(0.3 / 0.24)
    assert ramps[8]['end_s'] - ramps[8]['start_s'] == pytest.approx(0.19 / 0.24)
    assert len(s.t) == 1650 * 100


def test_fcr_d_down_mirrors_up_about_50_hz():
    up, down = fcr_d_ramp('up'), fcr_d_ramp('down')
    np.testing.assert_allclose(down.f - 50.0, 50.0 - up.f, atol=1e-12)
    assert len(up.t) == 1050 * 100  # without the combination ramps


def test_fcr_d_endurance_stretches_ramp_3_hold_to_900_s():
    s = fcr_d_ramp('up', endurance=True)
    ramps = {r['ramp']: r for r in s.events['ramps']}
    assert ramps[4]['start_s'] - ramps[3]['start_s'] == 900.0
    assert len(s.t) == (1050 + 600) * 100


@pytest.mark.parametrize('product,centre', [('fcr-n', 50.0), ('fcr-d-up', 49.7),
                                            ('fcr-d-down', 50.3)])
def test_sine_centre_amplitude_and_periods(product, centre):
    s = sine(product, 40.0)
    assert s.events['periods'] == 7 and s.events['stationary_periods'] == 5
    assert len(s.t) == 7 * 40 * 100
    assert s.f.max() == pytest.approx(centre + 0.1, abs=1e-9)
    assert s.f.min() == pytest.approx(centre - 0.1, abs=1e-9)


def test_test_names_parse_and_bad_names_say_what_is_expected():
    assert parse_test('fcr-d-down-sine:25').period_s == 25.0
    assert parse_test('fcr-d-up-ramp').direction == 'up'
    with pytest.raises(ValueError, match='expected one of fcr-n-step'):
        parse_test('fcr-n-ramp')
    with pytest.raises(ValueError, match='expected fcr-n-sine:PERIOD'):
        parse_test('fcr-n-sine:abc')


def test_resample_to_100_hz_is_linear_interpolation():
    t = np.arange(0, 10, 0.1)  # 10 Hz
    f = 50 + 0.01 * t
    grid, values = resample(t, f)
    assert grid[1] - grid[0] == pytest.approx(DT)
    np.testing.assert_allclose(values, 50 + 0.01 * grid, atol=1e-12)


def test_resample_rejects_gaps_nan_and_non_hz():
    t = np.array([0.0, 0.1, 5.0])
    with pytest.raises(ValueError, match='gap of 4.900 s'):
        resample(t, np.full(3, 50.0))
    with pytest.raises(ValueError, match='NaN'):
        resample(np.array([0.0, 0.1]), np.array([50.0, np.nan]))
    with pytest.raises(ValueError, match='outside 45-55 Hz'):
        resample(np.array([0.0, 0.1]), np.array([0.0, 0.1]))


# --- one record per test kind (kaplan_fcr_ros/kinds.py) and the signals import graph ---------

def test_every_kind_has_one_record_and_unknown_kinds_are_named():
    from kaplan_fcr_ros.kinds import KIND_RECORDS, kind_of
    from kaplan_fcr_ros.signals.catalog import KINDS
    assert tuple(KIND_RECORDS) == KINDS == ('step', 'ramp', 'sine', 'replay')
    assert kind_of(parse_test('fcr-n-sine:40')) is KIND_RECORDS['sine']
    assert kind_of('ramp').combination and not kind_of('step').combination
    assert [k for k, r in KIND_RECORDS.items() if r.grouped] == ['sine']
    assert [k for k, r in KIND_RECORDS.items() if not r.prequalification] == ['replay']
    # What a layer above needs per kind, looked up there by the kind's name (issue 23).
    from kaplan_fcr_ros.evaluation.by_kind import EVENT_DETECTORS, SCORERS, scorer
    from kaplan_fcr_ros.evaluation.series import NotEvaluable
    from kaplan_fcr_ros.prequal.report import FIGURES
    assert tuple(SCORERS) == tuple(EVENT_DETECTORS) == KINDS
    assert list(FIGURES) == ['step', 'ramp']
    with pytest.raises(ValueError, match="test kind 'pulse': expected step, ramp, sine or "
                                         "replay"):
        kind_of('pulse')
    with pytest.raises(NotEvaluable, match="test kind 'pulse': expected step, ramp, sine or "
                                           "replay"):
        scorer('pulse')


@pytest.mark.parametrize('name', ['fcr-n-step', 'fcr-d-up-ramp', 'fcr-d-down-ramp',
                                  'fcr-n-sine:40', 'fcr-d-up-sine:25'])
def test_kind_signal_builders_are_the_sequence_generators(name):
    from kaplan_fcr_ros.kinds import build_signal
    spec = parse_test(name)
    expected = {'step': lambda: fcr_n_step('2023', True),
                'ramp': lambda: fcr_d_ramp(spec.direction, '2023', True, True),
                'sine': lambda: sine(spec.product, spec.period_s, '2023')}[spec.kind]()
    got = build_signal(spec, '2023', endurance=True, combination=True)
    assert np.array_equal(got.t, expected.t) and np.array_equal(got.f, expected.f)
    assert got.events == expected.events


@pytest.mark.parametrize('name,fcr_n,fcr_d,lfsm,mode_shift', [
    # docs/requirements.md test rules: FCR-N step and sine run FCR-N alone; FCR-D sines FCR-D
    # alone with mode shifting blocked; FCR-D ramps LFSM on, the unit's mode shifting (the
    # study unit has it enabled) and FCR-N beside them when its droop is given; replay FCR-N.
    ('fcr-n-step', 0.04, 0.0, False, False),
    ('fcr-n-sine:40', 0.04, 0.0, False, False),
    ('fcr-d-up-sine:40', 0.0, 0.04, False, False),
    ('fcr-d-down-ramp', 0.02, 0.04, True, True),
    ('replay:x.csv', 0.04, 0.0, False, False),
])
def test_operating_point_rules_per_kind(name, fcr_n, fcr_d, lfsm, mode_shift):
    from kaplan_fcr_ros.kinds import operating_point_for
    from kaplan_fcr_ros.sim.runner import operating_point_for as from_runner
    from kaplan_fcr_ros.unit_config import UnitConfig
    unit = UnitConfig.load()
    assert unit.get('governor.mode_shift.enabled') is True
    op = operating_point_for(parse_test(name), 0.6, 0.04, 0.02, unit)
    assert (op.load_gv, op.fcr_n_droop, op.fcr_d_droop, op.lfsm, op.mode_shift) == \
        (0.6, fcr_n, fcr_d, lfsm, mode_shift)
    assert from_runner is operating_point_for  # the old import path still works


def test_signal_moved_but_old_imports_work():
    # (build_signal's old paths in signals/ went with issue 23: they made signals/ import
    # kinds, a layer above it; it is kaplan_fcr_ros.kinds.build_signal.)
    from kaplan_fcr_ros.signals import Signal as from_package
    from kaplan_fcr_ros.signals.replay import Signal as from_replay
    from kaplan_fcr_ros.signals.sequences import Signal as from_sequences
    from kaplan_fcr_ros.signals.signal import Signal
    assert from_package is from_sequences is from_replay is Signal
    t, f = Signal(np.arange(3) * DT, np.full(3, 50.0))
    assert len(t) == len(f) == 3


@pytest.mark.parametrize('name,kind,a_set,single', [
    ('fcr-n-sine', 'sine', True, False),       # a programme's sine entry: its periods listed
    ('fcr-d-up-sine', 'sine', True, False),
    ('fcr-d-down-sine', 'sine', True, False),
    ('fcr-n-sine:10', 'sine', False, False),   # one period, named whole
    ('fcr-n-step', 'step', False, True),
    ('fcr-d-down-ramp', 'ramp', False, True),
    ('replay:log.csv', 'replay', False, False),  # not a prequalification test
    ('foo-sine', None, False, False),          # no test: the entry checks say what is wrong
    ('fcr-x-step', None, False, False),
])
def test_programme_and_results_test_names_are_read_by_the_kind_records(name, kind, a_set,
                                                                      single):
    # One rule for the names of programme entries and results documents (was
    # `name.endswith('-sine')` and `endswith(('step', 'ramp'))` in eight modules).
    from kaplan_fcr_ros.kinds import entry_kind, names_a_set, names_a_single_test
    record = entry_kind(name)
    assert (record.name if record else None) == kind
    assert names_a_set(name) is a_set and names_a_single_test(name) is single


def test_the_kind_flags_that_replaced_string_dispatch():
    from kaplan_fcr_ros.kinds import KIND_RECORDS
    assert [k for k, r in KIND_RECORDS.items() if r.from_file] == ['replay']
    assert [k for k, r in KIND_RECORDS.items() if r.mode_signals] == ['ramp']
    assert [k for k, r in KIND_RECORDS.items() if r.periodic] == ['sine']
