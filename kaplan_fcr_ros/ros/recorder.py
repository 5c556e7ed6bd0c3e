"""
mcap_recorder: writes every topic of the run, CDR as received, to a rosbag2/MCAP bag.

Stamps: in stepped mode the i-th sample of a 100 Hz topic is tick i (``i * 10 ms``, the
sim time); ``clock`` is stamped with its own value; in real-time mode samples are stamped
with their arrival time from the start of the run. The bag is flushed every second (chunk
closed and written with a complete summary and footer, metadata.yaml rewritten; the file
writing on a background thread, off the executor) so a crash loses at most the last second
and leaves a bag every MCAP tool opens; it is closed when
the injector reports the run over and the evaluator's final result has arrived (or after
``results_timeout_s``).
"""

import json
import struct
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, String

from ..bag import cdr
from ..bag.writer import BagWriter
from ..topics import (ALL_TOPICS, BOOL, CLOCK, FLOAT64, RESULTS, RUN_STATUS, STRING, absolute,
                      qos_profile)
from .common import declare, finished_future, mark_done, qos, spin_node

MSG_CLASSES = {FLOAT64: Float64, BOOL: Bool, STRING: String, CLOCK: Clock}


class McapRecorderNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('mcap_recorder', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        self.bag_path = declare(self, 'bag_path', 'runs/ros_run', '', 'bag directory to write')
        self.realtime = declare(self, 'mode', 'stepped', '', 'stepped or realtime') == 'realtime'
        self.expect_results = declare(self, 'expect_results', True, '',
                                      'wait for the evaluator final result before closing')
        self.results_timeout_s = declare(self, 'results_timeout_s', 10.0, 's',
                                         'close this long after the run ends at the latest')
        self.bag = BagWriter(self.bag_path, background=True)
        self.counts = {}
        self.last_stamp = 0
        self.t0 = None
        self.ended_at = None
        self.have_final = False
        finished_future(self)
        self.failed = False
        self.closed = False
        ns = self.get_namespace()
        for topic in ALL_TOPICS:
            full = absolute(topic.name, ns)
            self.bag.add_topic(full, topic.msgtype, qos_profile(topic))
            self.counts[full] = 0
            self.create_subscription(MSG_CLASSES[topic.msgtype], topic.name,
                                     self._writer(full, topic.msgtype, topic.latched),
                                     qos(topic), raw=True)
        self.create_timer(1.0, self._flush)

    def _writer(self, full, msgtype, latched):
        def write(raw):
            if self.closed:
                return
            if self.realtime:
                now = time.monotonic_ns()
                self.t0 = self.t0 if self.t0 is not None else now
                stamp = now - self.t0
            elif msgtype == CLOCK:
                sec, nsec = struct.unpack_from('<iI', raw, 4)
                stamp = sec * 1_000_000_000 + nsec
            elif latched:
                stamp = self.last_stamp
            else:
                stamp = self.counts[full] * 10_000_000
            self.last_stamp = max(self.last_stamp, stamp)
            self.bag.write(full, stamp, raw)
            self.counts[full] += 1
            if full.endswith(RUN_STATUS.name):
                state = json.loads(cdr.decode_string(raw)).get('state')
                if state in ('done', 'failed'):
                    self.ended_at = time.monotonic()
                    self.failed = state == 'failed'
                    self.expected_ticks = json.loads(cdr.decode_string(raw)).get('ticks')
            elif full.endswith(RESULTS.name):
                if json.loads(cdr.decode_string(raw)).get('partial') is False:
                    self.have_final = True
            if self.ended_at is not None and (self.have_final or not self.expect_results
                                              or self.failed) and self._caught_up():
                self.close()
        return write

    def _caught_up(self):
        """Stepped: every signal topic heard from has all ticks (a peer's queue may lag)."""
        ticks = getattr(self, 'expected_ticks', None)
        if self.realtime or self.failed or not isinstance(ticks, int):
            return True
        return all(n >= ticks for full, n in self.counts.items()
                   if n and full.rsplit('/', 1)[-1] not in ('metadata', 'results', 'status'))

    def _flush(self):
        if self.closed:
            return
        if self.ended_at is not None and time.monotonic() - self.ended_at > \
                self.results_timeout_s:
            self.get_logger().warning('no final evaluator result; closing the bag without it')
            self.close()
            return
        self.bag.flush()

    def close(self):
        if not self.closed:
            self.closed = True
            self.bag.close()
        mark_done(self)

    def on_stop(self):
        self.close()


def main(args=None):
    raise SystemExit(spin_node(lambda ctx: McapRecorderNode(ctx), args))


if __name__ == '__main__':
    main()
