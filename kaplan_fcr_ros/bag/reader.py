"""
Read the project's rosbag2/MCAP bags back into arrays.

Our own record parser reads the ``.mcap`` file(s) front to back, so a bag cut short by a
crash still yields what it holds (``Bag.truncated`` says so and a warning is issued; ``kaplan-fcr
bag recover`` repairs the file for other tools). Limits guard against hostile files: a chunk
may not declare more than :data:`MAX_CHUNK_BYTES` decompressed, nor more than
:data:`MAX_COMPRESSION_RATIO` times its compressed size, and its decompressed size and CRC must
match what it declares; otherwise an :class:`~kaplan_fcr_ros.errors.InputError` names the
file and the offset. ``run/metadata`` is validated (:func:`check_run_metadata`) where it is
read. Float64, Bool, String and Clock topics are decoded in bulk, and a chunk whose message
indexes account for every message record in it (every writer's here, and the mcap library's)
is taken apart with numpy from those indexes, without per-message Python (a 1650 s, 1.65 M
message bag: 5.3 s record by record, 0.7 s so, on a loaded machine).
"""

import json
import math
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zstandard

from ..errors import InputError
from ..input_files import CONFIG_BYTES, MCAP_BYTES, check_file, read_bytes, read_text
from ..topics import BOOL, CLOCK, FLOAT64, RESULTS, RUN_METADATA, STRING
from . import cdr

MAGIC = b'\x89MCAP0\r\n'
#: A chunk may not declare more than this many decompressed bytes (ours hold about 1 MiB).
MAX_CHUNK_BYTES = 256 << 20
#: ... nor more than this many times its compressed size (ours compress about 6:1).
MAX_COMPRESSION_RATIO = 1000
#: Record opcodes (MCAP specification).
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX = 0x07
_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<HIQQ')


@dataclass
class Bag:
    """Decoded contents of a bag: per topic ``(stamps_ns, values)`` and the JSON records."""

    path: Path
    topics: dict = field(default_factory=dict)  # name -> (stamps int64 ns, values)
    types: dict = field(default_factory=dict)  # name -> msgtype
    truncated: bool = False

    def find_topic(self, relative):
        """The absolute name of a relative topic (any namespace); ValueError if absent."""
        matches = [name for name in self.topics if name == relative or
                   name.endswith('/' + relative.lstrip('/'))]
        if not matches:
            raise ValueError(f'bag {self.path}: no topic {relative!r} (has '
                             f'{", ".join(sorted(self.topics)) or "none"})')
        if len(matches) > 1:
            raise AmbiguousTopic(f'bag {self.path}: topic {relative!r} under several '
                                 f'namespaces ({", ".join(matches)}); name one')
        return matches[0]

    def series(self, name):
        """``(t_s, values)`` of a topic, time in seconds from the bag's first tick."""
        stamps, values = self.topics[self.find_topic(name)]
        return stamps * 1e-9, values

    def _json(self, relative):
        try:
            name = self.find_topic(relative)
        except ValueError:
            return None
        values = self.topics[name][1]
        if not len(values):
            return None
        try:
            return json.loads(values[-1])
        except ValueError as exc:
            raise InputError(f'bag {self.path}: {name} is not valid JSON ({exc}); expected '
                             'the JSON object the graph writes') from None

    @property
    def metadata(self):
        """The ``run/metadata`` record (validated), or None."""
        meta = self._json(RUN_METADATA.name)
        if meta is not None:
            check_run_metadata(meta, f'bag {self.path}: run/metadata')
        return meta

    @property
    def results(self):
        """The last ``evaluator/results`` record, or None."""
        return self._json(RESULTS.name)


# -- run/metadata -------------------------------------------------------------------------
_STRINGS = ('test', 'kind', 'product', 'direction', 'mode', 'source', 'unit_source',
            'characteristic')
_NUMBERS = ('capacity_mw', 'fcr_n_capacity_mw', 'period_s', 'baseline_mw', 'dt_s')
_DICTS = ('operating_point', 'events', 'timing', 'unit', 'software')
_TIMING_NUMBERS = ('late_threshold_s', 'start_delay_s', 'late_share', 'lateness_max_s',
                   'lateness_p99_s', 'jitter_std_s')
