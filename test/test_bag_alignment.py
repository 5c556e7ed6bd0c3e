"""
load_bag aligns a tick-stamped bag by stamp, never by index (the recorder brief).

Pure: the bags are written here from an in-process run (no ROS graph). The run is the
fcr-n-sine:10 study case, 20 000 ticks of 10 ms (t = 0 to 199.99 s); the expected counts and
times below follow from removing known ticks from it.
"""

import json

import numpy as np
import pytest

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.bag.writer import BagWriter
from kaplan_fcr_ros.cli import with_status
from kaplan_fcr_ros.evaluation.recordings import RECORDER_REPORT, load_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.runner import SIGNALS
from kaplan_fcr_ros.topics import BOOL, CLOCK_TOPIC, RUN_METADATA, RUN_STATUS, SIGNAL_TOPICS, \
    absolute, qos_profile

NS = 10_000_000  # one tick, ns


@pytest.fixture(scope='module')
def run():
    return simulate(make_request('fcr-n-sine:10', 0.75, 0.04), progress=False)[0]


def write_bag(path, run, keep=None, mode='stepped', stamps=None, report=None, status=None):
    """
    A bag of ``run`` as the recorder writes it: tick k stamped ``k * 10 ms`` (or ``stamps``
    for every topic); ``keep[signal]`` is the boolean mask of the ticks that topic holds.
    """
    n = len(run.t)
    keep = keep or {}
    stamps = np.arange(n, dtype=np.int64) * NS if stamps is None else stamps
    with BagWriter(path) as bag:
        name = absolute(RUN_METADATA.name)
        bag.add_topic(name, RUN_METADATA.msgtype, qos_profile(RUN_METADATA))
        bag.write(name, 0, cdr.encode_string(json.dumps(dict(run.metadata, mode=mode))))
        name = absolute(CLOCK_TOPIC.name)
        bag.add_topic(name, CLOCK_TOPIC.msgtype, qos_profile(CLOCK_TOPIC))
        for k, row in enumerate(cdr.clock_batch(np.arange(n, dtype=np.int64) * NS)):
            bag.write(name, int(stamps[k]), row.tobytes())
        for topic, signal in zip(SIGNAL_TOPICS, SIGNALS):
            name = absolute(topic.name)
            bag.add_topic(name, topic.msgtype, qos_profile(topic))
            values = run.signals[signal]
            batch = cdr.bool_batch(values) if topic.msgtype == BOOL else \
                cdr.float64_batch(values)
            mask = keep.get(signal, np.ones(n, dtype=bool))
            # as the recorder stamps it: by tick in stepped mode, by arrival in real time
            own = stamps[:mask.sum()] if mode == 'realtime' else stamps[mask]
            for stamp, row in zip(own, batch[mask]):
                bag.write(name, int(stamp), row.tobytes())
        if status is not None:  # the injector's run/status notices, in order
            name = absolute(RUN_STATUS.name)
            bag.add_topic(name, RUN_STATUS.msgtype, qos_profile(RUN_STATUS))
            for i, notice in enumerate(status):
                bag.write(name, int(stamps[min(i, n - 1)]), cdr.encode_string(json.dumps(notice)))
        if report is not None:
            bag.add_topic('/' + RECORDER_REPORT, 'std_msgs/msg/String',
                          qos_profile(RUN_METADATA))
            bag.write('/' + RECORDER_REPORT, int(stamps[-1]),
                      cdr.encode_string(json.dumps(report)))
    return path


def test_clean_bag_is_unchanged(run, tmp_path):
    """Control: a complete bag loads as the run, no note (so the tests below can fail)."""
    t, signals, _meta, notes = load_bag(write_bag(tmp_path / 'clean', run))
    assert notes == []
    assert len(t) == 20000
    np.testing.assert_allclose(t, run.t, atol=1e-12)
    np.testing.assert_array_equal(signals['power_mw'], run.signals['power_mw'])


