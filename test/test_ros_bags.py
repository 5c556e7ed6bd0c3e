"""
Bags after crashes and the real-time quality gate, on the real node graph (issue 7).

Domain ids: this file's block is offsets 40-49 of test_ros_graph's scheme; namespaces b_*.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.bag.writer import write_run
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.evaluation.recordings import load_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.sim import make_request

sys.path.insert(0, str(Path(__file__).resolve().parent))
# _no_leftover_processes (autouse) kills what a test put in _STARTED, as in test_ros_graph.
from test_ros_graph import _STARTED, _no_leftover_processes, domain, env_for  # noqa: E402,F401
# conftest: a short claim wait (own domains) and the bag counting helpers.
from conftest import claim_env, claim_wait, message_counts, metadata_counts  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: The issue's case: under CPU load, 1 603 of 20 000 ticks more than 5 ms late, worst 1.3 s.
LATE = {'ticks': 20000, 'late_threshold_s': 0.005, 'start_delay_s': 0.01, 'late_ticks': 1603,
        'late_share': 1603 / 20000, 'lateness_max_s': 1.3, 'lateness_p99_s': 0.4,
        'jitter_std_s': 0.05}
# Measured on a loaded 2-core machine, single layout: 3.2 % of the ticks late, worst 17 ms.
ON_TIME = dict(LATE, late_ticks=640, late_share=640 / 20000, lateness_max_s=0.017,
               lateness_p99_s=0.008)


@pytest.fixture
def sine_run(sine10_run):
    """simulate(make_request('fcr-n-sine:10', 0.75, 0.04)): once per session (conftest.py)."""
    return sine10_run


# -- the real-time gate: the live evaluator and `score` ------------------------------------
def _evaluate_live(run, meta, done_status, offset):
    """Feed the fcr_evaluator node a run's messages (as its subscriptions would) and return
    what it publishes on evaluator/results."""
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import Bool, Float64, String

    from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(offset))
    try:
        node = FcrEvaluatorNode(context, namespace='b_eval', parameter_overrides=[
            Parameter('mode', value='realtime'), Parameter('partial_every_s', value=50.0)])
        published = []
        node.results_pub.publish = lambda msg: published.append(json.loads(msg.data))
        node._on_metadata(String(data=json.dumps(meta)))
        feeds = [(node._appender(key), Bool if key.startswith('performance') else Float64,
                  run[key]) for key in node.data]
        for k in range(len(run.t)):
            for append, kind, values in feeds:
                append(kind(data=bool(values[k]) if kind is Bool else float(values[k])))
        node._on_status(String(data=json.dumps(done_status)))
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return published


@pytest.mark.parametrize('timing,evaluable', [(LATE, False), (ON_TIME, True)])
def test_live_and_offline_scoring_of_a_realtime_run_agree_and_gate_on_its_timing(
        tmp_path, sine_run, timing, evaluable, capsys):
    # Issue 7 "Why": 1 603 of 20 000 ticks more than 5 ms late (worst 1.3 s) and the
    # evaluator said pass. The timing reaches the evaluator with the injector's "done" (the
    # metadata it scores was published at the start, without it).
    meta = dict(sine_run.metadata, mode='realtime')
    published = _evaluate_live(sine_run, meta, {'state': 'done', 'ticks': 20000,
                                                'timing': timing}, 40)
    partials, final = published[:-1], published[-1]
    assert final['partial'] is False
    assert len(partials) >= 3 and all(p['partial'] is True and p['passed'] is None
                                      for p in partials)  # never a verdict for the run
    expected_gate = {'ticks': 20000, 'late_ticks': timing['late_ticks'],
                     'late_share': round(timing['late_share'], 6),
                     'lateness_max_s': timing['lateness_max_s'], 'max_late_share': 0.05,
                     'max_lateness_s': 0.1, 'late_threshold_s': 0.005,
                     'within_limits': evaluable}
    assert final['timing'] == expected_gate
    assert final['evaluable'] is evaluable
    if not evaluable:
        assert final['passed'] is False and final['results'] == []
        assert final['notes'][0] == (
            'real time not kept: 1603 of 20000 ticks more than 5 ms late (8.02%; at most 5.00% '
            'allowed), the worst 1300.0 ms late (at most 100 ms allowed)')
    else:
        # Within the limits the real-time run scores as the in-process run (linearity pass).
        assert final['passed'] is True
        in_process = score_run(sine_run.t, sine_run.signals, sine_run.metadata).to_dict()
        assert final['results'] == in_process['results']
    # The bag of that run (its metadata republished with the timing, as the injector does at
    # the end) scored offline says the same.
    sine_run.metadata, original = dict(meta, timing=timing), sine_run.metadata
    try:
        bag = write_run(tmp_path / 'rt', sine_run, results=final)
    finally:
        sine_run.metadata = original
    out = tmp_path / 'score.json'
    main(['score', str(bag), '--json', str(out)])
    (offline,) = json.loads(out.read_text())
    for key in ('evaluable', 'passed', 'notes', 'results', 'timing'):
        assert offline[key] == final[key], key


def test_a_realtime_bag_without_timing_is_judged_by_its_stamps(tmp_path, sine_run):
    # A real-time run cut short has no timing record: the arrival stamps tell the lateness.
    # Here the ticker stalls 50 ms every half second: the tick due then and the four after it
    # arrive together at the end of the stall (50, 40, 30, 20, 10 ms late), 10 % of ticks.
    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.bag.writer import BagWriter
    due = np.arange(3000, dtype=np.int64) * 10_000_000 + 2_000_000_000
    stamps = due.copy()
    for k0 in range(25, 3000, 50):
        stamps[k0:k0 + 5] = due[k0] + 50_000_000 + np.arange(5) * 1000
    with BagWriter(tmp_path / 'cut') as bag:
        bag.add_topic('/run/metadata', 'std_msgs/msg/String')
        bag.write('/run/metadata', 0, cdr.encode_string(json.dumps(
            dict(sine_run.metadata, mode='realtime'))))
        for name, key in (('/fcr/frequency', 'frequency'), ('/plant/power', 'power_mw')):
            bag.add_topic(name, 'std_msgs/msg/Float64')
            for k, stamp in enumerate(stamps):
                bag.write(name, int(stamp), cdr.encode_float64(sine_run[key][k]))
    t, signals, meta, _notes = load_bag(tmp_path / 'cut')
    assert meta['timing']['source'] == 'bag stamps'
    assert meta['timing']['late_ticks'] == 60 * 5  # counted from the construction above
    assert meta['timing']['lateness_max_s'] == pytest.approx(0.05, abs=1e-9)
    np.testing.assert_allclose(t[:3], [0.0, 0.01, 0.02])  # tick time, not arrival time
    result = score_run(t, signals, meta)
    assert not result.evaluable and result.timing['late_share'] == pytest.approx(0.1)


_LOADED_LAUNCH = textwrap.dedent('''
    import json, sys, threading
    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import make_request
    csv, out, domain_id = sys.argv[1:4]
    request = make_request('replay:' + csv, 0.6, 0.04)
    # Load the compiled model and the node modules first: under the load below every switch
    # of the interpreter lock takes 50 ms, and importing them then took minutes.
    from kaplan_fcr_ros.sim.warm import main as warm
    warm()
    import kaplan_fcr_ros.ros.governor, kaplan_fcr_ros.ros.plant, kaplan_fcr_ros.ros.injector
    import kaplan_fcr_ros.ros.evaluator, kaplan_fcr_ros.ros.recorder
    # Artificial load: a thread that holds the interpreter lock for 50 ms at a time, so the
    # executor's tick callbacks run late (a slow governor on the shared executor does this).
    sys.setswitchinterval(0.05)
    def hog():
        while True:
            sum(range(100000))
    threading.Thread(target=hog, daemon=True).start()
    result = launch(request, mode='realtime', namespace='b_load', domain_id=int(domain_id),
                    out=out, bag_name='ros_b_load')
    print(json.dumps({'bag': str(result.bag), 'code': result.returncode,
                      'results': result.results, 'timing': result.metadata.get('timing')}))
''')


def test_realtime_run_under_cpu_load_is_not_evaluable_live_and_offline(tmp_path):
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 6, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    proc = subprocess.run([sys.executable, '-c', _LOADED_LAUNCH, str(csv), str(tmp_path),
                           str(domain(41))], env=dict(env_for(domain(41)), **claim_env()),
                          capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = json.loads(proc.stdout.strip().splitlines()[-1])
    assert run['code'] == 0
    timing, live = run['timing'], run['results']
    assert timing['late_share'] > 0.05  # the load made ticks late (measured by the injector)
    assert live['partial'] is False and live['evaluable'] is False
    assert live['passed'] is not True and live['timing']['within_limits'] is False
    assert live['timing']['late_ticks'] == timing['late_ticks']
    assert 'real time not kept' in live['notes'][0]
    out = tmp_path / 'score.json'
    main(['score', run['bag'], '--json', str(out)])
    (offline,) = json.loads(out.read_text())
    for key in ('evaluable', 'passed', 'timing'):
        assert offline.get(key) == live[key], (key, offline['notes'])
    assert live['notes'][0] in offline['notes']  # (offline adds notes on sample counts)


# -- bags after SIGKILL --------------------------------------------------------------------


def _launch_cli(args, domain_id):
    proc = subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', *args],
                            env=dict(env_for(domain_id), **claim_env()), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    _STARTED.append(proc)
    return proc


def _wait_for_bag(out, seconds=60):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        bags = [p for p in out.glob('ros_*') if p.is_dir() and not p.name.endswith('_logs')]
        if bags and (bags[0] / 'metadata.yaml').exists():
            return bags[0]
        time.sleep(0.2)
    raise AssertionError('the run did not start')


def _ticks_running(bag_dir, at_least, seconds=60):
    """Wait until metadata.yaml says the run has recorded ``at_least`` power samples."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            counts, _d, _n = metadata_counts(bag_dir)
        except (OSError, TypeError, KeyError, yaml.YAMLError):
            counts = {}
        if any(k.endswith('/plant/power') and v >= at_least for k, v in counts.items()):
            return
        time.sleep(0.2)
    raise AssertionError('the run did not get going')


