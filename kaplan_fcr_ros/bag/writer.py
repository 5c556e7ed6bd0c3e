"""
Write rosbag2 bags with MCAP storage: a directory with ``metadata.yaml`` (rosbag2 format
version 9) and one ``.mcap`` file with zstd-compressed chunks, ros2msg schemas and CDR data.

The same writer serves the in-process runner (``write_run``: whole columns of messages,
``BagWriter.write_columns``, records built in numpy, no per-message Python) and the ROS
recorder (``BagWriter.write`` with CDR bytes as received); both write the same message records
(channel, sequence, log and publish time, bytes). Message indexes are the largest part of a
bag (16 uncompressed bytes per message, three times the compressed chunks): the format needs
them (rosbags counts a chunk's messages per topic from them), so they stay.

Crash safety: the ``.mcap`` file is written by our own chunk writer (:class:`McapFile`, the
record layout of the MCAP specification, records built with the mcap library's public record
classes). Every ``flush`` closes the open chunk and writes it, its message indexes and a
complete summary and footer in one pass at the end of the data section, then rewrites
``metadata.yaml``; the next chunk overwrites that summary. So after a crash at any moment
but the write itself the bag is a complete, valid MCAP file holding everything flushed, that
rosbags and the mcap library open, with ``metadata.yaml`` agreeing with it;
:func:`kaplan_fcr_ros.bag.recover.recover_bag` repairs a file cut inside that write.

The bag carries its own description, as rosbag2's MCAP storage plugin writes it: a Metadata
record named ``rosbag2`` whose ``serialized_metadata`` is the ``metadata.yaml`` content (the
part under ``rosbag2_bagfile_information``), indexed in the summary. Each flush writes it anew
after the chunks (the next flush overwrites it with the summary), so it always agrees with the
file. Each channel's ``offered_qos_profiles`` holds the QoS its publishers offer: the graph's
recorder asks the graph (ros/offered_qos.py), the in-process writer states the profiles the
nodes publish with (``topics.qos_profile``).
"""

import json
import math
import os
import shutil
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)

from .. import __version__
from ..procs import interrupt_deferred
from ..topics import ALL_TOPICS, BOOL, CLOCK, FLOAT64, SIGNAL_TOPICS, absolute, qos_profile
from . import cdr

NS_PER_TICK = 10_000_000
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml when present: 10x faster
#: metadata.yaml is rewritten on a flush at most this often (0: at every flush, so that it
#: always agrees with the flushed ``.mcap`` file).
METADATA_EVERY_S = 0.0
MAGIC = b'\x89MCAP0\r\n'
#: Uncompressed chunk size (bytes) and zstd level of every bag (bench/bench_bag.py measures
#: the alternatives: larger chunks and higher levels gain little on these data; level 3 made
#: bags 3 % smaller and took a third longer to write than level 1).
CHUNK_SIZE = 1 << 20
ZSTD_LEVEL = 1
#: write_columns flushes (chunks, summary, metadata.yaml to disk) when this much is pending.
FLUSH_BYTES = 32 << 20
_MESSAGE = struct.Struct('<BQHIQQ')  # opcode, record length, channel, sequence, log, publish
_MESSAGE_HEAD = _MESSAGE.size - 9  # message fields before the data


