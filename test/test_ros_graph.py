"""
The ROS 2 node graph, started for real (single process and one process per node).

Every test uses its own ROS domain id and namespace, and discovery stays on localhost, so
tests and parallel runs cannot see each other.
"""

import json
import os
import re
import signal
import subprocess
import sys

import time
from pathlib import Path

import numpy as np
import pytest

from conftest import claim_env, claim_wait, domain_base

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.sim.runner import SIGNALS
from kaplan_fcr_ros.topics import SIGNAL_TOPICS
from kaplan_fcr_ros.unit_config import UnitConfig

ROOT = Path(__file__).resolve().parent.parent
# Distinct from other test sessions on this machine: KFR_TEST_DOMAIN_BASE pins a base,
# otherwise the pid picks one (1-18, conftest). Offsets in use: 0-39 here (22-26: the
# issue 9 equivalence tests, each reusing its domain run after run in its own namespace;
# 27: node processes import the launcher's package; 28: a node reads a parameters file;
# 29: the start gate's reader table),
# 40-49 test_ros_bags, 50-59 test_ros_plugin, 60-64 test_cli_exit, 65-67 test_ros_recorder,
# 68-69 test_ros_plc, 70-71 test_readme, 72 test_install, 73 test_bag_selfdescribing,
# 74 test_launch_file, 75-79 test_live, 80-81 test_ros_governors and test_ros_supervisor,
# 82-83 test_ros_programme; base + 83 stays <= 101, off Linux's ephemeral ports (conftest).
BASE_DOMAIN = domain_base()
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
def evaluable_sine():
    """A short sine run that is scored whole: the whole fcr-n-sine:5 (7 periods, the last 5
    scored; 3500 ticks against sine:10's 20 000, which this test ran until issue 22)."""
    return make_request('fcr-n-sine:5', 0.75, 0.04)


@pytest.fixture(scope='module')
def in_process(evaluable_sine):
    return simulate(evaluable_sine, progress=False)[0]


@pytest.mark.parametrize('layout,offset', [('single', 0), ('multi', 1)])
def test_stepped_graph_equals_in_process_runner(tmp_path, evaluable_sine, in_process, layout,
                                                offset):
    ns = f'unit_{layout}'
    result = launch(evaluable_sine, layout=layout, namespace=ns, domain_id=domain(offset),
                    out=tmp_path, claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    bag, recorded = signals_of(result.bag, ns)
    ticks = len(in_process.t)  # 35 s at 100 Hz = 3500
    assert ticks == 3500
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
    assert expected['evaluable'] and expected['results']  # a scored run, not an empty one
    assert result.results['results'] == expected['results']
    assert result.complete is True


_STARTED = []


@pytest.fixture(autouse=True)
def _no_leftover_processes():
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _launch_cli(args, domain_id, short_claim=True):
    """``kaplan-fcr launch ARGS`` in a subprocess; ``short_claim``: the suite's 0.3 s claim
    wait (conftest.claim_env), not for the test of the claim itself."""
    env = dict(env_for(domain_id), **(claim_env() if short_claim else {}))
    proc = subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', *args],
                            env=env, stdout=subprocess.PIPE,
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
    _wait_for_samples(bag_dir, 'plant/power', 1500)  # let it run and flush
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
    # Parameters far from the run's (0.75 pu, 4 %): the governor must configure itself from
    # run/operating_point, so its setpoints sit around the run's 0.75 pu, not 0.5 pu.
    governor = subprocess.Popen(
        [sys.executable, str(ROOT / 'examples' / 'simple_governor.py'), '--ros-args',
         '-p', 'load:=0.5', '-p', 'droop:=0.1', '-r', '__ns:=/ext'], env=env_for(d))
    try:
        result = launch(sine_request, governor='external', namespace='ext', domain_id=d,
                        out=tmp_path, claim_wait_s=claim_wait())
    finally:
        governor.send_signal(signal.SIGTERM)
        governor.wait(timeout=10)
    assert result.returncode == 0, result.message
    _bag, recorded = signals_of(result.bag, 'ext')
    assert len(recorded['gv_setpoint'][1]) == 20000
    u = recorded['gv_setpoint'][1]
    # FCR-N sine of +-0.1 Hz at 4 %: the static GV swing is 0.1 / 50 / 0.04 = 0.05 pu each way,
    # less after the 2 s lag at a 10 s period: within (0.70, 0.80) around 0.75 pu; at the
    # parameters' 0.5 pu and 10 % it would stay within 0.48-0.52.
    assert 0.7 < u.min() < 0.75 < u.max() < 0.8  # it answered, and moved
    assert result.results['evaluable']


def test_missing_external_governor_times_out_with_a_clear_message(tmp_path, sine_request):
    result = launch(sine_request, governor='external', namespace='none', domain_id=domain(4),
                    out=tmp_path, start_timeout_s=3.0, claim_wait_s=claim_wait())
    assert result.returncode == 1
    assert 'a governor publishing /none/governor/gv_setpoint' in result.message
    assert result.complete is False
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
                                               'faulty_governor.py'), fault], d, '--strict')
    assert check.returncode == 1  # --strict: a governor that does not conform exits 1
    assert expected in check.stdout


