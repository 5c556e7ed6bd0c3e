"""
A governor PLC over Modbus TCP on the graph: ``launch(governor='modbus')`` against
``kaplan-fcr soft-plc`` on loopback.

Domain ids: offsets 68-69 of test_ros_graph's scheme (KFR_TEST_DOMAIN_BASE); namespaces
plc_*. The soft PLC listens on a free loopback port of its own per test.

Limits: the machine the suite runs on is shared (2 cores, other sessions' tests beside; a
tick was seen 0.74 s late there), so the full sine test gates the I/O round trip at median
20 ms, p99 100 ms, max 0.5 s and 14 ticks unanswered instead of the defaults (5, 20, 100 ms
and none: a quiet machine's, docs/plc.md). It asserts unconditionally that the run completes, that the bag holds one
measured round trip per tick, that the live gate judged the bag's figures against those
limits; the verdict is compared with the built-in governor's only when both gates passed
(else the test is skipped, saying so).
"""

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import claim_wait, domain_base
from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.latency import gate
from kaplan_fcr_ros.evaluation.recordings import _latency_records
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.ros.launcher import launch
from kaplan_fcr_ros.sim import make_request, simulate

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / 'config' / 'plc' / 'example_map.yaml'
FIELD = ROOT / 'config' / 'plc' / 'control_word_map.yaml'
BASE_DOMAIN = domain_base()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# A process of the loaded machine was seen to stall 0.6 s: the soft PLC's scan too (its
# heartbeat then stops), which fails a run at the default --plc-timeout of 0.5 s.


def domain(offset):
    return BASE_DOMAIN + offset


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class SoftPlcProcess:
    """``kaplan-fcr soft-plc`` on a free loopback port, started and ended by the test."""

    def __init__(self, regmap=EXAMPLE):
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'soft-plc', '--port', str(self.port),
             '--map', str(regmap)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        line = self.proc.stdout.readline()
        assert line.startswith('soft PLC: ') and f'127.0.0.1:{self.port}' in line, line

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)
        self.proc.stdout.close()


@pytest.fixture
def soft_plc():
    plc = SoftPlcProcess()
    yield plc
    plc.stop()


def test_modbus_needs_real_time_and_a_map():
    request = make_request('fcr-n-sine:20', 0.75, 0.04, stop_s=5)
    with pytest.raises(InputError, match='--governor modbus with --mode stepped: expected '
                                         '--mode realtime'):
        launch(request, governor='modbus', plc_map=EXAMPLE)
    with pytest.raises(InputError, match='--governor modbus: expected --map FILE'):
        launch(request, mode='realtime', governor='modbus')


