"""
Bag benchmark: the cost of writing (and reading) a run's bag, and what its bytes are.

The run is the 1650 s FCR-D up combination ramp test (load 0.45, droops 0.04: nine 100 Hz
topics plus /clock, 1.65 M messages), simulated once in-process. Printed:

- the simulation time, for scale (issue 9: writing must not cost more);
- ``write_run`` (whole columns, :meth:`BagWriter.write_columns`) against writing the same
  messages one by one (:meth:`BagWriter.write`, interleaved tick by tick: how ``write_run``
  wrote before, and how the recorder writes): seconds, messages/s, MB/s of file and MB per
  hour of test;
- where the bytes of the bag go (compressed chunks, message indexes, the rest) and what the
  CDR payload alone would compress to;
- chunk size and zstd level alternatives (write time, MB/h);
- ``read_bag`` of the bag.

Prints; no pass/fail. ``--seconds N`` cuts the test to its first N s (quicker).
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import zstandard
from mcap.reader import make_reader

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.bag.reader import read_bag
from kaplan_fcr_ros.bag.writer import (CHUNK_SIZE, NS_PER_TICK, ZSTD_LEVEL, BagWriter,
                                       _write_run_to, write_run)
from kaplan_fcr_ros.sim import make_request, simulate
from kaplan_fcr_ros.signals.sequences import Signal
from kaplan_fcr_ros.topics import CLOCK_TOPIC, SIGNAL_TOPICS, absolute, qos_profile


def simulate_ramp(seconds):
    request = make_request('fcr-d-up-ramp', 0.45, 0.04, fcr_n_droop=0.04)
    if seconds:
        n = int(seconds * 100)
        s = request.signal
        request.signal = Signal(s.t[:n], s.f[:n], s.events)
    start = time.perf_counter()
    result = simulate(request, progress=False)[0]
    return result, time.perf_counter() - start


def timed(write, path, repeat=3):
    """Best of ``repeat`` writes to a fresh ``path`` (a loaded machine: the best is the
    least disturbed)."""
    best = np.inf
    for _ in range(repeat):
        shutil.rmtree(path, ignore_errors=True)
        start = time.perf_counter()
        write(path)
        best = min(best, time.perf_counter() - start)
    return best


def one_by_one(result):
    """The same messages as write_run, written message by message, tick by tick."""
    def write(path):
        steps = len(result.t)
        stamps = np.arange(steps, dtype=np.int64) * NS_PER_TICK
        with BagWriter(path) as bag:
            rows = []
            for topic in (CLOCK_TOPIC,) + SIGNAL_TOPICS:
                name = absolute(topic.name)
                bag.add_topic(name, topic.msgtype, qos_profile(topic))
                values = stamps if topic is CLOCK_TOPIC else result.signals[topic.key]
                batch = cdr.encode_batch(topic.msgtype, values)
                rows.append((name, batch.tobytes(), batch.shape[1]))
            for k in range(steps):
                stamp = int(stamps[k])
                for name, blob, width in rows:
                    bag.write(name, stamp, blob[k * width:(k + 1) * width])
    return write


def with_options(result, chunk_size, level):
    def write(path):
        with BagWriter(path, chunk_size=chunk_size, compression_level=level) as bag:
            _write_run_to(bag, result)
    return write


def anatomy(bag_dir):
    (mcap_file,) = Path(bag_dir).glob('*.mcap')
    with open(mcap_file, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    chunks = summary.chunk_indexes
    size = mcap_file.stat().st_size
    return {'file': size, 'chunks': len(chunks),
            'compressed': sum(c.compressed_size for c in chunks),
            'raw': sum(c.uncompressed_size for c in chunks),
            'indexes': sum(c.message_index_length for c in chunks),
            'messages': summary.statistics.message_count}


def payload_only(result, chunk_size, level):
    """The CDR payload alone (no record headers), topic by topic per window, zstd'd."""
    stamps = np.arange(len(result.t), dtype=np.int64) * NS_PER_TICK
    columns = [cdr.clock_batch(stamps)] + [cdr.encode_batch(t.msgtype, result.signals[t.key])
                                           for t in SIGNAL_TOPICS]
    per_tick = sum(c.shape[1] + 31 for c in columns)
    ticks = max(1, chunk_size // per_tick)
    compressor = zstandard.ZstdCompressor(level=level)
    total = 0
    for a in range(0, len(stamps), ticks):
        total += len(compressor.compress(b''.join(c[a:a + ticks].tobytes() for c in columns)))
    return total


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=0, help='cut the test (s)')
    args = parser.parse_args()
    result, sim_s = simulate_ramp(args.seconds)
    test_s = len(result.t) / 100
    print(f'FCR-D up combination ramp, {test_s:.0f} s of test: simulated in {sim_s:.2f} s '
          '(numbers from a shared, loaded machine)')
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mb_h = 3600 / test_s / 1e6
        rows = []
        for label, write in (('write_run (whole columns)', lambda p: write_run(p, result)),
                             ('message by message (before)', one_by_one(result))):
            path = tmp / label.split()[0]
            seconds = timed(write, path)
            info = anatomy(path)
            rows.append((label, seconds, info))
            print(f'{label:28s} {seconds:6.2f} s  {info["messages"] / seconds / 1e6:5.2f} M '
                  f'messages/s  {info["file"] / seconds / 1e6:6.1f} MB/s of file  '
                  f'{info["file"] * mb_h:5.1f} MB per hour of test  '
                  f'({seconds / sim_s:.2f} x the simulation)')
        info = rows[0][2]
        print(f'bytes of the write_run bag ({info["file"] / 1e6:.1f} MB, '
              f'{info["messages"]} messages, {info["chunks"]} chunks): '
              f'compressed chunks {info["compressed"] / 1e6:.2f} MB '
              f'({info["compressed"] * mb_h:.1f} MB/h, {info["compressed"] / info["messages"]:.1f}'
              f' B/message, from {info["raw"] / 1e6:.1f} MB of records), message indexes '
              f'{info["indexes"] / 1e6:.2f} MB ({info["indexes"] * mb_h:.1f} MB/h, '
              f'{info["indexes"] / info["messages"]:.1f} B/message), the rest '
              f'{(info["file"] - info["compressed"] - info["indexes"]) / 1e3:.1f} kB')
        before = rows[1][2]
        print(f'  message by message, ticks interleaved in each chunk: compressed chunks '
              f'{before["compressed"] / 1e6:.2f} MB; the CDR payload alone (no record '
              f'headers) would be {payload_only(result, CHUNK_SIZE, ZSTD_LEVEL) / 1e6:.2f} MB')
        print('chunk size / zstd level (write_run; default '
              f'{CHUNK_SIZE >> 10} KiB, level {ZSTD_LEVEL}):')
        for chunk_size in (256 << 10, 1 << 20, 4 << 20):
            for level in (1, 3, 6):
                path = tmp / f'opt_{chunk_size}_{level}'
                seconds = timed(with_options(result, chunk_size, level), path)
                info = anatomy(path)
                print(f'  {chunk_size >> 10:5d} KiB, level {level}: {seconds:5.2f} s, '
                      f'{info["file"] * mb_h:5.1f} MB/h (chunks {info["compressed"] * mb_h:4.1f}'
                      f' MB/h)')
                shutil.rmtree(path)
        start = time.perf_counter()
        read_bag(tmp / 'write_run')
        print(f'read_bag of the bag: {time.perf_counter() - start:.2f} s')


if __name__ == '__main__':
    main()
