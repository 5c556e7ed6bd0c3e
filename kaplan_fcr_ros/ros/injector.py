"""
fcr_injector: plays the frequency measurement equipment (FME) and owns time.

Stepped mode: for tick k it publishes ``clock`` then ``fcr/frequency`` and sends tick k + 1
only after ``plant/power`` for tick k arrived; it starts when every expected peer is matched
and fails, naming the node and topic it waited for, when a peer stalls. Real-time mode: a
100 Hz wall-clock timer; tick lateness is measured and written into ``run/metadata``.

It offers the run's operating point to the governor on ``run/operating_point`` (latched, from
construction on), checks before the first tick and twice a second during the run that no
other graph or foreign publisher shares the namespace (``isolation``), and reports progress
on ``run/status`` (``running`` with ``sent`` of ``ticks``) every 10 % or 30 s.

The node's supervision timer (0.1 s) calls three plain classes, each of one concern:
:class:`StartGate` (when the first tick may go), :class:`IsolationGuard` (the namespace holds
this run only) and :class:`Watchdog` (every peer still answering).
"""

import json
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from .. import DT
from ..core.contract import (GOVERNOR_TIMEOUT_S, ContractBroken, OneForOne, check_finite,
                             qos_problems)
from ..topics import (CLOCK_TOPIC, EVALUATOR, FREQUENCY, GOVERNOR, GV_SETPOINT, OPERATING_POINT,
                      PLANT, POWER, RECORDER, RECORDER_TAP, RUN_METADATA, RUN_STATUS,
                      TICK_TIMES, absolute, volatile_readers)
from .common import (LATCHED, PacedTicker, declare, declare_run, endpoints, finished_future,
                     load_run, mark_done, node_main, operating_point, qos, status, tick_clock,
                     touch)
from .isolation import UNKNOWN, ClaimListener, duplicate_nodes, foreign_publishers

LATE_S = 0.005
#: Isolation checks a foreign writer may stay unnamed before the run fails without its name.
NAMING_CHECKS = 4
#: Supervision ticks (0.1 s) an endpoint of incompatible QoS may stay unnamed before the run
#: is refused without its node's name.
QOS_NAMING_TICKS = 20
#: Graph checks (isolation) every this many supervision ticks of 0.1 s.
GUARD_EVERY = 5
#: A progress notice on run/status every 10 % of the ticks, or this often (wall clock).
PROGRESS_EVERY_S = 30.0


#: What :meth:`StartGate.check` and :meth:`IsolationGuard.verdict` say while they wait.
WAIT = 'wait'


