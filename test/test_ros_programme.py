"""
``prequal`` against the governor under test (issue 24 item 1): a programme run on the node
graph, one launch after another against one governor, each handed its operating point, with
an estimate, progress, the bags kept, ``--resume`` after an interruption, and one results
document naming the device under test.

Domain offsets 82 (a governor node in stepped mode) and 83 (a soft PLC in real time), one
namespace each; signals cut with ``--stop`` (the assertions are on the programme's handling,
not on verdicts: each run's scoring is the one test_ros_governors holds to ``score``).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import claim_env, domain_base
from test_ros_plc import SoftPlcProcess

ROOT = Path(__file__).resolve().parent.parent
PRODUCT = ROOT / 'test' / 'governors' / 'product_governor.py'
EXAMPLE_MAP = ROOT / 'config' / 'plc' / 'example_map.yaml'
BASE_DOMAIN = domain_base()

PROGRAMME = """name: vendor
tests:
  - {id: 1-2, test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [10, 15]}
  - {id: 3, test: fcr-d-up-ramp, initial_gv: 0.5, droop: 0.04}
"""


def _env(domain_id):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', **claim_env())


def _prequal(args, domain_id, **kw):
    return subprocess.Popen([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'prequal', *args,
                             '--domain-id', str(domain_id)], env=_env(domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_prequal_runs_a_programme_against_a_governor_node_handed_each_operating_point(
        tmp_path):
    # Before: prequal had no --governor (exit 2, "unrecognized arguments"); a vendor scripted
    # 32 launches and scored the bags, whose report said "Origin: simulation", unit null.
    d = BASE_DOMAIN + 82
    programme = tmp_path / 'vendor.yaml'
    programme.write_text(PROGRAMME)
    out = tmp_path / 'out'
    governor = subprocess.Popen([sys.executable, str(PRODUCT), '--ros-args', '-r',
                                 '__ns:=/vend'], env=_env(d), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    try:
        proc = _prequal(['--governor', 'external', '--namespace', 'vend', '--programme',
                         str(programme), '--stop', '35', '--out', str(out)], d)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        governor.terminate()
        governor.wait(10)
    # Every signal cut at 35 s: nothing is evaluable (a dry run), so exit 3, and every run
    # recorded whole.
    assert proc.returncode == 3, stderr
    # (each test after the default 20 s settle phase of a governor under test)
    assert 'prequal vendor on the graph (external governor, stepped single): 3 runs, ' \
        '105 s of test signal, each after a 20 s settle phase; expected wall time about' \
        in stderr
    for i, name in enumerate(['1-2_fcr-n-sine_10', '1-2_fcr-n-sine_15', '3_fcr-d-up-ramp']):
        assert f'[{i + 1}/3] {name}: ' in stderr
        assert (out / 'bags' / name / 'metadata.yaml').exists(), name
    document = json.loads((out / 'results.json').read_text())
    assert [t['id'] for t in document['tests']] == ['3', '1-2']  # the programme's ids
    assert document['device_under_test'] == {
        'governor': 'external', 'names': ['product_governor'], 'mode': 'stepped',
        'layout': 'single', 'namespace': 'vend'}
    for test in document['tests']:
        assert test['origin'] == 'governor under test, simulated plant'
        assert test['governor'] == {'kind': 'external', 'name': 'product_governor',
                                    'mode': 'stepped'}
    # Each run's operating point reached the governor: it started at Y0 0.75 for the sines,
    # 0.5 for the ramp (the start rule holds within 0.01 pu; a governor on the previous
    # run's Y0 would be 0.25 pu off).
    from kaplan_fcr_ros.core.recording import Recording
    for name, y0 in (('1-2_fcr-n-sine_10', 0.75), ('3_fcr-d-up-ramp', 0.5)):
        rec = Recording.from_file(out / 'bags' / name)
        start = rec.metadata['setpoints']['start']
        assert start['expected_pu'] == pytest.approx(y0, abs=1e-12)
        assert start['max_deviation_pu'] <= 0.01, (name, start)
    html = (out / 'report.html').read_text()
    assert 'Run on the node graph against governor node product_governor; on the node ' \
        'graph, stepped mode, single layout, namespace vend; against the simulated plant' \
        in html
    assert 'Device under test' in html


def test_a_real_time_programme_against_a_plc_interrupted_resumes_after_its_last_run(
        tmp_path):
    d = BASE_DOMAIN + 83
    programme = tmp_path / 'plc.yaml'
    programme.write_text('name: plc\ntests:\n  - {id: 1-2, test: fcr-n-sine, initial_gv: 0.75, '
                         'droop: 0.04, periods: [10, 15]}\n')
    out = tmp_path / 'out'
    plc = SoftPlcProcess()
    args = ['--governor', 'modbus', '--mode', 'realtime', '--map', str(EXAMPLE_MAP),
            '--plc-port', str(plc.port), '--plc-timeout', '3', '--namespace', 'pq_plc',
            '--programme', str(programme), '--stop', '5', '--settle', '2', '--out', str(out)]
    try:
        proc = _prequal(args, d)
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # SIGINT once the first run is done
            line = proc.stderr.readline()
            if not line:
                break  # it ended: the assertions below say how
            lines.append(line)
            if line.startswith('[1/2] 1-2_fcr-n-sine_10: ') and 'elapsed' not in line:
                break
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
        stderr = ''.join(lines) + stderr
        assert proc.returncode == 3, stderr
        assert 'continue with the same command and --resume' in stdout, stdout
        first = out / 'bags' / '1-2_fcr-n-sine_10'
        mcap = next(first.glob('*.mcap'))
        stamp = mcap.stat().st_mtime_ns
        proc = _prequal(args + ['--resume'], d)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        plc.stop()
    assert proc.returncode in (0, 3), stderr
    assert '2 runs, 10 s of test signal, each after a 2 s settle phase, 1 complete already ' \
        '(kept)' in stderr, stderr
    assert '[1/1] 1-2_fcr-n-sine_15: ' in stderr
    assert mcap.stat().st_mtime_ns == stamp  # the first run was not run again
    document = json.loads((out / 'results.json').read_text())
    (sines,) = document['tests']
    assert [Path(b).name for b in sines['bags']] == ['1-2_fcr-n-sine_10', '1-2_fcr-n-sine_15']
    device = document['device_under_test']
    assert device['governor'] == 'modbus' and device['mode'] == 'realtime'
    assert device['plc']['map'] == str(EXAMPLE_MAP.resolve()) and len(
        device['plc']['map_sha256']) == 64
    # A resume with another command is refused, naming what differs.
    proc = _prequal(args[:-6] + ['--stop', '6', '--settle', '2', '--out', str(out),
                                 '--resume'], d)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert 'holds runs of another programme or governor (stop_s differ' in stderr, stderr