def test_check_governor_says_where_a_governor_saturates():
    # Before: a governor limited to 0.75 pu passed with no word of it. The test governor
    # answers 0.6 - (f - 50) pu and stops at 0.75 pu: on the ramp from 49.9 to 49.5 Hz it
    # reaches its limit at 49.85 Hz (0.6 + 0.15). A limit is no fault: it still conforms.
    check = check_against([sys.executable, str(ROOT / 'test' / 'governors' /
                                               'faulty_governor.py'), 'saturate'],
                          domain(14), '--strict')
    assert check.returncode == 0, check.stdout
    assert 'saturated: yes' in check.stdout
    line = re.search(r'saturated: stopped at 0\.7500 pu at (49\.8\d\d) Hz', check.stdout)
    assert line and float(line.group(1)) == pytest.approx(49.85, abs=0.0025), check.stdout
    assert 'governor conforms' in check.stdout


def test_check_governor_passes_the_example_and_flags_silence():
    ok = check_against([sys.executable, str(ROOT / 'examples' / 'simple_governor.py')],
                       domain(20))
    assert ok.returncode == 0, ok.stdout
    # 4 % droop from 0.6 pu: 0.85 pu at 49.5 Hz, below its limits: never saturated
    assert 'saturated: no' in ok.stdout, ok.stdout
    silent = check_against(None, domain(21), '--timeout', '2')
    assert silent.returncode == 3 and 'no node publishes' in silent.stdout  # not evaluable


def test_realtime_mode_measures_tick_lateness(tmp_path):
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 8, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    request = make_request(f'replay:{csv}', 0.6, 0.04)
    result = launch(request, mode='realtime', namespace='rt', domain_id=domain(5),
                    out=tmp_path, claim_wait_s=claim_wait())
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
    assert proc.returncode == 3  # incomplete (errors.py convention)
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
    for k in range(3000):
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
    assert bag.truncated and len(bag.series('plant/power')[1]) == 3000
    from kaplan_fcr_ros.evaluation.recordings import load_bag
    with pytest.warns(UserWarning):
        t, signals, meta, notes = load_bag(crashed)
    assert 'ends early' in notes[-1]



# -- issue 7: isolation, no orphans, the right node blamed, loopback, operating point --------

def _wait_for_samples(bag_dir, topic, n, timeout=60):
    """Wait until the bag being written (chunks flushed every second) holds ``n`` samples."""
    import warnings
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                if len(read_bag(bag_dir).series(topic)[1]) >= n:
                    return
        except (ValueError, KeyError, OSError):
            pass
        time.sleep(0.5)
    raise AssertionError(f'{bag_dir}: fewer than {n} samples of {topic} after {timeout} s')


