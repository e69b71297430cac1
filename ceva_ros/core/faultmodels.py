"""
Pure models of the bench's failures, applied sample by sample: the :class:`FaultSet` of a block.

:class:`FaultSet` holds the faults one block hosts (:mod:`ceva_ros.core.faultspec`) and applies
them, sample by sample, with the time and the period passed in (no clock inside) and explicit
state; randomness is counter-based (:func:`uniform`: a hash of the seed, the fault and the
sample index), so a model's output at sample ``k`` depends on ``k`` and the fault alone,
whatever was called before. Each fault type's model is a function in the registry of its kind
(:data:`LASER_MODELS`, :data:`DETECTOR_MODELS`, :data:`SERVO_MODELS`, :data:`CONDITION_MODELS`,
:data:`WIRE_MODELS`), applied in the registry's order:

* laser (Table 1's OptoNCDT 1700, on the measured lift ``x_m`` the identifier of eqs 6-12 sees):
  gain error, bias, Gaussian noise, a coarser resolution, a stuck value, dropouts (NaN or the
  previous sample held) at a rate per sample (rate 1: a span, for the fault's duration);
* open / close detectors (the contacts of Figure 11 that give eq 15's ``Delta t_measured``), on
  the raw contact condition: added delay (samples), missed make edges (a rate per edge),
  chatter (``count`` bounces of ``duration_s`` each phase at every make and break), stuck closed
  (the switch always reports its contact) and stuck open (never);
* servo valve (eqs 4-5, ``tau_delay`` of Figure 6): added delay of the command (samples),
  reduced gain (spool opening = gain x command / 12 V), stuck spool (it stays where it is when
  the fault starts);
* hydraulics: supply pressure ``P_s`` drop (a step, or a ramp over ``ramp_s``), leakage ``C`` of
  eqs 2-3 increased, oil temperature step (``b(T)`` of eq 1, Figure 9) faster than any ramp;
* wires (between blocks, producer side, every consumer alike): drop at a rate, delay in samples,
  duplication at a rate; :meth:`FaultSet.deliveries` maps ``(k, value)`` to the deliveries;
* crash of a block: its outputs stop for the duration (consumers see the wire lost) and it
  restarts from its initial state.

:meth:`FaultSet.active` says what is active at a core time (for a ``faults/active`` topic), and
:meth:`FaultSet.onset_sample` when a fault first changed anything (a rate fault may act later
than it starts; detection latencies are measured from there).
"""

import math
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple
import zlib

from ceva_ros.core.faultspec import Fault
from ceva_ros.core.topology import BLOCKS

# -- counter-based random numbers -------------------------------------------------------------
_MASK = (1 << 64) - 1