def test_tick_missing_from_frequency_mid_run_is_not_evaluable(run, tmp_path):
    """
    Symptom: a sample lost in the middle used to shift every later frequency sample by one
    tick against the power (index pairing, "scoring the first 19 999"). Now tick 10 000
    (t = 100.00 s) is NaN in the frequency, the power stays on its own ticks, a note names
    topic, count and time, and the verdict is not evaluable, not a pass or fail on
    misaligned data.
    """
    keep = np.ones(20000, dtype=bool)
    keep[10000] = False
    t, signals, _meta, notes = load_bag(write_bag(tmp_path / 'gap', run, {'frequency': keep}))
    assert len(t) == 20000  # the common range is the whole run: nothing cut
    f, p = signals['frequency'], signals['power_mw']
    assert np.isnan(f[10000]) and np.count_nonzero(np.isnan(f)) == 1
    # tick k of the power is paired with tick k of the frequency on both sides of the gap
    np.testing.assert_array_equal(f[10001:], run.signals['frequency'][10001:])
    np.testing.assert_array_equal(p, run.signals['power_mw'])
    gap = [n for n in notes if n.startswith('fcr/frequency')]
    assert len(gap) == 1, notes
    assert '1 tick missing (t = 100.00-100.00 s)' in gap[0] and 'not evaluable' in gap[0]
    assert not any('scoring the first' in n for n in notes)
    result = with_status(score_run(t, signals, _meta).to_dict())
    assert result['status'] == 'not evaluable', result['status']


def test_several_gaps_in_power_are_named(run, tmp_path):
    """Two runs of lost power samples: 5 ticks at 50.00-50.04 s and 3 at 150.00-150.02 s."""
    keep = np.ones(20000, dtype=bool)
    keep[5000:5005] = False
    keep[15000:15003] = False
    t, signals, _meta, notes = load_bag(write_bag(tmp_path / 'gaps', run, {'power_mw': keep}))
    assert np.count_nonzero(np.isnan(signals['power_mw'])) == 8
    assert any(n.startswith('plant/power: 8 ticks missing (t = 50.00-50.04 s, '
                            '150.00-150.02 s)') for n in notes), notes


def test_topics_ending_at_different_ticks_score_the_common_part(run, tmp_path):
    """
    A crash: the power ends 300 ticks (3 s) before the frequency. The common 19 700 ticks
    (t = 0 to 196.99 s) are scored, aligned, with a note; no tick is reported missing.
    """
    keep = np.ones(20000, dtype=bool)
    keep[19700:] = False
    t, signals, _meta, notes = load_bag(write_bag(tmp_path / 'cut', run, {'power_mw': keep}))
    assert len(t) == 19700 and t[-1] == pytest.approx(196.99, abs=1e-9)
    np.testing.assert_array_equal(signals['frequency'], run.signals['frequency'][:19700])
    assert not np.isnan(signals['power_mw']).any()
    assert any(n.startswith('fcr/frequency: ends at t = 199.99 s, another scored topic at '
                            '196.99 s (300 samples after it); scoring the common 19700 ticks')
               for n in notes), notes
    assert not any('missing' in n for n in notes)


def test_misaligned_start_is_aligned_by_stamp(run, tmp_path):
    """
    The power's first 200 ticks are absent (a late subscription): index pairing would pair
    power of tick k + 200 with frequency of tick k. By stamp the common part starts at
    t = 2.00 s and tick k of each is paired.
    """
    keep = np.ones(20000, dtype=bool)
    keep[:200] = False
    t, signals, _meta, _notes = load_bag(write_bag(tmp_path / 'late', run, {'power_mw': keep}))
    assert t[0] == pytest.approx(2.0, abs=1e-9) and len(t) == 19800
    np.testing.assert_array_equal(signals['frequency'], run.signals['frequency'][200:])
    np.testing.assert_array_equal(signals['power_mw'], run.signals['power_mw'][200:])


def test_optional_topic_with_a_gap_is_left_out(run, tmp_path):
    """The guide-vane position lacks tick 7 000: not scored (noted), the rest is."""
    keep = np.ones(20000, dtype=bool)
    keep[7000] = False
    _t, signals, _meta, notes = load_bag(write_bag(tmp_path / 'gv', run, {'gv_position': keep}))
    assert 'gv_position' not in signals and 'frequency' in signals
    assert any(n.startswith('plant/gv_position: 19999 messages for 20000 frequency ticks')
               for n in notes), notes


