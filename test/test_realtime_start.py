"""
The start of a real-time run, on timing records made by hand (no graph): the plant ticks from
the governor's first setpoint and tick i is paired with frequency tick i (docs/governor.md,
"Real time"), so a plant that starts late is gated and the ticks a plant ran before the first
frequency are not scored.

Expected values follow from the records' construction: frequency ticks leave every 10 ms from
t = 100 s; the plant ticks 7 ms after each of them (a normal start), from t = 101.1 s (its
first setpoint 1.1 s late, as a governor whose frequency reader matched late beside another
graph) or from t = 99.5 s (an own-clock governor publishing 0.5 s before the run: 50 plant
ticks before it).
"""

import copy

import numpy as np
import pytest

from kaplan_fcr_ros.evaluation.recordings import pair_by_count, real_time_ticks
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.evaluation.timing import loop_timing, with_loop_timing
from kaplan_fcr_ros.topics import plant_ticks_before_run


def records(n, first_plant_tick_s):
    """Frequency ticks 0..n-1 at 100 s + 10 ms k; plant ticks every 10 ms from
    ``first_plant_tick_s`` until the run's last tick, each using a setpoint that arrived
    3 ms before it."""
    sent = 100.0 + 0.01 * np.arange(n)
    ran = np.arange(first_plant_tick_s, sent[-1] + 0.0095, 0.01)
    us = lambda x: [int(round((v - 100.0) * 1e6)) for v in x]  # noqa: E731
    ticks = {'schema': 1, 'epoch_s': 100.0, 'dt_s': 0.01, 'sent_us': us(sent)}
    plant = {'schema': 1, 'epoch_s': 100.0, 'setpoint_us': us(ran - 0.003),
             'echo': [-1] * len(ran), 'echoes': 0, 'tick_due_us': us(ran), 'tick_us': us(ran),
             'used': list(range(len(ran)))}
    return ticks, plant


def test_a_normal_start_has_the_plant_one_tick_behind_at_most():
    ticks, plant = records(500, 100.007)
    part = loop_timing(ticks, plant)['plant']
    assert part['start_delay_s'] == pytest.approx(0.007, abs=1e-6)
    assert part['ticks_before_run'] == 0 and part['ticks'] == 500
    assert real_time_ticks(ticks, plant) == (500, 0)


def test_a_late_first_setpoint_is_measured():
    ticks, plant = records(500, 101.107)
    part = loop_timing(ticks, plant)['plant']
    assert part['start_delay_s'] == pytest.approx(1.107, abs=1e-6)
    assert part['ticks'] == 390  # 110 ticks without the plant (499 - 110 + 1)


def test_plant_ticks_before_the_first_frequency_are_counted_and_left_out():
    ticks, plant = records(500, 99.507)
    assert plant_ticks_before_run(ticks, plant) == 50  # 99.507 .. 99.997 s
    part = loop_timing(ticks, plant)['plant']
    assert part['ticks_before_run'] == 50 and part['ticks'] == 500
    assert part['start_delay_s'] == pytest.approx(0.007, abs=1e-6)
    assert real_time_ticks(ticks, plant) == (550, 50)
    # Power samples: 50 before the run (-1), then tick i's sample is i.
    series = {'frequency': list(50.0 + np.arange(500)),
              'power_mw': [-1.0] * 50 + list(map(float, range(500))),
              'gv_position': [-1.0] * 50 + [0.5] * 500}
    n, signals, notes = pair_by_count(series, *real_time_ticks(ticks, plant))
    assert n == 500
    assert signals['power_mw'][0] == 0.0 and signals['power_mw'][-1] == 499.0
    assert np.all(signals['gv_position'] == 0.5)
    assert signals['frequency'][0] == 50.0  # the injector's topic is not shifted
    assert any('50 tick(s) before the first frequency' in n for n in notes)


