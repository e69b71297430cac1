"""
Damping identifier node: the model-reference gradient estimator of ``b_hat`` (eqs 6-12, Fig. 8).

Runs the identifier's step (:class:`ceva_ros.core.steps.DampingIdentifierStep`, on
:class:`ceva_ros.core.identifier.DampingIdentifier`), the same as the offline bench. Inputs:
``laser/lift`` (the measured lift ``x_m``) and ``servo/command`` (the known input). Output
every sample: ``identifier/b_hat``.
"""

import sys

from ceva_ros.core.identifier import IDENTIFIER_SPECS
from ceva_ros.ros.base_node import JointOutput, run_node
from ceva_ros.ros.signals import B_HAT_RANGE, bus_value, parse_command, parse_laser_lift
from ceva_ros.ros.stepnode import channel_writer, StepNode


class DampingIdentifierNode(StepNode):
    """The damping identifier of section 3.1."""

    block = 'damping_identifier'

    def __init__(self, node_name: str = 'damping_identifier', **kwargs):
        super().__init__(node_name, core_specs=IDENTIFIER_SPECS.values(), **kwargs)
        self.add_step_inputs(self.block_step(),
                             {'laser_lift': parse_laser_lift, 'servo_command': parse_command},
                             safe_state='no adaptation (b_hat held) until it is back')
        self.lift = self.inputs['laser_lift']
        self.command = self.inputs['servo_command']
        self.out = JointOutput(self, 'b_hat')
        self.write = channel_writer(self.out, ('b_hat', 'adapting'))
        self.start()

    @property
    def core(self):
        """Return the step's :class:`ceva_ros.core.identifier.DampingIdentifier`."""
        return self.step.core

    @property
    def last(self):
        """Return the last output (:class:`ceva_ros.core.identifier.IdentifierOutput`)."""
        return self.step.last

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: one update of eq (7) from the previous sample's lift and command."""
        out = self.step.step(k, t, self.Ts, self.step_inputs(), self.step_outputs)
        self.write((out.b_hat, 1.0 if out.adapting else 0.0))
        self.out.publish(k, bus_value(out.b_hat, *B_HAT_RANGE))


def main(args=None) -> int:
    """``ros2 run ceva_ros damping_identifier``."""
    return run_node(DampingIdentifierNode, args)


if __name__ == '__main__':
    sys.exit(main())