def _record(record):
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapFile:
    """
    An MCAP file being written: chunked (zstd), indexed, with a summary after every flush.

    Schemas and channels take the ids given (``recover_bag`` keeps a torn file's ids).
    Messages are written byte for byte as given.
    """

    def __init__(self, stream, chunk_size=CHUNK_SIZE, profile='ros2',
                 library=f'kaplan_fcr_ros {__version__}', compression='zstd',
                 compression_level=ZSTD_LEVEL):
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compressor = zstandard.ZstdCompressor(level=compression_level) \
            if compression == 'zstd' else None
        head = MAGIC + _record(Header(profile=profile, library=library))
        stream.write(head)
        self._data_end = len(head)  # where the summary of the flushed data starts
        self._schemas = {}  # id -> record bytes
        self._channels = {}
        self._chunk_indexes = bytearray()
        self._chunk_count = 0
        self._counts = {}  # channel id -> messages
        self._message_count = 0
        self._start = None
        self._end = None
        self._pending = []  # closed chunks (their records) not yet on disk
        self._pending_bytes = 0
        self._metadata = {}  # name -> callable giving the record's {key: value} at a flush
        self._reset_chunk()
        self.finished = False
        self.flush()  # a valid (empty) MCAP file from the start

    def _reset_chunk(self):
        self._buf = bytearray()
        # channel id -> message index blocks of the open chunk, in file order: (m, 2) uint64
        # arrays of (log_time, offset) from add_messages, and always last a flat list
        # [log_time, offset, ...] that add_message extends
        self._index = {}
        self._open_counts = {}  # channel id -> messages in the open chunk
        self._chunk_start = None
        self._chunk_end = None

    def add_schema(self, schema_id, name, encoding, data):
        record = _record(Schema(id=schema_id, name=name, encoding=encoding, data=data))
        self._schemas[schema_id] = record
        self._buf += record
        return schema_id

    def add_channel(self, channel_id, schema_id, topic, message_encoding, metadata):
        record = _record(Channel(id=channel_id, schema_id=schema_id, topic=topic,
                                 message_encoding=message_encoding, metadata=dict(metadata)))
        self._channels[channel_id] = record
        self._counts.setdefault(channel_id, 0)
        self._buf += record
        return channel_id

    def set_metadata(self, name, source):
        """
        Write a Metadata record ``name`` at every flush: ``source()`` gives its ``{key:
        value}`` strings then (after the open chunk is closed, so it can describe every
        message on disk). It is the last record of the data section, indexed in the summary,
        and the next flush writes over it.
        """
        self._metadata[name] = source

    def add_message(self, channel_id, log_time, data, publish_time, sequence=0):
        """Append one message record (the data bytes as given) to the open chunk."""
        buf = self._buf
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = [[]]
            self._open_counts[channel_id] = 0
        index[-1] += (log_time, len(buf))
        buf += _MESSAGE.pack(5, _MESSAGE_HEAD + len(data), channel_id, sequence, log_time,
                             publish_time)
        buf += data
        self._counts[channel_id] += 1
        self._open_counts[channel_id] += 1
        if self._chunk_start is None:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        if len(buf) >= self._chunk_size:
            self._close_chunk()

    def add_messages(self, channel_id, log_times, data, publish_times=None, sequences=0):
        """
        Append the messages of one channel at once to the open chunk: ``data`` an (m, size)
        uint8 array (one message per row, all of one size), ``log_times`` (m,) ns,
        ``publish_times`` (default: the log times), ``sequences`` (m,) or the first sequence
        number of consecutive ones. The records are built in one numpy pass, the same bytes
        :meth:`add_message` writes one by one. The chunk is not closed here (a caller writing
        several channels over one time window closes it with :meth:`end_chunk`).
        """
        data = np.ascontiguousarray(data, dtype=np.uint8)
        m, size = data.shape
        if m == 0:
            return
        log_times = np.asarray(log_times, dtype='<u8')
        publish_times = log_times if publish_times is None else \
            np.asarray(publish_times, dtype='<u8')
        if np.ndim(sequences) == 0:
            sequences = np.arange(int(sequences), int(sequences) + m, dtype='<u4')
        else:
            sequences = np.asarray(sequences, dtype='<u4')
        width = _MESSAGE.size + size
        rec = np.empty((m, width), dtype=np.uint8)
        rec[:, :11] = np.frombuffer(struct.pack('<BQH', Opcode.MESSAGE, _MESSAGE_HEAD + size,
                                                channel_id), dtype=np.uint8)
        rec[:, 11:15] = sequences.view(np.uint8).reshape(m, 4)
        rec[:, 15:23] = log_times.view(np.uint8).reshape(m, 8)
        rec[:, 23:31] = publish_times.view(np.uint8).reshape(m, 8)
        rec[:, 31:] = data
        buf = self._buf
        block = np.empty((m, 2), dtype='<u8')
        block[:, 0] = log_times
        block[:, 1] = np.arange(len(buf), len(buf) + m * width, width, dtype='<u8')
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
            self._open_counts[channel_id] = 0
        elif index[-1]:
            index[-1] = np.asarray(index[-1], dtype='<u8')
        else:
            index.pop()
        index += (block, [])
        buf += rec.data
        self._counts[channel_id] += m
        self._open_counts[channel_id] += m
        first, last = int(log_times.min()), int(log_times.max())
        if self._chunk_start is None:
            self._chunk_start, self._chunk_end = first, last
        else:
            self._chunk_start = min(self._chunk_start, first)
            self._chunk_end = max(self._chunk_end, last)

    @property
    def pending_bytes(self):
        """Bytes of closed chunks held in memory until the next flush."""
        return self._pending_bytes

    def end_chunk(self):
        """Close the open chunk (compress it, index it); it is written at the next flush."""
        self._close_chunk()

    def _close_chunk(self):
        if not self._index:
            return  # schemas and channels alone stay for the next chunk (and the summary)
        raw = self._buf  # a new buffer is started below: no copy needed
        if self._compressor is not None:
            data = self._compressor.compress(raw)
        else:
            data = raw
        compression = self._compression if self._compressor is not None else ''
        comp = compression.encode()
        offset = self._data_end + self._pending_bytes
        chunk = (struct.pack('<BQQQQI', Opcode.CHUNK, 8 * 3 + 4 + 4 + len(comp) + 8 + len(data),
                             self._chunk_start, self._chunk_end, len(raw), zlib.crc32(raw))
                 + struct.pack('<I', len(comp)) + comp + struct.pack('<Q', len(data)))
        chunk_length = len(chunk) + len(data)
        indexes = bytearray()
        offsets = {}
        index_start = offset + chunk_length
        for cid, blocks in self._index.items():
            offsets[cid] = index_start + len(indexes)
            if len(blocks) == 1:
                pairs = struct.pack(f'<{len(blocks[0])}Q', *blocks[0])
            else:
                pairs = b''.join(np.asarray(b, dtype='<u8').tobytes() for b in blocks)
            indexes += struct.pack('<BQHI', Opcode.MESSAGE_INDEX, 2 + 4 + len(pairs), cid,
                                   len(pairs))
            indexes += pairs
        self._pending += (chunk, data, indexes)
        self._pending_bytes += chunk_length + len(indexes)
        self._chunk_indexes += _record(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=offset, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=len(indexes),
            compression=compression, compressed_size=len(data), uncompressed_size=len(raw)))
        self._chunk_count += 1
        self._message_count += sum(self._open_counts.values())
        if self._start is None or self._chunk_start < self._start:
            self._start = self._chunk_start
        if self._end is None or self._chunk_end > self._end:
            self._end = self._chunk_end
        self._reset_chunk()

    def _summary(self, start, metadata_indexes=b'', metadata_count=0):
        groups = [(Opcode.SCHEMA, b''.join(self._schemas.values())),
                  (Opcode.CHANNEL, b''.join(self._channels.values())),
                  (Opcode.STATISTICS, _record(Statistics(
                      message_count=self._message_count, schema_count=len(self._schemas),
                      channel_count=len(self._channels), attachment_count=0,
                      metadata_count=metadata_count, chunk_count=self._chunk_count,
                      message_start_time=self._start or 0, message_end_time=self._end or 0,
                      channel_message_counts={c: n for c, n in self._flushed_counts.items()}))),
                  (Opcode.CHUNK_INDEX, bytes(self._chunk_indexes)),
                  (Opcode.METADATA_INDEX, metadata_indexes)]
        body = bytearray()
        offsets = bytearray()
        for opcode, data in groups:
            if data:
                offsets += _record(SummaryOffset(group_opcode=opcode,
                                                 group_start=start + len(body),
                                                 group_length=len(data)))
                body += data
        offset_start = start + len(body)
        body += offsets
        footer_head = struct.pack('<BQQQ', Opcode.FOOTER, 20, start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(body))
        return bytes(body) + footer_head + struct.pack('<I', crc) + MAGIC

    @property
    def start_time(self):
        """First log time (ns) of the messages on disk, None before the first flush."""
        return self._start

    @property
    def end_time(self):
        return self._end

    @property
    def flushed_counts(self):
        return self._flushed_counts

    @property
    def _flushed_counts(self):
        counts = dict(self._counts)
        for cid, n in self._open_counts.items():  # still in the open chunk: not flushed
            counts[cid] -= n
        return counts

    def flush(self, io=None):
        """
        Close the open chunk; write it, the summary and the footer; push to disk. With
        ``io`` (a callable taking a function), the file writing is handed to it (a background
        thread: the in-memory part stays here, ordered).
        """
        self._close_chunk()
        summary_start = self._data_end + self._pending_bytes
        records, indexes = bytearray(), bytearray()
        for name, source in self._metadata.items():
            record = _record(Metadata(name=name, metadata=dict(source())))
            indexes += _record(MetadataIndex(offset=summary_start + len(records),
                                             length=len(record), name=name))
            records += record
        tail = bytes(records) + _record(DataEnd(data_section_crc=0))
        pieces = self._pending + [tail + self._summary(summary_start + len(tail), bytes(indexes),
                                                        len(self._metadata))]
        offset = self._data_end
        self._data_end = summary_start
        self._pending = []
        self._pending_bytes = 0

        def write():
            # the closed chunks, then the data end, summary and footer, in order at the end
            # of the data on disk (over the previous summary)
            self._stream.seek(offset)
            for piece in pieces:
                self._stream.write(piece)
            self._stream.truncate()
            self._stream.flush()
        if io is None:
            write()
        else:
            io(write)

    def finish(self, io=None):
        if not self.finished:
            self._close_chunk()
            # Schemas and channels of topics without messages go into the data section
            # outside any chunk, so that every record of the summary has its original there.
            if self._buf:
                self._pending.append(bytes(self._buf))
                self._pending_bytes += len(self._buf)
                self._buf = bytearray()
            self.flush(io)
            self.finished = True