#: The ranges a bench run's numbers can have: (low, high, what). Wider than any unit or test
#: of the bench (the largest hydro units are under 1 GW; the longest test is 1.5 h); beyond
#: them a number is doctored or corrupt, and would be scored as it stands.
_RANGES = {'capacity_mw': (0.0, 1e4, 'MW, 0 to 10 000'),
           'fcr_n_capacity_mw': (0.0, 1e4, 'MW, 0 to 10 000'),
           'baseline_mw': (0.0, 1e5, 'MW, 0 to 100 000'),
           'period_s': (1e-3, 1e5, 's, 0.001 to 100 000')}
_OP_RANGES = {'load_gv': (0.0, 1.0, 'a GV opening in pu, 0 to 1'),
              'fcr_n_droop': (0.0, 1.0, 'a droop in pu, 0 to 1 (0.04 = 4 %)'),
              'fcr_d_droop': (0.0, 1.0, 'a droop in pu, 0 to 1 (0.04 = 4 %)')}
#: Times of a run's events (s): from its start to well beyond the longest test.
_EVENT_TIME_S = (0.0, 1e6)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def _need(ok, where, key, value, expected):
    if not ok:
        text = repr(value)
        text = text if len(text) <= 60 else text[:57] + '...'
        raise InputError(f'{where}: key {key!r} is {text}; expected {expected}')


def check_run_metadata(meta, where='run/metadata'):
    """
    Validate a ``run/metadata`` record's shape where the scorers rely on it (keys that are
    absent are left to the scorers, which call the run not evaluable). Raises InputError
    naming ``where`` and the key; returns ``meta``.
    """
    _need(isinstance(meta, dict), where, '(record)', meta, 'a JSON object')
    for key in _STRINGS:
        if meta.get(key) is not None:
            _need(isinstance(meta[key], str), where, key, meta[key], 'a string')
    if meta.get('edition') is not None:
        _need(isinstance(meta['edition'], (str, int)) and not isinstance(meta['edition'], bool),
              where, 'edition', meta['edition'], 'an edition year such as "2025"')
    for key in _NUMBERS:
        if meta.get(key) is not None:
            _need(_is_number(meta[key]), where, key, meta[key], 'a finite number or null')
    for key, (low, high, what) in _RANGES.items():
        if meta.get(key) is not None:
            _need(low <= meta[key] <= high, where, key, meta[key], what)
    for key in _DICTS:
        if meta.get(key) is not None:
            _need(isinstance(meta[key], dict), where, key, meta[key], 'a JSON object')
    for key, (low, high, what) in _OP_RANGES.items():
        value = (meta.get('operating_point') or {}).get(key)
        if value is not None:
            _need(_is_number(value) and low <= value <= high, where,
                  f'operating_point.{key}', value, what)
    events = meta.get('events') or {}
    windows = events.get('windows')
    if windows is not None:
        _need(isinstance(windows, dict), where, 'events.windows', windows,
              'an object of name: [start_s, end_s(, f_hz)]')
        for name, span in windows.items():
            # [start_s, end_s], or with the hold's frequency [start_s, end_s, f_hz] as the
            # sequences (and so every FCR-N step bag and imported step CSV) write them.
            _need(isinstance(span, list) and len(span) in (2, 3) and all(map(_is_number, span))
                  and _EVENT_TIME_S[0] <= span[0] < span[1] <= _EVENT_TIME_S[1], where,
                  f'events.windows.{name}', span, '[start_s, end_s] or [start_s, end_s, '
                  f'f_hz] with {_EVENT_TIME_S[0]:g} <= start < end <= {_EVENT_TIME_S[1]:g}')
    ramps = events.get('ramps')
    if ramps is not None:
        _need(isinstance(ramps, list), where, 'events.ramps', ramps, 'a list of ramps')
        for i, ramp in enumerate(ramps):
            _need(isinstance(ramp, dict), where, f'events.ramps[{i}]', ramp, 'a JSON object')
            _need(_is_number(ramp.get('ramp')) and float(ramp['ramp']).is_integer(), where,
                  f'events.ramps[{i}].ramp', ramp.get('ramp'), 'the ramp number')
            for key in ('start_s', 'hold_until_s'):
                _need(_is_number(ramp.get(key)) and
                      _EVENT_TIME_S[0] <= ramp[key] <= _EVENT_TIME_S[1], where,
                      f'events.ramps[{i}].{key}', ramp.get(key),
                      f'a time in s, {_EVENT_TIME_S[0]:g} to {_EVENT_TIME_S[1]:g}')
            if 'target_hz' in ramp:
                _need(_is_number(ramp['target_hz']) and 45.0 <= ramp['target_hz'] <= 55.0,
                      where, f'events.ramps[{i}].target_hz', ramp['target_hz'],
                      'a frequency in Hz, 45 to 55')
    for key in ('stationary_start_s',):
        if events.get(key) is not None:
            _need(_is_number(events[key]) and
                  _EVENT_TIME_S[0] <= events[key] <= _EVENT_TIME_S[1], where, f'events.{key}',
                  events[key], f'a time in s, {_EVENT_TIME_S[0]:g} to {_EVENT_TIME_S[1]:g}')
    if events.get('stationary_periods') is not None:
        value = events['stationary_periods']
        _need(_is_number(value) and 1 <= value <= 1e5, where, 'events.stationary_periods',
              value, 'a number of periods, 1 to 100 000')
    if meta.get('dt_s') is not None:
        _need(1e-4 <= meta['dt_s'] <= 1.0, where, 'dt_s', meta['dt_s'],
              'a tick from 0.0001 to 1 s (the bench records 0.01)')
    kind = meta.get('kind')  # another kind (a grid-frequency recording...) is not scored
    if events.get('kind') is not None and kind is not None:
        _need(events['kind'] == kind, where, 'kind', kind,
              f"the kind its events are of (events.kind is {events['kind']!r})")
    if meta.get('mode') not in (None, 'field data'):
        # A run of the bench carries what its kind is scored from (field logs have their
        # events detected on loading; a log without them is not evaluable, not refused).
        _need_events(meta, events, kind, where)
    timing = meta.get('timing')
    if timing is not None:
        for key in ('ticks', 'late_ticks'):
            _need(_is_number(timing.get(key)) and 0 <= timing[key] <= 1e9, where,
                  f'timing.{key}', timing.get(key), 'a count, 0 to 1e9')
        for key in _TIMING_NUMBERS:
            if key in timing:
                _need(_is_number(timing[key]), where, f'timing.{key}', timing[key],
                      'a finite number')
        if 'late_share' in timing:
            _need(0.0 <= timing['late_share'] <= 1.0, where, 'timing.late_share',
                  timing['late_share'], 'a share in [0, 1]')
    return meta


