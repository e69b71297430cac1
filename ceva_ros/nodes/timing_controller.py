"""
Valve timing controller node: the timing compensation factor ``K`` (eqs 13-15, Table 2).

Runs the controller's step (:class:`ceva_ros.core.steps.TimingControllerStep`, on
:class:`ceva_ros.core.controller.TimingController`, with its sensor monitor), the same as the
offline bench. Inputs: ``ecu/desired`` (the preview of the desired command), ``open_detector/
state`` and ``close_detector/state`` (elapsed times), ``identifier/b_hat``, and ``laser/lift``
for the sensor monitor. Outputs every sample: ``servo/command`` and ``controller/status``.
"""

import sys

from ceva_ros.core.controller import CONTROLLER_SPECS
from ceva_ros.core.ecu import EcuOutput
from ceva_ros.core.monitors import MonitorConfig
from ceva_ros.core.steps import CONTROLLER_REST, LOST
from ceva_ros.ros.base_node import JointOutput, run_node
from ceva_ros.ros.signals import (
    bus_value, COMMAND_MAX_V, parse_b_hat, parse_detector_state, parse_ecu_desired,
    parse_laser_lift)
from ceva_ros.ros.stepnode import channel_writer, StepNode

_FIXED = ('sample_time_s',)
#: The channels of ``controller/status`` the node writes, in this order.
STATUS_CHANNELS = ('K', 'k_open', 'k_close', 'e_timing_open_s', 'e_timing_close_s',
                   'event_error_open_s', 'event_error_close_s', 'cycle_updated', 'rpm_limited',
                   'saturated', 'late', 'command_on')
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__``.
_new = tuple.__new__
#: The inputs whose new messages the sensor monitor takes.
_MONITORED = ('laser_lift', 'open_detector_state', 'close_detector_state')