_QOS_TEXT = {}


def _qos_text(profiles):
    """The ``offered_qos_profiles`` YAML of a channel (a few distinct lists, dumped once)."""
    key = json.dumps(profiles, default=str)
    text = _QOS_TEXT.get(key)
    if text is None:
        text = _QOS_TEXT[key] = yaml.dump(profiles, Dumper=_DUMPER, sort_keys=False)
    return text


def _new_bag_dir(path):
    """``path`` as a Path, refused (ValueError) when a file or a directory with files."""
    path = Path(path)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise ValueError(f'bag {path}: already exists; choose a new --out directory')
    return path


class BagWriter:
    """
    A rosbag2/MCAP bag being written.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist, or be an empty directory).
    chunk_size : int
        Uncompressed MCAP chunk size in bytes.
    name : str, optional
        The bag's name, which names its file ``<name>_0.mcap`` (default: the directory's
        name; :func:`write_run` writes under a temporary directory and renames it).
    """

    def __init__(self, path, chunk_size=CHUNK_SIZE, background=False,
                 compression_level=ZSTD_LEVEL, name=None):
        self.path = _new_bag_dir(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f'{name or self.path.name}_0.mcap'
        self._stream = open(self.mcap_path, 'wb')
        self._chunk_size = chunk_size
        self._writer = McapFile(self._stream, chunk_size=chunk_size,
                                compression_level=compression_level)
        # background: a flush only builds the records; one thread writes the files, in order
        # (the recorder flushes every second on the executor that also paces real-time ticks).
        self._io = None
        self._io_error = None
        if background:
            from concurrent.futures import ThreadPoolExecutor
            self._io = ThreadPoolExecutor(max_workers=1, thread_name_prefix='bag-io')
        self._schemas = {}
        self._channels = {}  # topic -> (channel id, msgtype, qos)
        self._counts = {}
        self._first = None
        self._last = None
        self._closed = False
        self._metadata_written = -math.inf
        self._template = None
        self._inner_template = None
        self._offered = {}  # topic -> callable giving its publishers' QoS when first written
        self._writer.set_metadata('rosbag2', self._rosbag2_record)

    def add_topic(self, name, msgtype, qos=None, offered=None):
        """
        Register a topic (absolute name) of ``msgtype``; returns its channel id. ``qos``: the
        QoS its publishers offer, one profile (dict) or a list of them. ``offered``: a
        callable giving that list from the graph instead, asked when the topic's first
        message is written (its publisher is known then), or at close for a topic without
        messages; ``qos`` stays the profile when it gives none.
        """
        if name in self._channels:
            return self._channels[name][0]
        if msgtype not in cdr.SCHEMAS:
            raise ValueError(f'topic {name}: message type {msgtype!r} is not one the bag knows '
                             f'({", ".join(cdr.SCHEMAS)})')
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.add_schema(
                len(self._schemas) + 1, msgtype, 'ros2msg', cdr.SCHEMAS[msgtype].encode())
        qos = qos or qos_profile(next((t for t in ALL_TOPICS if t.msgtype == msgtype),
                                      SIGNAL_TOPICS[0]))
        profiles = list(qos) if isinstance(qos, (list, tuple)) else [qos]
        cid = len(self._channels) + 1
        self._channels[name] = (cid, msgtype, profiles)
        self._counts[name] = 0
        if offered is None:
            self._add_channel(name)
        else:
            self._offered[name] = offered
        return cid

    def _add_channel(self, name):
        """Write the channel record of ``name`` (its QoS asked of ``offered`` if given)."""
        cid, msgtype, profiles = self._channels[name]
        offered = self._offered.pop(name, None)
        if offered is not None:
            try:
                found = offered()
            except Exception:  # noqa: BLE001 - the graph gone (a context shut down at Ctrl-C):
                found = None   # the QoS is a description, the bag closes whatever happens
            profiles = list(found or profiles)
            self._channels[name] = (cid, msgtype, profiles)
        qos_text = _qos_text(profiles)
        self._writer.add_channel(cid, self._schemas[msgtype], name, 'cdr',
                                 {'offered_qos_profiles': qos_text})

    def write(self, name, stamp_ns, data):
        """Write one CDR message (bytes) on a registered topic at ``stamp_ns``."""
        if name in self._offered:
            self._add_channel(name)
        cid = self._channels[name][0]
        self._writer.add_message(cid, stamp_ns, data, stamp_ns, self._counts[name])
        self._counts[name] += 1
        if self._first is None or stamp_ns < self._first:
            self._first = stamp_ns
        if self._last is None or stamp_ns > self._last:
            self._last = stamp_ns

    def write_columns(self, columns):
        """
        Write whole columns of fixed-size CDR messages at once (the in-process path).

        ``columns`` is a list of ``(name, stamps, data)``: a registered topic, its stamps (ns,
        non-decreasing) and its messages as an (n, size) uint8 array, one per stamp (the
        ``cdr.*_batch`` encoders make them). Each topic's sequence numbers continue its count;
        the publish time is the stamp. The same message records as :meth:`write` one by one,
        cut into chunks by time: each chunk holds one time window of every column, topic by
        topic within it (compresses better than interleaved ticks), about ``chunk_size``
        bytes uncompressed. What is written is flushed whenever ``FLUSH_BYTES`` of closed chunks
        have piled up, so a crash half-way leaves a valid bag of the windows written.
        """
        prepared = []
        total = 0
        for name, stamps, data in columns:
            if name in self._offered:
                self._add_channel(name)
            cid = self._channels[name][0]
            stamps = np.asarray(stamps, dtype=np.int64)
            data = np.ascontiguousarray(data, dtype=np.uint8)
            if data.ndim != 2 or len(data) != len(stamps):
                raise ValueError(f'topic {name}: {len(stamps)} stamps and data of shape '
                                 f'{data.shape}; expected one row of message bytes per stamp')
            if len(stamps) and (stamps[0] < 0 or np.any(np.diff(stamps) < 0)):
                raise ValueError(f'topic {name}: stamps must be >= 0 and non-decreasing')
            if len(stamps):
                prepared.append((name, cid, stamps, data))
                total += len(stamps) * (_MESSAGE.size + data.shape[1])
        if not prepared:
            return
        longest = max(prepared, key=lambda c: len(c[2]))[2]
        windows = max(1, math.ceil(total / self._chunk_size))
        cuts = np.unique(longest[np.linspace(0, len(longest), windows + 1)[1:-1].astype(int)])
        bounds = [np.concatenate(([0], np.searchsorted(stamps, cuts), [len(stamps)]))
                  for _n, _c, stamps, _d in prepared]
        writer = self._writer
        for w in range(len(cuts) + 1):
            for (name, cid, stamps, data), edge in zip(prepared, bounds):
                a, b = edge[w], edge[w + 1]
                if b > a:
                    writer.add_messages(cid, stamps[a:b], data[a:b], sequences=self._counts[name])
                    self._counts[name] += b - a
            writer.end_chunk()
            if writer.pending_bytes >= FLUSH_BYTES:
                self.flush()
        first = min(int(c[2][0]) for c in prepared)
        last = max(int(c[2][-1]) for c in prepared)
        self._first = first if self._first is None else min(self._first, first)
        self._last = last if self._last is None else max(self._last, last)

    def flush(self):
        """
        Close the open chunk, write it with a complete summary and footer, push it to disk and
        rewrite metadata.yaml (crash safety: a bag cut short afterwards is a valid bag holding
        everything written up to here, and metadata.yaml agrees with it).
        """
        if self._closed:
            return
        self._check_io()
        self._writer.flush(self._submit if self._io else None)
        if time.monotonic() - self._metadata_written >= METADATA_EVERY_S:
            self._write_metadata()

    def _submit(self, job):
        def run():
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - reported by the next flush or close
                self._io_error = exc
        self._io.submit(run)

    def _check_io(self):
        if self._io_error is not None:
            exc, self._io_error = self._io_error, None
            raise OSError(f'bag {self.path}: writing failed: {exc}') from exc

    def _topics(self):
        counts = self._writer.flushed_counts
        return [(name, msgtype, qos, counts.get(cid, 0))
                for name, (cid, msgtype, qos) in self._channels.items()]

    def _rosbag2_record(self):
        """The ``rosbag2`` Metadata record: metadata.yaml's content, as rosbag2 writes it."""
        topics = self._topics()
        key = tuple((name, str(qos)) for name, _m, qos, _n in topics)
        if self._inner_template is None or self._inner_template[0] != key:
            self._inner_template = (key, MetadataTemplate(self.mcap_path.name, topics,
                                                          wrapped=False))
        return {'serialized_metadata': self._inner_template[1].render(
            [n for *_x, n in topics], self._writer.start_time, self._writer.end_time)}

    def _write_metadata(self):
        self._metadata_written = time.monotonic()
        topics = self._topics()
        key = tuple((name, str(qos)) for name, _m, qos, _n in topics)
        if self._template is None or self._template[0] != key:
            self._template = (key, MetadataTemplate(self.mcap_path.name, topics))
        text = self._template[1].render([n for *_x, n in topics], self._writer.start_time,
                                        self._writer.end_time)
        tmp = self.path / 'metadata.yaml.tmp'

        def write():
            tmp.write_text(text)
            tmp.replace(self.path / 'metadata.yaml')
        if self._io is not None:
            self._submit(write)
        else:
            write()

    def close(self):
        """Finish the MCAP file (summary, index) and write metadata.yaml."""
        if self._closed:
            return
        for name in list(self._offered):  # topics without messages: their QoS as now known
            self._add_channel(name)
        self._writer.finish(self._submit if self._io else None)
        self._write_metadata()
        if self._io is not None:
            self._io.shutdown(wait=True)
            self._io = None
        self._stream.close()
        self._closed = True
        self._check_io()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def bag_info(mcap_name, topics, first, last):
    """
    The rosbag2 ``metadata.yaml`` content of a one-file bag: ``topics`` as
    ``(name, msgtype, qos, message count)`` (``qos`` one profile dict, a list of them, one
    per publisher, or None), ``first`` / ``last`` stamps (ns) or None.
    """
    first = first or 0
    duration = (last - first) if last is not None else 0
    count = sum(n for *_x, n in topics)
    return {'rosbag2_bagfile_information': {
        'version': 9,
        'storage_identifier': 'mcap',
        'relative_file_paths': [mcap_name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': first},
        'message_count': count,
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': name, 'type': msgtype, 'serialization_format': 'cdr',
                'offered_qos_profiles': _profiles(qos),
                'type_description_hash': '',
            },
            'message_count': n,
        } for name, msgtype, qos, n in topics],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': mcap_name,
                   'starting_time': {'nanoseconds_since_epoch': first},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': None,
        'ros_distro': 'kilted',
    }}


