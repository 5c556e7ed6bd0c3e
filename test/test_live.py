"""
The live view (issue 17): ``launch --live PORT`` serves the run over the Foxglove WebSocket
protocol from the recorder; ``kaplan-fcr serve BAG`` plays a bag to the same view;
``kaplan-fcr layout`` writes the shipped layout. A protocol client of our own
(foxglove_client.py, written against the protocol's message formats) subscribes and
decodes; what it gets must equal the bag message for message: the same stamps (sim time of
the tick) and the same CDR bytes.

ROS domain ids: ``KFR_TEST_DOMAIN_BASE`` + 75 (test_ros_graph's scheme).
"""

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import claim_env, domain_base
from foxglove_client import FoxgloveClient

from kaplan_fcr_ros.bag import cdr
from kaplan_fcr_ros.cli import main
from kaplan_fcr_ros.live import LIMITS_TOPIC, serve_bag
from kaplan_fcr_ros.topics import ALL_TOPICS, absolute

BASE_DOMAIN = domain_base()


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def bag_messages(bag, topic):
    """``[(log time, CDR bytes)]`` of one topic of a bag, in file order (the mcap reader)."""
    from mcap.reader import make_reader
    (path,) = bag.glob('*.mcap')
    with open(path, 'rb') as fh:
        return [(m.log_time, bytes(m.data)) for _s, _c, m in
                make_reader(fh).iter_messages(topics=[topic], log_time_order=False)]


