"""
The topology of the bench's six blocks (Figure 11): the blocks and the 1 kHz wires between them.

Plain data with no import of the blocks themselves, so that what needs only the topology (the
process group, the topic map, a process probing the graph before it builds its nodes) loads
in milliseconds; :mod:`ceva_ros.core.wiring` adds each block's configuration and builder.

Every wire carries the value of the previous sample: a block at sample ``k`` sees what its
producers published at ``k - 1`` (docs/architecture.md).
"""

from dataclasses import dataclass
from typing import Dict, Tuple

#: The six blocks of one valve (node short names), in the order a graph builds them.
BLOCKS = ('ecu_timing_generator', 'timing_controller', 'plant_emulator', 'open_detector',
          'close_detector', 'damping_identifier')


@dataclass(frozen=True)
class Wire:
    """One signal between blocks: its topic-map key, producing block and consuming blocks."""

    key: str
    producer: str
    consumers: Tuple[str, ...]


#: The 1 kHz wires of Figure 11 (topic-map keys of :mod:`ceva_ros.ros.topics`).
WIRES: Dict[str, Wire] = {w.key: w for w in (
    Wire('ecu_desired', 'ecu_timing_generator', ('timing_controller',)),
    Wire('servo_command', 'timing_controller',
         ('plant_emulator', 'open_detector', 'close_detector', 'damping_identifier')),
    Wire('valve_state', 'plant_emulator', ('open_detector', 'close_detector')),
    Wire('laser_lift', 'plant_emulator', ('damping_identifier', 'timing_controller')),
    Wire('open_detector_state', 'open_detector', ('timing_controller',)),
    Wire('close_detector_state', 'close_detector', ('timing_controller',)),
    Wire('b_hat', 'damping_identifier', ('timing_controller',)),
    Wire('controller_status', 'timing_controller', ()),
)}


def inputs_of(block: str) -> Tuple[str, ...]:
    """Wire keys a block consumes."""
    return tuple(w.key for w in WIRES.values() if block in w.consumers)


def outputs_of(block: str) -> Tuple[str, ...]:
    """Wire keys a block produces."""
    return tuple(w.key for w in WIRES.values() if w.producer == block)


#: The two blocks of an engine's bench in the node graph (:mod:`ceva_ros.core.engine_sides`):
#: every valve's hardware (plant emulator, laser, detectors) and every valve's MicroAutoBox
#: side (identifier, timing controller, the engine's timing generator).
ENGINE_BLOCKS = ('engine_hardware', 'engine_controller')

#: The engine's 1 kHz wires: one message per sample carrying every valve (topic-map keys).
ENGINE_WIRES: Dict[str, Wire] = {w.key: w for w in (
    Wire('engine_servo_command', 'engine_controller', ('engine_hardware',)),
    Wire('engine_laser_lift', 'engine_hardware', ('engine_controller',)),
    Wire('engine_open_detector_state', 'engine_hardware', ('engine_controller',)),
    Wire('engine_close_detector_state', 'engine_hardware', ('engine_controller',)),
    Wire('engine_controller_status', 'engine_controller', ()),
)}


def wire(key: str):
    """Return the wire of topic-map key ``key`` (a valve's or the engine's; None: no wire)."""
    return WIRES.get(key) or ENGINE_WIRES.get(key)


#: A process group that sends at least this many wires to the other groups of its layout
#: sends them on one cable (one message per sample; :mod:`ceva_ros.ros.cable`).
CABLE_MIN_WIRES = 2


def _all_wires() -> Tuple[Wire, ...]:
    return tuple(WIRES.values()) + tuple(ENGINE_WIRES.values())


def layout_text(groups) -> str:
    """Return the ``a,b:c,d`` spelling of a layout (groups of blocks)."""
    return ':'.join(','.join(g) for g in groups)


def parse_groups(text: str, presets=None) -> Tuple[Tuple[str, ...], ...]:
    """
    ``a,b:c,d`` (or a name of ``presets``) -> the groups of blocks of a layout.

    Blocks are those of :data:`BLOCKS` or :data:`ENGINE_BLOCKS`; a layout may leave some out
    (blocks of other processes, a user's own node). ValueError names a bad or repeated block.
    """
    if presets and text in presets:
        return tuple(tuple(g) for g in presets[text])
    known = BLOCKS + ENGINE_BLOCKS
    groups = tuple(tuple(b.strip() for b in part.split(',') if b.strip())
                   for part in text.split(':'))
    seen = [b for g in groups for b in g]
    if not seen or any(not g for g in groups):
        raise ValueError(f'layout {text!r}: give groups of blocks, e.g. '
                         'plant_emulator,open_detector,close_detector:damping_identifier,'
                         'timing_controller,ecu_timing_generator')
    for b in seen:
        if b not in known:
            raise ValueError(f'layout {text!r}: unknown block {b!r}; known: {", ".join(known)}')
    dup = sorted({b for b in seen if seen.count(b) > 1})
    if dup:
        raise ValueError(f'layout {text!r}: block {dup[0]!r} is in two groups')
    return groups


def cable_wires(groups: Tuple[Tuple[str, ...], ...], group: Tuple[str, ...]) -> Tuple[str, ...]:
    """
    Return the wires ``group`` sends on its cable in the layout ``groups`` (empty: no cable).

    Those it produces that a block of another group of the layout consumes, in topology order,
    when there are at least :data:`CABLE_MIN_WIRES` of them (one wire gains nothing from a
    cable). A consumer in no group (a user's node of its own) takes the wire's own topic.
    """
    members = set(group)
    others = {b for g in groups for b in g} - members
    keys = tuple(w.key for w in _all_wires()
                 if w.producer in members and any(c in others for c in w.consumers))
    return keys if len(keys) >= CABLE_MIN_WIRES else ()


def cable_of(groups: Tuple[Tuple[str, ...], ...], key: str):
    """Return the group whose cable carries wire ``key`` in the layout ``groups`` (or None)."""
    w = wire(key)
    if w is None:
        return None
    for g in groups:
        if w.producer in g:
            return g if key in cable_wires(groups, g) else None
    return None


def cable_name(group: Tuple[str, ...]) -> str:
    """Return the topic (relative) of a group's cable: ``_cable/<its first block>``."""
    return f'_cable/{group[0]}'
