"""
The offline bench: the six blocks' steps in one loop, wired as the node graph is.

Figure 11's loop, one ``step`` per sample Ts. The blocks are the steps of
:mod:`ceva_ros.core.steps` (the same per-sample code the nodes run), built from
:func:`ceva_ros.core.wiring.scenario_parameters`; their wires are those of
:data:`ceva_ros.core.wiring.WIRES`, each with the node graph's one-sample delay: at sample k
every step takes what its producers gave at sample k-1 and gives its own outputs for k. The
plant at sample k integrates the command given at k-1 over [(k-1) Ts, k Ts] (so the command a
controller issues at sample k acts on the valve from k Ts on, exactly as on the MicroAutoBox).
Before a wire's first sample each step sees its own default (the plant a de-energised servo,
the detectors lift 0 and 0 V, the controller no schedule, no detector state and b_hat unknown).

Per-cycle results (:mod:`ceva_ros.core.evaluation`) are taken from plant truth (the bench's
actual valve events) and from what the blocks gave (elapsed times, K, b_hat), so the same
figures can be computed from a recording of the node graph.

Faults (:mod:`ceva_ros.core.faults`): ``Bench(scenario, faults=[...])`` runs the same loop with
its wires as delivery queues (producer-side wire faults: drop, delay, duplication) and the lost
inputs of the node graph emulated (a value not refreshed for ``input_timeout_s`` reaches its
consumers as :data:`ceva_ros.core.steps.LOST`: the plant de-energises the servo valve, the
detectors and the identifier hold their output, the controller gets None / nan); each step
applies its block's injected faults (laser, detectors' contacts, servo valve, hydraulics); a
crashed block is down (publishes nothing) and restarts from its initial state; and the monitors
of :mod:`ceva_ros.core.monitors` run where the node graph has them: a
:class:`~ceva_ros.core.monitors.WireMonitor` per consumed wire and the
:class:`~ceva_ros.core.monitors.SensorMonitor` of the timing controller's step (which also
takes the laser lift), whose findings make the controller fall back (``degraded``). With
``faults=[]`` the same loop runs the monitors on a healthy bench (and gives the same results as
without faults while they raise nothing). :meth:`Bench.monitor_events` lists every raise and
clear, :meth:`Bench.fault_cycles` the per-cycle results with what was active and what was
detected.

``steps={'timing_controller': MyStep}`` runs a user's own step class (the interface of
:class:`ceva_ros.core.steps.BlockStep`) in a block's place.
"""

import functools
import gc
import math
from typing import Any, Callable, Dict, List, Mapping, Optional

from ceva_ros.core.evaluation import (  # noqa: F401 (the bench's results, importable here)
    EVAL_KEYS, evaluate_cycles, plant_events, summarize, TRACE_KEYS)
from ceva_ros.core.faults import CONSUMED_WIRES, Fault, fault_sets
from ceva_ros.core.monitors import MonitorConfig, WireMonitor, WireMonitorConfig
from ceva_ros.core.scenario import Reference, REFERENCE_TEMP_C, Scenario  # noqa: F401
from ceva_ros.core.steps import LOST, make_step
from ceva_ros.core.wiring import inputs_of, scenario_parameters, WIRES
import numpy as np

#: The node graph's default ``input_timeout_s``: an input not refreshed this long is lost.
INPUT_TIMEOUT_S = 0.02
#: Inputs the timing controller's monitors watch: its own, and the laser lift (the sensor
#: monitor's third sensor; the node graph needs that extra subscription).
CONTROLLER_WATCHED = inputs_of('timing_controller')  # its own and the laser lift
#: The blocks of a trace row, in order: ``(k, plant emulator, open detector, close detector,
#: identifier, ECU, controller records)`` (the order the steps run in each sample; with every
#: wire one sample long, the order changes nothing).
TRACE_BLOCKS = ('plant_emulator', 'open_detector', 'close_detector', 'damping_identifier',
                'ecu_timing_generator', 'timing_controller')