def _profiles(qos):
    if qos is None:
        return []
    return list(qos) if isinstance(qos, (list, tuple)) else [qos]


class MetadataTemplate:
    """
    ``metadata.yaml`` text of one set of topics with the counts and times left open: the
    recorder rewrites it every second, and dumping the YAML each time would cost ~15 ms.
    Rendered, it is the same text as ``yaml.dump(bag_info(...))``.
    """

    _BASE = 7_340_000_000_000_000_000  # sentinel numbers no real count or stamp reaches

    def __init__(self, mcap_name, topics, wrapped=True):
        n = len(topics)
        marked = [(name, msgtype, qos, self._BASE + i) for i, (name, msgtype, qos, _c)
                  in enumerate(topics)]
        info = bag_info(mcap_name, marked, self._BASE + n + 1, self._BASE + n + 2)
        inner = info['rosbag2_bagfile_information']
        inner['duration']['nanoseconds'] = self._BASE + n + 3
        inner['message_count'] = self._BASE + n + 4
        inner['files'][0]['duration']['nanoseconds'] = self._BASE + n + 3
        inner['files'][0]['message_count'] = self._BASE + n + 4
        # wrapped=False: the content alone, as rosbag2 serializes it into the MCAP file
        text = yaml.dump(info if wrapped else inner, Dumper=_DUMPER, sort_keys=False)
        text = text.replace('{', '{{').replace('}', '}}')
        for i in range(n + 5):
            text = text.replace(str(self._BASE + i), '{%d}' % i)
        self._format = text
        self._n = n

    def render(self, counts, first, last):
        first = first or 0
        duration = (last - first) if last is not None else 0
        return self._format.format(*counts, 0, first, 0, duration, sum(counts))