def _mix(x: int) -> int:
    """Return the splitmix64 finaliser of ``x`` (a 64-bit integer hash)."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def stream_of(text: str, seed: int = 0) -> int:
    """Return a 64-bit stream key for a fault (its label) and a seed."""
    return _mix(zlib.crc32(text.encode()) ^ (_mix(seed) << 1)) & _MASK


def uniform(stream: int, k: int) -> float:
    """Return a uniform draw in [0, 1) that depends only on ``stream`` and sample ``k``."""
    return (_mix(stream ^ _mix(k & _MASK)) >> 11) * (1.0 / (1 << 53))


def normal(stream: int, k: int) -> float:
    """Return a standard normal draw (Box-Muller) that depends only on ``stream`` and ``k``."""
    u1 = 1.0 - uniform(stream, 2 * k)
    u2 = uniform(stream, 2 * k + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# -- the models ----------------------------------------------------------------------------------
#: ``(supply_scale, leakage_scale, oil_offset_c, spool_stuck)`` without a fault.
NOMINAL_CONDITIONS = (1.0, 1.0, 0.0, False)


# Each model: ``(fault set, fault index i, sample k, value) -> value``; the fault is
# ``fs.faults[i]``, its state ``fs._state[i]`` (a dict, cleared when the fault is not active),
# its random stream ``fs._streams[i]``.
def _laser_gain(fs, i, k, x):
    return x * fs.faults[i].param('gain')


def _laser_bias(fs, i, k, x):
    return x + fs.faults[i].param('bias_m')


def _laser_noise(fs, i, k, x):
    return x + fs.faults[i].param('std_m') * normal(fs._streams[i], k)


def _laser_resolution(fs, i, k, x):
    r = fs.faults[i].param('resolution_m')
    return round(x / r) * r


def _laser_stuck(fs, i, k, x):
    f, st = fs.faults[i], fs._state[i]
    if 'value' not in st:
        st['value'] = x if f.param('hold') else f.param('value_m')
    return st['value']


def _laser_dropout(fs, i, k, x):
    f = fs.faults[i]
    if uniform(fs._streams[i], k) < f.param('rate'):
        return math.nan if f.param('mode') == 'nan' else fs._laser_last
    return x


#: The laser models (on the measured lift x_m, m; NaN: a lost sample), in the order applied.
LASER_MODELS: Dict[str, Callable] = {
    'laser_gain': _laser_gain, 'laser_bias': _laser_bias, 'laser_noise': _laser_noise,
    'laser_resolution': _laser_resolution, 'laser_stuck': _laser_stuck,
    'laser_dropout': _laser_dropout}


def _detector_delay(fs, i, k, c):
    buf = fs._state[i].setdefault('buf', [c] * fs.faults[i].param('samples'))
    buf.append(c)
    return buf.pop(0)


def _detector_missed(fs, i, k, c):
    st = fs._state[i]
    prev = st.get('prev', c)
    if c and not prev:
        st['suppress'] = uniform(fs._streams[i], k) < fs.faults[i].param('rate')
    elif not c:
        st['suppress'] = False
    st['prev'] = c
    return False if st.get('suppress') else c


def _detector_chatter(fs, i, k, c):
    f, st = fs.faults[i], fs._state[i]
    prev = st.get('prev', c)
    if c != prev:
        st['edge'] = (k, c)
    st['prev'] = c
    edge = st.get('edge')
    if edge is not None:
        d = max(1, int(round(f.param('bounce_s') / fs.period)))
        j = k - edge[0]
        if j < 2 * f.param('count') * d:
            return edge[1] if (j // d) % 2 == 0 else not edge[1]
    return c


#: The detector models (on the raw contact condition, a bool), in the order applied.
DETECTOR_MODELS: Dict[str, Callable] = {
    'detector_delay': _detector_delay, 'detector_missed': _detector_missed,
    'detector_chatter': _detector_chatter,
    'detector_stuck_closed': lambda fs, i, k, c: True,
    'detector_stuck_open': lambda fs, i, k, c: False}


def _servo_delay(fs, i, k, v):
    buf = fs._state[i].setdefault('buf', [v] * fs.faults[i].param('samples'))
    buf.append(v)
    return buf.pop(0)


#: The servo valve models of the command voltage (V); ``servo_stuck`` acts on the spool
#: (:data:`CONDITION_MODELS`).
SERVO_MODELS: Dict[str, Callable] = {
    'servo_delay': _servo_delay,
    'servo_gain': lambda fs, i, k, v: v * fs.faults[i].param('gain')}


def _supply_drop(fs, i, k, cond):
    f = fs.faults[i]
    ramp = f.param('ramp_s')
    frac = 1.0 if ramp <= 0.0 else min(1.0, (k - fs._window[i][0]) * fs.period / ramp)
    cond[0] *= 1.0 - frac * (1.0 - f.param('scale'))


def _leakage(fs, i, k, cond):
    cond[1] *= fs.faults[i].param('scale')


def _oil_step(fs, i, k, cond):
    cond[2] += fs.faults[i].param('step_c')


def _servo_stuck(fs, i, k, cond):
    cond[3] = True


#: The plant conditions' models: each updates ``[supply_scale, leakage_scale, oil_offset_c,
#: spool_stuck]`` in place (several drops multiply, offsets add).
CONDITION_MODELS: Dict[str, Callable] = {
    'supply_drop': _supply_drop, 'leakage': _leakage, 'oil_step': _oil_step,
    'servo_stuck': _servo_stuck}


def _wire_delay(fs, i, k, stream, arrival, copies):
    return arrival + fs.faults[i].param('samples'), copies, True


def _wire_duplicate(fs, i, k, stream, arrival, copies):
    if uniform(stream, k) < fs.faults[i].param('rate'):
        return arrival, copies + 1, True
    return arrival, copies, False


def _wire_drop(fs, i, k, stream, arrival, copies):
    if uniform(stream, k) < fs.faults[i].param('rate'):
        return arrival, 0, True
    return arrival, copies, False


#: The wire models: ``(fs, i, k, stream, arrival, copies) -> (arrival, copies, changed)``.
WIRE_MODELS: Dict[str, Callable] = {
    'wire_delay': _wire_delay, 'wire_duplicate': _wire_duplicate, 'wire_drop': _wire_drop}

_ORDER = {n: i for i, n in enumerate(tuple(LASER_MODELS) + tuple(DETECTOR_MODELS))}


class FaultSet:
    """
    The faults one block hosts, applied sample by sample (pure models, explicit state).

    ``FaultSet(faults, block, sample_time_s)`` keeps the faults of ``faults`` that ``block``
    applies (:attr:`Fault.hosts`). Every call takes the core time and the period (``k =
    round(time / period)``); a model's randomness depends on the fault and ``k`` only. Calls are
    expected once per sample, in sample order, for the models the block has:

    * :meth:`laser` (plant emulator): measured lift -> faulty measured lift;
    * :meth:`contact` (a detector): raw contact condition -> faulty contact;
    * :meth:`command` (plant emulator): servo command voltage -> voltage at the servo valve;
    * :meth:`conditions` (plant emulator): ``(supply_scale, leakage_scale, oil_offset_c,
      spool_stuck)`` for :meth:`ceva_ros.core.plant.CevaPlant.set_conditions`;
    * :meth:`deliveries` (a producer): a wire's output at ``k`` -> ``[(arrival sample, value)]``
      (``[(k + 1, value)]`` without a fault: the one-sample wire of docs/architecture.md);
    * :meth:`crashed`: the block is down.

    :attr:`onsets` maps each fault's index in :attr:`faults` to the first sample at which it
    changed an output (the onset of its effect).
    """

    def __init__(self, faults: Iterable[Fault], block: str, sample_time_s: float = 1e-3):
        if block not in BLOCKS:
            raise ValueError(f'block={block!r} not allowed: one of {", ".join(BLOCKS)}')
        if not sample_time_s > 0.0:
            raise ValueError(f'parameter sample_time_s={sample_time_s!r} out of range: '
                             'allowed (0, inf) s')
        self.block = block
        self.period = sample_time_s
        self.faults: Tuple[Fault, ...] = ()
        self._state: List[Dict[str, Any]] = []
        self.onsets: Dict[int, int] = {}
        self.replace(faults)
        self._laser_last = math.nan

    def replace(self, faults: Iterable[Fault]) -> None:
        """Take a new fault list (run-time injection); faults kept keep their model state."""
        mine = [f for f in faults if self.block in f.hosts]
        old = dict(zip(self.faults, self._state))
        old_onsets = {self.faults[i]: k for i, k in self.onsets.items()}
        self.faults = tuple(mine)
        self._state = [old.get(f, {}) for f in mine]
        self.onsets = {i: old_onsets[f] for i, f in enumerate(mine) if f in old_onsets}
        ts = self.period
        self._window = [(f.start_sample(ts), f.end_sample(ts)) for f in mine]
        self._streams = [stream_of(f'{f.name}@{f.target}#{i}', f.seed)
                         for i, f in enumerate(mine)]
        self._by_model: Dict[str, List[int]] = {}
        for i in sorted(range(len(mine)), key=lambda i: _ORDER.get(mine[i].name, 0)):
            self._by_model.setdefault(mine[i].ftype.model, []).append(i)

    def __bool__(self) -> bool:
        """Return True when the block hosts any fault."""
        return bool(self.faults)

    # -- what is active --------------------------------------------------------------------
    def _on(self, i: int, k: int) -> bool:
        a, b = self._window[i]
        return k >= a and (b is None or k < b)

    def active(self, time: float, period: Optional[float] = None) -> Tuple[Fault, ...]:
        """Return the faults active at core time ``time`` (for a faults/active topic)."""
        k = int(round(time / (period or self.period)))
        return tuple(f for i, f in enumerate(self.faults) if self._on(i, k))

    def onset_sample(self, fault: Fault) -> Optional[int]:
        """Return the first sample at which ``fault`` changed an output (None: not yet)."""
        for i, f in enumerate(self.faults):
            if f == fault and i in self.onsets:
                return self.onsets[i]
        return None

    def _effect(self, i: int, k: int) -> None:
        if i not in self.onsets:
            self.onsets[i] = k

    def _active_of(self, model: str, k: int) -> List[int]:
        return [i for i in self._by_model.get(model, ()) if self._on(i, k)]

    # -- laser -----------------------------------------------------------------------------
    def laser(self, time: float, period: float, lift_m: float) -> float:
        """Apply the active laser faults to a measured lift ``x_m`` (m); NaN = sample lost."""
        k = round(time / period)
        value = lift_m
        for i in self._active_of('laser', k):
            before = value
            value = LASER_MODELS[self.faults[i].name](self, i, k, value)
            if not (value == before or (value != value and before != before)):
                self._effect(i, k)
        self._laser_last = value
        return value

    # -- detectors -------------------------------------------------------------------------
    def contact(self, time: float, period: float, raw: bool) -> bool:
        """Apply the active detector faults to the raw contact condition of this sample."""
        k = round(time / period)
        value = bool(raw)
        for i in self._by_model.get('detector', ()):
            if not self._on(i, k):
                self._state[i].clear()
                continue
            before = value
            value = DETECTOR_MODELS[self.faults[i].name](self, i, k, value)
            if value != before:
                self._effect(i, k)
        return value

    # -- servo valve and hydraulics ------------------------------------------------------------
    def command(self, time: float, period: float, command_v: float) -> float:
        """Apply the active servo delay and gain faults to the command voltage (V)."""
        k = round(time / period)
        value = command_v
        for i in self._by_model.get('servo', ()):
            if not self._on(i, k):
                self._state[i].clear()
                continue
            model = SERVO_MODELS.get(self.faults[i].name)
            if model is None:
                continue
            before = value
            value = model(self, i, k, value)
            if value != before:
                self._effect(i, k)
        return value

    def conditions(self, time: float, period: float) -> Tuple[float, float, float, bool]:
        """
        Return ``(supply_scale, leakage_scale, oil_offset_c, spool_stuck)`` at this sample.

        Supply drop: ``P_s`` scaled by ``scale``, linearly from 1 over ``ramp_s`` after the
        start (a step when 0); leakage ``C`` scaled; the oil temperature offset; the spool
        stuck (servo_stuck). Several drops multiply, offsets add.
        """
        k = round(time / period)
        cond = [1.0, 1.0, 0.0, False]
        for i in self._by_model.get('hydraulics', []) + self._by_model.get('servo', []):
            if not self._on(i, k):
                continue
            model = CONDITION_MODELS.get(self.faults[i].name)
            if model is None:
                continue
            model(self, i, k, cond)
            self._effect(i, k)
        return cond[0], cond[1], cond[2], cond[3]

    # -- wires and crashes -----------------------------------------------------------------
    def deliveries(self, wire: str, k: int, value: Any) -> List[Tuple[int, Any]]:
        """
        Return the deliveries ``[(arrival sample, value)]`` of output ``wire`` at sample ``k``.

        Nominal: ``[(k + 1, value)]``. Delay: arrival ``+ samples``; duplication (at its rate):
        delivered twice at that arrival; drop (at its rate): nothing. Draws depend on the
        fault, the wire and ``k`` only.
        """
        idx = self._by_model.get('wire')
        if not idx:
            return [(k + 1, value)]
        arrival, copies = k + 1, 1
        for i in idx:
            f = self.faults[i]
            if not self._on(i, k) or (f.target != '*' and f.target != wire):
                continue
            stream = self._streams[i] ^ zlib.crc32(wire.encode())
            arrival, copies, changed = WIRE_MODELS[f.name](self, i, k, stream, arrival, copies)
            if changed:
                self._effect(i, k)
        return [(arrival, value)] * copies

    def crashed(self, time: float, period: float) -> bool:
        """Return True while a crash of the block is active."""
        k = round(time / period)
        for i in self._by_model.get('crash', ()):
            if self._on(i, k):
                self._effect(i, k)
                return True
        return False


def fault_sets(faults: Sequence[Fault], sample_time_s: float = 1e-3) -> Dict[str, FaultSet]:
    """Return a :class:`FaultSet` per block of :data:`ceva_ros.core.wiring.BLOCKS`."""
    return {b: FaultSet(faults, b, sample_time_s) for b in BLOCKS}