def _live_launch(tmp_path, port, ns, *extra):
    """``kaplan-fcr launch fcr-n-sine:10 --live PORT`` under ``ns`` (``extra``: more
    options), stdout and stderr together."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', **claim_env())
    return subprocess.Popen(
        [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', 'fcr-n-sine:10', *extra,
         '--live', str(port), '--domain-id', str(BASE_DOMAIN + 75), '--namespace', ns,
         '--out', str(tmp_path)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)


def test_launch_live_equals_the_bag(tmp_path):
    port, ns = free_port(), 'lv_live'
    power, meta = f'/{ns}/plant/power', f'/{ns}/run/metadata'
    limits = absolute(LIMITS_TOPIC, ns)
    proc = _live_launch(tmp_path, port, ns, '--stop', '20')
    try:
        client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout_s=300)
        client.wait_for([power, meta])
        client.subscribe(power)
        # Half-way, a late subscriber to the latched topics gets their last message again.
        client.read(until=lambda: len(client.received[power]) >= 1000)
        client.wait_for([limits])
        client.subscribe(meta, limits)
        client.read()
        out, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, out[-3000:]  # 20 s: too short for the sine (test_install)
    (bag,) = [p for p in tmp_path.iterdir() if p.is_dir() and not p.name.endswith('_logs')]
    recorded = bag_messages(bag, power)
    # --stop 20: 2 000 ticks, each stamped with its tick's sim time.
    assert len(recorded) == 2000 and recorded[1][0] - recorded[0][0] == 10_000_000
    assert client.received[power] == recorded
    assert [data for _t, data in client.received[meta]] == [d for _t, d in
                                                           bag_messages(bag, meta)]
    ((_stamp, payload),) = client.received[limits][-1:]
    # config/requirements/2025.yaml, bands: FCR-N full at 50 -/+ 0.1 Hz, FCR-D at 49.5/50.5.
    assert json.loads(payload) == {'fcr_n_low_hz': 49.9, 'fcr_n_high_hz': 50.1,
                                   'fcr_d_up_full_hz': 49.5, 'fcr_d_down_full_hz': 50.5}
    advertised = set(client.channels)
    assert {absolute(t.name, ns) for t in ALL_TOPICS} <= advertised
    channel = client.channels[power]
    assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding'],
            channel['schema']) == ('cdr', 'std_msgs/msg/Float64', 'ros2msg',
                                   cdr.SCHEMAS['std_msgs/msg/Float64'])


def _served(bag, port, topics, late_s=0.0):
    """``serve_bag`` of ``bag`` at full speed, waiting for a client (``--wait-client``), and a
    client that connects ``late_s`` later, subscribes to ``topics`` and reads to the end:
    ``(client, messages sent)``."""
    done = {}
    thread = threading.Thread(target=lambda: done.update(
        sent=serve_bag(bag, port=port, speed=0, wait_client=True)))
    thread.start()
    try:
        time.sleep(late_s)
        client = FoxgloveClient(f'ws://127.0.0.1:{port}')
        client.wait_for(topics)
        client.subscribe(*topics)
        client.read()
    finally:
        thread.join(600)
    return client, done['sent']


def test_serve_plays_the_bag(cli_run):
    bag, _ = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')
    port = free_port()
    client, sent = _served(bag, port, ['/plant/power', '/evaluator/results'])
    # 20 000 ticks on 10 topics, run/metadata and the results (conftest: cli_run's bag).
    assert sent == 200_002
    assert client.received['/plant/power'] == bag_messages(bag, '/plant/power')
    assert client.received['/evaluator/results'] == bag_messages(bag, '/evaluator/results')


def test_layout_names_the_live_topics(tmp_path):
    out = tmp_path / 'layout.json'
    assert main(['layout', '--namespace', 'g1', '--out', str(out)]) == 0
    layout = json.loads(out.read_text())
    assert layout['version'] == 1
    paths = []

    def walk(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ('value', 'topicPath') and isinstance(value, str):
                    paths.append(value)
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)
    walk(layout)
    topics = {absolute(t.name, 'g1') for t in ALL_TOPICS} | {absolute(LIMITS_TOPIC, 'g1')}
    assert len(paths) == 14
    for path in paths:
        assert path.split('.')[0] in topics, path
    assert {p.split('.')[0] for p in paths} >= {'/g1/fcr/frequency', '/g1/plant/power',
                                                '/g1/plant/gv_position', '/g1/evaluator/results'}


@pytest.mark.parametrize('args, message', [
    (['launch', 'fcr-n-step', '--live', '0'], "--live: '0': expected a TCP port from 1 to 65535"),
    (['serve', 'nowhere'], 'serve: bag nowhere: no such bag directory or .mcap file'),
])
def test_bad_input(capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        code = main(args)
        raise SystemExit(code)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_a_port_in_use_is_refused_before_the_run(capsys, tmp_path):
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        code = main(['launch', 'fcr-n-step', '--stop', '2', '--live', str(port),
                     '--namespace', 'lv_busy', '--out', str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert f'--live {port}: cannot listen on 127.0.0.1:{port} (Address already in use)' in err
    assert not list(tmp_path.iterdir())  # nothing started, nothing recorded


# -- no client can hold the view (issue 27, item 6) -----------------------------------------
def _view_with_power(namespace):
    from kaplan_fcr_ros.live import LiveView
    view = LiveView(0, namespace=namespace)
    view.add_topic(f'/{namespace}/plant/power', 'std_msgs/msg/Float64')
    return view


def _admitted(view, n, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while len(view._admitted) + len(view.refused) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    return len(view._admitted)


def test_a_client_that_never_reads_cannot_hold_the_view(capfd):
    # Before: closing waited for the SDK's stop, which waits for every client to take its
    # queue: a client that subscribed and never read held it (and `launch --live`) for as
    # long as it stayed connected. Now closing takes at most the grace and the stop limit.

    from foxglove_client import idle_client
    from kaplan_fcr_ros.live import CLOSE_GRACE_S, STOP_LIMIT_S
    view = _view_with_power('lv_idle')
    idle = idle_client(view.url, ['/lv_idle/plant/power'])
    assert _admitted(view, 1) == 1
    data = cdr.encode_float64(50.0)
    for k in range(200_000):  # 200 000 messages: far more than its socket buffers hold
        view.log('/lv_idle/plant/power', k * 10_000_000, data)
    started = time.monotonic()
    view.close()
    took = time.monotonic() - started
    assert took < CLOSE_GRACE_S + STOP_LIMIT_S + 1.0, took  # bounded by construction
    assert view.dropped_at_close
    idle.ws.socket.close()  # the client goes: the server left stopping can finish
    assert 'live view: a client did not take its data' in capfd.readouterr().err


def test_clients_beyond_the_cap_get_nothing_and_a_slot_frees_when_one_leaves(capfd):
    from kaplan_fcr_ros.live import MAX_CLIENTS
    view = _view_with_power('lv_cap')
    topic = '/lv_cap/plant/power'
    clients = []
    try:
        for _ in range(MAX_CLIENTS + 1):
            client = FoxgloveClient(view.url)
            client.wait_for([topic])
            client.subscribe(topic)
            clients.append(client)
            _admitted(view, len(clients))
        assert len(view._admitted) == MAX_CLIENTS and len(view.refused) == 1
        view.log(topic, 10, cdr.encode_float64(1.0))
        for client in clients:
            client.read(until=lambda c=client: c.received[topic], timeout_s=2.0)
        assert [len(c.received[topic]) for c in clients] == [1] * MAX_CLIENTS + [0]
        # the first one leaves: the next to subscribe is served
        clients[0].close()
        deadline = time.monotonic() + 10
        while len(view._admitted) == MAX_CLIENTS and time.monotonic() < deadline:
            time.sleep(0.01)
        late = FoxgloveClient(view.url)
        late.wait_for([topic])
        late.subscribe(topic)
        clients.append(late)
        _admitted(view, MAX_CLIENTS + 1)
        view.log(topic, 20, cdr.encode_float64(2.0))
        late.read(until=lambda: late.received[topic], timeout_s=5.0)
        assert [stamp for stamp, _ in late.received[topic]] == [20]
    finally:
        for client in clients[1:]:
            client.close()
        view.close()
    err = capfd.readouterr().err
    assert err.count('refused: 4 clients are served already') == 1
    assert 'live view: 1 client(s) beyond the 4 served got no data' in err


def test_the_servers_repeated_log_lines_are_printed_once_and_counted(capfd):
    # Before: one stderr line per invalid message or broken pipe (154 297 in one launch).
    view = _view_with_power('lv_spam')
    client = FoxgloveClient(view.url)
    try:
        for _ in range(500):
            client.ws.send('not json')
        client.ws.send('{"op": "subscribe", "subscriptions": []}')  # a valid one: all read
        time.sleep(0.5)
    finally:
        client.close()
        view.close()
    err = capfd.readouterr().err
    assert err.count('Invalid message from') == 1, err[-2000:]
    found = re.search(r'live view: (\d+) more log line\(s\) of the Foxglove server', err)
    assert found and int(found.group(1)) >= 499, err[-2000:]


def test_serve_reads_through_the_checked_reader_and_refuses_far_stamps(tmp_path, capsys):
    from kaplan_fcr_ros.bag.writer import BagWriter
    # a message stamped 2**63 ns: before, serve slept about 0.3 years before sending it
    bag = tmp_path / 'far.mcap'
    with BagWriter(bag) as writer:
        writer.add_topic('/plant/power', 'std_msgs/msg/Float64')
        for k in range(10):
            writer.write('/plant/power', k * 10_000_000, cdr.encode_float64(1.0))
        writer.write('/plant/power', 2 ** 63, cdr.encode_float64(1.0))
    assert main(['serve', str(bag), '--port', str(free_port())]) == 2
    err = capsys.readouterr().err
    assert 'a message of /plant/power stamped 9223372036854775808 ns' in err, err
    assert 'at most 600 s between messages of a run' in err
    # a chunk that declares 3 GiB from a few bytes: refused as score refuses it, before
    # anything is decompressed (before: 50 s of decompression, then a struct.error)
    from test_bag import _hostile_mcap
    hostile = _hostile_mcap(tmp_path / 'bomb.mcap')
    assert main(['serve', str(hostile), '--port', str(free_port())]) == 2
    err = capsys.readouterr().err
    assert 'declares' in err and 'decompressed bytes' in err, err


def test_launch_live_with_a_client_that_never_reads_ends_by_itself(tmp_path):
    # Issue 27: `launch --live` with a client that subscribed and never read hung in the
    # view's shutdown after its ticks, Ctrl-C did not end it, and the run was recorded as
    # "incomplete (interrupted)". Now it ends on its own with its verdict.
    from foxglove_client import idle_client
    port, ns = free_port(), 'lv_idle_launch'
    proc = _live_launch(tmp_path, port, ns, '--stop', '20')
    try:
        idle = idle_client(f'ws://127.0.0.1:{port}', [f'/{ns}/plant/power'], timeout_s=300)
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    # 20 s of a 10 s sine cannot be scored (too few stationary periods): the verdict says so,
    # exit 3, the run complete, not interrupted
    assert proc.returncode == 3, out
    assert 'fcr-n-sine:10 (2025): not evaluable' in out and 'stationary periods' in out, out
    assert 'interrupted' not in out and 'incomplete' not in out, out
    del idle


def test_ctrl_c_ends_a_live_launch_whose_client_never_reads(tmp_path):
    # Issue 27: Ctrl-C printed "interrupted" but did not end such a run.
    import signal

    from foxglove_client import idle_client
    port, ns = free_port(), 'lv_idle_sigint'
    proc = _live_launch(tmp_path, port, ns)
    try:
        idle = idle_client(f'ws://127.0.0.1:{port}', [f'/{ns}/plant/power'], timeout_s=300)
        time.sleep(2.0)  # ticking, the client's queue filling
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        out, _ = proc.communicate(timeout=120)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 3, out  # incomplete: interrupted
    assert 'interrupted' in out, out
    assert took < 30, (took, out)  # the grace, the stop limit and the teardown
    idle.ws.socket.close()


def test_a_client_offering_only_the_old_subprotocol_is_told_why(capfd):
    # Issue 25: clients offering only `foxglove.websocket.v1` (PlotJuggler, older Foxglove
    # Studio) got HTTP 400 and "Dropping client ... handshake failed", nothing else. The
    # SDK's server accepts `foxglove.sdk.v1` only (no setting); the first refusal now says
    # which subprotocol it speaks and what to use.
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from kaplan_fcr_ros.live import SUBPROTOCOL
    view = _view_with_power('lv_old')
    try:
        for _ in range(3):
            with pytest.raises(InvalidStatus):
                connect(view.url, subprotocols=['foxglove.websocket.v1'], open_timeout=5)
        client = FoxgloveClient(view.url)  # the new name is served
        client.wait_for(['/lv_old/plant/power'])
        client.close()
        time.sleep(0.3)
    finally:
        view.close()
    err = capfd.readouterr().err
    assert SUBPROTOCOL == 'foxglove.sdk.v1'
    assert err.count('handshake failed') == 1, err  # once; the other two counted
    assert 'speaks the Foxglove WebSocket protocol under the subprotocol name ' \
        'foxglove.sdk.v1' in err and 'offers only foxglove.websocket.v1' in err, err


def test_serve_waits_for_a_client_and_draws_the_limits_under_the_bags_namespace(cli_run,
                                                                                   tmp_path):
    # Issue 25: `serve` started at once (a client 0.4 s late missed the first 0.74 s) and
    # served no live/limits, so the layout's limit lines stayed empty on playback.
    bag, _ = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')
    client, _sent = _served(bag, free_port(), ['/plant/power', '/live/limits'], late_s=1.0)
    assert client.received['/plant/power'] == bag_messages(bag, '/plant/power')  # all of it
    limits = [json.loads(data) for _stamp, data in client.received['/live/limits']]
    assert limits and limits[0]['fcr_n_low_hz'] == pytest.approx(49.9)
