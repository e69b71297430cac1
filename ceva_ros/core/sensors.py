"""
Sensors of the bench: the laser position sensor (Table 1) and the open / close detectors.

* :class:`LaserSensor` - the Micro-Epsilon OptoNCDT 1700 CCD laser sensor of Table 1 that measures
  the valve lift ``x_m`` for the damping identifier (eqs 6-12). Ideal by default (measured lift =
  true lift); optional quantisation (``resolution_m``), Gaussian noise (``noise_std_m``, from a
  seeded numpy ``Generator``, so runs are repeatable) and range clip ``[0, range_max_m]``.
  Typical data sheet values for the ILD1700-10: 10 mm range, 0.5 um resolution.
* :class:`EventDetector` - the cheap "opening and closing time detectors" of Figure 11: an on/off
  contact near full lift (``kind='open'``) or near the seat (``kind='close'``), sampled at ``Ts``.
  It measures the elapsed time ``Delta t_measured`` of eq (15) from its command edge to its
  detected contact edge, with a resolution of one sample.

Sample convention: ``time = k * Ts``; sample indices are ``k = round(time / period)``. The
detector's command edge is the first sample at which it sees the new command state, and its
detected edge is the first sample of a run of ``debounce_samples`` consecutive samples meeting the
contact condition; ``elapsed_s = (detected edge - command edge) * Ts``. Wire delays between blocks
are the caller's business: both inputs of a detector should carry the same delay, so that the
elapsed time does not depend on it.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional

from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig
import numpy as np


#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__`` (hot path).
_new = tuple.__new__


def sample_index(time: float, period: float) -> int:
    """Return the integer sample index ``k = round(time / period)`` of a sample time."""
    if not period > 0.0:
        raise ValueError(f'parameter period={period!r} out of range: allowed (0, inf) s')
    return round(time / period)


def is_command_on(command_v: float, max_voltage_v: float = 12.0) -> bool:
    """Return the servo command state: on when the command voltage is above half scale."""
    return command_v > 0.5 * max_voltage_v


LASER_SPECS = spec_table([
    ParamSpec('resolution_m', 0.0, 'm',
              'quantisation step of the measured lift x_m (0 = ideal)', low=0.0),
    ParamSpec('noise_std_m', 0.0, 'm',
              'standard deviation of the Gaussian measurement noise (0 = none)', low=0.0),
    ParamSpec('seed', 0, '1', 'seed of the noise generator (numpy default_rng)', low=0.0),
    ParamSpec('clip', False, '1', 'clip the measured lift to [0, range_max_m]'),
    ParamSpec('range_max_m', 10e-3, 'm', 'measuring range of the sensor (OptoNCDT 1700-10)',
              low=0.0, low_exclusive=True),
])


@dataclass(frozen=True)
class LaserConfig(SpecConfig):
    """Configuration of the laser position sensor (Table 1); see :data:`LASER_SPECS`."""

    SPECS = LASER_SPECS

    resolution_m: float = 0.0
    noise_std_m: float = 0.0
    seed: int = 0
    clip: bool = False
    range_max_m: float = 10e-3

    def __post_init__(self):
        """Validate every field with its ParamSpec."""
        self.check_fields()


@dataclass
class LaserState:
    """Snapshot-able state of the laser sensor: noise generator, last output, sample count."""

    rng: np.random.Generator
    last_measured_m: float = math.nan
    samples: int = 0


class LaserSensor:
    """
    Laser position sensor of Table 1: true lift -> measured lift ``x_m``.

    ``x_m = clip(quantise(x + n))`` with ``n ~ N(0, noise_std_m^2)`` (no draw when the standard
    deviation is 0), ``quantise(v) = round(v / resolution_m) * resolution_m`` (identity when the
    resolution is 0) and the clip applied only when ``clip`` is set.
    """

    def __init__(self, config: Optional[LaserConfig] = None):
        """Build the sensor; the noise generator is seeded from ``config.seed``."""
        self.config = config if config is not None else LaserConfig()
        self.state = LaserState(rng=np.random.default_rng(self.config.seed))
        cfg = self.config
        self._ideal = not (cfg.noise_std_m > 0.0 or cfg.resolution_m > 0.0 or cfg.clip)

    def update(self, time: float, period: float, lift_m: float) -> float:
        """Return the measured lift (m) for the true lift ``lift_m`` at ``time``."""
        if not period > 0.0:
            sample_index(time, period)  # raises, naming the period
        value = float(lift_m)
        if self._ideal:
            st = self.state
            st.last_measured_m = value
            st.samples += 1
            return value
        cfg = self.config
        if cfg.noise_std_m > 0.0:
            value += float(self.state.rng.normal(0.0, cfg.noise_std_m))
        if cfg.resolution_m > 0.0:
            value = round(value / cfg.resolution_m) * cfg.resolution_m
        if cfg.clip:
            value = min(max(value, 0.0), cfg.range_max_m)
        self.state.last_measured_m = value
        self.state.samples += 1
        return value


DETECTOR_SPECS = spec_table([
    ParamSpec('kind', 'open', '1', 'open: contact near full lift; close: contact near the seat',
              choices=('open', 'close')),
    ParamSpec('max_lift_m', 7.1e-3, 'm', 'full valve lift (Table 1)',
              low=0.0, low_exclusive=True),
    ParamSpec('open_threshold_m', 0.1e-3, 'm',
              'open contact made when lift >= max_lift_m - open_threshold_m',
              low=0.0, low_exclusive=True),
    ParamSpec('close_threshold_m', 0.05e-3, 'm',
              'close contact made when lift <= close_threshold_m', low=0.0, low_exclusive=True),
    ParamSpec('debounce_samples', 1, '1',
              'consecutive samples the contact condition must hold (1 = first sample)', low=1.0),
])


@dataclass(frozen=True)
class DetectorConfig(SpecConfig):
    """
    Configuration of an open / close detector (Figure 11); see :data:`DETECTOR_SPECS`.

    Only the threshold of the detector's ``kind`` is used: ``open_threshold_m`` for an open
    detector, ``close_threshold_m`` for a close detector.
    """

    SPECS = DETECTOR_SPECS

    kind: str = 'open'
    max_lift_m: float = 7.1e-3
    open_threshold_m: float = 0.1e-3
    close_threshold_m: float = 0.05e-3
    debounce_samples: int = 1

    def __post_init__(self):
        """Validate every field with its ParamSpec, then the thresholds against the lift."""
        self.check_fields()
        if not self.open_threshold_m < self.max_lift_m:
            raise ValueError(
                f'parameter open_threshold_m={self.open_threshold_m!r} must be < '
                f'max_lift_m={self.max_lift_m!r}')
        if not self.close_threshold_m < self.max_lift_m:
            raise ValueError(
                f'parameter close_threshold_m={self.close_threshold_m!r} must be < '
                f'max_lift_m={self.max_lift_m!r}')


class DetectorOutput(NamedTuple):
    """
    One sample of a detector.

    ``contact`` the debounced contact state (condition held for ``debounce_samples`` samples),
    ``event`` True on the sample at which an elapsed-time measurement completes, ``elapsed_s``
    the last measured ``Delta t_measured`` of eq (15) (nan before the first), ``count`` the number
    of measurements so far, ``missed`` the number of command edges that got no detection before
    the next opposite command edge. (A NamedTuple: immutable and cheap to build at 1 kHz; a
    detector returns the same object again while nothing changes.)
    """

    contact: bool
    event: bool
    elapsed_s: float
    count: int
    missed: int


@dataclass
class DetectorState:
    """Snapshot-able detector state (sample indices are ``round(time / Ts)``)."""

    prev_command_on: bool = False
    edge_sample: Optional[int] = None
    armed: bool = False
    run_start: Optional[int] = None
    run_len: int = 0
    elapsed_s: float = math.nan
    count: int = 0
    missed: int = 0


class EventDetector:
    """
    Opening or closing time detector of Figure 11 (``Delta t_measured`` of eq 15).

    Per sample: contact condition ``lift >= max_lift_m - open_threshold_m`` (open) or
    ``lift <= close_threshold_m`` (close) on the TRUE lift (the contacts sense the real valve).
    The command edge is the rising edge of ``command_on`` for an open detector and the falling
    edge for a close detector; it arms the detector. While armed, the first run of
    ``debounce_samples`` consecutive contact samples that starts at or after the command edge
    completes a measurement: ``elapsed_s = (run start - command edge) * Ts``, ``count += 1``,
    ``event = True`` on the completing sample; further detections are ignored until the next
    command edge. An armed detector that sees the opposite command edge counts a ``missed``
    measurement and disarms (``elapsed_s`` keeps its last value).
    """

    def __init__(self, config: Optional[DetectorConfig] = None):
        """Build the detector in the rest state (command off, no measurement)."""
        self.config = config if config is not None else DetectorConfig()
        self.state = DetectorState()
        cfg = self.config
        self._open = cfg.kind == 'open'
        self._level = (cfg.max_lift_m - cfg.open_threshold_m if self._open
                       else cfg.close_threshold_m)
        self._last: Optional[DetectorOutput] = None
        self._debounce = cfg.debounce_samples

    def condition(self, lift_m: float) -> bool:
        """Return the raw (not debounced) contact condition for a lift."""
        if self._open:
            return lift_m >= self._level
        return lift_m <= self._level

    def update_contact(self, time: float, period: float, contact_raw: bool,
                       command_on: bool) -> DetectorOutput:
        """
        Advance one sample with a raw contact state instead of the lift (fault injection).

        ``contact_raw`` replaces the contact condition of :meth:`condition` (a faulty switch:
        :meth:`ceva_ros.core.faults.FaultSet.contact`); debouncing and the elapsed-time
        measurement of eq (15) are those of :meth:`update`, which this equals for
        ``contact_raw = condition(lift_m)``.
        """
        return self.update(time, period, 1.0 if contact_raw else -1.0, command_on,
                           _raw=bool(contact_raw))

    def update(self, time: float, period: float, lift_m: float,
               command_on: bool, _raw: Optional[bool] = None) -> DetectorOutput:
        """Advance one sample with the true lift and the servo command state."""
        if not period > 0.0:
            sample_index(time, period)  # raises, naming the period
        st = self.state
        command_on = bool(command_on)
        changed = command_on != st.prev_command_on
        if changed:
            st.prev_command_on = command_on
            own_edge = command_on == self._open  # rising for open, falling for close
            if not own_edge and st.armed:
                st.missed += 1
                st.armed = False
            if own_edge:
                st.edge_sample = round(time / period)
                st.armed = True
        if (((lift_m >= self._level) if self._open else (lift_m <= self._level)) if _raw is None
                else _raw):
            if st.run_len == 0:
                st.run_start = round(time / period)
            st.run_len += 1
        elif st.run_len:
            st.run_len = 0
            st.run_start = None
        contact = st.run_len >= self._debounce
        event = False
        if st.armed and contact and st.run_start >= st.edge_sample:
            st.elapsed_s = (st.run_start - st.edge_sample) * period
            st.count += 1
            st.armed = False
            event = True
        last = self._last
        if (not changed and not event and last is not None and last.contact == contact
                and not last.event and last.count == st.count and last.missed == st.missed):
            return last
        out = _new(DetectorOutput, (contact, event, st.elapsed_s, st.count, st.missed))
        self._last = out
        return out
