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

How long the preview must be follows from the valve and the engine cycle
(:func:`preview_bounds`): the largest advance any controller can need is the lateness of the
valve's slowest response (the open-loop valve at the coldest oil of the range, -20 degC:
``SLOWEST_OPENING_TIME_S`` / ``SLOWEST_CLOSING_TIME_S`` in the detectors' frame, against the
reference times of section 4.2) plus a margin of a few samples, and no advance is useful beyond
the desired command's off time ``(720 - (close_deg - open_deg)) / 720 * 120 / rpm`` (an opening
edge advanced further would come before the previous cycle's closing edge). ``max_advance_s``
is the smaller of the two and ``L = max_advance_s / Ts + 1``; the defaults of
``lead_samples`` and ``max_advance_s`` are :func:`preview_bounds` at the default 1000 rpm, and
the valve's term binds at every speed up to 4000 rpm. :func:`timing_feasibility` says whether
the desired events of a speed are physically reachable at all by a valve with given stroke
times (the valve must be fully open at the desired opening event and must then still have its
whole closing time before the desired closing event).

The engine speed may change per sample (``update(..., rpm=...)``); a new speed takes effect at
the next cycle boundary of the preview.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Tuple

from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig

#: Detector-measured elapsed times (command edge -> contact) of the calibrated open-loop valve at
#: the coldest oil of the range, -20 degC (docs/calibration.md): its slowest response. Plant truth
#: is 23.02 ms to full lift and 19.26 ms to the seat; test_ecu checks these against the plant.
SLOWEST_OPENING_TIME_S = 23e-3
SLOWEST_CLOSING_TIME_S = 19e-3
#: Reference (40 degC open-loop) elapsed times of the default ECU (section 4.2, eq 15).
REF_OPENING_TIME_S = 7e-3
REF_CLOSING_TIME_S = 6e-3
#: Margin of the advance bound over the slowest valve's lateness: one sample of detector
#: quantisation on each of the two elapsed times and one of the advance's rounding.
ADVANCE_MARGIN_S = 3e-3


class PreviewBounds(NamedTuple):
    """
    Preview length and advance bound of :func:`preview_bounds` (eq 14, ``(K Ts)max``).

    ``lead_samples`` L and ``max_advance_s`` for :class:`EcuConfig` (and the controller's
    ``lead_samples`` / ``improved_max_advance_s``), ``needed_advance_s`` the slowest valve's
    lateness, ``cycle_bound_s`` the desired command's off time, ``bound_by`` which of the two
    (plus margin) set the bound: ``'valve'`` or ``'cycle'``.
    """

    lead_samples: int
    max_advance_s: float
    needed_advance_s: float
    cycle_bound_s: float
    bound_by: str


def preview_bounds(rpm: float = 1000.0, sample_time_s: float = 1e-3, open_deg: float = 0.0,
                   close_deg: float = 240.0,
                   ref_opening_time_s: float = REF_OPENING_TIME_S,
                   ref_closing_time_s: float = REF_CLOSING_TIME_S,
                   slowest_opening_time_s: float = SLOWEST_OPENING_TIME_S,
                   slowest_closing_time_s: float = SLOWEST_CLOSING_TIME_S,
                   margin_s: float = ADVANCE_MARGIN_S) -> PreviewBounds:
    """
    Return the ECU preview L and the advance bound from the valve and the engine cycle.

    ``needed = max(slowest_opening - ref_opening, slowest_closing - ref_closing)`` (the advance
    that puts the slowest valve's events on the desired ones, eqs 14-15), ``cycle bound`` = the
    desired command's off time ``(720 - (close_deg - open_deg)) / 720 * 120 / rpm``; in samples
    ``A = min(ceil((needed + margin) / Ts), floor(cycle bound / Ts) - 1)`` (at least 1),
    ``max_advance_s = A Ts`` and ``L = A + 1`` (the controller sees the preview one sample late).
    Pure: the same arguments give the same bounds.
    """
    if not (rpm > 0.0 and math.isfinite(rpm)):
        raise ValueError(f'parameter rpm={rpm!r} out of range: allowed (0, inf) rpm')
    if not sample_time_s > 0.0:
        raise ValueError(f'parameter sample_time_s={sample_time_s!r} out of range: (0, inf) s')
    ts = sample_time_s
    needed = max(slowest_opening_time_s - ref_opening_time_s,
                 slowest_closing_time_s - ref_closing_time_s, 0.0)
    off_s = (720.0 - (close_deg - open_deg)) / 720.0 * 120.0 / rpm
    by_valve = int(math.ceil((needed + margin_s) / ts - 1e-9))
    by_cycle = int(math.floor(off_s / ts + 1e-9)) - 1
    adv = max(1, min(by_valve, by_cycle))
    return PreviewBounds(lead_samples=adv + 1, max_advance_s=adv * ts, needed_advance_s=needed,
                         cycle_bound_s=off_s,
                         bound_by='valve' if by_valve <= by_cycle else 'cycle')