def _need_events(meta, events, kind, where):
    """What the claimed kind is scored from, in a bench run's metadata: a step's hold
    windows, a ramp's ramps, a sine's period."""
    if kind == 'step':
        _need(bool(events.get('windows')), where, 'events.windows', events.get('windows'),
              'the hold windows a step test is scored on (an object of name: [start_s, end_s])')
    elif kind == 'ramp':
        _need(bool(events.get('ramps')), where, 'events.ramps', events.get('ramps'),
              'the ramps a ramp test is scored on (a non-empty list)')
    elif kind == 'sine':  # its stationary part defaults to the last periods (sine.py)
        _need(_is_number(meta.get('period_s')) and meta['period_s'] > 0, where, 'period_s',
              meta.get('period_s'), 'the sine period (s), > 0')


class AmbiguousTopic(ValueError):
    """A bag holds a topic under more than one namespace (two runs in one bag?)."""


# -- MCAP records -------------------------------------------------------------------------
class ChunkLimitError(InputError):
    """A chunk declares more decompressed data than the limits allow."""


class _Truncated(Exception):
    """The file ends inside a record."""


def _string(buf, pos, end):
    (n,) = struct.unpack_from('<I', buf, pos)
    if pos + 4 + n > end:
        raise struct.error('string runs past its record')
    return bytes(buf[pos + 4:pos + 4 + n]).decode('utf-8'), pos + 4 + n


def _records(buf, pos, end):
    """``(opcode, body_start, body_end)`` of each record in ``buf[pos:end]``."""
    size = _RECORD.size
    while pos < end:
        if pos + size > end:
            raise _Truncated(pos)
        opcode, length = _RECORD.unpack_from(buf, pos)
        body = pos + size
        if length > end - body:
            raise _Truncated(pos)
        yield opcode, body, body + length
        pos = body + length


