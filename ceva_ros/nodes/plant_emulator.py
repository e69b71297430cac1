"""
Plant emulator node: the CEVA (valve, servo valve, hydraulics, snubber) and its laser sensor.

Wraps :class:`ceva_ros.core.plant.CevaPlant` (eqs 1-5) and
:class:`ceva_ros.core.sensors.LaserSensor` (Table 1). Input: ``servo/command`` (V). Outputs every
sample: ``valve/state`` (truth: lift, velocity, net hydraulic force, chamber pressures, stop
contacts, last landing velocity) and ``laser/lift`` (the measured lift).

Sample timing (docs/architecture.md): the output stamped ``k`` is the state at ``k * Ts``
after integrating the command received at ``k - 1`` over ``[(k-1) Ts, k Ts)``; the first sample
is the rest state (valve seated, servo de-energised).

Safety (real time): when ``servo/command`` has not arrived for ``input_timeout_s`` the servo
valve is de-energised (0 V, the spring and the return chamber close the valve) and the fault
``servo_command_lost`` is reported on /diagnostics until commands arrive again.
``oil_temp_c`` may change at run time; ``oil_ramp_to_c`` / ``oil_ramp_s`` give the cold-start
ramp of the offline bench (``ceva_ros.core.bench.Scenario.temperature``) sample-exactly.
"""

import math
import sys

from ceva_ros.core.oil import OIL_SPECS
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.plant import CevaPlant, PLANT_SPECS, PlantParams, PROFILES
from ceva_ros.core.sensors import LASER_SPECS, LaserConfig, LaserSensor
from ceva_ros.ros.base_node import CevaNode, JointOutput, run_node
from ceva_ros.ros.params import prefixed
from ceva_ros.ros.signals import parse_command
from ceva_ros.ros.topics import NO_EVENT

PLANT_NODE_SPECS = (
    ParamSpec('oil_temp_c', 40.0, 'degC', 'oil temperature (settable at run time: cold start)',
              low=OIL_SPECS['t_min_c'].default, high=OIL_SPECS['t_max_c'].default),
    ParamSpec('oil_ramp_to_c', 40.0, 'degC', 'cold start: the oil warms linearly from '
              'oil_temp_c to this over oil_ramp_s (from the first sample)',
              low=OIL_SPECS['t_min_c'].default, high=OIL_SPECS['t_max_c'].default,
              read_only=True),
    ParamSpec('oil_ramp_s', 0.0, 's', 'duration of the cold-start ramp (0 = no ramp)',
              low=0.0, high=1e6, read_only=True),
    ParamSpec('model', 'nonlinear', '1', 'plant model: nonlinear (eqs 2-4) or linear (eqs 1, 5)',
              choices=('nonlinear', 'linear'), read_only=True),
    ParamSpec('profile', 'effective', '1', 'parameter profile (docs/calibration.md)',
              choices=PROFILES, read_only=True),
)


class PlantEmulatorNode(CevaNode):
    """The plant emulator: the hardware stand-in of Figures 4 and 12."""

    def __init__(self, node_name: str = 'plant_emulator', **kwargs):
        laser_specs = prefixed(LASER_SPECS.values(), 'laser.')
        super().__init__(node_name, core_specs=list(PLANT_SPECS.values()) + laser_specs,
                         node_specs=PLANT_NODE_SPECS, settable=('oil_temp_c',), **kwargs)
        params = PlantParams.profile(self.params['profile'],
                                     **self.core_values(PLANT_SPECS.values()))
        self.core = CevaPlant(params, oil_temp_c=self.params['oil_temp_c'],
                              model=self.params['model'])
        # Compile / load the model's kernels now, not in the first 1 ms tick.
        CevaPlant(params, oil_temp_c=self.params['oil_temp_c'],
                  model=self.params['model']).update(0.0, self.Ts, 12.0)
        self.laser = LaserSensor(LaserConfig(
            **self.core_values(LASER_SPECS.values(), prefix='laser.')))
        self.command = self.add_input('servo_command', parse_command, 0.0)
        self.state_out = JointOutput(self, 'valve_state', fields=('position', 'velocity',
                                                                  'effort'))
        self.laser_out = JointOutput(self, 'laser_lift')
        self.landing_velocity = 0.0
        self.deenergised = True
        self.commands_ever = False
        self.start()

    def on_parameter(self, name, value) -> None:
        """``oil_temp_c`` at run time: the oil-dependent coefficients follow."""
        if name == 'oil_temp_c' and self.params['oil_ramp_s'] <= 0.0:
            self.core.oil_temp_c = value

    def _command(self) -> float:
        if self.is_fresh(self.command):
            self.commands_ever = True
            if self.deenergised:
                self.clear_fault('servo_command_lost')
            self.deenergised = False
            return self.command.value
        if self.commands_ever and not self.deenergised:
            self.set_fault('servo_command_lost',
                           f'no servo/command for {self.params["input_timeout_s"]:g} s: servo '
                           'valve de-energised (0 V), valve closing')
        self.deenergised = True
        return 0.0

    def oil_temperature(self, t: float) -> float:
        """Oil temperature at core time t: ``oil_temp_c``, or the cold-start ramp from it."""
        t0 = self.params['oil_temp_c']
        ramp = self.params['oil_ramp_s']
        if ramp <= 0.0:
            return t0
        f = min(max(t / ramp, 0.0), 1.0)
        return t0 + f * (self.params['oil_ramp_to_c'] - t0)

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: integrate the previous sample's command over one Ts (eqs 1-5)."""
        command_v = self._command()
        temp = self.oil_temperature(t)
        if temp != self.core.oil_temp_c:
            self.core.oil_temp_c = temp
        p = self.state_out.position
        t_top = t_seat = NO_EVENT
        impact = 0.0
        if k == self.k_origin:
            st = self.core.state
            x, v, p1, p2 = (float(y) for y in st.y[:4])
            pr = self.core.params
            seated, full = True, False
            force = p1 * pr.area_1_m2 - p2 * pr.area_2_m2
        else:
            out = self.core.update(t - self.Ts, self.Ts, command_v)
            x, v, p1, p2 = out.lift_m, out.velocity_mps, out.p1_pa, out.p2_pa
            seated, full, force = out.seated, out.full_open, out.net_hydraulic_force_n
            if not math.isnan(out.landing_velocity_mps):
                self.landing_velocity = impact = abs(out.landing_velocity_mps)
            offset = self.k_origin * self.Ts  # core time -> stamp-frame time
            if not math.isnan(out.full_lift_time_s):
                t_top = out.full_lift_time_s + offset
            if not math.isnan(out.seat_time_s):
                t_seat = out.seat_time_s + offset
        p[0] = x
        p[1] = p1
        p[2] = p2
        p[3] = 1.0 if seated else 0.0
        p[4] = 1.0 if full else 0.0
        p[5] = self.landing_velocity
        p[6] = temp
        p[7] = t_top
        p[8] = t_seat
        p[9] = impact
        self.state_out.velocity[0] = v
        self.state_out.effort[0] = force
        self.state_out.publish(k)
        self.laser_out.position[0] = self.laser.update(t, self.Ts, x)
        self.laser_out.publish(k)

    def extra_diagnostics(self):
        """Servo state and oil temperature."""
        return [('servo_deenergised', str(self.deenergised).lower()),
                ('oil_temp_c', f'{self.core.oil_temp_c:g}')]


def main(args=None) -> int:
    """``ros2 run ceva_ros plant_emulator``."""
    return run_node(PlantEmulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