def timing_feasibility(rpm: float, opening_time_s: float, closing_time_s: float,
                       ref_opening_time_s: float, ref_closing_time_s: float,
                       open_deg: float = 0.0, close_deg: float = 240.0) -> Tuple[bool, str]:
    """
    Say whether a valve with these stroke times can meet the desired events of eq (15).

    The desired events of one cycle (section 4.2) are the desired command edges plus the
    reference times: the opening event ``D_oc = (close_deg - open_deg) / 720 * 120 / rpm +
    ref_closing - ref_opening`` before the closing event, the next opening event
    ``T_cycle - D_oc`` after it. Whatever the advances, the valve must be fully open at the
    opening event and then needs its whole closing time ``closing_time_s`` (from full lift) to
    seat, and it must be seated at the closing event and then needs ``opening_time_s`` to open
    again: reachable iff ``closing_time_s <= D_oc`` and ``opening_time_s <= T_cycle - D_oc``.
    Returns ``(reachable, reason)``; the reason names the numbers ('' when reachable).
    """
    cycle = 120.0 / rpm
    d_oc = (close_deg - open_deg) / 720.0 * cycle + ref_closing_time_s - ref_opening_time_s
    d_co = cycle - d_oc
    if closing_time_s > d_oc:
        return False, (f'at {rpm:g} rpm the desired opening and closing events are '
                       f'{d_oc * 1e3:.1f} ms apart but the valve needs {closing_time_s * 1e3:.1f} '
                       f'ms to close from full lift (it cannot be fully open at the one and '
                       f'seated at the other)')
    if opening_time_s > d_co:
        return False, (f'at {rpm:g} rpm the desired closing and next opening events are '
                       f'{d_co * 1e3:.1f} ms apart but the valve needs {opening_time_s * 1e3:.1f} '
                       'ms to open from the seat')
    return True, ''


_DEFAULT_BOUNDS = preview_bounds()
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__`` (hot path).
_new = tuple.__new__

ECU_SPECS = spec_table([
    ParamSpec('rpm', 1000.0, 'rpm', 'engine speed (default; update() may override it)',
              low=0.0, low_exclusive=True),
    ParamSpec('open_deg', 0.0, 'deg', 'desired valve-open command crank angle in the cycle',
              low=0.0, high=720.0, high_exclusive=True),
    ParamSpec('close_deg', 240.0, 'deg', 'desired valve-close command crank angle in the cycle',
              low=0.0, high=720.0, high_exclusive=True),
    ParamSpec('ref_opening_time_s', REF_OPENING_TIME_S, 's',
              'opening time of the 40 degC open-loop valve as the open detector measures it '
              '(Delta t_desired, eq 15; Table 1 says 6 ms to full lift)',
              low=0.0),
    ParamSpec('ref_closing_time_s', REF_CLOSING_TIME_S, 's',
              'closing time of the 40 degC open-loop valve as the close detector measures it '
              '(Delta t_desired, eq 15; Table 1 says 5 ms to the seat)',
              low=0.0),
    ParamSpec('lead_samples', _DEFAULT_BOUNDS.lead_samples, '1',
              'preview L: the output at k is the command at k + L (preview_bounds)', low=1.0),
    ParamSpec('max_advance_s', _DEFAULT_BOUNDS.max_advance_s, 's',
              'largest command advance a controller may apply; L Ts must exceed it '
              '(preview_bounds: slowest valve lateness + margin, at most the off time)',
              low=0.0),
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
    ref_opening_time_s: float = REF_OPENING_TIME_S
    ref_closing_time_s: float = REF_CLOSING_TIME_S
    lead_samples: int = _DEFAULT_BOUNDS.lead_samples
    max_advance_s: float = _DEFAULT_BOUNDS.max_advance_s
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


class EcuOutput(NamedTuple):
    """
    One sample of the ECU (eq 13), all sample indices absolute (``round(time / Ts)``).

    ``sample`` k, ``preview_sample`` k + L, ``preview_on`` the desired command ``v`` at k + L,
    ``cycle_index`` the cycle whose schedule follows (the one containing the preview sample;
    0 before the first cycle), ``desired_open_cmd_sample`` / ``desired_close_cmd_sample`` its
    desired command edges, ``desired_open_event_sample`` / ``desired_close_event_sample`` its
    desired valve events (edge + reference time of the 40 degC valve), ``rpm`` its engine speed.
    (A NamedTuple: immutable and cheap to build at 1 kHz.)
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
    #: (cycle_index, open_cmd, close_cmd, open_event, close_event, rpm), as set by _schedule
    schedule: tuple = ()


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
        self._rpm_ok = None  # the last run-time rpm validated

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
        st.schedule = (st.cycle_index, st.open_cmd, st.close_cmd, st.open_event,
                       st.close_event, st.rpm)

    def update(self, time: float, period: float, rpm: Optional[float] = None) -> EcuOutput:
        """Advance to sample ``round(time / period)`` and return the preview of ``k + L``."""
        cfg = self.config
        if period != cfg.sample_time_s:
            _check_period(period, cfg.sample_time_s)
        if rpm is None:
            rpm = cfg.rpm
        elif rpm != self._rpm_ok:
            rpm = float(rpm)
            if not (math.isfinite(rpm) and rpm > 0.0):
                raise ValueError(f'parameter rpm={rpm!r} out of range: allowed (0, inf) rpm')
            self._rpm_ok = rpm
        k = round(time / period)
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
        ci, oc, cc, oe, ce, r = st.schedule
        return _new(EcuOutput, (k, p, oc <= p < cc, ci, oc, cc, oe, ce, r))