def decompress_chunk(file, offset, buf, body, end):
    """
    The decompressed records of the chunk whose body is ``buf[body:end]``, within the limits
    (InputError naming ``file`` and ``offset`` otherwise).
    """
    try:
        _start, _end, size, crc = struct.unpack_from('<QQQI', buf, body)
        compression, pos = _string(buf, body + 28, end)
        (length,) = struct.unpack_from('<Q', buf, pos)
    except (struct.error, UnicodeDecodeError):
        raise InputError(f'{file}: malformed chunk record at byte {offset}') from None
    data = buf[pos + 8:pos + 8 + length]
    if len(data) != length:
        raise InputError(f'{file}: chunk at byte {offset} declares {length} compressed bytes, '
                         f'its record holds {len(data)}')
    if size > MAX_CHUNK_BYTES or size > MAX_COMPRESSION_RATIO * max(length, 1):
        raise ChunkLimitError(f'{file}: chunk at byte {offset} declares {size} decompressed bytes '
                         f'from {length} compressed; expected at most {MAX_CHUNK_BYTES} and '
                         f'{MAX_COMPRESSION_RATIO}:1 (a corrupt or hostile file)')
    if compression == '':
        raw = bytes(data)
    elif compression == 'zstd':
        try:
            reader = zstandard.ZstdDecompressor().stream_reader(bytes(data))
            raw = reader.read(size + 1)
        except zstandard.ZstdError as exc:
            raise InputError(f'{file}: chunk at byte {offset}: zstd data corrupt ({exc})') \
                from None
    elif compression == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise InputError(f'{file}: chunk at byte {offset} is lz4-compressed; install the '
                             'lz4 package to read it') from None
        raw = lz4.frame.decompress(bytes(data))[:size + 1]
    else:
        raise InputError(f'{file}: chunk at byte {offset}: compression {compression!r}; '
                         'expected zstd, lz4 or none')
    if len(raw) != size:
        raise InputError(f'{file}: chunk at byte {offset} decompresses to {len(raw)} bytes, '
                         f'declares {size}')
    if crc and zlib.crc32(raw) != crc:
        raise InputError(f'{file}: chunk at byte {offset}: CRC mismatch (corrupt data)')
    return raw


def _rows(arr, offsets, start, stop):
    """``arr[o + start:o + stop]`` for every offset ``o`` (sorted, in bounds), as rows: a
    strided view when the offsets are evenly spaced (records of one size, written topic by
    topic or tick by tick), a gather otherwise."""
    m = len(offsets)
    step = int(offsets[1] - offsets[0]) if m > 1 else 0
    if m > 1 and step >= stop and np.all(np.diff(offsets) == step):
        first = int(offsets[0]) + start
        return np.lib.stride_tricks.as_strided(arr[first:], shape=(m, stop - start),
                                               strides=(step, 1), writeable=False)
    return arr[offsets[:, None] + np.arange(start, stop)]