def test_realtime_count_mismatch_is_noted(run, tmp_path):
    """
    Real time pairs by index (stamps are arrival times): a power topic 10 samples short is
    not misaligned silently: the note says how many and that pairing is by index.
    """
    keep = np.ones(20000, dtype=bool)
    keep[9000:9010] = False
    arrival = np.arange(20000, dtype=np.int64) * NS + 3_000_000
    _t, _signals, _meta, notes = load_bag(write_bag(tmp_path / 'rt', run, {'power_mw': keep},
                                                    mode='realtime', stamps=arrival))
    assert any(n.startswith('plant/power: 19990 samples, frequency has 20000; scoring the '
                            'first 19990 (real time: paired by index') for n in notes), notes


def test_realtime_pairing_is_the_live_evaluators(run, tmp_path):
    """
    Real time, as the bench records it: the plant keeps ticking after the injector's last
    tick, so its topics are longer than the frequency (here by 30 samples): cut to the
    frequency's 19 970 ticks without a note. A guide-vane topic 5 samples short of them is
    left out with a note, not scored with every other signal cut to its length. The live
    evaluator pairs its received samples by the same rule (pair_by_count): what it scored
    is what ``score`` of the bag scores (the CI run of 2026-12-20 found the two 0.08 %
    apart on power_std_mw when the evaluator scored before the plant's last samples came).
    """
    from types import SimpleNamespace
    from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode
    freq = np.ones(20000, dtype=bool)
    freq[19970:] = False
    gv = np.ones(20000, dtype=bool)
    gv[19965:] = False
    arrival = np.arange(20000, dtype=np.int64) * NS + 3_000_000
    t, signals, _meta, notes = load_bag(write_bag(
        tmp_path / 'rt', run, {'frequency': freq, 'gv_position': gv}, mode='realtime',
        stamps=arrival))
    assert len(t) == 19970 and t[-1] == pytest.approx(199.69, abs=1e-9)
    np.testing.assert_array_equal(signals['power_mw'], run.signals['power_mw'][:19970])
    assert 'gv_position' not in signals and 'flow' in signals
    assert notes == ['plant/gv_position: 19965 messages for 19970 scored ticks (expected one '
                     'per tick): not scored'], notes
    received = {'frequency': list(run.signals['frequency'][:19970]),
                'gv_position': list(run.signals['gv_position'][:19965])}
    for key in ('power_mw', 'flow', 'performance_up', 'performance_down'):
        received[key] = list(run.signals[key])
    live_t, live = FcrEvaluatorNode._arrays(SimpleNamespace(data=received, mode_realtime=True,
                                                            records={}))
    assert sorted(live) == sorted(signals)
    np.testing.assert_allclose(live_t, t, rtol=0, atol=1e-9)
    for key in live:
        np.testing.assert_array_equal(live[key], signals[key])


def test_realtime_scores_the_ticks_the_plant_had_run_at_the_end():
    """With the plant's timing record (it had run 19 950 ticks at "done"), the plant's later
    samples are not scored, live or offline: n = min(frequency, power, 19 950), no note; a
    power topic short of those ticks is noted."""
    from kaplan_fcr_ros.evaluation.recordings import pair_by_count
    from kaplan_fcr_ros.topics import plant_ticks
    series = {'frequency': np.zeros(20000), 'power_mw': np.ones(20030)}
    ran = plant_ticks({'tick_us': list(range(19950))})
    assert ran == 19950 and plant_ticks({}) is None and plant_ticks(None) is None
    n, signals, notes = pair_by_count(series, ran)
    assert n == 19950 and len(signals['power_mw']) == 19950 and notes == []
    n, _signals, notes = pair_by_count(dict(series, power_mw=np.ones(19940)), ran)
    assert n == 19940 and notes[0].startswith('plant/power: 19940 samples, frequency has '
                                              '20000; scoring the first 19940'), notes
    assert pair_by_count(series)[0] == 20000  # no record: the frequency's count


def test_recorder_report_reaches_the_notes(run, tmp_path):
    """The recorder's end-of-run report (lost samples) is carried into the notes."""
    report = {'complete': False, 'error': '/fcr/frequency: 19991 of 20000 ticks recorded'}
    _t, _s, _m, notes = load_bag(write_bag(tmp_path / 'rep', run, report=report))
    assert 'recorder: /fcr/frequency: 19991 of 20000 ticks recorded' in notes
