"""
The graph launcher: start the five nodes for one test, wait for the run, always leave a
finalized bag, and hand back its path and results.

``single`` layout: all nodes in this process on one EventsExecutor (the fast path).
``multi``: one process per node, as a hardware-in-the-loop rig would run them.
``governor='external'``: the built-in governor is not started; the injector waits (with a
timeout and a message saying what is missing) for a node that subscribes ``fcr/frequency``
and publishes ``governor/gv_setpoint``.

Python API::

    from kaplan_fcr_ros.ros.launcher import launch
    from kaplan_fcr_ros.sim import make_request
    result = launch(make_request('fcr-n-sine:40', 0.75, 0.04), layout='multi', domain_id=42)
    result.bag, result.results, result.returncode
"""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..topics import RUN_STATUS
from .common import Stop, localhost_only, run_parameters

NODES = (('fcr_injector', 'injector'), ('fcr_governor', 'governor'), ('kaplan_plant', 'plant'),
         ('fcr_evaluator', 'evaluator'), ('mcap_recorder', 'recorder'))


@dataclass
class LaunchResult:
    """What a launched run left: the bag, its final results, and how it ended."""

    bag: Path
    returncode: int
    message: str = ''
    results: dict = None
    status: dict = None
    wall_s: float = 0.0
    metadata: dict = field(default_factory=dict)


def _parameters(request, mode, unit_file, overrides, bag, watchdog_s, start_timeout_s,
                t_fme_s):
    """Every node's parameters for one run (each node reads the ones it declares)."""
    params = run_parameters(request, mode, unit_file, overrides)
    params.update({'bag_path': str(bag), 'watchdog_s': float(watchdog_s),
                   'start_timeout_s': float(start_timeout_s), 't_fme_s': float(t_fme_s),
                   'expected_frequency_subscribers': 3})
    return params


def _finish(bag, code, message, wall):
    from ..bag.reader import read_bag
    from ..bag.recover import recover_if_needed
    result = LaunchResult(Path(bag), code, message, wall_s=wall)
    try:
        recover_if_needed(bag)  # a recorder killed inside a flush: summary, metadata.yaml
        data = read_bag(bag)
    except ValueError as exc:
        result.message = (message + '; ' if message else '') + str(exc)
        return result
    result.results = data.results
    result.metadata = data.metadata or {}
    try:
        stamps, values = data.topics[data.find_topic(RUN_STATUS.name)]
        result.status = json.loads(values[-1]) if len(values) else None
    except ValueError:
        pass
    return result


def launch(request, mode='stepped', layout='single', governor='builtin', namespace='',
           domain_id=None, out='runs', bag_name=None, unit_file='', overrides=(),
           watchdog_s=5.0, start_timeout_s=30.0, t_fme_s=1.0):
    """Run ``request`` (a :class:`~kaplan_fcr_ros.sim.runner.RunRequest`) on the node graph."""
    if mode not in ('stepped', 'realtime'):
        raise ValueError(f'--mode {mode!r}: expected stepped or realtime')
    if layout not in ('single', 'multi'):
        raise ValueError(f'--layout {layout!r}: expected single or multi')
    if governor not in ('builtin', 'external'):
        raise ValueError(f'--governor {governor!r}: expected builtin or external')
    if domain_id is not None and not 0 <= int(domain_id) <= 232:
        raise ValueError(f'--domain-id {domain_id}: expected 0 to 232')
    from ..cli import unique_dir
    bag = unique_dir(out, bag_name or f'ros_{request.test.name.replace(":", "_")}')
    Path(out).mkdir(parents=True, exist_ok=True)
    params = _parameters(request, mode, unit_file, overrides, bag, watchdog_s,
                         start_timeout_s, t_fme_s)
    # Partial scoring would stall the shared executor, and with it the real-time ticks.
    params['partial_results'] = not (mode == 'realtime' and layout == 'single')
    localhost_only()
    started = time.monotonic()
    if layout == 'single':
        code, message = _run_single(params, governor, namespace, domain_id)
    else:
        code, message = _run_multi(params, governor, namespace, domain_id, bag)
    return _finish(bag, code, message, time.monotonic() - started)


