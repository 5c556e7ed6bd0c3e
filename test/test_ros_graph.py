"""
The ROS 2 node graph, started for real (single process and one process per node).

Every test uses its own ROS domain id and namespace, and discovery stays on localhost, so
tests and parallel runs cannot see each other.
"""

import os
import signal
import subprocess
import sys

import time
from pathlib import Path

import numpy as np
import pytest

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.runner import SIGNALS
from kaplan_fcr_ros.topics import SIGNAL_TOPICS

ROOT = Path(__file__).resolve().parent.parent
# Distinct from other test sessions on this machine: KFR_TEST_DOMAIN_BASE pins a base (each
# session its own block of 30 ids), otherwise the pid picks one.
BASE_DOMAIN = int(os.environ.get('KFR_TEST_DOMAIN_BASE', 100 + os.getpid() % 60))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def domain(offset):
    return BASE_DOMAIN + offset


def env_for(domain_id):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


def signals_of(bag_path, namespace=''):
    bag = read_bag(bag_path)
    prefix = f'/{namespace}' if namespace else ''
    out = {}
    for topic, key in zip(SIGNAL_TOPICS, SIGNALS):
        stamps, values = bag.topics[f'{prefix}/{topic.name}']
        out[key] = (stamps, np.asarray(values))
    return bag, out


@pytest.fixture(scope='module')
def sine_request():
    return make_request('fcr-n-sine:10', 0.75, 0.04)


@pytest.fixture(scope='module')
def in_process(sine_request):
    return simulate(sine_request, progress=False)[0]


@pytest.mark.parametrize('layout,offset', [('single', 0), ('multi', 1)])
def test_stepped_graph_equals_in_process_runner(tmp_path, sine_request, in_process, layout,
                                                offset):
    ns = f'unit_{layout}'
    result = launch(sine_request, layout=layout, namespace=ns, domain_id=domain(offset),
                    out=tmp_path)
    assert result.returncode == 0, result.message
    bag, recorded = signals_of(result.bag, ns)
    ticks = len(in_process.t)  # 20 periods of 10 s at 100 Hz = 20000
    for key, (stamps, values) in recorded.items():
        # One sample per topic per tick, stamped k * 10 ms, equal to the in-process run.
        assert len(values) == ticks, key
        np.testing.assert_array_equal(stamps, np.arange(ticks) * 10_000_000)
        np.testing.assert_array_equal(values.astype(float),
                                      in_process[key].astype(float), err_msg=key)
    clock_stamps, clock = bag.topics[f'/{ns}/clock']
    np.testing.assert_array_equal(clock, np.arange(ticks) * 10_000_000)
    # The evaluator's final result equals scoring the bag, and the in-process run.
    expected = score_run(in_process.t, in_process.signals, in_process.metadata).to_dict()
    assert result.results['partial'] is False
    assert result.results['results'] == expected['results']


_STARTED = []


@pytest.fixture(autouse=True)
def _no_leftover_processes():
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _launch_cli(args, domain_id):
    proc = subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', *args],
                            env=env_for(domain_id), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    _STARTED.append(proc)
    return proc


def _pids_matching(text):
    out = subprocess.run(['ps', '-ww', '-eo', 'pid=,args='], capture_output=True,
                         text=True).stdout  # -ww: full arguments whatever COLUMNS says
    return [int(line.split()[0]) for line in out.splitlines() if text in line]


