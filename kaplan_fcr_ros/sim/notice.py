"""
Say so when the compiled core is being compiled: on a machine's first use (a new install, a
changed kernel) numba compiles it before the first run, 20-60 s on a 2-core machine, and
afterwards loads it from its disk cache in about half a second. A run that waited that long in
silence looked hung.
"""

import contextlib
import sys
import threading
import time

#: Where numba's cache cannot be read, a first call still running after this long is taken to
#: be compiling (a cache load takes about 0.5 s, a few seconds on a loaded machine).
NOTICE_AFTER_S = 5.0


def cached(dispatcher):
    """
    Whether numba's disk cache holds code of ``dispatcher`` for its source as it is now (then
    its first call loads, not compiles); None when that cannot be told (numba's cache index is
    read through its internal ``_cache``, which a numba release may change).
    """
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - no cache (cache=False), or another numba layout
        return None


@contextlib.contextmanager
def compiling_notice(dispatcher, stream=None, after_s=None):
    """
    Around the first call of the numba ``dispatcher`` in this process: when its disk cache
    holds no code for it (:func:`cached`), say on ``stream`` (stderr) that the simulation core
    is compiling, and when the call returns how long that took. When the cache cannot be read,
    the same is said if the call is still running after ``after_s`` (default
    :data:`NOTICE_AFTER_S`; given, it is used whatever the cache holds). A dispatcher already
    loaded in this process (it has signatures), or one its cache holds, is called as it is.
    """
    if getattr(dispatcher, 'signatures', None):
        yield
        return
    stream = stream or sys.stderr
    started = time.monotonic()
    said = threading.Event()
    known = cached(dispatcher) if after_s is None else None
    if known:  # a load from the cache: nothing to say
        yield
        return

    def say():
        said.set()
        print('kaplan_fcr_ros: compiling the simulation core for this machine (once, about '
              '20-60 s on 2 cores; later runs load it from its cache)', file=stream,
              flush=True)
    # Not cached: say it at once; cannot tell: say it if the call is still running later.
    timer = threading.Timer(NOTICE_AFTER_S if after_s is None else after_s, say)
    timer.daemon = True
    if known is False:
        say()
    else:
        timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if said.is_set():
            print(f'kaplan_fcr_ros: simulation core compiled in '
                  f'{time.monotonic() - started:.1f} s', file=stream, flush=True)


__all__ = ['compiling_notice', 'NOTICE_AFTER_S']
