"""
When the live evaluator gives its final result in real time (ros/evaluator._try_final),
driven by hand without a graph.

The CI run of 2026-12-20 found a real-time run's live result 0.08 % off ``score`` of its own
bag (power_std_mw 0.292036 live, 0.292266 offline): "done" and the timing records had come,
the plant's last power samples were still in flight, and the evaluator scored without them.
"""

from types import SimpleNamespace

from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode
from kaplan_fcr_ros.topics import PLANT_TIMING, TICK_TIMES


def evaluator(power_samples, ticks=500):
    published = []
    node = SimpleNamespace(
        final=None, metadata={'mode': 'realtime'}, latency_topics=[], latency={},
        mode_realtime=True, timing={'loop_records': True, 'done': True},
        records={TICK_TIMES.name: {}, PLANT_TIMING.name: {}}, expected_ticks=ticks,
        data={'frequency': [50.0] * ticks, 'power_mw': [1.0] * power_samples,
              'gv_position': [0.5] * power_samples, 'flow': [], 'performance_up': [],
              'performance_down': []},
        setpoints=[], publish=lambda partial: published.append(partial))
    node._plant_record = lambda: FcrEvaluatorNode._plant_record(node)
    return node, published


def test_the_final_result_waits_for_the_plants_last_samples():
    node, published = evaluator(power_samples=497)
    FcrEvaluatorNode._try_final(node)
    assert published == []  # 3 power samples still to come: no final result yet
    node.data['power_mw'] += [1.0] * 3
    FcrEvaluatorNode._try_final(node)
    assert published == []  # the guide-vane position, heard from, is 3 short too
    node.data['gv_position'] += [0.5] * 5  # the plant ticked on past the injector's end
    FcrEvaluatorNode._try_final(node)
    assert published == [False]  # the final result (partial=False), once


def test_the_final_result_waits_for_the_timing_records():
    node, published = evaluator(power_samples=520)
    node.records = {TICK_TIMES.name: {}}
    FcrEvaluatorNode._try_final(node)
    assert published == []
    node.records[PLANT_TIMING.name] = {}
    FcrEvaluatorNode._try_final(node)
    assert published == [False]


def test_it_waits_only_for_the_ticks_the_plant_had_run():
    # A starved plant had run 480 of 500 ticks when the injector said "done" (its timing
    # record). Those 480 samples are published; what the plant ticks after the end is not
    # waited for (under a CPU hog that took longer than the recorder's 10 s results wait, and
    # the run ended without a final result: CI check of this stop). Scored: 480 ticks.
    node, published = evaluator(power_samples=479)
    node.records[PLANT_TIMING.name] = {'tick_us': list(range(480))}
    FcrEvaluatorNode._try_final(node)
    assert published == []  # one of the plant's 480 still in flight
    node.data['power_mw'].append(1.0)
    node.data['gv_position'].append(0.5)
    FcrEvaluatorNode._try_final(node)
    assert published == [False]
    t, signals = FcrEvaluatorNode._arrays(node)
    assert len(t) == 480 and len(signals['frequency']) == len(signals['power_mw']) == 480


def test_it_waits_for_the_plant_samples_before_the_run_too():
    # An own-clock governor published before the run: the plant ran 50 ticks before the first
    # frequency (timing records: the injector's first tick at 100 s, the plant's ticks every
    # 10 ms from 99.5 s), then 500 with it. Scored: 500 ticks, so 550 plant samples are waited
    # for (before: 500, and the live result scored 50 fewer ticks than the bag).
    node, published = evaluator(power_samples=549)
    node.records = {TICK_TIMES.name: {'epoch_s': 100.0, 'sent_us': [k * 10_000
                                                                    for k in range(500)]},
                    PLANT_TIMING.name: {'epoch_s': 99.5,
                                        'tick_us': [k * 10_000 + 7_000 for k in range(550)]}}
    FcrEvaluatorNode._try_final(node)
    assert published == []
    node.data['power_mw'].append(1.0)
    node.data['gv_position'].append(0.5)
    FcrEvaluatorNode._try_final(node)
    assert published == [False]
    t, signals = FcrEvaluatorNode._arrays(node)
    assert len(t) == 500 and len(signals['power_mw']) == 500


def test_it_waits_for_the_setpoints_the_plant_ran_with():
    # The governor's setpoints are judged (evaluation/setpoints.py) on those the plant had
    # received by its last tick (plant/timing "used"): the final result waits for them, and
    # not for what the governor publishes after the run's end.
    node, published = evaluator(power_samples=505)
    node.records[PLANT_TIMING.name] = {'used': [-1] + list(range(499))}  # 499 setpoints used
    node.setpoints = [0.5] * 498
    FcrEvaluatorNode._try_final(node)
    assert published == []  # the 499th still in flight
    node.setpoints.append(0.5)
    FcrEvaluatorNode._try_final(node)
    assert published == [False]
    assert len(FcrEvaluatorNode._run_setpoints(node)) == 499
    node.setpoints += [0.7] * 50  # published after the end: not the run's
    assert len(FcrEvaluatorNode._run_setpoints(node)) == 499
