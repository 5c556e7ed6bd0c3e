"""
Issue 16, item 6: a failed injector is named with its state, never with an empty reason.

The attack (issue 16): a SIGSTOPped injector in stepped mode was reported ``launch failed:
fcr_injector failed: `` (the reason was the tail of its log, empty). The launcher's message
(ros/supervision.injector_failed) is checked here on real processes, without a graph: one
stopped with SIGSTOP, one killed, one that exited with code 1 after writing its log.
"""

import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from kaplan_fcr_ros.ros.supervision import injector_failed as _injector_failed


def _sleeper():
    return subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])


def _wait_state(proc, letter):
    for _ in range(200):
        stat = open(f'/proc/{proc.pid}/stat').read()
        if stat[stat.rindex(')') + 2:].split()[0] == letter:
            return
        time.sleep(0.01)


def test_a_stopped_injector_is_named_as_stopped(tmp_path):
    proc = _sleeper()
    try:
        proc.send_signal(signal.SIGSTOP)
        _wait_state(proc, 'T')
        text = _injector_failed(proc, tmp_path)
        assert text == (f'fcr_injector failed: fcr_injector (pid {proc.pid}) is stopped '
                        f'(SIGSTOP?); its log {tmp_path / "fcr_injector.log"} is empty')
    finally:
        proc.kill()
        proc.wait()


def test_a_killed_or_failed_injector_says_how(tmp_path):
    proc = _sleeper()
    proc.kill()
    proc.wait()
    assert _injector_failed(proc, tmp_path).startswith(
        f'fcr_injector failed: fcr_injector (pid {proc.pid}) was killed by SIGKILL; its log ')
    (tmp_path / 'fcr_injector.log').write_text('start\nwatchdog: plant silent for 5 s\n')
    proc = subprocess.Popen([sys.executable, '-c', 'raise SystemExit(1)'])
    proc.wait()
    assert _injector_failed(proc, tmp_path) == (
        f'fcr_injector failed: fcr_injector (pid {proc.pid}) exited with code 1; its log '
        'ends: start\nwatchdog: plant silent for 5 s')


class _Watch:
    """The launcher's watch of run/status, here one that never hears the run end."""
    status = {'state': 'running', 'ticks': 500}

    def spin(self, timeout_s):
        time.sleep(timeout_s)

    def failed_reason(self):
        return None


def test_a_recorder_never_told_the_run_ended_is_named_not_waited_for(tmp_path, monkeypatch):
    # Issue 15, item 5 (seen in the suite under load): the injector ended well (exit 0) but
    # its final "done" never reached the recorder, which went on beating (its heartbeat file
    # touched after each flush) with the bag open; the supervision waited without end. Now the
    # recorder gets its own results wait plus the hang limit, then the run fails naming it.
    from kaplan_fcr_ros.ros import supervision as launcher  # (its supervision, since issue 23)
    monkeypatch.setattr(launcher, 'RECORDER_RESULTS_TIMEOUT_S', 1.0)
    injector = subprocess.Popen([sys.executable, '-c', 'pass'])
    injector.wait()
    recorder = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
    beat = tmp_path / f'{launcher.RECORDER}.heartbeat'
    beating = threading.Event()

    def beat_on():  # the recorder's flushes: the hang guard alone never fires
        while not beating.wait(0.1):
            beat.touch()
    beat.touch()
    threading.Thread(target=beat_on, daemon=True).start()
    try:
        children = {launcher.INJECTOR: (injector, None), launcher.RECORDER: (recorder, None)}
        started = time.monotonic()
        code, reason = launcher.supervise(children, type('S', (), {'requested': False})(),
                                          tmp_path, _Watch(), hang_limit_s=1.0)
        elapsed = time.monotonic() - started
    finally:
        beating.set()
        recorder.kill()
        recorder.wait()
    assert code == 1
    assert reason.startswith(f'mcap_recorder (pid {recorder.pid}) did not close the bag within '
                             '2 s of fcr_injector ending (exit 0)'), reason
    assert 2.0 <= elapsed < 12  # 1 + 1 s, then the recorder is asked to close (SIGINT ends it)


def test_a_silent_plc_is_named_by_its_bridge_before_the_injectors_watchdog():
    # With --plc-timeout 1 and the governor timeout at its 1 s default, the two watchdogs
    # raced and the injector's plainer "plc_bridge published nothing" won once in CI. The
    # default governor timeout with a bridge is twice the bridge's limit (at least 1 s);
    # one given is kept as given.
    from types import SimpleNamespace
    from kaplan_fcr_ros.core.contract import GOVERNOR_TIMEOUT_S
    from kaplan_fcr_ros.ros.launcher import governor_timeout
    assert GOVERNOR_TIMEOUT_S == 1.0
    assert governor_timeout(None) == 1.0
    assert governor_timeout(None, SimpleNamespace(timeout_s=1.0)) == 2.0
    assert governor_timeout(None, SimpleNamespace(timeout_s=0.2)) == 1.0
    assert governor_timeout(0.5, SimpleNamespace(timeout_s=1.0)) == 0.5


def test_launch_options_are_checked_once_naming_option_value_and_expectation():
    # launch()'s keyword arguments become one LaunchOptions (issue 23), checked when made.
    import pytest
    from kaplan_fcr_ros.ros.launcher import LaunchOptions, launch
    from kaplan_fcr_ros.sim import make_request
    for option, value, text in (('mode', 'fast', "--mode 'fast': expected stepped or realtime"),
                                ('layout', 'two', "--layout 'two': expected single or multi"),
                                ('governor', 'pid', "--governor 'pid': expected builtin, "
                                                    "external or modbus"),
                                ('domain_id', 233, '--domain-id 233: expected 0 to 232')):
        with pytest.raises(ValueError, match=re.escape(text)):
            LaunchOptions(**{option: value})
        with pytest.raises(ValueError, match=re.escape(text)):
            launch(make_request('fcr-n-step', stop_s=1), **{option: value})
    assert LaunchOptions(governor='modbus').graph_governor == 'external'
    assert LaunchOptions().graph_governor == 'builtin'


@pytest.mark.parametrize('value', ['0', '-1', 'abc', '61', 'nan'])
def test_a_claim_wait_out_of_range_is_refused_naming_the_variable(value):
    # KFR_CLAIM_WAIT_S (docs/ros_graph.md): the documented setting that replaced the suite's
    # own knob; a value that is no wait is refused, naming it.
    from kaplan_fcr_ros.errors import InputError
    from kaplan_fcr_ros.ros.launcher import claim_wait_default
    with pytest.raises(InputError, match=rf"KFR_CLAIM_WAIT_S='{value}': expected seconds"):
        claim_wait_default({'KFR_CLAIM_WAIT_S': value})
    assert claim_wait_default({}) == 2.0
    assert claim_wait_default({'KFR_CLAIM_WAIT_S': '0.3'}) == 0.3
    assert claim_wait_default({'KFR_TEST_CLAIM_WAIT_S': '0.5'}) == 0.5  # its name before
