"""
plc_bridge: a governor PLC in the graph, over Modbus TCP (``launch --governor modbus``).

The PLC is the Modbus server and the bridge its client (:class:`~kaplan_fcr_ros.plc.link.
PlcLink`): before the first tick it performs the remote-mode handshake (when the map has a
control or status word), writes the run's load, droops and enable flags (the map's ``setup``
and ``enable``, from ``run/operating_point``) and keeps the PLC's watchdog bit toggling until
the first tick; then, for the newest
``fcr/frequency`` message (the tick rate, 100 Hz in real time), it writes the frequency and
the plant's latest ``gv_position``, ``runner_angle`` and ``power``, reads the setpoint (and
the PLC's scan counter, ``heartbeat``) and publishes the tick's echo on ``governor/tick``
and the setpoint on ``governor/gv_setpoint`` (the echo is the PLC's own ``tick_echo`` when
mapped: the tick its scan computed from; the status word's performance-mode bits go out on
``governor/performance_mode_*``, one per tick). The PLC computes on its own scan, so this is
an own-clock governor: real-time runs only. The exchanges run on a thread of their own, one
at a time, always for the newest tick: a PLC slower than the tick rate makes the bridge skip
ticks (``skipped`` in ``plc/io_timing``, gated), it never falls behind them; the plant pairs
each setpoint with its tick by the echo, so its latency is that of the tick it answers.

Measured: the round trip of each tick's exchange (first request sent to last answer, on a
monotonic clock) on ``plc/io_latency`` (Float64, s; NaN for a tick the PLC did not answer),
and at the end of the run its figures on ``plc/io_timing`` (latched JSON: count, failed,
median, p99, max), which the evaluator gates (``plc_io``, evaluation/latency.py) and the bag
keeps. ``plc/status`` (latched JSON) says ``connected`` or ``failed`` with the reason.

Fails, naming the PLC, the address and the last good exchange: no connection within
``connect_timeout_s``; no good exchange for ``plc_timeout_s`` (a PLC killed, unplugged or
hung); a heartbeat that does not change for ``plc_timeout_s`` (a PLC in STOP); a value the map
cannot encode. It then publishes no setpoint (never a stale one), reports on ``plc/status``,
and exits 1 a moment later (so that the latched reports reach the recorder).

The bridge runs in a process of its own in either layout (its socket I/O then never holds up
the graph's executor); the launcher starts it (:class:`BridgeLaunch`) and ends the run at
once when it fails.
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, String

from ..topics import (FREQUENCY, GOVERNOR_TICK, GV_POSITION, GV_SETPOINT, LATENCY_RECORDS,
                      OPERATING_POINT, PERF_DOWN, PERF_UP, PLC_BRIDGE, PLC_IO_LATENCY,
                      PLC_IO_TIMING, PLC_STATUS, POWER, RUNNER_ANGLE, RUN_STATUS)
from .common import (LATCHED, declare, finished_future, mark_done, node_main, qos,
                     tick_clock)

#: Default silence of the PLC that fails the run (s): 50 ticks.
PLC_TIMEOUT_S = 0.5
#: How long the bridge tries to reach the PLC at its start (s).
CONNECT_TIMEOUT_S = 5.0
#: A failed bridge stays this long before it exits, so its latched reports are delivered.
LINGER_S = 1.0
#: The launcher lets the recorder take those reports this long before it closes the bag.
REPORT_WAIT_S = 0.5


class ModbusBridgeNode(Node):
    def __init__(self, context, namespace='', parameter_overrides=None):
        super().__init__(PLC_BRIDGE, namespace=namespace, context=context,
                         parameter_overrides=parameter_overrides or [])
        from ..plc.link import REQUEST_TIMEOUT_S, PlcLink
        from ..plc.regmap import load_map
        self.map_file = declare(self, 'map_file', '', '', 'register-map YAML file')
        host = declare(self, 'plc_host', '127.0.0.1', '', "the PLC's address")
        port = declare(self, 'plc_port', 0, '', "the PLC's TCP port (0 = the map's)")
        self.plc_timeout_s = declare(self, 'plc_timeout_s', PLC_TIMEOUT_S, 's',
                                     'fail when the PLC has not answered for this long')
        self.connect_timeout_s = declare(self, 'connect_timeout_s', CONNECT_TIMEOUT_S, 's',
                                         'fail when the PLC cannot be reached for this long')
        request_timeout = declare(self, 'request_timeout_s', REQUEST_TIMEOUT_S, 's',
                                  'timeout of one Modbus request')
        if not self.map_file:
            raise ValueError('map_file: expected the register-map file (--map FILE)')
        self.regmap = load_map(self.map_file)
        self.link = PlcLink(self.regmap, host, port or None, request_timeout)
        self.setpoint_pub = self.create_publisher(Float64, GV_SETPOINT.name, qos(GV_SETPOINT))
        self.latency_pub = self.create_publisher(Float64, PLC_IO_LATENCY.name,
                                                 qos(PLC_IO_LATENCY))
        self.timing_pub = self.create_publisher(String, PLC_IO_TIMING.name, LATCHED)
        self.status_pub = self.create_publisher(String, PLC_STATUS.name, LATCHED)
        self.inputs = {'power': 0.0, 'runner_angle': 0.0, 'gv_position': 0.0}
        for topic, key in ((POWER, 'power'), (GV_POSITION, 'gv_position'),
                           (RUNNER_ANGLE, 'runner_angle')):
            self.create_subscription(Float64, topic.name, self._holder(key), qos(topic))
        self.create_subscription(String, OPERATING_POINT.name, self._on_operating_point,
                                 qos(OPERATING_POINT))
        self.create_subscription(String, RUN_STATUS.name, self._on_run_status, LATCHED)
        self.create_subscription(Float64, FREQUENCY.name, self._on_frequency, qos(FREQUENCY))
        # The tick echo (docs/governor.md): each setpoint says which frequency tick its
        # exchange was for, so the plant pairs it by tick, not by arrival order.
        self.echo_pub = self.create_publisher(Clock, GOVERNOR_TICK.name, qos(GOVERNOR_TICK))
        # The PLC's performance modes (its status word's bits), one sample per frequency
        # tick as the governor contract asks: a skipped tick repeats the latest read.
        self.mode_pubs = [(self.create_publisher(Bool, topic.name, qos(topic)), bit)
                          for topic, bit in ((PERF_UP, 'performance_up'),
                                             (PERF_DOWN, 'performance_down'))
                          if self.regmap.status_bit(bit) is not None]
        self.modes_sent = 0  # ticks whose performance modes have been published
        self.operating_point = None
        self.connected = False
        self.set_up = False
        self.samples = []
        self.ticks = 0
        self.started = time.monotonic()
        self.last_good = None
        self.last_good_tick = None
        self.last_error = ''
        self.heartbeat = None
        self.heartbeat_at = None
        self.reported = False
        self.first_tick_at = None
        self.failed_at = None
        finished_future(self)
        self.failed = False
        self.reason = ''
        # The exchanges run on a thread of their own, on the newest tick only: a PLC slower
        # than the tick rate makes the bridge skip ticks (counted, gated), never queue them
        # (each queued frequency answered in turn had the PLC work on a frequency seconds
        # old while every I/O figure looked fine). Only that thread touches the link.
        self.latest = None  # (tick, frequency) of the newest frequency message
        self.done_tick = -1  # the tick of the last exchange (-1: none yet)
        self.wake = threading.Event()
        self.stopping = False
        self.worker = threading.Thread(target=self._work, name='plc_exchange', daemon=True)
        self.worker.start()
        self.create_timer(0.1, self._supervise)

    # -- inputs ------------------------------------------------------------------------
    def _holder(self, key):
        def hold(msg):
            self.inputs[key] = msg.data
        return hold

    def _on_operating_point(self, msg):
        try:
            op = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(op, dict):
            self.operating_point = op
            self.inputs['gv_position'] = float(op.get('initial_gv') or 0.0)

    def _on_run_status(self, msg):
        try:
            state = json.loads(msg.data).get('state')
        except (ValueError, AttributeError):
            return
        if state in ('done', 'failed'):
            self._report()

    # -- the link ----------------------------------------------------------------------
    def _setup_values(self):
        from ..plc.link import setup_values
        return setup_values(self.operating_point or {})

    def _try_setup(self):
        from ..plc.codec import CodecError
        from ..plc.link import PlcError, PlcStateError
        try:
            if not self.connected:
                self.link.connect()
                self.connected = True
            if self.operating_point is not None and not self.set_up:
                self.link.setup(self._setup_values())
                self.set_up = True
                self.status_pub.publish(String(data=json.dumps(
                    {'state': 'connected', 'plc': self.link.name, 'map': self.map_file,
                     'requests_per_tick': len(self.link.tick_requests)})))
                self.get_logger().info(f'{self.link.name}: connected, setup written')
        except CodecError as exc:
            self._fail(f'register map {self.map_file}: {exc}')
        except PlcStateError as exc:
            self._fail(str(exc))
        except PlcError as exc:
            self.last_error = str(exc)
            self.connected = False

    def _on_frequency(self, msg):
        if self.failed:
            return
        self.ticks += 1
        if self.ticks == 1:
            self.first_tick_at = time.monotonic()
        self.latest = (self.ticks - 1, msg.data)
        self.wake.set()

    def _work(self):
        """The exchange thread: the PLC's set-up, then one exchange for the newest tick each
        time one arrived; the ticks that came meanwhile are skipped (counted)."""
        while not self.stopping:
            self.wake.wait(0.1)
            self.wake.clear()
            if self.failed or self.stopping:
                continue
            if not self.set_up:
                self._try_setup()
            latest = self.latest
            if latest is None and self.set_up and not self.reported:
                self._keepalive()  # the graph is starting: keep the PLC's watchdog fed
            if latest is None or latest[0] <= self.done_tick or self.reported:
                continue  # nothing new, or the run is over: no setpoint after its end
            tick, frequency = latest
            self.done_tick = tick
            self._exchange(tick, frequency)

    def _keepalive(self):
        from ..plc.link import PlcError
        try:
            self.link.keepalive()
        except PlcError as exc:
            self.last_error = str(exc)

    def _exchange(self, tick, frequency):
        from ..plc.codec import CodecError
        from ..plc.link import PlcError, PlcStateError
        if not self.set_up:
            return self._missed('not set up: ' + (self.last_error or 'no operating point'))
        values = dict(self.inputs, frequency=frequency)
        try:
            exchange = self.link.exchange(values, tick)
        except CodecError as exc:
            return self._fail(f'register map {self.map_file}: {exc}')
        except PlcStateError as exc:
            return self._fail(str(exc))
        except PlcError as exc:
            self.last_error = str(exc)
            return self._missed(str(exc))
        now = time.monotonic()
        if self.last_good is None:
            self.get_logger().info(f'{self.link.name}: first exchange at tick {tick}, '
                                   f'round trip {exchange.round_trip_s * 1000:.2f} ms')
        self.last_good, self.last_good_tick = now, tick
        self.samples.append(exchange.round_trip_s)
        self.latency_pub.publish(Float64(data=exchange.round_trip_s))
        beat = exchange.values.get('heartbeat')
        if beat is not None and beat != self.heartbeat:
            self.heartbeat, self.heartbeat_at = beat, now
        if self.reported or self.failed:
            return  # the run ended during the exchange
        # The tick the setpoint answers: the PLC's own echo when the map has one (its scan
        # delay is then in the latency), else the tick of this exchange.
        self.echo_pub.publish(tick_clock(exchange.tick))
        self.setpoint_pub.publish(Float64(data=float(exchange.setpoint)))
        if self.mode_pubs:
            status = exchange.status
            for _ in range(tick + 1 - self.modes_sent):
                for pub, bit in self.mode_pubs:
                    pub.publish(Bool(data=bool(status.get(bit))))
            self.modes_sent = tick + 1

    def _missed(self, error):
        self.samples.append(math.nan)
        self.latency_pub.publish(Float64(data=math.nan))
        self._check_silence(error)

    def _check_silence(self, error=''):
        now = time.monotonic()
        if self.failed or self.reported:
            return  # the run is over: the PLC is no longer polled
        if not self.connected and self.ticks == 0:
            if now - self.started > self.connect_timeout_s:
                self._fail(f'{self.link.name}: not reached within {self.connect_timeout_s:g} s '
                           f'of the start ({error or self.last_error})')
            return
        if self.ticks == 0:
            return  # connected; the operating point and the first tick are the graph's
        since = self.last_good if self.last_good is not None else self.first_tick_at
        quiet = now - since
        missed = self.last_good_tick is None or self.ticks - 1 > self.last_good_tick
        if missed and quiet > self.plc_timeout_s:
            last = (f'last good exchange at tick {self.last_good_tick}'
                    if self.last_good_tick is not None else 'no good exchange yet')
            self._fail(f'{self.link.name}: no answer for {quiet:.2f} s (limit '
                       f'{self.plc_timeout_s:g} s; {last}; {error or self.last_error})')
        elif self.heartbeat_at is not None and now - self.heartbeat_at > self.plc_timeout_s:
            entry = self.regmap.signals['heartbeat']
            self._fail(f'{self.link.name}: heartbeat (address {entry.address}) stuck at '
                       f'{self.heartbeat:g} for {now - self.heartbeat_at:.2f} s (limit '
                       f'{self.plc_timeout_s:g} s): the PLC answers but its scan stopped')

    def _supervise(self):
        if self.failed:
            if time.monotonic() - self.failed_at > LINGER_S:
                mark_done(self)
            return
        self.wake.set()  # the set-up is retried on the exchange thread
        self._check_silence()

    # -- end ---------------------------------------------------------------------------
    def summary(self):
        from ..evaluation.latency import summarize
        samples, ticks = list(self.samples), self.ticks  # one moment (the exchange thread runs)
        return dict({'schema': 1, 'record': LATENCY_RECORDS[PLC_IO_TIMING.name],
                     'plc': self.link.name, 'map': self.map_file,
                     'requests_per_tick': len(self.link.tick_requests),
                     'request_timeout_s': self.link.timeout_s,
                     # Skipped: the ticks no exchange was made for (while one took longer
                     # than a tick, and one left at the run's end): count + skipped = ticks.
                     'ticks': ticks, 'skipped': max(0, ticks - len(samples))},
                    **summarize(samples))

    def _report(self):
        if self.reported:
            return
        self.reported = True
        summary = self.summary()
        self.timing_pub.publish(String(data=json.dumps(summary)))
        if 'median_s' in summary:
            self.get_logger().info(
                f'{self.link.name}: I/O round trip over {summary["count"]} ticks: median '
                f'{summary["median_s"] * 1000:.3f} ms, p99 {summary["p99_s"] * 1000:.3f} ms, '
                f'max {summary["max_s"] * 1000:.3f} ms, {summary["failed"]} failed')

    def _fail(self, reason):
        if self.failed:
            return
        self.failed = True
        self.failed_at = time.monotonic()
        self.reason = reason
        self.get_logger().error(reason)
        self._report()  # the figures first: the launcher ends the run on the status
        self.status_pub.publish(String(data=json.dumps(
            {'state': 'failed', 'plc': self.link.name, 'reason': reason, 'ticks': self.ticks})))

    def close(self):
        self.stopping = True
        self.wake.set()
        self.worker.join(timeout=2.0)
        self.link.close()


def main(args=None):
    node_main(lambda ctx: ModbusBridgeNode(ctx), args)


# -- the launcher's side --------------------------------------------------------------------
class BridgeLaunch:
    """
    What ``launch(governor='modbus')`` adds to a run: the map checked before anything
    starts, the graph's parameters for a bridge (the recorder keeps its topics and waits for
    its figures, the evaluator gates them), the bridge's process, and its failure.
    """

    def __init__(self, map_file, host='127.0.0.1', port=None, timeout_s=PLC_TIMEOUT_S,
                 mode='realtime'):
        from ..errors import InputError
        from ..plc.regmap import load_map
        if mode != 'realtime':
            raise InputError(f'--governor modbus with --mode {mode}: expected --mode realtime '
                             '(a PLC computes on its own scan clock, which a stepped run '
                             'cannot pace)')
        if not map_file:
            raise InputError('--governor modbus: expected --map FILE, the register map of the '
                             'PLC (config/plc/example_map.yaml is one)')
        if not timeout_s > 0:
            raise InputError(f'--plc-timeout {timeout_s}: expected seconds > 0')
        self.map_file = str(Path(map_file).resolve())
        self.regmap = load_map(map_file)
        self.host = str(host or '127.0.0.1')
        self.port = int(port or self.regmap.port)
        if not 1 <= self.port <= 65535:
            raise InputError(f'--plc-port {port}: expected 1 to 65535')
        self.timeout_s = float(timeout_s)
        self.proc = None
        self.log = None
        self.status = None

    @property
    def name(self):
        return f'PLC {self.host}:{self.port} (unit {self.regmap.unit_id})'

    def check(self, op):
        """Every entry of the map once before the graph starts (:func:`check_plc`, with the
        request timeout of the bridge's link): an unfit map or an unreachable PLC is said
        at once. Returns None, or the sentence that fails the run."""
        from ..plc.link import REQUEST_TIMEOUT_S, PlcError, check_plc
        try:
            check_plc(self.regmap, self.host, self.port, REQUEST_TIMEOUT_S, op)
        except PlcError as exc:
            return f'plc check failed before the run: {exc}'
        return None

    def graph_parameters(self, limits=None):
        """Parameters of the other nodes for a run with this bridge (``limits``: the
        evaluator's ``plc_io_max_*`` overrides)."""
        params = {'extra_topics': [t.name for t in (PLC_IO_LATENCY, PLC_IO_TIMING, PLC_STATUS)],
                  'await_topics': [PLC_IO_TIMING.name],
                  'latency_topics': [PLC_IO_TIMING.name]}
        for key, value in (limits or {}).items():
            if key not in ('plc_io_max_median_s', 'plc_io_max_p99_s', 'plc_io_max_s',
                           'plc_io_max_failed', 'plc_io_max_skipped_share'):
                raise ValueError(f'plc limits: {key!r}: expected plc_io_max_median_s, '
                                 'plc_io_max_p99_s, plc_io_max_s, plc_io_max_failed or '
                                 'plc_io_max_skipped_share')
            params[key] = int(value) if key == 'plc_io_max_failed' else float(value)
        return params

    def attach(self, node):
        """Follow ``plc/status`` on the launcher's node."""
        node.create_subscription(String, PLC_STATUS.name, self._on_status, LATCHED)

    def _on_status(self, msg):
        try:
            status = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(status, dict):
            self.status = status

    def start(self, logs, namespace='', domain_id=None):
        from .common import PARENT_ENV
        logs = Path(logs)
        logs.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        if domain_id is not None:
            env['ROS_DOMAIN_ID'] = str(int(domain_id))
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env['PYTHONUNBUFFERED'] = '1'
        env[PARENT_ENV] = str(os.getpid())
        package_root = str(Path(__file__).resolve().parents[2])
        env['PYTHONPATH'] = os.pathsep.join(
            [package_root] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        cmd = [sys.executable, '-P', '-m', 'kaplan_fcr_ros.ros.modbus_bridge', '--ros-args',
               '-p', f'map_file:={self.map_file}', '-p', f'plc_host:={self.host}',
               '-p', f'plc_port:={self.port}', '-p', f'plc_timeout_s:={self.timeout_s}']
        if namespace.strip('/'):
            cmd += ['-r', f'__ns:=/{namespace.strip("/")}']
        self.log_path = logs / f'{PLC_BRIDGE}.log'
        self.log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT)

    def failure(self):
        """Why the bridge failed (its own report, else its exit), or None."""
        if isinstance(self.status, dict) and self.status.get('state') == 'failed':
            return f'{PLC_BRIDGE}: {self.status.get("reason")}'
        if self.proc is not None and self.proc.poll() is not None:
            tail = ''
            try:
                tail = '\n'.join(self.log_path.read_text().strip().splitlines()[-3:])
            except OSError:
                pass
            return (f'{PLC_BRIDGE} (pid {self.proc.pid}, {self.name}) exited with code '
                    f'{self.proc.returncode} during the run; its log ({self.log_path}):\n{tail}')
        return None

    def gone(self):
        """For ``spin_until``'s ``parent``: True once the bridge failed (ends the spin)."""
        return self.failure() is not None

    def settle(self, spin):
        """After a failure, before the bag is closed: ``spin(timeout)`` for REPORT_WAIT_S, so
        that the recorder takes the bridge's latched reports (its figures, its status)."""
        end = time.monotonic() + REPORT_WAIT_S
        while time.monotonic() < end:
            spin(0.05)

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.send_signal(signal.SIGCONT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.log is not None:
            self.log.close()
            self.log = None


if __name__ == '__main__':
    main()