def test_a_full_fcr_n_sine_test_over_modbus_in_real_time(tmp_path, soft_plc):
    # fcr-n-sine:5, the whole test (7 periods, 35 s, the last 5 scored): the shortest sine
    # whose signal is scored as the programme's are. Until issue 22 this was fcr-n-sine:20
    # (140 s, later cut at 85 s: the suite's longest test); the assertions are those of then.
    request = make_request('fcr-n-sine:5', 0.75, 0.04)
    ticks = len(request.signal.f)
    result = launch(request, mode='realtime', governor='modbus', plc_map=EXAMPLE,
                    plc_port=soft_plc.port, plc_timeout_s=3.0,
                    namespace='plc_sine',
                    domain_id=domain(68), out=tmp_path, claim_wait_s=claim_wait(),
                    progress=False)
    assert result.returncode == 0, result.message
    assert result.complete
    bag = read_bag(result.bag)
    _t, latency = bag.series('plc/io_latency')
    _t, setpoints = bag.series('governor/gv_setpoint')
    record = bag._json('plc/io_timing')
    # One exchange per tick, measured, but for the ticks skipped while an exchange took
    # longer than a tick (the bridge works on the newest tick only: issue 27).
    assert record['ticks'] == ticks and record['count'] + record['skipped'] == ticks
    assert len(latency) == record['count'] >= 0.98 * ticks
    answered = latency[np.isfinite(latency)]  # NaN: a tick the PLC did not answer in time
    assert np.all(answered > 0) and len(answered) >= 0.99 * record['count']
    assert len(setpoints) == len(answered)  # a setpoint per answer, none held over
    assert record['failed'] == record['count'] - len(answered)
    assert record['requests_per_tick'] == 2  # the example map: one write, one read
    assert record['median_s'] == pytest.approx(float(np.median(answered)), rel=1e-12)
    assert record['max_s'] == pytest.approx(float(answered.max()), rel=1e-12)
    gated = result.results['timing']['latency']['plc_io']
    limits = EvaluationSettings().latency_limits('plc_io')  # the defaults: the gate users get
    assert gated['max_median_s'] == limits.median_s == 0.005  # EvaluationSettings defaults
    assert gated['max_p99_s'] == limits.p99_s == 0.02
    for key in ('median_s', 'p99_s', 'max_s'):
        assert gated[key] == pytest.approx(record[key], abs=1e-6)  # the JSON rounds to 1e-6
    within = record['median_s'] <= 0.005 and record['p99_s'] <= 0.02 and \
        record['max_s'] <= 0.1 and record['failed'] == 0 and \
        record['skipped'] <= 0.01 * record['ticks']
    assert gated['within_limits'] is within
    notes = ' '.join(result.results['notes'])
    assert ('PLC I/O round trip' in notes) is (not within)
    # Offline, the bag's record gives the same gate (what `score` reads: load_bag's step).
    meta = {}
    _latency_records(bag, meta)
    offline, _reason = gate('plc_io', meta['latency']['plc_io'],
                            limits)
    assert {k: round(v, 6) if isinstance(v, float) else v for k, v in offline.items()} == gated
    assert bag._json('plc/status')['state'] == 'connected'
    print(f'PLC I/O round trip: median {record["median_s"] * 1000:.3f} ms, p99 '
          f'{record["p99_s"] * 1000:.3f} ms, max {record["max_s"] * 1000:.3f} ms, '
          f'{record["failed"]} unanswered; tick gate '
          f'{result.results["timing"]["late_share"]:.2%} late, worst '
          f'{result.results["timing"]["lateness_max_s"] * 1000:.1f} ms')
    # export-csv of the real-time PLC bag scores back (issue 27: before, exit 2, "DateTime
    # ... is not after the previous record", and "100.026Hz" in the name): the tick grid, and
    # the sine's figures as the bag's to the file's resolution.
    from kaplan_fcr_ros.bag.tso_csv import export_bag
    from kaplan_fcr_ros.cli import main as cli_main
    import json
    csv = export_bag(result.bag, tmp_path / 'csv')
    assert '_100Hz_' in csv.name
    js = tmp_path / 'csv.json'
    assert cli_main(['score', str(csv), '--capacity', str(result.results['capacity_mw']),
                     '--json', str(js)]) in (0, 3)
    (from_csv,) = json.loads(js.read_text())
    assert from_csv['sine'], from_csv['notes']
    (row,) = from_csv['sine']
    if result.results.get('sine'):  # absent when the live gates found the run not evaluable
        (bag_row,) = result.results['sine']
        assert row['phase_deg'] == pytest.approx(bag_row['phase_deg'], abs=1.0)
        assert row['amplitude_mw'] == pytest.approx(bag_row['amplitude_mw'], abs=0.02)
    if not (within and result.results['timing']['within_limits']):
        pytest.skip('the machine did not keep real time (tick or I/O gate, figures above): '
                    'the verdict is not comparable')
    # The soft PLC runs the model's FCR-N PI-droop: the sine's gain and phase agree with the
    # built-in governor in-process. The PLC adds up to a scan (10 ms) and the round trip of
    # delay; a real-time bag pairs the samples by index, so the plant's own start offset adds
    # to it: at a 5 s period each 10 ms is 0.72 degrees, so 4 degrees allow about 55 ms.
    # In-process with the built-in governor, fcr-n-sine:5 at 0.75 / 4 % gives amplitude
    # 0.456 MW, phase 138.1 degrees, normalised gain 0.0723, linearity 0.219: a pass.
    assert result.results['evaluable'], result.results['notes']
    (reference,) = simulate([request], progress=False)
    expected = score_run(reference.t, reference.signals, reference.metadata).to_dict()
    (live,), (ref,) = result.results['sine'], expected['sine']
    print(f'phase {live["phase_deg"]:.2f} deg (in-process {ref["phase_deg"]:.2f}), amplitude '
          f'{live["amplitude_mw"]:.4f} MW ({ref["amplitude_mw"]:.4f}), linearity '
          f'{live["linearity"]:.3f} ({ref["linearity"]:.3f})')
    assert live['phase_deg'] == pytest.approx(ref['phase_deg'], abs=4.0)
    for key in ('amplitude_mw', 'gain_normalized'):
        assert live[key] == pytest.approx(ref[key], rel=0.05), key
    assert live['linearity'] == pytest.approx(ref['linearity'], abs=0.1)
    assert result.results['passed'] is expected['passed'] is True