def write_metadata(bag_dir, mcap_name, topics, first, last):
    """Write ``metadata.yaml`` atomically (a temporary file renamed over it)."""
    bag_dir = Path(bag_dir)
    tmp = bag_dir / 'metadata.yaml.tmp'
    tmp.write_text(yaml.dump(bag_info(mcap_name, topics, first, last), Dumper=_DUMPER,
                             sort_keys=False))
    tmp.replace(bag_dir / 'metadata.yaml')


def write_run(path, result, namespace='', results=None):
    """
    Write a :class:`~kaplan_fcr_ros.sim.runner.RunResult` as a bag at ``path``.

    Tick ``k`` is stamped ``k * 10 ms`` on ``/clock`` and on every signal topic (the topic's
    ``key`` names its signal in ``result.signals``), with sequence number ``k``: the message
    bytes the graph recorder stores for the same run. ``run/metadata`` comes first at stamp
    0; ``results`` (a JSON-serialisable object), if given, is written on
    ``evaluator/results`` at the last stamp. The columns are written whole
    (:meth:`BagWriter.write_columns`). Returns the bag path.
    """
    path = _new_bag_dir(path)
    # The bag is written under a hidden name and renamed when it is whole: a bag at ``path``
    # is always complete. Ctrl-C waits for the bag to be finished (a second one stops at
    # once); an error or a second Ctrl-C removes the part written.
    staging = path.parent / f'.{path.name}.writing-{os.getpid()}'
    with interrupt_deferred():
        try:
            with BagWriter(staging, name=path.name) as bag:
                _write_run_to(bag, result, namespace, results)
            os.replace(staging, path)  # onto an empty directory too (POSIX rename)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
    return path