#: The cores a bench exposes as attributes, by the block whose step holds them.
_CORES = {'emulator': 'plant_emulator', 'det_open': 'open_detector',
          'det_close': 'close_detector', 'identifier': 'damping_identifier',
          'ecu': 'ecu_timing_generator', 'controller': 'timing_controller'}
_PLANT, _CONTROLLER = 1, 6  # their places in a row


def _core_attribute(name: str) -> property:
    block = _CORES[name]

    def get(self):
        return self.steps[block].core

    def put(self, core):
        self.steps[block].set_core(core)
    return property(get, put, doc=f'The core of the {block} step (settable: a stand-in).')


class Bench:
    """
    The wired steps of one scenario; ``step()`` advances one sample.

    ``trace`` lists per-sample records, ``cycles()`` evaluates the per-cycle results.
    ``faults``: None runs without faults or monitors; a list (even empty) runs with the
    delivery queues, the lost inputs and the monitors (see the module docstring);
    ``monitor_config`` configures the sensor monitor. ``steps`` maps blocks to step factories
    (``factory(values, period)``, e.g. a :class:`ceva_ros.core.steps.BlockStep` subclass)
    that replace the built-in ones; ``params`` block -> parameter values over the scenario's
    (``'*'``: every block). The blocks' cores are attributes: ``emulator`` (its
    ``plant`` and ``laser`` too), ``det_open``, ``det_close``, ``identifier``, ``ecu``,
    ``controller``; their steps are ``steps[block]``.
    """

    emulator = _core_attribute('emulator')
    det_open = _core_attribute('det_open')
    det_close = _core_attribute('det_close')
    identifier = _core_attribute('identifier')
    ecu = _core_attribute('ecu')
    controller = _core_attribute('controller')

    def __init__(self, scenario: Scenario, reference: Optional[Reference] = None,
                 faults: Optional[List[Fault]] = None,
                 monitor_config: Optional[MonitorConfig] = None,
                 steps: Optional[Mapping[str, Callable]] = None,
                 params: Optional[Mapping[str, Mapping[str, Any]]] = None):
        self.scenario = sc = scenario
        ts = sc.sample_time_s
        self.Ts = ts
        self.reference = reference if reference is not None else reference_for(scenario)
        values = scenario_parameters(sc, self.reference)
        for block, extra in (params or {}).items():  # (a user's block class's own, say)
            target = [b for b in values if b != '*'] if block == '*' else [block]
            for b in target:
                values.setdefault(b, {}).update(extra)
        self._values = values
        factories = dict(steps or {})
        unknown = sorted(set(factories) - set(TRACE_BLOCKS))
        if unknown:
            raise ValueError(f'steps: {", ".join(unknown)} not a block; one of '
                             f'{", ".join(TRACE_BLOCKS)}')
        #: the step of each block (:mod:`ceva_ros.core.steps`), in trace order
        self.steps = {b: make_step(b, values[b], ts, factories.get(b)) for b in TRACE_BLOCKS}
        produced = {w for s in self.steps.values() for w in s.outputs}
        for s in self.steps.values():
            missing = [w for w in s.inputs if w not in produced]
            if missing:
                raise ValueError(f'step of {s.block}: no step gives {", ".join(missing)}')
        self.k = 0
        self._rows: List[tuple] = []
        self._events: List[Dict[str, Any]] = []
        self._events_seen = 0
        self.faults: Optional[tuple] = None if faults is None else tuple(faults)
        order = tuple(self.steps.values())
        if self.faults is None:
            self._net = None
            self._runs = tuple(s.step for s in order)
            self._cur: Dict[str, Any] = {}
            self._nxt: Dict[str, Any] = {}
            self._first = True  # sample 0: every wire on its consumers' defaults
        else:
            self._net = _DeliveryWires(self, order, monitor_config)
            self._runs = self._net.runs
            self._cur = self._nxt = self._net.view
            self._first = False

    @property
    def plant(self):
        """Return the plant emulator's plant, a :class:`ceva_ros.core.plant.CevaPlant`."""
        return self.emulator.plant

    @property
    def laser(self):
        """Return the plant emulator's laser, a :class:`ceva_ros.core.sensors.LaserSensor`."""
        return self.emulator.laser

    # -- one sample ----------------------------------------------------------------------------
    def step(self) -> Dict[str, Any]:
        """Sample k: every block from the previous sample's outputs; return its trace record."""
        self._advance(1)
        return self._record(self._rows[-1])

    def _advance(self, n: int) -> None:
        """
        Run ``n`` samples (the loop of :meth:`step` without building its record).

        Each sample appends one row ``(k, ...)`` of the steps' records in :data:`TRACE_BLOCKS`
        order (immutable outputs, so a row is cheap); the trace records and the columns are
        built from the rows when asked for.

        Python's cyclic garbage collector is paused meanwhile (and restored after): the rows
        are tuples of NamedTuples, which it tracks and would scan again and again as they pile
        up (about 3 % of the plant's time), and the loop creates no reference cycles. After the
        loop, what it made goes straight to the collector's oldest generation
        (``gc.freeze()`` then ``gc.unfreeze()``, no scan): the rows live as long as the bench,
        so the young collections that would scan them next could not free them anyway.
        """
        paused = gc.isenabled()
        gc.disable()
        try:
            if n > 0 and self._first:  # each step on its own defaults (no wire has a sample)
                self._first = False
                self._samples(1, tuple(_on_defaults(s) for s in self.steps.values()))
                n -= 1
            if n > 0:
                self._samples(n, self._runs)
        finally:
            gc.freeze()
            gc.unfreeze()
            if paused:
                gc.enable()

    def _samples(self, n: int, runs) -> None:
        """
        Run ``n`` samples of every step (the loop), wired by :data:`WIRES` one sample apart.

        Each run takes ``(k, t, Ts, view, out)``: ``view`` maps every wire to what its
        consumers have at sample k, ``out`` takes the outputs of k. Without faults the two
        dicts swap after each sample (what was given at k is what is seen at k + 1); with faults
        both are the delivery wires' view, which :meth:`_DeliveryWires.begin` fills from the
        delivery queues before each sample, and the runs queue their outputs themselves.
        """
        rows = self._rows
        append = rows.append
        ts = self.Ts
        cur, nxt = self._cur, self._nxt
        begin = None if self._net is None else self._net.begin
        r0, r1, r2, r3, r4, r5 = runs
        k = self.k
        for k in range(k, k + n):
            t = k * ts
            if begin is not None:
                begin(k, t)
            append((k, r0(k, t, ts, cur, nxt), r1(k, t, ts, cur, nxt), r2(k, t, ts, cur, nxt),
                    r3(k, t, ts, cur, nxt), r4(k, t, ts, cur, nxt), r5(k, t, ts, cur, nxt)))
            cur, nxt = nxt, cur
        self.k = k + 1
        self._cur, self._nxt = cur, nxt

    def _record(self, row) -> Dict[str, Any]:
        """Return the trace record (a dict of :data:`TRACE_KEYS`) of one row."""
        if isinstance(row, dict):
            return row
        k, po, do, dc, idt, ecu, ctl = row
        return {'k': k, 't': k * self.Ts, 'oil_temp_c': po.oil_temp_c, 'lift': po.lift_m,
                'velocity': po.velocity_mps, 'laser': po.laser_m, 'command_v': ctl.command_v,
                'b_hat': idt.b_hat, 'adapting': idt.adapting, 'K': ctl.k,
                'adv_open': ctl.k_open, 'adv_close': ctl.k_close, 'contact_open': do.contact,
                'contact_close': dc.contact,
                'elapsed_open': do.elapsed_s if do.event else math.nan,
                'elapsed_close': dc.elapsed_s if dc.event else math.nan,
                'ecu_cycle': ecu.cycle_index, 'ecu_open_cmd': ecu.desired_open_cmd_sample,
                'ecu_close_cmd': ecu.desired_close_cmd_sample,
                'rpm_limited': ctl.rpm_limited, 'saturated': ctl.saturated}

    @property
    def trace(self) -> List[Dict[str, Any]]:
        """Return the per-sample records (dicts of :data:`TRACE_KEYS`), built on first use."""
        tr = self.__dict__.setdefault('_trace', [])
        rows = self._rows
        if len(tr) < len(rows):
            tr.extend(self._record(r) for r in rows[len(tr):])
        return tr

    @trace.setter
    def trace(self, value: List[Dict[str, Any]]) -> None:
        self._trace = list(value)
        self._rows = list(self._trace)

    @property
    def events(self) -> List[Dict[str, Any]]:
        """Return the valve's events so far (full lift, seat, seat impact: plant truth)."""
        rows, events = self._rows, self._events
        ts = self.Ts
        for i in range(self._events_seen, len(rows)):
            row = rows[i]
            if not isinstance(row, dict):
                plant_events(row[0], row[0] * ts, row[_PLANT], events)
        self._events_seen = len(rows)
        return events

    @events.setter
    def events(self, value: List[Dict[str, Any]]) -> None:
        self._events = list(value)
        self._events_seen = len(self._rows)

    # -- faults and monitors -------------------------------------------------------------------
    @property
    def fault_sets(self):
        """Return the injected faults of each block (:class:`ceva_ros.core.faults.FaultSet`)."""
        return self._net.fault_sets if self._net is not None else {}

    @property
    def wire_monitors(self) -> Dict[str, WireMonitor]:
        """Return the wire monitor of each consumed wire (its consumers see one delivery)."""
        return self._net.monitors if self._net is not None else {}

    @property
    def input_timeout_samples(self) -> int:
        """Return ``input_timeout_s`` in samples: an input not refreshed this long is lost."""
        return int(round(INPUT_TIMEOUT_S / self.Ts))

    @property
    def sensor_monitor(self):
        """Return the timing controller's sensor monitor (None without faults)."""
        return getattr(self.steps['timing_controller'], 'monitor', None)

    @property
    def degraded_log(self) -> List[tuple]:
        """Return each change of the inputs the controller's monitors degrade, ``(k, {...})``."""
        return getattr(self.steps['timing_controller'], 'degraded_log', [])

    def monitor_events(self) -> List[Dict[str, Any]]:
        """
        Every raise and clear of a monitor fault, in sample order.

        Each is ``{'k', 't', 'host', 'name', 'event' ('raised' | 'cleared'), 'text'}``; the
        host is the block whose monitor it is (a wire monitor: the wire's consumers).
        """
        if self.faults is None:
            return []
        out = []
        for key, mon in self.wire_monitors.items():
            host = ','.join(WIRES[key].consumers)
            out.extend((k, host, name, ev, text) for k, name, ev, text in mon.log)
        ctl = self.steps['timing_controller']
        for mon in (ctl.monitors() if hasattr(ctl, 'monitors') else ()):
            out.extend((k, 'timing_controller', name, ev, text) for k, name, ev, text in mon.log)
        out.sort(key=lambda e: (e[0], e[2], e[3]))
        return [{'k': k, 't': k * self.Ts, 'host': host, 'name': name, 'event': ev,
                 'text': text} for k, host, name, ev, text in out]

    def detections(self) -> Dict[str, int]:
        """Return the first sample at which each monitor fault name was raised."""
        first: Dict[str, int] = {}
        for e in self.monitor_events():
            if e['event'] == 'raised':
                first.setdefault(e['name'], e['k'])
        return first

    def fault_cycles(self) -> List[Dict[str, Any]]:
        """
        Per-cycle results (:meth:`cycles`) with what was active and what was detected.

        Each row gets ``faults_active`` (labels of the injected faults active at any sample of
        the cycle, from its rising command edge to the next one), ``detected`` (monitor fault
        names active during the cycle), ``raised`` (``{name: time s}`` first raised in it) and
        ``fallback`` (the controller's fallback at the cycle's rising edge, '' if none).
        """
        rows = self.cycles()
        if self.faults is None:
            return rows
        ts = self.Ts
        events = self.monitor_events()
        fallback = [r[_CONTROLLER].fallback for r in self._rows]
        for i, row in enumerate(rows):
            a = int(round(row['command_open_s'] / ts))
            b = int(round(rows[i + 1]['command_open_s'] / ts)) if i + 1 < len(rows) \
                else self.k
            row['faults_active'] = sorted(
                f.label for f in self.faults if f.start_sample(ts) < b
                and (f.end_sample(ts) is None or f.end_sample(ts) > a))
            state, raised = set(), {}
            for e in events:
                if e['k'] >= b:
                    break
                if e['k'] < a:
                    (state.add if e['event'] == 'raised' else state.discard)(e['name'])
                elif e['event'] == 'raised':
                    raised.setdefault(e['name'], e['t'])
            row['detected'] = sorted(state | set(raised))
            row['raised'] = raised
            row['fallback'] = fallback[a] if a < len(fallback) else ''
        return rows

    # -- running -------------------------------------------------------------------------------
    @property
    def cycle_samples(self) -> int:
        """Return the number of samples of one engine cycle (720 deg)."""
        return int(round(120.0 / self.scenario.rpm / self.Ts))

    def total_samples(self) -> int:
        """Return the samples that cover the cycles, the first offset and the last landing."""
        cfg = self.steps['ecu_timing_generator'].core.config
        return int(round(cfg.start_offset_s / self.Ts)) + self.scenario.cycles * \
            self.cycle_samples + 5

    def run(self, progress=None) -> 'Bench':
        """Run the whole scenario; ``progress(k, n)`` is called every 1000 samples if given."""
        n = self.total_samples()
        if progress is None:
            self._advance(n - self.k)
            return self
        while self.k < n:
            self._advance(min(1000 - self.k % 1000, n - self.k))
            if self.k % 1000 == 0:
                progress(self.k, n)
        return self

    # -- results -------------------------------------------------------------------------------
    def columns(self, keys=None) -> Dict[str, list]:
        """Return trace columns as lists (``keys`` of :data:`TRACE_KEYS`, default all)."""
        rows = self._rows
        keys = TRACE_KEYS if keys is None else keys
        if rows and isinstance(rows[0], dict):
            return {key: [self._record(r)[key] for r in rows] for key in keys}
        ts = self.Ts
        nan = math.nan
        get = {
            'k': lambda r: r[0], 't': lambda r: r[0] * ts,
            'oil_temp_c': lambda r: r[1].oil_temp_c, 'lift': lambda r: r[1].lift_m,
            'velocity': lambda r: r[1].velocity_mps, 'laser': lambda r: r[1].laser_m,
            'command_v': lambda r: r[6].command_v, 'b_hat': lambda r: r[4].b_hat,
            'adapting': lambda r: r[4].adapting, 'K': lambda r: r[6].k,
            'adv_open': lambda r: r[6].k_open, 'adv_close': lambda r: r[6].k_close,
            'contact_open': lambda r: r[2].contact, 'contact_close': lambda r: r[3].contact,
            'elapsed_open': lambda r: r[2].elapsed_s if r[2].event else nan,
            'elapsed_close': lambda r: r[3].elapsed_s if r[3].event else nan,
            'ecu_cycle': lambda r: r[5].cycle_index,
            'ecu_open_cmd': lambda r: r[5].desired_open_cmd_sample,
            'ecu_close_cmd': lambda r: r[5].desired_close_cmd_sample,
            'rpm_limited': lambda r: r[6].rpm_limited, 'saturated': lambda r: r[6].saturated,
        }
        return {key: list(map(get[key], rows)) for key in keys}

    def arrays(self) -> Dict[str, np.ndarray]:
        """Return the per-sample trace as numpy arrays, one per field."""
        return {key: np.array(col) for key, col in self.columns().items()}

    def cycles(self) -> List[Dict[str, Any]]:
        """Per-cycle results (see :func:`ceva_ros.core.evaluation.evaluate_cycles`)."""
        return evaluate_cycles(self.columns(EVAL_KEYS), self.events, self.reference, self.Ts)


