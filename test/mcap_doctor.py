"""
A bag's ``.mcap`` file checked with the mcap library's own parsers, as ``mcap doctor`` checks
a file (the Python library has no doctor of its own): every record parses, chunk CRCs hold,
and the summary agrees with the data section (schemas, channels, statistics, chunk indexes,
message indexes, metadata indexes, summary offsets, the summary CRC). Used by
test_bag_selfdescribing.py on in-process, shipped and graph bags.
"""

import struct
import zlib
from collections import Counter
from io import BytesIO

from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Message, MessageIndex,
                          Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap_ros2.decoder import DecoderFactory

_OPCODE_OF = {Schema: Opcode.SCHEMA, Channel: Opcode.CHANNEL, Statistics: Opcode.STATISTICS,
              ChunkIndex: Opcode.CHUNK_INDEX, MetadataIndex: Opcode.METADATA_INDEX,
              SummaryOffset: Opcode.SUMMARY_OFFSET}


def _records_at(buf, start, end):
    """The records of ``buf[start:end]`` as the mcap library parses them."""
    stream = BytesIO(bytes(buf[start:end]))
    reader = StreamReader(stream, skip_magic=True, emit_chunks=True, validate_crcs=True)
    out = []
    it = iter(reader.records)
    while stream.tell() < end - start:
        out.append(next(it))
    return out


def _record_at(buf, offset):
    (length,) = struct.unpack_from('<Q', buf, offset + 1)
    (record,) = _records_at(buf, offset, offset + 9 + length)
    return record


def check_mcap(path):
    """
    Check one ``.mcap`` file; raise AssertionError naming the first disagreement. Returns
    ``{'messages': Counter(topic -> n), 'metadata': {name: {key: value}}, 'channels': {topic:
    Channel}}``.
    """
    buf = open(path, 'rb').read()
    # 1. Linear pass over the whole file: magic, every record, chunk and data CRCs.
    schemas, channels, metadata, messages = {}, {}, {}, Counter()
    footer = None
    in_data = True  # the records before DataEnd; the summary section follows it
    with open(path, 'rb') as fh:
        for record in StreamReader(fh, validate_crcs=True).records:
            if isinstance(record, DataEnd):
                in_data = False
            elif not in_data:
                if isinstance(record, Footer):
                    footer = record
                continue
            elif isinstance(record, Schema):
                assert schemas.setdefault(record.id, record) == record, f'schema {record.id}'
            elif isinstance(record, Channel):
                assert record.schema_id in schemas, f'channel {record.topic}: no schema first'
                assert channels.setdefault(record.id, record) == record, f'channel {record.id}'
            elif isinstance(record, Message):
                assert record.channel_id in channels, 'message before its channel'
                messages[record.channel_id] += 1
            elif isinstance(record, Metadata):
                metadata[record.name] = record
    assert footer is not None, f'{path}: no footer'
    # 2. The summary, as the seeking reader finds it through the footer.
    summary = make_reader(open(path, 'rb')).get_summary()
    assert summary is not None, f'{path}: no summary'
    assert summary.schemas == schemas, 'summary schemas differ from the data section'
    assert summary.channels == channels, 'summary channels differ from the data section'
    stats = summary.statistics
    assert stats.message_count == sum(messages.values())
    assert {c: n for c, n in stats.channel_message_counts.items() if n} == dict(messages)
    assert (stats.schema_count, stats.channel_count, stats.chunk_count, stats.metadata_count) \
        == (len(schemas), len(channels), len(summary.chunk_indexes), len(metadata))
    # 3. Every chunk index points at its chunk; every message index at its messages.
    first = last = None
    for index in summary.chunk_indexes:
        chunk = _record_at(buf, index.chunk_start_offset)
        assert isinstance(chunk, Chunk), f'chunk index at {index.chunk_start_offset}'
        length = 9 + struct.unpack_from('<Q', buf, index.chunk_start_offset + 1)[0]
        assert length == index.chunk_length
        assert (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size,
                chunk.compression, len(chunk.data)) == (
            index.message_start_time, index.message_end_time, index.uncompressed_size,
            index.compression, index.compressed_size), f'chunk at {index.chunk_start_offset}'
        inner = breakup_chunk(chunk, validate_crc=True)
        by_offset = {}
        pos = 0
        data_stream, data_len = get_chunk_data_stream(chunk, validate_crc=True)
        data = data_stream.read(data_len)
        for record in inner:  # offsets of the records inside the decompressed chunk
            (rlen,) = struct.unpack_from('<Q', data, pos + 1)
            by_offset[pos] = record
            pos += 9 + rlen
        assert pos == len(data) == chunk.uncompressed_size
        times = [r.log_time for r in inner if isinstance(r, Message)]
        assert (min(times), max(times)) == (chunk.message_start_time, chunk.message_end_time)
        first = min(times) if first is None else min(first, min(times))
        last = max(times) if last is None else max(last, max(times))
        end = index.chunk_start_offset + index.chunk_length
        indexes = _records_at(buf, end, end + index.message_index_length)
        assert {i.channel_id for i in indexes} == set(index.message_index_offsets)
        seen = Counter()
        offset = end
        for mindex in indexes:
            assert isinstance(mindex, MessageIndex)
            assert index.message_index_offsets[mindex.channel_id] == offset
            offset += 9 + struct.unpack_from('<Q', buf, offset + 1)[0]
            for log_time, at in mindex.records:
                message = by_offset[at]
                assert isinstance(message, Message) and message.log_time == log_time \
                    and message.channel_id == mindex.channel_id, f'message index {at}'
                seen[mindex.channel_id] += 1
        assert seen == Counter(r.channel_id for r in inner if isinstance(r, Message))
    assert (stats.message_start_time, stats.message_end_time) == (first, last)
    # 4. Metadata indexes point at their records.
    assert {m.name for m in summary.metadata_indexes} == set(metadata)
    for mindex in summary.metadata_indexes:
        record = _record_at(buf, mindex.offset)
        assert isinstance(record, Metadata) and record.name == mindex.name
        assert 9 + struct.unpack_from('<Q', buf, mindex.offset + 1)[0] == mindex.length
        assert record == metadata[mindex.name]
    # 5. Summary offsets: each group holds exactly the summary's records of its opcode.
    footer_at = len(buf) - 8 - 29
    offsets = _records_at(buf, footer.summary_offset_start, footer_at)
    groups = {}
    for item in offsets:
        assert isinstance(item, SummaryOffset)
        group = _records_at(buf, item.group_start, item.group_start + item.group_length)
        assert all(_OPCODE_OF[type(r)] == item.group_opcode for r in group), item
        if group:
            groups[item.group_opcode] = group
    everything = _records_at(buf, footer.summary_start, footer.summary_offset_start)
    by_opcode = Counter(_OPCODE_OF[type(r)] for r in everything)
    assert {op: len(g) for op, g in groups.items()} == dict(by_opcode)
    # 6. The summary CRC (from the summary start through the footer's offset field).
    assert footer.summary_crc == zlib.crc32(buf[footer.summary_start:footer_at + 1 + 8 + 16])
    # 7. Every message decodes with its ros2msg schema.
    decoded = Counter()
    with open(path, 'rb') as fh:
        for _s, channel, _m, _d in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded[channel.topic] += 1
    topics = Counter({channels[c].topic: n for c, n in messages.items()})
    assert decoded == topics
    return {'messages': topics, 'channels': {c.topic: c for c in channels.values()},
            'metadata': {name: dict(m.metadata) for name, m in metadata.items()}}
