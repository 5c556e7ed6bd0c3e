"""
The strict Modbus TCP client (plc/modbus.py, issue 27 item 5): an answer that is not the
answer to the request is named as what it is, at once. Before (pymodbus's client), a read
answered with more registers than asked, a function 3 read answered as function 4 and a
write echo with the wrong address were accepted, and a wrong transaction id, a wrong unit id
or a lying length field failed only as "No response received ... CLOSING CONNECTION" after
the full timeout.

The PLC here is a raw socket on loopback answering each request as the case says (frames
built by hand from the Modbus Messaging on TCP/IP spec: MBAP header, then the PDU).
"""

import socket
import struct
import threading
import time

import pytest

from kaplan_fcr_ros.plc.link import PlcError, PlcLink
from kaplan_fcr_ros.plc.modbus import ModbusFault, ModbusTcp
from kaplan_fcr_ros.plc.regmap import load_map
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT

EXAMPLE = PACKAGE_ROOT / 'config' / 'plc' / 'example_map.yaml'


class RawPlc:
    """A loopback server answering each request with ``answer(tid, unit, pdu) -> bytes``."""

    def __init__(self, answer):
        self.answer = answer
        self.server = socket.create_server(('127.0.0.1', 0))
        self.port = self.server.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while True:
            try:
                conn, _addr = self.server.accept()
            except OSError:
                return
            with conn:
                while True:
                    try:
                        head = conn.recv(7)
                        if len(head) < 7:
                            break
                        tid, _proto, length, unit = struct.unpack('>HHHB', head)
                        pdu = conn.recv(length - 1)
                        reply = self.answer(tid, unit, pdu)
                        if reply:
                            conn.sendall(reply)
                    except OSError:  # the client closed the connection after a fault
                        break

    def close(self):
        self.server.close()


def frame(tid, unit, pdu, length=None):
    return struct.pack('>HHHB', tid, 0, len(pdu) + 1 if length is None else length, unit) + pdu


def registers(values):
    return bytes([3, 2 * len(values)]) + struct.pack(f'>{len(values)}H', *values)


CASES = [
    ('another transaction', lambda t, u, p: frame(t + 16, u, registers([1, 2, 3])),
     'answered transaction 17 for request 1 (an answer to another request)'),
    ('another unit', lambda t, u, p: frame(t, 9, registers([1, 2, 3])),
     'answered as unit 9, the request was to unit 1'),
    ('another function', lambda t, u, p: frame(t, u, bytes([4]) + registers([1, 2, 3])[1:]),
     'function 4 answer to a function 3 request'),
    ('more registers', lambda t, u, p: frame(t, u, registers([1, 2, 3, 4])),
     'answered 4 registers for 3 asked'),
    ('a byte count off', lambda t, u, p: frame(t, u, bytes([3, 10]) + b'\0' * 6),
     'byte count 10 for 6 bytes of data in the frame'),
    ('an exception', lambda t, u, p: frame(t, u, bytes([0x83, 2])),
     'exception 2 (illegal data address)'),
    ('a lying length', lambda t, u, p: frame(t, u, registers([1, 2, 3]), length=40),
     'the length field says 39 bytes follow the header: 8 of 39 bytes within 100 ms'),
    ('silence', lambda t, u, p: b'', 'no answer: 0 of 7 bytes within 100 ms'),
]


@pytest.mark.parametrize('case,answer,words', CASES, ids=[c[0] for c in CASES])
def test_a_read_answered_wrongly_is_named_as_it_is_at_once(case, answer, words):
    plc = RawPlc(answer)
    client = ModbusTcp('127.0.0.1', plc.port, 1, 0.1)
    try:
        started = time.monotonic()
        with pytest.raises(ModbusFault) as fault:
            client.read(3, 100, 3)
        took = time.monotonic() - started
    finally:
        client.close()
        plc.close()
    assert words in str(fault.value), str(fault.value)
    assert took < 0.5  # within the request's 0.1 s timeout (before: only the timeout spoke)


