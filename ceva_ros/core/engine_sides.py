"""
The engine's bench in two sides: the emulated hardware and the MicroAutoBox, every valve each.

The node graph runs a whole engine (:mod:`ceva_ros.core.engine_bench`) as the paper's bench is
split (Figures 4, 12): the **hardware** side holds every valve's plant emulator (with its
laser) and its open and close detectors; the **controller** side (the MicroAutoBox) every
valve's damping identifier and timing controller, and the engine's timing generator (one
:class:`ceva_ros.core.engine.ValveEcu` per valve). Each side is one :class:`EngineSide`: per
sample it runs the steps of its blocks (:mod:`ceva_ros.core.steps`, the same per-sample code as
the offline bench) for every valve, wired among themselves one sample apart as the offline
bench wires them, and takes and gives the wires that cross to the other side by valve:

=============================== ==================== =====================================
wire (per valve)                from                 to
=============================== ==================== =====================================
``servo_command``               controller           hardware (plant, detectors)
``laser_lift``                  hardware (laser)     controller (identifier, controller)
``open_detector_state``         hardware             controller
``close_detector_state``        hardware             controller
=============================== ==================== =====================================

``step(k, inputs)`` takes, per crossing wire, the tuple of the other side's values of sample
``k - 1`` (one per valve, in :attr:`EngineSide.names` order), None before that wire's first
sample (each step then sees its own default, as a node does) or
:data:`ceva_ros.core.steps.LOST` (lost: every valve's consumer enters its safe state), and
returns, per wire it gives, the tuple of every valve's value of sample ``k``. No clock is read:
``k`` is the sample of the core's frame (``t = k Ts``).

Each side keeps, per valve, its steps' records by sample (:attr:`EngineSide.rows`: ``(k, ...)``
in the order of :data:`ceva_ros.core.bench.TRACE_BLOCKS`), and :func:`merge_rows` joins the two
sides' rows into the valve benches of an :class:`ceva_ros.core.engine_bench.EngineBench`, whose
report is then the offline engine's, computed from what the graph ran. The engine's run-time
changes (cylinders deactivated or fired again, timings) are the controller side's (its ECU): it
applies each at its sample, before running it, as the offline engine does, so a lockstep run
gives the offline cycles exactly.
"""

from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from ceva_ros.core.bench import TRACE_BLOCKS
from ceva_ros.core.steps import LOST

#: The blocks of each side, in :data:`ceva_ros.core.bench.TRACE_BLOCKS` order.
SIDES: Dict[str, Tuple[str, ...]] = {
    'engine_hardware': TRACE_BLOCKS[:3],
    'engine_controller': TRACE_BLOCKS[3:],
}

#: The wires that cross between the sides (per valve), in message order.
CROSSING = ('servo_command', 'laser_lift', 'open_detector_state', 'close_detector_state')


