"""
The package's import graph has no cycle (issue 14): every module-level import of a module of
kaplan_fcr_ros by another, read from the source with ``ast`` (imports inside functions are
deferred on purpose, e.g. matplotlib's figures, and are left out).
"""

import ast
from pathlib import Path

import kaplan_fcr_ros

ROOT = Path(kaplan_fcr_ros.__file__).parent


def module_graph():
    """Module name -> the package's modules it imports at module level."""
    mods = {}
    for path in ROOT.rglob('*.py'):
        parts = path.relative_to(ROOT.parent).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        mods[name] = path
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
        for node in ast.parse(path.read_text()).body:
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


def test_the_package_imports_form_no_cycle():
    graph = module_graph()
    assert 'kaplan_fcr_ros.core.summary' in graph['kaplan_fcr_ros.core.document']
    assert cycles(graph) == []


def test_the_cycle_check_finds_a_cycle():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == [['a', 'b', 'c', 'a']]


def test_the_results_core_imports_nothing_of_the_command_line_or_the_nodes():
    graph = module_graph()
    for name, imports in graph.items():
        if name.startswith('kaplan_fcr_ros.core'):
            assert not any(i.startswith(('kaplan_fcr_ros.cli', 'kaplan_fcr_ros.ros'))
                           for i in imports), name
