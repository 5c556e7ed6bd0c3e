"""
The stepped graph's ceiling: what the tick protocol alone costs on this machine.

The same five nodes as the real graph, on the same per-tick topics with the same message types
and QoS, each subscribing what its real node subscribes (the evaluator the scored signals, the
recorder every per-tick topic as raw bytes, taken by a timer as the real one takes them), and
the same lockstep (the injector sends tick k + 1 when the plant's power of tick k has arrived;
the governor answers each frequency with its three messages, the setpoint first, the plant
each setpoint with its five, power last), but callbacks that only pass the tick on: no model,
no scoring, no bag. What that graph reaches is the most the real graph
could reach with every node's own work free; the real graph over the same ticks is then
printed as a ratio to it. Both layouts: one process with one EventsExecutor (single), one
process per node (multi).

    python bench/bench_graph_ceiling.py                # 20 000 ticks per layout
    python bench/bench_graph_ceiling.py --ticks 5000 --no-real

Prints ticks/s, the multiple of real time (100 ticks per simulated second), message
deliveries per tick and per second; no pass/fail. Run it alone (2 cores).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

DOMAIN = 90 + os.getpid() % 10  # within 0-101: no DDS port in the ephemeral range
NODES = ('recorder', 'evaluator', 'plant', 'governor', 'injector')


def build(name, context, namespace, ticks, done):
    """The node ``name`` of the protocol-only graph; ``done(result)`` when the injector ends."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Bool, Float64

    from kaplan_fcr_ros.ros.common import qos
    from kaplan_fcr_ros.topics import (ALL_TOPICS, CLOCK_TOPIC, FREQUENCY, GV_POSITION,
                                       GV_SETPOINT, PERF_DOWN, PERF_UP, POWER, FLOW, HEAD,
                                       RUNNER_ANGLE, BOOL, CLOCK)
    from kaplan_fcr_ros.ros.evaluator import SCORED_TOPICS, TOPIC_OF_SIGNAL
    node = Node(f'ceiling_{name}', namespace=namespace, context=context,
                enable_rosout=False, start_parameter_services=False)
    kind = {BOOL: Bool, CLOCK: Clock}
    if name == 'injector':
        clock_pub = node.create_publisher(Clock, CLOCK_TOPIC.name, qos(CLOCK_TOPIC))
        freq_pub = node.create_publisher(Float64, FREQUENCY.name, qos(FREQUENCY))
        state = {'sent': 0, 'powers': 0, 'started': None}

        def send():
            clock = Clock()
            stamp = state['sent'] * 10_000_000
            clock.clock.sec, clock.clock.nanosec = stamp // 10**9, stamp % 10**9
            clock_pub.publish(clock)
            freq_pub.publish(Float64(data=50.0))
            state['sent'] += 1

        def on_power(_msg):
            state['powers'] += 1
            if state['powers'] >= ticks:
                done({'ticks': ticks, 'seconds': time.monotonic() - state['started']})
            elif state['powers'] == state['sent']:
                send()
        node.create_subscription(Float64, POWER.name, on_power, qos(POWER))
        node.create_subscription(Float64, GV_SETPOINT.name, lambda _m: None, qos(GV_SETPOINT))

        def start():
            state['started'] = time.monotonic()
            send()
        node.start = start
        node.peers = lambda: (freq_pub.get_subscription_count() >= 3 and
                              node.count_publishers(POWER.name) >= 1 and
                              node.count_subscribers(HEAD.name) >= 1)
    elif name == 'governor':
        pubs = [node.create_publisher(Bool, PERF_UP.name, qos(PERF_UP)),
                node.create_publisher(Bool, PERF_DOWN.name, qos(PERF_DOWN))]
        setpoint = node.create_publisher(Float64, GV_SETPOINT.name, qos(GV_SETPOINT))

        def on_frequency(_msg):
            setpoint.publish(Float64(data=0.5))  # first, as the real governor
            for pub in pubs:
                pub.publish(Bool(data=False))
        node.create_subscription(Float64, FREQUENCY.name, on_frequency, qos(FREQUENCY))
        node.create_subscription(Float64, POWER.name, lambda _m: None, qos(POWER))
    elif name == 'plant':
        outs = [node.create_publisher(Float64, t.name, qos(t))
                for t in (GV_POSITION, RUNNER_ANGLE, FLOW, HEAD, POWER)]  # power last

        def on_setpoint(_msg):
            for pub in outs:
                pub.publish(Float64(data=0.5))
        node.create_subscription(Float64, GV_SETPOINT.name, on_setpoint, qos(GV_SETPOINT))
    elif name == 'evaluator':
        for key in SCORED_TOPICS:
            topic = TOPIC_OF_SIGNAL[key]
            node.create_subscription(kind.get(topic.msgtype, Float64), topic.name,
                                     lambda _m: None, qos(topic))
    elif name == 'recorder':
        # As the real recorder: its subscriptions on a tap node no executor spins, drained
        # by a timer with take_message (no executor event per message).
        from kaplan_fcr_ros.ros.recorder import POLL_S
        tap = Node(f'ceiling_{name}_tap', namespace=namespace, context=context,
                   enable_rosout=False, start_parameter_services=False)
        subs = [tap.create_subscription(kind.get(topic.msgtype, Float64), topic.name,
                                        lambda _m: None, qos(topic), raw=True)
                for topic in ALL_TOPICS
                if not topic.latched and topic.msgtype in (BOOL, CLOCK, 'std_msgs/msg/Float64')]

        def drain():
            for sub in subs:
                while True:
                    with sub.handle:
                        if sub.handle.take_message(sub.msg_type, sub.raw) is None:
                            break
        node.create_timer(POLL_S, drain)
        node.tap = tap
    return node