def test_a_write_echo_that_is_not_the_request_s_is_named():
    plc = RawPlc(lambda t, u, p: frame(t, u, bytes([16]) + struct.pack('>HH', 5, 6)))
    client = ModbusTcp('127.0.0.1', plc.port, 1, 0.1)
    try:
        with pytest.raises(ModbusFault, match="the echo address 5, 6 is not the request's "
                                              'address 0, 6'):
            client.write(16, 0, [0] * 6)
    finally:
        client.close()
        plc.close()


def test_a_good_answer_reads_and_the_link_names_the_plc_and_the_request():
    # A conforming answer is read (the soft PLC's pymodbus server is one: test_plc.py).
    plc = RawPlc(lambda t, u, p: frame(t, u, registers([0x3F80, 0, 7])) if p[0] == 3 else
                 frame(t, u, p[:5]))
    link = PlcLink(load_map(EXAMPLE), port=plc.port, timeout_s=0.1)
    try:
        link.connect()
        exchange = link.exchange({'frequency': 50.0, 'power': 1.0, 'gv_position': 0.5,
                                  'runner_angle': 0.5})
        assert exchange.values['gv_setpoint'] == 1.0 and exchange.values['heartbeat'] == 7
    finally:
        link.close()
        plc.close()
    wrong = RawPlc(lambda t, u, p: frame(t, u, bytes([0x90, 2])))
    link = PlcLink(load_map(EXAMPLE), port=wrong.port, timeout_s=0.1)
    try:
        link.connect()
        with pytest.raises(PlcError, match=r'PLC 127\.0\.0\.1:\d+ \(unit 1\): function 16 at '
                                           r'address 0 \(frequency\+power\+gv_position\+'
                                           r'runner_angle\): function 16: exception 2 '
                                           r'\(illegal data address\)'):
            link.exchange({'frequency': 50.0, 'power': 1.0, 'gv_position': 0.5,
                           'runner_angle': 0.5})
    finally:
        link.close()
        wrong.close()


def _conforming(t, u, p):
    """A PLC answering every read with zeros and every write with its echo."""
    function = p[0]
    if function in (3, 4):
        count = struct.unpack('>H', p[3:5])[0]
        return frame(t, u, bytes([function, 2 * count]) + b'\0' * (2 * count))
    return frame(t, u, p[:5])


def test_plc_check_reads_and_writes_every_entry_once_and_names_a_refusal(capsys):
    from kaplan_fcr_ros.cli import main as cli_main
    good = RawPlc(_conforming)
    try:
        assert cli_main(['plc', 'check', '--map', str(EXAMPLE), '--plc-port',
                         str(good.port)]) == 0
    finally:
        good.close()
    out = capsys.readouterr().out
    # The example map: set-up (load_gv+droop; the enable coils), then a tick's two requests.
    assert 'function 16 at address 0 (frequency+power+gv_position+runner_angle): ok' in out
    assert 'function 3 at address 100 (gv_setpoint+heartbeat): ok' in out
    assert f'every entry of {EXAMPLE} answered (' in out
    # Before: an illegal address came 10 s into the graph as "no answer for 0.50 s ...
    # ExceptionResponse(... exception_code=2)" after 51 retries.
    bad = RawPlc(lambda t, u, p: frame(t, u, bytes([p[0] | 0x80, 2])) if p[0] == 3 else
                 _conforming(t, u, p))
    try:
        assert cli_main(['plc', 'check', '--map', str(EXAMPLE), '--plc-port',
                         str(bad.port)]) == 3
    finally:
        bad.close()
    err = capsys.readouterr().err
    assert 'function 3 at address 100 (gv_setpoint+heartbeat): function 3: exception 2 ' \
        '(illegal data address)' in err, err


def test_launch_checks_the_plc_before_any_node_starts():
    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import make_request
    bad = RawPlc(lambda t, u, p: frame(t, u, bytes([p[0] | 0x80, 3])))
    try:
        started = time.monotonic()
        result = launch(make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=5), mode='realtime',
                        governor='modbus', plc_map=EXAMPLE, plc_port=bad.port,
                        progress=False, out='/nonexistent-not-created')
        took = time.monotonic() - started
    finally:
        bad.close()
    assert result.returncode == 1 and not result.bag.exists() and took < 2.0
    assert result.message.startswith('plc check failed before the run: PLC 127.0.0.1:')
    assert 'exception 3 (illegal data value)' in result.message