class StartGate:
    """
    When the injector's first tick may go: every expected peer is on the graph
    (:meth:`missing`), the governor's QoS fits, every peer is matched from both sides
    (:meth:`unmatched`), and then ``settle_s`` have passed. A plain class over the injector
    ``node``'s graph queries and its own writers and readers (``freq_pub``, ``clock_pub``,
    ``op_pub``, ``setpoint_sub``, ``power_sub``), so that it can be driven by hand.
    """

    def __init__(self, node, expected, settle_s, start_timeout_s, governor_kind, created):
        self.node, self.expected, self.settle_s = node, expected, settle_s
        self.start_timeout_s, self.governor_kind, self.created = (start_timeout_s,
                                                                  governor_kind, created)
        self.qos_naming = 0
        self.ready_since = None

    def missing(self):
        """What the graph lacks: readers and writers the run needs, by node and topic."""
        node = self.node
        ns = node.get_namespace()
        missing = []
        subs = node.count_subscribers(FREQUENCY.name)
        if subs < self.expected:
            names = sorted({i.node_name for i in
                            node.get_subscriptions_info_by_topic(node.freq_pub.topic_name)})
            missing.append(f'{self.expected - subs} more subscriber(s) of '
                           f'{absolute(FREQUENCY.name, ns)} (matched: '
                           f'{", ".join(names) or "none"})')
        if node.count_publishers(GV_SETPOINT.name) < 1:
            missing.append(f'a governor publishing {absolute(GV_SETPOINT.name, ns)}')
        if node.count_subscribers(GV_SETPOINT.name) < 2:
            missing.append(f'kaplan_plant subscribing {absolute(GV_SETPOINT.name, ns)}')
        if node.count_publishers(POWER.name) < 1:
            missing.append(f'kaplan_plant publishing {absolute(POWER.name, ns)}')
        return missing

    def unmatched(self):
        """What the graph has but DDS has not matched yet (after :meth:`missing` and the
        QoS check: an incompatible endpoint never matches, and is named by that check)."""
        node = self.node
        ns = node.get_namespace()
        missing = []
        # Seen on the graph is not yet matched: the DDS endpoints, from this side ...
        matched = node.freq_pub.get_subscription_count()
        if matched < self.expected:
            missing.append(f'{self.expected - matched} more matched reader(s) of '
                           f'{absolute(FREQUENCY.name, ns)} (on the graph, not matched yet)')
        clock_readers = len(volatile_readers(CLOCK_TOPIC))
        if node.clock_pub.get_subscription_count() < clock_readers:
            missing.append(f'{clock_readers} matched reader(s) of '
                           f'{absolute(CLOCK_TOPIC.name, ns)} (the recorder)')
        if node.setpoint_sub.get_publisher_count() < 1:
            missing.append(f'a matched writer of {absolute(GV_SETPOINT.name, ns)}')
        if node.power_sub.get_publisher_count() < 1:
            missing.append(f'a matched writer of {absolute(POWER.name, ns)}')
        # ... and from the peers' side: every reader of the latched operating point has
        # acknowledged it (a transient-local reader, as the built-in and the example
        # governors' and the PLC bridge's, acknowledges once matched from its side; a volatile
        # one counts as acknowledged and proves nothing). Without this a governor whose
        # frequency reader matched late lost the first ticks (it heard nothing for a second
        # beside another graph on a loaded machine).
        # The plant, and the built-in governor, read it only once each of their per-tick
        # writers has matched every reader of the graph (ros/common.MatchedGate): their
        # acknowledgement is the graph's, not only this node's, readiness.
        readers = node.count_subscribers(OPERATING_POINT.name)
        names = sorted({i.node_name for i in node.get_subscriptions_info_by_topic(
            node.op_pub.topic_name)})
        if node.op_pub.get_subscription_count() < readers or \
                not node.op_pub.wait_for_all_acked(Duration(seconds=0)):
            missing.append(f'the readers of {absolute(OPERATING_POINT.name, ns)} '
                           f'({", ".join(names) or "none"}) to acknowledge it')
        else:
            waiting = [name for name in self.gated() if name not in names]
            if waiting:
                missing.append(f'{", ".join(waiting)} to match every reader of its per-tick '
                               f'topics (it then reads {absolute(OPERATING_POINT.name, ns)})')
        return missing

    def gated(self):
        """Our nodes that read the operating point only once their per-tick writers are
        matched (common.MatchedGate): the plant, always part of the graph, and the built-in
        governor (also one of an unknown kind, as a launch file's, when it is on the graph;
        never a node of another kind that took its name)."""
        gated = [PLANT]
        node = self.node
        if self.governor_kind == 'builtin' or (not self.governor_kind and GOVERNOR in {
                name for name, ns in node.get_node_names_and_namespaces()
                if ns == node.get_namespace()}):
            gated.append(GOVERNOR)
        return gated

    def check(self, now, governor_record):
        """
        One look: ``(WAIT, None)``, ``('fail', reason)`` or ``('go', record)`` with the
        governor's record (``governor_record()``, its QoS checked in this same look).
        """
        node = self.node
        missing = self.missing()
        record = None
        if not missing:
            record = governor_record()
            problems = qos_problems(record['setpoint_publishers'],
                                    record['frequency_subscribers'],
                                    absolute(GV_SETPOINT.name, node.get_namespace()),
                                    node.freq_pub.topic_name)
            if problems and any(UNKNOWN in p for p in problems) and \
                    self.qos_naming < QOS_NAMING_TICKS:
                self.qos_naming += 1  # the writer is seen before its node's name
                return WAIT, None
            if problems:
                return 'fail', '; '.join(problems)
            missing = self.unmatched()
        if missing:
            self.ready_since = None
            if now - self.created > self.start_timeout_s:
                return 'fail', (f'graph incomplete after {self.start_timeout_s:g} s: waiting '
                                'for ' + '; '.join(missing))
            return WAIT, None
        self.ready_since = self.ready_since or now
        if now - self.ready_since >= self.settle_s:
            return 'go', record
        return WAIT, None


