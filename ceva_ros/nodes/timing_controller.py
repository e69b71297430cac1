"""
Valve timing controller node: the timing compensation factor ``K`` (eqs 13-15, Table 2).

Wraps :class:`ceva_ros.core.controller.TimingController`. Inputs: ``ecu/desired`` (the preview
of the desired command), ``open_detector/state`` and ``close_detector/state`` (elapsed times),
``identifier/b_hat``. Outputs every sample: ``servo/command`` and ``controller/status``.
"""

import math
import sys

from ceva_ros.core.controller import CONTROLLER_SPECS
from ceva_ros.core.ecu import EcuOutput
from ceva_ros.core.monitors import controller_degradation, MonitorConfig, SensorMonitor
from ceva_ros.core.wiring import make_controller
from ceva_ros.ros.base_node import CevaNode, JointOutput, run_node
from ceva_ros.ros.signals import (
    bus_value, COMMAND_MAX_V, parse_b_hat, parse_detector_state, parse_ecu_desired,
    parse_laser_lift)
from ceva_ros.ros.topics import CONTROLLER_STATUS

_FIXED = ('sample_time_s',)
_S = {name: CONTROLLER_STATUS.index(name) for name in CONTROLLER_STATUS.channels}
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__``.
_new = tuple.__new__


class TimingControllerNode(CevaNode):
    """The valve timing controller of section 3.2."""

    block = 'timing_controller'

    def __init__(self, node_name: str = 'timing_controller', **kwargs):
        specs = [s for s in CONTROLLER_SPECS.values() if s.name not in _FIXED]
        super().__init__(node_name, core_specs=specs, **kwargs)
        self.core = make_controller(self.params, self.Ts)
        self.ecu = self.add_input(
            'ecu_desired', parse_ecu_desired, None, fault='ecu_schedule_lost',
            safe_state='servo command 0 V (valve closed) until the schedule is back')
        fallback = ('K and the advances held at their last values'
                    if self.params['fallback'] == 'hold' else 'the open-loop schedule (K = 0)')
        self.det_open = self.add_input('open_detector_state', parse_detector_state, None,
                                       safe_state=f'no new measurement: {fallback}')
        self.det_close = self.add_input('close_detector_state', parse_detector_state, None,
                                        safe_state=f'no new measurement: {fallback}')
        self.b_hat = self.add_input('b_hat', parse_b_hat, math.nan,
                                    safe_state=f'b_hat unknown: {fallback}')
        # the sensor monitor's third sensor (a plausibility check, not a control input)
        self.laser = self.add_input('laser_lift', parse_laser_lift, 0.0,
                                    safe_state='no laser plausibility check')
        self.monitor = SensorMonitor(MonitorConfig())
        self._monitored: set = set()
        self.degraded: dict = {}
        self.command_out = JointOutput(self, 'servo_command')
        self.status_out = JointOutput(self, 'controller_status')
        self.last = None
        self.start()

    def _ecu_output(self):
        v = self.ecu.value
        if v is None or not self.is_fresh(self.ecu):
            return None
        on, lead, cycle, ocmd, ccmd, oev, cev, rpm = v
        if lead != self.params['lead_samples']:
            self.set_fault('lead', f'ECU preview L={lead} != lead_samples='
                                   f'{self.params["lead_samples"]}')
        else:
            self.clear_fault('lead')
        s = self.core_sample(self.ecu.value_sample)
        w = self.k_origin
        # EcuOutput(sample, preview_sample, preview_on, cycle_index, desired_open_cmd_sample,
        # desired_close_cmd_sample, desired_open_event_sample, desired_close_event_sample, rpm)
        return _new(EcuOutput, (s, s + lead, on, cycle, ocmd - w, ccmd - w, oev - w, cev - w,
                                rpm))

    def _degradation(self, k: int) -> dict:
        """
        Run the sensor monitor on this tick's laser and detector states (core.monitors).

        What it names (and the wire monitors of the inputs) are faults of the node, and the
        inputs they make unusable go to the core (``degraded``: the controller falls back).
        """
        o, c, x, last = self.det_open, self.det_close, self.laser, self.last
        found = self.monitor.update(
            k, (x.value_sample, x.value) if x.new else None,
            (o.value_sample, o.value) if o.new and o.value is not None else None,
            (c.value_sample, c.value) if c.new and c.value is not None else None,
            (k - 1, last.command_on) if last is not None else None)
        if found or self._monitored:
            faults = self.faults
            for name in self._monitored - set(found):
                faults.clear(name)
            for name, text in found.items():
                faults.set(name, text)
            self._monitored = set(found)
        watched = found
        for inp in self.inputs.values():
            if inp.monitor is not None:  # a wire monitor (injected wire faults)
                if watched is found:
                    watched = dict(found)
                watched.update(inp.monitor.active())
        self.degraded = controller_degradation(watched) if watched else {}
        return self.degraded

    def on_tick(self, k: int, t: float) -> None:
        """Sample k: eq (14) command from the previous sample's preview, elapsed times, b_hat."""
        degraded = self._degradation(k)
        ecu = self._ecu_output()
        b_hat = self.b_hat.value if self.is_fresh(self.b_hat) else math.nan
        d_open = self.det_open.value if self.is_fresh(self.det_open) else None
        d_close = self.det_close.value if self.is_fresh(self.det_close) else None
        out = self.core.update(t, self.Ts, ecu, d_open, d_close, b_hat, degraded or None)
        self.last = out
        self.command_out.effort[0] = out.command_v
        self.command_out.publish(k, bus_value(out.command_v, 0.0, COMMAND_MAX_V))
        p = self.status_out.position
        p[_S['K']] = float(out.k)
        p[_S['k_open']] = float(out.k_open)
        p[_S['k_close']] = float(out.k_close)
        p[_S['e_timing_open_s']] = out.e_timing_open_s
        p[_S['e_timing_close_s']] = out.e_timing_close_s
        p[_S['event_error_open_s']] = out.event_error_open_s
        p[_S['event_error_close_s']] = out.event_error_close_s
        p[_S['cycle_updated']] = 1.0 if out.cycle_updated else 0.0
        p[_S['rpm_limited']] = 1.0 if out.rpm_limited else 0.0
        p[_S['saturated']] = 1.0 if out.saturated else 0.0
        p[_S['late']] = 1.0 if out.late else 0.0
        p[_S['command_on']] = 1.0 if out.command_on else 0.0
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
