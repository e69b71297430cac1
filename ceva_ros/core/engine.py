"""
A camless engine's valvetrain: C cylinders x V valves on one crank.

The engine of ``C x V`` (``4x4``: four cylinders, four valves each) has the valves
``cyl<i>_intake<j>`` and ``cyl<i>_exhaust<j>`` (``ceil(V / 2)`` intake and ``floor(V / 2)``
exhaust valves per cylinder; a one-valve cylinder has its intake valve only). Each valve is
the bench of the paper (its plant, detectors, identifier and controller); the ECU is the
engine's timing generator for every valve (:class:`ValveEcu`, eq 13 per valve).

**Crank.** One crank angle ``theta`` (degrees, 720 per four-stroke cycle): ``theta = 0`` at
cylinder 1's firing top dead centre, ``start_offset_s`` after the run's start (the ECU's
``start_offset_s``), turning at the scenario's constant speed (``120 / rpm`` s per cycle).
Cylinders fire in the firing order (default 1-3-4-2 for four cylinders, :data:`FIRING_ORDERS`),
``720 / C`` crank degrees apart: the ``n``-th cylinder of the order has its firing TDC at
``phase = (n - 1) 720 / C``.

**Timing per valve type.** The desired valve-open and valve-close command angles are degrees
after the cylinder's own firing TDC (the gas-exchange TDC is at 360): by default the exhaust
valve opens 50 degrees before bottom dead centre (130) and closes 10 degrees after the
gas-exchange TDC (370); the intake valve opens 10 degrees before it (350) and closes 50
degrees after bottom dead centre (590). These are the middle of the usual ranges of
four-stroke practice (intake opening 10-25 before TDC, intake closing 40-60 after BDC,
exhaust opening 40-60 before BDC, exhaust closing 8-20 after TDC; J. B. Heywood, Internal
Combustion Engine Fundamentals, McGraw-Hill 1988, chapter 6, on valve timing). The one-valve
bench of the paper is the 1x1 engine with the intake valve at 0..240 (its ECU's ``open_deg`` /
``close_deg``): the two give identical cycles.

**Run-time changes** (:class:`ValveEcu`): a valve's timing (fully variable valve timing) and
whether its cylinder fires (cylinder deactivation) change from the valve's next cycle on. A
deactivated valve's ECU previews no pulse, so its controller issues none and the valve stays
seated; the other valves do not notice. A refused change changes nothing.

**Spread** (:class:`EngineConfig`, ``config/engine.yaml``): every valve's plant differs from
the nominal one by seeded, reproducible factors on its friction damping
(``friction_b40_n_s_per_m``), spring preload (``spring_preload_n``) and supply pressure
(``supply_pressure_pa``: the rail), each a normal law of the configured relative standard
deviation truncated at 3 sigma; and the oil along the rail is warmer by ``rail_gradient_c``
from cylinder 1 to cylinder C (linear).

Pure: no ROS, no clock; the same arguments give the same valves.
"""

from dataclasses import dataclass, field, replace
import math
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from ceva_ros.core.ecu import EcuConfig, EcuOutput, half_up

#: The firing orders used unless one is given (common practice per cylinder count).
FIRING_ORDERS = {1: (1,), 2: (1, 2), 3: (1, 3, 2), 4: (1, 3, 4, 2), 5: (1, 2, 4, 5, 3),
                 6: (1, 5, 3, 6, 2, 4), 8: (1, 8, 4, 3, 6, 5, 7, 2)}
#: Desired command angles (open, close) per valve type, degrees after the cylinder's firing
#: TDC (see the module docstring for the source).
DEFAULT_TIMING = {'intake': (350.0, 590.0), 'exhaust': (130.0, 370.0)}
#: The valve types.
KINDS = ('intake', 'exhaust')
#: The plant parameters the spread scales (relative standard deviation per name).
SPREAD_PARAMETERS = ('friction_b40_n_s_per_m', 'spring_preload_n', 'supply_pressure_pa')
#: Largest engine the tools accept (cylinders, valves per cylinder).
MAX_CYLINDERS, MAX_VALVES = 16, 8

