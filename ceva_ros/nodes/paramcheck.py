"""
The bench nodes' parameters checked before anything starts, and the user's ways to give them.

A run's node parameters (the scenario's, ``-p NODE.PARAM=VALUE``, ``--params-file FILE.yaml``
and ``--node NODE=SPEC``) are checked here against the ParamSpecs each node declares
(:func:`node_specs`: the node's own, its core's, its injected faults', ``block_class`` and the
``PARAMS`` of the block class it is given), so that an unknown name or a value out of range is
refused in one line naming the node, the parameter and the allowed range, before a process is
started, instead of by a node that is already up.
"""

from typing import Any, Dict, Iterable, Mapping, Optional

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.plugins import block_param_specs, load_block_class, PluginError
from ceva_ros.nodes.configgen import config_files
from ceva_ros.nodes.registry import NODES
from ceva_ros.ros.base_node import BLOCK_CLASS_SPEC
import yaml

#: Node -> parameter values (``'*'``: every node), as the harness passes them.
NodeParams = Dict[str, Dict[str, Any]]


class ParamsRefused(ValueError):
    """A node parameter that the run refuses before it starts (one line)."""


def node_specs(node: str, block_class: str = '') -> Dict[str, ParamSpec]:
    """
    Return the ParamSpecs of bench node ``node`` by name (with ``block_class``: the class's too).

    Raises :class:`ParamsRefused` for an unknown node or a block class that cannot be used.
    """
    entry = NODES.get(node)
    if entry is None:
        raise ParamsRefused(f'{node!r} is not a bench node; one of {", ".join(NODES)}')
    _, specs = config_files()[entry.params_file[:-len('.yaml')]]
    table = {s.name: s for s in specs}
    table[BLOCK_CLASS_SPEC.name] = BLOCK_CLASS_SPEC
    if block_class:
        try:
            cls = load_block_class(block_class, node)
        except PluginError as exc:
            raise ParamsRefused(f'{node}.block_class={exc}') from None
        for s in block_param_specs(cls):
            if s.name in table:
                raise ParamsRefused(f'{node}.block_class={block_class}: PARAMS declares '
                                    f'{s.name}, which the {node} node declares already')
            table[s.name] = s
    return table


def check(values: Mapping[str, Mapping[str, Any]], nodes: Iterable[str]) -> NodeParams:
    """
    Return ``values`` checked and converted against the specs of ``nodes`` (the bench's own).

    ``'*'`` entries must be declared by at least one of the nodes; a node's own entries by
    that node (or its block class). Raises :class:`ParamsRefused` naming the first problem.
    """
    nodes = tuple(nodes)
    out: NodeParams = {}
    tables = {}
    for node in nodes:
        given = {**values.get('*', {}), **values.get(node, {})}
        tables[node] = node_specs(node, str(given.get('block_class', '') or ''))
    for node, vals in values.items():
        if node != '*' and node not in NODES:
            raise ParamsRefused(f'parameters for {node!r}: not a bench node; one of '
                                f'{", ".join(NODES)}')
        if node != '*' and node not in nodes:
            continue  # (an external node's: its own process checks them)
        done = out.setdefault(node, {})
        for name, value in vals.items():
            owners = nodes if node == '*' else (node,)
            specs = [tables[n][name] for n in owners if name in tables[n]]
            if not specs:
                who = 'any bench node' if node == '*' else node
                cls = vals.get('block_class') if node != '*' else None
                also = f' nor its block class {cls}' if cls else ''
                raise ParamsRefused(f'parameter {node}.{name}: not declared by {who}{also}')
            try:
                done[name] = specs[0].check(value)
            except ValueError as exc:
                raise ParamsRefused(f'{node}: {exc}') from None
    return out


def parse_value(text: str) -> Any:
    """Return the value of ``-p NAME=VALUE`` as ROS reads ``-p name:=value`` (YAML)."""
    try:
        return yaml.safe_load(text) if text.strip() else ''
    except yaml.YAMLError:
        return text


def parse_assignment(text: str) -> tuple:
    """Return ``(node, name, value)`` of ``NODE.PARAM=VALUE`` (``*.PARAM``: every node)."""
    left, eq, right = text.partition('=')
    node, dot, name = left.strip().partition('.')
    if not eq or not dot or not node or not name:
        raise ParamsRefused(f'-p {text}: expected NODE.PARAM=VALUE (e.g. '
                            'timing_controller.fallback=hold; *.PARAM for every node)')
    if node != '*' and node not in NODES:
        raise ParamsRefused(f'-p {text}: {node!r} is not a bench node; one of '
                            f'{", ".join(NODES)} or *')
    return node, name, parse_value(right)


def parse_node_option(text: str) -> tuple:
    """Return ``(node, spec)`` of ``--node NODE=SPEC``."""
    node, eq, spec = text.partition('=')
    node = node.strip()
    if not eq or not spec.strip():
        raise ParamsRefused(f'--node {text}: expected NODE=SPEC (e.g. '
                            'timing_controller=my_controller.py:MyController)')
    if node not in NODES:
        raise ParamsRefused(f'--node {text}: {node!r} is not a bench node; one of '
                            f'{", ".join(NODES)}')
    return node, spec.strip()


def load_params_file(path: str) -> NodeParams:
    """
    Read a ROS 2 params file into node -> values (``/**``: every node, ``'*'``).

    A section is keyed ``/**``, a node name or a fully qualified node name (its last part
    names the node) and holds ``ros__parameters``; nested mappings are joined with ``.``
    as ROS does.
    """
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ParamsRefused(f'--params-file {path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        at = f' (line {where.line + 1})' if where is not None else ''
        raise ParamsRefused(f'--params-file {path}: not YAML{at}') from None
    if not isinstance(doc, dict) or not doc:
        raise ParamsRefused(f'--params-file {path}: no node sections (expected /**: or '
                            'NODE: with ros__parameters:)')
    out: NodeParams = {}
    for key, section in doc.items():
        key = str(key)
        node = '*' if key in ('/**', '**') else key.rstrip('/').rsplit('/', 1)[-1]
        if node != '*' and node not in NODES:
            raise ParamsRefused(f'--params-file {path}: section {key!r} names no bench node '
                                f'(one of {", ".join(NODES)} or /**)')
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'),
                                                           dict):
            raise ParamsRefused(f'--params-file {path}: section {key!r} has no '
                                'ros__parameters mapping')
        out.setdefault(node, {}).update(_flatten(section['ros__parameters']))
    return out


def _flatten(values: Mapping[str, Any], prefix: str = '') -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in values.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def merge(*layers: Optional[Mapping[str, Mapping[str, Any]]]) -> NodeParams:
    """Return node -> values of ``layers`` merged (a later layer wins)."""
    out: NodeParams = {}
    for layer in layers:
        for node, vals in (layer or {}).items():
            out.setdefault(node, {}).update(vals)
    return out