def test_a_plc_with_field_layout_runs_through_the_bridge(tmp_path):
    # Issue 24: a PLC keeping the frequency as uint32 mHz (low word first), a control word
    # with the remote request and a watchdog bit, a status word with remote confirmed and
    # the performance modes, a tick echo, a 1-based map of at most 8 registers a request.
    # Before, such a map was refused (no 32-bit integers, no bits, no handshake).
    plc = SoftPlcProcess(FIELD)
    try:
        result = _plc_launch(tmp_path, plc, 'plc_field', 69, 5, regmap=FIELD)
        assert result.returncode == 0, result.message
        assert result.complete
        bag = read_bag(result.bag)
        # the handshake: remote asked for and confirmed before the set-up; released after
        from kaplan_fcr_ros.plc.link import PlcLink
        from kaplan_fcr_ros.plc.regmap import load_map
        regmap = load_map(FIELD)
        status = regmap.signals['status']
        link = PlcLink(regmap, '127.0.0.1', plc.port)
        link.connect()
        word = link.client.read(status.function, status.address, 1)[0]
        link.client.close()
    finally:
        plc.stop()
    assert bag._json('plc/status')['state'] == 'connected'
    assert word & 1 == 0  # status bit 0 (remote) off: the bench released the PLC at the end
    record = bag._json('plc/io_timing')
    assert record['requests_per_tick'] == 2 and record['ticks'] == 500
    # the tick echo: each setpoint paired with the tick the PLC's scan computed it from
    # (its scan delay in the latency), never a later one than the bridge had sent
    governor = result.results['timing']['governor']
    assert governor['pairing'] == 'tick id', governor
    echo = np.array(bag._json('plant/timing')['echo'])
    assert len(echo) == governor['setpoints'] and np.all(np.diff(echo) >= 0)
    assert echo[-1] <= record['ticks'] - 1
    # the performance modes read back from the status word, one sample per tick
    _t, up = bag.series('governor/performance_mode_up')
    _t, down = bag.series('governor/performance_mode_down')
    assert len(up) == len(down) >= record['count'] and not up.any() and not down.any()
    # the unit started at the operating point and followed the PLC's setpoints
    assert result.results['setpoints']['within_limits'] is True, result.results['notes']


def test_killing_the_soft_plc_fails_the_run_within_the_limit(tmp_path, soft_plc):
    request = make_request('fcr-n-sine:20', 0.75, 0.04, stop_s=40)
    killed = {}

    def kill_after_ticks():
        log = Path(str(tmp_path / 'plc_kill') + '_logs') / 'plc_bridge.log'
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and 'first exchange at tick' in log.read_text():
                break
            time.sleep(0.1)
        time.sleep(2.0)  # 200 ticks into the run
        soft_plc.proc.send_signal(signal.SIGKILL)
        killed['at'] = time.monotonic()

    killer = threading.Thread(target=kill_after_ticks, daemon=True)
    killer.start()
    result = launch(request, mode='realtime', layout='multi', governor='modbus',
                    plc_map=EXAMPLE, plc_port=soft_plc.port, plc_timeout_s=1.0,
                    namespace='plc_kill', domain_id=domain(69), out=tmp_path,
                    bag_name='plc_kill', claim_wait_s=claim_wait(), progress=False)
    ended = time.monotonic()
    killer.join(5)
    assert 'at' in killed
    after = ended - killed['at']
    assert result.returncode == 1 and not result.complete
    # Detected after the 1 s limit of silence (the bridge says how long it was: the next
    # tick after the limit, so 1 s and a tick or a late tick more). The limit is also the
    # heartbeat's: at 0.5 s a soft PLC starved of CPU by the rest of the suite once stopped
    # its scan for 0.51 s before the kill (CI). The launcher then lets
    # the recorder take the reports, closes the bag and stops the nodes (seconds on a busy
    # machine: 3.9 to 8.5 s seen under load averages of 14 to 24; the process teardown).
    found = re.match(rf'plc_bridge: PLC 127.0.0.1:{soft_plc.port} \(unit 1\): no answer for '
                     r'([0-9.]+) s \(limit 1 s; last good exchange at tick (\d+);',
                     result.message)
    assert found, result.message
    assert 1.0 <= float(found.group(1)) < 1.5  # printed to 10 ms
    assert after < 15.0, (after, result.message)
    bag = read_bag(result.bag)
    status = bag._json('plc/status')
    assert status['state'] == 'failed' and 'no answer for' in status['reason']
    record = bag._json('plc/io_timing')
    assert record['failed'] >= 1 and 100 <= record['count'] - record['failed'] < 4000
    print(f'kill to launch end: {after:.2f} s; {result.message}')