def _write_run_to(bag, result, namespace='', results=None):
    """The messages of :func:`write_run` into an open :class:`BagWriter` (chunking and
    compression as ``bag`` was opened with: bench/bench_bag.py compares them)."""
    from ..topics import CLOCK_TOPIC, RESULTS, RUN_METADATA
    steps = len(result.t)
    stamps = np.arange(steps, dtype=np.int64) * NS_PER_TICK
    meta_name = absolute(RUN_METADATA.name, namespace)
    bag.add_topic(meta_name, RUN_METADATA.msgtype, qos_profile(RUN_METADATA))
    bag.write(meta_name, 0, cdr.encode_string(json.dumps(result.metadata)))
    columns = []
    for topic in (CLOCK_TOPIC,) + SIGNAL_TOPICS:
        name = absolute(topic.name, namespace)
        bag.add_topic(name, topic.msgtype, qos_profile(topic))
        values = stamps if topic is CLOCK_TOPIC else result.signals[topic.key]
        columns.append((name, stamps, cdr.encode_batch(topic.msgtype, values)))
    bag.write_columns(columns)
    if results is not None:
        res_name = absolute(RESULTS.name, namespace)
        bag.add_topic(res_name, RESULTS.msgtype, qos_profile(RESULTS))
        bag.write(res_name, int(stamps[-1]) if steps else 0,
                  cdr.encode_string(json.dumps(results)))


__all__ = ['BagWriter', 'McapFile', 'MetadataTemplate', 'write_run', 'bag_info', 'write_metadata',
           'FLOAT64', 'BOOL', 'CLOCK']
