"""
The launcher's supervision of a run in separate processes (the multi layout): whose failure
comes first (a node process that exits, the injector's verdict, a part that stopped showing
life), the state and log of the process it names, and the orderly end of every process.
:class:`HangGuard` also watches the single layout's shared executor from a thread.
"""

import signal
import subprocess
import time
from pathlib import Path

from ..topics import INJECTOR, RECORDER

#: How long past the watchdog a loop may be silent before the launcher's supervisor, which
#: does not share it, ends the run (s).
HANG_GRACE_S = 3.0


class HangGuard:
    """
    The launcher's supervisor: a thread that shares no executor with the run. ``beats`` maps
    a part's name to a function giving when it last showed life (``time.monotonic()``); when
    one is older than ``limit_s``, ``on_hang(reason)`` is called once, from the thread, with a
    reason naming the part and for how long it stopped.
    """

    def __init__(self, beats, limit_s, on_hang, period_s=0.2):
        import threading
        self.beats, self.limit_s, self.on_hang = beats, limit_s, on_hang
        self.period_s = period_s
        self.reason = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name='kfr-hang-guard', daemon=True)

    def start(self):
        self.thread.start()
        return self

    def stop(self):
        self._stop.set()

    def check(self, now=None):
        """The reason of a hang, or None (also what the thread calls)."""
        now = time.monotonic() if now is None else now
        for name, beat in self.beats.items():
            last = beat()
            if last is not None and now - last > self.limit_s:
                return (f'supervisor: {name} stopped: no sign of life for {now - last:.1f} s '
                        f'(limit: watchdog + {HANG_GRACE_S:g} s); the run is ended without '
                        'its final result')
        return None

    def _run(self):
        while not self._stop.wait(self.period_s):
            reason = self.check()
            if reason:
                self.reason = reason
                self.on_hang(reason)
                return


def log_tail(path, lines=5):
    try:
        text = Path(path).read_text().strip().splitlines()
    except OSError:
        return ''
    return '\n'.join(text[-lines:])


def exit_text(code):
    if code is not None and code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


def process_state(pid):
    """'stopped' / 'zombie' / ... for a process, from /proc (None when unknown)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    state = stat[stat.rindex(')') + 2:].split()[0]
    return {'T': 'stopped (SIGSTOP?)', 't': 'stopped by a debugger', 'Z': 'a zombie (it died)',
            'D': 'blocked in I/O'}.get(state)


def injector_failed(proc, logs):
    """Why the injector failed, never empty: its state (stopped, a zombie) or how it exited,
    then its log's last lines (or that its log is empty)."""
    code = proc.poll()
    state = process_state(proc.pid) if code is None else None
    how = f'is {state}' if state else exit_text(code) if code is not None else 'failed'
    tail = log_tail(logs / 'fcr_injector.log', 3)
    return (f'fcr_injector failed: fcr_injector (pid {proc.pid}) {how}; '
            + (f'its log ends: {tail}' if tail else f'its log {logs / "fcr_injector.log"} is '
               'empty'))


def blame(reason, children):
    """Add the process state of the nodes a failure names (a stopped plant says so)."""
    notes = []
    for name, (proc, _out) in children.items():
        if name in reason:
            state = process_state(proc.pid) if proc.poll() is None else None
            if state:
                notes.append(f'{name} (pid {proc.pid}) is {state}')
    return reason + (' [' + '; '.join(notes) + ']' if notes else '')


def beat_of(path):
    """When the file at ``path`` was last touched, on the monotonic clock (None until it
    exists: the injector creates it once it supervises the run)."""
    try:
        age = time.time() - path.stat().st_mtime
    except OSError:
        return None
    return time.monotonic() - max(0.0, age)


#: The recorder's own wait for the evaluator's final result after the run ended (its
#: ``results_timeout_s`` default, ros/recorder.py).
RECORDER_RESULTS_TIMEOUT_S = 10.0


