"""
Open / close detector node: the cheap elapsed-time detectors of Figure 11 (eq 15).

Runs the detector's step (:class:`ceva_ros.core.steps.OpenDetectorStep` /
:class:`~ceva_ros.core.steps.CloseDetectorStep`, on :class:`ceva_ros.core.sensors.EventDetector`),
the same as the offline bench. Inputs: ``valve/state`` (the true lift: the
detector is a contact on the real valve) and ``servo/command`` (its edges arm the detector).
Outputs every sample: ``<kind>_detector/state``; on each completed measurement:
``<kind>_detector/event`` (``sensor_msgs/TimeReference``: header.stamp = detection sample,
time_ref = command edge sample). ``kind`` (read-only) is ``open`` or ``close``.
"""

import sys

from ceva_ros.core.sensors import DETECTOR_SPECS
from ceva_ros.ros.base_node import JointOutput, run_node
from ceva_ros.ros.codec import TimeReferenceCodec
from ceva_ros.ros.signals import (
    detector_bus_value, detector_state_values, parse_command, parse_valve_lift)
from ceva_ros.ros.stepnode import channel_writer, StepNode
from ceva_ros.ros.topics import DETECTOR_STATE_CHANNELS
from rclpy.parameter import Parameter

#: The channels of ``<kind>_detector/state`` the node writes, in this order (the topic's).
STATE_CHANNELS = DETECTOR_STATE_CHANNELS


class DetectorNode(StepNode):
    """One open or close detector (``kind`` parameter, read-only)."""

    def __init__(self, kind=None, node_name=None, **kwargs):
        """
        Build the node; ``kind`` given: force it (node name ``<kind>_detector``).

        ``kind`` None: the ``kind`` parameter decides (``-p kind:=close``), node name
        ``detector`` unless ``node_name`` is given (``-r __node:=close_detector``).
        """
        if kind is not None:
            overrides = list(kwargs.pop('parameter_overrides', None) or [])
            overrides = [p for p in overrides if p.name != 'kind']
            overrides.append(Parameter('kind', value=kind))
            kwargs['parameter_overrides'] = overrides
        if kind is not None:
            kwargs.setdefault('block', f'{kind}_detector')
        super().__init__(node_name or (f'{kind}_detector' if kind else 'detector'),
                         core_specs=DETECTOR_SPECS.values(), **kwargs)
        self.kind = self.params['kind']
        if self.block is None:  # ``-p kind:=...``: the parameter names the block
            self.block = f'{self.kind}_detector'
            if self.group.private:
                self.group.members = frozenset([self.block])
        frozen = 'no measurement (contact state held, no event) until it is back'
        self.add_step_inputs(self.block_step(),
                             {'valve_state': parse_valve_lift, 'servo_command': parse_command},
                             safe_state=frozen)
        self.lift = self.inputs['valve_state']
        self.command = self.inputs['servo_command']
        self.state_out = JointOutput(self, f'{self.kind}_detector_state')
        self.write_state = channel_writer(self.state_out, STATE_CHANNELS)
        self.event_pub = self.add_output(f'{self.kind}_detector_event')
        self.event_codec = TimeReferenceCodec(self.fqn)  # source = this detector
        self.events_published = 0
        self._out = self._bus = None  # the last output written, its in-process value
        self.start()
        self.step.faults = self.injected.host  # the switch's injected faults (its raw contact)

    @property
    def core(self):
        """Return the step's :class:`ceva_ros.core.sensors.EventDetector`."""
        return self.step.core

    @property
    def last(self):
        """Return the last output (:class:`ceva_ros.core.sensors.DetectorOutput`)."""
        return self.step.last

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: the detector's step on the previous sample's lift and command (eq 15)."""
        out = self.step.step(k, t, self.Ts, self.step_inputs(), self.step_outputs)
        if out is not self._out:  # (a detector gives the same object while nothing changes)
            self._out = out
            self.write_state(detector_state_values(out))
            self._bus = detector_bus_value(out)
        self.state_out.publish(k, self._bus)
        if out.event:
            tb = self.timebase
            self.event_pub.publish(self.event_codec.pack(
                *tb.sec_nsec(k), *tb.sec_nsec(self.wire_sample(self.core.state.edge_sample))))
            self.events_published += 1

    def extra_diagnostics(self):
        """Events published (the event topic is not a 1 kHz signal)."""
        return [(f'published {self.kind}_detector/event', str(self.events_published))]


def main(args=None) -> int:
    """``ros2 run ceva_ros detector --ros-args -p kind:=close -r __node:=close_detector``."""
    return run_node(DetectorNode, args)


if __name__ == '__main__':
    sys.exit(main())