def _assert_consistent_and_recent(bag_dir, killed_at_wall):
    by_rosbags, by_mcap = message_counts(bag_dir)
    counts, duration, _n = metadata_counts(bag_dir)
    assert by_rosbags == by_mcap == counts  # metadata.yaml agrees with the file
    bag = read_bag(bag_dir)
    assert not bag.truncated
    stamps = np.concatenate([s for s, _v in bag.topics.values() if len(s)])
    assert duration == stamps.max() - stamps.min()
    power = [n for k, n in counts.items() if k.endswith('/plant/power')][0]
    assert power > 300
    # At most the last second is lost: the recorder flushes every second, and the file was
    # last written less than 1 s (+0.5 s of scheduling slack on a loaded machine) before the
    # kill.
    (mcap_file,) = Path(bag_dir).glob('*.mcap')
    assert killed_at_wall - mcap_file.stat().st_mtime < 1.5
    return counts


def _pids_matching(text):
    out = subprocess.run(['ps', '-ww', '-eo', 'pid=,args='], capture_output=True,
                         text=True).stdout
    return [int(line.split()[0]) for line in out.splitlines() if text in line]


def test_sigkill_of_the_recorder_leaves_a_bag_every_tool_opens(tmp_path):
    out = tmp_path / 'rec'
    proc = _launch_cli(['fcr-d-up-ramp', '--load', '0.45', '--layout', 'multi', '--domain-id',
                        str(domain(42)), '--namespace', 'b_rec', '--out', str(out)],
                       domain(42))
    bag_dir = _wait_for_bag(out)
    _ticks_running(bag_dir, 500)
    recorder = [p for p in _pids_matching(str(out))
                if p in _pids_matching('kaplan_fcr_ros.ros.recorder')]
    assert recorder, 'no recorder process found'
    os.kill(recorder[0], signal.SIGKILL)
    killed_at = time.time()
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0 and 'mcap_recorder' in stderr
    _assert_consistent_and_recent(bag_dir, killed_at)


