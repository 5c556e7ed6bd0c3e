"""
Run a study's chunks: in this process, in local worker processes, or on a Dask cluster.

Every chunk is one call ``fn(*args, progress=...)`` of a module-level function; the result
depends only on its arguments, so it does not matter what runs it or in what order chunks
finish. :func:`run_tasks` yields each chunk's result as it finishes. Local workers are
``concurrent.futures`` processes (spawned: nothing is inherited but the arguments) that report
their progress in lane-steps through a queue; on a cluster (``tcp://HOST:PORT``, through
``distributed.Client.submit`` and ``as_completed``) progress is counted per chunk. Dask is
only imported for a cluster.
"""

import multiprocessing
import os
import queue
import re
import signal
import socket
import struct
import sys
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ..errors import InputError
from ..procs import die_with_parent, stopped

SCHEDULER = re.compile(r'(tcp|tls)://[A-Za-z0-9.\-\[\]:]+:\d{1,5}')
#: How long to wait for a Dask scheduler to answer (s).
CONNECT_TIMEOUT_S = 15
#: Largest first message a Dask scheduler sends (its handshake is a few hundred bytes).
MAX_GREETING = 1 << 20
#: How long past the timeout the client is waited for before it is given up (s).
GRACE_S = 5

_QUEUE = None


def default_workers():
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler(address):
    """A Dask scheduler address, ``tcp://HOST:PORT`` (or ``tls://``); InputError otherwise."""
    if address is None:
        return None
    if not isinstance(address, str) or not SCHEDULER.fullmatch(address) or \
            not 0 < int(address.rsplit(':', 1)[1]) < 65536:
        raise InputError(f'--scheduler {str(address)[:80]!r}: expected a Dask scheduler '
                         'address tcp://HOST:PORT')
    return address


def _init_worker(progress_queue, parent):
    global _QUEUE
    _QUEUE = progress_queue
    die_with_parent(signal.SIGTERM, parent)  # no orphan workers when the sweep is killed
    # Ctrl-C to the process group ends a worker at once: a chunk's rows are written by the
    # parent as the chunk finishes, so a chunk cut short is redone by --resume anyway (the
    # compiled loop would only see a KeyboardInterrupt when its call returns, many seconds on).
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pool_call(fn, key, args):
    def report(done, total):
        _QUEUE.put((key, done, total))
    return fn(*args, progress=report)


def _host_port(address):
    rest = address.split('://', 1)[1]
    host, port = rest.rsplit(':', 1)
    return host.strip('[]'), int(port)


def _receive(sock, n, deadline, address):
    data = b''
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise socket.timeout
        sock.settimeout(left)
        part = sock.recv(n - len(data))
        if not part:
            raise InputError(f'--scheduler {address}: the connection was closed before a '
                             'Dask scheduler\'s greeting; expected a Dask scheduler address')
        data += part
    return data


def probe(address, timeout_s=None):
    """
    Check within ``timeout_s`` that a Dask scheduler answers at the ``tcp://`` ``address``:
    connect, then read the greeting a Dask scheduler sends first on every connection (an
    8-byte little-endian length, at most :data:`MAX_GREETING` bytes, then that many bytes).
    A port that accepts and never answers, or answers anything else (an HTTP server's bytes
    read as a length ask for exabytes), is an InputError naming the address; nothing here
    waits without a deadline or allocates from what the peer sends.
    """
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    host, port = _host_port(address)
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            (length,) = struct.unpack('<Q', _receive(sock, 8, deadline, address))
            if not 0 < length <= MAX_GREETING:
                raise InputError(f'--scheduler {address}: answers, but not as a Dask '
                                 'scheduler (its first bytes are no Dask message); expected '
                                 'the address of a Dask scheduler')
            _receive(sock, length, deadline, address)
    except (socket.timeout, TimeoutError):
        raise InputError(f'--scheduler {address}: no Dask scheduler answered within '
                         f'{timeout_s:g} s (the port accepts but sends nothing); expected '
                         'the address of a Dask scheduler') from None
    except OSError as exc:
        raise InputError(f'--scheduler {address}: no Dask scheduler answered '
                         f'({exc.strerror or type(exc).__name__})') from None


