"""
launch/kaplan_fcr.launch.py, checked without launch_ros (not installable from PyPI here).

The launch file is run against small recording doubles of the launch, launch_ros and
ament_index_python APIs it uses (below: each constructor keeps its arguments). Each Node
action is then turned into the command line launch_ros gives its process (launch_ros
``Node``: ``name`` -> ``-r __node:=NAME``, ``namespace`` -> ``-r __ns:=/NS``, a parameter
file -> ``--params-file FILE``), and the node class of that executable is built with rclpy
from exactly those arguments: rcl itself applies the renames and matches the parameter file's
sections, so the checks see what a real ``ros2 launch`` would start:

- every executable is one the package installs, and each node keeps its own name (the
  recorder's helper node ``mcap_recorder_tap`` too: a ``__node`` remap renames it as well,
  and the run then fails with "a second graph in the namespace");
- every parameter of the parameter file reaches the node it is meant for, under a namespace
  and without one, and each is one the node declares;
- the run ends the launch: the recorder's exit (after it closed the bag) shuts it down;
- governor:=external leaves the governor out; loopback sets the shipped Fast DDS profile.

ROS domain ids: ``KFR_TEST_DOMAIN_BASE`` + 74 (test_ros_graph's scheme); nothing spins.
"""

import runpy
import sys
import types
from pathlib import Path

import pytest
import yaml

from kaplan_fcr_ros.ros.evaluator import FcrEvaluatorNode
from kaplan_fcr_ros.ros.governor import FcrGovernorNode
from kaplan_fcr_ros.ros.injector import FcrInjector
from kaplan_fcr_ros.ros.plant import KaplanPlantNode
from kaplan_fcr_ros.ros.recorder import McapRecorderNode
from conftest import domain_base

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'kaplan_fcr.launch.py'
PARAMS = ROOT / 'config' / 'ros' / 'study_params.yaml'
BASE_DOMAIN = domain_base()
#: The node class each executable runs (ros/<module>.main), and its console scripts.
CLASSES = {'fcr_injector': FcrInjector, 'fcr_governor': FcrGovernorNode,
           'kaplan_plant': KaplanPlantNode, 'fcr_evaluator': FcrEvaluatorNode,
           'mcap_recorder': McapRecorderNode}


class _Recorded:
    """A double of a launch API class: keeps what it was built with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _double(name):
    return type(name, (_Recorded,), {})


def _doubles():
    """Modules standing in for launch, launch_ros and ament_index_python."""
    mods = {}

    def module(name, **attrs):
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        mods[name] = mod
        return mod

    class LaunchDescription(_Recorded):
        pass

    module('launch', LaunchDescription=LaunchDescription)
    module('launch.actions', **{n: _double(n) for n in (
        'DeclareLaunchArgument', 'SetEnvironmentVariable', 'RegisterEventHandler', 'EmitEvent',
        'Shutdown', 'GroupAction', 'OpaqueFunction', 'ExecuteProcess', 'TimerAction')})
    module('launch.conditions', IfCondition=_double('IfCondition'),
           UnlessCondition=_double('UnlessCondition'))
    module('launch.event_handlers', OnProcessExit=_double('OnProcessExit'),
           OnShutdown=_double('OnShutdown'))
    module('launch.events', Shutdown=_double('ShutdownEvent'))
    module('launch.substitutions', LaunchConfiguration=_double('LaunchConfiguration'),
           PythonExpression=_double('PythonExpression'))
    module('launch_ros')
    module('launch_ros.actions', Node=_double('Node'))
    module('ament_index_python')
    # The installed share/kaplan_fcr_ros has the clone's config/ and launch/ (setup.py).
    module('ament_index_python.packages', get_package_share_directory=lambda name: str(ROOT))
    return mods


def _value(sub, args):
    """A substitution's value, as launch would perform it with launch arguments ``args``."""
    if isinstance(sub, str):
        return sub
    kind = type(sub).__name__
    if kind == 'LaunchConfiguration':
        return args[sub.args[0]]
    if kind == 'PythonExpression':
        return str(eval(''.join(_value(p, args) for p in sub.args[0])))  # noqa: S307
    if isinstance(sub, (list, tuple)):
        return ''.join(_value(p, args) for p in sub)
    raise AssertionError(f'a substitution the check does not know: {kind}')


def _holds(condition, args):
    if condition is None:
        return True
    text = _value(condition.args[0], args).strip().lower()
    assert text in ('true', 'false', '1', '0'), text
    return (text in ('true', '1')) == (type(condition).__name__ == 'IfCondition')


def describe(monkeypatch, **given):
    """Run the launch file on the doubles: ``(entities, launch arguments)``."""
    for name, mod in _doubles().items():
        monkeypatch.setitem(sys.modules, name, mod)
    entities = runpy.run_path(str(LAUNCH_FILE))['generate_launch_description']().args[0]
    args = {e.args[0]: e.kwargs['default_value'] for e in entities
            if type(e).__name__ == 'DeclareLaunchArgument'}
    unknown = set(given) - set(args)
    assert not unknown, f'not arguments of the launch file: {unknown}'
    args.update(given)
    return entities, args


def _nodes(entities, args):
    return [e for e in entities if type(e).__name__ == 'Node'
            and _holds(e.kwargs.get('condition'), args)]


def ros_args(node, args):
    """The ``--ros-args`` launch_ros gives the process of ``node``."""
    out = ['--ros-args']
    if node.kwargs.get('name') is not None:
        out += ['-r', f'__node:={_value(node.kwargs["name"], args)}']
    ns = _value(node.kwargs.get('namespace', ''), args)
    if ns:
        out += ['-r', f'__ns:=/{ns.strip("/")}']
    for item in node.kwargs.get('parameters', []):
        assert not isinstance(item, dict), 'inline parameters: check them too'
        out += ['--params-file', _value(item, args)]
    return out


