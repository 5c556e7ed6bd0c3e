"""
Repair a bag cut short by a crash, so that every MCAP tool opens it again.

Our writer leaves a valid file after every flush; a crash inside a flush's write (or a bag
written by an older version of this package, or by another recorder) can leave a file
without its summary and footer, or with a torn last chunk. :func:`recover_bag` reads every
complete, intact chunk of such a file, writes them again (the same schemas, channel ids,
sequence numbers, stamps and message bytes, in the same order) as a complete MCAP file with
summary, indexes and footer, keeps the original next to it as ``NAME.mcap.torn``, and rewrites
``metadata.yaml`` from what the file now holds. A bag that is intact is left as it is, except
a ``metadata.yaml`` that disagrees with its file (stale counts after a crash), which is
rewritten.
"""

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import InputError
from .reader import MAGIC, _Collector, _mcap_files, metadata_text, scan_mcap
from .writer import McapFile, bag_info

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


@dataclass
class Recovery:
    """What :func:`recover_bag` did to one bag."""

    path: Path
    repaired: list = field(default_factory=list)  # .mcap files rewritten
    kept: dict = field(default_factory=dict)  # file name -> messages kept
    dropped_bytes: dict = field(default_factory=dict)  # file name -> bytes of torn tail
    reasons: dict = field(default_factory=dict)  # file name -> where and why it was torn
    metadata_rewritten: bool = False

    def describe(self):
        parts = []
        for name in self.repaired:
            parts.append(f'{name} repaired ({self.kept[name]} messages kept, '
                         f'{self.dropped_bytes[name]} bytes of a torn tail dropped: '
                         f'{self.reasons[name]}; original kept as {name}.torn)')
        if self.metadata_rewritten:
            parts.append('metadata.yaml rewritten from the file')
        return f'bag {self.path}: ' + ('; '.join(parts) if parts else 'intact, nothing to do')


def is_torn(file):
    """True when an ``.mcap`` file does not end with the MCAP magic (no footer)."""
    file = Path(file)
    try:
        with open(file, 'rb') as fh:
            size = fh.seek(0, os.SEEK_END)
            if size < 2 * len(MAGIC):
                return True
            fh.seek(size - len(MAGIC))
            return fh.read(len(MAGIC)) != MAGIC
    except OSError:
        return True


def _topics(collector):
    """``(name, msgtype, qos, count)`` per channel and the first / last stamps."""
    topics, first, last = [], None, None
    for cid in sorted(collector.channels):
        topic, schema_id, _enc, meta = collector.channels[cid]
        msgtype = collector.schemas.get(schema_id, ('',))[0]
        qos = None
        try:
            profiles = yaml.safe_load(meta.get('offered_qos_profiles', '') or '[]')
            if isinstance(profiles, list) and profiles and \
                    all(isinstance(p, dict) for p in profiles):
                qos = profiles  # one per publisher
        except yaml.YAMLError:
            pass
        stamps = collector.messages[cid][0]
        if stamps:
            first = min(stamps) if first is None else min(first, min(stamps))
            last = max(stamps) if last is None else max(last, max(stamps))
        topics.append((topic, msgtype, qos, len(stamps)))
    return topics, first, last


def _rewrite(file, collector, library):
    """Write the collected records as a complete MCAP file in place of ``file``."""
    tmp = file.with_name(file.name + '.recovering')
    with open(tmp, 'wb') as stream:
        out = McapFile(stream, library=library)
        # The rosbag2 record as the writer makes it, describing what the file now holds.
        topics, first, last = _topics(collector)
        inner = bag_info(file.name, topics, first, last)['rosbag2_bagfile_information']
        text = yaml.safe_dump(inner, sort_keys=False)
        out.set_metadata('rosbag2', lambda: {'serialized_metadata': text})
        for sid, (name, encoding, data) in sorted(collector.schemas.items()):
            out.add_schema(sid, name, encoding, data)
        for cid, (topic, sid, encoding, meta) in sorted(collector.channels.items()):
            out.add_channel(cid, sid, topic, encoding, meta)
        merged = []
        for cid, order in collector.order.items():
            merged += [(pos, cid, i) for i, pos in enumerate(order)]
        merged.sort()
        for _pos, cid, i in merged:
            stamps, blobs, seqs, published = collector.messages[cid]
            out.add_message(cid, stamps[i], blobs[i], published[i], seqs[i])
        out.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(file, file.with_name(file.name + '.torn'))
    os.replace(tmp, file)
    return len(merged)