def deliveries(namespace, context):
    """Message deliveries per tick of the protocol graph: subscribers summed over the per-tick
    topics (the count the graph bench prints for the real graph)."""
    from rclpy.node import Node

    from kaplan_fcr_ros.topics import ALL_TOPICS
    probe = Node('ceiling_probe', namespace=f'{namespace}_probe', context=context)
    count = sum(probe.count_subscribers(f'/{namespace}/{t.name}') for t in ALL_TOPICS
                if not t.latched)
    probe.destroy_node()
    return count


def run_nodes(names, namespace, ticks, domain_id, settle_s):
    """Run the nodes ``names`` in this process until the injector's result (or a timeout);
    returns its result (None in a process without the injector)."""
    import rclpy
    from rclpy.task import Future

    from kaplan_fcr_ros.ros.common import make_executor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = make_executor(context)
    result = {}
    finished = Future()

    def done(found):
        result.update(found)
        finished.set_result(True)
    nodes = [build(n, context, namespace, ticks, done) for n in names]
    for node in nodes:
        executor.add_node(node)
    injector = nodes[-1] if names[-1] == 'injector' else None
    deadline = time.monotonic() + 30 + ticks / 100
    if injector is None:  # a peer of the multi layout: spin until told to stop
        while time.monotonic() < deadline and \
                not os.path.exists(os.environ.get('CEILING_STOP', '/nonexistent')):
            executor.spin_until_future_complete(finished, timeout_sec=0.2)
    else:
        while time.monotonic() < deadline and not injector.peers():
            executor.spin_once(timeout_sec=0.05)
        settled = time.monotonic() + settle_s
        while time.monotonic() < settled:
            executor.spin_once(timeout_sec=0.05)
        injector.start()
        while time.monotonic() < deadline and not result:  # spun as the launcher spins
            executor.spin_until_future_complete(finished, timeout_sec=0.2)
    if injector is not None and result:
        result['deliveries_per_tick'] = deliveries(namespace, context)
    for node in nodes:
        if getattr(node, 'tap', None) is not None:
            node.tap.destroy_node()
        node.destroy_node()
    rclpy.shutdown(context=context)
    return result or None


def ceiling(layout, ticks, domain_id):
    namespace = f'ceiling_{layout}'
    if layout == 'single':
        return run_nodes(NODES, namespace, ticks, domain_id, settle_s=0.5)
    with tempfile.TemporaryDirectory() as tmp:
        stop = os.path.join(tmp, 'stop')
        env = dict(os.environ, CEILING_STOP=stop)
        children = [subprocess.Popen([sys.executable, __file__, '--node', name, '--ticks',
                                      str(ticks), '--domain', str(domain_id), '--namespace',
                                      namespace], env=env)
                    for name in NODES[:-1]]
        try:
            return run_nodes(('injector',), namespace, ticks, domain_id, settle_s=2.0)
        finally:
            open(stop, 'w').close()
            for child in children:
                try:
                    child.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    child.kill()


def real(layout, ticks, domain_id):
    """The real graph (built-in governor) over a replay of ``ticks`` ticks of 50 Hz."""
    import numpy as np

    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import make_request
    with tempfile.TemporaryDirectory() as tmp:
        csv = os.path.join(tmp, 'flat.csv')
        t = np.arange(ticks) * 0.01
        np.savetxt(csv, np.column_stack([t, np.full(ticks, 50.0)]), delimiter=',')
        result = launch(make_request(f'replay:{csv}', 0.6, 0.04), layout=layout,
                        namespace=f'ceiling_real_{layout}', domain_id=domain_id, out=tmp,
                        progress=False)
        status = result.status or {}
        return status.get('real_time_factor'), result.returncode


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--ticks', type=int, default=20_000)
    parser.add_argument('--no-real', action='store_true', help='the ceiling only')
    parser.add_argument('--node', choices=NODES, help=argparse.SUPPRESS)
    parser.add_argument('--domain', type=int, default=DOMAIN, help=argparse.SUPPRESS)
    parser.add_argument('--namespace', default='', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.node:  # one node of the multi layout's protocol graph
        run_nodes((args.node,), args.namespace, args.ticks, args.domain, settle_s=0.0)
        return 0
    for offset, layout in enumerate(('single', 'multi')):
        found = ceiling(layout, args.ticks, args.domain + 2 * offset)
        if not found:
            print(f'{layout:<6}: the protocol graph did not finish')
            continue
        rate = found['ticks'] / found['seconds']
        per_tick = found['deliveries_per_tick']
        line = (f'{layout:<6} ceiling: {rate:7.0f} ticks/s = {rate / 100:5.1f}x real time, '
                f'{per_tick} deliveries per tick ({rate * per_tick:,.0f}/s)')
        if not args.no_real:
            factor, code = real(layout, args.ticks, args.domain + 2 * offset + 1)
            if factor:
                line += (f'; the real graph {factor:5.1f}x real time (rc {code}), '
                         f'{factor * 100 / rate:.2f} of its ceiling')
        print(line, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
