"""
Issue 7 item 3 on the real node graph: a failed or interrupted launch prints and writes
"incomplete" and exits 3, never a verdict from a partial result (domain offsets 60-64).
"""

import json
import os
import signal
import subprocess
import sys
import time

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.errors import EXIT_INCOMPLETE
from conftest import domain_base

BASE_DOMAIN = domain_base()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def domain(offset):
    assert 60 <= offset <= 64  # this file's block
    return BASE_DOMAIN + offset


def test_failed_launch_is_incomplete_and_exits_3(tmp_path, capfd):
    # No external governor comes: the run fails before the first tick (was exit 1).
    js = tmp_path / 'r.json'
    code = main(['launch', 'fcr-n-sine:10', '--governor', 'external', '--namespace', 'c_none',
                 '--domain-id', str(domain(60)), '--start-timeout', '2',
                 '--out', str(tmp_path / 'runs'), '--json', str(js)])
    assert code == EXIT_INCOMPLETE
    captured = capfd.readouterr()
    assert 'fcr-n-sine:10 (2025): incomplete' in captured.out
    assert 'launch failed' in captured.err
    (record,) = json.loads(js.read_text())
    assert record['status'] == 'incomplete' and record['passed'] is None
    assert any('gv_setpoint' in note for note in record['notes'])


def test_ctrl_c_during_a_launch_says_incomplete_and_exits_3(tmp_path):
    # The issue: after Ctrl-C the console and --json showed "fcr-d-up-ramp (2025): pass"
    # from a partial result (and the exit code was 130).
    out, js = tmp_path / 'runs', tmp_path / 'r.json'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', 'fcr-d-up-ramp', '--load',
         '0.45', '--namespace', 'c_int', '--domain-id', str(domain(61)), '--out', str(out),
         '--json', str(js)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=env)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not list(out.glob('ros_*/metadata.yaml')):
            time.sleep(0.3)
        time.sleep(4.0)  # well into the run: partial results have been published
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == EXIT_INCOMPLETE, stderr
    assert 'fcr-d-up-ramp (2025): incomplete' in stdout and ': pass' not in stdout
    (record,) = json.loads(js.read_text())
    assert record['status'] == 'incomplete' and record['passed'] is None
    (bag_dir,) = [p for p in out.glob('ros_*') if p.is_dir() and not p.name.endswith('_logs')]
    _t, power = read_bag(bag_dir).series('plant/power')
    assert len(power) > 100  # what was recorded is kept
