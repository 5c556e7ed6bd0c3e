"""
A strict Modbus TCP client: each answer checked against its request, each fault named.

The bench's side of the PLC link needs only six requests (read holding or input registers,
write one or several registers, one or several coils), and needs every answer to be the
answer to the request it sent, now: a PLC (or a gateway) that answers the previous request,
another unit, another function, more registers than asked or a length its bytes do not fill
must be named at once as what it is, not after a timeout as "no response received". A general
client hides those cases behind its own matching and retries, so this one is written against
the protocol itself (Modbus Application Protocol v1.1b3 and Modbus Messaging on TCP/IP v1.0b):

- MBAP header: transaction id (ours, counting up), protocol id 0, length (the unit id and the
  PDU), unit id; the answer's transaction id, protocol id and unit id must be the request's;
- the PDU's function code must be the request's, or the request's + 0x80 with an exception
  code, named (``illegal data address``...);
- a read answers ``2 * count`` bytes of registers (``ceil(count / 8)`` of coils), counted by
  its byte count and by the frame's length; a write echoes the address and count (function
  15, 16) or the address and value (5, 6).

Any fault closes the connection (bytes of a late or stray answer may follow); the next request
opens a new one.
"""

import socket
import struct
import time

#: Exception codes (Modbus Application Protocol, section 7).
EXCEPTIONS = {1: 'illegal function', 2: 'illegal data address', 3: 'illegal data value',
              4: 'server device failure', 5: 'acknowledge', 6: 'server device busy',
              8: 'memory parity error', 10: 'gateway path unavailable',
              11: 'gateway target device failed to respond'}
#: The most a PDU may hold (bytes; a frame's length field counts the unit id and the PDU).
MAX_PDU = 253


class ModbusFault(Exception):
    """An answer that is not the answer to the request, or none in time; says which."""


class ModbusTcp:
    """One Modbus TCP connection to ``host:port``, unit ``unit_id``; requests time out after
    ``timeout_s`` each."""

    def __init__(self, host, port, unit_id, timeout_s):
        self.host, self.port, self.unit_id = host, int(port), int(unit_id)
        self.timeout_s = float(timeout_s)
        self.sock = None
        self.tid = 0

    # -- the connection --------------------------------------------------------------------
    def connect(self):
        """Open the connection (OSError when it cannot be)."""
        self.close()
        self.sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return True

    def close(self):
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None

    # -- requests ----------------------------------------------------------------------------
    def read(self, function, address, count):
        """Read ``count`` registers (function 3 or 4) or coils (1, 2) at ``address``."""
        data = self._request(function, struct.pack('>HH', address, count))
        if not data:
            raise ModbusFault(f'function {function} read of {count} at address {address}: '
                              'an answer without its byte count')
        size = data[0]
        expected = 2 * count if function in (3, 4) else (count + 7) // 8
        if size != len(data) - 1:
            raise ModbusFault(f'function {function} read at address {address}: byte count '
                              f'{size} for {len(data) - 1} bytes of data in the frame')
        if size != expected:
            what = (f'{size // 2} registers' if function in (3, 4) and size % 2 == 0
                    else f'{size} bytes')
            raise ModbusFault(f'function {function} read at address {address}: answered '
                              f'{what} for {count} asked')
        if function in (3, 4):
            return list(struct.unpack(f'>{count}H', data[1:]))
        bits = [(data[1 + i // 8] >> (i % 8)) & 1 for i in range(count)]
        return [bool(b) for b in bits]

    def write(self, function, address, values):
        """Write registers (16; 6 for one) or coils (15; 5 for one) from ``address``."""
        values = list(values)
        if function == 16:
            body = struct.pack(f'>HHB{len(values)}H', address, len(values), 2 * len(values),
                               *[int(v) & 0xFFFF for v in values])
            echo = struct.pack('>HH', address, len(values))
        elif function == 6:
            body = echo = struct.pack('>HH', address, int(values[0]) & 0xFFFF)
        elif function == 15:
            packed = bytearray((len(values) + 7) // 8)
            for i, v in enumerate(values):
                if v:
                    packed[i // 8] |= 1 << (i % 8)
            body = struct.pack('>HHB', address, len(values), len(packed)) + bytes(packed)
            echo = struct.pack('>HH', address, len(values))
        elif function == 5:
            body = echo = struct.pack('>HH', address, 0xFF00 if values[0] else 0x0000)
        else:
            raise ValueError(f'function {function}: not a write this client makes')
        data = self._request(function, body)
        if data != echo:
            raise ModbusFault(f'function {function} write at address {address}: the echo '
                              f'{_echo(data)} is not the request\'s {_echo(echo)}')

    # -- one request ---------------------------------------------------------------------
    def _request(self, function, body):
        if self.sock is None:
            try:
                self.connect()
            except OSError as exc:
                raise ModbusFault(f'cannot connect ({exc})') from None
        self.tid = (self.tid + 1) & 0xFFFF
        pdu = bytes([function]) + body
        frame = struct.pack('>HHHB', self.tid, 0, len(pdu) + 1, self.unit_id) + pdu
        deadline = time.monotonic() + self.timeout_s
        try:
            self.sock.sendall(frame)
            head = self._receive(7, deadline, 'no answer')
            tid, protocol, length, unit = struct.unpack('>HHHB', head)
            if tid != self.tid:
                raise ModbusFault(f'answered transaction {tid} for request {self.tid} (an '
                                  'answer to another request)')
            if protocol != 0:
                raise ModbusFault(f'protocol id {protocol} in the answer (0 is Modbus)')
            if not 2 <= length <= MAX_PDU + 1:
                raise ModbusFault(f'length field {length} in the answer (2 to '
                                  f'{MAX_PDU + 1} bytes possible)')
            rest = self._receive(length - 1, deadline,
                                 f'the length field says {length - 1} bytes follow the header')
            if unit != self.unit_id:
                raise ModbusFault(f'answered as unit {unit}, the request was to unit '
                                  f'{self.unit_id}')
            code = rest[0]
            if code == function | 0x80:
                exc = rest[1] if len(rest) > 1 else None
                raise ModbusFault(f'function {function}: exception {exc} '
                                  f'({EXCEPTIONS.get(exc, "not a Modbus exception code")})')
            if code != function:
                raise ModbusFault(f'function {code} answer to a function {function} request')
            return rest[1:]
        except ModbusFault:
            self.close()
            raise
        except OSError as exc:
            self.close()
            raise ModbusFault(f'connection lost ({exc})') from None

    def _receive(self, n, deadline, what):
        got = b''
        while len(got) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ModbusFault(f'{what}: {len(got)} of {n} bytes within '
                                  f'{self.timeout_s * 1000:g} ms')
            self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(n - len(got))
            except socket.timeout:
                continue
            if not chunk:
                raise ModbusFault(f'{what}: the PLC closed the connection after {len(got)} of '
                                  f'{n} bytes')
            got += chunk
        return got


def _echo(data):
    if data is None or len(data) != 4:
        return f'{len(data or b"")} bytes'
    address, value = struct.unpack('>HH', data)
    return f'address {address}, {value}'


__all__ = ['EXCEPTIONS', 'ModbusFault', 'ModbusTcp']
