"""
Write rosbag2 bags with MCAP storage: a directory with ``metadata.yaml`` (rosbag2 format
version 9) and one ``.mcap`` file with zstd-compressed chunks, ros2msg schemas and CDR data.

The same writer serves the in-process runner (``write_run``, vectorised) and the ROS
recorder (``BagWriter.write`` with CDR bytes as received). ``metadata.yaml`` is rewritten on
a ``flush`` (at most every 10 s; the data at every flush) so a bag cut short by a crash still
names its topics.
"""

import json
import math
import time
from pathlib import Path

import numpy as np
import yaml
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..topics import ALL_TOPICS, BOOL, CLOCK, FLOAT64, SIGNAL_TOPICS, absolute, qos_profile
from . import cdr

NS_PER_TICK = 10_000_000
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml when present: 10x faster
#: metadata.yaml is rewritten on a flush at most this often (the data itself every flush).
METADATA_EVERY_S = 10.0


class BagWriter:
    """
    A rosbag2/MCAP bag being written.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist, or be an empty directory).
    chunk_size : int
        Uncompressed MCAP chunk size in bytes.
    """

    def __init__(self, path, chunk_size=1 << 20):
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise ValueError(f'bag {self.path}: already exists; choose a new --out directory')
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self._stream = open(self.mcap_path, 'wb')
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library=f'kaplan_fcr_ros {__version__}')
        self._schemas = {}
        self._channels = {}  # topic -> (channel id, msgtype, qos)
        self._counts = {}
        self._first = None
        self._last = None
        self._closed = False
        self._metadata_written = -math.inf

    def add_topic(self, name, msgtype, qos=None):
        """Register a topic (absolute name) of ``msgtype``; returns its channel id."""
        if name in self._channels:
            return self._channels[name][0]
        if msgtype not in cdr.SCHEMAS:
            raise ValueError(f'topic {name}: message type {msgtype!r} is not one the bag knows '
                             f'({", ".join(cdr.SCHEMAS)})')
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                msgtype, 'ros2msg', cdr.SCHEMAS[msgtype].encode())
        qos = qos or qos_profile(next((t for t in ALL_TOPICS if t.msgtype == msgtype),
                                      SIGNAL_TOPICS[0]))
        qos_text = yaml.safe_dump([qos], sort_keys=False)
        cid = self._writer.register_channel(name, 'cdr', self._schemas[msgtype],
                                            {'offered_qos_profiles': qos_text})
        self._channels[name] = (cid, msgtype, qos)
        self._counts[name] = 0
        return cid

    def write(self, name, stamp_ns, data):
        """Write one CDR message (bytes) on a registered topic at ``stamp_ns``."""
        cid = self._channels[name][0]
        self._writer.add_message(cid, stamp_ns, data, stamp_ns, self._counts[name])
        self._counts[name] += 1
        if self._first is None or stamp_ns < self._first:
            self._first = stamp_ns
        if self._last is None or stamp_ns > self._last:
            self._last = stamp_ns

    def flush(self):
        """
        Close the open chunk, push it to disk and rewrite metadata.yaml (crash safety: a bag
        cut short afterwards still holds everything written up to here).
        """
        if self._closed:
            return
        finalize = getattr(self._writer, '_Writer__finalize_chunk', None)  # mcap 1.x
        if finalize is not None:
            finalize()
        self._stream.flush()
        now = time.monotonic()
        if now - self._metadata_written >= METADATA_EVERY_S:
            self._write_metadata()

    def _write_metadata(self):
        self._metadata_written = time.monotonic()
        first = self._first or 0
        duration = (self._last - first) if self._last is not None else 0
        count = sum(self._counts.values())
        topics = [{
            'topic_metadata': {
                'name': name, 'type': msgtype, 'serialization_format': 'cdr',
                'offered_qos_profiles': [qos], 'type_description_hash': '',
            },
            'message_count': self._counts[name],
        } for name, (_cid, msgtype, qos) in self._channels.items()]
        info = {'rosbag2_bagfile_information': {
            'version': 9,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.mcap_path.name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': first},
            'message_count': count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': self.mcap_path.name,
                       'starting_time': {'nanoseconds_since_epoch': first},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': None,
            'ros_distro': 'kilted',
        }}
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(yaml.dump(info, Dumper=_DUMPER, sort_keys=False))
        tmp.replace(self.path / 'metadata.yaml')

    def close(self):
        """Finish the MCAP file (summary, index) and write metadata.yaml."""
        if self._closed:
            return
        self._writer.finish()
        self._stream.close()
        self._write_metadata()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_run(path, result, namespace='', results=None):
    """
    Write a :class:`~kaplan_fcr_ros.sim.runner.RunResult` as a bag at ``path``.

    Per tick ``k`` (stamp ``k * 10 ms``): ``/clock`` then every signal topic, in topic order.
    ``run/metadata`` comes first at stamp 0; ``results`` (a JSON-serialisable object), if
    given, is written on ``evaluator/results`` at the last stamp. Returns the bag path.
    """
    from ..sim.runner import SIGNALS
    steps = len(result.t)
    stamps = np.arange(steps, dtype=np.int64) * NS_PER_TICK
    with BagWriter(path) as bag:
        from ..topics import CLOCK_TOPIC, RESULTS, RUN_METADATA
        meta_name = absolute(RUN_METADATA.name, namespace)
        bag.add_topic(meta_name, RUN_METADATA.msgtype, qos_profile(RUN_METADATA))
        bag.write(meta_name, 0, cdr.encode_string(json.dumps(result.metadata)))
        columns = [(CLOCK_TOPIC, cdr.clock_batch(stamps))]
        for topic, signal in zip(SIGNAL_TOPICS, SIGNALS):
            values = result.signals[signal]
            batch = cdr.bool_batch(values) if topic.msgtype == BOOL else \
                cdr.float64_batch(values)
            columns.append((topic, batch))
        channels = []
        for topic, batch in columns:
            name = absolute(topic.name, namespace)
            cid = bag.add_topic(name, topic.msgtype, qos_profile(topic))
            channels.append((name, cid, batch.tobytes(), batch.shape[1]))
        add = bag._writer.add_message
        for k in range(steps):
            stamp = int(stamps[k])
            for _name, cid, blob, width in channels:
                add(cid, stamp, blob[k * width:(k + 1) * width], stamp, k)
        for name, *_ in channels:
            bag._counts[name] = steps
        if steps:
            bag._first, bag._last = 0, int(stamps[-1])
        if results is not None:
            res_name = absolute(RESULTS.name, namespace)
            bag.add_topic(res_name, RESULTS.msgtype, qos_profile(RESULTS))
            bag.write(res_name, int(stamps[-1]) if steps else 0,
                      cdr.encode_string(json.dumps(results)))
    return Path(path)


__all__ = ['BagWriter', 'write_run', 'FLOAT64', 'BOOL', 'CLOCK']
