"""A valve timing controller of your own: a PI on each event's timing error (a block class)."""

import math

from ceva_ros.core.controller import ControllerOutput
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.steps import BlockStep, LOST


class PiTiming(BlockStep):
    """
    Advance each command edge by a PI on the error of the valve event it caused.

    The error of an event is when it happened minus when the ECU wanted it:
    ``e = elapsed - advance - reference`` (the detector's elapsed time of eq 15, the advance
    the edge was issued with, the 40 degC valve's elapsed time the ECU schedules with).
    After each measured event: ``advance += kp * (e - e_before) + ki * e``.
    """

    block = 'timing_controller'
    inputs = ('ecu_desired', 'open_detector_state', 'close_detector_state')
    outputs = ('servo_command', 'controller_status')
    defaults = {'ecu_desired': None, 'open_detector_state': None, 'close_detector_state': None}
    PARAMS = (
        ParamSpec('kp', 0.2, '1', 'proportional gain on the event error', low=0.0, high=2.0),
        ParamSpec('ki', 0.5, '1', 'integral gain on the event error', low=0.0, high=1.0),
        ParamSpec('max_advance_s', 0.015, 's', 'largest advance of an edge', low=0.0,
                  high=0.05),
    )

    def build(self):
        """Start with no advance (the open-loop schedule)."""
        self.advance = {'open': 0.0, 'close': 0.0}
        self.error = {'open': 0.0, 'close': 0.0}

    def _learn(self, edge, detector, reference_s):
        if detector is None or detector is LOST or not detector.event:
            return
        v = self.values
        e = detector.elapsed_s - self.advance[edge] - reference_s
        if not math.isfinite(e):
            return
        a = self.advance[edge] + v['kp'] * (e - self.error[edge]) + v['ki'] * e
        self.advance[edge] = min(max(a, 0.0), v['max_advance_s'])
        self.error[edge] = e

    def step(self, k, t, period, inputs, outputs):
        """Sample k: learn from a new event, command on between the advanced edges."""
        ecu = inputs['ecu_desired']
        on = False
        if ecu is not None and ecu is not LOST:
            ref_open = (ecu.desired_open_event_sample - ecu.desired_open_cmd_sample) * period
            ref_close = (ecu.desired_close_event_sample - ecu.desired_close_cmd_sample) * period
            self._learn('open', inputs['open_detector_state'], ref_open)
            self._learn('close', inputs['close_detector_state'], ref_close)
            a_open = round(self.advance['open'] / period)
            a_close = round(self.advance['close'] / period)
            on = ecu.desired_open_cmd_sample - a_open <= k < ecu.desired_close_cmd_sample - a_close
        else:
            a_open = a_close = 0
        v = 12.0 if on else 0.0
        # ControllerOutput(command_v, command_on, K, k_open, k_close, advances open / close,
        # e_timing open / close, event errors open / close, cycle_updated, rpm_limited,
        # saturated, late, reason)
        rec = ControllerOutput(v, on, max(a_open, a_close), a_open, a_close,
                               self.advance['open'], self.advance['close'], math.nan, math.nan,
                               self.error['open'], self.error['close'],
                               False, False, False, False, 'pi')
        outputs['servo_command'] = v
        outputs['controller_status'] = rec
        return rec
