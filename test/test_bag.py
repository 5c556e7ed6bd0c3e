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
