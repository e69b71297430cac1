"""
The bench's node graph in one process: build every node of one valve in a given namespace.

Used by tests and by the launch-less harness. ``build_valve(context, namespace, params)``
returns the six nodes of Figure 11 (plant emulator, open and close detectors, damping
identifier, timing controller, ECU timing generator); ``params`` maps a node's short name to a
dict of parameter values (``'*'`` applies to every node, e.g. ``{'*': {'lockstep': True}}``).
"""

from typing import Any, Dict, List, Optional

from rclpy.parameter import Parameter

#: Short names of the six nodes of one valve, in the order they are built.
VALVE_NODES = ('ecu_timing_generator', 'timing_controller', 'plant_emulator', 'open_detector',
               'close_detector', 'damping_identifier')


def node_factories():
    """Map short name -> callable(**node kwargs) building that node."""
    from ceva_ros.nodes.damping_identifier import DampingIdentifierNode
    from ceva_ros.nodes.detector import DetectorNode
    from ceva_ros.nodes.ecu_timing_generator import EcuTimingGeneratorNode
    from ceva_ros.nodes.plant_emulator import PlantEmulatorNode
    from ceva_ros.nodes.timing_controller import TimingControllerNode
    return {
        'ecu_timing_generator': EcuTimingGeneratorNode,
        'timing_controller': TimingControllerNode,
        'plant_emulator': PlantEmulatorNode,
        'open_detector': lambda **kw: DetectorNode('open', **kw),
        'close_detector': lambda **kw: DetectorNode('close', **kw),
        'damping_identifier': DampingIdentifierNode,
    }


def overrides(values: Dict[str, Any]) -> List[Parameter]:
    """Return a parameter_overrides list for a dict of values."""
    return [Parameter(k, value=v) for k, v in values.items()]


def build_valve(context, namespace: str = '',
                params: Optional[Dict[str, Dict[str, Any]]] = None, bus=None,
                replace: Optional[Dict[str, Any]] = None) -> list:
    """
    Build the six nodes of one valve under ``namespace`` (a ValueError names a bad value).

    ``bus``: a :class:`ceva_ros.ros.bus.LocalBus` shared by every node of the process.
    ``replace``: short name -> factory of a node that takes that block's place (a user's own
    controller, say); called like the others, ``factory(context=, namespace=,
    parameter_overrides=[, bus=])``.
    """
    params = params or {}
    factories = node_factories()
    factories.update(replace or {})
    nodes = []
    try:
        for name in VALVE_NODES:
            values = dict(params.get('*', {}))
            values.update(params.get(name, {}))
            kwargs = {} if bus is None else {'bus': bus}
            nodes.append(factories[name](context=context, namespace=namespace,
                                         parameter_overrides=overrides(values), **kwargs))
    except Exception:
        for n in nodes:
            n.destroy_node()
        raise
    return nodes
