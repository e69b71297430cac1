"""
Process-group executables: several bench nodes in one process, on one sample clock.

``ros2 run ceva_ros valve`` (all six), ``hardware`` (plant emulator, open and close detectors:
the emulated hardware of Figures 4 and 12), ``microautobox`` (damping identifier, timing
controller, ECU timing generator: the controller side) and ``group NODE,NODE,...`` (any set)
build their nodes in one process (node names as their own executables use, so ``--params-file``
sections keyed ``/**`` or by node name, ``-p`` and ``-r __ns:=`` work as usual). Inside the
process the nodes exchange their signals on the group's bus, one sample apart; every signal is
also published through DDS for whoever subscribes (the other groups, ``ros2 topic echo``, a
recorder, a user's node). Real time by default; ``-p lockstep:=true`` runs simulated time
(``-p samples:=N`` stops after ``N`` samples). Parameters that no node of the process
declares are reported.
"""

import importlib
import sys
from typing import Any, Callable, Dict, Iterable, Optional

from ceva_ros.nodes.registry import GROUP_EXECUTABLES, NODES, parse_nodes, PRESETS
from ceva_ros.ros.group import ProcessGroup
from ceva_ros.ros.runner import run_node


def node_class(name: str):
    """Return the class of bench node ``name`` (registry), and the extra arguments it takes."""
    entry = NODES[name]
    cls = getattr(importlib.import_module(entry.module), entry.cls)
    return cls, ({'kind': entry.kind} if entry.kind else {})


def build_group(context, names: Iterable[str], namespace: Optional[str] = None,
                params: Optional[Dict[str, Dict[str, Any]]] = None,
                replace: Optional[Dict[str, Callable[..., Any]]] = None) -> ProcessGroup:
    """
    Build the nodes ``names`` as one process group (not started; the runner starts it).

    ``params``: node name -> parameter values (``'*'``: every node), given as the nodes'
    ``parameter_overrides`` (besides the process's ``--ros-args``). ``replace``: node name ->
    factory of a node that takes that block's place (a user's own controller), called like the
    others, ``factory(context=, group=, [namespace=,] parameter_overrides=)``.
    A ValueError names a bad value; the nodes built so far are destroyed.
    """
    from rclpy.parameter import Parameter
    names = tuple(names)
    params = params or {}
    replace = replace or {}
    group = ProcessGroup(names, presets=PRESETS)
    try:
        for name in names:
            values = dict(params.get('*', {}))
            values.update(params.get(name, {}))
            kwargs = {'context': context, 'group': group,
                      'parameter_overrides': [Parameter(k, value=v) for k, v in values.items()]}
            if namespace is not None:
                kwargs['namespace'] = namespace
            if name in replace:
                replace[name](**kwargs)
            else:
                cls, extra = node_class(name)
                cls(**extra, **kwargs)
    except Exception:
        for n in group.nodes:
            n.destroy_node()
        raise
    return group


def _factory(names):
    def make(context):
        return build_group(context, names)
    make.node_names = names  # (the runner probes the graph for them before building them)
    return make


def run_group(names, args=None, prog: str = 'group') -> int:
    """Run the group of nodes ``names`` until SIGINT/SIGTERM (the executables' main)."""
    return run_node(_factory(tuple(names)), args, prog=prog)


def main(args=None) -> int:
    """``ros2 run ceva_ros group plant_emulator,open_detector --ros-args ...``."""
    argv = list(sys.argv if args is None else args)
    ros = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    own = argv[1:ros]
    if len(own) != 1:
        print('group: error: give the nodes of the group as one argument, e.g. '
              f'plant_emulator,open_detector (known: {", ".join(NODES)})', file=sys.stderr)
        return 2
    try:
        names = parse_nodes(own[0])
    except ValueError as exc:
        print(f'group: error: {exc}', file=sys.stderr)
        return 2
    return run_group(names, [argv[0]] + argv[ros:], prog='group')


def main_valve(args=None) -> int:
    """``ros2 run ceva_ros valve``: the whole valve in one process."""
    return run_group(GROUP_EXECUTABLES['valve'], args, prog='valve')


def main_hardware(args=None) -> int:
    """``ros2 run ceva_ros hardware``: plant emulator and detectors (Figures 4, 12)."""
    return run_group(GROUP_EXECUTABLES['hardware'], args, prog='hardware')


def main_microautobox(args=None) -> int:
    """``ros2 run ceva_ros microautobox``: identifier, timing controller and ECU."""
    return run_group(GROUP_EXECUTABLES['microautobox'], args, prog='microautobox')


if __name__ == '__main__':
    sys.exit(main())
