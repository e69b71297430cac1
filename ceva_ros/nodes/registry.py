"""
The one registry of the bench's nodes, executables and process-group presets.

Plain Python (no ROS import): ``setup.py`` reads it for the console scripts, the harness and
``ceva-bench run --groups`` for the layouts, the tests for what to check.

A layout is a partition of the six bench nodes into processes; each process is a group of
nodes ticked by one sample clock (:mod:`ceva_ros.ros.group`). Presets:

* ``one``: all six in one process (``ros2 run ceva_ros valve``);
* ``bench``: the paper's wiring (Figures 4, 12): the emulated hardware (plant emulator with its
  laser, the open and close detectors; ``ros2 run ceva_ros hardware``) and the MicroAutoBox
  side (damping identifier, timing controller, ECU timing generator; ``ros2 run ceva_ros
  microautobox``);
* ``each``: one process per node (the six single-node executables).

A user-given layout lists the groups separated by ``:`` and their nodes by ``,``:
``plant_emulator,open_detector,close_detector:damping_identifier,timing_controller:
ecu_timing_generator``. Any node may be left out (``external``) and provided by another
process.
"""

from typing import Dict, Iterable, NamedTuple, Optional, Sequence, Tuple


class NodeEntry(NamedTuple):
    """A bench node: its module, class, params file and the arguments its class takes."""

    module: str
    cls: str
    params_file: str
    kind: Optional[str] = None


#: The six bench nodes by short name (= node name = block of ceva_ros.core.wiring), in order.
NODES: Dict[str, NodeEntry] = {
    'ecu_timing_generator': NodeEntry('ceva_ros.nodes.ecu_timing_generator',
                                      'EcuTimingGeneratorNode', 'ecu_timing_generator.yaml'),
    'timing_controller': NodeEntry('ceva_ros.nodes.timing_controller', 'TimingControllerNode',
                                   'timing_controller.yaml'),
    'plant_emulator': NodeEntry('ceva_ros.nodes.plant_emulator', 'PlantEmulatorNode',
                                'plant_emulator.yaml'),
    'open_detector': NodeEntry('ceva_ros.nodes.detector', 'DetectorNode', 'detector.yaml',
                               'open'),
    'close_detector': NodeEntry('ceva_ros.nodes.detector', 'DetectorNode', 'detector.yaml',
                                'close'),
    'damping_identifier': NodeEntry('ceva_ros.nodes.damping_identifier', 'DampingIdentifierNode',
                                    'damping_identifier.yaml'),
}

HARDWARE = ('plant_emulator', 'open_detector', 'close_detector')
MICROAUTOBOX = ('damping_identifier', 'timing_controller', 'ecu_timing_generator')

#: Named layouts: tuples of groups (tuples of node short names).
PRESETS: Dict[str, Tuple[Tuple[str, ...], ...]] = {
    'one': (tuple(NODES),),
    'bench': (HARDWARE, MICROAUTOBOX),
    'each': tuple((n,) for n in NODES),
}

#: Executables that run a fixed group: name -> nodes.
GROUP_EXECUTABLES: Dict[str, Tuple[str, ...]] = {
    'valve': tuple(NODES),
    'hardware': HARDWARE,
    'microautobox': MICROAUTOBOX,
}

#: Every console script of the package: name -> ``module:function``.
EXECUTABLES: Dict[str, str] = {
    'ceva-bench': 'ceva_ros.cli:main',
    'plant_emulator': 'ceva_ros.nodes.plant_emulator:main',
    'detector': 'ceva_ros.nodes.detector:main',
    'open_detector': 'ceva_ros.nodes.open_detector:main',
    'close_detector': 'ceva_ros.nodes.close_detector:main',
    'damping_identifier': 'ceva_ros.nodes.damping_identifier:main',
    'timing_controller': 'ceva_ros.nodes.timing_controller:main',
    'ecu_timing_generator': 'ceva_ros.nodes.ecu_timing_generator:main',
    'group': 'ceva_ros.nodes.group:main',
    'valve': 'ceva_ros.nodes.group:main_valve',
    'hardware': 'ceva_ros.nodes.group:main_hardware',
    'microautobox': 'ceva_ros.nodes.group:main_microautobox',
    'engine': 'ceva_ros.nodes.engine:main',
    'engine_hardware': 'ceva_ros.nodes.engine:main_hardware',
    'engine_controller': 'ceva_ros.nodes.engine:main_controller',
    'bag_recorder': 'ceva_ros.recording.process:main',
    'health_monitor': 'ceva_ros.nodes.health_monitor:main',
}


def group_name(nodes: Sequence[str]) -> str:
    """Return the name of a group: its fixed executable's, else ``group`` of its first node."""
    for name, members in GROUP_EXECUTABLES.items():
        if tuple(nodes) == members:
            return name
    return nodes[0] if len(nodes) == 1 else f'group_{nodes[0]}'


def parse_nodes(text: str) -> Tuple[str, ...]:
    """``a,b,c`` -> node names (ValueError naming an unknown or repeated one)."""
    names = tuple(n.strip() for n in text.split(',') if n.strip())
    if not names:
        raise ValueError(f'no node names in {text!r}; known: {", ".join(NODES)}')
    for n in names:
        if n not in NODES:
            raise ValueError(f'unknown node {n!r}; known: {", ".join(NODES)}')
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f'node {dup[0]!r} listed twice')
    return names


def parse_layout(text: str, external: Iterable[str] = ()) -> Tuple[Tuple[str, ...], ...]:
    """
    Return a layout from a preset name or a ``:``-separated list of groups, minus externals.

    Every bench node is in exactly one group or external; ValueError names what is wrong.
    """
    external = tuple(external)
    for n in external:
        if n not in NODES:
            raise ValueError(f'unknown external node {n!r}; known: {", ".join(NODES)}')
    if text in PRESETS:
        groups = PRESETS[text]
    else:
        groups = tuple(parse_nodes(part) for part in text.split(':'))
        seen = [n for g in groups for n in g]
        dup = sorted({n for n in seen if seen.count(n) > 1})
        if dup:
            raise ValueError(f'node {dup[0]!r} is in two groups')
        missing = [n for n in NODES if n not in seen and n not in external]
        if missing:
            raise ValueError(f'layout {text!r} leaves out {", ".join(missing)} (name them in a '
                             'group or as external)')
    out = tuple(tuple(n for n in g if n not in external) for g in groups)
    return tuple(g for g in out if g)
