"""Child processes that end with their parent, also when the parent is killed (SIGKILL)."""

import os
import signal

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