class EngineSide:
    """
    One side of an engine's bench, every valve (see the module docstring).

    ``engine``: the :class:`ceva_ros.core.engine_bench.EngineBench` whose valve benches hold the
    steps (built, not run); ``side``: a key of :data:`SIDES`.
    """

    def __init__(self, engine, side: str):
        if side not in SIDES:
            raise ValueError(f'side={side!r} not allowed: one of {", ".join(SIDES)}')
        self.engine = engine
        self.side = side
        self.blocks = SIDES[side]
        self.names: List[str] = [v.name for v in engine.valves]
        self.Ts = engine.Ts
        self.steps = [tuple(engine.benches[n].steps[b] for b in self.blocks)
                      for n in self.names]
        first = self.steps[0]
        made = {w for s in first for w in s.outputs}
        #: crossing wires the side takes and gives, in :data:`CROSSING` order
        self.takes = tuple(w for w in CROSSING if any(w in s.inputs for s in first)
                           and w not in made)
        self.gives = tuple(w for w in CROSSING if w in made)
        n = len(self.names)
        self._cur: List[Dict[str, Any]] = [{} for _ in range(n)]
        self._nxt: List[Dict[str, Any]] = [{} for _ in range(n)]
        self._first = True
        #: per valve, the records by sample: ``(k, record of each block of the side)``
        self.rows: List[List[tuple]] = [[] for _ in range(n)]
        #: the run-time changes still to apply (controller side: its ECUs'), by sample
        self._stops = [(k, c) for k, c in engine._stops() if c is not None] \
            if 'ecu_timing_generator' in self.blocks else []
        self.k: Optional[int] = None

    def _apply_due(self, k: int) -> None:
        stops = self._stops
        while stops and stops[0][0] <= k:
            _, change = stops.pop(0)
            self.engine.apply(change)

    def apply_now(self, change) -> Dict[str, int]:
        """Apply a run-time change before the next sample (controller side); see ``apply``."""
        return self.engine.apply(change)

    def step(self, k: int, inputs: Mapping[str, Any]) -> Dict[str, tuple]:
        """Run sample ``k`` of every valve; return the crossing wires it gives, by valve."""
        if self._stops:
            self._apply_due(k)
        t = k * self.Ts
        ts = self.Ts
        gives = self.gives
        cols: Dict[str, list] = {w: [] for w in gives}
        appends = [cols[w].append for w in gives]
        takes = self.takes
        first = self._first
        self._first = False
        missing = () if first else tuple(w for w in takes if inputs.get(w) is None)
        for i, steps in enumerate(self.steps):
            cur, nxt = self._cur[i], self._nxt[i]
            if not first:
                for w in takes:
                    x = inputs.get(w)
                    if x is not None:
                        cur[w] = x if x is LOST else x[i]
            if first or missing:
                recs = []
                for s in steps:
                    if first:
                        view = {w: s.defaults[w] for w in s.inputs}
                    else:
                        view = dict(cur)
                        view.update((w, s.defaults[w]) for w in s.inputs if w in missing)
                    recs.append(s.step(k, t, ts, view, nxt))
                rec = tuple(recs)
            else:
                rec = tuple(s.step(k, t, ts, cur, nxt) for s in steps)
            self.rows[i].append((k,) + rec)
            for w, add in zip(gives, appends):
                add(nxt[w])
            self._cur[i], self._nxt[i] = nxt, cur
        self.k = k
        return {w: tuple(c) for w, c in cols.items()}


def merge_rows(engine, hardware: Sequence[Sequence[tuple]],
               controller: Sequence[Sequence[tuple]]) -> Dict[str, int]:
    """
    Give each valve bench of ``engine`` the rows the two sides ran; return the samples held.

    ``hardware`` / ``controller``: per valve (in ``engine.valves`` order) the sides'
    :attr:`EngineSide.rows`. The rows are joined by sample, from the first sample both sides
    ran to the last; a sample one side did not run (skipped in real time) holds that side's
    previous record, and is counted per side in the result (``{'engine_hardware': n, ...}``).
    """
    held = {'engine_hardware': 0, 'engine_controller': 0}
    for v, hw, ctl in zip(engine.valves, hardware, controller):
        if not hw or not ctl:
            engine.benches[v.name]._rows = []
            continue
        k0 = max(hw[0][0], ctl[0][0])
        k1 = min(hw[-1][0], ctl[-1][0])
        rows = []
        ih = ic = 0
        h = c = None
        for k in range(k0, k1 + 1):
            while ih < len(hw) and hw[ih][0] <= k:
                h = hw[ih]
                ih += 1
            while ic < len(ctl) and ctl[ic][0] <= k:
                c = ctl[ic]
                ic += 1
            if h[0] != k:
                held['engine_hardware'] += 1
            if c[0] != k:
                held['engine_controller'] += 1
            rows.append((k,) + h[1:] + c[1:])
        engine.benches[v.name]._rows = rows
        engine.benches[v.name].k = k1 + 1
    n = max(len(engine.valves), 1)
    engine.k = max((len(b._rows) for b in engine.benches.values()), default=0)
    return {side: count // n for side, count in held.items()}
