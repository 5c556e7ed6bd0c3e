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
        publish=lambda partial: published.append(partial))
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