class FaultyPlcProcess(SoftPlcProcess):
    """test/governors/slow_plc.py with a fault, on a free loopback port."""

    def __init__(self, fault, arg):
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, str(ROOT / 'test' / 'governors' / 'slow_plc.py'), str(self.port),
             fault, str(arg)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        line = self.proc.stdout.readline()
        assert line.startswith('soft PLC: ') and f'127.0.0.1:{self.port}' in line, line


def _plc_launch(tmp_path, plc, ns, offset, stop_s, regmap=EXAMPLE):
    request = make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=stop_s)
    return launch(request, mode='realtime', governor='modbus', plc_map=regmap,
                  plc_port=plc.port, plc_timeout_s=3.0, namespace=ns,
                  domain_id=domain(offset), out=tmp_path, claim_wait_s=claim_wait(),
                  progress=False, plc_limits={'plc_io_max_median_s': 0.05,
                                              'plc_io_max_p99_s': 0.1, 'plc_io_max_s': 0.5,
                                              'plc_io_max_failed': 14})


def test_a_plc_slower_than_the_ticks_is_skipped_over_never_queued_and_named(tmp_path):
    # Issue 27: a PLC answering every second setpoint read after 17 ms (I/O median and p99
    # inside the gate, mean exchange over one 10 ms tick). Before: the bridge answered every
    # queued frequency in turn, the frequency the PLC worked on was 2.7 s old after 40 s,
    # latency "paired by arrival order" said 5.4 ms, and nothing was noted. Now the bridge
    # exchanges for the newest tick only and echoes it: each setpoint's latency is that of
    # its own tick (at most a few ticks, measured here), and the ticks skipped are gated.
    plc = FaultyPlcProcess('slow', 17)
    try:
        result = _plc_launch(tmp_path, plc, 'plc_slow', 68, 10)
    finally:
        plc.stop()
    assert result.returncode == 0, result.message
    live = result.results
    record = read_bag(result.bag)._json('plc/io_timing')
    assert record['ticks'] == 1000 and record['skipped'] > 0.1 * 1000, record
    assert record['count'] + record['skipped'] == record['ticks']
    governor = live['timing']['governor']
    assert governor['pairing'] == 'tick id'
    # No backlog: the newest tick's frequency is at most one slow exchange (17 ms) plus a
    # few ticks of a loaded machine behind (before: 2.7 s by the end of a 40 s run).
    assert governor['latency_max_s'] < 0.1, governor
    gated = live['timing']['latency']['plc_io']
    assert gated['skipped'] == record['skipped'] and gated['max_skipped_share'] == 0.01
    assert gated['within_limits'] is False and live['evaluable'] is False
    assert f'{record["skipped"]} of 1000 ticks skipped' in ' '.join(live['notes'])


@pytest.mark.parametrize('fault,arg,words', [
    ('serve5', 3, 'plc_bridge published'),  # issue 27: outside 0..1 pu from 3 s
    ('zero', 0, 'plc_bridge did not start at the operating point'),  # issue 24
])
def test_a_plc_serving_5_pu_or_0_until_the_frequency_moves_is_named(tmp_path, fault, arg,
                                                                     words):
    # Before: a PLC serving 5.0 pu for 850 ticks got no note (the servo's end stop hid it),
    # and one whose setpoint register held 0.0 started the plant with the guide vanes closed
    # (0.005 MW against 37 MW) and ended FAIL on linearity 9.5, exit 0.
    plc = FaultyPlcProcess(fault, arg)
    try:
        result = _plc_launch(tmp_path, plc, f'plc_{fault}', 69, 5)
    finally:
        plc.stop()
    assert result.returncode == 0, result.message
    live = result.results
    assert live['evaluable'] is False and live['setpoints']['within_limits'] is False
    note = ' '.join(live['notes'])
    assert words in note, note
    if fault == 'serve5':
        start = live['setpoints']['range']['first_outside_tick']
        assert 'outside 0..1 pu, the first 5 pu' in note
        # 3 s after the sine first moved 0.01 Hz (0.16 s in), give or take a loaded machine.
        # The index counts the bridge's setpoints, one per exchange: the ticks it skipped
        # before (a loaded machine; CI saw 280 with some skipped) are not in it.
        skipped = read_bag(result.bag)._json('plc/io_timing')['skipped']
        assert 300 - skipped <= start <= 360, (start, skipped)
    gv = read_bag(result.bag).series('plant/gv_position')[1]
    assert gv[0] == pytest.approx(0.75, abs=1e-12)  # the plant started at the operating point
    from kaplan_fcr_ros.cli import main as cli_main
    js = tmp_path / 'score.json'
    assert cli_main(['score', str(result.bag), '--json', str(js)]) == 3
    import json
    (offline,) = json.loads(js.read_text())
    assert offline['setpoints'] == live['setpoints']