def test_the_end_of_a_run_waits_for_the_plant_samples_before_it_too():
    from kaplan_fcr_ros.topics import real_time_awaited
    assert real_time_awaited(500, *records(500, 100.007)) == (500, 500)
    assert real_time_awaited(500, *records(500, 99.507)) == (500, 550)
    # a starved plant: 480 ticks of the run at "done" (after 50 before it)
    ticks, plant = records(500, 99.507)
    plant['tick_us'] = plant['tick_us'][:530]
    assert real_time_awaited(500, ticks, plant) == (480, 530)
    assert real_time_awaited(500, None, None) == (500, 500)


def test_records_missing_or_malformed_count_no_early_ticks():
    for ticks, plant in (({}, {}), (None, None), ({'epoch_s': 1.0, 'sent_us': []},
                                                  {'epoch_s': 1.0, 'tick_us': [0]}),
                         ({'epoch_s': 'x', 'sent_us': [0]}, {'epoch_s': 1.0, 'tick_us': [0]})):
        assert plant_ticks_before_run(ticks, plant) == 0


def _realtime(run, first_plant_tick_s):
    meta = copy.deepcopy(run.metadata)
    n = len(run.t)
    meta.update(mode='realtime', timing={
        'ticks': n, 'late_threshold_s': 0.005, 'loop_records': True, 'late_ticks': 0,
        'late_share': 0.0, 'lateness_max_s': 0.001})
    ticks, plant = records(n, first_plant_tick_s)
    return with_loop_timing(meta, ticks, plant)


def test_the_gate_refuses_a_plant_that_started_late(sine10_run):
    t, signals = sine10_run.t, sine10_run.signals
    normal = score_run(t, signals, _realtime(sine10_run, 100.007))
    assert normal.evaluable, normal.notes
    assert normal.to_dict()['timing']['plant']['within_limits'] is True
    late = score_run(t, signals, _realtime(sine10_run, 101.107))
    assert not late.evaluable
    assert late.to_dict()['timing']['plant']['within_limits'] is False
    note = next(n for n in late.notes if 'kaplan_plant started' in n)
    assert 'started 1107.0 ms after the first frequency tick (at most 110 ms allowed)' in note
    assert 'the first 111 ticks have no plant response' in note
    # The limit: the setpoint-latency limit plus one plant tick; settable with it.
    loose = EvaluationSettings(realtime_max_setpoint_latency_s=1.2)
    assert not any('kaplan_plant started' in n for n in
                   score_run(t, signals, _realtime(sine10_run, 101.107), loose).notes)
    just = score_run(t, signals, _realtime(sine10_run, 100.105))
    assert just.evaluable, just.notes  # 105 ms: within 110 ms


# -- the injector's start condition (ros/injector.StartGate), driven by hand -----------------

class _Endpoint:
    def __init__(self, matched=1, acked=True):
        self.matched, self.acked = matched, acked
        self.topic_name = '/g1/run/operating_point'

    def get_subscription_count(self):
        return self.matched

    def get_publisher_count(self):
        return self.matched

    def wait_for_all_acked(self, _timeout):
        return self.acked


def _injector(freq_matched=3, op_matched=2, op_acked=True, clock_matched=1,
              op_readers=('simple_governor', 'kaplan_plant'), governor='external', nodes=()):
    from types import SimpleNamespace
    from kaplan_fcr_ros.ros.injector import StartGate
    counts = {'fcr/frequency': 3, 'governor/gv_setpoint': 2, 'plant/power': 1,
              'run/operating_point': len(op_readers)}
    fake = SimpleNamespace(
        expected=3, get_namespace=lambda: '/g1',
        count_subscribers=lambda name: counts[name],
        count_publishers=lambda name: 1,
        get_subscriptions_info_by_topic=lambda _t: [SimpleNamespace(node_name=n)
                                                    for n in op_readers],
        get_node_names_and_namespaces=lambda: [(n, '/g1') for n in nodes],
        freq_pub=_Endpoint(freq_matched), setpoint_sub=_Endpoint(), power_sub=_Endpoint(),
        clock_pub=_Endpoint(clock_matched), op_pub=_Endpoint(op_matched, op_acked))
    return StartGate(fake, 3, settle_s=0.0, start_timeout_s=30.0, governor_kind=governor,
                     created=0.0)