def _metadata_agrees(path, files, topics, first, last):
    try:
        info = yaml.safe_load(metadata_text(path))['rosbag2_bagfile_information']
        have = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
        duration = info['duration']['nanoseconds']
        start = info['starting_time']['nanoseconds_since_epoch']
        paths = info['relative_file_paths']
        total = info['message_count']
    except (OSError, InputError, yaml.YAMLError, KeyError, TypeError):
        return False
    want = {name: n for name, _t, _q, n in topics}
    return (have == want and total == sum(want.values())
            and paths == [f.name for f in files] and start == (first or 0)
            and duration == ((last - (first or 0)) if last is not None else 0))


def recover_bag(path):
    """
    Make the bag at ``path`` (a directory, or one ``.mcap`` file) complete and consistent.

    Returns a :class:`Recovery`. Raises InputError for a path that is no bag, or for a file
    that is corrupt beyond a torn end (a chunk breaking the reader's size limits, bad magic).
    """
    path = Path(path)
    files = _mcap_files(path)
    report = Recovery(path)
    whole = _Collector()
    for file in files:
        collector = _Collector()
        collector.keep_order = True
        complete, end, reason = scan_mcap(file, collector, lenient=True)
        if not complete:
            size = file.stat().st_size
            if size < len(MAGIC) and not collector.channels:
                raise InputError(f'{file}: {size} bytes, nothing to recover (the recorder '
                                 'died before its first flush)')
            kept = _rewrite(file, collector, 'kaplan_fcr_ros bag recover')
            report.repaired.append(file.name)
            report.kept[file.name] = kept
            report.dropped_bytes[file.name] = size - end
            report.reasons[file.name] = reason
        for cid, channel in collector.channels.items():
            whole.channels.setdefault(cid, channel)
            stamps = whole.messages.setdefault(cid, ([], [], [], []))[0]
            stamps += collector.messages[cid][0]
        whole.schemas.update(collector.schemas)
    if path.is_dir():
        topics, first, last = _topics(whole)
        if not _metadata_agrees(path, files, topics, first, last):
            info = bag_info(files[0].name, topics, first, last)
            if len(files) > 1:
                inner = info['rosbag2_bagfile_information']
                inner['relative_file_paths'] = [f.name for f in files]
                inner['files'] = []  # per-file figures unknown after a merge: left out
            tmp = path / 'metadata.yaml.tmp'
            tmp.write_text(yaml.safe_dump(info, sort_keys=False))
            tmp.replace(path / 'metadata.yaml')
            report.metadata_rewritten = True
    return report


def _summary_message_count(file):
    """The message count in a whole file's summary statistics (None if it has none)."""
    with open(file, 'rb') as fh:
        size = fh.seek(0, os.SEEK_END)
        fh.seek(size - len(MAGIC) - 29)
        footer = fh.read(29)
        if footer[0] != 0x02:
            return None
        summary_start, offsets_start = struct.unpack_from('<QQ', footer, 9)
        end = offsets_start or (size - len(MAGIC) - 29)
        if not 0 < summary_start <= end <= size:
            return None
        fh.seek(summary_start)
        summary = fh.read(end - summary_start)
    pos = 0
    while pos + 9 <= len(summary):
        opcode, length = struct.unpack_from('<BQ', summary, pos)
        if opcode == 0x0B and pos + 17 <= len(summary):
            return struct.unpack_from('<Q', summary, pos + 9)[0]
        pos += 9 + length
    return None


def _metadata_message_count(bag_dir):
    try:
        info = yaml.load(metadata_text(Path(bag_dir)), Loader=_LOADER)
        return int(info['rosbag2_bagfile_information']['message_count'])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):  # InputError too
        return None


def recover_if_needed(path):
    """
    :func:`recover_bag` when a file of the bag lacks its footer, or when ``metadata.yaml``
    counts other messages than the files' summaries (a crash between the two writes of a
    flush); None when the bag is whole and consistent. Cheap: reads only the summaries.
    """
    try:
        files = _mcap_files(path)
    except ValueError:
        return None
    if any(is_torn(f) for f in files):
        return recover_bag(path)
    if Path(path).is_dir():
        counts = [_summary_message_count(f) for f in files]
        if None in counts or sum(counts) != _metadata_message_count(path):
            return recover_bag(path)
    return None


recover_if_torn = recover_if_needed  # the earlier name


__all__ = ['Recovery', 'recover_bag', 'recover_if_needed', 'is_torn']
