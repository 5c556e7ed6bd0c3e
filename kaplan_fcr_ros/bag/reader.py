"""
Read the project's rosbag2/MCAP bags back into arrays.

Reads the ``.mcap`` file(s) sequentially (so a bag cut short by a crash still yields what it
holds; ``Bag.truncated`` says so and a warning is issued), decodes Float64, Bool, String and
Clock topics in bulk.
"""

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from ..topics import BOOL, CLOCK, FLOAT64, RESULTS, RUN_METADATA, STRING
from . import cdr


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
            raise ValueError(f'bag {self.path}: topic {relative!r} under several namespaces '
                             f'({", ".join(matches)}); name one')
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
        return json.loads(values[-1]) if len(values) else None

    @property
    def metadata(self):
        """The ``run/metadata`` record, or None."""
        return self._json(RUN_METADATA.name)

    @property
    def results(self):
        """The last ``evaluator/results`` record, or None."""
        return self._json(RESULTS.name)


def _mcap_files(path):
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return [path]
    if not path.is_dir():
        raise ValueError(f'bag {path}: no such bag directory or .mcap file')
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise ValueError(f'bag {path}: holds no .mcap file')
    return files


def read_bag(path):
    """Read and decode a bag directory (or a single ``.mcap`` file)."""
    path = Path(path)
    bag = Bag(path)
    channels, schemas = {}, {}
    raw = {}
    for file in _mcap_files(path):
        with open(file, 'rb') as stream:
            try:
                for record in StreamReader(stream).records:
                    if isinstance(record, Message):
                        raw[record.channel_id][0].append(record.log_time)
                        raw[record.channel_id][1].append(record.data)
                    elif isinstance(record, Channel):
                        channels[record.id] = (record.topic, record.schema_id)
                        raw.setdefault(record.id, ([], []))
                    elif isinstance(record, Schema):
                        schemas[record.id] = record.name
            except Exception as exc:  # noqa: BLE001 - any decoding failure means a cut file
                bag.truncated = True
                warnings.warn(f'bag {file}: ends early ({type(exc).__name__}: {exc}); '
                              'reading what it holds', stacklevel=2)
    for cid, (topic, schema_id) in channels.items():
        msgtype = schemas.get(schema_id, '')
        stamps, blobs = raw[cid]
        stamps = np.asarray(stamps, dtype=np.int64)
        if msgtype == FLOAT64:
            values = cdr.decode_float64_batch(blobs) if blobs else np.empty(0)
        elif msgtype == BOOL:
            values = cdr.decode_bool_batch(blobs) if blobs else np.empty(0, dtype=bool)
        elif msgtype == CLOCK:
            values = cdr.decode_clock_batch(blobs) if blobs else np.empty(0, dtype=np.int64)
        elif msgtype == STRING:
            values = [cdr.decode_string(b) for b in blobs]
        else:
            continue
        order = np.argsort(stamps, kind='stable')
        if isinstance(values, list):
            values = [values[i] for i in order]
        else:
            values = values[order]
        bag.topics[topic] = (stamps[order], values)
        bag.types[topic] = msgtype
    return bag
