"""
Issue 15, item 5: a verdict always. The launcher's supervisor shares no loop with the run, so
a stopped injector (whose own watchdog then cannot fire) still ends the run within the
watchdog plus a short grace, named; and two graphs on distinct domains run at once, each to
its verdict. Domain offsets 80 and 81 (test_ros_governors.py uses 80 one test at a time, a
namespace each).
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import claim_env, claim_wait, domain_base

from kaplan_fcr_ros.ros.launcher import HANG_GRACE_S, HangGuard, launch
from kaplan_fcr_ros.sim import make_request

ROOT = Path(__file__).resolve().parent.parent
BASE_DOMAIN = domain_base()
D1, D2 = BASE_DOMAIN + 80, BASE_DOMAIN + 81
#: Rounds of two graphs at once (the closing check of issue 15 runs 20; the suite one per
#: layout since issue 22, two before).
TWO_GRAPH_ROUNDS = int(os.environ.get('KFR_TEST_TWO_GRAPH_ROUNDS', '1'))


def test_the_hang_guard_names_the_part_that_stopped_once_past_its_limit():
    beat = [100.0]
    called = []
    guard = HangGuard({'fcr_injector (pid 1)': lambda: beat[0], 'idle part': lambda: None},
                      5.0 + HANG_GRACE_S, called.append)
    assert guard.check(now=100.0 + 5.0 + HANG_GRACE_S) is None  # at the limit: still alive
    reason = guard.check(now=100.0 + 9.0)
    assert reason == ('supervisor: fcr_injector (pid 1) stopped: no sign of life for 9.0 s '
                      f'(limit: watchdog + {HANG_GRACE_S:g} s); the run is ended without its '
                      'final result')
    beat[0] = time.monotonic() - 60.0  # the thread sees it within its 0.2 s period
    guard.start()
    guard.thread.join(timeout=2.0)
    assert called and called[0].startswith('supervisor: fcr_injector (pid 1) stopped')


def _pids_of(text, module):
    out = subprocess.run(['ps', '-ww', '-eo', 'pid=,args='], capture_output=True,
                         text=True).stdout
    return [int(line.split()[0]) for line in out.splitlines()
            if text in line and module in line]


def _stop_node_mid_run(tmp_path, node, module, ns, test_args):
    """`kaplan-fcr launch TEST --layout multi --watchdog 2`, ``node`` SIGSTOPped 3 s into
    its run: ``(returncode, stderr, seconds from the stop to the verdict, pid)``."""
    out = tmp_path / ns
    env = dict(os.environ, ROS_DOMAIN_ID=str(D1), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               **claim_env())
    proc = subprocess.Popen(
        [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', *test_args, '--layout',
         'multi', '--watchdog', '2', '--domain-id', str(D1), '--namespace', ns, '--out',
         str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=ROOT)
    pids = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not pids:
            logs = list(out.glob('*_logs'))
            if logs and (logs[0] / f'{node}.heartbeat').exists():
                time.sleep(3.0)  # the run is under way
                pids = _pids_of(str(logs[0]), module)
            time.sleep(0.2)
        assert pids, 'the run did not start'
        stopped_at = time.monotonic()
        os.kill(pids[0], signal.SIGSTOP)
        _stdout, stderr = proc.communicate(timeout=60)
        return proc.returncode, stderr, time.monotonic() - stopped_at, pids[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.parametrize('node,module', [('fcr_injector', 'kaplan_fcr_ros.ros.injector'),
                                         ('mcap_recorder', 'kaplan_fcr_ros.ros.recorder')])
def test_a_stopped_injector_or_recorder_ends_the_run_within_watchdog_and_grace_named(
        tmp_path, node, module):
    # Before: a stopped injector takes its own watchdog with it, and a stopped recorder
    # leaves the launcher waiting for its bag once the run is over: either way the launcher
    # waited for ever (the CI hang of issue 15: no verdict, no progress). Watchdog 2 s: the
    # verdict is due 5 s after the stop; 30 s allowed for a loaded machine.
    code, stderr, took, pid = _stop_node_mid_run(
        tmp_path, node, module, f'g_hang_{node}',
        ['fcr-n-sine:10', '--load', '0.75', '--stop', '40'])
    assert code == 3
    assert took < 30.0
    failure = stderr[stderr.index('launch failed:'):]
    assert failure.startswith(f'launch failed: supervisor: {node} (pid {pid}) stopped: no '
                              'sign of life for'), failure
    assert f'{node} (pid {pid}) is stopped' in failure  # the process state


@pytest.mark.parametrize('layout', ['single', 'multi'])
def test_two_graphs_on_distinct_domains_run_at_once_each_to_its_verdict(tmp_path, layout):
    # The CI stall of issue 15 happened beside a second graph; each round runs two graphs at
    # once: `kaplan-fcr launch` (built-in governor) in a process of its own on one domain,
    # and launch() with an external per-message governor (the stalled run's kind) on another.
    request = make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=25)
    for round_ in range(TWO_GRAPH_ROUNDS):
        env = dict(os.environ, ROS_DOMAIN_ID=str(D2), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        ns_ext, ns_cli = f'two_{layout}_{round_}_ext', f'two_{layout}_{round_}_cli'
        governor = subprocess.Popen([sys.executable, str(ROOT / 'examples' /
                                                         'simple_governor.py'),
                                     '--ros-args', '-r', f'__ns:=/{ns_ext}'], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        other = subprocess.Popen(
            [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', 'fcr-n-sine:10', '--load',
             '0.75', '--stop', '25', '--layout', layout, '--domain-id', str(D1),
             '--namespace', ns_cli, '--out', str(tmp_path / ns_cli)],
            env=dict(env, ROS_DOMAIN_ID=str(D1), **claim_env()), stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            result = launch(request, layout=layout, governor='external', namespace=ns_ext,
                            domain_id=D2, out=tmp_path / ns_ext, bag_name='bag',
                            claim_wait_s=claim_wait(), progress=False)
            stdout, stderr = other.communicate(timeout=120)
        finally:
            governor.send_signal(signal.SIGTERM)
            governor.wait(timeout=10)
            if other.poll() is None:
                other.kill()
                other.wait()
        assert result.returncode == 0 and result.complete, (round_, result.message)
        assert result.results['partial'] is False
        # its verdict: 0, or 3 for the 25 s cut of a sine that is not evaluable (2 stationary
        # periods needed), never a failed launch
        assert other.returncode in (0, 3) and 'launch failed' not in stderr, \
            (round_, stderr[-2000:])
        assert 'bag: ' in stdout
