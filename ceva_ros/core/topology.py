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
