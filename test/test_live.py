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
import socket
import subprocess
import sys
import threading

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


def test_launch_live_equals_the_bag(tmp_path):
    port, ns = free_port(), 'lv_live'
    power, meta = f'/{ns}/plant/power', f'/{ns}/run/metadata'
    limits = absolute(LIMITS_TOPIC, ns)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', **claim_env())
    proc = subprocess.Popen(
        [sys.executable, '-m', 'kaplan_fcr_ros.cli', 'launch', 'fcr-n-sine:10', '--stop', '20',
         '--live', str(port), '--domain-id', str(BASE_DOMAIN + 75), '--namespace', ns,
         '--out', str(tmp_path)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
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


def test_serve_plays_the_bag(cli_run):
    bag, _ = cli_run('fcr-n-sine:10', '--load', '0.75', '--droop', '0.04')
    port = free_port()
    subscribed = threading.Event()
    done = {}

    def ready(_view):
        assert subscribed.wait(120), 'the client did not subscribe'

    def serve():
        done['sent'] = serve_bag(bag, port=port, speed=0, ready=ready)
    thread = threading.Thread(target=serve)
    thread.start()
    try:
        client = FoxgloveClient(f'ws://127.0.0.1:{port}')
        client.wait_for(['/plant/power', '/evaluator/results'])
        client.subscribe('/plant/power', '/evaluator/results')
        subscribed.set()
        client.read()
    finally:
        subscribed.set()
        thread.join(600)
    # 20 000 ticks on 10 topics, run/metadata and the results (conftest: cli_run's bag).
    assert done['sent'] == 200_002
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
    (['serve', 'nowhere'], 'serve: nowhere: not a bag (no .mcap file)'),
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