class IsolationGuard:
    """
    Whether the namespace holds this run's graph only: the launcher's claim, no node twice,
    no foreign publisher of a topic of ours (ros/isolation.py). A foreign writer seen before
    its node's name is looked at again, up to ``NAMING_CHECKS`` times, so that the failure
    can name it.
    """

    def __init__(self, node, claims, governor_kind):
        self.node, self.claims, self.governor_kind = node, claims, governor_kind
        self.grace = 0

    def problems(self):
        ns = self.node.get_namespace()
        problems = self.claims.problems()
        duplicates = duplicate_nodes(self.node, ns)
        if duplicates:
            problems.append('a second graph in the namespace: ' + ', '.join(
                f'{n} (twice)' for n in duplicates))
        problems += foreign_publishers(self.node, ns, self.governor_kind)
        return problems

    def verdict(self, patient=True, running=True):
        """None (isolated), ``WAIT`` (``patient``: a writer not named yet) or the failure
        reason (``running``: said to leave nothing of the run scored)."""
        problems = self.problems()
        if not problems:
            return None
        if patient and any(UNKNOWN in p for p in problems) and self.grace < NAMING_CHECKS:
            self.grace += 1
            return WAIT
        return ('isolation: ' + '; '.join(problems) + ' (another run or a foreign node in '
                'this namespace and domain' + ('; nothing of it is scored)' if running
                                               else ')'))


class Watchdog:
    """
    The running graph's liveness, judged from what the injector ``node`` counts: the
    governor's node still on the graph; stepped, each tick answered within ``watchdog_s``
    (naming the governor or the plant that did not); real time, the governor publishing
    within ``governor_timeout_s`` and the plant within ``watchdog_s``.
    """

    def __init__(self, node, watchdog_s, governor_timeout_s, realtime):
        self.node, self.watchdog_s = node, watchdog_s
        self.governor_timeout_s, self.realtime = governor_timeout_s, realtime

    def check(self, now):
        """None, or the reason the run fails."""
        node = self.node
        ns = node.get_namespace()
        if node.count_publishers(GV_SETPOINT.name) == 0:
            return (f'{node.gov_name} exited: its node left the graph at tick {node.sent} '
                    f'(no publisher of {absolute(GV_SETPOINT.name, ns)} any more; '
                    f'{node._last_setpoint_text(now)})')
        if self.realtime:
            # Real time: each peer keeps its own schedule; one that goes quiet is named.
            quiet_governor = now - (node.last_setpoint or node.started)
            if quiet_governor > self.governor_timeout_s:
                return (f'watchdog: {node.gov_name} published nothing on '
                        f'{absolute(GV_SETPOINT.name, ns)} for {quiet_governor:.1f} s '
                        f'(limit {self.governor_timeout_s:g} s, --governor-timeout; real '
                        f'time, tick {node.sent}; {node._last_setpoint_text(now)})')
            if now - node.last_progress > self.watchdog_s:
                return (f'watchdog: kaplan_plant published nothing on '
                        f'{absolute(POWER.name, ns)} for {now - node.last_progress:.1f} s '
                        f'(real time, tick {node.sent})')
            return None
        if now - node.last_progress > self.watchdog_s:
            k = node.sent - 1
            if node.setpoints < node.sent:
                return (f'watchdog: {node.governor_name()} did not answer tick {k} '
                        f'({absolute(FREQUENCY.name, ns)}) on '
                        f'{absolute(GV_SETPOINT.name, ns)} within {self.watchdog_s:g} s')
            return (f'watchdog: kaplan_plant did not answer tick {k} '
                    f'({absolute(GV_SETPOINT.name, ns)}) on '
                    f'{absolute(POWER.name, ns)} within {self.watchdog_s:g} s')
        return None



