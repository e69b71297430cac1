"""
Fault injection in a running node, and what it publishes about it.

The pure models and their specs are :mod:`ceva_ros.core.faults`. A node gets its faults from
two places, both applied at the same sample in lockstep and in real time (sample-exact, from
the core time):

* its ``faults_file`` parameter (a scenario file: entries with start times and durations; every
  node of a run gets the same file and takes what concerns it), and
* run-time parameters, declared per node (``fault.<type>.enabled`` and the type's parameters;
  ``ros2 param set /ceva/plant_emulator fault.laser_noise.enabled true``): an enabled fault
  starts at the sample the change is taken, with no end.

The faults a node's block hosts (its hardware: laser, servo valve, hydraulics on the plant
emulator; the contact of a detector) go through :class:`ceva_ros.core.faults.FaultSet`. Wire
faults (drop, delay, duplication) are applied where the wire ends, at each consuming input:
the input then takes a value at the sample the fault delivers it, and a lockstep group still
waits only for the message itself (so a delayed or dropped sample never stalls the graph).

Every node publishes its active injected faults on ``faults/active`` (a
``diagnostic_msgs/DiagnosticArray``, ``header.frame_id`` = the node, stamped with the sample;
one status per fault: name = the fault's label, message =
its description, values = its kind, target, start, duration and parameters; reliable,
transient_local) whenever the set changes, so bags record them and plots draw them.
"""

from typing import Any, Dict, List, Optional

from ceva_ros.core.faults import (
    FAULT_TYPES, faults_from_parameters, FaultSet, load_faults, make_fault, parameter_specs)
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.topology import BLOCKS, WIRES
from ceva_ros.ros import topics
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

PREFIX = 'fault.'
#: The wire fault types (applied at the consuming input).
WIRE_TYPES = tuple(n for n, ft in FAULT_TYPES.items() if ft.model == 'wire')


def node_fault_specs(block: Optional[str], inputs: List[str]) -> List[ParamSpec]:
    """
    Return the run-time fault parameters of a node: its block's, and its inputs' wire faults.

    ``fault.<type>.enabled`` and ``fault.<type>.<parameter>`` of every fault type its block
    hosts (:func:`ceva_ros.core.faults.parameter_specs`, wire types excepted), and for a node
    with inputs each wire type with ``fault.<type>.wires``: the inputs it applies to
    (comma-separated wire keys; empty = every input).
    """
    specs = []
    if block is not None:
        specs = [s for s in parameter_specs(block, PREFIX)
                 if s.name.split('.')[1] not in WIRE_TYPES]
    wired = [k for k in inputs if k in WIRES]
    if wired:
        for name in WIRE_TYPES:
            ft = FAULT_TYPES[name]
            base = f'{PREFIX}{name}.'
            specs.append(ParamSpec(base + 'enabled', False, '1', f'inject: {ft.description}'))
            for s in ft.specs.values():
                specs.append(ParamSpec(base + s.name, s.default, s.unit, s.description, s.low,
                                       s.high, s.low_exclusive, s.high_exclusive, s.choices))
            specs.append(ParamSpec(base + 'wires', '', '1', 'comma-separated input wires ('
                                   f'{", ".join(wired)}); empty = every one'))
    return specs


class NodeFaults:
    """
    The injected faults of one node (see the module docstring).

    ``host``: the FaultSet of the node's block (None for a node that stands for no block);
    ``wires``: input key -> the FaultSet of the wire faults ending at that input.
    """

    def __init__(self, node):
        self.node = node
        self.file_faults = []
        path = node.params.get('faults_file', '')
        if path:
            self.file_faults = load_faults(path)  # ValueError naming the entry and field
        self.param_faults: list = []
        self.host: Optional[FaultSet] = None
        self.wires: Dict[str, FaultSet] = {}
        self._active: tuple = ()
        t = topics.topic('faults_active')
        self.publisher = node.create_publisher(t.msg_type, t.name, t.pub_qos)
        self.rebuild(0.0)

    def _wire_faults(self, key: str) -> list:
        out = [f for f in self.file_faults + self.param_faults
               if f.ftype.model == 'wire' and key in f.wires()]
        return out

    def rebuild(self, start_s: float) -> None:
        """Take the run-time fault parameters again (an enabled fault starts at ``start_s``)."""
        node = self.node
        block = node.block if node.block in BLOCKS else None  # (an engine node: no faults)
        values = {n: v for n, v in node.params.items() if n.startswith(PREFIX)}
        faults = []
        if block is not None:
            host_values = {n: v for n, v in values.items()
                           if n.split('.')[1] not in WIRE_TYPES}
            faults = faults_from_parameters(block, host_values, start_s, PREFIX)
        for name in WIRE_TYPES:
            base = f'{PREFIX}{name}.'
            if not values.get(base + 'enabled', False):
                continue
            params = {n: values[base + n] for n in FAULT_TYPES[name].specs if base + n in values}
            given = [w.strip() for w in str(values.get(base + 'wires', '')).split(',')
                     if w.strip()]
            for w in given or [k for k in node.inputs if k in WIRES]:
                if w not in node.inputs:
                    raise ValueError(f'parameter {base}wires: {w!r} is not an input of '
                                     f'{node.fqn}; one of {", ".join(node.inputs)}')
                faults.append(make_fault(name, w, start_s, **params))
        self.param_faults = faults
        ts = node.timebase.Ts
        if block is not None:
            mine = [f for f in self.file_faults + faults if f.ftype.model != 'wire']
            if self.host is None:
                self.host = FaultSet(mine, block, ts)
            else:
                self.host.replace(mine)
        for key, inp in node.inputs.items():
            wf = self._wire_faults(key)
            fs = self.wires.get(key)
            if wf and fs is None:
                fs = self.wires[key] = FaultSet(wf, WIRES[key].producer, ts)
            elif fs is not None:
                fs.replace(wf)
            inp.wire_faults = fs if fs else None

    def sets(self):
        """Every FaultSet of the node that holds a fault."""
        out = [self.host] if self.host else []
        return out + [fs for fs in self.wires.values() if fs]

    def active(self, t: float) -> tuple:
        """Return the injected faults active at core time ``t`` (in a stable order)."""
        ts = self.node.timebase.Ts
        return tuple(f for fs in self.sets() for f in fs.active(t, ts))

    def update(self, k: int, t: float) -> None:
        """Publish ``faults/active`` when the set of active faults changed at sample ``k``."""
        if not self.file_faults and not self.param_faults and not self._active:
            return
        active = self.active(t)
        if active != self._active:
            self._active = active
            self.publish(k)

    def publish(self, k: Optional[int] = None) -> None:
        """Publish the active injected faults (stamped with sample ``k``, or now)."""
        node = self.node
        arr = DiagnosticArray()
        arr.header.frame_id = node.fqn  # who applies them (an empty set: none any more)
        if k is not None:
            node.timebase.stamp(k, arr.header.stamp)
        else:
            arr.header.stamp = node.get_clock().now().to_msg()
        for f in self._active:
            st = DiagnosticStatus(level=DiagnosticStatus.WARN, name=f.label,
                                  message=f.ftype.description, hardware_id=node.fqn)
            values: Dict[str, Any] = {'kind': f.kind, 'target': f.target,
                                      'start_s': f.start_s, 'duration_s': f.duration_s}
            values.update(f.params)
            st.values = [KeyValue(key=str(a), value=str(b)) for a, b in values.items()]
            arr.status.append(st)
        self.publisher.publish(arr)
