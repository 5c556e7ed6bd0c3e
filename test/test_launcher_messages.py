"""
Issue 16, item 6: a failed injector is named with its state, never with an empty reason.

The attack (issue 16): a SIGSTOPped injector in stepped mode was reported ``launch failed:
fcr_injector failed: `` (the reason was the tail of its log, empty). The launcher's message
(ros/launcher._injector_failed) is checked here on real processes, without a graph: one
stopped with SIGSTOP, one killed, one that exited with code 1 after writing its log.
"""

import signal
import subprocess
import sys
import time

from kaplan_fcr_ros.ros.launcher import _injector_failed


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