class FcrInjector(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__('fcr_injector', namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        self.params = declare_run(self)
        self.watchdog_s = declare(self, 'watchdog_s', 5.0, 's',
                                  'fail when a peer has not answered a tick for this long')
        self.start_timeout_s = declare(self, 'start_timeout_s', 30.0, 's',
                                       'fail when the graph is not complete after this long')
        self.expected = declare(self, 'expected_frequency_subscribers', 3, '',
                                'subscribers of fcr/frequency to wait for (governor, '
                                'evaluator, recorder)')
        self.settle_s = declare(self, 'settle_s', 0.5, 's', 'wait after the graph is complete')
        self.run_id = declare(self, 'run_id', '', '', "the launcher's run id (run/claim)")
        self.governor_kind = declare(self, 'governor', '', '',
                                     'builtin, external or "" (unknown): who may publish the '
                                     'governor topics')
        self.heartbeat_file = declare(self, 'heartbeat_file', '', '',
                                      'touched twice a second while the injector supervises '
                                      'the run (the launcher watches it; "" = none)')
        self.heartbeat = time.monotonic()  # when the supervision timer last ran
        self.governor_timeout_s = declare(self, 'governor_timeout_s', GOVERNOR_TIMEOUT_S, 's',
                                          'real time: fail when the governor has published '
                                          'nothing for this long')
        self.spec, self.request = load_run(self.params)  # the run, resolved once
        self.mode = self.spec.mode
        self.frequency = np.asarray(self.request.signal.f, dtype=float)
        self.realtime = self.mode == 'realtime'
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC.name, qos(CLOCK_TOPIC))
        self.freq_pub = self.create_publisher(Float64, FREQUENCY.name, qos(FREQUENCY))
        self.meta_pub = self.create_publisher(String, RUN_METADATA.name, LATCHED)
        self.tick_times_pub = self.create_publisher(String, TICK_TIMES.name, LATCHED)
        self.status_pub = self.create_publisher(String, RUN_STATUS.name, LATCHED)
        self.power_sub = self.create_subscription(Float64, POWER.name, self._on_power,
                                                  qos(POWER))
        self.setpoint_sub = self.create_subscription(Float64, GV_SETPOINT.name,
                                                     self._on_setpoint, qos(GV_SETPOINT))
        self.metadata = self.request.metadata(mode=self.mode)
        # The operating point, offered to the governor before the first tick (latched). Its
        # writer is created after the frequency writer on purpose: a peer that acknowledged
        # it has processed the announcement of fcr/frequency's writer before (one ordered,
        # reliable discovery stream per participant), so its frequency reader is matched
        # from its side too (StartGate.unmatched).
        self.op_pub = self.create_publisher(String, OPERATING_POINT.name, qos(OPERATING_POINT))
        self.op_pub.publish(String(data=json.dumps(operating_point(
            self.request, self.mode, self.run_id))))
        self.claims = ClaimListener(self, self.run_id)
        self.supervised = 0
        self.progress_decile = 0
        self.progress_at = None
        self.sent = 0
        self.powers = 0
        self.setpoints = 0
        self.state = 'waiting'
        finished_future(self)
        self.failed = False
        self.reason = ''
        self.created = time.monotonic()
        self.last_progress = None
        self.lateness = []
        self.sent_at = []  # real time: monotonic time each tick's frequency left
        self.contract = None  # stepped: the one-for-one rule (core/contract.py), from start
        self.early_setpoints = 0  # setpoints before the first tick
        self.pausing = False
        self.contract_broken = None  # the first break of the contract, failed on supervision
        self.gov_name = None
        self.last_setpoint = None
        self.last_setpoint_tick = None
        self.gate = StartGate(self, self.expected, self.settle_s, self.start_timeout_s,
                              self.governor_kind, self.created)
        self.isolation = IsolationGuard(self, self.claims, self.governor_kind)
        self.watchdog = Watchdog(self, self.watchdog_s, self.governor_timeout_s, self.realtime)
        self.control = self.create_timer(0.1, self._supervise)
        self.ticker = None

    # -- start -------------------------------------------------------------------------
    def _governor_record(self):
        """Which governor runs (into run/metadata): built-in or external, its nodes and the
        QoS its setpoint writers offer."""
        ns = self.get_namespace()
        pubs = endpoints(self.get_publishers_info_by_topic(absolute(GV_SETPOINT.name, ns)))
        subs = [e for e in endpoints(self.get_subscriptions_info_by_topic(
            self.freq_pub.topic_name)) if e['node'] not in (EVALUATOR, RECORDER, RECORDER_TAP)]
        kind = self.governor_kind or 'unknown'
        return {'kind': kind, 'name': self.governor_name(),
                'nodes': sorted({e['node'] for e in pubs}),
                'setpoint_publishers': pubs, 'frequency_subscribers': subs,
                'settings': ("the unit's governor keys" if kind == 'builtin' else
                             "not the unit's governor keys (they describe the built-in one)")}

    def _start(self, record):
        """The first tick; ``record``: ``_governor_record()``, its QoS checked in this same
        supervision tick (_supervise)."""
        self.gov_name = record['name']
        self.metadata['governor'] = record
        if not self.realtime:
            self.contract = OneForOne(self.gov_name,
                                      absolute(GV_SETPOINT.name, self.get_namespace()))
            if self.early_setpoints:
                self.contract.answers = self.early_setpoints - 1
                try:
                    self.contract.setpoint(0.0)
                except ContractBroken as exc:
                    self._fail(f'governor contract: {exc}')
                    return
        self.meta_pub.publish(String(data=json.dumps(self.metadata)))
        self.status_pub.publish(String(data=status('running', ticks=len(self.frequency))))
        self.state = 'running'
        self.started = time.monotonic()
        self.last_progress = self.started
        self.progress_at = self.started
        if self.realtime:
            self.start_delay_s = 0.0
            self.ticker = PacedTicker(self, DT, self._realtime_tick)
        else:
            self._send()

    def governor_name(self):
        """The node publishing the setpoints (the built-in fcr_governor or the user's)."""
        names = sorted({i.node_name for i in
                        self.get_publishers_info_by_topic(
                            absolute(GV_SETPOINT.name, self.get_namespace()))})
        return ', '.join(names) or 'fcr_governor'

    def _progress(self, now):
        total = len(self.frequency)
        decile = min(10, self.sent * 10 // max(1, total))
        if decile > self.progress_decile or now - self.progress_at >= PROGRESS_EVERY_S:
            self.progress_decile = decile
            self.progress_at = now
            self.status_pub.publish(String(data=status(
                'running', ticks=total, sent=self.sent, elapsed_s=now - self.started)))

    def _supervise(self):
        now = time.monotonic()
        self.supervised += 1
        self.heartbeat = now
        if self.contract_broken and self.state == 'running':
            # A foreign publisher in the namespace (an extra frequency the governor answered)
            # is the cause, when there is one, and is named instead.
            verdict = self.isolation.verdict()
            if verdict != WAIT:
                self._fail(verdict or self.contract_broken)
            return
        if self.supervised % 5 == 0:
            touch(self.heartbeat_file)
        if self.state in ('waiting', 'running') and self.supervised % GUARD_EVERY == 0:
            verdict = self.isolation.verdict()
            if verdict not in (None, WAIT):
                self._fail(verdict)
                return
        if self.state == 'running':
            self._progress(now)
        if self.state == 'waiting':
            outcome, value = self.gate.check(now, self._governor_record)
            if outcome == 'fail':
                self._fail(value)
                return
            if outcome == 'go':
                verdict = self.isolation.verdict(patient=False, running=False)  # always
                if verdict:
                    self._fail(verdict)
                    return
                self._start(value)
        if self.state == 'running':
            reason = self.watchdog.check(now)
            if reason:
                self._fail(reason)

    # -- ticks -------------------------------------------------------------------------
    def _publish_tick(self, k):
        self.clock_pub.publish(tick_clock(k))
        self.freq_pub.publish(Float64(data=float(self.frequency[k])))

    def _send(self):
        pause = self.contract.pause_before(self.sent) if self.contract is not None else 0.0
        if pause and not self.pausing:
            self.pausing = True
            holder = []

            def resume():
                holder[0].cancel()
                self.destroy_timer(holder[0])
                self.pausing = False
                if self.state == 'running':
                    self._send_now()
            holder.append(self.create_timer(pause, resume))
            return
        self._send_now()

    def _send_now(self):
        if self.contract is not None:
            self.contract.frequency()
        self._publish_tick(self.sent)
        self.sent += 1

    def _last_setpoint_text(self, now):
        if self.last_setpoint is None:
            return 'it published no setpoint since the first tick'
        k = self.last_setpoint_tick
        return (f'last setpoint {now - self.last_setpoint:.2f} s ago, at tick {k} '
                f'(t = {k * DT:.2f} s)')

    def _on_setpoint(self, msg):
        self.setpoints += 1
        if self.state == 'waiting':
            self.early_setpoints += 1
            return
        if self.state != 'running':
            return
        self.last_setpoint = time.monotonic()
        self.last_setpoint_tick = max(0, self.sent - 1)
        try:
            if self.contract is not None:
                self.contract.setpoint(msg.data, self.pausing)
            else:
                check_finite(msg.data, self.gov_name, absolute(GV_SETPOINT.name,
                                                               self.get_namespace()),
                             self.last_setpoint_tick)
        except ContractBroken as exc:
            # Judged at the next supervision tick: a foreign publisher in the namespace (an
            # extra frequency the governor answered) is the cause, and is named instead.
            self.contract_broken = self.contract_broken or f'governor contract: {exc}'

    def _on_power(self, _msg):
        self.powers += 1
        self.last_progress = time.monotonic()
        if self.state != 'running' or self.realtime:
            return
        if self.contract_broken:
            return  # the run fails on the next supervision tick
        if self.powers >= len(self.frequency):
            self._finish()
        elif self.powers == self.sent:
            self._send()

    def _realtime_tick(self, k, lateness_s):
        if k >= len(self.frequency):
            self._finish()
            return False
        if k == 0:
            self.start_delay_s = time.monotonic() - self.started
        self.lateness.append(lateness_s)  # ticks are due every 10 ms from the first one
        self.sent_at.append(time.monotonic())
        self._publish_tick(k)
        self.sent += 1
        return True

    # -- end ---------------------------------------------------------------------------
    def timing(self):
        if not self.lateness:
            return None
        late = np.asarray(self.lateness)
        jitter = np.diff(late) if len(late) > 1 else np.zeros(1)
        return {'ticks': int(len(late)), 'late_threshold_s': LATE_S, 'loop_records': True,
                'start_delay_s': float(self.start_delay_s),
                'late_ticks': int(np.count_nonzero(late > LATE_S)),
                'late_share': float(np.mean(late > LATE_S)),
                'lateness_max_s': float(late.max()),
                'lateness_p99_s': float(np.percentile(late, 99)),
                'jitter_std_s': float(np.std(jitter))}

    def _finish(self):
        if self.state in ('done', 'failed'):
            return
        self.state = 'done'
        elapsed = time.monotonic() - self.started
        timing = self.timing()
        if self.sent_at:
            epoch = self.sent_at[0]
            self.tick_times_pub.publish(String(data=json.dumps({
                'schema': 1, 'epoch_s': epoch, 'dt_s': DT,
                'sent_us': [int(round((x - epoch) * 1e6)) for x in self.sent_at]})))
        if timing is not None:
            self.metadata['timing'] = timing
            self.meta_pub.publish(String(data=json.dumps(self.metadata)))
        self.status_pub.publish(String(data=status(
            'done', ticks=self.sent, elapsed_s=elapsed,
            real_time_factor=self.sent * DT / elapsed if elapsed > 0 else None,
            timing=timing)))
        mark_done(self)

    def _fail(self, reason):
        if self.state in ('done', 'failed'):
            return
        self.state = 'failed'
        self.failed = True
        self.reason = reason
        self.get_logger().error(reason)
        self.status_pub.publish(String(data=status('failed', reason=reason, ticks=self.sent)))
        mark_done(self)


def main(args=None):
    node_main(lambda ctx: FcrInjector(ctx), args)


if __name__ == '__main__':
    main()
