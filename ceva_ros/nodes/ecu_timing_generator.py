"""
ECU timing generator node: the desired valve command ``v`` of eq (13), previewed ``L`` ahead.

Runs the ECU's step (:class:`ceva_ros.core.steps.EcuTimingGeneratorStep`, on
:class:`ceva_ros.core.ecu.EcuTimingGenerator`), the same as the offline bench. No inputs (the
engine speed ``rpm`` is a parameter that may change at run time). Output every sample:
``ecu/desired`` (the preview ``v_desired(k + L)`` and the schedule of the previewed cycle,
sample indices on the wire frame).
"""

import sys

from ceva_ros.core.ecu import check_pulse_width, ECU_SPECS
from ceva_ros.ros.base_node import JointOutput, run_node
from ceva_ros.ros.signals import ecu_bus_value, ecu_desired_values, ecu_wire
from ceva_ros.ros.stepnode import channel_writer, StepNode

_FIXED = ('sample_time_s',)
_NO_INPUTS: dict = {}  # (the ECU takes no wire)
#: The channels of ``ecu/desired`` the node writes, in this order.
DESIRED_CHANNELS = ('v_desired_preview', 'preview_samples', 'cycle_index',
                    'open_command_sample', 'close_command_sample', 'desired_open_sample',
                    'desired_close_sample', 'rpm')


class EcuTimingGeneratorNode(StepNode):
    """The ECU / valve timing generator of Figure 11."""

    block = 'ecu_timing_generator'

    def __init__(self, node_name: str = 'ecu_timing_generator', **kwargs):
        specs = [s for s in ECU_SPECS.values() if s.name not in _FIXED]
        super().__init__(node_name, core_specs=specs, settable=('rpm',), **kwargs)
        self.add_step_inputs(self.block_step(), {})
        self.step.rpm = self.params['rpm']
        self.out = JointOutput(self, 'ecu_desired')
        self.write = channel_writer(self.out, DESIRED_CHANNELS)
        self.start()

    @property
    def core(self):
        """Return the step's :class:`ceva_ros.core.ecu.EcuTimingGenerator`."""
        return self.step.core

    @property
    def rpm(self) -> float:
        """Return the engine speed the next cycle of the preview takes (rev/min)."""
        return self.step.rpm

    def on_parameter(self, name, value) -> None:
        """``rpm`` at run time: takes effect at the next cycle boundary of the preview."""
        if name == 'rpm':
            self.step.rpm = value

    def check_parameter(self, name, value) -> None:
        """``rpm`` at run time: refused unless the desired pulse still lasts a sample (eq 13)."""
        if name == 'rpm':
            cfg = self.core.config
            check_pulse_width(value, cfg.open_deg, cfg.close_deg, self.Ts)

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: the preview of sample k + L (eq 13), sample indices on the wire frame."""
        out = self.step.step(k, t, self.Ts, _NO_INPUTS, self.step_outputs)
        wire = ecu_wire(out, self.k_origin)
        self.write(ecu_desired_values(wire))
        self.out.publish(k, ecu_bus_value(*wire))


def main(args=None) -> int:
    """``ros2 run ceva_ros ecu_timing_generator``."""
    return run_node(EcuTimingGeneratorNode, args)


if __name__ == '__main__':
    sys.exit(main())