def _on_defaults(step):
    """Return a run of ``step`` that sees its own defaults on every input (no sample yet)."""
    defaults = {w: step.defaults[w] for w in step.inputs}
    run = step.step

    def first(k, t, ts, cur, nxt):
        return run(k, t, ts, defaults, nxt)
    return first


class _Wire:
    """One delivery wire: deliveries by arrival sample and what its consumers have."""

    __slots__ = ('key', 'value', 'stamp', 'last', 'inbox', 'arrived', 'new')

    def __init__(self, key: str):
        self.key = key
        self.value = None
        self.stamp: Optional[int] = None
        self.last: Optional[int] = None  # the sample of the last delivery (None: none yet)
        self.inbox: Dict[int, list] = {}
        self.arrived: List[int] = []
        self.new = False


class _DeliveryWires:
    """
    The wires of a bench with faults: delivery queues, lost inputs, wire monitors, crashes.

    :meth:`begin` runs before each sample: the blocks that are down (crash faults) and those
    that restart, the deliveries of the sample (a wire's newest value, its arrival stamps for
    the wire monitor and the sensor monitor) and the consumers' view (the value, or
    :data:`LOST` when nothing arrived for ``input_timeout_s``). Each step's run (:meth:`_run`)
    is its step on that view (its defaults on a wire that never delivered), or its down state;
    what it gives goes into the wires' queues through its block's wire faults
    (:meth:`ceva_ros.core.faults.FaultSet.deliveries`). The trace's command is the one the
    plant integrated (0 V while lost).
    """

    def __init__(self, bench: Bench, order, monitor_config: Optional[MonitorConfig]):
        ts = bench.Ts
        self.bench = bench
        self.fault_sets = fault_sets(bench.faults, ts)
        self.timeout = bench.input_timeout_samples
        produced = {w for s in order for w in s.outputs}
        self.wires = {w: _Wire(w) for w in CONSUMED_WIRES if w in produced}
        wcfg = WireMonitorConfig(timeout_samples=self.timeout)
        self.monitors = {w: WireMonitor(w, wcfg) for w in self.wires}
        self.view: Dict[str, Any] = {}
        self.pending = set(self.wires)  # wires without a delivery yet
        self.down: set = set()
        ecu_crash = any(f.name == 'crash' and f.target == 'ecu_timing_generator'
                        for f in bench.faults)
        for step in order:
            step.faults = self.fault_sets.get(step.block)
            if step.block == 'ecu_timing_generator' and ecu_crash and \
                    hasattr(step, 'keep_reference'):
                step.keep_reference()  # the trace's schedule outlives the crash
        det = bench.steps['open_detector'].core.config
        config = monitor_config or MonitorConfig(
            max_lift_m=det.max_lift_m, open_threshold_m=det.open_threshold_m,
            close_threshold_m=det.close_threshold_m)
        for step in order:
            step.use_monitors(config)
        self.steps = {s.block: s for s in order}
        self.runs = tuple(functools.partial(self._run, s) for s in order)

    def begin(self, k: int, t: float) -> None:
        """Before sample ``k``: crashes and restarts, the deliveries, the consumers' view."""
        ts = self.bench.Ts
        down = {b for b, fs in self.fault_sets.items() if fs and fs.crashed(t, ts)}
        for b in self.down - down:
            self.steps[b].restart()
        self.down = down
        view, timeout = self.view, self.timeout
        for key, w in self.wires.items():
            got = w.inbox.pop(k, None)
            w.arrived = []
            w.new = False
            if got:
                for stamp, value in got:
                    w.arrived.append(stamp)
                    if w.stamp is None or stamp > w.stamp:
                        w.stamp, w.value, w.new = stamp, value, True
                w.last = k
                self.pending.discard(key)
            self.monitors[key].update(k, w.arrived)
            view[key] = LOST if w.last is not None and k - w.last > timeout else w.value

    def _run(self, step, k: int, t: float, ts: float, view, _out):
        """Sample ``k`` of one step: down, or its monitors, its step and its deliveries."""
        pending = self.pending
        if pending:
            mine = [w for w in step.inputs if w in pending]
            if mine:
                view = dict(view)
                view.update((w, step.defaults[w]) for w in mine)
        block = step.block
        if block in self.down:
            rec = step.down(k, t, ts, view)
        else:
            if step.observe is not None:
                wires = self.wires
                arrivals = {w: (wires[w].stamp, wires[w].value) for w in step.inputs
                            if wires[w].new}
                found: Dict[str, str] = {}
                for w in step.inputs:
                    found.update(self.monitors[w].active())
                step.observe(k, arrivals, found)
            out: Dict[str, Any] = {}
            rec = step.step(k, t, ts, view, out)
            fs = self.fault_sets[block]
            for key, value in out.items():
                w = self.wires.get(key)
                if w is None:
                    continue
                for arrival, v in (fs.deliveries(key, k, value) if fs else [(k + 1, value)]):
                    w.inbox.setdefault(arrival, []).append((k, v))
        applied = getattr(step, 'applied', None)
        if applied is not None and k > 0:
            self._applied(k - 1, applied)
        return rec

    def _applied(self, k: int, command_v: float) -> None:
        """Record the command the plant got for row ``k`` (integrated over [k Ts, (k + 1) Ts])."""
        rows = self.bench._rows
        if k < len(rows):
            row = rows[k]
            ctl = row[_CONTROLLER]
            if ctl.command_v != command_v:
                on = command_v > 6.0
                rows[k] = row[:_CONTROLLER] + (ctl._replace(command_v=command_v,
                                                            command_on=on),)