class _Collector:
    """
    Schemas, channels and messages of one or more files.

    With ``fast`` (read_bag), the messages of a chunk that its message indexes describe
    completely are taken in bulk into ``blocks`` (numpy arrays, no per-message Python);
    everything else, and every message without ``fast``, goes to ``messages``.
    """

    def __init__(self, fast=False):
        self.schemas = {}  # id -> (name, encoding, data)
        self.channels = {}  # id -> (topic, schema id, message encoding, metadata)
        self.messages = {}  # channel id -> ([log_time], [data], [sequence], [publish_time])
        # channel id -> [(log_time (m,), data (m, width) uint8 or [bytes], sequence (m,),
        # publish_time (m,))], the chunks taken in bulk
        self.blocks = {}
        self.order = {}  # channel id -> [position in the file], when ``keep_order``
        self.keep_order = False
        self.fast = fast
        self.count = 0

    def stamps_and_data(self, cid):
        """All messages of a channel: log times (int64) and their data, as one (n, width)
        uint8 array when they all have one size (else a list of bytes)."""
        stamps, blobs = self.messages.get(cid, ([], []))[:2]
        parts = [(np.asarray(stamps, dtype=np.int64), blobs)] if stamps else []
        parts += [(log.astype(np.int64), data) for log, data, _s, _p in self.blocks.get(cid, ())]
        if not parts:
            return np.empty(0, dtype=np.int64), []
        stamps = np.concatenate([p[0] for p in parts])
        arrays = []
        for _log, data in parts:
            if not isinstance(data, np.ndarray) and len(set(map(len, data))) == 1:
                data = np.frombuffer(b''.join(data), dtype=np.uint8).reshape(len(data), -1)
            arrays.append(data)
        if all(isinstance(a, np.ndarray) for a in arrays) and \
                len({a.shape[1] for a in arrays}) == 1:
            return stamps, np.concatenate(arrays)
        blobs = []
        for _log, data in parts:
            blobs += [bytes(row) for row in data] if isinstance(data, np.ndarray) else data
        return stamps, blobs

    def bulk(self, raw, index):
        """
        Take the messages of one decompressed chunk ``raw`` in bulk from its message
        ``index`` ({channel id: offsets}). Returns the other records of the chunk (schemas,
        channels) as ``(opcode, body, end)`` for :meth:`record`, or None (nothing taken)
        unless the index describes every message record of the chunk and each is well formed
        (then the caller parses the chunk record by record).
        """
        if not self.fast or self.keep_order or not index:
            return None
        arr = np.frombuffer(raw, dtype=np.uint8)
        size = len(arr)
        taken, spans = {}, []
        for cid, offsets in index.items():
            if not len(offsets):
                return None
            offsets = np.sort(offsets.astype(np.int64))
            if offsets[0] < 0 or offsets[-1] + 31 > size:
                return None
            head = _rows(arr, offsets, 0, 31)
            if np.any(head[:, 0] != MESSAGE):
                return None
            length = head[:, 1:9].copy().view('<u8')[:, 0]
            if np.any(head[:, 9:11].copy().view('<u2')[:, 0] != cid) or np.any(length < 22) \
                    or np.any(length > size):
                return None
            ends = offsets + 9 + length.astype(np.int64)
            if ends[-1] > size or np.any(ends > size):
                return None
            seq = head[:, 11:15].copy().view('<u4')[:, 0]
            log = head[:, 15:23].copy().view('<u8')[:, 0]
            pub = head[:, 23:31].copy().view('<u8')[:, 0]
            if np.all(length == length[0]):
                data = _rows(arr, offsets, 31, 9 + int(length[0]))
            else:
                data = [bytes(raw[a + 31:b]) for a, b in zip(offsets.tolist(), ends.tolist())]
            taken[cid] = (log, data, seq, pub)
            spans.append((offsets, ends))
        starts = np.concatenate([a for a, _b in spans])
        ends = np.concatenate([b for _a, b in spans])
        order = np.argsort(starts, kind='stable')
        starts, ends = starts[order], ends[order]
        if np.any(starts[1:] < ends[:-1]):
            return None  # records overlap: not an index of this chunk
        # What lies between the indexed messages must be whole records that are not messages
        # (schemas, channels); any message there would be missed: parse it all the slow way.
        edges = np.concatenate(([0], ends))
        nexts = np.concatenate((starts, [size]))
        open_ = nexts > edges
        gaps = zip(edges[open_].tolist(), nexts[open_].tolist())
        others = []
        try:
            for a, b in gaps:
                for opcode, body, end in _records(raw, a, b):
                    if opcode in (MESSAGE, 0):
                        return None
                    others.append((opcode, body, end))
        except _Truncated:
            return None
        for cid, block in taken.items():
            self.blocks.setdefault(cid, []).append(block)
            self.count += len(block[0])
        return others

    def record(self, file, opcode, buf, body, end, offset):
        try:
            if opcode == MESSAGE:
                cid, seq, log_time, publish = _MESSAGE.unpack_from(buf, body)
                store = self.messages.get(cid)
                if store is None:
                    store = self.messages[cid] = ([], [], [], [])
                store[0].append(log_time)
                store[1].append(bytes(buf[body + 22:end]))
                store[2].append(seq)
                store[3].append(publish)
                if self.keep_order:
                    self.order.setdefault(cid, []).append(self.count)
                self.count += 1
            elif opcode == CHANNEL:
                cid, schema_id = struct.unpack_from('<HH', buf, body)
                topic, pos = _string(buf, body + 4, end)
                encoding, pos = _string(buf, pos, end)
                (meta_len,) = struct.unpack_from('<I', buf, pos)
                meta, pos, stop = {}, pos + 4, pos + 4 + meta_len
                if stop > end:
                    raise struct.error('channel metadata runs past its record')
                while pos < stop:
                    key, pos = _string(buf, pos, stop)
                    meta[key], pos = _string(buf, pos, stop)
                known = self.channels.setdefault(cid, (topic, schema_id, encoding, meta))
                if known[0] != topic:
                    # Files of one bag (a split) share their channels; two files whose
                    # channel ids name different topics are of different runs, and would be
                    # merged by id into topics neither recorded.
                    raise InputError(f'channel {cid} is {known[0]} in one file of the bag and '
                                     f'{topic} in another: files of different runs')
                self.messages.setdefault(cid, ([], [], [], []))
            elif opcode == SCHEMA:
                (sid,) = struct.unpack_from('<H', buf, body)
                name, pos = _string(buf, body + 2, end)
                encoding, pos = _string(buf, pos, end)
                (n,) = struct.unpack_from('<I', buf, pos)
                if pos + 4 + n > end:
                    raise struct.error('schema data runs past its record')
                self.schemas.setdefault(sid, (name, encoding, bytes(buf[pos + 4:pos + 4 + n])))
        except (struct.error, UnicodeDecodeError) as exc:
            raise InputError(f'{file}: malformed record (opcode {opcode:#04x}) at byte '
                             f'{offset}: {exc}') from None