def test_killing_the_governor_fails_the_run_naming_it_and_keeps_the_bag(tmp_path):
    out = tmp_path / 'kill'
    proc = _launch_cli(['fcr-d-up-ramp', '--load', '0.45', '--layout', 'multi',
                        '--domain-id', str(domain(2)), '--namespace', 'kill', '--out',
                        str(out)], domain(2))
    deadline = time.monotonic() + 60
    bag_dir = None
    while time.monotonic() < deadline and bag_dir is None:
        time.sleep(0.5)
        bags = [p for p in out.glob('ros_*') if p.is_dir() and not p.name.endswith('_logs')]
        if bags and (bags[0] / 'metadata.yaml').exists():
            bag_dir = bags[0]
    assert bag_dir is not None, 'the run did not start'
    time.sleep(3.0)  # let it run and flush
    pids = _pids_matching(f'{out}')
    governor = [p for p in pids if p in _pids_matching('kaplan_fcr_ros.ros.governor')]
    assert governor, 'no governor process found'
    killed_at = time.monotonic()
    os.kill(governor[0], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert time.monotonic() - killed_at < 15  # within seconds
    assert 'fcr_governor' in stderr
    bag = read_bag(bag_dir)
    _t, power = bag.series('plant/power')
    assert len(power) > 1000 and not bag.truncated  # closed cleanly by the launcher


def test_external_example_governor_runs_a_full_sine_test(tmp_path, sine_request):
    d = domain(3)
    governor = subprocess.Popen(
        [sys.executable, str(ROOT / 'examples' / 'simple_governor.py'), '--ros-args',
         '-p', 'load:=0.75', '-p', 'droop:=0.04', '-r', '__ns:=/ext'], env=env_for(d))
    try:
        result = launch(sine_request, governor='external', namespace='ext', domain_id=d,
                        out=tmp_path)
    finally:
        governor.send_signal(signal.SIGTERM)
        governor.wait(timeout=10)
    assert result.returncode == 0, result.message
    _bag, recorded = signals_of(result.bag, 'ext')
    assert len(recorded['gv_setpoint'][1]) == 20000
    u = recorded['gv_setpoint'][1]
    assert 0.7 < u.min() < 0.75 < u.max() < 0.8  # it answered, and moved
    assert result.results['evaluable']


def test_missing_external_governor_times_out_with_a_clear_message(tmp_path, sine_request):
    result = launch(sine_request, governor='external', namespace='none', domain_id=domain(4),
                    out=tmp_path, start_timeout_s=3.0)
    assert result.returncode == 1
    assert 'a governor publishing /none/governor/gv_setpoint' in result.message
    assert read_bag(result.bag).metadata is None  # nothing ran, the bag is still readable


def check_against(governor_cmd, domain_id, *extra):
    """Run `kaplan-fcr check-governor` against a governor process (None: no governor)."""
    gov = subprocess.Popen(governor_cmd, env=env_for(domain_id)) if governor_cmd else None
    try:
        return subprocess.run([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'check-governor',
                               '--domain-id', str(domain_id), *extra], capture_output=True,
                              text=True, timeout=120, env=env_for(domain_id))
    finally:
        if gov is not None:
            gov.send_signal(signal.SIGTERM)
            gov.wait(timeout=10)


@pytest.mark.parametrize('fault,expected', [
    ('double', 'wrong rate'), ('nan', 'NaN'), ('range', 'outside [0, 1]'),
    ('sign', 'wrong sign')])
def test_check_governor_reports_faults(fault, expected):
    d = domain(10 + ['double', 'nan', 'range', 'sign'].index(fault))
    check = check_against([sys.executable, str(ROOT / 'test' / 'governors' /
                                               'faulty_governor.py'), fault], d)
    assert check.returncode == 1
    assert expected in check.stdout


def test_check_governor_passes_the_example_and_flags_silence():
    ok = check_against([sys.executable, str(ROOT / 'examples' / 'simple_governor.py')],
                       domain(20))
    assert ok.returncode == 0, ok.stdout
    silent = check_against(None, domain(21), '--timeout', '2')
    assert silent.returncode == 1 and 'no node publishes' in silent.stdout


def test_realtime_mode_measures_tick_lateness(tmp_path):
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 8, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.6, 0.04)
    result = launch(request, mode='realtime', namespace='rt', domain_id=domain(5),
                    out=tmp_path)
    assert result.returncode == 0, result.message
    timing = result.metadata['timing']
    assert timing['ticks'] == len(request.signal.f)
    assert 0.0 <= timing['late_share'] <= 1.0 and timing['lateness_max_s'] >= 0.0
    assert result.wall_s > 7.0  # real time: 7.9 s of signal took at least that long
    bag = read_bag(result.bag)
    _t, power = bag.series('plant/power')
    assert len(power) > 0.8 * len(request.signal.f)


def test_sigterm_to_the_launcher_leaves_a_readable_bag(tmp_path):
    out = tmp_path / 'term'
    proc = _launch_cli(['fcr-d-down-ramp', '--load', '0.7', '--domain-id', str(domain(6)),
                        '--namespace', 'term', '--out', str(out)], domain(6))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list(out.glob('ros_*/metadata.yaml')):
        time.sleep(0.3)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)
    assert proc.returncode == 1 or proc.returncode == 130
    (bag_dir,) = [p for p in out.glob('ros_*') if p.is_dir()]
    _t, power = read_bag(bag_dir).series('plant/power')
    assert len(power) > 100


def test_a_bag_cut_short_still_opens_and_scores_with_a_warning(tmp_path, in_process):
    from kaplan_fcr_ros.bag import cdr
    from kaplan_fcr_ros.bag.writer import BagWriter
    import json
    import shutil
    writer = BagWriter(tmp_path / 'cut')
    writer.add_topic('/run/metadata', 'std_msgs/msg/String')
    writer.write('/run/metadata', 0, cdr.encode_string(json.dumps(in_process.metadata)))
    for name, key in (('/fcr/frequency', 'frequency'), ('/plant/power', 'power_mw')):
        writer.add_topic(name, 'std_msgs/msg/Float64')
    for k in range(5000):
        for name, key in (('/fcr/frequency', 'frequency'), ('/plant/power', 'power_mw')):
            writer.write(name, k * 10_000_000, cdr.encode_float64(in_process[key][k]))
    writer.flush()
    crashed = tmp_path / 'crashed'
    shutil.copytree(tmp_path / 'cut', crashed)
    writer.close()
    # A flush leaves a valid bag (test_bag.py); a kill inside the flush's write leaves its
    # summary cut short, as here.
    (mcap_file,) = crashed.glob('*.mcap')
    mcap_file.write_bytes(mcap_file.read_bytes()[:-50])
    with pytest.warns(UserWarning, match='ends early'):
        bag = read_bag(crashed)
    assert bag.truncated and len(bag.series('plant/power')[1]) == 5000
    from kaplan_fcr_ros.evaluation.recordings import load_bag
    with pytest.warns(UserWarning):
        t, signals, meta, notes = load_bag(crashed)
    assert 'ends early' in notes[-1]

