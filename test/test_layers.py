"""
The package's layers: no import cycle (function-local imports included), nothing imports upward.

Layers, bottom to top (docs/architecture.md): the core (no rclpy), the runtime (``ros``), the
nodes, the harness and the bag tools (``recording``: the harness writes a run's bag), the
experiments, the command line (``commands``, ``cli``). ``checks`` (argument checks) sits beside
the runtime, ``health`` (the health view) beside the nodes.
"""

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'ceva_ros')
LAYER = {'core': 0, 'checks': 1, 'ros': 1, 'health': 2, 'nodes': 2, 'harness': 3,
         'recording': 3, 'experiments': 4, 'commands': 5, 'cli': 5}


def _modules():
    out = {}
    for d, _, files in os.walk(ROOT):
        for f in files:
            if f.endswith('.py'):
                path = os.path.join(d, f)
                rel = os.path.relpath(path, os.path.dirname(ROOT))[:-3].replace(os.sep, '.')
                out[rel[:-len('.__init__')] if rel.endswith('.__init__') else rel] = path
    return out


MODULES = _modules()


def _imports(path):
    """Every ceva_ros module a file imports, at any depth of its code."""
    tree = ast.parse(open(path).read())
    got = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module \
                and n.module.startswith('ceva_ros'):
            for a in n.names:
                full = f'{n.module}.{a.name}'
                got.add(full if full in MODULES else n.module)
        elif isinstance(n, ast.Import):
            got.update(a.name for a in n.names if a.name in MODULES)
    return {m for m in got if m in MODULES}


GRAPH = {m: _imports(p) for m, p in MODULES.items()}


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def _layer(module):
    parts = module.split('.')
    return LAYER.get(parts[1]) if len(parts) > 1 else None


def test_the_finder_finds_a_planted_cycle():
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]


def test_no_import_cycle():
    assert _cycles(GRAPH) == []


@pytest.mark.parametrize('module', sorted(MODULES))
def test_nothing_imports_upward(module):
    mine = _layer(module)
    if mine is None:
        return
    upward = [m for m in GRAPH[module] if (_layer(m) or 0) > mine]
    assert upward == [], f'{module} imports a higher layer: {upward}'


def test_the_core_does_not_import_rclpy():
    for module, path in MODULES.items():
        if _layer(module) == 0:
            src = open(path).read()
            assert 'import rclpy' not in src and 'from rclpy' not in src, module
