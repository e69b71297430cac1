"""
Swap in your own valve timing controller: an example that advances both edges by a fixed K.

A bench user's controller takes the place of ``timing_controller``: it subscribes to what the
bench's controller subscribes to (here only ``ecu/desired``, the preview of the desired command
v(k + L), eq 13; ``open_detector/state``, ``close_detector/state`` and ``identifier/b_hat`` are
there too) and publishes ``servo/command`` and ``controller/status``, so the plant, the tools and
the harness see no difference. Built on :class:`ceva_ros.ros.base_node.CevaNode`, it gets the
1 kHz tick, stamping, input checks, ``/diagnostics`` and lockstep for free; channels are read
and written by name (``ceva_ros.ros.topics``: ``ecu/desired`` and ``controller/status``).

As its own process, the rest of the bench started without the package's controller::

    ceva-bench run --groups bench --external timing_controller &   # lockstep, the default
    python examples/fixed_advance_controller.py --ros-args -p advance_samples:=4 \
        -p lockstep:=true -r __ns:=/ceva                             # (real time: without)

From Python, in the launch-less harness (in the bench's process, or as an outside process)::

    from ceva_ros.harness import Graph
    Graph(scenario, 'lockstep', groups='one',
          replace={'timing_controller': FixedAdvanceController})
    Graph(scenario, 'realtime', groups='bench',
          external={'timing_controller': [sys.executable, 'examples/fixed_advance_controller.py']})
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

    block = 'timing_controller'  # the block of the bench it stands for

    def __init__(self, node_name: str = 'timing_controller', **kwargs):
        super().__init__(node_name, node_specs=NODE_SPECS, **kwargs)
        self.ecu = self.add_input('ecu_desired', parse_ecu_desired, None)
        self.command_out = JointOutput(self, 'servo_command')
        self.status_out = JointOutput(self, 'controller_status')
        self.start()

    def on_tick(self, k: int, t: float) -> None:
        """
        Sample k: command on between the schedule's edges, each ``advance`` samples earlier.

        The schedule is the newest ``ecu/desired`` (its command edges, on the wire's sample
        indices); when a sample of it is late or lost, the input holds the newest one, so the
        command follows the schedule it previewed and never chatters. Lost (nothing for
        ``input_timeout_s``: its ``ecu_desired_lost`` fault): the command is 0 V.
        """
        ecu = self.ecu.value  # parse_ecu_desired: the ecu/desired channels by name
        advance = self.params['advance_samples']
        on = ecu is not None and self.ecu.fault not in self.faults.active and \
            ecu.open_command_sample - advance <= k < ecu.close_command_sample - advance
        self.command_out['command_v'] = COMMAND_MAX_V if on else 0.0
        self.command_out.publish(k)
        status = self.status_out  # controller/status channels (docs/interfaces.md)
        status['K'] = status['k_open'] = status['k_close'] = float(advance)
        status['command_on'] = 1.0 if on else 0.0
        status.publish(k)


def main(args=None) -> int:
    """Run the example controller as its own process."""
    return run_node(FixedAdvanceController, args)


if __name__ == '__main__':
    sys.exit(main())