def _message_indexes(buf, pos):
    """The message index records right after a chunk (ending at ``pos``): {channel id:
    offsets (uint64)}; what is cut off or malformed ends them (the chunk is then parsed
    record by record)."""
    index = {}
    size = len(buf)
    while pos + 9 <= size and buf[pos] == MESSAGE_INDEX:
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        body, end = pos + 9, pos + 9 + length
        if length < 6 or end > size:
            break
        cid, n = struct.unpack_from('<HI', buf, body)
        if n % 16 or 6 + n > length or cid in index:
            return {}
        pairs = np.frombuffer(buf, dtype='<u8', count=n // 8, offset=body + 6)
        index[cid] = pairs[1::2]
        pos = end
    return index


def scan_mcap(file, collector, lenient=False):
    """
    Read every record of one ``.mcap`` file into ``collector``.

    Returns ``(complete, end, reason)``: whether the file ends with a footer and magic, the
    offset after the last complete record read (where a torn file stops) and, for a torn
    file, why it stops. A chunk that breaks the size limits is always an InputError; with
    ``lenient``, a chunk that is corrupt in any other way (a torn write leaves one at the end)
    ends the scan like a cut-off record instead.
    """
    buf = memoryview(read_bytes(file, str(file), MCAP_BYTES, 'an .mcap file'))
    if len(buf) < len(MAGIC):
        return False, 0, f'{len(buf)} bytes, shorter than the MCAP magic'
    if bytes(buf[:8]) != MAGIC:
        raise InputError(f'{file}: not an MCAP file (no MCAP magic at the start)')
    pos = 8
    try:
        for opcode, body, end in _records(buf, 8, len(buf)):
            offset = body - _RECORD.size
            if opcode == CHUNK:
                try:
                    raw = memoryview(decompress_chunk(file, offset, buf, body, end))
                except ChunkLimitError:
                    raise
                except InputError as exc:
                    if not lenient:
                        raise
                    return False, pos, str(exc).removeprefix(f'{file}: ')
                others = collector.bulk(raw, _message_indexes(buf, end)) if collector.fast \
                    else None
                if others is not None:
                    for inner, ibody, iend in others:  # schemas, channels
                        collector.record(file, inner, raw, ibody, iend, offset)
                    pos = end
                    continue
                try:
                    for inner, ibody, iend in _records(raw, 0, len(raw)):
                        if inner == 0:
                            raise InputError(f'{file}: chunk at byte {offset}: invalid record '
                                             f'opcode 0 at byte {ibody - 9} of its data')
                        collector.record(file, inner, raw, ibody, iend, offset)
                except _Truncated:
                    raise InputError(f'{file}: chunk at byte {offset}: records run past its '
                                     'end (corrupt data)') from None
            elif opcode == FOOTER:
                if end <= len(buf) - 8 and bytes(buf[-8:]) == MAGIC:
                    return True, end, ''
                return False, end, 'the magic after the footer is cut off'
            elif opcode == 0:
                if lenient:
                    return False, pos, f'invalid record opcode 0 at byte {offset}'
                raise InputError(f'{file}: invalid record opcode 0 at byte {offset}')
            else:
                collector.record(file, opcode, buf, body, end, offset)
            pos = end
    except _Truncated as exc:
        return False, pos, f'cut off inside the record at byte {exc.args[0]}'
    return False, pos, 'no footer'


def _mcap_files(path):
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return [path]
    if not path.is_dir():
        raise ValueError(f'bag {path}: no such bag directory or .mcap file')
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise ValueError(f'bag {path}: holds no .mcap file')
    for file in files:  # a link to /dev/zero or a FIFO is refused before anything reads it
        check_file(file, f'bag {path}: {file.name}', MCAP_BYTES, 'an .mcap file')
    listed = _listed_files(path)
    extra = [f.name for f in files if f.name not in listed]
    if listed and extra and len(extra) < len(files):
        # A file beside the bag's own was merged into it by channel id, and scored as one run.
        raise ValueError(f'bag {path}: {", ".join(extra)} is not one of the files its '
                         f'metadata.yaml lists ({", ".join(sorted(listed))}): a file of another '
                         'run? Move it out (or score it on its own)')
    return files


def metadata_text(bag_dir):
    """A bag's ``metadata.yaml`` text; InputError when it is no regular file of at most
    1 MB (a FIFO there would block the read, /dev/zero never end it)."""
    return read_text(bag_dir / 'metadata.yaml', f'bag {bag_dir}: metadata.yaml', CONFIG_BYTES,
                     'a rosbag2 metadata.yaml')


def _listed_files(path):
    """The .mcap files a bag's metadata.yaml lists (``relative_file_paths``), by name; empty
    when it has none or cannot be read (the files found are then the bag)."""
    if not (Path(path) / 'metadata.yaml').exists():
        return set()
    try:
        from ..safe_yaml import loads
        info = loads(metadata_text(Path(path)), f'bag {path}: metadata.yaml')
        names = info['rosbag2_bagfile_information']['relative_file_paths']
        return {Path(str(n)).name for n in names if str(n).endswith('.mcap')}
    except (InputError, OSError, KeyError, TypeError):
        return set()


def read_bag(path):
    """Read and decode a bag directory (or a single ``.mcap`` file)."""
    path = Path(path)
    bag = Bag(path)
    collector = _Collector(fast=True)
    for file in _mcap_files(path):
        try:
            complete, _end, reason = scan_mcap(file, collector, lenient=True)
        except InputError as exc:
            if str(exc).startswith('channel '):  # files of two runs (the collector's check)
                raise InputError(f'bag {path}: {file.name}: {exc}') from None
            raise
        if not complete:
            bag.truncated = True
            warnings.warn(f'bag {file}: ends early ({reason}: cut short by a crash?); reading '
                          'what it holds (`kaplan-fcr bag recover` repairs the file)',
                          stacklevel=2)
    for cid, (topic, schema_id, _enc, _meta) in collector.channels.items():
        msgtype = collector.schemas.get(schema_id, ('',))[0]
        stamps, blobs = collector.stamps_and_data(cid)
        try:
            if msgtype == FLOAT64:
                values = cdr.decode_float64_batch(blobs) if len(blobs) else np.empty(0)
            elif msgtype == BOOL:
                values = cdr.decode_bool_batch(blobs) if len(blobs) else \
                    np.empty(0, dtype=bool)
            elif msgtype == CLOCK:
                values = cdr.decode_clock_batch(blobs) if len(blobs) else \
                    np.empty(0, dtype=np.int64)
            elif msgtype == STRING:
                values = [cdr.decode_string(bytes(b)) for b in blobs]
            else:
                continue
        except ValueError as exc:
            raise InputError(f'bag {path}: topic {topic} ({msgtype}): {exc}') from None
        order = np.argsort(stamps, kind='stable')
        if isinstance(values, list):
            values = [values[i] for i in order]
        else:
            values = values[order]
        bag.topics[topic] = (stamps[order], values)
        bag.types[topic] = msgtype
    return bag
