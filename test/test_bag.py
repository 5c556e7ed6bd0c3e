"""Bags: every topic, one sample per topic per 10 ms, readable by rosbags and mcap_ros2."""

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.topics import SIGNAL_TOPICS

TOPICS = {'/clock'} | {'/' + t.name for t in SIGNAL_TOPICS}


def run_cli(tmp_path, *args):
    out = tmp_path / 'runs'
    assert main(['run', *args, '--out', str(out)]) == 0
    (bag,) = [p for p in out.iterdir() if p.is_dir()]
    return bag


@pytest.fixture(scope='module')
def sine_bag(tmp_path_factory):
    return run_cli(tmp_path_factory.mktemp('sine'), 'fcr-n-sine:10', '--load', '0.75')


def test_bag_reads_with_rosbags_anyreader(sine_bag):
    with AnyReader([sine_bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert TOPICS <= set(counts)
        assert {counts[t] for t in TOPICS} == {200 * 100}  # 20 periods of 10 s at 100 Hz
        conn = next(c for c in reader.connections if c.topic == '/plant/power')
        stamps = []
        for _c, stamp, raw in reader.messages(connections=[conn]):
            stamps.append(stamp)
            msg = reader.deserialize(raw, conn.msgtype)
        assert 20 < msg.data < 48  # MW
        assert np.all(np.diff(stamps) == 10_000_000)  # one sample per 10 ms
        meta = next(c for c in reader.connections if c.topic == '/run/metadata')
        (_c, _s, raw), = list(reader.messages(connections=[meta]))
        record = json.loads(reader.deserialize(raw, meta.msgtype).data)
        assert record['test'] == 'fcr-n-sine:10' and record['operating_point']['load_gv'] == 0.75


def test_bag_reads_with_mcap_ros2_decoder(sine_bag):
    (mcap_file,) = Path(sine_bag).glob('*.mcap')
    with open(mcap_file, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {c.topic for c in summary.channels.values()} >= TOPICS
        assert all(ch.compression == 'zstd' for ch in summary.chunk_indexes)
        values = [m.data for _s, _c, _m, m in reader.iter_decoded_messages(topics=['/fcr/frequency'])]
    assert len(values) == 20000
    assert max(values) == pytest.approx(50.1, abs=1e-6)


def test_bag_round_trips_through_own_reader(sine_bag):
    bag = read_bag(sine_bag)
    t, gv = bag.series('plant/gv_position')
    assert len(t) == 20000 and t[1] == pytest.approx(0.01)
    assert bag.metadata['capacity_mw'] > 0 and not bag.truncated


@pytest.mark.parametrize('test', ['fcr-d-up-sine:15', 'fcr-d-down-sine:10'])
def test_other_test_kinds_write_bags(tmp_path, test):
    bag = read_bag(run_cli(tmp_path, test, '--load', '0.65'))
    counts = {name: len(v[0]) for name, v in bag.topics.items()}
    assert len({counts[t] for t in TOPICS}) == 1


def test_replay_of_a_bag_runs(tmp_path, sine_bag):
    bag = read_bag(run_cli(tmp_path, f'replay:{sine_bag}', '--droop', '0.0133'))
    t, f = bag.series('fcr/frequency')
    _t0, original = read_bag(sine_bag).series('fcr/frequency')
    np.testing.assert_allclose(f, original, atol=1e-12)


def test_existing_bag_is_never_overwritten(tmp_path, sine_bag):
    from kaplan_fcr_ros.bag.writer import BagWriter
    with pytest.raises(ValueError, match='already exists'):
        BagWriter(sine_bag)


# -- crash safety, recovery and limits (issue 7) -------------------------------------------
import shutil
import struct
import time
import warnings
import zlib

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.bag.writer import BagWriter
from kaplan_fcr_ros.errors import InputError

from conftest import message_counts, metadata_counts  # noqa: E402


def _write_ticks(writer, start, stop):
    for k in range(start, stop):
        writer.write('/fcr/frequency', k * 10_000_000, cdr.encode_float64(50.0 + 1e-5 * k))
        writer.write('/plant/power', k * 10_000_000, cdr.encode_float64(float(k)))


def _open_writer(path):
    writer = BagWriter(path)
    writer.add_topic('/run/metadata', 'std_msgs/msg/String')
    writer.write('/run/metadata', 0, cdr.encode_string(json.dumps({'test': 'fcr-n-step'})))
    writer.add_topic('/fcr/frequency', 'std_msgs/msg/Float64')
    writer.add_topic('/plant/power', 'std_msgs/msg/Float64')
    return writer


def test_bag_left_by_a_crash_after_a_flush_opens_with_standard_tools(tmp_path):
    # Issue 7 "Why": after SIGKILL of the recorder rosbags said "File end magic is invalid",
    # mcap "RecordLengthLimitExceeded", and metadata.yaml counts were stale. A copy of the
    # bag taken while the writer is still open (what SIGKILL leaves) is now a valid bag.
    writer = _open_writer(tmp_path / 'live')
    _write_ticks(writer, 0, 1500)  # 15 s of two 100 Hz topics
    writer.flush()
    _write_ticks(writer, 1500, 1700)  # written after the last flush: lost in a crash
    shutil.copytree(tmp_path / 'live', tmp_path / 'crashed')
    writer.close()
    expected = {'/run/metadata': 1, '/fcr/frequency': 1500, '/plant/power': 1500}
    by_rosbags, by_mcap = message_counts(tmp_path / 'crashed')
    assert by_rosbags == expected and by_mcap == expected
    counts, duration, total = metadata_counts(tmp_path / 'crashed')
    assert counts == expected and total == 3001
    assert duration == 1499 * 10_000_000  # first stamp 0, last 14.99 s
    bag = read_bag(tmp_path / 'crashed')
    assert not bag.truncated and len(bag.series('plant/power')[1]) == 1500


def test_writer_messages_are_byte_identical_to_the_mcap_library_writer(tmp_path):
    # The bag format stays: the same schemas, channels and message records (sequence, log
    # and publish time, CDR bytes) as the mcap library's Writer produced before.
    from mcap.writer import CompressionType, Writer
    topics = [('/fcr/frequency', 'std_msgs/msg/Float64'), ('/governor/performance_mode_up',
                                                           'std_msgs/msg/Bool')]
    ours = BagWriter(tmp_path / 'ours')
    reference = tmp_path / 'reference.mcap'
    with open(reference, 'wb') as fh:
        lib = Writer(fh, compression=CompressionType.ZSTD)
        lib.start(profile='ros2')
        ids = {}
        for name, msgtype in topics:
            schema = lib.register_schema(msgtype, 'ros2msg', cdr.SCHEMAS[msgtype].encode())
            ids[name] = lib.register_channel(name, 'cdr', schema)
            ours.add_topic(name, msgtype)
        for k in range(3000):
            for seq_name, (name, msgtype) in enumerate(topics):
                data = cdr.encode_float64(50 + 0.1 * np.sin(k / 50)) if seq_name == 0 else \
                    cdr.bool_batch([k % 7 == 0])[0].tobytes()
                lib.add_message(ids[name], k * 10_000_000, data, k * 10_000_000, k)
                ours.write(name, k * 10_000_000, data)
            if k % 1000 == 999:
                ours.flush()
        lib.finish()
    ours.close()

    def messages(path):
        with open(path, 'rb') as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            assert all(c.compression == 'zstd' for c in summary.chunk_indexes)
            return [(c.topic, s.name, s.data, m.sequence, m.log_time, m.publish_time,
                     bytes(m.data)) for s, c, m in reader.iter_messages()]
    mine = messages(next((tmp_path / 'ours').glob('*.mcap')))
    assert len(mine) == 6000 and mine == messages(reference)


def _torn_copies(tmp_path):
    """A bag written in three flushes and copies cut at points inside the third flush's write
    (chunk, message index, summary, footer magic): what a kill during that write leaves."""
    writer = _open_writer(tmp_path / 'full')
    _write_ticks(writer, 0, 1000)
    writer.flush()
    _write_ticks(writer, 1000, 2000)
    writer.flush()
    second = writer._writer._data_end  # the data of two flushes end here
    _write_ticks(writer, 2000, 3000)
    writer.flush()
    writer.close()
    data = (tmp_path / 'full' / 'full_0.mcap').read_bytes()
    cuts = {'chunk': second + 600, 'index': None, 'summary': len(data) - 900,
            'magic': len(data) - 3}
    # the third chunk's message indexes: after its compressed data, before the summary
    with open(tmp_path / 'full' / 'full_0.mcap', 'rb') as fh:
        summary = make_reader(fh).get_summary()
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    cuts['index'] = last.chunk_start_offset + last.chunk_length + 40
    out = {}
    for name, cut in cuts.items():
        bag = tmp_path / f'cut_{name}'
        bag.mkdir()
        (bag / 'cut_0.mcap').write_bytes(data[:cut])
        (bag / 'metadata.yaml').write_text(
            (tmp_path / 'full' / 'metadata.yaml').read_text().replace('full_0', 'cut_0'))
        out[name] = bag
    return out


@pytest.mark.parametrize('where,ticks', [('chunk', 2000), ('index', 3000),
                                         ('summary', 3000), ('magic', 3000)])
def test_recover_bag_makes_a_torn_bag_valid_and_consistent(tmp_path, where, ticks):
    bag = _torn_copies(tmp_path)[where]
    with pytest.raises(Exception):  # what standard tools said before (issue 7)
        message_counts(bag)
    from kaplan_fcr_ros.bag.recover import recover_bag
    report = recover_bag(bag)
    assert report.repaired == ['cut_0.mcap'] and (bag / 'cut_0.mcap.torn').exists()
    # At most the data of the write in progress (one flush: 10 s here, 1 s in the recorder)
    # are lost; every complete chunk is kept.
    expected = {'/run/metadata': 1, '/fcr/frequency': ticks, '/plant/power': ticks}
    by_rosbags, by_mcap = message_counts(bag)
    assert by_rosbags == expected and by_mcap == expected
    counts, duration, total = metadata_counts(bag)
    assert counts == expected and total == 2 * ticks + 1
    assert duration == (ticks - 1) * 10_000_000
    recovered = read_bag(bag)
    assert not recovered.truncated
    t, power = recovered.series('plant/power')
    np.testing.assert_array_equal(power, np.arange(ticks, dtype=float))  # bytes kept
    assert recover_bag(bag).describe().endswith('intact, nothing to do')  # idempotent


def _library_power_writer(fh):
    """The mcap library's writer (as earlier versions recorded) with 5000 /plant/power
    samples written to ``fh`` in 20 kB zstd chunks, not finished."""
    from mcap.writer import CompressionType, Writer
    lib = Writer(fh, compression=CompressionType.ZSTD, chunk_size=20_000)
    lib.start(profile='ros2')
    schema = lib.register_schema('std_msgs/msg/Float64', 'ros2msg', b'float64 data\n')
    channel = lib.register_channel('/plant/power', 'cdr', schema)
    for k in range(5000):
        lib.add_message(channel, k * 10_000_000, cdr.encode_float64(k), k * 10_000_000, k)
    return lib


def test_recover_bag_repairs_a_bag_cut_inside_a_chunk_by_an_mcap_library_writer(tmp_path):
    # Bags recorded by earlier versions (the mcap library's writer) cut by a crash.
    bag = tmp_path / 'old'
    bag.mkdir()
    with open(bag / 'old_0.mcap', 'wb') as fh:
        lib = _library_power_writer(fh)
        fh.flush()
        cut = fh.tell() - 100  # inside the last complete chunk written
    data = (bag / 'old_0.mcap').read_bytes()[:cut]
    (bag / 'old_0.mcap').write_bytes(data)
    from kaplan_fcr_ros.bag.recover import recover_bag
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        kept = read_bag(bag).series('plant/power')[1]
    recover_bag(bag)
    by_rosbags, by_mcap = message_counts(bag)
    assert by_rosbags == by_mcap == {'/plant/power': len(kept)}
    assert 4000 < len(kept) < 5000  # the complete chunks; the one cut is lost
    assert metadata_counts(bag)[0] == {'/plant/power': len(kept)}


def test_bag_recover_command(tmp_path, capsys):
    bag = _torn_copies(tmp_path)['summary']
    assert main(['bag', 'recover', str(bag)]) == 0
    out = capsys.readouterr().out
    assert 'cut_0.mcap repaired (6001 messages kept' in out
    assert main(['bag', 'recover', str(tmp_path / 'nothing')]) == 2


def _hostile_mcap(path, declared=100_000_000):
    """A 3 KB .mcap whose one chunk declares 100 MB (zeros, as zstd packs them 32 000:1)."""
    import zstandard
    data = zstandard.compress(b'\0' * declared)
    comp = b'zstd'
    body = (struct.pack('<QQQI', 0, 0, declared, 0) + struct.pack('<I', len(comp)) + comp
            + struct.pack('<Q', len(data)) + data)
    header = struct.pack('<BQ', 1, 12) + struct.pack('<I', 4) + b'ros2' + struct.pack('<I', 0)
    path.write_bytes(b'\x89MCAP0\r\n' + header + struct.pack('<BQ', 6, len(body)) + body)
    return path


def test_a_chunk_declaring_100_mb_in_3_kb_is_refused_at_once(tmp_path, capsys):
    # Issue 7: such a file cost 10 s of CPU per chunk. The limits (256 MiB, 1000:1) refuse it
    # before decompressing: well under a second, an error naming the file.
    hostile = _hostile_mcap(tmp_path / 'bomb.mcap')
    assert hostile.stat().st_size < 3300
    started = time.process_time()
    with pytest.raises(InputError, match=r'bomb\.mcap: chunk at byte 29 declares 100000000 '
                                         r'decompressed bytes from \d+ compressed'):
        read_bag(hostile)
    assert time.process_time() - started < 0.5
    assert main(['score', str(hostile)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'bomb.mcap' in err[0]


def test_a_chunk_whose_data_do_not_match_its_crc_is_an_error(tmp_path):
    bag = tmp_path / 'b'
    writer = _open_writer(bag)
    _write_ticks(writer, 0, 100)
    writer.close()
    (mcap_file,) = bag.glob('*.mcap')
    with open(mcap_file, 'rb') as fh:
        (chunk,) = make_reader(fh).get_summary().chunk_indexes
    data = bytearray(mcap_file.read_bytes())
    # flip the stored CRC of the chunk (after opcode, length, start, end, size)
    at = chunk.chunk_start_offset + 9 + 24
    data[at:at + 4] = struct.pack('<I', zlib.crc32(b'other') & 0xFFFFFFFF)
    mcap_file.write_bytes(bytes(data))
    with pytest.raises(InputError, match='CRC mismatch'):
        from kaplan_fcr_ros.bag.reader import _Collector, scan_mcap
        scan_mcap(mcap_file, _Collector())


@pytest.mark.parametrize('record,key', [
    ('{"test": "fcr-n-step", "capacity_mw": ', '/run/metadata is not valid JSON'),
    ('[1, 2, 3]', "'(record)' is [1, 2, 3]; expected a JSON object"),
    ('{"kind": "step", "capacity_mw": "big"}', "'capacity_mw' is 'big'"),
    ('{"kind": "step", "events": {"windows": {"a": [10, 5]}}}', "'events.windows.a'"),
    ('{"kind": "ramp", "events": {"ramps": [{"ramp": 1, "start_s": null}]}}',
     "'events.ramps[0].start_s'"),
    ('{"kind": "sine", "timing": {"ticks": 10, "late_ticks": -1}}', "'timing.late_ticks'"),
    ('{"kind": "step", "operating_point": 3}', "'operating_point' is 3"),
])
def test_odd_run_metadata_is_a_clear_error_naming_bag_and_key(tmp_path, capsys, record, key):
    # Issue 7 "Why": odd run/metadata gave tracebacks. Now one line: the bag and the key.
    bag = tmp_path / 'odd'
    with BagWriter(bag) as writer:
        writer.add_topic('/run/metadata', 'std_msgs/msg/String')
        writer.write('/run/metadata', 0, cdr.encode_string(record))
        writer.add_topic('/fcr/frequency', 'std_msgs/msg/Float64')
        writer.add_topic('/plant/power', 'std_msgs/msg/Float64')
        _write_ticks(writer, 0, 100)
    with pytest.raises(InputError, match='bag .*odd') as info:
        read_bag(bag).metadata
    assert key in str(info.value)
    assert main(['score', str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and str(bag) in err[0]


def _small_bag_bytes(tmp_path_factory):
    bag = tmp_path_factory.mktemp('fuzz') / 'small'
    writer = _open_writer(bag)
    _write_ticks(writer, 0, 60)
    writer.flush()
    _write_ticks(writer, 60, 120)
    writer.close()
    return (bag / 'small_0.mcap').read_bytes()


@pytest.fixture(scope='module')
def small_bag_bytes(tmp_path_factory):
    return _small_bag_bytes(tmp_path_factory)


def test_reader_and_recover_on_mangled_files_give_data_or_a_clear_error(tmp_path_factory,
                                                                         small_bag_bytes):
    # Fuzz: cut, overwrite and flip bytes anywhere in a small bag; the reader returns what
    # it can or raises InputError / ValueError (the CLI's one-line error), never another
    # exception; recover_bag likewise, and what it leaves opens with the mcap library.
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from kaplan_fcr_ros.bag.recover import recover_bag
    size = len(small_bag_bytes)
    root = tmp_path_factory.mktemp('mangled')
    counter = iter(range(10 ** 6))

    @settings(max_examples=150, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(cut=st.integers(0, size), edits=st.lists(
        st.tuples(st.integers(0, size - 1), st.binary(min_size=1, max_size=8)), max_size=3))
    def check(cut, edits):
        data = bytearray(small_bag_bytes)
        for at, blob in edits:
            data[at:at + len(blob)] = blob
        bag = root / f'b{next(counter)}'
        bag.mkdir()
        (bag / 'b_0.mcap').write_bytes(bytes(data[:max(cut, 0)]))
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            try:
                read_bag(bag)
            except ValueError:
                pass
            try:
                recover_bag(bag)
            except ValueError:
                return
        with open(bag / 'b_0.mcap', 'rb') as fh:
            list(make_reader(fh).iter_messages())  # recovered: a valid MCAP file
    check()


def test_stale_metadata_yaml_of_a_whole_file_is_rewritten_by_recover_if_needed(tmp_path):
    # A kill between a flush's two writes: the .mcap holds the second flush, metadata.yaml
    # still says the first. recover_if_needed (the launcher's call) sees it from the summary.
    from kaplan_fcr_ros.bag.recover import recover_if_needed
    writer = _open_writer(tmp_path / 'b')
    _write_ticks(writer, 0, 400)
    writer.flush()
    stale = (tmp_path / 'b' / 'metadata.yaml').read_text()
    _write_ticks(writer, 400, 900)
    writer.flush()
    shutil.copytree(tmp_path / 'b', tmp_path / 'killed')
    writer.close()
    (tmp_path / 'killed' / 'metadata.yaml').write_text(stale.replace('b_0.mcap', 'killed_0.mcap'))
    (tmp_path / 'killed' / 'b_0.mcap').rename(tmp_path / 'killed' / 'killed_0.mcap')
    assert metadata_counts(tmp_path / 'killed')[0]['/plant/power'] == 400
    report = recover_if_needed(tmp_path / 'killed')
    assert report.metadata_rewritten and not report.repaired
    counts, duration, total = metadata_counts(tmp_path / 'killed')
    assert counts == {'/run/metadata': 1, '/fcr/frequency': 900, '/plant/power': 900}
    assert total == 1801 and duration == 899 * 10_000_000
    assert recover_if_needed(tmp_path / 'killed') is None  # consistent now
    assert recover_if_needed(tmp_path / 'b') is None  # a closed bag: nothing to do


# -- bags written whole (issue 9, item 4) -----------------------------------------------------
from kaplan_fcr_ros.bag import writer as bag_writer
from kaplan_fcr_ros.bag.reader import _Collector, scan_mcap
from kaplan_fcr_ros.topics import BOOL, CLOCK_TOPIC, SIGNAL_KEYS, TOPIC_OF_SIGNAL


def _records(bag_dir):
    """Per topic: (log time, bytes, sequence, publish time) of every message, file order."""
    collector = _Collector()
    (mcap_file,) = Path(bag_dir).glob('*.mcap')
    assert scan_mcap(mcap_file, collector)[0]
    return {topic: list(zip(*collector.messages[cid]))
            for cid, (topic, *_r) in collector.channels.items()}


def _columns(n, start=0):
    """Three topics of n ticks: a Float64, a Bool and the clock."""
    stamps = (start + np.arange(n, dtype=np.int64)) * 10_000_000
    k = np.arange(start, start + n)
    return [('/fcr/frequency', 'std_msgs/msg/Float64', stamps, 50 + 0.1 * np.sin(k / 50)),
            ('/governor/performance_mode_up', BOOL, stamps, k % 7 == 0),
            ('/clock', 'rosgraph_msgs/msg/Clock', stamps, stamps)]


def test_write_columns_writes_the_records_of_writing_message_by_message(tmp_path):
    # 30 000 ticks of three topics in two calls (sequence numbers continue), against the
    # same messages written one by one: identical records per topic (sequence, log and
    # publish time, bytes); chunks cut by time (no two overlap), each about chunk_size.
    one, whole = BagWriter(tmp_path / 'one'), BagWriter(tmp_path / 'whole', chunk_size=200_000)
    for start, n in ((0, 10_000), (10_000, 20_000)):
        cols = _columns(n, start)
        for name, msgtype, _s, _v in cols:
            one.add_topic(name, msgtype)
            whole.add_topic(name, msgtype)
        encoded = [(name, stamps, cdr.encode_batch(msgtype, values))
                   for name, msgtype, stamps, values in cols]
        for k in range(n):
            for name, stamps, data in encoded:
                one.write(name, int(stamps[k]), data[k].tobytes())
        whole.write_columns(encoded)
    one.close()
    whole.close()
    mine = _records(tmp_path / 'whole')
    assert mine == _records(tmp_path / 'one')
    assert [r[2] for r in mine['/clock']] == list(range(30_000))
    with open(next((tmp_path / 'whole').glob('*.mcap')), 'rb') as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.message_start_time)
    # 43 + 36 + 43 = 122 bytes per tick: 1.22 MB in the first call, 7 windows of 174 kB,
    # 2.44 MB in the second, 13 of 188 kB (at most chunk_size each, the fewest that fit)
    assert len(chunks) == 7 + 13
    assert all(a.message_end_time < b.message_start_time for a, b in zip(chunks, chunks[1:]))
    assert all(170_000 < c.uncompressed_size < 200_000 for c in chunks)
    counts = {'/fcr/frequency': 30_000, '/governor/performance_mode_up': 30_000,
              '/clock': 30_000}
    assert message_counts(tmp_path / 'whole') == (counts, counts)
    assert metadata_counts(tmp_path / 'whole') == (counts, 29_999 * 10_000_000, 90_000)


def test_write_columns_refuses_stamps_that_go_back_and_mismatched_rows(tmp_path):
    with BagWriter(tmp_path / 'b') as bag:
        bag.add_topic('/plant/power', 'std_msgs/msg/Float64')
        data = cdr.float64_batch([1.0, 2.0, 3.0])
        with pytest.raises(ValueError, match='/plant/power: stamps must be >= 0 and '
                                             'non-decreasing'):
            bag.write_columns([('/plant/power', np.array([0, 20, 10]), data)])
        with pytest.raises(ValueError, match=r'/plant/power: 2 stamps and data of shape '
                                             r'\(3, 12\)'):
            bag.write_columns([('/plant/power', np.array([0, 10]), data)])


def test_a_bag_copied_while_write_columns_runs_is_valid_up_to_its_last_flush(tmp_path,
                                                                               monkeypatch):
    # write_columns flushes whenever FLUSH_BYTES of chunks are pending (here 100 kB, so
    # several times in 10 000 ticks): a copy taken at any flush (what a crash of the
    # in-process writer leaves) opens with rosbags and mcap, metadata.yaml agreeing.
    monkeypatch.setattr(bag_writer, 'FLUSH_BYTES', 100_000)
    copies = []
    original = BagWriter.flush

    def flush_and_copy(self):
        original(self)
        if not self._closed:
            copy = tmp_path / f'copy{len(copies)}'
            shutil.copytree(self.path, copy)
            copies.append(copy)
    monkeypatch.setattr(BagWriter, 'flush', flush_and_copy)
    with BagWriter(tmp_path / 'live', chunk_size=50_000) as bag:
        cols = _columns(10_000)
        for name, msgtype, _s, _v in cols:
            bag.add_topic(name, msgtype)
        bag.write_columns([(name, stamps, cdr.encode_batch(msgtype, values))
                           for name, msgtype, stamps, values in cols])
    assert len(copies) >= 3
    seen = []
    for copy in copies:
        by_rosbags, by_mcap = message_counts(copy)
        counts, duration, total = metadata_counts(copy)
        assert by_rosbags == by_mcap == counts and len(set(counts.values())) == 1
        n = counts['/clock']
        assert duration == (n - 1) * 10_000_000 and total == 3 * n
        seen.append(n)
    assert seen == sorted(seen) and 0 < seen[0] and seen[-1] < 10_000


def test_the_package_uses_no_private_api_of_the_mcap_library():
    # Crash safety rests on our own chunk writer (McapFile), not on name-mangled internals
    # of mcap.writer.Writer (issue 9: flush() used to call _Writer__finalize_chunk).
    root = Path(__file__).resolve().parent.parent / 'kaplan_fcr_ros'
    sources = list(root.rglob('*.py'))
    assert len(sources) > 30
    assert [p for p in sources if '_Writer__' in p.read_text()] == []


def test_each_signal_topic_names_its_signal_once():
    # Issue 9 item 6: the topic-to-signal mapping exists once, as Topic.key.
    from kaplan_fcr_ros.evaluation.recordings import SCORED_TOPICS
    from kaplan_fcr_ros.sim.runner import SIGNALS
    from kaplan_fcr_ros.topics import FREQUENCY, POWER
    assert POWER.key == 'power_mw' and FREQUENCY.key == 'frequency'
    assert SIGNALS == SIGNAL_KEYS == tuple(t.key for t in SIGNAL_TOPICS)
    assert len(set(SIGNAL_KEYS)) == 9 and CLOCK_TOPIC.key is None
    assert all(TOPIC_OF_SIGNAL[key].name == name for key, name in SCORED_TOPICS.items())


def test_write_run_puts_each_signal_on_its_topic(tmp_path):
    # A run whose signals are all different (signal i = i + tick / 1000): every topic of the
    # bag holds exactly the signal its key names.
    n = 500
    signals = {key: (i + np.arange(n) / 1000.0) if TOPIC_OF_SIGNAL[key].msgtype != BOOL
               else (np.arange(n) % (i + 2) == 0) for i, key in enumerate(SIGNAL_KEYS)}
    from kaplan_fcr_ros.sim.runner import RunResult
    run = RunResult(np.arange(n) * 0.01, signals, {'test': 'fcr-n-step'})
    bag = read_bag(bag_writer.write_run(tmp_path / 'b', run, namespace='ns',
                                        results={'passed': True}))
    for key in SIGNAL_KEYS:
        stamps, values = bag.topics['/ns/' + TOPIC_OF_SIGNAL[key].name]
        np.testing.assert_array_equal(stamps, np.arange(n) * 10_000_000)
        np.testing.assert_array_equal(values, signals[key], err_msg=key)
    np.testing.assert_array_equal(bag.topics['/ns/clock'][1], np.arange(n) * 10_000_000)
    assert bag.metadata == {'test': 'fcr-n-step'} and bag.results == {'passed': True}
    assert bag.topics['/ns/evaluator/results'][0][0] == (n - 1) * 10_000_000


def test_read_bag_takes_indexed_chunks_in_bulk_with_the_same_result(tmp_path, monkeypatch,
                                                                    sine_bag):
    # read_bag takes a chunk's messages in bulk from its message indexes (no per-message
    # Python); bags of every writer read the same as record by record: the CLI's write_run
    # bag (topic by topic per chunk), one written message by message (ticks interleaved, as
    # the recorder writes) and one of the mcap library's Writer.
    from kaplan_fcr_ros.bag import reader
    one = _open_writer(tmp_path / 'one')
    _write_ticks(one, 0, 3000)
    one.close()
    lib_bag = tmp_path / 'lib'
    lib_bag.mkdir()
    with open(lib_bag / 'lib_0.mcap', 'wb') as fh:
        lib = _library_power_writer(fh)
        lib.finish()
    bulk = reader._Collector.bulk
    taken = []

    def counting(self, raw, index):
        others = bulk(self, raw, index)
        taken.append(others is not None)
        return others
    for bag_dir in (sine_bag, tmp_path / 'one', lib_bag):
        taken.clear()
        monkeypatch.setattr(reader._Collector, 'bulk', counting)
        fast = read_bag(bag_dir)
        assert taken and all(taken), bag_dir  # every chunk in bulk
        monkeypatch.setattr(reader._Collector, 'bulk', lambda self, raw, index: None)
        slow = read_bag(bag_dir)
        assert fast.types == slow.types and set(fast.topics) == set(slow.topics)
        for name, (stamps, values) in slow.topics.items():
            np.testing.assert_array_equal(fast.topics[name][0], stamps)
            if isinstance(values, list):
                assert fast.topics[name][1] == values
            else:
                np.testing.assert_array_equal(fast.topics[name][1], values)
    np.testing.assert_array_equal(fast.series('plant/power')[1], np.arange(5000.0))


def test_a_message_its_chunk_does_not_index_is_still_read(tmp_path):
    # The bulk path trusts the message indexes only when they account for every record of
    # the chunk: a message record the index leaves out (another writer's bug) sends the
    # chunk the record-by-record way, and the message is read.
    import struct as st
    with BagWriter(tmp_path / 'b') as bag:
        cid = bag.add_topic('/plant/power', 'std_msgs/msg/Float64')
        stamps = np.arange(100, dtype=np.int64) * 10_000_000
        bag._writer.add_messages(cid, stamps, cdr.float64_batch(np.arange(100.0)))
        data = cdr.encode_float64(-1.0)
        bag._writer._buf += st.pack('<BQHIQQ', 5, 22 + len(data), cid, 100, 10 ** 9, 10 ** 9)
        bag._writer._buf += data  # a record with no message index entry
        bag._counts['/plant/power'] = 101
    _t, power = read_bag(tmp_path / 'b').series('plant/power')
    np.testing.assert_array_equal(power, np.append(np.arange(100.0), -1.0))


def test_a_cut_bag_is_said_in_one_line_not_as_a_python_warning(tmp_path):
    # Issue 25: `score` of a bag cut short printed Python's two-line UserWarning (file name,
    # line number and the source line of warnings.warn); now the tool's own one line.
    import subprocess
    import sys

    from kaplan_fcr_ros.bag.writer import write_run
    from kaplan_fcr_ros.sim import make_request, simulate
    (run,) = simulate([make_request('fcr-n-sine:10', 0.75, 0.04, stop_s=15)], progress=False)
    bag = write_run(tmp_path / 'bag', run)
    (mcap,) = bag.glob('*.mcap')
    data = mcap.read_bytes()
    mcap.write_bytes(data[:-100])  # the footer and the end of the summary gone
    done = subprocess.run([sys.executable, '-m', 'kaplan_fcr_ros.cli', 'score', str(bag)],
                          capture_output=True, text=True, timeout=120)
    warning = [line for line in done.stderr.splitlines() if 'ends early' in line]
    assert len(warning) == 1, done.stderr
    assert warning[0].startswith(f'kaplan-fcr: warning: bag {mcap}: ends early'), done.stderr
    assert 'UserWarning' not in done.stderr and 'warnings.warn' not in done.stderr