def run_scenario(scenario: Scenario, progress=None) -> Bench:
    """Build and run a bench for ``scenario``."""
    return Bench(scenario).run(progress)


@functools.lru_cache(maxsize=32)
def _reference_cached(plant_items, rpm, ts, model) -> Reference:
    sc = Scenario(oil_temp_c=REFERENCE_TEMP_C, rpm=rpm, cycles=3, controller='open-loop',
                  sample_time_s=ts, plant=dict(plant_items), model=model)
    provisional = Reference(6e-3, 5e-3, 6e-3, 5e-3)
    bench = Bench(sc, reference=provisional).run()
    rows = bench.cycles()[1:]
    return Reference(
        opening_time_s=float(np.mean([r['opening_time_ms'] for r in rows])) * 1e-3,
        closing_time_s=float(np.mean([r['closing_time_ms'] for r in rows])) * 1e-3,
        opening_elapsed_s=float(np.median([r['opening_elapsed_ms'] for r in rows])) * 1e-3,
        closing_elapsed_s=float(np.median([r['closing_elapsed_ms'] for r in rows])) * 1e-3)


def reference_for(scenario: Scenario) -> Reference:
    """Return the 40 degC open-loop reference of a scenario's plant (cached)."""
    items = tuple(sorted(scenario.plant.items()))
    return _reference_cached(items, float(scenario.rpm), scenario.sample_time_s, scenario.model)
