"""
CDR (little-endian, XCDR1) encoding of the few message types the graph uses, in bulk.

``std_msgs/msg/Float64``: 4-byte encapsulation header + float64. ``std_msgs/msg/Bool``: header +
one byte (5 bytes: what the graph recorder receives and stores; ``rclpy.serialize_message``
pads it to 8, which the decoders take too).
``std_msgs/msg/String``: header + uint32 length (with NUL) + bytes + NUL.
``rosgraph_msgs/msg/Clock``: header + int32 sec + uint32 nanosec.

The ``*_batch`` encoders return one message per row of a uint8 array (every message of these
types has one size), the form :meth:`~kaplan_fcr_ros.bag.writer.BagWriter.write_columns`
takes.
"""

import struct

import numpy as np

from ..topics import BOOL, CLOCK, FLOAT64, STRING

HEADER = b'\x00\x01\x00\x00'

#: ros2msg schema text of each type, as rosbag2 and mcap_ros2 expect.
SCHEMAS = {
    FLOAT64: 'float64 data\n',
    BOOL: 'bool data\n',
    STRING: 'string data\n',
    CLOCK: ('builtin_interfaces/Time clock\n'
            '================================================================================\n'
            'MSG: builtin_interfaces/Time\n'
            'int32 sec\n'
            'uint32 nanosec\n'),
}


def float64_batch(values):
    """Return one CDR message per value as an (n, 12) uint8 array."""
    values = np.ascontiguousarray(values, dtype='<f8')
    out = np.empty((len(values), 12), dtype=np.uint8)
    out[:, :4] = np.frombuffer(HEADER, dtype=np.uint8)
    out[:, 4:] = values.view(np.uint8).reshape(-1, 8)
    return out


def bool_batch(values):
    """(n, 5) uint8 CDR messages of Bool."""
    values = np.asarray(values, dtype=bool)
    out = np.empty((len(values), 5), dtype=np.uint8)
    out[:, :4] = np.frombuffer(HEADER, dtype=np.uint8)
    out[:, 4] = values
    return out


def clock_batch(stamps_ns):
    """(n, 12) uint8 CDR messages of Clock for integer nanosecond stamps."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    body = np.empty(len(stamps_ns), dtype=[('sec', '<i4'), ('nsec', '<u4')])
    body['sec'] = stamps_ns // 1_000_000_000
    body['nsec'] = stamps_ns % 1_000_000_000
    out = np.empty((len(stamps_ns), 12), dtype=np.uint8)
    out[:, :4] = np.frombuffer(HEADER, dtype=np.uint8)
    out[:, 4:] = body.view(np.uint8).reshape(-1, 8)
    return out


#: The batch encoder of each fixed-size message type.
BATCH_ENCODERS = {FLOAT64: float64_batch, BOOL: bool_batch, CLOCK: clock_batch}


def encode_batch(msgtype, values):
    """One CDR message per value of a Float64, Bool or Clock topic, as an (n, size) array."""
    try:
        return BATCH_ENCODERS[msgtype](values)
    except KeyError:
        raise ValueError(f'message type {msgtype!r}: no fixed-size encoding (expected one of '
                         f'{", ".join(BATCH_ENCODERS)})') from None


def encode_float64(value):
    return HEADER + struct.pack('<d', value)


def encode_string(text):
    raw = text.encode('utf-8') + b'\x00'
    return HEADER + struct.pack('<I', len(raw)) + raw


def _fixed(blobs, size, name):
    """
    Stack messages of one payload size; serializers may add trailing alignment padding.
    ``blobs``: a list of messages, or already an (n, width) uint8 array of them.
    """
    if isinstance(blobs, np.ndarray):
        if blobs.ndim != 2 or blobs.shape[1] < size:
            raise ValueError(f'{name} messages: expected at least {size} bytes each')
        return blobs[:, :size]
    raw = b''.join(blobs)
    if len(raw) == size * len(blobs):
        return np.frombuffer(raw, dtype=np.uint8).reshape(-1, size)
    lengths = set(map(len, blobs))
    if len(lengths) == 1 and min(lengths) >= size:  # all padded alike (Bool: 8 bytes)
        return np.frombuffer(raw, dtype=np.uint8).reshape(len(blobs), -1)[:, :size]
    if any(len(b) < size for b in blobs):
        raise ValueError(f'{name} messages: expected at least {size} bytes each')
    return np.frombuffer(b''.join(bytes(b[:size]) for b in blobs),
                         dtype=np.uint8).reshape(-1, size)


def decode_float64_batch(blobs):
    """Decode a list of Float64 CDR messages to a float array."""
    return _fixed(blobs, 12, 'Float64')[:, 4:].copy().view('<f8')[:, 0]


def decode_bool_batch(blobs):
    """Decode a list of Bool CDR messages (5 bytes, or 8 with padding) to a bool array."""
    return _fixed(blobs, 5, 'Bool')[:, 4].astype(bool)


def decode_string(blob):
    """Decode a String CDR message; ValueError for a message that is not one."""
    if len(blob) < 9:
        raise ValueError(f'String message of {len(blob)} bytes: expected at least 9')
    (length,) = struct.unpack_from('<I', blob, 4)
    if not 1 <= length <= len(blob) - 8:
        raise ValueError(f'String message declares {length} bytes, holds {len(blob) - 8}')
    return bytes(blob[8:8 + length - 1]).decode('utf-8')


def decode_clock_batch(blobs):
    """Decode Clock CDR messages (12 bytes each, or more with padding) to int64 ns."""
    body = _fixed(blobs, 12, 'Clock')[:, 4:].copy()
    parts = body.view([('sec', '<i4'), ('nsec', '<u4')])[:, 0]
    return parts['sec'].astype(np.int64) * 1_000_000_000 + parts['nsec']