def test_the_run_starts_only_when_the_peers_have_matched_from_their_side_too():
    # Before: the graph's endpoint counts alone started the run, and a governor whose
    # frequency reader had not matched from its side lost the first ticks (CI beside another
    # graph: "published nothing ... for 1.1 s ... no setpoint since the first tick").
    assert _injector(freq_matched=0, op_acked=False).missing() == []  # the graph has all
    assert _injector().unmatched() == []
    (missing,) = _injector(freq_matched=2).unmatched()
    assert missing == ('1 more matched reader(s) of /g1/fcr/frequency (on the graph, not '
                       'matched yet)')
    (missing,) = _injector(op_acked=False).unmatched()
    assert missing == ('the readers of /g1/run/operating_point (kaplan_plant, '
                       'simple_governor) to acknowledge it')
    (missing,) = _injector(op_matched=1).unmatched()
    assert 'to acknowledge it' in missing
    (missing,) = _injector(clock_matched=0).unmatched()
    assert missing == '1 matched reader(s) of /g1/clock (the recorder)'


def test_the_graph_starts_when_the_plant_and_governor_have_matched_their_writers():
    # kaplan_plant, and fcr_governor when it is the built-in one, read the operating point
    # only once their per-tick writers are matched (ros/common.MatchedGate); until they have
    # acknowledged it the run waits, naming them.
    ours = ('fcr_governor', 'kaplan_plant')
    assert _injector(op_readers=ours, governor='builtin').unmatched() == []
    (missing,) = _injector(
        op_readers=('fcr_governor',), op_matched=1, governor='builtin').unmatched()
    assert missing == ('kaplan_plant to match every reader of its per-tick topics (it then '
                       'reads /g1/run/operating_point)')
    (missing,) = _injector(op_readers=(), op_matched=0,
                                                        governor='builtin').unmatched()
    assert missing.startswith('kaplan_plant, fcr_governor to match')
    # An external governor is not ours to wait for (the settle covers it); the plant is.
    (missing,) = _injector(op_readers=('simple_governor',),
                                                        op_matched=1).unmatched()
    assert missing.startswith('kaplan_plant to match')
    # A graph of unknown kind (launch/kaplan_fcr.launch.py): the built-in governor is waited
    # for when it is on the graph, not otherwise.
    (missing,) = _injector(
        op_readers=('kaplan_plant',), op_matched=1, governor='',
        nodes=('fcr_governor', 'kaplan_plant', 'fcr_injector')).unmatched()
    assert missing.startswith('fcr_governor to match')
    assert _injector(
        op_readers=('kaplan_plant', 'my_governor'), governor='',
        nodes=('my_governor', 'kaplan_plant', 'fcr_injector')).unmatched() == []


@pytest.mark.parametrize('field,value,named', [
    ('tick_us', ['x'], 'plant/timing "tick_us": expected a list of integers'),
    ('tick_us', 'reversed', 'plant/timing "tick_us": expected rising values'),
    ('epoch_s', 'abc', "plant/timing \"epoch_s\": 'abc', expected a number"),
    ('used', [0], 'plant/timing "used": 1 entries for 20000 plant ticks (expected one per '
                  'tick)'),
])
def test_a_doctored_timing_record_is_not_evaluable_naming_the_field(sine10_run, field, value,
                                                                     named):
    # Before: numpy raised inside loop_timing (an internal error of `score` on such a bag).
    meta = copy.deepcopy(sine10_run.metadata)
    n = len(sine10_run.t)
    meta.update(mode='realtime', timing={
        'ticks': n, 'late_threshold_s': 0.005, 'loop_records': True, 'late_ticks': 0,
        'late_share': 0.0, 'lateness_max_s': 0.001})
    ticks, plant = records(n, 100.007)
    plant[field] = plant[field][::-1] if value == 'reversed' else value
    result = score_run(sine10_run.t, sine10_run.signals, with_loop_timing(meta, ticks, plant))
    assert not result.evaluable
    assert f'real-time timing records unusable: {named}' in result.notes