def supervise(children, stop, logs, watch, hang_limit_s=None, bridge=None):
    """
    Wait for the run; the first failure is blamed: a node process that exits during the
    run, or the injector's watchdog / isolation verdict on ``run/status`` (naming the node it
    waited for), before the recorder that closes the bag after either.
    """
    recorder = children[RECORDER][0]
    injector = children[INJECTOR][0]
    failure = None
    # The injector's supervision (its watchdog) runs in its own process: when that process
    # stops, nothing of the run notices it but this loop (the injector touches the file).
    # The recorder's likewise: a recorder that stops leaves the launcher waiting for its bag
    # once the injector is done.
    beats = {f'{name} (pid {children[name][0].pid})':
             (lambda n=name: beat_of(logs / f'{n}.heartbeat')
              if children[n][0].poll() is None else None)
             for name in (INJECTOR, RECORDER)}
    guard = HangGuard(beats, hang_limit_s or 1e9, lambda _reason: None)
    # Once the injector has ended well, the recorder closes the bag when its "done" status
    # arrives (and the final result, within its results_timeout_s): give it that and the hang
    # limit, then name it. A recorder still beating but never told the run ended would
    # otherwise be waited for without end (seen under load: a lost final status).
    injector_ended = None
    recorder_limit_s = RECORDER_RESULTS_TIMEOUT_S + (hang_limit_s or HANG_GRACE_S)
    while failure is None:
        watch.spin(0.05)
        hung = guard.check()
        if hung:
            failure = blame(hung, children)
            break
        if injector_ended is None and injector.poll() == 0:
            injector_ended = time.monotonic()
        if injector_ended is not None and recorder.poll() is None and \
                time.monotonic() - injector_ended > recorder_limit_s:
            failure = (f'mcap_recorder (pid {recorder.pid}) did not close the bag within '
                       f'{recorder_limit_s:.0f} s of fcr_injector ending (exit 0): the run\'s '
                       'final status never reached it; the bag holds what was recorded')
            break
        if stop.requested:
            close_recorder(recorder)
            return 130, 'interrupted'
        reason = (bridge.failure() if bridge is not None else None) or watch.failed_reason()
        if reason:
            failure = blame(reason, children)
            break
        if recorder.poll() is not None:
            break
        for name, (proc, _out) in children.items():
            code = proc.poll()
            if code is None or name == RECORDER or (name == INJECTOR and code == 0):
                continue
            if name == INJECTOR:
                failure = watch.failed_reason() or injector_failed(proc, logs)
            else:
                log = logs / f'{name}.log'
                failure = (f'{name} (pid {proc.pid}) {exit_text(code)} during the run; its '
                           f'log ({log}):\n{log_tail(log)}')
            break
    if failure is not None:
        if bridge is not None and bridge.failure():
            bridge.settle(watch.spin)
        close_recorder(recorder)
        return 1, failure
    # The recorder closed the bag: a finished run, or one the injector failed (its status
    # may still be on its way) or a recorder that failed on its own.
    deadline = time.monotonic() + 5
    while injector.poll() is None and time.monotonic() < deadline:
        watch.spin(0.05)
    for _ in range(10):
        if watch.status and watch.status.get('state') in ('done', 'failed'):
            break
        watch.spin(0.05)
    reason = watch.failed_reason()
    if reason:
        return 1, blame(reason, children)
    if injector.returncode not in (0, None):
        return 1, injector_failed(injector, logs)
    if recorder.returncode not in (0, None):
        return 1, (f'mcap_recorder {exit_text(recorder.returncode)}: '
                   + log_tail(logs / 'mcap_recorder.log'))
    return 0, ''


def close_recorder(recorder):
    if recorder.poll() is None:
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(timeout=10)
        except subprocess.TimeoutExpired:
            recorder.kill()


def stop_all(children):
    for name, (proc, _out) in children.items():
        if proc.stdin is not None and not proc.stdin.closed:
            try:
                proc.stdin.close()  # one still waiting for "go" ends (common.wait_for_go)
            except OSError:
                pass
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.send_signal(signal.SIGCONT)  # a stopped node gets the SIGTERM too
    deadline = time.monotonic() + 5
    for name, (proc, out) in children.items():
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        out.close()


__all__ = ['HANG_GRACE_S', 'HangGuard', 'blame', 'close_recorder', 'injector_failed',
           'stop_all', 'supervise']