def _wait_for_bag(out, timeout=90):
    """The first bag directory under ``out`` once its recorder has written metadata.yaml."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        bags = [p for p in Path(out).glob('ros_*') if p.is_dir() and not p.name.endswith('_logs')
                and (p / 'metadata.yaml').exists()]
        if bags:
            return bags[0]
        time.sleep(0.3)
    return None


def test_a_second_graph_in_the_same_namespace_is_refused_and_bags_never_mix(tmp_path):
    # The case: two `launch fcr-n-sine:10 --namespace same` on one domain, the second
    # with --load 0.5. Before: both exited 0 and bag A held 13 144 frequency samples and
    # both runs' metadata.
    # fcr-n-sine:90 (7 periods of 90 s, 63 000 ticks): long enough on the compiled core for
    # the launcher's progress lines (at most one per 5 s), which sine:10 no longer was.
    d = domain(30)
    common = ['fcr-n-sine:90', '--domain-id', str(d), '--namespace', 'g_same']
    first = _launch_cli(common + ['--out', str(tmp_path / 'A')], d, short_claim=False)
    bag_a = _wait_for_bag(tmp_path / 'A')
    assert bag_a is not None, 'the first run did not start'
    time.sleep(1.0)
    second = _launch_cli(common + ['--load', '0.5', '--out', str(tmp_path / 'B')], d,
                         short_claim=False)
    _out2, err2 = second.communicate(timeout=120)
    _out1, err1 = first.communicate(timeout=300)
    assert second.returncode != 0
    assert 'namespace /g_same on ROS domain' in err2 and 'is in use' in err2
    assert '/g_same/fcr_injector' in err2, err2  # it names what holds the namespace
    assert 'another run claims it: run ' in err2 and str(bag_a) in err2  # and its bag
    assert first.returncode == 0, err1
    bag = read_bag(bag_a)
    # Exactly 63 000 ticks, one sample each, one run.
    for topic in ('fcr/frequency', 'plant/power', 'governor/gv_setpoint'):
        assert len(bag.series(topic)[1]) == 63000, topic
    _t, metas = bag.topics[bag.find_topic('run/metadata')]
    loads = {json.loads(m)['operating_point']['load_gv'] for m in metas}
    assert loads == {0.6}  # only the first run's metadata (default load 0.6)
    # The refused run recorded nothing.
    assert not [p for p in (tmp_path / 'B').glob('ros_*') if (p / 'metadata.yaml').exists()]
    # Progress of the first, long enough run: wall time up front, then counts and an ETA.
    assert 'expected wall time about' in err1
    assert '/63000 ticks (' in err1 and 'ETA' in err1


def test_a_foreign_publisher_during_the_run_fails_it_naming_the_publisher(tmp_path):
    d = domain(31)
    rogue = subprocess.Popen([sys.executable, '-c', (
        'import time, rclpy\n'
        'from std_msgs.msg import Float64\n'
        'time.sleep(7.0)\n'  # after the launcher's claim and the first ticks
        'rclpy.init()\n'
        'node = rclpy.create_node("g_rogue", namespace="g_iso")\n'
        'pub = node.create_publisher(Float64, "fcr/frequency", 10)\n'
        'while True:\n'
        '    pub.publish(Float64(data=49.0)); time.sleep(0.05)\n')], env=env_for(d))
    _STARTED.append(rogue)
    result = launch(make_request('fcr-d-up-ramp', 0.45, 0.04), namespace='g_iso', domain_id=d,
                    out=tmp_path, progress=False, claim_wait_s=claim_wait())
    rogue.kill()
    assert result.returncode == 1
    assert 'isolation' in result.message and '/g_iso/g_rogue' in result.message
    assert '/g_iso/fcr/frequency' in result.message
    assert result.complete is False
    assert result.status['state'] == 'failed'  # the bag says the run failed: no verdict


def test_sigkill_of_the_launcher_leaves_no_node_process(tmp_path):
    # Before: governor, plant and evaluator ran on for good after SIGKILL of the launcher.
    out = tmp_path / 'orphans'
    d = domain(32)
    proc = _launch_cli(['fcr-d-up-ramp', '--load', '0.45', '--layout', 'multi', '--domain-id',
                        str(d), '--namespace', 'g_orphans', '--out', str(out)], d)
    assert _wait_for_bag(out) is not None, 'the run did not start'
    time.sleep(1.0)
    nodes = [p for p in _pids_matching(str(out)) if p != proc.pid]
    assert len(nodes) == 5, nodes  # injector, governor, plant, evaluator, recorder
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    left = nodes
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = [p for p in nodes if _alive(p)]
    assert not left, f'node processes left after SIGKILL of the launcher: {left}'


def _alive(pid):
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def test_a_stopped_plant_is_blamed_not_the_recorder(tmp_path):
    # Before: "launch failed: mcap_recorder exited with code 1".
    out = tmp_path / 'stop'
    d = domain(33)
    proc = _launch_cli(['fcr-d-up-ramp', '--load', '0.45', '--layout', 'multi', '--domain-id',
                        str(d), '--namespace', 'g_stop', '--out', str(out), '--watchdog', '2'],
                       d)
    bag = _wait_for_bag(out)
    assert bag is not None, 'the run did not start'
    # Stopped mid-run: once ticks are recorded (a bag appears before the first tick; on a
    # loaded machine 2 s after it the graph had not started, and the plant was stopped
    # before its first tick: "graph incomplete", CI).
    _wait_for_samples(bag, 'plant/power', 200)
    plant = [p for p in _pids_matching(str(out))
             if p in _pids_matching('kaplan_fcr_ros.ros.plant')]
    assert plant, 'no plant process found'
    os.kill(plant[0], signal.SIGSTOP)
    try:
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if _alive(plant[0]):
            os.kill(plant[0], signal.SIGKILL)
    assert proc.returncode != 0
    failure = stderr[stderr.index('launch failed:'):]
    assert failure.startswith('launch failed: watchdog: kaplan_plant did not answer tick')
    assert f'kaplan_plant (pid {plant[0]}) is stopped' in failure
    assert 'mcap_recorder' not in failure.splitlines()[0]


def _udp_addresses(pid):
    """Local addresses of the UDP sockets of ``pid`` (from /proc/<pid>/fd and net/udp*)."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    found = []
    for table in ('udp', 'udp6'):
        for line in Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                ip_hex = fields[1].split(':')[0]
                if table == 'udp':
                    found.append('.'.join(str(b) for b in bytes.fromhex(ip_hex)[::-1]))
                else:
                    found.append('ipv6:' + ip_hex)
    return found