_SPEC = re.compile(r'^\s*(\d+)\s*[xX]\s*(\d+)\s*$')


class EngineError(ValueError):
    """A refused engine spec, configuration or run-time change (one line naming what is wrong)."""


@dataclass(frozen=True)
class EngineLayout:
    """``cylinders`` x ``valves_per_cylinder`` (the ``--engine`` spec ``CxV``)."""

    cylinders: int
    valves_per_cylinder: int

    @classmethod
    def parse(cls, text: str) -> 'EngineLayout':
        """Parse ``'4x4'`` (refuses ``0x4``, ``4x0``, ``abc`` with an :class:`EngineError`)."""
        m = _SPEC.match(str(text))
        if m is None:
            raise EngineError(f'engine {text!r} not understood: give CYLINDERSxVALVES, e.g. 4x4')
        c, v = int(m.group(1)), int(m.group(2))
        if not 1 <= c <= MAX_CYLINDERS:
            raise EngineError(f'engine {text!r}: {c} cylinders out of range [1, {MAX_CYLINDERS}]')
        if not 1 <= v <= MAX_VALVES:
            raise EngineError(f'engine {text!r}: {v} valves per cylinder out of range '
                              f'[1, {MAX_VALVES}]')
        return cls(c, v)

    @property
    def spec(self) -> str:
        """Return the spec text (``'4x4'``)."""
        return f'{self.cylinders}x{self.valves_per_cylinder}'

    def valves_of_kind(self) -> Dict[str, int]:
        """Return the intake and exhaust valves per cylinder (``ceil(V/2)``, ``floor(V/2)``)."""
        v = self.valves_per_cylinder
        return {'intake': (v + 1) // 2, 'exhaust': v // 2}

    def names(self) -> List[str]:
        """Return the valve names, cylinder by cylinder, intakes first."""
        per = self.valves_of_kind()
        return [f'cyl{c}_{kind}{j}' for c in range(1, self.cylinders + 1) for kind in KINDS
                for j in range(1, per[kind] + 1)]


def default_firing_order(cylinders: int) -> Tuple[int, ...]:
    """Return the usual firing order of ``cylinders`` (in turn 1..C where none is usual)."""
    return FIRING_ORDERS.get(cylinders, tuple(range(1, cylinders + 1)))


def check_firing_order(order: Sequence[Any], cylinders: int) -> Tuple[int, ...]:
    """Return ``order`` as ints; :class:`EngineError` unless a permutation of 1..cylinders."""
    try:
        out = tuple(int(c) for c in order)
        if any(float(c) != int(c) for c in order):
            raise ValueError
    except (TypeError, ValueError):
        raise EngineError(f'firing_order {list(order)!r}: not a list of cylinder numbers') \
            from None
    if sorted(out) != list(range(1, cylinders + 1)):
        raise EngineError(f'firing_order {list(out)}: not a permutation of the cylinders '
                          f'1..{cylinders}')
    return out


def cylinder_phases(order: Sequence[int]) -> Dict[int, float]:
    """Return each cylinder's firing TDC in crank degrees (the order's ``n``-th at (n-1)720/C)."""
    step = 720.0 / len(order)
    return {cyl: i * step for i, cyl in enumerate(order)}


def check_timing(open_deg: Any, close_deg: Any, what: str = 'timing') -> Tuple[float, float]:
    """
    Return ``(open_deg, close_deg)`` as floats; :class:`EngineError` when not usable.

    The opening angle is in [0, 720), the closing after it and less than a whole cycle
    (720 degrees) later, both finite.
    """
    try:
        o, c = float(open_deg), float(close_deg)
    except (TypeError, ValueError):
        raise EngineError(f'{what}: open_deg and close_deg must be numbers') from None
    if not (math.isfinite(o) and 0.0 <= o < 720.0):
        raise EngineError(f'{what}: open_deg={o!r} out of range [0, 720) deg')
    if not (math.isfinite(c) and c > o):
        raise EngineError(f'{what}: close_deg={c!r} must be after open_deg={o!r}')
    if not c - o < 720.0:
        raise EngineError(f'{what}: close_deg={c!r} is a whole cycle or more after '
                          f'open_deg={o!r}')
    return o, c


@dataclass(frozen=True)
class EngineConfig:
    """
    The engine besides its layout (``config/engine.yaml``; see the module docstring).

    ``firing_order`` (None: :func:`default_firing_order`), ``timing`` per valve type
    (``{'intake': (open_deg, close_deg), ...}`` over :data:`DEFAULT_TIMING`), ``spread``
    relative standard deviations per plant parameter of :data:`SPREAD_PARAMETERS`, ``seed``
    of the spread, ``rail_gradient_c`` the oil's warming from cylinder 1 to cylinder C (degC).
    """

    firing_order: Optional[Tuple[int, ...]] = None
    timing: Mapping[str, Tuple[float, float]] = field(default_factory=dict)
    spread: Mapping[str, float] = field(default_factory=lambda: {
        'friction_b40_n_s_per_m': 0.3, 'spring_preload_n': 0.1, 'supply_pressure_pa': 0.04})
    seed: int = 1
    rail_gradient_c: float = 6.0

    def __post_init__(self):
        """Check every field (:class:`EngineError` naming it)."""
        for kind in self.timing:
            if kind not in KINDS:
                raise EngineError(f'timing: {kind!r} not a valve type; one of {", ".join(KINDS)}')
            check_timing(*self.timing[kind], what=f'timing.{kind}')
        for name, cv in self.spread.items():
            if name not in SPREAD_PARAMETERS:
                raise EngineError(f'spread: {name!r} not allowed; one of '
                                  f'{", ".join(SPREAD_PARAMETERS)}')
            if not (isinstance(cv, (int, float)) and 0.0 <= cv <= 0.3 or
                    name == 'friction_b40_n_s_per_m' and 0.0 <= cv <= 1.0):
                raise EngineError(f'spread.{name}={cv!r} out of range [0, 0.3] (relative '
                                  'standard deviation; friction [0, 1])')
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise EngineError(f'seed={self.seed!r} out of range: an integer >= 0')
        if not (isinstance(self.rail_gradient_c, (int, float)) and
                -40.0 <= self.rail_gradient_c <= 40.0):
            raise EngineError(f'rail_gradient_c={self.rail_gradient_c!r} out of range '
                              '[-40, 40] degC')

    @classmethod
    def from_dict(cls, doc: Optional[Mapping[str, Any]]) -> 'EngineConfig':
        """Build from a parsed ``engine.yaml`` (unknown keys refused by name)."""
        doc = dict(doc or {})
        known = {'firing_order', 'timing', 'spread', 'seed', 'rail_gradient_c'}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise EngineError(f'engine config: unknown key(s) {", ".join(unknown)}; allowed: '
                              f'{", ".join(sorted(known))}')
        kwargs: Dict[str, Any] = {}
        if doc.get('firing_order') is not None:
            order = doc['firing_order']
            if isinstance(order, str):
                order = [p for p in re.split(r'[-,\s]+', order.strip()) if p]
            kwargs['firing_order'] = tuple(order)
        if 'timing' in doc:
            timing = doc['timing'] or {}
            if not isinstance(timing, Mapping):
                raise EngineError('timing: a mapping of valve type -> {open_deg, close_deg}')
            out = {}
            for kind, t in timing.items():
                if not isinstance(t, Mapping) or set(t) != {'open_deg', 'close_deg'}:
                    raise EngineError(f'timing.{kind}: give open_deg and close_deg')
                out[kind] = (t['open_deg'], t['close_deg'])
            kwargs['timing'] = out
        if 'spread' in doc:
            kwargs['spread'] = dict(doc['spread'] or {})
        for name in ('seed', 'rail_gradient_c'):
            if name in doc:
                kwargs[name] = doc[name]
        return cls(**kwargs)

    @classmethod
    def load(cls, path: str) -> 'EngineConfig':
        """Read ``path`` (YAML); :class:`EngineError` names a file that cannot be used."""
        import yaml
        try:
            with open(path) as f:
                doc = yaml.safe_load(f)
        except OSError as exc:
            raise EngineError(f'engine config {path}: {exc.strerror or exc}') from None
        except yaml.YAMLError as exc:
            raise EngineError(f'engine config {path}: not YAML ({type(exc).__name__})') from None
        if doc is not None and not isinstance(doc, Mapping):
            raise EngineError(f'engine config {path}: a mapping of keys expected')
        return cls.from_dict(doc)

    def timing_of(self, kind: str) -> Tuple[float, float]:
        """Return the (open_deg, close_deg) of valve type ``kind``."""
        return tuple(self.timing.get(kind, DEFAULT_TIMING[kind]))


@dataclass(frozen=True)
class ValveSpec:
    """
    One valve of an engine: its name, place on the crank, timing and its plant's spread.

    ``phase_deg`` its cylinder's firing TDC, ``open_deg`` / ``close_deg`` its desired command
    angles after that TDC, ``scale`` the spread's factor per plant parameter and
    ``oil_offset_c`` the rail's temperature offset at its cylinder.
    """

    name: str
    cylinder: int
    kind: str
    index: int
    phase_deg: float
    open_deg: float
    close_deg: float
    scale: Mapping[str, float]
    oil_offset_c: float

    def plant_values(self, nominal: Mapping[str, float]) -> Dict[str, float]:
        """Return the plant parameters this valve's spread sets (``nominal`` values scaled)."""
        return {name: nominal[name] * f for name, f in self.scale.items()}


def engine_valves(layout: EngineLayout, config: Optional[EngineConfig] = None) -> List[ValveSpec]:
    """
    Return the valves of ``layout`` with their phases, timings and spread (reproducible).

    The spread's factors are ``1 + cv z`` with ``z`` standard normal truncated at 3 (drawn per
    valve in name order, per parameter in :data:`SPREAD_PARAMETERS` order, from
    ``numpy.random.default_rng(seed)``): the same seed gives the same engine.
    """
    import numpy as np
    config = config or EngineConfig()
    c = layout.cylinders
    order = check_firing_order(config.firing_order or default_firing_order(c), c)
    phases = cylinder_phases(order)
    rng = np.random.default_rng(config.seed)
    out = []
    for name in layout.names():
        cyl_text, rest = name.split('_', 1)
        cyl = int(cyl_text[3:])
        kind = 'intake' if rest.startswith('intake') else 'exhaust'
        index = int(rest[len(kind):])
        scale = {}
        for p in SPREAD_PARAMETERS:
            z = float(rng.standard_normal())
            while abs(z) > 3.0:
                z = float(rng.standard_normal())
            cv = float(config.spread.get(p, 0.0))
            if cv > 0.0:
                scale[p] = 1.0 + cv * z
        o, cl = config.timing_of(kind)
        offset = config.rail_gradient_c * (cyl - 1) / (c - 1) if c > 1 else 0.0
        out.append(ValveSpec(name, cyl, kind, index, phases[cyl], o, cl, scale, offset))
    return out


class ValveEcu:
    """
    The engine's timing generator for one valve: eq (13)'s preview of its desired command.

    The valve's cycle ``n`` is its ``n``-th pulse: the desired command is on from crank angle
    ``720 n + phase + open_deg - W`` to ``720 n + phase + close_deg - W`` (``W``: the whole
    cycles in ``phase + open_deg`` at the start, so that the first pulse opens in the engine's
    first cycle; the crank of the module
    docstring: ``t(theta) = t_start(n) + (theta - 720 n) / 720 * 120 / rpm``, ``t_start(n)``
    the engine cycle's start summed cycle by cycle from ``start_offset_s``), the cycle spans
    from its opening to the next, and its desired events are its edges plus the reference
    times (as :class:`ceva_ros.core.ecu.EcuTimingGenerator`, whose outputs it reproduces for a
    valve at phase 0 opening at 0). ``update(time, period)`` returns the
    :class:`ceva_ros.core.ecu.EcuOutput` of sample ``round(time / period)``. The engine speed
    is the config's, constant.

    :meth:`set_timing` and :meth:`set_active` change the valve from its next cycle on (the
    first cycle whose pulse the preview has not reached); a deactivated cycle previews no
    pulse (``preview_on`` False throughout; its schedule is still given).
    """

    def __init__(self, config: EcuConfig, phase_deg: float, open_deg: float, close_deg: float):
        """Build the generator (``config``: rpm, reference times, L, start; its angles unused)."""
        self.config = config
        self.phase_deg = float(phase_deg)
        self.timing = check_timing(open_deg, close_deg)
        #: whole cycles taken off every pulse's angle, so that cycle 0 opens in the engine's
        #: first cycle (a cylinder at phase 540 opening at 350: at 170 of cycle 0)
        self.wrap_deg = 720.0 * math.floor((self.phase_deg + self.timing[0]) / 720.0)
        self._cycle_s = 120.0 / config.rpm
        #: each engine cycle's start (s), summed cycle by cycle as the one-valve ECU does
        self._starts = [config.start_offset_s]
        #: changes (from_cycle, (open_deg, close_deg)) and (from_cycle, active), in order
        self._timings: List[Tuple[int, Tuple[float, float]]] = [(0, self.timing)]
        self._actives: List[Tuple[int, bool]] = [(0, True)]
        self._check_width(*self.timing)
        self.started = False
        self.cycle_index = 0
        self._preview = -1
        self._schedule: tuple = ()
        self._next_start = 0

    # -- the schedule --------------------------------------------------------------------------
    def _check_width(self, o: float, c: float) -> None:
        width = (c - o) / 720.0 * self._cycle_s / self.config.sample_time_s
        if width < 1.0:
            raise EngineError(f'timing {o:g}..{c:g} deg lasts {width:.3g} samples at '
                              f'{self.config.rpm:g} rpm (< 1)')

    def _timing_of(self, n: int) -> Tuple[float, float]:
        out = self._timings[0][1]
        for first, t in self._timings:
            if first <= n:
                out = t
        return out

    def active_in(self, n: int) -> bool:
        """Return True when cycle ``n`` of the valve fires (its cylinder not deactivated)."""
        out = True
        for first, a in self._actives:
            if first <= n:
                out = a
        return out

    def _edges(self, n: int) -> Tuple[int, int]:
        """Return cycle ``n``'s desired command edges (sample indices)."""
        o, c = self._timing_of(n)
        start = self._engine_start(n)
        ts = self.config.sample_time_s
        cyc = self._cycle_s
        base = self.phase_deg - self.wrap_deg
        return (half_up((start + (base + o) / 720.0 * cyc) / ts),
                half_up((start + (base + c) / 720.0 * cyc) / ts))

    def _engine_start(self, n: int) -> float:
        starts = self._starts
        while len(starts) <= n:
            starts.append(starts[-1] + self._cycle_s)
        return starts[n]

    def _enter(self, n: int) -> None:
        cfg = self.config
        ts = cfg.sample_time_s
        oc, cc = self._edges(n)
        self.cycle_index = n
        self._next_start = self._edges(n + 1)[0]
        self._schedule = (n, oc, cc, oc + half_up(cfg.ref_opening_time_s / ts),
                          cc + half_up(cfg.ref_closing_time_s / ts), float(cfg.rpm),
                          self.active_in(n))

    def update(self, time: float, period: float, rpm: Optional[float] = None) -> EcuOutput:
        """Advance to sample ``round(time / period)``; return the preview of ``k + L``."""
        cfg = self.config
        if abs(period - cfg.sample_time_s) > 1e-9 * cfg.sample_time_s:
            raise ValueError(f'parameter period={period!r} must equal '
                             f'sample_time_s={cfg.sample_time_s!r}')
        k = round(time / period)
        p = k + cfg.lead_samples
        if not self.started:
            self.started = True
            self._enter(0)
        while p >= self._next_start:
            self._enter(self.cycle_index + 1)
        self._preview = p
        n, oc, cc, oe, ce, r, on = self._schedule
        return tuple.__new__(EcuOutput, (k, p, on and oc <= p < cc, n, oc, cc, oe, ce, r))

    # -- run-time changes ----------------------------------------------------------------------
    def _next_free_cycle(self) -> int:
        """Return the first cycle whose pulse the preview has not reached (changes start there)."""
        if not self.started:
            return 0
        n = self.cycle_index
        oc, _cc = self._edges(n)
        return n if self._preview < oc else n + 1

    def set_timing(self, open_deg: Any, close_deg: Any) -> int:
        """
        Use ``open_deg`` .. ``close_deg`` from the valve's next cycle on; return that cycle.

        Refused (:class:`EngineError`, nothing changed) when the angles are out of range, the
        pulse is shorter than one sample, or the new opening would come before the previous
        cycle's closing.
        """
        o, c = check_timing(open_deg, close_deg)
        self._check_width(o, c)
        first = self._next_free_cycle()
        if first > 0:
            prev_close = self._timing_of(first - 1)[1]
            if 720.0 + o <= prev_close:
                raise EngineError(f'timing {o:g}..{c:g} deg: the opening would come before '
                                  f'the previous cycle closes ({prev_close:g} - 720 deg)')
            if self._edges(first - 1)[1] >= self._edges_with(first, o, c)[0]:
                raise EngineError(f'timing {o:g}..{c:g} deg: the opening would come before '
                                  'the previous cycle closes')
        self._timings = [e for e in self._timings if e[0] < first] + [(first, (o, c))]
        self.timing = (o, c)
        if self.started and first == self.cycle_index + 1:
            self._next_start = self._edges(first)[0]
        return first

    def _edges_with(self, n: int, o: float, c: float) -> Tuple[int, int]:
        saved = self._timings
        self._timings = saved + [(n, (o, c))]
        try:
            return self._edges(n)
        finally:
            self._timings = saved

    def set_active(self, active: bool) -> int:
        """Fire (True) or deactivate (False) the valve from its next cycle on; return it."""
        first = self._next_free_cycle()
        self._actives = [e for e in self._actives if e[0] < first] + [(first, bool(active))]
        if self.started and first == self.cycle_index:  # (the preview is in it, not its pulse)
            self._schedule = self._schedule[:6] + (self.active_in(first),)
        return first


def valve_ecu_config(values: Mapping[str, Any], sample_time_s: float) -> EcuConfig:
    """Return the :class:`EcuConfig` of a valve from the ECU's parameter values (angles 0..240)."""
    known = {n: values[n] for n in EcuConfig.SPECS if n in values}
    known.update(sample_time_s=sample_time_s, open_deg=0.0, close_deg=240.0)
    return EcuConfig.from_dict(known)


def with_timing(valve: ValveSpec, open_deg: float, close_deg: float) -> ValveSpec:
    """Return ``valve`` with its timing replaced (checked)."""
    o, c = check_timing(open_deg, close_deg, what=valve.name)
    return replace(valve, open_deg=o, close_deg=c)
