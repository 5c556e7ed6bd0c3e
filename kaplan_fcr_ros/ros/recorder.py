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

No silent loss: a per-tick sample is stamped with the tick its publisher sent it for, from
the DDS publication sequence number (the k-th sample a publisher sends is tick k from its
first one), so a sample lost in transport leaves a gap at its own tick instead of shifting
every later one (``load_bag`` then finds the gap). At the end of a stepped run the recorder
compares each per-tick topic with the injector's tick count (``run/status`` ``ticks``): a
topic short of ticks is logged as an error and written, with every gap, to the bag on
``recorder/report`` (JSON, ``complete`` false); the launcher then reports the run incomplete.
``drop_samples`` (test only) discards samples on arrival to exercise that path.

Message bytes are stored as received, with one normalisation: a ``Bool`` arrives as 5 bytes
from a publisher in the same process and as 8 (padded to 4-byte alignment) from another
process; the padding is dropped, so every bag holds the 5-byte form that
:func:`~kaplan_fcr_ros.bag.writer.write_run` and rosbags write, whatever the layout.
"""

import functools
import json
import struct
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, String

from ..bag import cdr
from ..bag.writer import BagWriter
from ..live import LiveView
from ..topics import (ALL_TOPICS, BOOL, CLOCK, EXTRA_TOPICS, FLOAT64, FREQUENCY, GV_SETPOINT,
                      PLANT_SIGNAL_KEYS, PLANT_TIMING, POWER, RECORDER_TAP, RESULTS,
                      RUN_METADATA, RUN_STATUS, SCORED_TOPICS, SIGNAL_TOPICS, STRING, TICK_TIMES,
                      absolute, qos_profile, real_time_awaited)
from .common import declare, finished_future, mark_done, node_main, qos, touch
from .offered_qos import offered_profiles

MSG_CLASSES = {FLOAT64: Float64, BOOL: Bool, STRING: String, CLOCK: Clock}
NS_PER_TICK = 10_000_000
#: The recorder takes the waiting samples this often (s); the queues hold SIGNAL_QOS_DEPTH.
POLL_S = 0.005
#: The recorder's end-of-run report in the bag (not a graph topic: nothing publishes it).
REPORT_TOPIC = 'recorder/report'
#: Per-tick topics every stepped run has (the performance modes are optional for a governor).
REQUIRED = (FREQUENCY, GV_SETPOINT, POWER)


def parse_drops(items, where='drop_samples'):
    """``['fcr/frequency:1000:3']`` -> ``{'fcr/frequency': (1000, 3)}`` (test only)."""
    drops = {}
    for item in items:
        if not item or item == 'none':
            continue
        try:
            topic, first, count = item.rsplit(':', 2)
            drops[topic.strip('/')] = (int(first), int(count))
        except ValueError:
            raise ValueError(f'{where}: {item!r}: expected TOPIC:FIRST:COUNT, e.g. '
                             'fcr/frequency:1000:3') from None
    return drops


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
        self.heartbeat_file = declare(self, 'heartbeat_file', '', '',
                                      'touched after each flush of the bag (the launcher '
                                      'watches it; "" = none)')
        self.drops = parse_drops(declare(self, 'drop_samples', ['none'], '',
                                         'test only: TOPIC:FIRST:COUNT samples to discard'))
        extra = [n for n in declare(self, 'extra_topics', ['none'], '',
                                    'topics recorded beside the run\'s (EXTRA_TOPICS names)')
                 if n and n != 'none']
        self.awaited = [n for n in declare(self, 'await_topics', ['none'], '',
                                           'latched topics to have before closing')
                        if n and n != 'none']
        for name in extra + self.awaited:
            if name not in EXTRA_TOPICS:
                raise ValueError(f'extra_topics / await_topics: {name!r}: expected one of '
                                 f'{", ".join(EXTRA_TOPICS)}')
        self.bag = BagWriter(self.bag_path, background=True)
        # The live view (launch --live): every recorded sample also goes to Foxglove.
        live_port = declare(self, 'live_port', 0, '', 'serve the topics to Foxglove on this '
                            'WebSocket port (0: no live view)')
        live_host = declare(self, 'live_host', '127.0.0.1', '', 'address the live view '
                            'listens on (loopback unless opened)')
        self.live = LiveView(live_port, live_host, namespace=self.get_namespace()) \
            if live_port else None
        self.counts = {}
        self.arrived = {}  # samples that arrived, per topic (counts: the ones recorded)
        self.first_seq = {}  # per topic: publication sequence number of its first sample
        self.next_tick = {}  # per topic: the tick after the last one recorded
        self.gaps = {}  # per topic: [(first tick, count)] of the ticks never received
        self.expected_ticks = None
        self.report = None
        self.relative = {}
        self.per_tick = {absolute(t.name, self.get_namespace()) for t in SIGNAL_TOPICS}
        self.scored = {absolute(name, self.get_namespace()) for name in SCORED_TOPICS.values()}
        self.plant_scored = {absolute(name, self.get_namespace())
                             for key, name in SCORED_TOPICS.items() if key in PLANT_SIGNAL_KEYS}
        self.last_stamp = 0
        self.t0 = None
        self.ended_at = None
        self.have_final = False
        self.timing = {}  # real time: fcr/tick_times and plant/timing recorded, by name
        finished_future(self)
        self.failed = False
        self.closed = False
        ns = self.get_namespace()
        # The subscriptions live on a tap node the executor does not spin: the recorder takes
        # their samples itself (``_drain``), with the DDS message info (the EventsExecutor
        # cannot hand it to a callback), which carries the publication sequence number.
        self.tap = Node(RECORDER_TAP, namespace=self.get_namespace(), context=context,
                        enable_rosout=False, start_parameter_services=False)
        self.subs = []
        for topic in ALL_TOPICS + tuple(EXTRA_TOPICS[n] for n in extra):
            full = absolute(topic.name, ns)
            # the publishers' own QoS, asked of the graph when the first sample is written
            self.bag.add_topic(full, topic.msgtype, qos_profile(topic),
                               offered=functools.partial(offered_profiles, self.tap, full))
            if self.live is not None:
                self.live.add_topic(full, topic.msgtype, topic.latched)
            self.counts[full] = 0
            self.arrived[full] = 0
            self.relative[full] = topic.name
            self.next_tick[full] = 0
            sub = self.tap.create_subscription(MSG_CLASSES[topic.msgtype], topic.name,
                                               self._writer(full, topic.msgtype,
                                                            topic.latched),
                                               qos(topic), raw=True)
            self.subs.append(sub)
        self.create_timer(POLL_S, self._drain)
        self.create_timer(1.0, self._flush)

    def _drain(self):
        """Take every sample waiting on the tap's subscriptions, with its message info."""
        for sub in self.subs:
            while not self.closed:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                sub.callback(*taken)

    def _tick_of(self, full, info):
        """The tick of a per-tick sample: from its sequence number (the count as fallback)."""
        expected = self.next_tick[full]
        seq = info.get('publication_sequence_number') if isinstance(info, dict) else None
        tick = expected
        if isinstance(seq, int) and 0 < seq < 2 ** 62:
            first = self.first_seq.setdefault(full, seq)
            if seq - first >= expected:  # a restarted publisher counts from 1 again
                tick = seq - first
        if tick > expected:
            self.gaps.setdefault(full, []).append((expected, tick - expected))
        self.next_tick[full] = tick + 1
        return tick

    def _dropped(self, full):
        rule = self.drops.get(self.relative[full])
        n = self.arrived[full]
        self.arrived[full] += 1
        return rule is not None and rule[0] <= n < rule[0] + rule[1]

    def _writer(self, full, msgtype, latched):
        def write(raw, info):
            if self.closed:
                return
            per_tick = msgtype != CLOCK and not latched
            if per_tick and self.drops and self._dropped(full):
                return  # test only: as if the transport had lost it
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
                stamp = self._tick_of(full, info) * NS_PER_TICK
            if self.realtime and per_tick:
                self._tick_of(full, info)  # gaps are found in real time too
            self.last_stamp = max(self.last_stamp, stamp)
            if msgtype == BOOL and len(raw) == 8 and raw[5:] == b'\x00\x00\x00':
                raw = raw[:5]  # trailing CDR alignment padding (see the module docstring)
            self.bag.write(full, stamp, raw)
            if self.live is not None:
                self.live.log(full, stamp, raw)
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
            elif full.endswith(TICK_TIMES.name) or full.endswith(PLANT_TIMING.name):
                try:
                    self.timing[self.relative[full]] = json.loads(cdr.decode_string(raw))
                except ValueError:
                    self.timing[self.relative[full]] = None
            if self.ended_at is not None and (self.have_final or not self.expect_results
                                              or self.failed) and self._caught_up() \
                    and self._have_timing() and self._have_awaited():
                self.close()
        return write

    def _have_awaited(self):
        """The awaited latched topics (a bridge's end-of-run figures) are in the bag."""
        ns = self.get_namespace()
        return self.failed or all(self.counts.get(absolute(n, ns)) for n in self.awaited)

    def _have_timing(self):
        """Real time: the injector's and the plant's timing records are in (the verdict
        judges them, and ``score`` of the bag must see what the evaluator saw)."""
        return not self.realtime or self.failed or \
            self.timing.keys() >= {TICK_TIMES.name, PLANT_TIMING.name}

    def _caught_up(self):
        """
        Every signal topic heard from has its last tick (a peer's queue may lag). Real time:
        every scored topic heard from holds as many samples as the injector sent ticks, or the
        plant had run at "done" if fewer (its timing record; those samples were published
        before it but may still be in flight), so the bag holds what the live evaluator scored.
        """
        ticks = self.expected_ticks
        if self.failed or not isinstance(ticks, int):
            return True
        if self.realtime:
            others, plant = real_time_awaited(ticks, self.timing.get(TICK_TIMES.name),
                                              self.timing.get(PLANT_TIMING.name))
            return all(self.counts[full] >= (plant if full in self.plant_scored else others)
                       for full in self.scored if self.counts[full])
        return all(self.next_tick[full] >= ticks for full, n in self.counts.items()
                   if n and full in self.next_tick and full in self.per_tick)

    def check_counts(self):
        """
        At the end of a run: the per-tick topics short of the injector's tick count, as the
        report written to the bag (``None`` when the tick count is unknown).
        """
        ticks = self.expected_ticks
        if self.realtime or not isinstance(ticks, int) or self.failed:
            return None  # real time: the plant ticks on its own clock, not the injector's
        ns = self.get_namespace()
        required = {absolute(t.name, ns) for t in REQUIRED}
        topics, short = {}, []
        for full in sorted(self.per_tick):
            n = self.counts[full]
            if n == 0 and full not in required:
                continue  # an optional topic this governor does not publish
            gaps = [[first, count] for first, count in self.gaps.get(full, [])]
            topics[full] = {'recorded': n, 'expected': ticks, 'missing': max(0, ticks - n),
                            'gaps': gaps}
            if n < ticks:
                where = ', '.join(f'ticks {a}-{a + c - 1} (t = {a * 0.01:.2f}-'
                                  f'{(a + c - 1) * 0.01:.2f} s)' for a, c in gaps[:5])
                short.append(f'{full}: {n} of {ticks} ticks recorded, {ticks - n} lost'
                             + (f' at {where}' if where else ''))
        report = {'schema': 1, 'complete': not short, 'ticks': ticks, 'topics': topics,
                  'error': '; '.join(short) or None}
        if short:
            self.get_logger().error('samples lost, the run is not evaluable as recorded: '
                                    + '; '.join(short))
        return report

    def _flush(self):
        if self.closed:
            return
        if self.ended_at is not None and time.monotonic() - self.ended_at > \
                self.results_timeout_s:
            if self.have_final or not self.expect_results:
                ticks = self.expected_ticks
                short = [f'{full}: {self.counts[full]} of {ticks}' for full in sorted(self.scored)
                         if isinstance(ticks, int) and 0 < self.counts[full] < ticks]
                self.get_logger().warning(
                    f'closing the bag after {self.results_timeout_s:g} s without every tick'
                    + (f' ({"; ".join(short)} samples)' if short else ''))
            else:
                self.get_logger().warning('no final evaluator result; closing the bag without '
                                          'it')
            self.close()
            return
        self.bag.flush()
        touch(self.heartbeat_file)  # the executor and the bag's writer both got this far

    def close(self):
        if not self.closed:
            self.closed = True
            self.report = self.check_counts()
            if self.report is not None:
                name = absolute(REPORT_TOPIC, self.get_namespace())
                self.bag.add_topic(name, STRING, qos_profile(RUN_METADATA))
                self.bag.write(name, self.last_stamp, cdr.encode_string(json.dumps(
                    self.report)))
            self.bag.close()
            if self.live is not None:
                self.live.close()
        mark_done(self)

    def on_stop(self):
        self.close()

    def destroy_node(self):
        self.tap.destroy_node()
        return super().destroy_node()


def main(args=None):
    node_main(lambda ctx: McapRecorderNode(ctx), args)


if __name__ == '__main__':
    main()
