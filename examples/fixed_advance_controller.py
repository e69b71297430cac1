"""
Swap in your own valve timing controller: an example that advances both edges by a fixed K.

A bench user's controller takes the place of ``timing_controller``: it subscribes to what the
bench's controller subscribes to (here only ``ecu/desired``, the preview of the desired command
v(k + L), eq 13; ``open_detector/state``, ``close_detector/state`` and ``identifier/b_hat`` are
there too) and publishes ``servo/command`` and ``controller/status``, so the plant, the tools and
the harness see no difference. Built on :class:`ceva_ros.ros.base_node.CevaNode`, it gets the
1 kHz tick, stamping, input checks, ``/diagnostics`` and lockstep for free.

Real time, in place of the package's node (same namespace as the other five)::

    python examples/fixed_advance_controller.py --ros-args -p advance_samples:=4 -r __ns:=/ceva

From Python, in the launch-less harness::

    from ceva_ros.harness import Graph
    Graph(scenario, 'lockstep', single_process=True,
          replace={'timing_controller': FixedAdvanceController})
"""

import sys

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.ros.base_node import CevaNode, JointOutput, run_node
from ceva_ros.ros.signals import COMMAND_MAX_V, parse_ecu_desired

NODE_SPECS = (
    ParamSpec('advance_samples', 4, '1', 'advance of both command edges, in samples (eq 14 '
              'with a constant K)', low=0, high=15),
)


class FixedAdvanceController(CevaNode):
    """Eq (14) with a constant advance: command(k) = v_desired(k + advance)."""

    def __init__(self, node_name: str = 'timing_controller', **kwargs):
        super().__init__(node_name, node_specs=NODE_SPECS, **kwargs)
        self.ecu = self.add_input('ecu_desired', parse_ecu_desired, None)
        self.command_out = JointOutput(self, 'servo_command', fields=('effort',))
        self.status_out = JointOutput(self, 'controller_status')
        self.preview = {}  # wire sample -> desired command state at that sample
        self.start()

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: remember the newest preview sample, issue the one ``advance`` ahead."""
        if self.ecu.value is not None:
            on, lead = self.ecu.value[0], self.ecu.value[1]
            self.preview[self.ecu.value_sample + lead] = on
        advance = self.params['advance_samples']
        on = self.preview.pop(k + advance, False)
        for old in [s for s in self.preview if s < k + advance]:
            del self.preview[old]
        self.command_out.effort[0] = COMMAND_MAX_V if on else 0.0
        self.command_out.publish(k)
        p = self.status_out.position  # controller/status channels (docs/interfaces.md)
        p[0] = p[1] = p[2] = float(advance)
        p[11] = 1.0 if on else 0.0
        self.status_out.publish(k)


def main(args=None) -> int:
    """Run the example controller as its own process."""
    return run_node(FixedAdvanceController, args)


if __name__ == '__main__':
    sys.exit(main())