def test_sigkill_of_the_launcher_single_layout_leaves_a_bag_every_tool_opens(tmp_path):
    out = tmp_path / 'single'
    proc = _launch_cli(['fcr-d-down-ramp', '--load', '0.7', '--domain-id', str(domain(43)),
                        '--namespace', 'b_single', '--out', str(out)], domain(43))
    bag_dir = _wait_for_bag(out)
    _ticks_running(bag_dir, 500)
    proc.send_signal(signal.SIGKILL)
    killed_at = time.time()
    proc.communicate(timeout=30)
    # Nobody is left to repair the bag: it must be valid as the kill left it.
    counts = _assert_consistent_and_recent(bag_dir, killed_at)
    # ... and `bag recover` finds nothing to do (and keeps it so).
    copy = tmp_path / 'copy'
    shutil.copytree(bag_dir, copy)
    assert main(['bag', 'recover', str(copy)]) == 0
    assert metadata_counts(copy)[0] == counts


def test_the_launcher_repairs_the_bag_of_a_recorder_that_died_in_its_write(tmp_path):
    # A recorder killed inside a flush's write leaves the summary cut off: the launcher's
    # finish step rewrites it before reading the results (no tool sees a torn bag).
    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.bag.writer import BagWriter
    from kaplan_fcr_ros.ros.launcher import _finish
    writer = BagWriter(tmp_path / 'died')
    writer.add_topic('/b_died/run/metadata', 'std_msgs/msg/String')
    writer.write('/b_died/run/metadata', 0, cdr.encode_string(json.dumps({'test': 'x'})))
    writer.add_topic('/b_died/plant/power', 'std_msgs/msg/Float64')
    for k in range(500):
        writer.write('/b_died/plant/power', k * 10_000_000, cdr.encode_float64(float(k)))
    writer.flush()
    shutil.copytree(tmp_path / 'died', tmp_path / 'torn')
    writer.close()
    (mcap_file,) = (tmp_path / 'torn').glob('*.mcap')
    mcap_file.write_bytes(mcap_file.read_bytes()[:-30])
    result = _finish(tmp_path / 'torn', 1, 'mcap_recorder exited with code -9', 1.0)
    assert result.metadata == {'test': 'x'}
    assert message_counts(tmp_path / 'torn')[1] == {'/b_died/run/metadata': 1,
                                                      '/b_died/plant/power': 500}
    assert metadata_counts(tmp_path / 'torn')[0] == {'/b_died/run/metadata': 1,
                                               '/b_died/plant/power': 500}


