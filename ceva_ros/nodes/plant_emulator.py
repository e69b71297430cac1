"""
Plant emulator node: the CEVA (valve, servo valve, hydraulics, snubber) and its laser sensor.

Runs the plant emulator's step (:class:`ceva_ros.core.steps.PlantEmulatorStep`, on
:class:`ceva_ros.core.emulator.PlantEmulator`: the plant of eqs 1-5, the oil temperature and the
laser sensor of Table 1), the same as the offline bench. Input: ``servo/command`` (V).
Outputs every sample: ``valve/state`` (truth: lift, velocity, net hydraulic force, chamber
pressures, stop contacts, last landing velocity, oil temperature, exact event times) and
``laser/lift`` (the measured lift).

Sample timing (docs/architecture.md): the output stamped ``k`` is the state at ``k * Ts``
after integrating the command received at ``k - 1`` over ``[(k-1) Ts, k Ts)``; the first sample
is the rest state (valve seated, servo de-energised).

Safe state: when ``servo/command`` is lost (stale for ``input_timeout_s`` in real time) the
servo valve is de-energised (0 V: the spring and the return chamber close the valve) and the
fault ``servo_command_lost`` is reported on /diagnostics until commands arrive again.
``oil_temp_c`` may change at run time; ``oil_ramp_to_c`` / ``oil_ramp_s`` give the cold-start
ramp of the offline bench sample-exactly.
"""

import math
import sys

from ceva_ros.core.emulator import EMULATOR_SPECS, LASER_PREFIX
from ceva_ros.core.plant import PLANT_SPECS
from ceva_ros.core.sensors import LASER_SPECS
from ceva_ros.ros.base_node import JointOutput, run_node
from ceva_ros.ros.params import prefixed
from ceva_ros.ros.signals import bus_value, LIFT_RANGE_M, parse_command
from ceva_ros.ros.stepnode import channel_writer, StepNode
from ceva_ros.ros.topics import NO_EVENT

#: The channels of ``valve/state`` the node writes, in this order.
STATE_CHANNELS = ('lift', 'p1', 'p2', 'seated', 'full_open', 'landing_velocity', 'oil_temp_c',
                  'full_lift_time', 'seat_time', 'impact_velocity', 'velocity', 'force')


class PlantEmulatorNode(StepNode):
    """The plant emulator: the hardware stand-in of Figures 4 and 12."""

    block = 'plant_emulator'

    def __init__(self, node_name: str = 'plant_emulator', **kwargs):
        laser_specs = prefixed(LASER_SPECS.values(), LASER_PREFIX)
        super().__init__(node_name, core_specs=list(PLANT_SPECS.values()) + laser_specs,
                         node_specs=EMULATOR_SPECS, settable=('oil_temp_c',), **kwargs)
        self.add_step_inputs(
            self.block_step(), {'servo_command': parse_command},
            safe_state='servo valve de-energised (0 V), valve closing',
            faults={'servo_command': 'servo_command_lost'},
            input_defaults={'servo_command': 0.0})  # (the step: de-energised until the first)
        if hasattr(self.core, 'warm_up'):  # (the built-in plant's kernels, before sample 0)
            self.core.warm_up()
        self.command = self.inputs['servo_command']
        self.state_out = JointOutput(self, 'valve_state')
        self.write_state = channel_writer(self.state_out, STATE_CHANNELS)
        self.laser_out = JointOutput(self, 'laser_lift')
        self.write_laser = channel_writer(self.laser_out, ('lift',))
        self.start()
        # the injected faults of the servo valve, the hydraulics and the laser
        self.step.faults = self.injected.host

    @property
    def core(self):
        """Return the step's :class:`ceva_ros.core.emulator.PlantEmulator`."""
        return self.step.core

    @property
    def deenergised(self) -> bool:
        """Return True while the servo valve is de-energised for a lost command."""
        return self.core.command_lost

    def on_parameter(self, name, value) -> None:
        """``oil_temp_c`` at run time: the oil-dependent coefficients follow."""
        if name == 'oil_temp_c':
            self.core.set_oil_temp(value)

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: integrate the previous sample's command over one Ts (eqs 1-5)."""
        # a lost command (or none yet): the servo valve de-energised
        out = self.step.step(k, t, self.Ts, self.step_inputs(), self.step_outputs)
        t0 = t - self.Ts  # event times go on the wire as the time since the previous sample
        top, seat, landing = out.full_lift_time_s, out.seat_time_s, out.landing_velocity_mps
        self.write_state((
            out.lift_m, out.p1_pa, out.p2_pa, 1.0 if out.seated else 0.0,
            1.0 if out.full_open else 0.0, out.last_landing_mps, out.oil_temp_c,
            NO_EVENT if math.isnan(top) else top - t0, NO_EVENT if math.isnan(seat) else seat - t0,
            0.0 if math.isnan(landing) else abs(landing), out.velocity_mps,
            out.net_hydraulic_force_n))
        self.state_out.publish(k, bus_value(out.lift_m, *LIFT_RANGE_M))
        laser = self.step_outputs['laser_lift']
        self.write_laser((laser,))
        self.laser_out.publish(k, bus_value(laser, *LIFT_RANGE_M))

    def extra_diagnostics(self):
        """Servo state and oil temperature."""
        return [('servo_deenergised', str(self.deenergised).lower()),
                ('oil_temp_c', f'{self.core.plant.oil_temp_c:g}')]


def main(args=None) -> int:
    """``ros2 run ceva_ros plant_emulator``."""
    return run_node(PlantEmulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
