"""
The live view: a run's topics over the Foxglove WebSocket protocol (foxglove-sdk), for the
Foxglove app (docs/live_view.md).

Every topic goes out as it is recorded: CDR bytes with its ros2msg schema (the bag's own,
``bag/cdr.py``), stamped like the bag (stepped: sim time of the tick), so the app decodes
them as it decodes ROS 2 topics and a bag opened later looks the same. The latched topics
(run metadata, status, the evaluator's partial and final results) are sent again to each
client that subscribes later. The graph's recorder feeds it (``launch --live``), and
:func:`serve_bag` plays a recorded bag to the same view (``kaplan-fcr serve``); the layout
the package ships (:func:`layout`, ``kaplan-fcr layout``) shows frequency and power against
the requirement limits, GV and runner, setpoint, mode flags and the evaluator's rows.

Loopback by default, as DDS (docs/ros_graph.md: "Loopback only"); a host must be given to
listen on another address. No rclpy here.

No client can hold the run or the view: at most ``MAX_CLIENTS`` clients get data (each
message is sent to each of them, never broadcast; the others are counted and get nothing),
each client's queue holds at most ``BACKLOG`` messages (the oldest dropped), closing waits at
most ``CLOSE_GRACE_S`` for subscribed clients to take their queues and ``STOP_LIMIT_S`` for
the server to stop (a client that never reads holds the SDK's stop: it is then left to the
process's end), and the server's repeated log lines (one per invalid message or broken
pipe) are printed once each and counted.
"""

import json
import logging
import re
import sys
import threading
import time
from pathlib import Path

from .bag import cdr
from .errors import InputError
from .signals.editions import DEFAULT_EDITION, load_edition

DEFAULT_PORT = 8765
DEFAULT_HOST = '127.0.0.1'
#: The live view's own topic (relative): the frequency limits as JSON, once a second of the
#: run's time (the layout's frequency plot draws them).
LIMITS_TOPIC = 'live/limits'
#: Messages queued per client before the oldest is dropped (the SDK's default is 1024, 1 s of
#: one topic in a fast stepped run): a client that falls 64 s of one topic behind loses data.
BACKLOG = 1 << 16
#: How long a subscribed client is given to receive its queue when the view closes (s).
CLOSE_GRACE_S = 1.0
#: ``serve --wait-client``: the playback starts this long after the first subscription (s).
SUBSCRIBE_GRACE_S = 0.5
#: How long closing waits for the server to stop (s): the SDK's stop waits for every client
#: to take what is queued for it, so one that subscribed and never reads would hold it (and
#: the run) for as long as it stays connected.
STOP_LIMIT_S = 2.0
#: The WebSocket subprotocol the server speaks, and what a client that offers another gets.
SUBPROTOCOL = 'foxglove.sdk.v1'
HANDSHAKE_HINT = (f'the live view speaks the Foxglove WebSocket protocol under the subprotocol '
                  f'name {SUBPROTOCOL} (foxglove-sdk, as foxglove_bridge 3.x); a client that '
                  'offers only foxglove.websocket.v1, the same protocol under its older name '
                  '(PlotJuggler, older Foxglove Studio, Lichtblick before its December 2025 '
                  'release), is refused by the server: use the Foxglove app or a current '
                  'Lichtblick')
#: Clients that get data at once (the first to subscribe; a slot frees when a client has
#: unsubscribed everything or left). Each costs a copy of every message it subscribed.
MAX_CLIENTS = 4


class _RepeatFilter(logging.Filter):
    """The Foxglove server's log lines (WARNING and above), each kind once: the client's
    address taken out, a line seen before is counted instead of printed."""

    ADDRESS = re.compile(r'\d{1,3}(\.\d{1,3}){3}:\d+|\[[0-9a-f:]+\]:\d+')

    def __init__(self):
        super().__init__()
        self.seen = set()
        self.repeated = 0

    def filter(self, record):
        text = record.getMessage()
        key = (record.name, record.levelno, self.ADDRESS.sub('ADDR', text))
        if key in self.seen:
            self.repeated += 1
            return False
        self.seen.add(key)
        if 'handshake failed' in text:  # the first time: why, and what to do
            record.msg, record.args = f'{text}: {HANDSHAKE_HINT}', ()
        return True


_REPEATS = _RepeatFilter()


class _Stderr(logging.Handler):
    """Writes to ``sys.stderr`` as it is at each record (a StreamHandler keeps the stream of
    its creation)."""

    def emit(self, record):
        try:
            print(self.format(record), file=sys.stderr, flush=True)
        except Exception:  # pragma: no cover - logging must not raise
            self.handleError(record)


