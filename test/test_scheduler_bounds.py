"""
Issue 16, item 4: a ``--scheduler`` address that is not a Dask scheduler is an input error
naming it, within the connection timeout, with no traceback.

The attacks (issue 16): a port that accepts and never answers hung ``sweep --scheduler`` with
no output past 300 s (15 s is promised, study/execute.CONNECT_TIMEOUT_S); a port answering HTTP
garbage gave ``internal error ... MemoryError: Unable to allocate 3.01 EiB`` (its first 8
bytes read as a Dask frame length) and a traceback, exit 3 after 35 s. Both servers run here
in a thread on loopback; the timeout is set to 2 s so that the test is quick, and the bound
checked is that timeout plus study/execute.GRACE_S plus 20 s of slack for a busy machine.
"""

import socket
import threading
import time
from pathlib import Path

import pytest

from kaplan_fcr_ros import cli
from kaplan_fcr_ros.errors import EXIT_INPUT, InputError
from kaplan_fcr_ros.study import execute

QUICK = Path(__file__).resolve().parents[1] / 'examples' / 'sweep_quick.yaml'
TIMEOUT_S = 2.0


@pytest.fixture
def server():
    """``server(answer)``: a loopback port that accepts every connection and sends
    ``answer`` (nothing when None), then keeps it open; its ``tcp://`` address."""
    socks = []

    def start(answer):
        listener = socket.socket()
        listener.bind(('127.0.0.1', 0))
        listener.listen(8)
        socks.append(listener)

        def serve():
            while True:
                try:
                    conn, _ = listener.accept()
                except OSError:
                    return
                socks.append(conn)
                if answer:
                    try:
                        conn.sendall(answer)
                    except OSError:
                        pass
        threading.Thread(target=serve, daemon=True).start()
        return f'tcp://127.0.0.1:{listener.getsockname()[1]}'
    yield start
    for s in socks:
        s.close()


HTTP = (b'HTTP/1.1 400 Bad Request\r\nContent-Type: text/html\r\nContent-Length: 50\r\n\r\n'
        b'<html><body><h1>400 Bad Request</h1></body></html>')


@pytest.mark.parametrize('answer,expected', [
    (None, f'no Dask scheduler answered within {TIMEOUT_S:g} s (the port accepts but sends '
           'nothing)'),
    (HTTP, 'answers, but not as a Dask scheduler'),
])
def test_a_port_that_is_no_dask_scheduler_is_an_input_error(server, tmp_path, capsys,
                                                            monkeypatch, answer, expected):
    monkeypatch.setattr(execute, 'CONNECT_TIMEOUT_S', TIMEOUT_S)
    address = server(answer)
    out = tmp_path / 'd'
    started = time.monotonic()
    code = cli.main(['sweep', str(QUICK), '--out', str(out), '--scheduler', address])
    elapsed = time.monotonic() - started
    err = capsys.readouterr().err
    assert code == EXIT_INPUT, err
    assert err.strip().splitlines() == [f'kaplan-fcr: error: --scheduler {address}: '
                                        f'{err.split(address + ": ", 1)[1].strip()}']
    assert expected in err and 'Traceback' not in err and 'internal error' not in err
    assert elapsed < TIMEOUT_S + execute.GRACE_S + 20, elapsed
    assert not out.exists()  # nothing written


def test_a_closed_port_is_an_input_error_at_once(capsys):
    listener = socket.socket()
    listener.bind(('127.0.0.1', 0))
    address = f'tcp://127.0.0.1:{listener.getsockname()[1]}'
    listener.close()  # nothing listens there now
    with pytest.raises(InputError) as info:
        execute.connect(address, timeout_s=TIMEOUT_S)
    assert f'--scheduler {address}: no Dask scheduler answered (Connection refused)' == \
        str(info.value)