def _file_values(params_file, executable):
    """The parameters the file means for ``executable``'s node: the ``/**`` section and the
    sections named for the node (whatever namespace pattern they carry)."""
    data = yaml.safe_load(Path(params_file).read_text())
    values = {}
    for key, section in data.items():
        if key == '/**' or key.split('/')[-1] == executable:
            values.update(section['ros__parameters'])
    return values


def start(node_action, args, domain, tmp_path, monkeypatch):
    """Build the node of ``node_action`` with rclpy from its launch_ros command line."""
    import rclpy
    monkeypatch.chdir(tmp_path)  # the recorder opens its bag_path (relative) at once
    executable = node_action.kwargs['executable']
    assert node_action.kwargs['package'] == 'kaplan_fcr_ros'
    context = rclpy.Context()
    rclpy.init(args=[executable] + ros_args(node_action, args), context=context,
               domain_id=domain)
    try:
        node = CLASSES[executable](context)
    except BaseException:
        rclpy.shutdown(context=context)
        raise
    return context, node


def _stop(context, node):
    import rclpy
    if hasattr(node, 'close'):
        node.close()
    node.destroy_node()
    rclpy.shutdown(context=context)


def _changed_params(tmp_path):
    """The shipped parameter file's sections with values other than the nodes' defaults
    (the shipped values are the defaults, so reaching a node would not show)."""
    data = yaml.safe_load(PARAMS.read_text())
    changes = {'load': 0.55, 'droop': 0.05, 'watchdog_s': 7.5, 'start_timeout_s': 31.0,
               't_fme_s': 0.5, 'bag_path': 'launched/bag', 'test': 'fcr-n-step'}
    seen = set()
    for section in data.values():
        for key in section['ros__parameters']:
            if key in changes:
                section['ros__parameters'][key] = changes[key]
                seen.add(key)
    assert seen == set(changes), f'the shipped file lost {set(changes) - seen}'
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('namespace', ['lf_ns', ''])
def test_nodes_names_and_parameters(monkeypatch, tmp_path, namespace):
    params = _changed_params(tmp_path)
    entities, args = describe(monkeypatch, namespace=namespace, params_file=str(params))
    nodes = _nodes(entities, args)
    assert sorted(n.kwargs['executable'] for n in nodes) == sorted(CLASSES)
    setup = (ROOT / 'setup.py').read_text()
    domain = BASE_DOMAIN + 74
    for action in nodes:
        executable = action.kwargs['executable']
        assert f"'{executable} = kaplan_fcr_ros.ros." in setup  # an installed console script
        assert (ROOT / 'ros2_run' / executable).is_file()  # and in lib/kaplan_fcr_ros/
        context, node = start(action, args, domain, tmp_path, monkeypatch)
        try:
            fqn = f'/{namespace}/{executable}' if namespace else f'/{executable}'
            assert node.get_fully_qualified_name() == fqn
            if executable == 'mcap_recorder':
                assert node.tap.get_fully_qualified_name() == fqn + '_tap'
            wanted = _file_values(params, executable)
            assert wanted, fqn
            for key, value in wanted.items():
                if not node.has_parameter(key):
                    # a run parameter (the /** section) on a node that does not run the test
                    assert executable in ('fcr_evaluator', 'mcap_recorder') and key in \
                        yaml.safe_load(PARAMS.read_text())['/**']['ros__parameters'], (fqn, key)
                    continue
                got = node.get_parameter(key).value
                got = list(got) if isinstance(got, (list, tuple)) else got
                assert got == value, (fqn, key, got, value)
            node_specific = {k for key, section in yaml.safe_load(params.read_text()).items()
                             if key != '/**' and key.split('/')[-1] == executable
                             for k in section['ros__parameters']}
            assert all(node.has_parameter(k) for k in node_specific), (fqn, node_specific)
        finally:
            _stop(context, node)


def test_the_run_ends_the_launch(monkeypatch):
    entities, args = describe(monkeypatch)
    recorder = next(e for e in _nodes(entities, args)
                    if e.kwargs['executable'] == 'mcap_recorder')
    handlers = [e.args[0] for e in entities if type(e).__name__ == 'RegisterEventHandler']
    exits = [h for h in handlers if type(h).__name__ == 'OnProcessExit'
             and h.kwargs.get('target_action') is recorder]
    assert len(exits) == 1, 'the recorder exit must end the launch'
    actions = exits[0].kwargs['on_exit']
    actions = actions if isinstance(actions, (list, tuple)) else [actions]
    assert any(type(a).__name__ == 'Shutdown' or (type(a).__name__ == 'EmitEvent' and
               type(a.kwargs.get('event')).__name__ == 'ShutdownEvent') for a in actions)


def test_external_governor_and_loopback(monkeypatch):
    entities, args = describe(monkeypatch, governor='external')
    assert 'fcr_governor' not in [n.kwargs['executable'] for n in _nodes(entities, args)]
    env = {e.args[0]: e.args[1] for e in entities
           if type(e).__name__ == 'SetEnvironmentVariable' and _holds(e.kwargs.get('condition'),
                                                                     args)}
    assert env == {'FASTDDS_DEFAULT_PROFILES_FILE': str(ROOT / 'launch' / 'fastdds_loopback.xml'),
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    entities, args = describe(monkeypatch, loopback='false')
    assert not [e for e in entities if type(e).__name__ == 'SetEnvironmentVariable'
                and _holds(e.kwargs.get('condition'), args)]