def test_dds_sockets_stay_on_loopback_and_an_external_governor_connects(tmp_path):
    # Before: every node bound UDP on 0.0.0.0 and on the external address. The governor is
    # started the way the README says (the shipped profile and SUBNET range).
    d = domain(34)
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 60, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    gov_env = env_for(d)
    gov_env.update(FASTDDS_DEFAULT_PROFILES_FILE=str(ROOT / 'launch' / 'fastdds_loopback.xml'),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    gov_env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    governor = subprocess.Popen(
        [sys.executable, str(ROOT / 'examples' / 'simple_governor.py'), '--ros-args',
         '-r', '__ns:=/g_lo'], env=gov_env)
    _STARTED.append(governor)
    out = tmp_path / 'lo'
    proc = _launch_cli([f'replay:{csv}', '--load', '0.6', '--layout', 'multi', '--governor',
                        'external', '--domain-id', str(d), '--namespace', 'g_lo', '--out',
                        str(out)], d)
    assert _wait_for_bag(out) is not None, 'the run did not start'
    # The node processes start during the launcher's claim and join the graph on "go", each
    # when it has loaded its compiled tick: look until all six have their sockets (at most
    # 30 s; the injector starts ticking only once they are matched).
    deadline = time.monotonic() + 30
    while True:
        pids = [proc.pid, governor.pid] + [p for p in _pids_matching(str(out)) if p != proc.pid]
        sockets = {pid: _udp_addresses(pid) for pid in pids if _alive(pid)}
        if (len(sockets) == 6 and all(sockets.values())) or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    _stdout, stderr = proc.communicate(timeout=120)
    governor.send_signal(signal.SIGTERM)
    governor.wait(timeout=10)
    assert len(sockets) == 6  # launcher, governor and the four other nodes
    for pid, addresses in sockets.items():
        assert addresses, f'pid {pid} has no UDP socket'
        assert set(addresses) == {'127.0.0.1'}, (pid, addresses)
    assert proc.returncode == 0, stderr
    bag = read_bag(_wait_for_bag(out))
    _t, u = bag.series('governor/gv_setpoint')
    # Every tick answered and recorded: 59.9 s of samples resampled to 10 ms from the first.
    assert len(u) == len(bag.series('fcr/frequency')[1]) == 5991


def test_the_shipped_loopback_profile_is_the_generated_one():
    from kaplan_fcr_ros.ros.dds import check_interface, profile_xml
    assert (ROOT / 'launch' / 'fastdds_loopback.xml').read_text() == profile_xml('loopback')
    assert '<address>0.0.0.0</address>' not in profile_xml()
    for bad in ('eth0', '0.0.0.0', '239.255.0.1', '10.255.255.254'):
        with pytest.raises(ValueError, match='--network-interface'):
            check_interface(bad)
    assert check_interface('all') == 'all' and check_interface(None) == 'loopback'


def test_the_operating_point_offered_to_the_governor():
    from kaplan_fcr_ros.ros.common import operating_point
    op = operating_point(make_request('fcr-d-up-ramp', 0.45, 0.05, 0.02, edition='2023'))
    # The request's own values (sim/runner.operating_point_for: ramps run FCR-D with LFSM and
    # mode shifting; FCR-N beside it when --fcr-n-droop is given).
    assert op['test'] == 'fcr-d-up-ramp' and op['edition'] == '2023'
    assert op['initial_gv'] == pytest.approx(0.45, abs=1e-12)
    assert op['droops']['fcr-n'] == pytest.approx(0.02, abs=1e-12)
    assert op['droops']['fcr-d-up'] == pytest.approx(0.05, abs=1e-12)
    assert op['lfsm'] is True and op['mode_shifting'] is True and op['fcr_n'] is True
    sine = operating_point(make_request('fcr-n-sine:40', 0.75, 0.04))
    assert sine['droop'] == pytest.approx(0.04, abs=1e-12) and sine['droops']['fcr-d-up'] is None
    assert sine['mode_shifting'] is False and sine['lfsm'] is False
    json.dumps(op)  # plain JSON


def test_progress_says_the_wall_time_then_counts_and_eta():
    import io
    from kaplan_fcr_ros.ros.launcher import Progress
    request = make_request('fcr-n-sine:10', 0.75, 0.04)
    stream = io.StringIO()
    shown = Progress(request, 'realtime', 'single', stream=stream)
    shown.announce()
    # 20 000 ticks in real time: 200 s of wall clock expected.
    assert 'expected wall time about 3.3 min (real time)' in stream.getvalue()
    shown.printed_at -= 10  # 10 s later, 1000 ticks in 10 s: ETA (20000 - 1000) / 100 = 190 s
    shown.update({'state': 'running', 'sent': 1000, 'elapsed_s': 10.0})
    assert '1000/20000 ticks (5 %), 10 s elapsed, 100 ticks/s, ETA 3.2 min' in stream.getvalue()
    shown.update({'state': 'running', 'sent': 1100, 'elapsed_s': 11.0})  # within 5 s: quiet
    assert stream.getvalue().count('\n') == 2


def test_a_stopped_plant_in_real_time_is_named(tmp_path):
    d = domain(35)
    csv = tmp_path / 'freq.csv'
    t = np.arange(0, 120, 0.1)
    np.savetxt(csv, np.column_stack([t, 50 + 0.05 * np.sin(t)]), delimiter=',')
    out = tmp_path / 'rtstop'
    proc = _launch_cli([f'replay:{csv}', '--mode', 'realtime', '--layout', 'multi',
                        '--watchdog', '2', '--domain-id', str(d), '--namespace', 'g_rtstop',
                        '--out', str(out)], d)
    bag_dir = _wait_for_bag(out)
    assert bag_dir is not None, 'the run did not start'
    _wait_for_samples(bag_dir, 'plant/power', 300)
    plant = [p for p in _pids_matching(str(out))
             if p in _pids_matching('kaplan_fcr_ros.ros.plant')]
    assert plant, 'no plant process found'
    stopped_at = time.monotonic()
    os.kill(plant[0], signal.SIGSTOP)
    try:
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if _alive(plant[0]):
            os.kill(plant[0], signal.SIGKILL)
    assert proc.returncode != 0
    assert time.monotonic() - stopped_at < 30  # the 2 s watchdog, not the 120 s signal
    failure = stderr[stderr.index('launch failed:'):]
    assert failure.startswith('launch failed: watchdog: kaplan_plant published nothing on '
                              '/g_rtstop/plant/power for')
    assert f'kaplan_plant (pid {plant[0]}) is stopped' in failure


# -- issue 9: one stepper, one RunSpec: graph == in-process bit for bit for every variant ----

#: The governor's feedback variants (unit key governor.feedback), each with the waterway's
#: compensation filter on (docs/model.md; 0 s turns it off).
FEEDBACKS = ('guide_vane', 'active_power', 'tabulated_guide_vane')
#: Every test kind, cut short (stop_s) past its first event: the FCR-N step and the first two
#: FCR-D ramps start at 30 s (signals/sequences.py), the sines move from the first tick.
KINDS = {
    'fcr-n-step': dict(load=0.6, droop=0.0133, stop_s=33),
    'fcr-d-ramp': dict(test='fcr-d-up-ramp', load=0.5, droop=0.08, fcr_n_droop=0.04,
                       stop_s=34),
    'fcr-n-sine': dict(test='fcr-n-sine:10', load=0.75, droop=0.04, stop_s=15),
    'fcr-d-sine': dict(test='fcr-d-down-sine:5', load=0.6, droop=0.04, stop_s=15),
    'replay': dict(load=0.6, droop=0.0133),
}


def variant_request(kind, feedback, tmp_path):
    """A short request of ``kind`` on an in-memory unit with ``feedback``."""
    unit = UnitConfig.load().with_overrides({'governor.feedback': feedback,
                                             'waterway.compensation_time_constant_s': 1.2})
    options = dict(KINDS[kind])
    test = options.pop('test', kind)
    if kind == 'replay':
        csv = tmp_path / 'freq.csv'
        t = np.arange(0, 15, 0.1)
        np.savetxt(csv, np.column_stack([t, 50 - 0.15 * np.sin(t / 2)]), delimiter=',')
        test = f'replay:{csv}'
    return make_request(test, options.pop('load'), options.pop('droop'),
                        options.pop('fcr_n_droop', None), unit, stop_s=options.pop('stop_s',
                                                                                  None))


def assert_graph_equals_in_process(result, request, namespace):
    """Every recorded signal of the graph's bag == simulate() of the request, bit for bit,
    and the evaluator's final result == score_run of the in-process run (the README's
    "exactly the numbers of kaplan-fcr run (same samples, same scores)")."""
    assert result.returncode == 0, result.message
    assert result.complete is True
    expected = simulate(request, progress=False)[0]
    _bag, recorded = signals_of(result.bag, namespace)
    ticks = len(request.signal.f)
    for key, (stamps, values) in recorded.items():
        assert len(values) == ticks, key
        np.testing.assert_array_equal(stamps, np.arange(ticks) * 10_000_000)
        assert np.array_equal(values.astype(float), expected[key].astype(float)), (
            f'{key}: largest difference '
            f'{np.max(np.abs(values.astype(float) - expected[key].astype(float))):.3g}')
    score = score_run(expected.t, expected.signals, expected.metadata).to_dict()
    assert result.results['results'] == score['results']
    assert result.results['evaluable'] == score['evaluable']
    assert result.metadata['unit'] == request.unit.to_dict()
    assert result.metadata['operating_point'] == request.op.to_dict()
    return expected


@pytest.mark.parametrize('feedback', FEEDBACKS)
@pytest.mark.parametrize('kind', list(KINDS))
def test_single_process_graph_equals_in_process_for_every_variant(tmp_path, kind, feedback):
    request = variant_request(kind, feedback, tmp_path)
    ns = f'v_{kind.replace("-", "_")}_{feedback}'
    result = launch(request, layout='single', namespace=ns, domain_id=domain(22),
                    out=tmp_path, progress=False, claim_wait_s=claim_wait())
    assert_graph_equals_in_process(result, request, ns)


#: One process per node: each kind once, the feedback variants in turn (every kind and every
#: variant covered; the single-process test above runs every pair).
MULTI = [(kind, FEEDBACKS[i % 3]) for i, kind in enumerate(
    ('fcr-d-ramp', 'fcr-n-step', 'replay', 'fcr-n-sine', 'fcr-d-sine'))]


@pytest.mark.parametrize('kind,feedback', MULTI)
def test_multi_process_graph_equals_in_process_for_every_variant(tmp_path, kind, feedback):
    request = variant_request(kind, feedback, tmp_path)
    ns = f'm_{kind.replace("-", "_")}_{feedback}'
    result = launch(request, layout='multi', namespace=ns, domain_id=domain(23),
                    out=tmp_path, progress=False, claim_wait_s=claim_wait())
    assert_graph_equals_in_process(result, request, ns)
    # The nodes were handed the run whole, as a spec file.
    from kaplan_fcr_ros.sim.spec import RunSpec
    spec = RunSpec.load(Path(str(result.bag) + '_logs') / 'run_spec.json')
    assert spec == RunSpec.from_request(request, mode='stepped')


def test_a_run_spec_is_handed_to_the_nodes_as_given(tmp_path):
    # Before: launch(spec) turned the spec into a request and that back into a spec, so the
    # nodes got another description of the run (here the unit's characteristic, given
    # relative to the recorded file and found through the spec's characteristic path, came
    # back pinned to an absolute path). Now the nodes get the spec itself.
    import shutil
    from kaplan_fcr_ros.sim.spec import RunSpec
    request = variant_request('fcr-n-sine', 'guide_vane', tmp_path)
    (tmp_path / 'tables').mkdir()
    copy = tmp_path / 'tables' / 'kaplan.npz'
    shutil.copy(request.unit.characteristic_path, copy)
    spec = RunSpec.from_request(request)
    spec.unit['unit']['characteristic'] = 'tables/kaplan.npz'  # relative to no known folder
    spec.characteristic = str(copy)
    ns = 'm_spec_as_given'
    result = launch(spec, layout='multi', namespace=ns, domain_id=domain(23), out=tmp_path,
                    progress=False, claim_wait_s=claim_wait())
    handed = RunSpec.load(Path(str(result.bag) + '_logs') / 'run_spec.json')
    assert handed == spec.with_(mode='stepped')
    assert_graph_equals_in_process(result, spec.to_request(), ns)


def test_launch_runs_the_in_memory_unit_it_is_given(tmp_path):
    # Before: launch() flattened the request into parameters and every node rebuilt the
    # study unit from them: this request ran with the study unit's 1.2 s water time constant.
    unit = UnitConfig.load().with_overrides({'waterway.water_time_constant_s': 0.8})
    request = make_request('fcr-n-step', 0.6, 0.0133, unit=unit, stop_s=36)
    result = launch(request, namespace='g_memory', domain_id=domain(24), out=tmp_path,
                    progress=False, claim_wait_s=claim_wait())
    expected = assert_graph_equals_in_process(result, request, 'g_memory')
    assert result.metadata['unit']['waterway']['water_time_constant_s'] == 0.8
    study = simulate(make_request('fcr-n-step', 0.6, 0.0133, stop_s=36), progress=False)[0]
    # The water time constant shows in the power after the 30 s step: the two units differ.
    assert np.max(np.abs(study['power_mw'] - expected['power_mw'])) > 1e-3


def test_a_graph_bag_reruns_in_process_bit_for_bit(tmp_path):
    # kaplan-fcr run --spec BAG on a bag the graph recorded: the same samples in a new bag.
    from kaplan_fcr_ros.cli import main
    request = variant_request('fcr-d-sine', 'active_power', tmp_path)
    result = launch(request, namespace='g_rerun', domain_id=domain(25), out=tmp_path / 'ros',
                    progress=False, claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    assert main(['run', '--spec', str(result.bag), '--out', str(tmp_path / 'again')]) in (0, 3)
    (again,) = (tmp_path / 'again').iterdir()
    _bag, graph = signals_of(result.bag, 'g_rerun')
    _bag, rerun = signals_of(again)
    for key in SIGNALS:
        np.testing.assert_array_equal(rerun[key][1], graph[key][1], err_msg=key)


def test_nodes_take_the_spec_whole_or_build_it_from_the_flat_parameters():
    # A node started by hand (ros2 run, launch/kaplan_fcr.launch.py) gets the flat
    # parameters of config/ros/study_params.yaml and builds the run as make_request does;
    # the launcher's run_spec wins over them.
    import rclpy
    from rclpy.parameter import Parameter
    from kaplan_fcr_ros.ros.governor import FcrGovernorNode
    from kaplan_fcr_ros.ros.injector import FcrInjector
    from kaplan_fcr_ros.ros.plant import KaplanPlantNode
    from kaplan_fcr_ros.sim.spec import RunSpec
    flat = [Parameter('test', value='fcr-n-sine:40'), Parameter('load', value=0.75),
            Parameter('unit_overrides', value=['governor.feedback=active_power'])]
    unit = UnitConfig.load().with_overrides({'governor.feedback': 'active_power'})
    by_hand = RunSpec.from_request(make_request('fcr-n-sine:40', 0.75, 0.04, unit=unit),
                                   mode='stepped')
    whole = RunSpec.from_request(make_request('fcr-d-up-ramp', 0.45, 0.08, 0.04,
                                              stop_s=20), mode='stepped')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(26))
    nodes = []
    try:
        for params, expected in ((flat, by_hand),
                                 (flat + [Parameter('run_spec', value=whole.to_json())], whole)):
            for cls in (FcrGovernorNode, KaplanPlantNode, FcrInjector):
                node = cls(context, namespace='g_params', parameter_overrides=params)
                nodes.append(node)
                assert node.spec == expected, cls.__name__
            assert nodes[-3].uses_power is (expected is by_hand)  # active-power feedback
            np.testing.assert_array_equal(nodes[-1].frequency, expected.signal().f)
        assert len(nodes[-1].frequency) == 2000  # the spec's stop_s of 20 s
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.parametrize('mode', ['stepped', 'realtime'])
def test_every_per_tick_reader_is_one_the_start_gate_waits_for(tmp_path, mode):
    # The built-in graph starts without a settle wait because each per-tick writer knows the
    # readers it must have matched (topics.VOLATILE_READS, ros/common.MatchedGate). Here the
    # five nodes in one context: the readers each per-tick topic has on the graph are exactly
    # the table's, so no node can subscribe one without the gate waiting for it; both gates
    # open, and only then do the plant and governor read run/operating_point. Before: no gate
    # (a fixed 0.5 s / 2 s settle).
    import rclpy
    from rclpy.parameter import Parameter
    from kaplan_fcr_ros.ros.common import make_executor
    from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode
    from kaplan_fcr_ros.ros.governor import FcrGovernorNode
    from kaplan_fcr_ros.ros.injector import FcrInjector
    from kaplan_fcr_ros.ros.launcher import _parameters
    from kaplan_fcr_ros.ros.plant import KaplanPlantNode
    from kaplan_fcr_ros.ros.recorder import McapRecorderNode
    from kaplan_fcr_ros.sim.spec import RunSpec
    from kaplan_fcr_ros.topics import CLOCK_TOPIC, GOVERNOR_TICK, OPERATING_POINT, \
        volatile_readers
    spec = RunSpec.from_request(make_request('fcr-n-step', 0.6, 0.0133, stop_s=2), mode=mode)
    params = dict(_parameters(spec, mode, tmp_path / 'bag', 5.0, 30.0, 1.0),
                  governor='builtin', settle_s=0.0,
                  start_timeout_s=1000.0)  # checked here, never started
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(29))
    nodes = []
    ns = f'g_gate_{mode}'
    try:
        executor = make_executor(context)
        for cls in (McapRecorderNode, FcrEvaluatorNode, KaplanPlantNode, FcrGovernorNode):
            nodes.append(cls(context, namespace=ns, parameter_overrides=overrides))
            executor.add_node(nodes[-1])
        plant, governor = nodes[2], nodes[3]
        # Without the injector, which reads both power and the setpoint, neither gate may
        # open once everything else has been matched, and each names the topic it lacks.
        def short():
            return ({t for t, _matched, _n in plant.gate.unmatched()},
                    {t for t, _matched, _n in governor.gate.unmatched()})
        lacking = ({f'/{ns}/plant/power'}, {f'/{ns}/governor/gv_setpoint'})
        deadline = time.monotonic() + 10
        while short() != lacking and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.02)  # the gates' timers run
        assert short() == lacking
        assert not plant.gate.ready and not governor.gate.ready
        injector = FcrInjector(context, namespace=ns, parameter_overrides=overrides)
        nodes.append(injector)
        executor.add_node(injector)
        deadline = time.monotonic() + 10
        while not (plant.gate.ready and governor.gate.ready) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert plant.gate.ready and governor.gate.ready
        topics = (CLOCK_TOPIC,) + SIGNAL_TOPICS + ((GOVERNOR_TICK,) if mode == 'realtime'
                                                   else ())
        for topic in topics:
            seen = sorted(i.node_name for i in injector.get_subscriptions_info_by_topic(
                f'/{ns}/{topic.name}'))
            assert seen == sorted(volatile_readers(topic)), topic.name
        op_readers = {i.node_name for i in injector.get_subscriptions_info_by_topic(
            f'/{ns}/{OPERATING_POINT.name}')}
        assert op_readers == {'kaplan_plant', 'fcr_governor'}
        deadline = time.monotonic() + 10
        while injector.gate.unmatched() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert injector.gate.unmatched() == []
    finally:
        for node in nodes:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_launch_refuses_a_signal_its_spec_does_not_give(tmp_path):
    # The nodes rebuild the signal from the spec: a request whose signal was edited by hand
    # would run something else on the graph, silently. Refused before any node starts.
    from dataclasses import replace
    from kaplan_fcr_ros.errors import InputError
    request = make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=5)
    edited = replace(request, signal=replace(request.signal, f=request.signal.f + 0.01))
    with pytest.raises(InputError, match="the request's signal"):
        launch(edited, namespace='g_edit', domain_id=domain(26), out=tmp_path, progress=False,
               claim_wait_s=claim_wait())
    assert not any(tmp_path.iterdir())  # nothing started, nothing recorded