def connect(scheduler, timeout_s=None):
    """
    A ``distributed.Client`` of the Dask scheduler at ``scheduler`` (InputError if none
    answers as one within ``timeout_s``): :func:`probe` first (``tcp://``), then the client
    made in a thread that is given up after the same deadline, whatever distributed does
    (a handshake that never ends, a MemoryError from a non-Dask peer).
    """
    check_scheduler(scheduler)
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        raise InputError('--scheduler needs dask.distributed (pip install distributed)') \
            from None
    started = time.monotonic()
    if scheduler.startswith('tcp://'):
        probe(scheduler, timeout_s)
    left = max(1.0, timeout_s - (time.monotonic() - started))
    made = {}

    def make():
        try:
            made['client'] = Client(scheduler, timeout=left, set_as_default=False)
        except BaseException as exc:  # reported below, as an input error
            made['error'] = exc
    thread = threading.Thread(target=make, name='kaplan-fcr-dask-connect', daemon=True)
    thread.start()
    thread.join(left + GRACE_S)
    if 'client' in made:
        return made['client']
    error = made.get('error')
    why = (f'{type(error).__name__}' if error is not None else f'no answer within '
           f'{timeout_s:g} s')
    raise InputError(f'--scheduler {scheduler}: no Dask scheduler answered ({why}); '
                     'expected the address of a running Dask scheduler')


def run_tasks(fn, tasks, workers=1, client=None, on_progress=None, on_note=None):
    """
    Call ``fn(*args, progress=...)`` for every ``(key, args)`` of ``tasks``.

    Yields ``(key, result, error)`` as each finishes (``error`` an exception, ``result`` None,
    when it raised). ``on_progress(key, done, total)`` is called with a chunk's progress when
    it runs in this process or in a local worker. With ``client`` (see :func:`connect`) the
    chunks go to its Dask cluster; else to ``workers`` local processes (1: this process).
    ``on_note(text)`` is told of a local worker that is stopped (SIGSTOP): while chunks run
    the sweep waits for it (a stopped worker may hold its chunk, or a lock of the pool's
    queues); once every chunk is done it is continued (SIGCONT), so that the pool can end.
    """
    tasks = list(tasks)
    if not tasks:
        return
    if client is not None:
        yield from _run_dask(fn, tasks, client)
    elif workers <= 1 or len(tasks) == 1:  # one chunk: no process to start
        for key, args in tasks:
            report = (lambda d, t, key=key: on_progress(key, d, t)) if on_progress else None
            try:
                result = fn(*args, progress=report)
            except Exception as exc:  # reported per chunk; the others still run
                yield key, None, exc
            else:
                yield key, result, None
    else:
        yield from _run_pool(fn, tasks, min(workers, len(tasks)), on_progress, on_note)


def _stopped_workers(pool):
    return sorted(pid for pid in list((getattr(pool, '_processes', None) or {}))
                  if stopped(pid))


def _run_pool(fn, tasks, workers, on_progress, on_note=None):
    ctx = multiprocessing.get_context('spawn')
    progress_queue = ctx.Queue()
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(progress_queue, os.getpid()))
    note = on_note or (lambda text: print(text, file=sys.stderr, flush=True))
    told = set()
    try:
        pending = {pool.submit(_pool_call, fn, key, args): key for key, args in tasks}
        while pending:
            finished, _rest = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            _drain(progress_queue, on_progress)
            for pid in set(_stopped_workers(pool)) - told:
                told.add(pid)
                note(f'worker process {pid} is stopped (SIGSTOP?): the sweep waits for it to '
                     f'be continued (kill -CONT {pid})')
            told &= set(_stopped_workers(pool))
            for future in finished:
                key = pending.pop(future)
                error = future.exception()
                yield key, None if error else future.result(), error
    finally:
        # A worker stopped after its last chunk would hold up the shutdown (it cannot take
        # its exit sentinel): every chunk is done, so it is continued to exit, and said so.
        for pid in _stopped_workers(pool):
            note(f'worker process {pid} is stopped (SIGSTOP?) with no chunk left: continued '
                 'so that it can exit')
            try:
                os.kill(pid, signal.SIGCONT)
            except OSError:
                pass
        pool.shutdown(wait=True, cancel_futures=True)
        progress_queue.close()


def _drain(progress_queue, on_progress):
    while True:
        try:
            key, done, total = progress_queue.get_nowait()
        except queue.Empty:
            return
        if on_progress is not None:
            on_progress(key, done, total)


def _run_dask(fn, tasks, client):
    from distributed import as_completed
    token = uuid.uuid4().hex[:8]
    futures = {}
    try:
        for key, args in tasks:
            future = client.submit(fn, *args, progress=None, key=f'kaplan-fcr-{token}-{key}',
                                   pure=False, retries=1)
            futures[future.key] = (key, future)
        for future in as_completed([f for _k, f in futures.values()], loop=client.loop):
            key = futures[future.key][0]
            try:
                result = future.result()
            except Exception as exc:
                yield key, None, exc
            else:
                yield key, result, None
            future.release()
    finally:
        client.cancel([f for _k, f in futures.values()])
