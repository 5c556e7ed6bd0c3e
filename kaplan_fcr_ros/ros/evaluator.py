"""
fcr_evaluator: scores the run live and publishes ``evaluator/results`` (JSON, latched).

Partial results go out as requirements become determinable (at the end of each hold or
ramp window in the run's events, and every ``partial_every_s`` of sim time); they carry
``"partial": true`` and ``"passed": null``: a verdict on rows, never on the run. The final
result (``"partial": false``), when the injector reports the run done, is ``score_run`` on
everything received: the same function and data as ``kaplan-fcr score`` on the bag. A
real-time run is judged by the timing the injector reports with "done" (the real-time
quality gate of ``EvaluationSettings``: ``realtime_max_late_share``,
``realtime_max_lateness_s``, also parameters of this node).
"""

import json
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, String

from .. import DT
from ..bag.reader import check_run_metadata
from ..errors import InputError
from ..evaluation.recordings import (OPTIONAL_SIGNALS, SCORED_TOPICS, pair_by_count,
                                     real_time_ticks)
from ..evaluation.score import score_run
from ..evaluation.setpoints import run_setpoint_count, run_setpoints, setpoint_record
from ..evaluation.settings import EvaluationSettings
from ..signals.editions import DEFAULT_EDITION, load_edition
from ..evaluation.timing import with_loop_timing
from ..topics import (BOOL, GV_SETPOINT, LATENCY_RECORDS, PLANT_SIGNAL_KEYS, PLANT_TIMING,
                      POWER, RESULTS,
                      RUN_METADATA, RUN_STATUS, TICK_TIMES, TOPIC_OF_SIGNAL, real_time_awaited)
from .common import LATCHED, declare, node_main, qos


class FcrEvaluatorNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('fcr_evaluator', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        self.t_fme = declare(self, 't_fme_s', 1.0, 's', 'FME time constant for sine scoring')
        self.partial_every_s = declare(self, 'partial_every_s', 60.0, 's',
                                       'publish partial results this often (sim time)')
        self.partial_results = declare(self, 'partial_results', True, '',
                                       'publish partial results while the run goes on')
        self.final_timeout_s = declare(self, 'final_timeout_s', 3.0, 's',
                                       'wait this long for the last ticks after the run ends')
        self.mode_realtime = declare(self, 'mode', 'stepped', '', 'stepped or realtime') == \
            'realtime'
        defaults = EvaluationSettings()
        max_share = declare(self, 'realtime_max_late_share', defaults.realtime_max_late_share,
                            '', 'real-time gate: largest share of ticks more than 5 ms late')
        max_late = declare(self, 'realtime_max_lateness_s', defaults.realtime_max_lateness_s,
                           's', 'real-time gate: largest lateness of any tick')
        # Latency records to wait for and gate (evaluation/latency.py): a PLC bridge's
        # plc/io_timing in a --governor modbus run.
        self.latency_topics = [n for n in declare(
            self, 'latency_topics', ['none'], '', 'latched topics with latency records to '
            'gate (plc/io_timing)') if n and n != 'none']
        for name in self.latency_topics:
            if name not in LATENCY_RECORDS:
                raise ValueError(f'latency_topics: {name!r}: expected one of '
                                 f'{", ".join(LATENCY_RECORDS)}')
        limits = {key: declare(self, key, getattr(defaults, key), unit, text) for key, unit, text
                  in (('plc_io_max_median_s', 's', 'PLC I/O gate: largest median round trip'),
                      ('plc_io_max_p99_s', 's', 'PLC I/O gate: largest 99th percentile'),
                      ('plc_io_max_s', 's', 'PLC I/O gate: largest round trip'),
                      ('plc_io_max_failed', '', 'PLC I/O gate: most ticks without an answer'),
                      ('plc_io_max_skipped_share', '', 'PLC I/O gate: largest share of ticks '
                       'the bridge skipped'))}
        max_age = declare(self, 'realtime_max_setpoint_age_s',
                          defaults.realtime_max_setpoint_age_s, 's',
                          'real-time gate: oldest setpoint a plant tick may use')
        max_latency = declare(self, 'realtime_max_setpoint_latency_s',
                              defaults.realtime_max_setpoint_latency_s, 's',
                              'real-time gate: largest setpoint latency')
        self.settings = EvaluationSettings(t_fme_s=self.t_fme,
                                           realtime_max_late_share=max_share,
                                           realtime_max_lateness_s=max_late,
                                           realtime_max_setpoint_age_s=max_age,
                                           realtime_max_setpoint_latency_s=max_latency,
                                           **limits)
        self.latency = {}
        for name in self.latency_topics:
            self.create_subscription(String, name, self._latency_setter(name), LATCHED)
        topics = [TOPIC_OF_SIGNAL[key] for key in SCORED_TOPICS]  # what the scorers read
        self.data = {t.key: [] for t in topics}
        for topic in topics:
            self.create_subscription(Bool if topic.msgtype == BOOL else Float64, topic.name,
                                     self._appender(topic.key), qos(topic))
        # The governor's setpoints in the order published (their range, start and response
        # are judged: evaluation/setpoints.py); not a per-tick signal for an own-clock one.
        self.setpoints = []
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint, qos(GV_SETPOINT))
        self.create_subscription(String, RUN_METADATA.name, self._on_metadata, LATCHED)
        self.create_subscription(String, RUN_STATUS.name, self._on_status, LATCHED)
        self.records = {}  # real time: fcr/tick_times and plant/timing, as they arrive
        for topic in (TICK_TIMES, PLANT_TIMING):
            self.create_subscription(String, topic.name, self._recorder_of(topic.name),
                                     LATCHED)
        self.results_pub = self.create_publisher(String, RESULTS.name, LATCHED)
        self.metadata = None
        self.metadata_error = None
        self.timing = None  # the injector's tick timing, with its "done"
        self.checkpoints = []
        self.final = None
        self.expected_ticks = None
        self.done_at = None
        self.create_timer(0.5, self._final_timeout)

    def _latency_setter(self, topic):
        def store(msg):
            try:
                record = json.loads(msg.data)
            except ValueError:
                record = None
            self.latency[LATENCY_RECORDS[topic]] = record if isinstance(record, dict) else None
            if self.expected_ticks is not None:
                self._try_final()
        return store

    def _appender(self, key):
        store = self.data[key]
        if key == POWER.key:
            def append(msg):
                store.append(msg.data)
                self._maybe_partial(len(store))
                if self.expected_ticks is not None:
                    self._try_final()
            return append

        def append_other(msg):
            store.append(msg.data)
            if self.expected_ticks is not None:
                self._try_final()
        return append_other

    def _on_setpoint(self, msg):
        self.setpoints.append(msg.data)
        if self.expected_ticks is not None:
            self._try_final()

    def _plant_record(self):
        # Real time only: a stepped run's setpoints are one per tick (run_setpoint_count).
        return (self.records.get(PLANT_TIMING.name) or {}) if self.mode_realtime else None

    def _run_setpoints(self):
        return run_setpoints(self.setpoints, self.expected_ticks, self._plant_record())

    def _on_metadata(self, msg):
        try:
            try:
                meta = json.loads(msg.data)
            except ValueError as exc:
                raise InputError(f'run/metadata: not valid JSON ({exc})') from None
            check_run_metadata(meta, 'run/metadata')
        except InputError as exc:
            self.metadata_error = str(exc)
            self.get_logger().error(f'{exc}; the run cannot be scored')
            return
        self.metadata = meta
        events = self.metadata.get('events', {})
        edition = self.metadata.get('edition') or DEFAULT_EDITION
        at_s = load_edition(edition)['limits']['fcr_d_activation']['at_s']
        times = []
        for window in (events.get('windows') or {}).values():
            times.append(window[1])
        for ramp in events.get('ramps') or []:
            times += [ramp['start_s'] + at_s, ramp['hold_until_s']]
        self.checkpoints = sorted(int(round(x / DT)) for x in times)

    def _recorder_of(self, name):
        def on_record(msg):
            try:
                self.records[name] = json.loads(msg.data)
            except ValueError:
                self.get_logger().error(f'{name}: not valid JSON; the run is judged without it')
                self.records[name] = None
            if self.expected_ticks is not None:
                self._try_final()
        return on_record

    def _maybe_partial(self, n):
        if self.metadata is None or self.final is not None or not self.partial_results:
            return
        every = max(1, int(round(self.partial_every_s / DT)))
        due = (self.checkpoints and n >= self.checkpoints[0]) or n % every == 0
        if not due:
            return
        while self.checkpoints and n >= self.checkpoints[0]:
            self.checkpoints.pop(0)
        self.publish(partial=True)

    def _arrays(self):
        # The pairing ``score`` of a real-time bag uses too (sample i is tick i).
        if self.mode_realtime:
            n, signals, _notes = pair_by_count(self.data, *real_time_ticks(
                self.records.get(TICK_TIMES.name), self.records.get(PLANT_TIMING.name)))
        else:
            n, signals, _notes = pair_by_count(self.data)
        return np.arange(n) * DT, signals

    def score(self, partial=False):
        t, signals = self._arrays()
        meta = self.metadata
        if self.timing and not meta.get('timing'):  # "done" can overtake the metadata
            meta = dict(meta, timing=self.timing)
        meta = with_loop_timing(meta, self.records.get(TICK_TIMES.name),
                                self.records.get(PLANT_TIMING.name))
        if self.latency_topics:  # a record that never arrived is None: not evaluable
            meta = dict(meta, latency={LATENCY_RECORDS[n]: self.latency.get(LATENCY_RECORDS[n])
                                       for n in self.latency_topics})
        meta = dict(meta, setpoints=setpoint_record(self._run_setpoints(),
                                                    signals.get('frequency', ()), meta))
        return score_run(t, signals, meta, self.settings, partial=partial).to_dict()

    def publish(self, partial):
        result = self.score(partial)
        if partial:
            # Rows that cannot be answered yet are simply absent: only determinable ones;
            # no verdict for the run before its final result.
            result = dict(result, partial=True, passed=None)
        else:
            result = dict(result, partial=False)
            self.final = result
        self.results_pub.publish(String(data=json.dumps(result)))

    def _on_status(self, msg):
        status = json.loads(msg.data)
        if isinstance(status.get('timing'), dict):
            self.timing = status['timing']
        if status.get('state') == 'done' and self.final is None:
            # Topics from other publishers may still be in flight: wait for every tick.
            self.expected_ticks = int(status.get('ticks', 0))
            self.done_at = time.monotonic()
            self._try_final()

    def _try_final(self):
        if self.final is not None or self.metadata is None:
            return
        if any(LATENCY_RECORDS[n] not in self.latency for n in self.latency_topics):
            return  # the latency records come just after "done" (or the timeout scores)
        # An optional topic nobody published (a governor without performance modes) is not
        # waited for.
        if self.mode_realtime:
            # Real time: the injector's and the plant's timing records are part of the
            # verdict (the real-time gate); they come at the end of the run.
            timing = self.timing or (self.metadata or {}).get('timing') or {}
            if timing.get('loop_records') and not all(
                    name in self.records for name in (TICK_TIMES.name, PLANT_TIMING.name)):
                return
        # Every topic heard from has every tick to be scored: in real time the plant's last
        # samples may still be in flight when "done" and its timing record arrive (they were
        # published before it; the recorder waits for them too, so ``score`` of the bag
        # scores what this scores).
        others = plant = self.expected_ticks
        if self.mode_realtime:
            others, plant = real_time_awaited(self.expected_ticks,
                                              self.records.get(TICK_TIMES.name),
                                              self.records.get(PLANT_TIMING.name))
        if not all(len(v) >= (plant if k in PLANT_SIGNAL_KEYS else others)
                   for k, v in self.data.items() if v or k not in OPTIONAL_SIGNALS):
            return
        # The setpoints the plant ran with (stepped: one per tick; real time: as far as the
        # plant's record says) before the verdict on them.
        needed = run_setpoint_count(self.expected_ticks, self._plant_record())
        if self.setpoints and len(self.setpoints) < (needed or 0):
            return
        self.publish(partial=False)

    def _final_timeout(self):
        if self.final is None and self.done_at is not None and self.metadata is not None \
                and time.monotonic() - self.done_at > self.final_timeout_s:
            self.get_logger().warning('final result from incomplete data: some ticks missing')
            self.publish(partial=False)


def main(args=None):
    node_main(lambda ctx: FcrEvaluatorNode(ctx), args)


if __name__ == '__main__':
    main()