def _run_single(params, governor, namespace, domain_id):
    import rclpy
    from rclpy.parameter import Parameter

    from .common import make_executor, spin_until
    from .evaluator import FcrEvaluatorNode
    from .governor import FcrGovernorNode
    from .injector import FcrInjector
    from .plant import KaplanPlantNode
    from .recorder import McapRecorderNode
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    stop = Stop()
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    nodes = []
    try:
        stop.install()
        classes = [McapRecorderNode, FcrEvaluatorNode, KaplanPlantNode]
        if governor == 'builtin':
            classes.append(FcrGovernorNode)
        classes.append(FcrInjector)
        executor = make_executor(context)
        for cls in classes:
            nodes.append(cls(context, namespace=namespace, parameter_overrides=overrides))
            executor.add_node(nodes[-1])
        recorder, injector = nodes[0], nodes[-1]
        spin_until(executor, context, recorder.finished, stop)
        if stop.requested:
            recorder.close()
            return 130, 'interrupted'
        if injector.failed:
            return 1, injector.reason
        return 0, ''
    finally:
        for node in nodes:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_multi(params, governor, namespace, domain_id, bag):
    logs = Path(str(bag) + '_logs')
    logs.mkdir(parents=True, exist_ok=True)
    params_file = logs / 'params.yaml'
    params_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    children = {}
    stop = Stop()
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stop.install()
        for name, module in NODES:
            if name == 'fcr_governor' and governor == 'external':
                continue
            cmd = [sys.executable, '-m', f'kaplan_fcr_ros.ros.{module}', '--ros-args',
                   '--params-file', str(params_file)]
            if namespace.strip('/'):
                cmd += ['-r', f'__ns:=/{namespace.strip("/")}']
            out = open(logs / f'{name}.log', 'w')
            children[name] = (subprocess.Popen(cmd, env=env, stdout=out,
                                               stderr=subprocess.STDOUT), out)
        return _supervise(children, stop, logs)
    finally:
        _stop_all(children)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _tail(path, lines=5):
    try:
        text = Path(path).read_text().strip().splitlines()
    except OSError:
        return ''
    return '\n'.join(text[-lines:])


def _supervise(children, stop, logs):
    recorder = children['mcap_recorder'][0]
    injector = children['fcr_injector'][0]
    failure = None
    while True:
        time.sleep(0.05)
        if stop.requested:
            _close_recorder(recorder)
            return 130, 'interrupted'
        if recorder.poll() is not None:
            break
        if failure is None:
            for name, (proc, _out) in children.items():
                code = proc.poll()
                if code is None or name == 'mcap_recorder':
                    continue
                if name == 'fcr_injector' and code == 0:
                    continue
                if name == 'fcr_injector':
                    failure = f'fcr_injector failed: {_tail(logs / "fcr_injector.log", 3)}'
                else:
                    failure = (f'{name} (pid {proc.pid}) exited with code {code} during the run;'
                               f' its log ({logs / (name + ".log")}):\n'
                               f'{_tail(logs / (name + ".log"))}')
                _close_recorder(recorder)
                break
            if failure:
                break
    if failure is None and recorder.returncode not in (0, None):
        failure = f'mcap_recorder exited with code {recorder.returncode}: ' + \
            _tail(logs / 'mcap_recorder.log')
    if failure is None:
        try:
            injector.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        if injector.returncode not in (0, None):
            failure = f'fcr_injector failed: {_tail(logs / "fcr_injector.log", 3)}'
    return (1, failure) if failure else (0, '')


def _close_recorder(recorder):
    if recorder.poll() is None:
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(timeout=10)
        except subprocess.TimeoutExpired:
            recorder.kill()


def _stop_all(children):
    for name, (proc, _out) in children.items():
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + 5
    for name, (proc, out) in children.items():
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        out.close()


__all__ = ['launch', 'LaunchResult']