class TimingControllerNode(StepNode):
    """The valve timing controller of section 3.2."""

    block = 'timing_controller'

    def __init__(self, node_name: str = 'timing_controller', **kwargs):
        specs = [s for s in CONTROLLER_SPECS.values() if s.name not in _FIXED]
        super().__init__(node_name, core_specs=specs, **kwargs)
        fallback = ('K and the advances held at their last values'
                    if self.params['fallback'] == 'hold' else 'the open-loop schedule (K = 0)')
        self.add_step_inputs(
            self.block_step(),
            {'ecu_desired': parse_ecu_desired, 'open_detector_state': parse_detector_state,
             'close_detector_state': parse_detector_state, 'b_hat': parse_b_hat,
             'laser_lift': parse_laser_lift},
            faults={'ecu_desired': 'ecu_schedule_lost'},
            safe_states={
                'ecu_desired': 'servo command 0 V (valve closed) until the schedule is back',
                'open_detector_state': f'no new measurement: {fallback}',
                'close_detector_state': f'no new measurement: {fallback}',
                'b_hat': f'b_hat unknown: {fallback}',
                # the sensor monitor's third sensor (a plausibility check, not a control input)
                'laser_lift': 'no laser plausibility check'})
        self.ecu = self.inputs['ecu_desired']
        self.det_open = self.inputs.get('open_detector_state')
        self.det_close = self.inputs.get('close_detector_state')
        self.b_hat = self.inputs.get('b_hat')
        self.laser = self.inputs.get('laser_lift')
        self.step.use_monitors(MonitorConfig())
        self._monitored: set = set()
        self._arrivals: dict = {}
        self._monitored_inputs = tuple((key, self.inputs[key]) for key in _MONITORED
                                       if key in self.inputs)
        self._all_inputs = tuple(self.inputs.values())
        self.command_out = JointOutput(self, 'servo_command')
        self.write_command = channel_writer(self.command_out, ('command_v',))
        self.status_out = JointOutput(self, 'controller_status')
        self.write_status = channel_writer(self.status_out, STATUS_CHANNELS)
        self.start()

    @property
    def core(self):
        """Return the step's :class:`ceva_ros.core.controller.TimingController`."""
        return self.step.core

    @property
    def monitor(self):
        """Return the step's :class:`ceva_ros.core.monitors.SensorMonitor`."""
        return self.step.monitor

    @property
    def last(self):
        """Return the last output (:class:`ceva_ros.core.controller.ControllerOutput`)."""
        return self.step.last

    @property
    def degraded(self) -> dict:
        """Return the inputs the monitors make unusable now, ``{input: reason}``."""
        return getattr(self.step, 'degraded', {})

    def safe_state_text(self) -> str:
        """Say what the controller's safe state is: no command."""
        return 'the node commands 0 V (valve seated) for the rest of the run'

    def publish_safe(self, k: int) -> None:
        """Sample ``k`` of the safe state: 0 V on ``servo/command``, the rest status."""
        self.write_command((0.0,))
        self.command_out.publish(k, 0.0)
        self._write_status(CONTROLLER_REST)
        self.status_out.publish(k)

    def _write_status(self, out) -> None:
        self.write_status((
            float(out.k), float(out.k_open), float(out.k_close), out.e_timing_open_s,
            out.e_timing_close_s, out.event_error_open_s, out.event_error_close_s,
            1.0 if out.cycle_updated else 0.0, 1.0 if out.rpm_limited else 0.0,
            1.0 if out.saturated else 0.0, 1.0 if out.late else 0.0,
            1.0 if out.command_on else 0.0))

    def _ecu_output(self, v):
        """Return the schedule in the core's sample frame (an EcuOutput), checking its L."""
        lead = v.preview_samples
        if lead != self.params['lead_samples']:
            self.set_fault('lead', f'ECU preview L={lead} != lead_samples='
                                   f'{self.params["lead_samples"]}')
        else:
            self.clear_fault('lead')
        s = self.core_sample(self.ecu.value_sample)
        w = self.k_origin
        # EcuOutput(sample, preview_sample, preview_on, cycle_index, desired_open_cmd_sample,
        # desired_close_cmd_sample, desired_open_event_sample, desired_close_event_sample, rpm)
        return _new(EcuOutput, (s, s + lead, v.preview_on, v.cycle_index,
                                v.open_command_sample - w, v.close_command_sample - w,
                                v.desired_open_sample - w, v.desired_close_sample - w, v.rpm))

    def _observe(self, k: int) -> None:
        """
        Run the step's monitors on this tick's laser and detector states (core.monitors).

        What the sensor monitor names (and the wire monitors of the inputs) are faults of the
        node; the inputs they make unusable go to the core (``degraded``: it falls back).
        """
        arrivals = self._arrivals
        for key, inp in self._monitored_inputs:
            arrivals[key] = (inp.value_sample, inp.value) if inp.new else None
        wire_faults = None
        for inp in self._all_inputs:
            if inp.monitor is not None:  # a wire monitor (injected wire faults)
                if wire_faults is None:
                    wire_faults = {}
                wire_faults.update(inp.monitor.active())
        step = self.step
        if step.observe is None:  # (a user's block class without monitors)
            return
        step.observe(k, arrivals, wire_faults)
        found = step.findings
        if found or self._monitored:
            faults = self.faults
            for name in self._monitored - set(found):
                faults.clear(name)
            for name, text in found.items():
                faults.set(name, text)
            self._monitored = set(found)

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: eq (14) command from the previous sample's preview, elapsed times, b_hat."""
        self._observe(k)
        values = self.step_inputs()
        v = values.get('ecu_desired')
        if v is not None and v is not LOST:  # the schedule on the wire frame -> the core's
            values['ecu_desired'] = self._ecu_output(v)
        # (a user's block class counts samples as offline, from its first: the frame of the
        # schedule it is given)
        kk = k if self.block_class is None else k - self.k_origin
        out = self.step.step(kk, t, self.Ts, values, self.step_outputs)
        command_v = float(self.step_outputs['servo_command'])
        if not 0.0 <= command_v <= COMMAND_MAX_V:  # (a user's block: 0..12 V, as the wire)
            raise ValueError(f'servo_command {command_v!r} V outside 0..{COMMAND_MAX_V:g} V')
        self.write_command((command_v,))
        self.command_out.publish(k, bus_value(command_v, 0.0, COMMAND_MAX_V))
        self._write_status(out)
        self.status_out.publish(k)

    def extra_diagnostics(self):
        """K, advances and the controller's flags."""
        out = self.last
        if out is None:
            return []
        return [('K', str(out.k)), ('k_open', str(out.k_open)), ('k_close', str(out.k_close)),
                ('reason', out.reason), ('fallback', out.fallback),
                ('degraded', '; '.join(f'{n}: {r}' for n, r in sorted(self.degraded.items())))]


def main(args=None) -> int:
    """``ros2 run ceva_ros timing_controller``."""
    return run_node(TimingControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
