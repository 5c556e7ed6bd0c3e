"""
The package's imports follow its layers (issues 14 and 23; the one import test: those of
test_signals were folded in here): every import of a module of
kaplan_fcr_ros by another, at module level or inside a function (a deferred import, e.g. of
matplotlib's figures, still makes a dependency), read from the source with ``ast``. There is
no cycle between modules, and each package or top-level module imports only those below it in
the layer order of docs/architecture.md ("Layers"), which this test reads: the order is
written once, there.
"""

import ast
import re
from pathlib import Path

import kaplan_fcr_ros

ROOT = Path(kaplan_fcr_ros.__file__).parent
ARCHITECTURE = ROOT.parent / 'docs' / 'architecture.md'


def module_graph(function_level=True):
    """Module name -> the package's modules it imports (anywhere in it, or at module level
    only with ``function_level=False``)."""
    mods = {}
    for path in ROOT.rglob('*.py'):
        parts = path.relative_to(ROOT.parent).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        mods[name] = path
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
        tree = ast.parse(path.read_text())
        nodes = ast.walk(tree) if function_level else tree.body
        for node in nodes:
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split('.')[:len(package.split('.')) - node.level + 1]
                    target = '.'.join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ''
                for alias in node.names:
                    for candidate in (f'{target}.{alias.name}', target):
                        if candidate in mods and candidate != name:
                            graph[name].add(candidate)
                            break
            elif isinstance(node, ast.Import):
                graph[name].update(a.name for a in node.names if a.name in mods)
    return graph


def cycles(graph):
    state, found = {}, []

    def visit(node, path):
        state[node] = 'open'
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 'open':
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path)
        path.pop()
        state[node] = 'done'
    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return found


def layers():
    """The layer order of docs/architecture.md: unit name -> its line (0 lowest)."""
    text = ARCHITECTURE.read_text()
    block = text[text.index('<!-- layers -->'):text.index('<!-- /layers -->')]
    lines = [m[1] for m in (re.match(r'\d+\. (.*)', x.strip()) for x in block.splitlines())
             if m]
    rank = {}
    for i, line in enumerate(lines):
        for name in re.findall(r'`([\w.]+)`', line):
            assert name not in rank, f'{name} is on two lines of the layer order'
            rank[name] = i
    return rank


def unit(module):
    """The unit of the layer order a module belongs to: its package below kaplan_fcr_ros
    (``sim``), its top-level module (``kinds``), or ``kaplan_fcr_ros`` for the package's own
    ``__init__``."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else parts[0]


def violations(graph, rank):
    out = []
    for name, imports in graph.items():
        for target in imports:
            a, b = unit(name), unit(target)
            if a != b and not rank[b] < rank[a]:
                out.append(f'{name} imports {target} ({b} is not below {a})')
    return sorted(out)


def test_the_package_imports_form_no_cycle_at_any_level():
    graph = module_graph()
    assert 'kaplan_fcr_ros.core.summary' in graph['kaplan_fcr_ros.core.document']
    # The graph sees what it should: imports inside functions (the programme's report, the
    # replay's bag reader), the command modules, and a module's import of a name its own
    # package's __init__ defines (``from . import main``: a cycle through cli/__init__,
    # which imports every command module, would show).
    assert 'kaplan_fcr_ros.prequal.report' in graph['kaplan_fcr_ros.prequal.programme']
    assert 'kaplan_fcr_ros.bag.reader' in graph['kaplan_fcr_ros.signals.replay']
    assert 'kaplan_fcr_ros.cli.score' in graph['kaplan_fcr_ros.cli']
    assert {'kaplan_fcr_ros.cli.options', 'kaplan_fcr_ros.core.status'} <= \
        graph['kaplan_fcr_ros.cli.run']
    assert 'kaplan_fcr_ros.cli' in graph['kaplan_fcr_ros.cli.reference']
    assert cycles(graph) == []


def test_every_import_goes_down_the_layer_order():
    graph = module_graph()
    rank = layers()
    units = {unit(m) for m in graph}
    assert units == set(rank), (f'in the package, not in the layer order: '
                                f'{sorted(units - set(rank))}; in the order, not in the '
                                f'package: {sorted(set(rank) - units)}')
    assert violations(graph, rank) == []


def test_the_checks_find_a_cycle_and_an_import_up_the_order():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == [['a', 'b', 'c', 'a']]
    graph = {'kaplan_fcr_ros.signals.replay': {'kaplan_fcr_ros.kinds'},
             'kaplan_fcr_ros.kinds': {'kaplan_fcr_ros.signals.sequences'}}
    assert violations(graph, {'signals': 5, 'kinds': 7}) == [
        'kaplan_fcr_ros.signals.replay imports kaplan_fcr_ros.kinds (kinds is not below '
        'signals)']


def test_the_results_core_imports_nothing_of_the_command_line_or_the_nodes():
    graph = module_graph()
    for name, imports in graph.items():
        if name.startswith('kaplan_fcr_ros.core'):
            assert not any(i.startswith(('kaplan_fcr_ros.cli', 'kaplan_fcr_ros.ros'))
                           for i in imports), name