# -- the in-process writer stores what the graph recorder stores (issue 9, item 4) ----------
def _message_records(bag_dir):
    """Per topic: the (log time, sequence, publish time, CDR bytes) of every message."""
    from kaplan_fcr_ros.bag.reader import _Collector, scan_mcap
    collector = _Collector()
    (mcap_file,) = Path(bag_dir).glob('*.mcap')
    assert scan_mcap(mcap_file, collector)[0]
    out = {}
    for cid, (topic, *_rest) in collector.channels.items():
        stamps, blobs, seqs, published = collector.messages[cid]
        out[topic] = sorted(zip(stamps, seqs, published, blobs))
    return out


@pytest.mark.parametrize('layout,offset', [('single', 44), ('multi', 45)])
def test_write_run_stores_the_message_bytes_the_graph_recorder_stores(tmp_path, layout, offset):
    # The same run recorded from the stepped graph and written in-process by write_run: on
    # /clock and every signal topic the same messages, tick by tick: stamp, sequence number,
    # publish time and CDR bytes (Bool: the 5 bytes the recorder receives, not the 8 of
    # rclpy.serialize_message). The run is a 30 s replay of a 50 Hz +- 50 mHz sine (3 001
    # ticks; the graph equals the in-process run for every test kind, test_ros_graph): what is
    # compared is how each side encodes and stamps a tick, not the test signal, and the
    # 20 000 ticks of fcr-n-sine:10 cost 25-50 s a launch on the graph.
    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import simulate
    from kaplan_fcr_ros.topics import CLOCK_TOPIC, SIGNAL_TOPICS
    csv = tmp_path / 'freq.csv'
    t = np.arange(301) * 0.1
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.75, 0.04)
    ns = f'b_same_{layout}'
    result = launch(request, layout=layout, namespace=ns, domain_id=domain(offset),
                    out=tmp_path, progress=False, claim_wait_s=claim_wait())
    assert result.returncode == 0 and result.complete, result.message
    graph = _message_records(result.bag)
    run = simulate(request, progress=False)[0]
    ours = _message_records(write_run(tmp_path / 'in_process', run, namespace=ns))
    for topic in (CLOCK_TOPIC,) + SIGNAL_TOPICS:
        name = f'/{ns}/{topic.name}'
        assert len(graph[name]) == len(ours[name]) == 3001, name
        assert graph[name] == ours[name], name
    assert {len(b) for *_r, b in ours[f'/{ns}/governor/performance_mode_up']} == {5}
