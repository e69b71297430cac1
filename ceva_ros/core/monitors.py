"""
Fault monitors: detect and name sensor and wire faults from what the bench's blocks see.

Two classes, called once per sample with that sample's inputs; each returns its active faults
as a mapping ``name -> text`` (the same object while nothing changes). A fault is raised on
evidence and cleared when the evidence has stopped for ``clear_edges`` command edges or
``clear_samples`` samples (nothing is latched); :attr:`log` lists every raise and clear.

* :class:`WireMonitor`, one per input wire of a block: from the sample indices (stamps) of the
  messages that arrived for each tick it names ``<wire>_dropped`` (a stamp that never came
  while a newer one did), ``<wire>_delayed`` (a stamp older than ``k - 1 - tolerance``),
  ``<wire>_duplicated`` (a stamp that came twice) and ``<wire>_lost`` (nothing for
  ``timeout_samples``; cleared by the next arrival).
* :class:`SensorMonitor`, in the block that sees the laser lift ``x_m`` (Table 1's sensor, the
  identifier's input of eqs 6-12), both detectors' contacts (Figure 11, eq 15's
  ``Delta t_measured``) and the servo command (eq 13): the timing controller. It aligns the three
  by the lift sample they reflect (a detector output stamped ``s`` reflects the lift of
  ``s - detector_lag_samples``, the laser and the command of their own stamp) and uses that the
  valve rests only on its two stops (seat: lift 0, full lift 7.1 mm) and moves between them at
  0.3-1.8 m/s (docs/calibration.md), and that three sensors of its position agree:

  - laser: ``laser_dropout`` (a NaN sample), ``laser_held`` (a value repeated exactly in
    mid-stroke, ``mid_low_m`` .. ``mid_high_m``, where the valve never rests),
    ``laser_stuck`` (the value frozen while a detector saw the valve arrive at a stop the laser
    value is not at), ``laser_resolution`` (the values of a stroke on a grid coarser than
    ``laser_resolution_limit_m``: the float gcd of their differences), and in rest windows
    (``window_samples`` samples while both detectors and the command say the valve rests on a
    stop, after ``settle_samples``): ``laser_noise`` (rms above ``laser_noise_limit_m``),
    ``laser_bias`` (the seat reads off zero by more than ``laser_level_tol_m``), ``laser_gain``
    (the seat reads right, full lift does not);
  - detectors (``open_detector_*``, ``close_detector_*``), while the laser is healthy:
    ``_delay`` (two contact edges in a row later than the laser's crossing of the same
    threshold by more than ``timing_tol_samples``), ``_missed_edge`` (no contact
    ``missed_samples`` after the laser arrived at that stop, or by the stroke's end),
    ``_stuck_open`` (``stuck_open_strokes`` such strokes in a row, or the contact lost for
    ``missed_samples`` while the valve rests on its stop), ``_stuck_closed`` (both contacts at
    once, the laser at the other stop; or the contact kept while the laser saw the valve
    leave), ``_chatter`` (a second unexpected contact edge in a stroke while the laser shows
    the valve steady on that side of the threshold).

  - the valve itself: ``valve_no_response`` (a whole stroke without motion, the laser and both
    contacts agree: a stuck spool, an actuator or hydraulic fault, not a sensor's).

  A stroke with samples the host did not run (no command of its own for them: a real-time
  clock that skipped samples, so the plant skipped them as well) is not judged at its end.

  A laser fault suspends the detector checks (they use the laser) and a detector fault the rest
  windows (they use the detectors): one fault at a time is named, the first seen.

:func:`controller_degradation` maps active faults to the timing controller inputs they make
unusable (its fallback of :mod:`ceva_ros.core.controller`).
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig

_POS = {'low': 0.0, 'low_exclusive': True}

MONITOR_SPECS = spec_table([
    ParamSpec('max_lift_m', 7.1e-3, 'm', 'full valve lift (Table 1), the upper stop', **_POS),
    ParamSpec('open_threshold_m', 0.1e-3, 'm', "the open detector's threshold below full lift",
              **_POS),
    ParamSpec('close_threshold_m', 0.05e-3, 'm', "the close detector's threshold above the seat",
              **_POS),
    ParamSpec('detector_lag_samples', 1, '1', 'a detector output stamped s reflects the lift of '
              'sample s - lag (its valve_state input wire)', low=0.0, high=100.0),
    ParamSpec('laser_noise_limit_m', 2e-6, 'm', 'rms of the laser at rest above this is noise '
              '(the healthy sensor: 0.5 um resolution)', **_POS),
    ParamSpec('laser_level_tol_m', 20e-6, 'm', 'laser at rest on a stop: allowed deviation of its '
              'mean from 0 / full lift', **_POS),
    ParamSpec('laser_resolution_limit_m', 10e-6, 'm',
              'laser values on a grid coarser than this are a resolution fault', **_POS),
    ParamSpec('mid_low_m', 0.5e-3, 'm', 'mid-stroke band, low end: an exactly repeated laser '
              'value inside the band is a held sample', **_POS),
    ParamSpec('mid_high_m', 6.5e-3, 'm', 'mid-stroke band, high end', **_POS),
    ParamSpec('timing_tol_samples', 1, '1', 'allowed lag of a contact edge behind the laser '
              'crossing of the same threshold (a lag up to missed_samples is a delay)', low=0.0,
              high=100.0),
    ParamSpec('settle_samples', 3, '1', 'samples of contact before the valve counts as resting',
              low=1.0, high=1000.0),
    ParamSpec('window_samples', 8, '1', 'samples of a rest window (laser noise and level)',
              low=3.0, high=10000.0),
    ParamSpec('missed_samples', 10, '1', 'a contact missing this many samples after the laser '
              'arrived at its stop is a missed edge (a later one: a delay)', low=1.0,
              high=10000.0),
    ParamSpec('stuck_open_strokes', 2, '1',
              'strokes in a row without contact named stuck open', low=1.0, high=1000.0),
    ParamSpec('clear_edges', 4, '1', 'a fault clears after this many command edges without '
              'evidence (two engine cycles)', low=1.0, high=1e6),
    ParamSpec('clear_samples', 1000, '1', '... or after this many samples without evidence',
              low=1.0, high=1e9),
    ParamSpec('max_wait_samples', 3, '1', 'a lift sample is judged without an input that is '
              'this many samples behind the others (lost, dropped)', low=0.0, high=1000.0),
])

WIRE_MONITOR_SPECS = spec_table([
    ParamSpec('timeout_samples', 20, '1', 'lost when nothing arrived for this many samples '
              '(input_timeout_s / Ts)', low=1.0, high=1e9),
    ParamSpec('tolerance_samples', 0, '1', 'a message stamped older than k - 1 - tolerance is '
              'late (real time: the jitter allowed)', low=0.0, high=1e6),
    ParamSpec('clear_samples', 250, '1', 'dropped / delayed / duplicated clear after this many '
              'samples without evidence (two engine cycles at 1000 rpm)', low=1.0, high=1e9),
    ParamSpec('reorder_samples', 8, '1', 'a missing stamp is dropped once a newer one came this '
              'many samples ago (late ones count as delayed)', low=0.0, high=1e6),
])


@dataclass(frozen=True)
class MonitorConfig(SpecConfig):
    """Configuration of the :class:`SensorMonitor`; see :data:`MONITOR_SPECS`."""

    SPECS = MONITOR_SPECS

    max_lift_m: float = 7.1e-3
    open_threshold_m: float = 0.1e-3
    close_threshold_m: float = 0.05e-3
    detector_lag_samples: int = 1
    laser_noise_limit_m: float = 2e-6
    laser_level_tol_m: float = 20e-6
    laser_resolution_limit_m: float = 10e-6
    mid_low_m: float = 0.5e-3
    mid_high_m: float = 6.5e-3
    timing_tol_samples: int = 1
    settle_samples: int = 3
    window_samples: int = 8
    missed_samples: int = 10
    stuck_open_strokes: int = 2
    clear_edges: int = 4
    clear_samples: int = 1000
    max_wait_samples: int = 3

    def __post_init__(self):
        """Validate every field with its ParamSpec, then the band against the thresholds."""
        self.check_fields()
        if not self.close_threshold_m < self.mid_low_m < self.mid_high_m < \
                self.max_lift_m - self.open_threshold_m:
            raise ValueError(
                f'parameter mid_low_m={self.mid_low_m!r} / mid_high_m={self.mid_high_m!r}: '
                'need close_threshold_m < mid_low_m < mid_high_m < max_lift_m - '
                'open_threshold_m')


@dataclass(frozen=True)
class WireMonitorConfig(SpecConfig):
    """Configuration of a :class:`WireMonitor`; see :data:`WIRE_MONITOR_SPECS`."""

    SPECS = WIRE_MONITOR_SPECS

    timeout_samples: int = 20
    tolerance_samples: int = 0
    clear_samples: int = 250
    reorder_samples: int = 8

    def __post_init__(self):
        """Validate every field with its ParamSpec."""
        self.check_fields()


class Findings:
    """
    Active faults by name: raised on evidence, cleared when the evidence stops.

    ``evidence(name, text, k, edges)`` raises (or refreshes) a fault at sample ``k`` after
    ``edges`` command edges; :meth:`expire` clears those whose last evidence is ``clear_edges``
    edges or ``clear_samples`` samples old. :meth:`view` is the mapping name -> text (the same
    object while nothing changes); :attr:`log` holds ``(k, name, 'raised' | 'cleared', text)``.
    """

    def __init__(self, clear_edges: Optional[int], clear_samples: int):
        self.clear_edges = clear_edges
        self.clear_samples = clear_samples
        self.items: Dict[str, List[Any]] = {}
        self.log: List[Tuple[int, str, str, str]] = []
        self._view: Dict[str, str] = {}
        self._changed = False

    def evidence(self, name: str, text: str, k: int, edges: int = 0) -> None:
        """Raise ``name`` (or refresh its evidence) at sample ``k``."""
        it = self.items.get(name)
        if it is None:
            self.items[name] = [text, k, edges]
            self.log.append((k, name, 'raised', text))
            self._changed = True
        else:
            it[1] = k
            it[2] = edges
            if it[0] != text:
                it[0] = text
                self._changed = True

    def clear(self, name: str, k: int) -> None:
        """Clear ``name`` now (its cause is gone)."""
        it = self.items.pop(name, None)
        if it is not None:
            self.log.append((k, name, 'cleared', it[0]))
            self._changed = True

    def expire(self, k: int, edges: int = 0, keep: Sequence[str] = ()) -> None:
        """Clear every fault whose evidence stopped long enough ago (except ``keep``)."""
        if not self.items:
            return
        ce, cs = self.clear_edges, self.clear_samples
        for name in [n for n, it in self.items.items() if n not in keep and (
                k - it[1] >= cs or (ce is not None and edges - it[2] >= ce))]:
            self.clear(name, k)

    def active(self, prefix: str = '') -> bool:
        """Return True when a fault whose name starts with ``prefix`` is active."""
        items = self.items
        if not items or not prefix:
            return bool(items)
        return any(n.startswith(prefix) for n in items)

    def view(self) -> Dict[str, str]:
        """Return the active faults, name -> text."""
        if self._changed:
            self._view = {n: it[0] for n, it in sorted(self.items.items())}
            self._changed = False
        return self._view


class WireMonitor:
    """
    Gaps, delays, duplicates and loss of one input wire, from the stamps that arrive.

    ``update(k, stamps)`` at tick ``k`` with the sample indices of the messages of this wire
    that arrived for this tick (accepted or refused as not newer: duplicates must be passed
    too); the one-sample wire of docs/architecture.md delivers exactly ``[k - 1]``. Returns the
    active faults ``{name: text}`` with names ``<wire>_dropped``, ``_delayed``, ``_duplicated``,
    ``_lost``. A gap longer than ``timeout_samples`` is a loss, not drops.
    """

    def __init__(self, wire: str, config: Optional[WireMonitorConfig] = None):
        self.wire = wire
        self.config = config if config is not None else WireMonitorConfig()
        self.findings = Findings(None, self.config.clear_samples)
        self.log = self.findings.log
        self.newest: Optional[int] = None
        self.last_arrival: Optional[int] = None
        self.missing: Dict[int, int] = {}
        self.recent: deque = deque(maxlen=64)
        self._recent_set = set()
        self.dropped = self.delayed = self.duplicated = 0
        self._names = tuple(f'{wire}_{s}' for s in ('dropped', 'delayed', 'duplicated', 'lost'))

    def update(self, k: int, stamps: Sequence[int] = ()) -> Dict[str, str]:
        """Take the stamps that arrived for tick ``k``; return the active faults."""
        cfg = self.config
        f = self.findings
        n_drop, n_delay, n_dup, n_lost = self._names
        tol = cfg.tolerance_samples
        for s in stamps:
            s = int(s)
            if s in self._recent_set:
                self.duplicated += 1
                f.evidence(n_dup, f'message of sample {s} received twice', k)
                continue
            if len(self.recent) == self.recent.maxlen:
                self._recent_set.discard(self.recent[0])
            self.recent.append(s)
            self._recent_set.add(s)
            lag = k - 1 - s
            if lag > tol:
                self.delayed += 1
                f.evidence(n_delay, f'messages {lag} samples late (tolerance {tol})', k)
            if s in self.missing:
                del self.missing[s]
            newest = self.newest
            if newest is not None and s > newest + 1 and s - newest <= cfg.timeout_samples:
                for m in range(newest + 1, s):
                    self.missing[m] = k + tol + cfg.reorder_samples
            if newest is None or s > newest:
                self.newest = s
        if stamps:
            self.last_arrival = k
            if n_lost in f.items:
                f.clear(n_lost, k)
        if self.missing:
            gone = [m for m, deadline in self.missing.items() if deadline < k]
            for m in gone:
                del self.missing[m]
            if gone:
                self.dropped += len(gone)
                f.evidence(n_drop, f'{self.dropped} message(s) lost (last: sample {gone[-1]})',
                           k)
        if self.last_arrival is not None and k - self.last_arrival > cfg.timeout_samples:
            f.evidence(n_lost, f'nothing for {k - self.last_arrival} samples (timeout '
                               f'{cfg.timeout_samples})', k)
        f.expire(k, keep=(n_lost,))
        return f.view()

    def active(self) -> Dict[str, str]:
        """Return the active faults."""
        return self.findings.view()


SEAT, MID, TOP = -1, 0, 1


def _median(values: Sequence[float]) -> float:
    """Return the median of a non-empty sequence."""
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _contact(value) -> bool:
    """Return a detector's contact: a bool, or a DetectorOutput's ``contact``."""
    if value.__class__ is bool:
        return value
    return bool(value.contact) if hasattr(value, 'contact') else bool(value)


def _fgcd(a: float, b: float, tol: float) -> float:
    """Return the greatest common divisor of two non-negative floats, to ``tol``."""
    if a < b:
        a, b = b, a
    for _ in range(200):
        if b <= tol:
            return a
        r = math.fmod(a, b)
        if b - r <= tol:
            r = 0.0
        a, b = b, r
    return tol


class SensorMonitor:
    """
    Laser and open / close detector faults, from the laser, both contacts and the command.

    ``update(k, laser, open_contact, close_contact, command)`` once per tick ``k``; each input
    is ``(stamp, value)`` of what arrived for this tick (or None when nothing new): the laser
    lift ``x_m`` in m (NaN: the sample is lost, e.g. a non-finite message refused), a
    detector's contact (a bool, or its :class:`ceva_ros.core.sensors.DetectorOutput`), the
    servo command state issued at ``stamp`` (the host's own output). Passing the same stamp
    again is harmless. Returns the active faults ``{name: text}`` (see the module docstring).
    The checks run on a lift sample once all three sensors have reported it (or one is
    ``max_wait_samples`` behind: lost samples are skipped, never guessed).
    """

    def __init__(self, config: Optional[MonitorConfig] = None):
        self.config = cfg = config if config is not None else MonitorConfig()
        self.findings = Findings(cfg.clear_edges, cfg.clear_samples)
        self.log = self.findings.log
        self._seat = cfg.close_threshold_m
        self._top = cfg.max_lift_m - cfg.open_threshold_m
        self._margin = cfg.laser_level_tol_m
        self._buf = ({}, {}, {}, {})  # laser, open, close, command by lift sample
        self._newest: List[Optional[int]] = [None, None, None, None]
        self._next: Optional[int] = None
        self._k = 0
        self.edges = 0
        self.cmd: Optional[bool] = None
        #: the newest sample without the host's command (a sample the host did not run)
        self._cmd_missing: Optional[int] = None
        self.stroke: Optional[Dict[str, Any]] = None
        self._x = deque([None, None, None], maxlen=3)  # x at j-2, j-1, j (None = unknown)
        self._prev = {'open': None, 'close': None}
        self._run = {'open': 0, 'close': 0}
        self._both = 0
        self._pending: List[Tuple[int, str, str, bool]] = []  # (j, detector, make/break, expected)
        self._const: Optional[float] = None
        self._const_since = 0
        self._window: List[float] = []
        self._window_at = 0
        self._top_err: Optional[float] = None
        self._absent: Dict[str, int] = {}
        self._late = {'open': 0, 'close': 0}
        self._missed_run = {'open': 0, 'close': 0}
        self._grid: Optional[float] = None

    # -- input ------------------------------------------------------------------------------
    def update(self, k: int, laser=None, open_contact=None, close_contact=None,
               command=None) -> Dict[str, str]:
        """Take this tick's inputs (``(stamp, value)`` or None); return the active faults."""
        self._k = k
        cfg = self.config
        lag = cfg.detector_lag_samples
        nxt = self._next
        b0, b1, b2, b3 = buf = self._buf
        newest = self._newest
        # each sensor's sample by lift sample j (a detector's stamp lags its lift by ``lag``)
        if laser is not None:
            j = int(laser[0])
            if nxt is None or j >= nxt:
                b0[j] = float(laser[1])
                n = newest[0]
                if n is None or j > n:
                    newest[0] = j
        if open_contact is not None:
            j = int(open_contact[0]) - lag
            if nxt is None or j >= nxt:
                b1[j] = _contact(open_contact[1])
                n = newest[1]
                if n is None or j > n:
                    newest[1] = j
        if close_contact is not None:
            j = int(close_contact[0]) - lag
            if nxt is None or j >= nxt:
                b2[j] = _contact(close_contact[1])
                n = newest[2]
                if n is None or j > n:
                    newest[2] = j
        if command is not None:
            j = int(command[0])
            if nxt is None or j >= nxt:
                b3[j] = bool(command[1])
                n = newest[3]
                if n is None or j > n:
                    newest[3] = j
        n0, n1, n2, n3 = newest
        if n0 is not None and n1 is not None and n2 is not None and n3 is not None:
            low = min(n0, n1, n2, n3)
            high = max(n0, n1, n2, n3)
        else:
            known = [n for n in newest if n is not None]
            low = min(known) if known else None
            high = max(known) if known else None
        if low is not None:
            horizon = max(low, high - cfg.max_wait_samples)
            if nxt is None:
                nxt = low
            if horizon - nxt > 10000:
                nxt = horizon - 10000
            process = self._process
            while nxt <= horizon:
                self._next = nxt
                process(nxt, b0.pop(nxt, None), b1.pop(nxt, None), b2.pop(nxt, None),
                        b3.pop(nxt, None))
                nxt += 1
            self._next = nxt
            if len(b0) > 256 or len(b1) > 256 or len(b2) > 256 or len(b3) > 256:
                for b in buf:
                    for old in [s for s in b if s < nxt]:
                        del b[old]
        findings = self.findings
        if findings.items:
            findings.expire(k, self.edges)
        return findings.view()

    def active(self) -> Dict[str, str]:
        """Return the active faults."""
        return self.findings.view()

    # -- helpers ----------------------------------------------------------------------------
    def _ev(self, name: str, text: str) -> None:
        self.findings.evidence(name, text, self._k, self.edges)

    def _laser_faulty(self) -> bool:
        return self.findings.active('laser_')

    def _detector_faulty(self) -> bool:
        return self.findings.active('open_detector_') or self.findings.active('close_detector_')

    def _cls(self, x: Optional[float]) -> Optional[int]:
        if x is None or x != x:
            return None
        if x <= self._seat:
            return SEAT
        if x >= self._top:
            return TOP
        return MID

    # -- one lift sample ----------------------------------------------------------------------
    def _process(self, j: int, x: Optional[float], o: Optional[bool], c: Optional[bool],
                 cmd: Optional[bool]) -> None:
        cfg = self.config
        if cmd is not None:
            if self.cmd is not None and cmd != self.cmd:
                self._edge(j, cmd)
                if self._cmd_missing == j - 1:  # the edge itself fell in the host's gap
                    self.stroke['gap'] = True
            self.cmd = cmd
        else:
            # the host's own command missing: it did not run this sample (a skipped sample
            # of a real-time clock), so neither did the plant; the stroke is not judged
            self._cmd_missing = j
            if self.stroke is not None:
                self.stroke['gap'] = True
        x_prev = self._x[-1]
        self._x.append(x if (x is not None and x == x) else None)
        finite = x is not None and x == x
        # laser on its own
        if x is not None and not finite:
            self._ev('laser_dropout', 'laser sample lost (NaN)')
        if finite:
            if x_prev is not None and x == x_prev and cfg.mid_low_m < x < cfg.mid_high_m and \
                    'laser_resolution' not in self.findings.items:
                self._ev('laser_held', f'laser value {x * 1e3:.3f} mm repeated in mid-stroke')
            if x != self._const:
                self._const, self._const_since = x, j
            st = self.stroke
            if st is not None:
                last = st['last_x']
                if last is not None and x != last:
                    d = abs(x - last)
                    st['grid'] = d if st['grid'] is None else _fgcd(
                        st['grid'], d, 1e-3 * cfg.laser_resolution_limit_m)
                    st['diffs'] += 1
                    if st['diffs'] >= 5 and st['grid'] >= cfg.laser_resolution_limit_m:
                        self._grid = st['grid']
                        self._ev('laser_resolution', f'laser values on a '
                                 f'{st["grid"] * 1e3:.3g} mm grid (limit '
                                 f'{cfg.laser_resolution_limit_m * 1e3:g} mm)')
                st['last_x'] = x
        # laser crossings of the detectors' thresholds, in the stroke
        st = self.stroke
        if st is not None and finite and x_prev is not None:
            if st['opening']:
                if st['leave'] is None and x_prev <= self._seat < x:
                    st['leave'] = j
                if st['arrive'] is None and x_prev < self._top <= x:
                    st['arrive'] = j
            else:
                if st['leave'] is None and x_prev >= self._top > x:
                    st['leave'] = j
                if st['arrive'] is None and x_prev > self._seat >= x:
                    st['arrive'] = j
        if st is not None and st['arrive'] is not None and not st['made'] and \
                not st['missed'] and not st['gap'] and j - st['arrive'] >= cfg.missed_samples:
            self._missed(st, x)
        # the deferred consistency checks of the previous sample's contact edges
        if self._pending:
            self._check_pending(j)
        # contacts
        for name, v in (('open', o), ('close', c)):
            p = self._prev[name]
            if v is None:
                self._run[name] = 0
            else:
                self._run[name] = self._run[name] + 1 if v else 0
                if p is not None and v != p:
                    self._contact_edge(j, name, v)
            self._prev[name] = v
        if finite and (self._absent or (o is False and x >= self._top) or
                       (c is False and x <= self._seat)) and not self._laser_faulty():
            self._absent_check(j, x, o, c)
        if o and c:
            self._both += 1
            if self._both >= 2 and not self._laser_faulty():
                cl = self._cls(x)
                if cl == SEAT:
                    self._ev('open_detector_stuck_closed',
                             'open and close contacts together, laser at the seat')
                elif cl == TOP:
                    self._ev('close_detector_stuck_closed',
                             'open and close contacts together, laser at full lift')
        else:
            self._both = 0
        self._rest_window(j, x, o, c)

    def _absent_check(self, j: int, x: float, o: Optional[bool], c: Optional[bool]) -> None:
        """Flag a contact lost while the laser shows the valve resting on its stop (stuck open)."""
        for name, v, at in (('open', o, x >= self._top), ('close', c, x <= self._seat)):
            if v is False and at:
                since = self._absent.setdefault(name, j)
                st = self.stroke
                made = st is not None and st['made'] and \
                    (name == 'open') == st['opening']
                if made and j - since >= self.config.missed_samples:
                    where = 'full lift' if name == 'open' else 'the seat'
                    self._ev(f'{name}_detector_stuck_open', f'contact lost for {j - since} '
                             f'samples while the laser shows the valve resting at {where}')
            else:
                self._absent.pop(name, None)

    # -- command edges: strokes ---------------------------------------------------------------
    def _edge(self, j: int, on: bool) -> None:
        self.edges += 1
        st = self.stroke
        if st is not None:
            self._end_stroke(st)
        self.stroke = {'j0': j, 'opening': on, 'leave': None, 'arrive': None,
                       'made': False, 'broke': False, 'missed': False, 'last_x': None,
                       'grid': None, 'diffs': 0, 'gap': False,
                       'extra': {'open': 0, 'close': 0}}
        self._window = []

    def _end_stroke(self, st: Dict[str, Any]) -> None:
        """
        Judge a stroke at its end: no motion, the arriving contact missed, the leaving stuck.

        A stroke with samples its host did not run (``gap``) is not judged.
        """
        if self._laser_faulty() or st['gap']:
            return
        arrive, leave = ('open', 'close') if st['opening'] else ('close', 'open')
        x = self._x[-1]
        start = SEAT if st['opening'] else TOP
        if st['leave'] is None and not st['broke'] and not st['made'] and \
                self._cls(x) == start and self._prev[leave] is True:
            where = 'seat' if st['opening'] else 'full lift'
            self._ev('valve_no_response', f'the valve stayed at {where} for the whole '
                     f'{"opening" if st["opening"] else "closing"} command (laser and both '
                     'detectors agree: an actuator or hydraulic fault)')
            return
        at_dest = x is not None and (x >= self._top - self._margin if st['opening']
                                     else x <= self._seat + self._margin)
        if st['made']:
            self._missed_run[arrive] = 0
        elif not st['missed'] and st['arrive'] is not None:
            self._missed(st, x)
        if not st['broke'] and st['leave'] is not None and at_dest and \
                self._prev[leave] is True:
            self._ev(f'{leave}_detector_stuck_closed',
                     'contact kept although the laser saw the valve leave')

    def _missed(self, st: Dict[str, Any], x: Optional[float]) -> None:
        """Flag the arriving contact that did not make although the laser rests at its stop."""
        if self._laser_faulty():
            return
        arrive = 'open' if st['opening'] else 'close'
        at_dest = x is not None and (x >= self._top - self._margin if st['opening']
                                     else x <= self._seat + self._margin)
        if not at_dest or self._prev[arrive] is not False:
            return
        st['missed'] = True
        self._missed_run[arrive] += 1
        where = 'full lift' if st['opening'] else 'the seat'
        self._ev(f'{arrive}_detector_missed_edge',
                 f'no contact although the laser reached {where}')
        if self._missed_run[arrive] >= self.config.stuck_open_strokes:
            self._ev(f'{arrive}_detector_stuck_open',
                     f'no contact in {self._missed_run[arrive]} strokes in a row although '
                     f'the laser reached {where}')

    def _contact_edge(self, j: int, name: str, made: bool) -> None:
        st = self.stroke
        expected = False
        if st is not None:
            arriving = (name == 'open') == st['opening']
            if arriving and made and not st['made']:
                st['made'] = expected = True
                self._timing(j, name, st['arrive'], 'make')
            elif not arriving and not made and not st['broke']:
                st['broke'] = expected = True
                self._timing(j, name, st['leave'], 'break')
            else:
                st['extra'][name] += 1
        if made:
            # the laser frozen away from the stop this contact saw the valve arrive at, and
            # the other contact agrees the valve is not at its own stop: the laser is stuck
            at = TOP if name == 'open' else SEAT
            other = 'close' if name == 'open' else 'open'
            if self._const is not None and self._cls(self._const) != at and \
                    self._prev[other] is False:
                if j - self._const_since >= 3:
                    self._ev('laser_stuck', f'laser frozen at {self._const * 1e3:.3f} mm since '
                             f'{j - self._const_since} samples while the {name} detector saw '
                             'the valve arrive')
        self._pending.append((j, name, 'make' if made else 'break', expected))

    def _timing(self, j: int, name: str, laser_j: Optional[int], what: str) -> None:
        if laser_j is None or self._laser_faulty():
            return
        late = j - laser_j
        cfg = self.config
        if late <= cfg.timing_tol_samples:
            self._late[name] = 0
        elif late <= cfg.missed_samples:
            # two late edges in a row: a delay (one alone may be the end of an outage)
            self._late[name] += 1
            if self._late[name] >= 2:
                self._ev(f'{name}_detector_delay', f'contact {what} {late} samples after the '
                         f'laser crossing (tolerance {cfg.timing_tol_samples})')

    def _check_pending(self, j: int) -> None:
        """Chatter: an unexpected contact edge while the laser shows the valve steady."""
        keep = []
        around = list(self._x)  # x at j-2, j-1, j: around an edge of sample j-1
        m = self._margin
        for item in self._pending:
            je, name, what, expected = item
            if je >= j:
                keep.append(item)
                continue
            if expected or je != j - 1 or self._laser_faulty() or None in around:
                continue
            if name == 'open':
                steady_at = all(v >= self._top - m for v in around)
                steady_away = all(v < self._top - m for v in around)
            else:
                steady_at = all(v <= self._seat + m for v in around)
                steady_away = all(v > self._seat + m for v in around)
            if (what == 'break' and steady_at) or (what == 'make' and steady_away):
                st = self.stroke
                if st is not None and st['extra'][name] >= 2:
                    where = 'at' if steady_at else 'away from'
                    self._ev(f'{name}_detector_chatter', f'contact {what} while the laser shows '
                             f'the valve steady {where} the stop, {st["extra"][name]} extra '
                             'edges in the stroke')
        self._pending = keep

    # -- rest windows: laser noise and level ---------------------------------------------------
    def _rest_window(self, j: int, x, o, c) -> None:
        cfg = self.config
        if self.cmd is None or x is None or x != x or o is None or c is None:
            if self._window:
                self._window = []
            return
        if self.cmd and o and not c and self._run['open'] >= cfg.settle_samples:
            where = TOP
        elif not self.cmd and c and not o and self._run['close'] >= cfg.settle_samples:
            where = SEAT
        else:
            if self._window:
                self._window = []
            return
        if self._window and self._window_at != where:
            self._window = []
        self._window_at = where
        self._window.append(x)
        if len(self._window) < cfg.window_samples:
            return
        values, self._window = self._window, []
        if self._detector_faulty():
            return
        # robust to one step inside the window: the median level, and the noise from the median
        # of the sample-to-sample differences (|d| of N(0, 2 s^2) has median 0.954 s)
        rms = _median([abs(b - a) for a, b in zip(values, values[1:])]) / 0.954
        f = self.findings.items
        if 'laser_stuck' in f:
            return
        if rms > cfg.laser_noise_limit_m:  # (noise of any size: the contacts say it rests)
            self._ev('laser_noise', f'laser noise {rms * 1e6:.2g} um rms at rest (limit '
                     f'{cfg.laser_noise_limit_m * 1e6:g} um)')
            if rms > 0.25 * cfg.laser_level_tol_m:
                return  # a level of 8 samples that noisy says nothing of a bias or a gain
        lo, hi = min(values), max(values)
        if hi - lo > 0.1e-3:
            return  # the valve is moving: not a rest (for the level checks)
        mean = _median(values)
        expected = 0.0 if where == SEAT else cfg.max_lift_m
        err = mean - expected
        tol = cfg.laser_level_tol_m
        if 'laser_resolution' in f and self._grid is not None:
            tol += 0.5 * self._grid
        if where == SEAT:
            top, self._top_err = self._top_err, None
            if abs(err) <= tol and top is not None and abs(top - cfg.max_lift_m) > tol:
                # full lift read wrong, the seat right: a gain error (zero at the seat)
                self._ev('laser_gain', f'laser reads {top * 1e3:.4g} mm at full lift '
                         f'{cfg.max_lift_m * 1e3:g} mm, 0 on the seat (gain '
                         f'{top / cfg.max_lift_m:.3f})')
        if abs(err) <= tol:
            return
        if where == SEAT:
            if mean >= self._top - self._margin:
                self._ev('laser_stuck' if hi == lo else 'laser_implausible',
                         f'laser at {mean * 1e3:.3f} mm while the detectors say seated')
            else:
                self._ev('laser_bias', f'laser reads {mean * 1e3:.3g} mm on the seat '
                         f'(tolerance {tol * 1e3:.2g} mm)')
        elif mean <= self._seat + self._margin:
            self._ev('laser_stuck' if hi == lo else 'laser_implausible',
                     f'laser at {mean * 1e3:.3f} mm while the detectors say full lift')
        elif 'laser_bias' in f:
            self._ev('laser_bias', f'laser reads {mean * 1e3:.4g} mm at full lift '
                     f'{cfg.max_lift_m * 1e3:g} mm')
        else:
            self._top_err = mean  # gain or bias: the next seat window tells


#: Controller inputs (the blocks behind them) a monitor fault makes unusable.
CONTROLLER_INPUTS = ('open_detector', 'close_detector', 'damping_identifier')


def _named_detector(name: str) -> Tuple[str, ...]:
    """Return the detector a fault name starts with (``open_...`` -> ``open_detector``)."""
    return (name.split('_', 1)[0] + '_detector',)


@dataclass(frozen=True)
class Degradation:
    """
    Which monitor faults make which controller inputs unusable: one rule of :data:`DEGRADES`.

    A fault name matching ``prefixes`` (or equal to one of ``names``) is decided by the first
    such rule: it degrades ``inputs(name)`` when it ends with one of ``suffixes`` (empty: any
    ending), else nothing.
    """

    prefixes: Tuple[str, ...]
    inputs: Callable[[str], Tuple[str, ...]]
    suffixes: Tuple[str, ...] = ()
    names: Tuple[str, ...] = ()

    def matches(self, name: str) -> bool:
        """Return True when this rule decides ``name``."""
        return name in self.names or (bool(self.prefixes) and name.startswith(self.prefixes))

    def degrades(self, name: str) -> Tuple[str, ...]:
        """Return the controller inputs ``name`` makes unusable (decided by this rule)."""
        if self.suffixes and not name.endswith(self.suffixes):
            return ()
        return self.inputs(name)


def _identifier(name: str) -> Tuple[str, ...]:
    """Return the damping identifier (its input x_m or its output b_hat is at fault)."""
    return ('damping_identifier',)


def _both_detectors(name: str) -> Tuple[str, ...]:
    """Return both detectors (a valve that does not move: no timing information)."""
    return ('open_detector', 'close_detector')


#: The rules of :func:`controller_degradation`, first match decides: detector faults and a lost
#: detector state wire -> that detector (dropped, delayed or duplicated detector messages are
#: harmless: a detector state carries its measurement count and elapsed time); laser faults
#: (the identifier's input x_m, eqs 6-12), a lost or delayed laser wire and a lost ``b_hat``
#: wire -> the identifier; ``valve_no_response`` -> both detectors (a missed event of a valve
#: that does not move is no timing information).
DEGRADES: Tuple[Degradation, ...] = (
    Degradation(('open_detector_state_', 'close_detector_state_'), _named_detector,
                ('_lost',)),
    Degradation(('open_detector_', 'close_detector_'), _named_detector),
    Degradation(('laser_lift_',), _identifier, ('_lost', '_delayed')),
    Degradation(('laser_',), _identifier),
    Degradation((), _identifier, names=('b_hat_lost',)),
    Degradation((), _both_detectors, names=('valve_no_response',)),
)


def controller_degradation(active: Mapping[str, str]) -> Dict[str, str]:
    """
    Map active monitor faults to the timing controller inputs they make unusable.

    The rules are :data:`DEGRADES`. Returns ``{input: reason}``, the reason naming the faults
    (the controller falls back, :mod:`ceva_ros.core.controller`).
    """
    out: Dict[str, List[str]] = {}
    for name in active:
        for rule in DEGRADES:
            if rule.matches(name):
                for target in rule.degrades(name):
                    out.setdefault(target, []).append(name)
                break
    return {t: ', '.join(names) for t, names in out.items()}