def _foxglove():
    try:
        import foxglove
        from foxglove.websocket import ServerListener
    except ImportError:  # pragma: no cover - a declared dependency
        raise InputError('the live view needs foxglove-sdk (pip install foxglove-sdk)') from None
    logger = logging.getLogger('foxglove')
    if not logger.handlers:
        # The SDK logs through Python's logging once set_log_level is called (its first call
        # counts): to stderr, warnings and errors only, repeats counted (_RepeatFilter).
        handler = _Stderr()
        handler.setFormatter(logging.Formatter('live view: %(message)s'))
        handler.addFilter(_REPEATS)
        logger.addHandler(handler)
        logger.propagate = False
        logger.setLevel(logging.WARNING)
        foxglove.set_log_level('WARNING')
    return foxglove, ServerListener


def check_port(port, host=DEFAULT_HOST, option='--live'):
    """Refuse (InputError) a port the live view could not listen on, before a run starts."""
    import socket
    try:
        with socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET) as probe:
            probe.bind((host, int(port)))
    except OSError as exc:
        raise InputError(f'{option} {port}: cannot listen on {host}:{port} '
                         f'({exc.strerror or exc}); choose another port or address') from None


class LiveView:
    """A Foxglove WebSocket server publishing one run's topics (``log`` them as recorded)."""

    def __init__(self, port=DEFAULT_PORT, host=DEFAULT_HOST, name='kaplan_fcr_ros',
                 namespace=''):
        foxglove, listener_base = _foxglove()
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels = {}  # topic -> foxglove Channel
        self._latched = {}  # channel id -> (stamp, bytes): the last message of a latched topic
        self._latched_topics = set()
        self._lock = threading.Lock()
        self._limits = None  # (channel, JSON bytes): sent once a second of stamps
        self._next_limits = 0
        view = self
        # Who gets what: channel id -> the admitted clients subscribed to it; the admitted
        # clients and their subscriptions; the clients refused (beyond MAX_CLIENTS).
        self._subscribers = {}
        self._admitted = {}  # client id -> set of channel ids
        self.refused = set()
        self.dropped_at_close = False

        class _Replay(listener_base):
            def on_subscribe(self, client, channel):
                if view._admit(client.id, channel.id):
                    view._replay(client, channel)

            def on_unsubscribe(self, client, channel):
                view._leave(client.id, channel.id)

        try:
            self._server = foxglove.start_server(name=name, host=host, port=int(port),
                                                 context=self._context,
                                                 server_listener=_Replay(),
                                                 message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK's error for a port in use, a bad address
            raise InputError(f'--live: cannot listen on {host}:{port}: {exc}') from None
        self.host = host
        self.port = self._server.port
        self._namespace = namespace
        self._metadata_topic = _absolute('run/metadata', namespace)

    @property
    def url(self):
        return f'ws://{self.host}:{self.port}'

    def _admit(self, client, channel):
        """A subscription of ``client``: taken (True) when the client is one of the first
        ``MAX_CLIENTS`` or already admitted; else the client is counted as refused."""
        with self._lock:
            if client not in self._admitted:
                if len(self._admitted) >= MAX_CLIENTS:
                    if not self.refused:  # the first one said, the others counted
                        print(f'live view: client {client} refused: {MAX_CLIENTS} clients are '
                              'served already (it gets no data; more are counted)',
                              file=sys.stderr, flush=True)
                    self.refused.add(client)
                    return False
                self._admitted[client] = set()
            self._admitted[client].add(channel)
            self._subscribers[channel] = self._subscribers.get(channel, frozenset()) | {client}
            return True

    def _leave(self, client, channel):
        with self._lock:
            channels = self._admitted.get(client)
            if channels is None:
                return
            channels.discard(channel)
            self._subscribers[channel] = self._subscribers.get(channel, frozenset()) - {client}
            if not channels:
                del self._admitted[client]  # a slot for the next client

    def add_topic(self, name, msgtype, latched=False):
        """Advertise a topic (absolute name) of ``msgtype`` with its ros2msg schema."""
        if name in self._channels:
            return
        schema = self._foxglove.Schema(name=msgtype, encoding='ros2msg',
                                       data=cdr.SCHEMAS[msgtype].encode())
        channel = self._foxglove.Channel(name, schema=schema, message_encoding='cdr',
                                         context=self._context)
        self._channels[name] = channel
        if latched:
            self._latched_topics.add(name)

    def set_limits(self, namespace='', edition=DEFAULT_EDITION):
        """Publish the frequency limits of ``edition`` on ``live/limits`` (JSON, the
        layout's dashed lines), once a second of the logged stamps."""
        name = _absolute(LIMITS_TOPIC, namespace)
        values = {key: value for key, _label, value in frequency_limits(load_edition(edition))}
        schema = {'type': 'object', 'title': 'kaplan_fcr_ros frequency limits (Hz)',
                  'properties': {key: {'type': 'number'} for key in values}}
        channel = self._foxglove.Channel(name, schema=schema, context=self._context)
        self._limits = (channel, json.dumps(values).encode())
        self._latched_topics.add(name)
        self._channels[name] = channel

    def log(self, name, stamp_ns, data):
        """Send one CDR message of a topic added before, at ``stamp_ns``."""
        channel = self._channels.get(name)
        if channel is None:
            return
        if self._limits is not None and stamp_ns >= self._next_limits:
            self._next_limits = (stamp_ns // 1_000_000_000 + 1) * 1_000_000_000
            self._send(self._limits[0], self._limits[1], int(stamp_ns))
            with self._lock:
                self._latched[self._limits[0].id()] = (int(stamp_ns), self._limits[1])
        data = bytes(data)
        if name == self._metadata_topic and self._limits is None:
            self._limits_of(data)
        if name in self._latched_topics:
            with self._lock:
                self._latched[channel.id()] = (int(stamp_ns), data)
        self._send(channel, data, int(stamp_ns))

    def _send(self, channel, data, stamp_ns):
        """To each admitted client subscribed to ``channel``, one by one (a broadcast would
        reach every subscribed client, refused ones too)."""
        for client in self._subscribers.get(channel.id(), ()):
            channel.log(data, log_time=stamp_ns, sink_id=client)

    def _limits_of(self, data):
        """The limits of the edition the run's metadata names (its own the moment it comes)."""
        try:
            edition = json.loads(cdr.decode_string(data)).get('edition') or DEFAULT_EDITION
            self.set_limits(self._namespace, str(edition))
        except (ValueError, InputError, KeyError, AttributeError):
            pass  # no limits drawn for metadata that does not name a known edition

    def _replay(self, client, channel):
        with self._lock:
            last = self._latched.get(channel.id)
        if last is not None:
            by_id = {c.id(): c for c in self._channels.values()}
            by_id[channel.id].log(last[1], log_time=last[0], sink_id=client.id)

    def close(self):
        """
        Stop serving, in bounded time: a subscribed client first gets ``CLOSE_GRACE_S`` to
        receive what is still queued for it (stopping the server drops a client's queue: a
        client of `serve` at full speed, on a loaded machine, missed the bag's last 10 power
        samples), then the server ``STOP_LIMIT_S`` to stop. A server still stopping then
        (a client holds it) is left to the end of the process, said on stderr
        (``dropped_at_close``). The server's repeated log lines are counted there too.
        """
        with self._lock:
            subscribed = bool(self._admitted)
        if subscribed:
            time.sleep(CLOSE_GRACE_S)
        for channel in self._channels.values():
            channel.close()
        stopper = threading.Thread(target=self._server.stop, name='live_view_stop',
                                   daemon=True)
        stopper.start()
        stopper.join(STOP_LIMIT_S)
        if stopper.is_alive():
            self.dropped_at_close = True
            print(f'live view: a client did not take its data within {CLOSE_GRACE_S:g} s; '
                  'closed without it (its connection ends with this process)',
                  file=sys.stderr, flush=True)
        if _REPEATS.repeated:
            print(f'live view: {_REPEATS.repeated} more log line(s) of the Foxglove server '
                  'like those above not printed', file=sys.stderr, flush=True)
            _REPEATS.repeated = 0
        if self.refused:
            print(f'live view: {len(self.refused)} client(s) beyond the {MAX_CLIENTS} served '
                  'got no data', file=sys.stderr, flush=True)


def _absolute(name, namespace):
    from .topics import absolute
    return absolute(name, namespace)


#: The longest gap between two messages of a bag that ``serve`` plays (s of log time): a run
#: has messages every tick; a stamp far beyond the others is a doctored or corrupt file (one
#: stamped 2**63 ns once made the playback sleep for 0.3 years).
MAX_GAP_S = 600.0


def bag_messages(path):
    """
    Every message of a bag (a directory or an .mcap file) read through the checked reader
    ``score`` uses (bag/reader.py: file types and sizes, chunk limits, channels against the
    bag's metadata.yaml), as ``(channels, messages)``: ``{channel id: (topic, schema name,
    latched)}`` and ``[(log time, channel id, CDR bytes)]`` in log-time order (file order
    within a stamp). InputError when a message lies more than ``MAX_GAP_S`` after the one
    before it.
    """
    import numpy as np

    from .bag.reader import _Collector, _mcap_files, scan_mcap
    from .input_files import MCAP_BYTES, check_file
    path = Path(path)
    if path.exists() and not path.is_dir():  # a device, a FIFO: named as what it is
        check_file(path, f'serve: {path}', MCAP_BYTES, 'an MCAP file')
    try:
        files = _mcap_files(path)
    except ValueError as exc:
        raise InputError(f'serve: {exc}') from None
    collector = _Collector(fast=False)
    collector.keep_order = True
    for file in files:
        scan_mcap(file, collector, lenient=True)
    channels = {}
    for cid, (topic, schema_id, _enc, meta) in collector.channels.items():
        name = collector.schemas.get(schema_id, ('',))[0]
        if name in cdr.SCHEMAS:
            channels[cid] = (topic, name, 'transient_local' in meta.get('offered_qos_profiles',
                                                                        ''))
    rows = []
    for cid in channels:
        stamps, blobs = collector.messages.get(cid, ([], []))[:2]
        order = collector.order.get(cid, [])
        rows += [(int(t), int(o), cid, bytes(b)) for t, o, b in zip(stamps, order, blobs)]
    rows.sort(key=lambda r: (r[0], r[1]))
    if rows:
        stamps = np.array([r[0] for r in rows], dtype=np.float64)
        gaps = np.diff(stamps) * 1e-9
        if len(gaps) and gaps.max() > MAX_GAP_S:
            k = int(np.argmax(gaps)) + 1
            topic = channels[rows[k][2]][0]
            raise InputError(f'serve: {path}: a message of {topic} stamped {rows[k][0]} ns, '
                             f'{gaps[k - 1]:.3g} s after the one before it (at most '
                             f'{MAX_GAP_S:g} s between messages of a run): a doctored or '
                             'corrupt bag')
    return channels, [(t, cid, data) for t, _o, cid, data in rows]


def _bag_run(channels, messages):
    """``(namespace, edition)`` of a bag's run: the namespace its ``run/metadata`` is under
    (without the leading slash) and the edition that record names (None when there is none,
    or it names no edition this version knows: no limits are drawn then)."""
    from .topics import RUN_METADATA
    suffix = '/' + RUN_METADATA.name
    for cid, (topic, _name, _latched) in channels.items():
        if topic.endswith(suffix):
            namespace = topic[:-len(suffix)].strip('/')
            data = next((d for _t, c, d in messages if c == cid), None)
            try:
                edition = str(json.loads(cdr.decode_string(data)).get('edition'))
                load_edition(edition)
            except (TypeError, ValueError, AttributeError, InputError, KeyError):
                edition = None
            return namespace, edition
    return '', None


def serve_bag(path, port=DEFAULT_PORT, host=DEFAULT_HOST, speed=1.0, ready=None,
              stop=None, wait_client=False):
    """
    Play a recorded bag to the live view: every message of its ``.mcap`` files (CDR as
    recorded, read and checked by :func:`bag_messages`) at its log time, ``speed`` times real
    time (0: as fast as possible), then return the number of messages sent. ``ready(view)``
    is called once the server listens; ``stop`` (a threading.Event) ends the playback early;
    ``wait_client``: the playback starts when the first client has subscribed (``serve
    --wait-client``). The frequency limits of the run's edition are served on ``live/limits``
    from the start, under the bag's namespace, as a live run serves them.
    """
    if speed < 0:
        raise InputError(f'serve: --speed {speed}: expected a factor >= 0 (0 = no waiting)')
    channels, messages = bag_messages(path)
    namespace, edition = _bag_run(channels, messages)
    view = LiveView(port, host, namespace=namespace)
    sent = 0
    try:
        for topic, name, latched in channels.values():
            view.add_topic(topic, name, latched)
        if edition is not None:
            view.set_limits(namespace, edition)
        if ready is not None:
            ready(view)
        if wait_client:
            while not view._admitted:
                if stop is not None and stop.is_set():
                    return sent
                time.sleep(0.05)
            # The server tells of a subscription before it has taken it (a message sent at
            # once is not delivered), and a client subscribes channel by channel.
            time.sleep(SUBSCRIBE_GRACE_S)
        start_wall = time.monotonic()
        first = messages[0][0] if messages else 0
        for log_time, cid, data in messages:
            if stop is not None and stop.is_set():
                return sent
            if speed > 0:
                wait = start_wall + (log_time - first) / 1e9 / speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            view.log(channels[cid][0], log_time, data)
            sent += 1
        return sent
    finally:
        view.close()


def layout(namespace='', edition=DEFAULT_EDITION):
    """
    The Foxglove layout of the live view, built with foxglove-sdk's layout types (JSON text
    for the app's "Import layout"): frequency with the edges of the products' bands of
    ``edition`` (the ``live/limits`` topic, dashed), power, GV setpoint and position and the
    runner angle, the performance-mode flags as state transitions, and the evaluator's
    results, the run's status and metadata as raw messages.
    """
    import foxglove.layouts as fl

    from .topics import (FREQUENCY, GV_POSITION, GV_SETPOINT, PERF_DOWN, PERF_UP, POWER,
                         RESULTS, RUN_METADATA, RUN_STATUS, RUNNER_ANGLE, absolute)

    def path(topic):
        return absolute(topic.name, namespace) + '.data'

    def plot(title, series):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=series, show_legend=True, legend_display='top', is_synced=True,
            x_axis_val='timestamp', show_x_axis_labels=True, show_y_axis_labels=True))

    limits = absolute(LIMITS_TOPIC, namespace)
    frequency = [fl.PlotSeries(value=path(FREQUENCY), label='f (Hz)')] + [
        fl.PlotSeries(value=f'{limits}.{key}', label=label, line_style='dashed',
                      color='#d62728')
        for key, label, _v in frequency_limits(load_edition(edition))]
    item = fl.SplitItem
    content = fl.SplitContainer(direction='row', items=[
        item(proportion=2, content=fl.SplitContainer(direction='column', items=[
            item(content=plot('grid frequency', frequency)),
            item(content=plot('active power', [fl.PlotSeries(value=path(POWER),
                                                             label='P (MW)')])),
            item(content=plot('guide vanes and runner', [
                fl.PlotSeries(value=path(GV_SETPOINT), label='GV setpoint (pu)'),
                fl.PlotSeries(value=path(GV_POSITION), label='GV position (pu)'),
                fl.PlotSeries(value=path(RUNNER_ANGLE), label='runner angle (pu)')])),
            item(content=fl.StateTransitionsPanel(
                title='FCR-D performance mode', config=fl.StateTransitionsConfig(paths=[
                    fl.StateTransitionsSeries(value=path(PERF_UP), label='up'),
                    fl.StateTransitionsSeries(value=path(PERF_DOWN), label='down')]))),
        ])),
        item(proportion=1, content=fl.SplitContainer(direction='column', items=[
            item(proportion=2, content=fl.RawMessagesPanel(
                title='evaluator results', config=fl.RawMessagesConfig(
                    topic_path=absolute(RESULTS.name, namespace), expansion='all'))),
            item(content=fl.RawMessagesPanel(title='run status', config=fl.RawMessagesConfig(
                topic_path=absolute(RUN_STATUS.name, namespace)))),
            item(content=fl.RawMessagesPanel(title='run metadata', config=fl.RawMessagesConfig(
                topic_path=absolute(RUN_METADATA.name, namespace)))),
        ])),
    ])
    return fl.Layout(content=content).to_json()


def frequency_limits(edition):
    """``(key, label, Hz)`` of the frequency plot's limit lines: the edges of each product's
    linear band (an edition's ``bands``: FCR-N full at 50 -/+ 0.1 Hz, FCR-D up and down full
    at 49.5 and 50.5 Hz in both editions)."""
    from . import F_NOMINAL
    bands = edition['bands']
    n = float(bands['fcr-n']['to_hz'])
    return [('fcr_n_low_hz', 'FCR-N full up', F_NOMINAL - n),
            ('fcr_n_high_hz', 'FCR-N full down', F_NOMINAL + n),
            ('fcr_d_up_full_hz', 'FCR-D up full', F_NOMINAL - float(bands['fcr-d-up']['to_hz'])),
            ('fcr_d_down_full_hz', 'FCR-D down full',
             F_NOMINAL + float(bands['fcr-d-down']['to_hz']))]


def write_layout(path, namespace='', edition=DEFAULT_EDITION):
    """Write :func:`layout` (JSON) to ``path``; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(json.loads(layout(namespace, edition)), indent=2) + '\n')
    return path


__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT', 'LIMITS_TOPIC', 'LiveView', 'bag_messages', 'check_port',
           'frequency_limits', 'layout', 'serve_bag', 'write_layout']