def test_node_processes_run_the_launchers_package_not_a_copy_in_the_current_folder(
        tmp_path, monkeypatch):
    # Before: node processes started as `python -m kaplan_fcr_ros.ros.X` in the caller's
    # folder imported a package lying there (a clone, an older copy) instead of the
    # launcher's, and compiled it anew (a cold clone's governor missed the tick-0 watchdog).
    # Here the folder holds a copy that cannot be imported: the run must not notice it.
    decoy = tmp_path / 'kaplan_fcr_ros'
    decoy.mkdir()
    (decoy / '__init__.py').write_text("raise ImportError('the copy in the current folder')\n")
    monkeypatch.chdir(tmp_path)
    request = make_request('fcr-n-step', 0.6, 0.0133, stop_s=5)
    result = launch(request, layout='multi', namespace='g_decoy', domain_id=domain(27),
                    out=tmp_path / 'out', progress=False, claim_wait_s=claim_wait())
    assert result.returncode == 0, result.message
    assert_graph_equals_in_process(result, request, 'g_decoy')


def test_the_launchers_parameters_file_keeps_string_values_strings(tmp_path):
    # CI: a run id of digits and one "e" (uuid hex, '76222218e08') was written unquoted, and
    # rcl's parser read it as a double: "Trying to set parameter 'run_id' to '76222218008.0'
    # of type 'DOUBLE', expecting type 'STRING'"; the injector exited and the launch failed.
    import rclpy
    from rclpy.node import Node
    from kaplan_fcr_ros.ros.launcher import params_yaml
    path = tmp_path / 'params.yaml'
    values = {'run_id': '76222218e08', 'governor': 'true', 'mode': '1.5', 'latency_topics':
              ['12e3', 'none'], 'watchdog_s': 5.0}
    path.write_text(params_yaml({'/**': {'ros__parameters': values}}))
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context,
               domain_id=domain(28))
    try:
        node = Node('params_probe', context=context)
        got = {name: node.declare_parameter(name, default).value for name, default in
               (('run_id', ''), ('governor', ''), ('mode', ''), ('latency_topics', ['']),
                ('watchdog_s', 0.0))}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert got == {'run_id': '76222218e08', 'governor': 'true', 'mode': '1.5',
                   'latency_topics': ['12e3', 'none'], 'watchdog_s': 5.0}
