"""Child processes that end with their parent (also when it is killed with SIGKILL), and
Ctrl-C that lets the file being written be finished."""

import contextlib
import functools
import gc
import multiprocessing
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1


def die_with_parent(sig=signal.SIGTERM, parent=None):
    """
    Ask the kernel to send ``sig`` to this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``, Linux; elsewhere nothing happens). With ``parent`` (the
    pid this process was started by), a parent already gone ends this process at once.
    Returns whether the request was made.
    """
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        done = libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        done = False
    if parent is not None and os.getppid() != parent:
        os.kill(os.getpid(), sig)
    return done



def stopped(pid):
    """True when the process ``pid`` is stopped (SIGSTOP, SIGTSTP; Linux ``/proc``)."""
    try:
        with open(f'/proc/{pid}/stat') as fh:
            stat = fh.read()
    except OSError:
        return False
    return stat[stat.rindex(')') + 2:].split()[:1] == ['T']


def _quiet_worker(parent):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(signal.SIGTERM, parent)


#: The jobs of the running forked_map: forked workers find them here (shared, not copied).
_JOBS = ()


def _run_job(fn, i):
    return fn(_JOBS[i])


def forked_map(fn, jobs, workers=2):
    """
    Yield ``fn(job)`` for each of ``jobs`` in order, computed by ``workers`` forked processes
    (they share the parent's memory: the jobs are not pickled, only ``fn``, a module-level
    function, by name) or, where the platform does not fork or ``workers`` is 1, in this
    process.

    Ctrl-C (SIGINT to the process group, as a terminal sends it) reaches only the parent: the
    workers ignore it and finish the task they are on, no new task begins, and then
    KeyboardInterrupt is raised here. Every file a task writes is therefore whole. The workers
    are forked with SIGINT blocked, so that a Ctrl-C arriving during the fork is neither taken
    by a worker nor lost in the parent (Python's at-fork hooks swallow an exception raised in
    them). The workers end with the parent, also when it is killed.
    """
    global _JOBS
    jobs = list(jobs)
    if workers <= 1 or len(jobs) <= 1 or 'fork' not in multiprocessing.get_all_start_methods():
        for job in jobs:
            yield fn(job)
        return
    _JOBS = jobs
    # The workers' garbage collector need not walk the parent's objects (a programme's results:
    # some 10^5 of them, walked again at each full collection while a figure is drawn, a
    # quarter of its time): what exists now is moved out of its reach, in the workers too.
    gc.freeze()
    pool = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context(
        'fork'), initializer=_quiet_worker, initargs=(os.getpid(),))
    try:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:  # with fork, the first task forks every worker
            results = pool.map(functools.partial(_run_job, fn), range(len(jobs)))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)  # a held Ctrl-C is raised here
        yield from results
    except BaseException:  # Ctrl-C, or the caller stopped early: running tasks finish
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        _JOBS = ()
        gc.unfreeze()
    pool.shutdown()


@contextlib.contextmanager
def interrupt_deferred():
    """
    Hold a Ctrl-C (SIGINT) that arrives inside the block until the block is done, then raise
    KeyboardInterrupt; a second Ctrl-C raises at once. Only in the main thread and when Python's
    own SIGINT handler is installed; elsewhere the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    held = []

    def hold(_sig, _frame):
        if held:
            raise KeyboardInterrupt
        held.append(True)
    signal.signal(signal.SIGINT, hold)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt
