"""
ECU timing generator: the desired valve command ``v(t)`` of eq (13), published ahead.

From the engine speed (rpm) and the desired valve-open and valve-close command crank angles in
the 720 degree four-stroke cycle, the generator produces for every engine cycle ``n``::

    T_cycle     = 120 / rpm                       (s, two crank revolutions)
    t_start(n)  = start_offset_s + sum of the previous cycles' T_cycle
    open_cmd    = q((t_start + open_deg / 720 * T_cycle) / Ts)      (sample index)
    close_cmd   = q((t_start + close_deg / 720 * T_cycle) / Ts)
    open_event  = open_cmd + q(ref_opening_time_s / Ts)              (desired events, sec 4.2)
    close_event = close_cmd + q(ref_closing_time_s / Ts)

with ``q(x) = floor(x + 0.5 + 1e-9)`` (half rounds up; the 1e-9 absorbs the rounding of the
summed cycle times, so that the same scenario always gives the same edges). The desired command
``v`` is on for ``open_cmd <= j < close_cmd``. The desired events are those of the 40 degC
open-loop valve (section 4.2): its opening / closing times (Table 1: 6 ms and 5 ms) are the
calibrated parameters ``ref_opening_time_s`` / ``ref_closing_time_s`` and are the
``Delta t_desired`` of eq (15). They must be expressed in the frame of the detectors' elapsed
times (command edge -> detected contact edge).

Preview: at sample ``k`` the output is the desired command at ``k + L`` (``L = lead_samples``),
together with the schedule of the cycle containing that preview sample (cycle 0 while the preview
is still before the first cycle's start, where the command is off). ``L`` must exceed the largest
advance a controller applies (``max_advance_s``), so that advancing the command by
``(K Ts)max`` (eq 14) stays causal after the one-sample wire delay.

The engine speed may change per sample (``update(..., rpm=...)``); a new speed takes effect at
the next cycle boundary of the preview.
"""

from dataclasses import dataclass
import math
from typing import Optional

from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig

ECU_SPECS = spec_table([
    ParamSpec('rpm', 1000.0, 'rpm', 'engine speed (default; update() may override it)',
              low=0.0, low_exclusive=True),
    ParamSpec('open_deg', 0.0, 'deg', 'desired valve-open command crank angle in the cycle',
              low=0.0, high=720.0, high_exclusive=True),
    ParamSpec('close_deg', 240.0, 'deg', 'desired valve-close command crank angle in the cycle',
              low=0.0, high=720.0, high_exclusive=True),
    ParamSpec('ref_opening_time_s', 7e-3, 's',
              'opening time of the 40 degC open-loop valve as the open detector measures it '
              '(Delta t_desired, eq 15; Table 1 says 6 ms to full lift)',
              low=0.0),
    ParamSpec('ref_closing_time_s', 6e-3, 's',
              'closing time of the 40 degC open-loop valve as the close detector measures it '
              '(Delta t_desired, eq 15; Table 1 says 5 ms to the seat)',
              low=0.0),
    ParamSpec('lead_samples', 16, '1', 'preview L: the output at k is the command at k + L',
              low=1.0),
    ParamSpec('max_advance_s', 12e-3, 's',
              'largest command advance a controller may apply; L Ts must exceed it', low=0.0),
    ParamSpec('sample_time_s', 1e-3, 's', 'sample time Ts (Table 1)',
              low=0.0, low_exclusive=True, read_only=True),
    ParamSpec('start_offset_s', 20e-3, 's',
              'start of the first cycle (the valve rests closed before it)', low=0.0),
])


def half_up(x: float) -> int:
    """Round to the nearest integer, halves up, absorbing float rounding: floor(x + 0.5 + 1e-9)."""
    return int(math.floor(x + 0.5 + 1e-9))


def _check_period(period: float, sample_time_s: float) -> None:
    if not abs(period - sample_time_s) <= 1e-9 * sample_time_s:
        raise ValueError(
            f'parameter period={period!r} must equal sample_time_s={sample_time_s!r}')


@dataclass(frozen=True)
class EcuConfig(SpecConfig):
    """Configuration of the ECU timing generator (eq 13); see :data:`ECU_SPECS`."""

    SPECS = ECU_SPECS

    rpm: float = 1000.0
    open_deg: float = 0.0
    close_deg: float = 240.0
    ref_opening_time_s: float = 7e-3
    ref_closing_time_s: float = 6e-3
    lead_samples: int = 16
    max_advance_s: float = 12e-3
    sample_time_s: float = 1e-3
    start_offset_s: float = 20e-3

    def __post_init__(self):
        """Validate every field with its ParamSpec, then the relations between fields."""
        self.check_fields()
        if not self.close_deg > self.open_deg:
            raise ValueError(
                f'parameter close_deg={self.close_deg!r} must be > open_deg={self.open_deg!r}')
        max_adv = half_up(self.max_advance_s / self.sample_time_s)
        if not self.lead_samples > max_adv:
            raise ValueError(
                f'parameter lead_samples={self.lead_samples!r} too small: must be > '
                f'max_advance_s / sample_time_s = {max_adv}')
        check_pulse_width(self.rpm, self.open_deg, self.close_deg, self.sample_time_s)


def check_pulse_width(rpm: float, open_deg: float, close_deg: float, ts: float) -> None:
    """Raise ValueError (naming ``rpm``) when the desired pulse is shorter than one sample."""
    width = (close_deg - open_deg) / 720.0 * 120.0 / rpm / ts
    if width < 1.0:
        raise ValueError(
            f'parameter rpm={rpm!r} too high: the command pulse {open_deg:g}..{close_deg:g} deg '
            f'lasts {width:.3g} samples (< 1)')


@dataclass(frozen=True)
class EcuOutput:
    """
    One sample of the ECU (eq 13), all sample indices absolute (``round(time / Ts)``).

    ``sample`` k, ``preview_sample`` k + L, ``preview_on`` the desired command ``v`` at k + L,
    ``cycle_index`` the cycle whose schedule follows (the one containing the preview sample;
    0 before the first cycle), ``desired_open_cmd_sample`` / ``desired_close_cmd_sample`` its
    desired command edges, ``desired_open_event_sample`` / ``desired_close_event_sample`` its
    desired valve events (edge + reference time of the 40 degC valve), ``rpm`` its engine speed.
    """

    sample: int
    preview_sample: int
    preview_on: bool
    cycle_index: int
    desired_open_cmd_sample: int
    desired_close_cmd_sample: int
    desired_open_event_sample: int
    desired_close_event_sample: int
    rpm: float


@dataclass
class EcuState:
    """Snapshot-able state: the cycle being previewed and its schedule."""

    started: bool = False
    cycle_index: int = 0
    cycle_start_s: float = 0.0
    cycle_len_s: float = 0.0
    rpm: float = 0.0
    start_sample: int = 0
    next_start_sample: int = 0
    open_cmd: int = 0
    close_cmd: int = 0
    open_event: int = 0
    close_event: int = 0


class EcuTimingGenerator:
    """
    ECU timing generator of Figure 11: desired command ``v`` (eq 13) previewed ``L`` samples ahead.

    ``update(time, period, rpm=None)`` returns the :class:`EcuOutput` of sample
    ``k = round(time / period)``; ``period`` must equal ``sample_time_s``. Calls are expected at
    consecutive samples (a skipped sample only skips its output).
    """

    def __init__(self, config: Optional[EcuConfig] = None):
        """Build the generator; the first cycle starts at ``start_offset_s``."""
        self.config = config if config is not None else EcuConfig()
        self.state = EcuState()

    def _schedule(self, rpm: float) -> None:
        cfg = self.config
        st = self.state
        ts = cfg.sample_time_s
        st.rpm = rpm
        st.cycle_len_s = 120.0 / rpm
        st.start_sample = half_up(st.cycle_start_s / ts)
        st.next_start_sample = half_up((st.cycle_start_s + st.cycle_len_s) / ts)
        st.open_cmd = half_up((st.cycle_start_s + cfg.open_deg / 720.0 * st.cycle_len_s) / ts)
        st.close_cmd = half_up((st.cycle_start_s + cfg.close_deg / 720.0 * st.cycle_len_s) / ts)
        st.open_event = st.open_cmd + half_up(cfg.ref_opening_time_s / ts)
        st.close_event = st.close_cmd + half_up(cfg.ref_closing_time_s / ts)

    def update(self, time: float, period: float, rpm: Optional[float] = None) -> EcuOutput:
        """Advance to sample ``round(time / period)`` and return the preview of ``k + L``."""
        cfg = self.config
        _check_period(period, cfg.sample_time_s)
        if rpm is None:
            rpm = cfg.rpm
        rpm = float(rpm)
        if not (math.isfinite(rpm) and rpm > 0.0):
            raise ValueError(f'parameter rpm={rpm!r} out of range: allowed (0, inf) rpm')
        k = int(round(time / period))
        p = k + cfg.lead_samples
        st = self.state
        if not st.started:
            check_pulse_width(rpm, cfg.open_deg, cfg.close_deg, cfg.sample_time_s)
            st.started = True
            st.cycle_index = 0
            st.cycle_start_s = cfg.start_offset_s
            self._schedule(rpm)
        while p >= st.next_start_sample:
            check_pulse_width(rpm, cfg.open_deg, cfg.close_deg, cfg.sample_time_s)
            st.cycle_index += 1
            st.cycle_start_s += st.cycle_len_s
            self._schedule(rpm)
        on = st.open_cmd <= p < st.close_cmd
        return EcuOutput(sample=k, preview_sample=p, preview_on=on, cycle_index=st.cycle_index,
                         desired_open_cmd_sample=st.open_cmd,
                         desired_close_cmd_sample=st.close_cmd,
                         desired_open_event_sample=st.open_event,
                         desired_close_event_sample=st.close_event, rpm=st.rpm)
