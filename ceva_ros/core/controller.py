"""
Valve timing controller: timing compensation factor ``K`` (eqs 13-15, Table 2).

The servo command is the ECU's desired command ``v`` (eq 13) advanced by the compensation
(eq 14, ``delta(t) = v(t + K Ts) - v(t - tau_on + K Ts)``): the rising edge of each desired pulse
is advanced by ``a_open`` samples and its falling edge by ``a_close`` samples; the command is
``max_voltage_v`` (12 V) inside the advanced pulse and 0 V outside. In the paper's modes
``a_open = a_close = K``, so the command at ``k`` is ``v(k + K)``.

Inputs, each sample (the caller applies the one-sample wire delays):

* the ECU preview (:class:`ceva_ros.core.ecu.EcuOutput`): ``v`` at ``preview_sample`` plus the
  schedule of that cycle. The controller detects the desired edges in the preview stream and
  schedules the advanced edges; an advanced edge that would fall before the current sample is
  applied at the current sample and flagged ``late`` (never with a valid lead). A pulse whose
  advanced falling edge would not come after its advanced rising edge is kept one sample long.
* the open / close detector outputs (:class:`ceva_ros.core.sensors.DetectorOutput`): a new
  measurement is one whose ``count`` increased. Each measurement is paired with the most recent
  pulse whose advanced edge of that kind has been issued, giving eq (15)
  ``E_timing = Delta t_desired - Delta t_measured`` (``Delta t_desired`` = desired event - desired
  command edge from the ECU, ``Delta t_measured = elapsed_s - elapsed_bias_s``) and the event
  error ``actual event - desired event`` with ``actual event = issued (advanced) command edge +
  round(Delta t_measured / Ts)``; positive = late. Note ``event error = -E_timing - advance``.
  The reference times (ECU) and ``Delta t_measured`` must be in the same frame: either calibrate
  the references as the detectors' elapsed times of the 40 degC open-loop valve, or set
  ``elapsed_bias_s`` to the detection chain's latency beyond the command path's.
* ``b_hat``, the identified damping of eq (10) (nan = not available).

When K changes (deterministic): once per pulse, at the controller sample at which the rising edge
of the next desired pulse enters the preview (``cycle_updated`` is True on that sample). The
update uses the measurements received since the previous update; the new advances are latched for
both edges of that pulse, so a pulse is never distorted by a change of K. With the ECU lead ``L``
and a one-sample wire, this is ``L - 1`` samples before the desired opening command.

Modes (``mode``):

* ``open-loop``: ``K = 0``.
* ``paper-identified``: ``K`` from ``b_hat`` with the table ``b_table`` (Table 2, default
  ``[40, 60, 80, 100]`` N s/m = desired value, K=1, K=2, limit).
* ``paper-sensorless``: ``K`` from the lateness ``-E_timing = Delta t_measured - Delta t_desired``
  with ``e_table_s`` (Table 2, default ``[0, 1, 3, 5]`` ms). Opening and closing latenesses of
  the measurements received since the last update are combined by ``sensorless_combine``:
  ``mean`` (default; minimises the summed error of a single shared K), ``max``, ``open`` or
  ``close``; no new measurement = K unchanged. Because ``Delta t_measured`` is measured from the
  actual (advanced) command edge it does not depend on K, so the mapping has no feedback loop and
  settles in one update.
* ``improved`` (beyond the paper, same cheap detectors): separate opening and closing advances in
  whole samples, each from an integrator ``s`` on the event error ``e`` (samples):
  ``s += improved_gain * (e + a_pulse - a_now)`` where ``a_pulse`` is the advance that was
  applied to the measured pulse and ``a_now = q(s)`` the integrator's current advance (so a stale
  measurement, or one taken while the rpm limit held the advance at 0, is not integrated twice);
  ``advance = q(s)`` with ``q(x) = floor(x + 0.5)``. Anti-windup: ``s`` is clamped to
  ``[-improved_max_retard_s, improved_max_advance_s] / Ts``; an update that hits the clamp
  sets ``saturated`` (the desired event is out of reach). With gain 1 and a shift-invariant
  valve it is dead-beat (one update); with the default gain 0.5 it converges to the exact
  advance in a few cycles. A negative advance (retard) serves a valve faster than the reference.

Table mapping rule (:func:`map_table`), both paper modes: a table ``[t_0, t_1, ..., t_n]``
(strictly increasing; ``t_0`` is the "desired value" row, ``t_n`` the "limit" row) maps ``x`` to
the number of thresholds ``t_1..t_n`` that ``x`` has reached (``x >= t_i``): exactly ``K = i`` at
``x = t_i``, ``K = i - 1`` just below it, ``K = 0`` at and below the desired value, ``K = n`` at
and above the limit. Hysteresis ``h`` (``b_hysteresis`` / ``e_hysteresis_s``): K rises as soon as a
threshold is reached, but falls from ``K`` only when ``x < t_K - h`` (to the highest level whose
lowered threshold ``t_i - h`` is still reached). The comparison tolerance is 1e-9 in the table's
unit (absorbs float rounding of differences of sample times, e.g. 9 ms - 6 ms). The result is
capped by ``k_max`` and by ``(K Ts)max = kts_max_s``
(``K <= floor(kts_max_s / advance_per_k_s)``); a capped result sets ``saturated``, and so does
a K at its top (limit row or cap) whose pulses the detectors still measure late by more than
``e_table_s[1]`` (the desired event is out of reach, e.g. -20 degC oil). A new K is
taken only after the mapping has asked for it at ``confirm_cycles`` consecutive updates
(default 1: K follows the table every cycle, as the paper updates it; 2 makes a one-cycle
outlier or a measurement that jitters by one sample between two levels never change K, for
noisy sensors).

Missed detections: a detector that saw the opposite command edge before its contact (the valve
did not reach full lift before the closing edge, or did not seat before the next opening edge;
its ``missed`` count increased) gives a lower bound of the event: the opening event of that
pulse is after its issued falling edge, the closing event after the next pulse's issued rising
edge. The controller takes the bound as the measurement (event error ``>=`` issued opposite edge
+ 1 sample - desired event), so that a valve too slow for the pulse (a cold valve at a high
engine speed, which never reaches full lift in open loop) still gets advanced until it does.

RPM limit (the paper modes): at an update where the previewed cycle's rpm exceeds ``rpm_limit``
(default 1000, section 3.2: "at 1,000 rpm or below"), K = 0, ``rpm_limited`` is set and
``reason`` says so; the pending K is frozen meanwhile. The improved mode has no rpm limit: its
advances are bounded by ``improved_max_advance_s`` (the ECU's ``max_advance_s``,
:func:`ceva_ros.core.ecu.preview_bounds`) and what it cannot reach is flagged ``saturated``.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple

from ceva_ros.core.ecu import EcuConfig, EcuOutput
from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig
from ceva_ros.core.sensors import DetectorOutput

FALLBACKS = ('hold', 'open-loop')
TABLE_TOLERANCE = 1e-9


def _late_mean(late_open: Optional[float], late_close: Optional[float]) -> Optional[float]:
    """Return the mean of the latenesses measured (None: none)."""
    values = [v for v in (late_open, late_close) if v is not None]
    return sum(values) / len(values) if values else None


def _late_max(late_open: Optional[float], late_close: Optional[float]) -> Optional[float]:
    """Return the larger of the latenesses measured (None: none)."""
    values = [v for v in (late_open, late_close) if v is not None]
    return max(values) if values else None


#: How ``paper-sensorless`` combines the opening and closing lateness (-E_timing, eq 15) of
#: the measurements since the last update (``sensorless_combine``): ``(open, close) -> x``.
COMBINE: Dict[str, Callable[[Optional[float], Optional[float]], Optional[float]]] = {
    'mean': _late_mean,
    'max': _late_max,
    'open': lambda late_open, late_close: late_open,
    'close': lambda late_open, late_close: late_close,
}


#: The ``degraded`` key that says the inputs had a gap: no measurement now (not a fault).
GAP = 'gap'


@dataclass(frozen=True)
class ControlMode:
    """
    One controller mode: the inputs it needs, whether the rpm limit holds it, its update.

    ``update(controller, b_hat, fresh_open, fresh_close)`` runs at the cycle update (the
    controller's ``_cycle_update``, once per pulse) and sets K and the advances ``k_open`` /
    ``k_close`` of the controller's state; ``fresh_*`` are the measurements since the last
    update (``(lateness, event error, advance of the measured pulse)``, or None). ``needs``: the
    inputs (blocks) it needs (lost or faulty: the controller falls back); ``rpm_limited``: K is
    held at 0 above ``rpm_limit`` (section 3.2).
    """

    name: str
    needs: Tuple[str, ...]
    rpm_limited: bool
    update: Callable
    description: str


def _paper_advances(ctl) -> None:
    """Eq (14) with a_open = a_close = K: both edges advanced by K steps."""
    st = ctl.state
    st.k_open = st.k_close = st.k * ctl.config.advance_per_k_samples


def _open_loop(ctl, b_hat, fresh_open, fresh_close) -> None:
    ctl.state.k = 0
    _paper_advances(ctl)


def _paper_identified(ctl, b_hat, fresh_open, fresh_close) -> None:
    cfg = ctl.config
    if b_hat is not None and math.isfinite(b_hat):
        ctl._paper_update(float(b_hat), cfg.b_table, cfg.b_hysteresis, (fresh_open, fresh_close))
    _paper_advances(ctl)


def _paper_sensorless(ctl, b_hat, fresh_open, fresh_close) -> None:
    cfg = ctl.config
    x = COMBINE[cfg.sensorless_combine](None if fresh_open is None else fresh_open[0],
                                        None if fresh_close is None else fresh_close[0])
    if x is not None:
        ctl._paper_update(x, cfg.e_table_s, cfg.e_hysteresis_s, (fresh_open, fresh_close))
    _paper_advances(ctl)


def _improved(ctl, b_hat, fresh_open, fresh_close) -> None:
    cfg = ctl.config
    st = ctl.state
    lo, hi = -cfg.improved_max_retard_samples, cfg.improved_max_advance_samples
    sat_open = sat_close = False
    if fresh_open is not None:
        st.s_open, sat_open = ctl._integrate(st.s_open, fresh_open, lo, hi)
    if fresh_close is not None:
        st.s_close, sat_close = ctl._integrate(st.s_close, fresh_close, lo, hi)
    if fresh_open is not None or fresh_close is not None:
        st.saturated = sat_open or sat_close
    st.k_open = round_half_up(st.s_open)
    st.k_close = round_half_up(st.s_close)
    st.k = round_half_up(0.5 * (st.k_open + st.k_close))


#: The controller modes (``mode``), by name: the registry the controller takes its mode from.
CONTROL_MODES: Dict[str, ControlMode] = {m.name: m for m in (
    ControlMode('open-loop', (), True, _open_loop, 'K = 0: the desired command as it is'),
    ControlMode('paper-identified', ('damping_identifier',), True, _paper_identified,
                'K from b_hat (eq 10) with Table 2'),
    ControlMode('paper-sensorless', ('open_detector', 'close_detector'), True,
                _paper_sensorless, 'K from the lateness -E_timing (eq 15) with Table 2'),
    ControlMode('improved', ('open_detector', 'close_detector'), False, _improved,
                'separate opening and closing advances, integrators on the event errors'),
)}
MODES = tuple(CONTROL_MODES)
#: The inputs (blocks) each mode needs; lost or faulty, the controller falls back.
NEEDS = {m.name: m.needs for m in CONTROL_MODES.values()}
#: The ECU's default preview L and advance bound (:func:`ceva_ros.core.ecu.preview_bounds`).
_ECU_DEFAULT = EcuConfig()
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__`` (hot path).
_new = tuple.__new__

CONTROLLER_SPECS = spec_table([
    ParamSpec('mode', 'paper-sensorless', '1', 'controller mode', choices=MODES),
    ParamSpec('max_voltage_v', 12.0, 'V', 'servo command voltage when on (section 4.2)',
              low=0.0, low_exclusive=True),
    ParamSpec('sample_time_s', 1e-3, 's', 'sample time Ts (Table 1)',
              low=0.0, low_exclusive=True, read_only=True),
    ParamSpec('lead_samples', _ECU_DEFAULT.lead_samples, '1',
              "ECU preview L (must exceed every advance in samples; the ECU's lead_samples)",
              low=1.0),
    ParamSpec('k_max', 3, '1', 'largest timing compensation factor K (eq 14)', low=0.0),
    ParamSpec('kts_max_s', 6e-3, 's', 'largest advance (K Ts)max of the paper modes (eq 14)',
              low=0.0),
    ParamSpec('advance_per_k_s', 2e-3, 's', 'advance of one step of K (the T_s of eq 14); '
              'Ts gives eq 14 literally, see docs/calibration.md', low=0.0,
              low_exclusive=True),
    ParamSpec('b_table', [40.0, 60.0, 80.0, 100.0], 'N s/m',
              'Table 2 b_hat column: desired value, K=1, K=2, ..., limit', low=0.0),
    ParamSpec('e_table_s', [0.0, 1e-3, 3e-3, 5e-3], 's',
              'Table 2 E_timing column (lateness -E_timing): desired value, K=1, ..., limit',
              low=0.0),
    ParamSpec('b_hysteresis', 2.0, 'N s/m', 'hysteresis of the b_hat mapping', low=0.0),
    ParamSpec('e_hysteresis_s', 0.5e-3, 's', 'hysteresis of the E_timing mapping', low=0.0),
    ParamSpec('confirm_cycles', 1, '1',
              'consecutive updates a new K must be asked for before it is taken', low=1.0),
    ParamSpec('sensorless_combine', 'mean', '1',
              'how paper-sensorless combines opening and closing lateness',
              choices=tuple(COMBINE)),
    ParamSpec('improved_max_advance_s', _ECU_DEFAULT.max_advance_s, 's',
              "largest advance of the improved mode (the ECU's max_advance_s)", low=0.0),
    ParamSpec('improved_max_retard_s', 12e-3, 's', 'largest retard of the improved mode',
              low=0.0),
    ParamSpec('improved_gain', 0.5, '1', 'integral gain of the improved mode (per cycle)',
              low=0.0, high=1.0, low_exclusive=True),
    ParamSpec('rpm_limit', 1000.0, 'rpm',
              'above this engine speed the paper modes hold K at 0 (sec 3.2)',
              low=0.0, low_exclusive=True),
    ParamSpec('elapsed_bias_s', 0.0, 's',
              'known latency of the detection chain, subtracted from each elapsed time'),
    ParamSpec('fallback', 'hold', '1',
              'when an input the mode needs (the detectors: paper-sensorless, improved; the '
              'identifier: paper-identified) is lost or flagged faulty: hold the last K and '
              'advances, or the open-loop schedule (K = 0)', choices=FALLBACKS),
])


def round_half_up(x: float) -> int:
    """Return ``floor(x + 0.5)`` (halves round up, unlike Python's banker's ``round``)."""
    return int(math.floor(x + 0.5))


def table_level(x: float, table: Sequence[float], tol: float = TABLE_TOLERANCE) -> int:
    """Return the number of thresholds ``table[1:]`` reached by ``x`` (``x >= t_i - tol``)."""
    return sum(1 for t in table[1:] if x >= t - tol)


def map_table(x: float, table: Sequence[float], k_prev: int = 0, hysteresis: float = 0.0,
              tol: float = TABLE_TOLERANCE) -> int:
    """
    Map a measured value to the compensation factor K of Table 2, with hysteresis.

    Rising: ``K = #{i >= 1: x >= t_i}`` as soon as that exceeds ``k_prev``. Falling: from
    ``k_prev`` only when ``x < t_k_prev - hysteresis``, to ``#{i >= 1: x >= t_i - hysteresis}``.
    """
    up = table_level(x, table, tol)
    if up >= k_prev:
        return up
    return min(k_prev, sum(1 for t in table[1:] if x >= t - hysteresis - tol))


def _check_table(name: str, table: Sequence[float], hysteresis_name: str,
                 hysteresis: float) -> None:
    if len(table) < 2:
        raise ValueError(f'parameter {name}={list(table)!r}: needs at least 2 entries')
    gaps = [b - a for a, b in zip(table, table[1:])]
    if min(gaps) <= 0.0:
        raise ValueError(f'parameter {name}={list(table)!r} must be strictly increasing')
    if not hysteresis < min(gaps):
        raise ValueError(
            f'parameter {hysteresis_name}={hysteresis!r} must be < the smallest step of '
            f'{name} ({min(gaps):g})')


@dataclass(frozen=True)
class ControllerConfig(SpecConfig):
    """Configuration of the valve timing controller (eqs 13-15, Table 2); see the specs."""

    SPECS = CONTROLLER_SPECS

    mode: str = 'paper-sensorless'
    max_voltage_v: float = 12.0
    sample_time_s: float = 1e-3
    lead_samples: int = _ECU_DEFAULT.lead_samples
    k_max: int = 3
    kts_max_s: float = 6e-3
    advance_per_k_s: float = 2e-3
    b_table: Tuple[float, ...] = (40.0, 60.0, 80.0, 100.0)
    e_table_s: Tuple[float, ...] = (0.0, 1e-3, 3e-3, 5e-3)
    b_hysteresis: float = 2.0
    e_hysteresis_s: float = 0.5e-3
    confirm_cycles: int = 1
    sensorless_combine: str = 'mean'
    improved_max_advance_s: float = _ECU_DEFAULT.max_advance_s
    improved_max_retard_s: float = 12e-3
    improved_gain: float = 0.5
    rpm_limit: float = 1000.0
    elapsed_bias_s: float = 0.0
    fallback: str = 'hold'

    def __post_init__(self):
        """Validate every field with its ParamSpec, then tables and the lead."""
        self.check_fields()
        _check_table('b_table', self.b_table, 'b_hysteresis', self.b_hysteresis)
        _check_table('e_table_s', self.e_table_s, 'e_hysteresis_s', self.e_hysteresis_s)
        if self.advance_per_k_samples < 1:
            raise ValueError(
                f'parameter advance_per_k_s={self.advance_per_k_s!r} out of range: at least '
                f'one sample time ({self.sample_time_s!r} s)')
        if not self.lead_samples > self.k_cap * self.advance_per_k_samples:
            raise ValueError(
                f'parameter lead_samples={self.lead_samples!r} too small: must be > '
                f"the paper modes' largest advance = {self.k_cap * self.advance_per_k_samples}"
                ' samples')
        if not self.lead_samples > self.improved_max_advance_samples:
            raise ValueError(
                f'parameter lead_samples={self.lead_samples!r} too small: must be > '
                f'improved_max_advance_s / sample_time_s = {self.improved_max_advance_samples}')

    @property
    def advance_per_k_samples(self) -> int:
        """Return the advance of one step of K in samples (``round(advance_per_k_s / Ts)``)."""
        return int(math.floor(self.advance_per_k_s / self.sample_time_s + 0.5))

    @property
    def k_cap(self) -> int:
        """Largest K of the paper modes: ``min(k_max, floor((K Ts)max / advance per K))``."""
        return min(self.k_max, int(math.floor(
            self.kts_max_s / (self.advance_per_k_samples * self.sample_time_s) + 1e-9)))

    @property
    def improved_max_advance_samples(self) -> int:
        """Largest advance of the improved mode in samples."""
        return int(math.floor(self.improved_max_advance_s / self.sample_time_s + 1e-9))

    @property
    def improved_max_retard_samples(self) -> int:
        """Largest retard of the improved mode in samples."""
        return int(math.floor(self.improved_max_retard_s / self.sample_time_s + 1e-9))


class ControllerOutput(NamedTuple):
    """
    One sample of the controller.

    (A NamedTuple: immutable, and the same object is returned again while nothing in it changes.)

    ``command_v`` the servo command (0 or ``max_voltage_v``), ``command_on`` its state, ``k`` the
    compensation factor K (eq 14; improved mode: ``q((k_open + k_close) / 2)``), ``k_open`` /
    ``k_close`` the latched advances in samples (negative = retard), ``advance_open_s`` /
    ``advance_close_s`` the same in seconds, ``e_timing_open_s`` / ``e_timing_close_s`` the last
    ``E_timing`` of eq (15) (nan before the first measurement), ``event_error_open_s`` /
    ``event_error_close_s`` the last actual - desired event time (positive = late),
    ``cycle_updated`` True on the sample at which K / the advances were updated, ``rpm_limited``
    the rpm limit holds K = 0, ``saturated`` the desired event is out of reach (the wanted K /
    advance is beyond its bound, or K at its top still leaves the event late),
    ``late`` an advanced edge could not be issued in time (preview too short), ``reason`` a short
    text for the flags ('' when none), ``fallback`` '' or the fallback in force (``hold``,
    ``open-loop``) because an input the mode needs is lost or faulty (``reason`` names it).
    """

    command_v: float
    command_on: bool
    k: int
    k_open: int
    k_close: int
    advance_open_s: float
    advance_close_s: float
    e_timing_open_s: float
    e_timing_close_s: float
    event_error_open_s: float
    event_error_close_s: float
    cycle_updated: bool
    rpm_limited: bool
    saturated: bool
    late: bool
    reason: str
    fallback: str = ''


@dataclass
class PulseRecord:
    """One desired pulse and its advanced (issued) version, all in sample indices."""

    desired_on: int
    desired_open_event: int
    desired_close_event: int
    dt_desired_open_s: float
    dt_desired_close_s: float
    adv_open: int
    adv_close: int
    on_sample: int
    desired_off: Optional[int] = None
    off_sample: Optional[int] = None
    open_measured: bool = False
    close_measured: bool = False


@dataclass
class ControllerState:
    """Snapshot-able controller state."""

    k: int = 0
    k_open: int = 0
    k_close: int = 0
    pending_k: Optional[int] = None
    pending_count: int = 0
    s_open: float = 0.0
    s_close: float = 0.0
    last_preview_sample: Optional[int] = None
    last_preview_on: bool = False
    pulses: List[PulseRecord] = field(default_factory=list)
    open_count: int = 0
    close_count: int = 0
    open_missed: int = 0
    close_missed: int = 0
    e_timing_open_s: float = math.nan
    e_timing_close_s: float = math.nan
    event_error_open_s: float = math.nan
    event_error_close_s: float = math.nan
    fresh_open: Optional[Tuple[float, int, int]] = None
    fresh_close: Optional[Tuple[float, int, int]] = None
    rpm_limited: bool = False
    saturated: bool = False
    late_at_top: bool = False
    late: bool = False
    # the command state, valid for samples cmd_from <= k < cmd_until, and the last output
    cmd_on: bool = False
    cmd_from: int = 0
    cmd_until: int = -1
    out: Optional['ControllerOutput'] = None
    # the detector outputs last looked at (the same object again: nothing new)
    seen_open: Optional[DetectorOutput] = None
    seen_close: Optional[DetectorOutput] = None
    # inputs seen at least once (lost afterwards: None / nan again), the fallback in force
    open_seen: bool = False
    close_seen: bool = False
    b_hat_seen: bool = False
    fallback: str = ''
    fallback_reason: Tuple[str, ...] = ()
    k_saved: Optional[int] = None


class TimingController:
    """
    Valve timing controller of Figure 11 (eqs 13-15, Table 2); see the module docstring.

    ``update(time, period, ecu, detector_open, detector_close, b_hat)`` returns a
    :class:`ControllerOutput` for sample ``k = round(time / period)``; ``period`` must equal
    ``sample_time_s``. ``ecu`` and the detector outputs may be None (nothing received yet).
    """

    def __init__(self, config: Optional[ControllerConfig] = None):
        """Build the controller with K = 0 and the command off."""
        self.config = config if config is not None else ControllerConfig()
        self.state = ControllerState()

    # -- measurements -------------------------------------------------------------------------
    def _measure(self, k: int, out: DetectorOutput, kind: str, discard: bool = False) -> None:
        """
        Take a detector's new measurement or missed event (its counts increased).

        ``discard``: the detector is flagged faulty, the counts are followed but nothing is
        measured. Counts that decrease (the detector restarted) are followed too.
        """
        st = self.state
        if out is None:
            return
        if kind == 'open':
            if out.count < st.open_count or out.missed < st.open_missed:
                st.open_count, st.open_missed = out.count, out.missed  # restarted
                return
            if out.count > st.open_count:
                st.open_count = out.count
                if math.isfinite(out.elapsed_s) and not discard:
                    self._detected(k, out.elapsed_s, True)
            if out.missed > st.open_missed:
                st.open_missed = out.missed
                if not discard:
                    self._missed(k, True)
        else:
            if out.count < st.close_count or out.missed < st.close_missed:
                st.close_count, st.close_missed = out.count, out.missed
                return
            if out.count > st.close_count:
                st.close_count = out.count
                if math.isfinite(out.elapsed_s) and not discard:
                    self._detected(k, out.elapsed_s, False)
            if out.missed > st.close_missed:
                st.close_missed = out.missed
                if not discard:
                    self._missed(k, False)

    def _detected(self, k: int, elapsed_s: float, opening: bool) -> None:
        """Take a new elapsed time (eq 15) for the latest pulse whose edge was issued."""
        st = self.state
        cfg = self.config
        ts = cfg.sample_time_s
        rec = None
        for cand in reversed(st.pulses):
            edge = cand.on_sample if opening else cand.off_sample
            if edge is not None and edge < k:
                rec = cand
                break
        if rec is None or (rec.open_measured if opening else rec.close_measured):
            return
        measured = elapsed_s - cfg.elapsed_bias_s
        if opening:
            rec.open_measured = True
            e_timing = rec.dt_desired_open_s - measured
            error = rec.on_sample + round_half_up(measured / ts) - rec.desired_open_event
            st.e_timing_open_s = e_timing
            st.event_error_open_s = error * ts
            st.fresh_open = (-e_timing, error, rec.adv_open)
        else:
            rec.close_measured = True
            e_timing = rec.dt_desired_close_s - measured
            error = rec.off_sample + round_half_up(measured / ts) - rec.desired_close_event
            st.e_timing_close_s = e_timing
            st.event_error_close_s = error * ts
            st.fresh_close = (-e_timing, error, rec.adv_close)

    def _missed(self, k: int, opening: bool) -> None:
        """
        Take the lower bound of a missed event as its measurement.

        Opening: the latest pulse whose falling edge was issued (the valve was not fully open
        before it); closing: the pulse before the latest one whose rising edge was issued (the
        valve was not seated before it). Bound = that opposite edge + 1 sample.
        """
        st = self.state
        ts = self.config.sample_time_s
        pulses = st.pulses
        for i in range(len(pulses) - 1, -1, -1):
            rec = pulses[i]
            if opening:
                if rec.off_sample is None or rec.off_sample >= k:
                    continue
                if rec.open_measured:
                    return
                rec.open_measured = True
                error = rec.off_sample + 1 - rec.desired_open_event
                late = (rec.off_sample + 1 - rec.on_sample) * ts - rec.dt_desired_open_s
                st.event_error_open_s = error * ts
                st.e_timing_open_s = -late
                st.fresh_open = (late, error, rec.adv_open)
                return
            if i == 0 or pulses[i].on_sample >= k:
                continue
            prev = pulses[i - 1]
            if prev.close_measured or prev.off_sample is None:
                return
            prev.close_measured = True
            error = rec.on_sample + 1 - prev.desired_close_event
            late = (rec.on_sample + 1 - prev.off_sample) * ts - prev.dt_desired_close_s
            st.event_error_close_s = error * ts
            st.e_timing_close_s = -late
            st.fresh_close = (late, error, prev.adv_close)
            return

    # -- per-cycle update -----------------------------------------------------------------------
    def _confirm(self, wanted: int) -> None:
        st = self.state
        if wanted == st.k:
            st.pending_k, st.pending_count = None, 0
            return
        if wanted == st.pending_k:
            st.pending_count += 1
        else:
            st.pending_k, st.pending_count = wanted, 1
        if st.pending_count >= self.config.confirm_cycles:
            st.k = wanted
            st.pending_k, st.pending_count = None, 0

    def _paper_update(self, x: float, table: Sequence[float], hysteresis: float,
                      fresh: Sequence[Optional[Tuple[float, int, int]]] = ()) -> None:
        """
        Map ``x`` to K with ``table`` (Table 2) and set ``saturated``.

        Saturated: the table asks for more than the cap, or K is at its top (the limit row or
        the cap) and a pulse that already ran with the top advance was still late by more than
        Table 2's first threshold ``e_table_s[1]`` (the smallest timing error the paper acts
        on), as the detectors measured it: the desired event is out of reach.
        """
        st = self.state
        cfg = self.config
        cap = cfg.k_cap
        wanted = map_table(x, table, st.k, hysteresis)
        self._confirm(min(wanted, cap))
        top = min(len(table) - 1, cap)
        top_adv = top * cfg.advance_per_k_samples
        threshold = cfg.e_table_s[1] + 1e-9
        measured = [f for f in fresh if f is not None and f[2] == top_adv]
        if st.k != top:
            st.late_at_top = False
        elif measured:  # without a new measurement at the top advance the verdict stands
            st.late_at_top = any(f[1] * cfg.sample_time_s > threshold for f in measured)
        st.saturated = wanted > cap or st.late_at_top

    def _integrate(self, s: float, fresh: Tuple[float, int, int], lo: int,
                   hi: int) -> Tuple[float, bool]:
        _, error, adv_pulse = fresh
        a_now = round_half_up(s)
        raw = s + self.config.improved_gain * (error + adv_pulse - a_now)
        if raw > hi:
            return float(hi), True
        if raw < lo:
            return float(lo), True
        return raw, False

    def _cycle_update(self, rpm: float, b_hat: float) -> None:
        st = self.state
        cfg = self.config
        fresh_open, fresh_close = st.fresh_open, st.fresh_close
        st.fresh_open = st.fresh_close = None
        mode = CONTROL_MODES[cfg.mode]
        if rpm > cfg.rpm_limit and mode.rpm_limited:
            st.rpm_limited = True
            st.saturated = False
            st.k = st.k_open = st.k_close = 0
            return
        st.rpm_limited = False
        if st.fallback:
            # an input the mode needs is lost or faulty: no update from what it gave
            if st.fallback == 'open-loop':
                if st.k_saved is None:
                    st.k_saved = st.k
                st.k = st.k_open = st.k_close = 0
            return
        if st.k_saved is not None:
            st.k, st.k_saved = st.k_saved, None
        mode.update(self, b_hat, fresh_open, fresh_close)

    # -- sample -------------------------------------------------------------------------------
    def _inputs_bad(self, detector_open, detector_close, b_hat,
                    degraded: Optional[Mapping[str, str]]) -> Dict[str, str]:
        """Return the inputs lost (None / nan once seen) or flagged faulty, with reasons."""
        st = self.state
        bad = dict(degraded) if degraded else {}
        if detector_open is None and st.open_seen:
            bad.setdefault('open_detector', 'open detector state lost')
        if detector_close is None and st.close_seen:
            bad.setdefault('close_detector', 'close detector state lost')
        if st.b_hat_seen and b_hat != b_hat:
            bad.setdefault('damping_identifier', 'b_hat lost')
        return bad

    def update(self, time: float, period: float, ecu: Optional[EcuOutput] = None,
               detector_open: Optional[DetectorOutput] = None,
               detector_close: Optional[DetectorOutput] = None,
               b_hat: float = math.nan,
               degraded: Optional[Mapping[str, str]] = None) -> ControllerOutput:
        """
        Advance one sample; see the class and module docstrings for the rules.

        ``degraded`` maps controller inputs (``open_detector``, ``close_detector``,
        ``damping_identifier``) that a monitor flags faulty to a reason, and :data:`GAP` to
        why the inputs had a gap (lost or skipped samples: the measurements that complete now
        are discarded, K and the advances stay, and nothing falls back)
        (:func:`ceva_ros.core.monitors.controller_degradation`); an input that was seen and is
        None (nan for ``b_hat``) again is lost. A faulty detector's measurements are
        discarded; while an input the mode needs is lost or faulty, the controller falls back
        (``fallback``: hold K and the advances, or K = 0) from its next cycle update and says so.
        """
        cfg = self.config
        if period != cfg.sample_time_s and not abs(period - cfg.sample_time_s) <= \
                1e-9 * cfg.sample_time_s:
            raise ValueError(
                f'parameter period={period!r} must equal sample_time_s={cfg.sample_time_s!r}')
        k = round(time / period)
        st = self.state
        dirty = False
        bad = None
        if degraded is None and detector_open is not None and detector_close is not None \
                and b_hat == b_hat:
            # every input there, nothing flagged (the hot path)
            if st.fallback or not st.b_hat_seen:
                st.b_hat_seen = True
                if st.fallback:
                    st.fallback, st.fallback_reason = '', ()
                    dirty = True
        else:
            if degraded or (detector_open is None and st.open_seen) or \
                    (detector_close is None and st.close_seen) or \
                    (st.b_hat_seen and b_hat != b_hat):
                bad = self._inputs_bad(detector_open, detector_close, b_hat, degraded)
            if not st.b_hat_seen and b_hat == b_hat:
                st.b_hat_seen = True
            needed = tuple(n for n in CONTROL_MODES[cfg.mode].needs if n in bad) \
                if bad else ()
            fallback = cfg.fallback if needed else ''
            if fallback != st.fallback or (needed and st.fallback_reason != needed):
                st.fallback = fallback
                st.fallback_reason = needed
                dirty = True
        d = detector_open
        if d is not st.seen_open:  # a detector returns the same object while nothing changes
            st.seen_open = d
            if d is not None:
                st.open_seen = True
                if d.count != st.open_count or d.missed != st.open_missed:
                    self._measure(k, d, 'open', bad is not None and (
                        'open_detector' in bad or GAP in bad))
                    dirty = True
        d = detector_close
        if d is not st.seen_close:
            st.seen_close = d
            if d is not None:
                st.close_seen = True
                if d.count != st.close_count or d.missed != st.close_missed:
                    self._measure(k, d, 'close', bad is not None and (
                        'close_detector' in bad or GAP in bad))
                    dirty = True
        updated = False
        if ecu is None and st.last_preview_sample is not None and st.last_preview_on is not None:
            # the schedule is lost (the ECU stopped, or its wire): safe state, the valve closes.
            # A pulse on now ends at this sample (the command is 0 V from this sample on),
            # pulses not yet issued are dropped; a preview that comes back starts from its next
            # rising edge.
            kept = []
            for r in st.pulses:
                if r.on_sample >= k:
                    continue
                if r.off_sample is None or r.off_sample > k:
                    r.desired_off = r.desired_off if r.desired_off is not None else k
                    r.off_sample = k
                kept.append(r)
            st.pulses[:] = kept
            st.last_preview_on = None  # the next preview's 'on' is not an edge of the old one
            st.cmd_until = -1
            dirty = True
        if ecu is not None and (st.last_preview_sample is None
                                or ecu.preview_sample > st.last_preview_sample):
            p = ecu.preview_sample
            on = bool(ecu.preview_on)
            last_on = st.last_preview_on
            if last_on is None:
                pass  # back after a loss: wait for the next rising edge of the preview
            elif on and not last_on:
                self._cycle_update(ecu.rpm, b_hat)
                updated = dirty = True
                # the desired edge: the schedule's, when previews were missed (dropped) since
                edge = p
                oc = ecu.desired_open_cmd_sample
                last_p = st.last_preview_sample
                if last_p is not None and last_p < oc < p:
                    edge = oc
                target = edge - st.k_open
                st.late = target < k
                ts = cfg.sample_time_s
                st.pulses.append(PulseRecord(
                    desired_on=edge,
                    desired_open_event=ecu.desired_open_event_sample,
                    desired_close_event=ecu.desired_close_event_sample,
                    dt_desired_open_s=(ecu.desired_open_event_sample
                                       - ecu.desired_open_cmd_sample) * ts,
                    dt_desired_close_s=(ecu.desired_close_event_sample
                                        - ecu.desired_close_cmd_sample) * ts,
                    adv_open=st.k_open, adv_close=st.k_close, on_sample=max(target, k)))
                del st.pulses[:-4]
                st.cmd_until = -1
            elif last_on and not on and st.pulses:
                rec = st.pulses[-1]
                if rec.desired_off is None:
                    edge = p
                    cc = ecu.desired_close_cmd_sample
                    last_p = st.last_preview_sample
                    if last_p is not None and last_p < cc < p and \
                            ecu.desired_open_cmd_sample == rec.desired_on:
                        edge = cc
                    target = edge - rec.adv_close
                    st.late = st.late or target < k
                    rec.desired_off = edge
                    rec.off_sample = max(target, k, rec.on_sample + 1)
                    st.cmd_until = -1
                    dirty = True
            st.last_preview_sample = p
            st.last_preview_on = on
        if not st.cmd_from <= k < st.cmd_until:
            self._command_state(k)
        command_on = st.cmd_on
        out = st.out
        if (not dirty and out is not None and out.command_on == command_on
                and not out.cycle_updated):
            return out
        reasons = []
        if st.rpm_limited:
            reasons.append(f'rpm above limit {cfg.rpm_limit:g}: K held at 0')
        if st.saturated:
            reasons.append('advance saturated: desired event out of reach')
        if st.late:
            reasons.append('preview too short: advanced edge issued late')
        if st.fallback:
            what = ('K and advances held' if st.fallback == 'hold'
                    else 'open-loop schedule (K = 0)')
            why = '; '.join(f'{n}: {bad[n]}' for n in st.fallback_reason)
            reasons.append(f'fallback {st.fallback}, {what}: {why}')
        ts = cfg.sample_time_s
        out = _new(ControllerOutput, (
            cfg.max_voltage_v if command_on else 0.0, command_on, st.k, st.k_open, st.k_close,
            st.k_open * ts, st.k_close * ts, st.e_timing_open_s, st.e_timing_close_s,
            st.event_error_open_s, st.event_error_close_s, updated, st.rpm_limited,
            st.saturated, st.late, '; '.join(reasons), st.fallback))
        st.out = out
        return out

    def _command_state(self, k: int) -> None:
        """Command state at ``k`` (on inside an issued pulse) and the samples it holds for."""
        st = self.state
        on = False
        until = 1 << 62
        for r in st.pulses:
            a, b = r.on_sample, r.off_sample
            if a <= k and (b is None or k < b):
                on = True
            if k < a < until:
                until = a
            if b is not None and k < b < until:
                until = b
        st.cmd_on, st.cmd_from, st.cmd_until = on, k, until
