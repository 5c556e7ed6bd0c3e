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
"""

import json
import threading
import time
from pathlib import Path

from .bag import cdr
from .errors import InputError
from .input_files import MCAP_BYTES, check_file, open_file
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


def _foxglove():
    try:
        import foxglove
        from foxglove.websocket import ServerListener
    except ImportError:  # pragma: no cover - a declared dependency
        raise InputError('the live view needs foxglove-sdk (pip install foxglove-sdk)') from None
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

        self._subscriptions = 0

        class _Replay(listener_base):
            def on_subscribe(self, client, channel):
                with view._lock:
                    view._subscriptions += 1
                view._replay(client, channel)

            def on_unsubscribe(self, client, channel):
                with view._lock:
                    view._subscriptions -= 1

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
            self._limits[0].log(self._limits[1], log_time=int(stamp_ns))
            with self._lock:
                self._latched[self._limits[0].id()] = (int(stamp_ns), self._limits[1])
        data = bytes(data)
        if name == self._metadata_topic and self._limits is None:
            self._limits_of(data)
        if name in self._latched_topics:
            with self._lock:
                self._latched[channel.id()] = (int(stamp_ns), data)
        channel.log(data, log_time=int(stamp_ns))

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
        """Stop serving; a subscribed client first gets ``CLOSE_GRACE_S`` to receive what is
        still queued for it (stopping the server drops a client's queue: a client of `serve`
        at full speed, on a loaded machine, missed the bag's last 10 power samples)."""
        with self._lock:
            subscribed = self._subscriptions > 0
        if subscribed:
            time.sleep(CLOSE_GRACE_S)
        for channel in self._channels.values():
            channel.close()
        self._server.stop()


def _absolute(name, namespace):
    from .topics import absolute
    return absolute(name, namespace)


def serve_bag(path, port=DEFAULT_PORT, host=DEFAULT_HOST, speed=1.0, ready=None,
              stop=None):
    """
    Play a recorded bag to the live view: every message of its ``.mcap`` file (CDR as
    recorded) at its log time, ``speed`` times real time (0: as fast as possible), then
    return the number of messages sent. ``ready(view)`` is called once the server listens;
    ``stop`` (a threading.Event) ends the playback early.
    """
    from mcap.reader import make_reader
    path = Path(path)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if not files or not path.exists():
        raise InputError(f'serve: {path}: not a bag (no .mcap file)')
    for file in files:  # a device, a FIFO or an oversized file: refused before serving
        check_file(file, f'serve: {file}', MCAP_BYTES, 'an MCAP file')
    if speed < 0:
        raise InputError(f'serve: --speed {speed}: expected a factor >= 0 (0 = no waiting)')
    view = LiveView(port, host)
    sent = 0
    try:
        for file in files:
            with open_file(file, f'serve: {file}', MCAP_BYTES, 'an MCAP file') as fh:
                reader = make_reader(fh)
                summary = reader.get_summary()
                for channel in (summary.channels.values() if summary else ()):
                    schema = summary.schemas.get(channel.schema_id)
                    if schema is not None and schema.name in cdr.SCHEMAS:
                        qos = channel.metadata.get('offered_qos_profiles', '')
                        view.add_topic(channel.topic, schema.name, 'transient_local' in qos)
        if ready is not None:
            ready(view)
        start_wall = time.monotonic()
        first = None
        for file in files:
            with open_file(file, f'serve: {file}', MCAP_BYTES, 'an MCAP file') as fh:
                for _schema, channel, message in make_reader(fh).iter_messages(
                        log_time_order=True):
                    if stop is not None and stop.is_set():
                        return sent
                    first = message.log_time if first is None else first
                    if speed > 0:
                        due = start_wall + (message.log_time - first) / 1e9 / speed
                        wait = due - time.monotonic()
                        if wait > 0:
                            time.sleep(wait)
                    view.log(channel.topic, message.log_time, message.data)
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


__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT', 'LIMITS_TOPIC', 'LiveView', 'check_port',
           'frequency_limits', 'layout', 'serve_bag', 'write_layout']
