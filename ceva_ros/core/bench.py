"""
The offline bench: plant, sensors, identifier, controller and ECU wired as the node graph is.

Figure 11's loop, one ``step`` per sample Ts, with the node graph's exact sample delays: at sample
k every block reads what the others published at sample k-1 (``prev``) and publishes its own
output for k. The plant at sample k integrates the command published at k-1 over
[(k-1) Ts, k Ts] (so the command a controller issues at sample k acts on the valve from k Ts on,
exactly as on the MicroAutoBox). Before the first sample every input holds the node's default
(lift 0, command 0 V, b_hat unknown, no ECU preview, no detector state).

Per-cycle results are taken from plant truth (the bench's actual valve events) and from what the
blocks published (elapsed times, K, b_hat), so the same figures can be computed from a recording
of the node graph.

Faults (:mod:`ceva_ros.core.faults`): ``Bench(scenario, faults=[...])`` runs a separate loop
(the one without faults is untouched) in which every wire is a delivery queue (producer-side
wire faults: drop, delay, duplication), the lost inputs of the node graph are emulated (a
value not refreshed for ``input_timeout_s`` is lost: the plant de-energises the servo valve,
the detectors and the identifier hold their output, the controller gets None / nan), the
blocks' own fault models are applied (laser, detectors' contacts, servo valve, hydraulics), a
crashed block publishes nothing and restarts from its initial state, and the monitors of
:mod:`ceva_ros.core.monitors` run where the node graph has them: a
:class:`~ceva_ros.core.monitors.WireMonitor` per consumed wire and the
:class:`~ceva_ros.core.monitors.SensorMonitor` in the timing controller (which also gets the
laser lift), whose findings make the controller fall back (``degraded``). With ``faults=[]`` the
same loop runs the monitors on a healthy bench (and gives the same results as the plain loop
while they raise nothing). :meth:`Bench.monitor_events` lists every raise and clear,
:meth:`Bench.fault_cycles` the per-cycle results with what was active and what was detected.
"""

import bisect
from dataclasses import asdict, dataclass, field
import functools
import gc
import math
from typing import Any, Dict, List, Optional

from ceva_ros.core.controller import ControllerOutput, MODES
from ceva_ros.core.emulator import oil_temperature
from ceva_ros.core.faults import CONSUMED_WIRES, Fault, fault_sets
from ceva_ros.core.identifier import IdentifierOutput
from ceva_ros.core.monitors import (
    controller_degradation, MonitorConfig, SensorMonitor, WireMonitor, WireMonitorConfig)
from ceva_ros.core.sensors import DetectorOutput
from ceva_ros.core.wiring import (
    inputs_of, make_controller, make_detector, make_ecu, make_identifier, make_plant_emulator,
    scenario_parameters, WIRES)
import numpy as np

#: The 40 degC open-loop valve is the desired profile (section 4.2).
REFERENCE_TEMP_C = 40.0


@dataclass(frozen=True)
class Scenario:
    """
    One bench run: oil temperature (or a cold-start ramp), engine speed, cycles, controller.

    ``ramp_to_c``: when set, the oil warms linearly from ``oil_temp_c`` to ``ramp_to_c`` over
    ``ramp_s`` seconds (a cold start), then stays there. Config overrides are dicts of field
    names of the respective core configs.
    """

    oil_temp_c: float = 40.0
    rpm: float = 1000.0
    cycles: int = 20
    controller: str = 'open-loop'
    model: str = 'nonlinear'
    ramp_to_c: Optional[float] = None
    ramp_s: float = 0.0
    sample_time_s: float = 1e-3
    plant: Dict[str, Any] = field(default_factory=dict)
    identifier: Dict[str, Any] = field(default_factory=dict)
    control: Dict[str, Any] = field(default_factory=dict)
    ecu: Dict[str, Any] = field(default_factory=dict)
    laser: Dict[str, Any] = field(default_factory=dict)
    detector: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.controller not in MODES:
            raise ValueError(f'parameter controller={self.controller!r} not allowed: one of '
                             f'{", ".join(MODES)}')
        if not (isinstance(self.cycles, int) and self.cycles >= 1):
            raise ValueError(f'parameter cycles={self.cycles!r} out of range: allowed [1, inf)')
        if not (self.rpm > 0 and math.isfinite(self.rpm)):
            raise ValueError(f'parameter rpm={self.rpm!r} out of range: allowed (0, inf) rpm')
        if self.ramp_to_c is not None and not self.ramp_s > 0:
            raise ValueError(f'parameter ramp_s={self.ramp_s!r} out of range: a ramp needs '
                             '(0, inf) s')

    def temperature(self, t: float) -> float:
        """Oil temperature at time t (degC)."""
        return oil_temperature(t, self.oil_temp_c, self.ramp_to_c, self.ramp_s)

    def to_dict(self) -> Dict[str, Any]:
        """Plain dict (JSON-friendly)."""
        return asdict(self)


@dataclass(frozen=True)
class Reference:
    """What the 40 degC open-loop valve does: the desired events of section 4.2."""

    opening_time_s: float   # command edge -> full lift (plant truth)
    closing_time_s: float   # command edge -> seat (plant truth)
    opening_elapsed_s: float  # as the open detector measures it (whole samples)
    closing_elapsed_s: float  # as the close detector measures it


#: The node graph's default ``input_timeout_s``: an input not refreshed this long is lost.
INPUT_TIMEOUT_S = 0.02
#: Inputs the timing controller's monitors watch: its own, and the laser lift (the sensor
#: monitor's third sensor; the node graph needs that extra subscription).
CONTROLLER_WATCHED = inputs_of('timing_controller')  # its own and the laser lift
_LOST = object()


class _Wire:
    """One wire of the faulted loop: deliveries by arrival sample and the consumers' value."""

    __slots__ = ('key', 'default', 'value', 'stamp', 'last', 'inbox', 'arrived', 'new')

    def __init__(self, key: str, default: Any):
        self.key = key
        self.default = default
        self.value = default
        self.stamp: Optional[int] = None
        self.last: Optional[int] = None
        self.inbox: Dict[int, list] = {}
        self.arrived: List[int] = []
        self.new = False


_WIRE_DEFAULTS = {'ecu_desired': None, 'servo_command': 0.0, 'valve_state': 0.0,
                  'laser_lift': 0.0, 'open_detector_state': None, 'close_detector_state': None,
                  'b_hat': math.nan}


class Bench:
    """
    The wired blocks of one scenario; ``step()`` advances one sample.

    ``trace`` lists per-sample records, ``cycles()`` evaluates the per-cycle results.
    ``faults``: None runs the plain loop; a list (even empty) runs the faulted loop with the
    monitors (see the module docstring); ``monitor_config`` configures the sensor monitor.
    """

    def __init__(self, scenario: Scenario, reference: Optional[Reference] = None,
                 faults: Optional[List[Fault]] = None,
                 monitor_config: Optional[MonitorConfig] = None):
        self.scenario = sc = scenario
        ts = sc.sample_time_s
        self.Ts = ts
        self.reference = reference if reference is not None else reference_for(scenario)
        values = scenario_parameters(sc, self.reference)
        self.emulator = make_plant_emulator(values['plant_emulator'])
        self.plant = self.emulator.plant
        self.laser = self.emulator.laser
        self.det_open = make_detector(values['open_detector'], 'open')
        self.det_close = make_detector(values['close_detector'], 'close')
        self.identifier = make_identifier(values['damping_identifier'])
        self.ecu = make_ecu(values['ecu_timing_generator'], ts)
        self.controller = make_controller(values['timing_controller'], ts)
        self.k = 0
        # what every block published at the previous sample (node defaults before the first)
        self.prev = {'lift': 0.0, 'laser': 0.0, 'command_v': 0.0, 'b_hat': math.nan,
                     'ecu': None, 'det_open': None, 'det_close': None}
        self.trace: List[Dict[str, Any]] = []
        self.events: List[Dict[str, Any]] = []
        self.faults: Optional[tuple] = None if faults is None else tuple(faults)
        if self.faults is not None:
            self._setup_faulted(values, monitor_config)

    # -- one sample ----------------------------------------------------------------------------
    def step(self) -> Dict[str, Any]:
        """Sample k: every block from the previous sample's outputs; return its trace record."""
        self._advance(1)
        return self._record(self._rows[-1])

    def _advance(self, n: int) -> None:
        """
        Run ``n`` samples (the loop of :meth:`step` without building its record).

        Each sample appends one row ``(k, plant emulator, open detector, close detector,
        identifier, ECU, controller outputs)`` (immutable outputs, so a row is cheap); the trace
        records and the columns are built from the rows when asked for.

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
            if self.faults is not None:
                return self._advance_faulted(n)
            return self._advance_plain(n)
        finally:
            gc.freeze()
            gc.unfreeze()
            if paused:
                gc.enable()

    def _advance_plain(self, n: int) -> None:
        """Run ``n`` samples of the loop without faults (see :meth:`_advance`)."""
        if not hasattr(self, '_rows'):
            self._rows = []
        rows = self._rows
        append = rows.append
        ts = self.Ts
        rpm = float(self.scenario.rpm)
        emu = self.emulator.update
        det_open = self.det_open.update
        det_close = self.det_close.update
        ident_up = self.identifier.update
        ecu_up = self.ecu.update
        ctl_up = self.controller.update
        plant_events = self._plant_events
        half = 0.5 * 12.0  # is_command_on: above half scale of the 12 V command
        p = self.prev
        cmd_v, lift_prev, laser_prev = p['command_v'], p['lift'], p['laser']
        b_prev, ecu_prev = p['b_hat'], p['ecu']
        do_prev, dc_prev = p['det_open'], p['det_close']
        k = self.k
        for k in range(k, k + n):
            t = k * ts
            cmd_on = cmd_v > half
            # plant emulator (+ its laser sensor): integrate [t - Ts, t] with the command of k-1
            pout = emu(t, ts, cmd_v)
            if pout.full_lift_time_s == pout.full_lift_time_s or \
                    pout.seat_time_s == pout.seat_time_s or \
                    pout.landing_velocity_mps == pout.landing_velocity_mps:  # x == x: not nan
                plant_events(k, t, pout)
            # detectors: contacts on the real valve, the command of k-1
            d_open = det_open(t, ts, lift_prev, cmd_on)
            d_close = det_close(t, ts, lift_prev, cmd_on)
            # identifier: laser lift and command of k-1
            ident = ident_up(t, ts, laser_prev, cmd_on)
            # ECU: no inputs
            ecu = ecu_up(t, ts, rpm)
            # controller: ECU preview, detector states and b_hat of k-1
            ctl = ctl_up(t, ts, ecu_prev, do_prev, dc_prev, b_prev)
            append((k, pout, d_open, d_close, ident, ecu, ctl))
            cmd_v, lift_prev, laser_prev, b_prev = ctl.command_v, pout.lift_m, pout.laser_m, \
                ident.b_hat
            ecu_prev, do_prev, dc_prev = ecu, d_open, d_close
        if n > 0:
            self.k = k + 1
            self.prev = {'lift': lift_prev, 'laser': laser_prev, 'command_v': cmd_v,
                         'b_hat': b_prev, 'ecu': ecu_prev, 'det_open': do_prev,
                         'det_close': dc_prev}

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
        if not hasattr(self, '_rows'):
            self._rows = []
        tr = self.__dict__.setdefault('_trace', [])
        rows = self._rows
        if len(tr) < len(rows):
            tr.extend(self._record(r) for r in rows[len(tr):])
        return tr

    @trace.setter
    def trace(self, value: List[Dict[str, Any]]) -> None:
        self._trace = list(value)
        self._rows = list(self._trace)

    # -- the faulted loop ----------------------------------------------------------------------
    def _setup_faulted(self, values, monitor_config: Optional[MonitorConfig]) -> None:
        ts = self.Ts
        self._values = values
        self.fault_sets = fault_sets(self.faults, ts)
        self.input_timeout_samples = int(round(INPUT_TIMEOUT_S / ts))
        self._wires = {w: _Wire(w, _WIRE_DEFAULTS[w]) for w in CONSUMED_WIRES}
        wcfg = WireMonitorConfig(timeout_samples=self.input_timeout_samples)
        #: one wire monitor per consumed wire (its consumers all see the same deliveries)
        self.wire_monitors = {w: WireMonitor(w, wcfg) for w in CONSUMED_WIRES}
        det = self.det_open.config
        self._monitor_config = monitor_config or MonitorConfig(
            max_lift_m=det.max_lift_m, open_threshold_m=det.open_threshold_m,
            close_threshold_m=det.close_threshold_m)
        self.sensor_monitor = SensorMonitor(self._monitor_config)
        self._old_monitors: List[SensorMonitor] = []
        self._shadow_ecu = make_ecu(values['ecu_timing_generator'], ts)
        self._down = set()
        self._last = {'open_detector': None, 'close_detector': None,
                      'damping_identifier': None, 'timing_controller': None}
        self.degraded_log: List[tuple] = []
        self._degraded: Dict[str, str] = {}

    def _rebuild(self, block: str) -> None:
        """Restart a crashed block from its initial state (a restarted node)."""
        v, ts = self._values, self.Ts
        if block == 'open_detector':
            self.det_open = make_detector(v['open_detector'], 'open')
        elif block == 'close_detector':
            self.det_close = make_detector(v['close_detector'], 'close')
        elif block == 'damping_identifier':
            self.identifier = make_identifier(v['damping_identifier'])
        elif block == 'ecu_timing_generator':
            self.ecu = make_ecu(v['ecu_timing_generator'], ts)
        elif block == 'timing_controller':
            self.controller = make_controller(v['timing_controller'], ts)
            self._old_monitors.append(self.sensor_monitor)
            self.sensor_monitor = SensorMonitor(self._monitor_config)
        if block in self._last:
            self._last[block] = None

    def _value(self, w: '_Wire', k: int):
        """Return what a consumer has at sample ``k``: the newest value, or _LOST when stale."""
        if w.last is not None and k - w.last > self.input_timeout_samples:
            return _LOST
        return w.value

    def _advance_faulted(self, n: int) -> None:
        """Run ``n`` samples of the faulted loop (see the module docstring)."""
        if not hasattr(self, '_rows'):
            self._rows = []
        rows = self._rows
        ts = self.Ts
        rpm = float(self.scenario.rpm)
        half = 0.5 * 12.0
        wires = self._wires
        fsets = self.fault_sets
        for k in range(self.k, self.k + n):
            t = k * ts
            down = {b for b, fs in fsets.items() if fs and fs.crashed(t, ts)}
            for b in self._down - down:
                self._rebuild(b)
            self._down = down
            # deliveries of this sample, the wire monitors
            for key, w in wires.items():
                got = w.inbox.pop(k, None)
                w.arrived = []
                w.new = False
                if got:
                    for stamp, value in got:
                        w.arrived.append(stamp)
                        if w.stamp is None or stamp > w.stamp:
                            w.stamp, w.value, w.new = stamp, value, True
                    w.last = k
                self.wire_monitors[key].update(k, w.arrived)
            cmd_w, lift_w, laser_w = wires['servo_command'], wires['valve_state'], \
                wires['laser_lift']
            # plant emulator: the servo valve de-energised while its command is lost, or down
            cmd = self._value(cmd_w, k)
            cmd = None if cmd is _LOST or 'plant_emulator' in down else cmd
            if k > 0:
                self._applied(k - 1, 0.0 if cmd is None else cmd)
            fs = fsets['plant_emulator']
            if fs:
                supply, leak, offset, stuck = fs.conditions(t, ts)
                self.plant.set_conditions(supply, leak, offset)
                self.plant.set_spool_stuck(stuck)
                if cmd is not None:
                    cmd = fs.command(t, ts, cmd)
            pout = self.emulator.update(t, ts, cmd)
            laser = pout.laser_m
            if fs:
                laser = fs.laser(t, ts, laser)
            self._plant_events(k, t, pout)
            # detectors: contacts on the real valve (faulty switches), the command
            lift = self._value(lift_w, k)
            cmd_v = self._value(cmd_w, k)
            outs = {}
            for block, det in (('open_detector', self.det_open),
                               ('close_detector', self.det_close)):
                last = self._last[block]
                if block in down:
                    outs[block] = None
                    continue
                if (lift is _LOST or cmd_v is _LOST) and last is not None:
                    out = last._replace(event=False)
                else:
                    li = 0.0 if lift is _LOST else lift
                    on = (0.0 if cmd_v is _LOST else cmd_v) > half
                    fd = fsets[block]
                    if fd:
                        out = det.update_contact(t, ts, fd.contact(t, ts, det.condition(li)), on)
                    else:
                        out = det.update(t, ts, li, on)
                outs[block] = self._last[block] = out
            # identifier: laser lift and command
            ident = None
            if 'damping_identifier' not in down:
                last = self._last['damping_identifier']
                x = self._value(laser_w, k)
                if (x is _LOST or cmd_v is _LOST) and last is not None:
                    ident = last._replace(adapting=False)
                else:
                    ident = self.identifier.update(
                        t, ts, 0.0 if x is _LOST else x,
                        (0.0 if cmd_v is _LOST else cmd_v) > half)
                self._last['damping_identifier'] = ident
            # ECU (and its schedule for the evaluation, whatever happens to the ECU)
            shadow = self._shadow_ecu.update(t, ts, rpm)
            ecu = None if 'ecu_timing_generator' in down else self.ecu.update(t, ts, rpm)
            # timing controller: its monitors, then the core with what is not lost
            ctl = None
            if 'timing_controller' not in down:
                ctl = self._controller_sample(k, t, wires)
            # publish
            prev_ctl = self._last['timing_controller']
            if ctl is not None:
                self._last['timing_controller'] = ctl
            self._publish(k, 'plant_emulator', down, (('valve_state', pout.lift_m),
                                                      ('laser_lift', laser)))
            for block, key in (('open_detector', 'open_detector_state'),
                               ('close_detector', 'close_detector_state')):
                if outs[block] is not None:
                    self._publish(k, block, down, ((key, outs[block]),))
            if ident is not None:
                self._publish(k, 'damping_identifier', down, (('b_hat', ident.b_hat),))
            if ecu is not None:
                self._publish(k, 'ecu_timing_generator', down, (('ecu_desired', ecu),))
            if ctl is not None:
                self._publish(k, 'timing_controller', down, (('servo_command', ctl.command_v),))
            row_ctl = ctl if ctl is not None else _held_controller(prev_ctl)
            rows.append((k, pout, _held(outs['open_detector'], self._last['open_detector']),
                         _held(outs['close_detector'], self._last['close_detector']),
                         ident if ident is not None else _held_identifier(
                             self._last['damping_identifier']), shadow, row_ctl))
        if n > 0:
            self.k = k + 1

    def _controller_sample(self, k: int, t: float, wires) -> ControllerOutput:
        ts = self.Ts
        prev = self._last['timing_controller']
        mon = self.sensor_monitor
        laser_w = wires['laser_lift']
        o_w, c_w = wires['open_detector_state'], wires['close_detector_state']
        found = mon.update(
            k, (laser_w.stamp, laser_w.value) if laser_w.new else None,
            (o_w.stamp, o_w.value) if o_w.new and o_w.value is not None else None,
            (c_w.stamp, c_w.value) if c_w.new and c_w.value is not None else None,
            (k - 1, prev.command_on) if prev is not None else None)
        watched = dict(found)
        for key in CONTROLLER_WATCHED:
            watched.update(self.wire_monitors[key].active())
        degraded = controller_degradation(watched) if watched else {}
        if degraded != self._degraded:
            self._degraded = degraded
            self.degraded_log.append((k, dict(degraded)))
        ecu = self._value(wires['ecu_desired'], k)
        d_open = self._value(o_w, k)
        d_close = self._value(c_w, k)
        b_hat = self._value(wires['b_hat'], k)
        return self.controller.update(
            t, ts, None if ecu is _LOST else ecu, None if d_open is _LOST else d_open,
            None if d_close is _LOST else d_close, math.nan if b_hat is _LOST else b_hat,
            degraded or None)

    def _publish(self, k: int, block: str, down, outputs) -> None:
        if block in down:
            return
        fs = self.fault_sets[block]
        for key, value in outputs:
            w = self._wires.get(key)
            if w is None:
                continue
            for arrival, v in (fs.deliveries(key, k, value) if fs else [(k + 1, value)]):
                w.inbox.setdefault(arrival, []).append((k, v))

    def _applied(self, k: int, command_v: float) -> None:
        """Record the command the plant got for row ``k`` (integrated over [k Ts, (k + 1) Ts])."""
        rows = self._rows
        if k < len(rows):
            row = rows[k]
            ctl = row[6]
            if ctl.command_v != command_v:
                on = command_v > 6.0
                rows[k] = row[:6] + (ctl._replace(command_v=command_v, command_on=on),)

    def _plant_events(self, k: int, t: float, pout) -> None:
        """Record the valve's events of this sample (full lift, seat, seat impact)."""
        landing = pout.landing_velocity_mps
        top, seat = pout.full_lift_time_s, pout.seat_time_s
        if top == top or seat == seat or landing == landing:  # x == x: not nan
            events = self.events
            if not math.isnan(top):
                events.append({'kind': 'full_lift_time_s', 'time': top, 'k': k,
                               'landing': landing})
            if not math.isnan(seat):
                events.append({'kind': 'seat_time_s', 'time': seat, 'k': k,
                               'landing': landing})
            elif not math.isnan(landing):
                events.append({'kind': 'impact', 'time': t, 'k': k, 'landing': landing})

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
        for mon in self._old_monitors + [self.sensor_monitor]:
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
        fallback = [r[6].fallback for r in self._rows]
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
        cfg = self.ecu.config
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
        rows = self.__dict__.get('_rows', [])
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
        """Per-cycle results (see :func:`evaluate_cycles`)."""
        return evaluate_cycles(self.columns(EVAL_KEYS), self.events, self.reference, self.Ts)


_DET_REST = DetectorOutput(False, False, math.nan, 0, 0)
_IDENT_REST = IdentifierOutput(math.nan, False, math.nan, 0.0, 0.0, 0.0, -1, False)
_CTL_REST = ControllerOutput(0.0, False, 0, 0, 0, 0.0, 0.0, math.nan, math.nan, math.nan,
                             math.nan, False, False, False, False, 'down', '')


def _held(out, last):
    """Return a crashed detector's row: its last output (or the rest state)."""
    if out is not None:
        return out
    return last if last is not None else _DET_REST


def _held_identifier(last):
    return last if last is not None else _IDENT_REST


def _held_controller(last):
    """Return a crashed controller's row: 0 V, K as last seen."""
    if last is None:
        return _CTL_REST
    return last._replace(command_v=0.0, command_on=False, cycle_updated=False)


#: Fields of a trace record (one per sample), as :meth:`Bench.step` returns it.
TRACE_KEYS = ('k', 't', 'oil_temp_c', 'lift', 'velocity', 'laser', 'command_v', 'b_hat',
              'adapting', 'K', 'adv_open', 'adv_close', 'contact_open', 'contact_close',
              'elapsed_open', 'elapsed_close', 'ecu_cycle', 'ecu_open_cmd', 'ecu_close_cmd',
              'rpm_limited', 'saturated')
#: Fields :func:`evaluate_cycles` reads.
EVAL_KEYS = ('k', 'command_v', 'oil_temp_c', 'K', 'adv_open', 'adv_close', 'b_hat',
             'rpm_limited', 'elapsed_open', 'elapsed_close', 'ecu_open_cmd', 'ecu_close_cmd')


def _as_columns(trace) -> Dict[str, list]:
    """Return ``trace`` (a list of records, or a dict of columns) as a dict of columns."""
    if isinstance(trace, dict):
        return trace
    return {key: [r[key] for r in trace] for key in EVAL_KEYS}


def evaluate_cycles(trace, events, reference: Reference, ts: float) -> List[Dict[str, Any]]:
    """
    Per-cycle results from a trace: one row per issued command pulse.

    ``trace`` is a list of per-sample records or a dict of columns (lists of :data:`EVAL_KEYS`),
    at consecutive samples.
    ``opening_event_s`` / ``closing_event_s``: first full-lift arrival after the issued rising
    edge / first seat impact after the issued falling edge (plant truth); a full-lift arrival
    just after the issued falling edge, before the valve seats again, still counts (the closing
    command acts only after the servo's delay), nan when the valve did not reach full lift or
    did not seat before the next rising edge. The desired events are
    the ECU's desired command edges plus the 40 degC open-loop times (``reference``); errors are
    ``actual - desired`` in ms (positive = late). Elapsed times are what the detectors published.
    """
    col = _as_columns(trace)
    ks = col['k']
    if not ks:
        return []
    k0 = ks[0]
    contiguous = ks[-1] - k0 == len(ks) - 1
    pos = None if contiguous else {k: i for i, k in enumerate(ks)}

    def at(k):
        return k - k0 if contiguous else pos[k]

    def has(k):
        return 0 <= k - k0 < len(ks) if contiguous else k in pos
    rising, falling = [], []
    prev = False
    for k, v in zip(ks, col['command_v']):
        on = v > 6.0
        if on != prev:
            (rising if on else falling).append(k)
        prev = on
    tops = [e['time'] for e in events if e['kind'] == 'full_lift_time_s']
    seats = [e for e in events if e['kind'] in ('seat_time_s', 'impact')]
    seat_times = [e['time'] for e in seats]
    el_open = [(k, e) for k, e in zip(ks, col['elapsed_open']) if not math.isnan(e)]
    el_close = [(k, e) for k, e in zip(ks, col['elapsed_close']) if not math.isnan(e)]
    eo_k = [k for k, _ in el_open]
    ec_k = [k for k, _ in el_close]
    last_k = ks[-1]
    open_cmd = col['ecu_open_cmd']
    rows = []
    for i, r_k in enumerate(rising):
        j = bisect.bisect_right(falling, r_k)
        if j == len(falling):
            break
        f_k = falling[j]
        next_r = rising[i + 1] if i + 1 < len(rising) else math.inf
        ri = at(r_k)
        # the desired pulse this issued pulse stands for: the ECU schedule seen at the edge
        si = next((at(k) for k in range(r_k, min(f_k + 1, r_k + 200)) if has(k)
                   and open_cmd[at(k)] >= r_k - 50), ri)
        d_open_cmd = open_cmd[si] * ts
        d_close_cmd = col['ecu_close_cmd'][si] * ts
        lo = bisect.bisect_left(seat_times, f_k * ts)
        hi = bisect.bisect_left(seat_times, next_r * ts) if next_r != math.inf else len(seats)
        seat_ev = seats[lo:hi]
        t_seat = next((e['time'] for e in seat_ev if e['kind'] == 'seat_time_s'), math.nan)
        top_end = min(next_r * ts, seat_ev[0]['time'] if seat_ev else math.inf)
        ti = bisect.bisect_left(tops, r_k * ts)
        t_top = tops[ti] if ti < len(tops) and tops[ti] < top_end else math.nan
        landing = max((e['landing'] for e in seat_ev if not math.isnan(e['landing'])),
                      default=math.nan)
        oi = bisect.bisect_right(eo_k, r_k)
        e_open = el_open[oi][1] if oi < len(eo_k) and eo_k[oi] <= f_k else math.nan
        ci = bisect.bisect_right(ec_k, f_k)
        e_close = el_close[ci][1] if ci < len(ec_k) and ec_k[ci] < next_r else math.nan
        end_k = min(int(next_r) - 1 if next_r != math.inf else last_k, last_k)
        desired_open = d_open_cmd + reference.opening_time_s
        desired_close = d_close_cmd + reference.closing_time_s
        rows.append({
            'cycle': len(rows),
            'oil_temp_c': col['oil_temp_c'][ri],
            'command_open_s': r_k * ts, 'command_close_s': f_k * ts,
            'desired_open_event_s': desired_open, 'desired_close_event_s': desired_close,
            'opening_event_s': t_top, 'closing_event_s': t_seat,
            'opening_error_ms': (t_top - desired_open) * 1e3,
            'closing_error_ms': (t_seat - desired_close) * 1e3,
            'opening_elapsed_ms': e_open * 1e3, 'closing_elapsed_ms': e_close * 1e3,
            'opening_time_ms': (t_top - r_k * ts) * 1e3,
            'closing_time_ms': (t_seat - f_k * ts) * 1e3,
            'K': int(col['K'][ri]), 'advance_open_ms': col['adv_open'][ri] * ts * 1e3,
            'advance_close_ms': col['adv_close'][ri] * ts * 1e3,
            'b_hat': float(col['b_hat'][at(end_k)]),
            'landing_velocity_mps': landing,
            'rpm_limited': bool(col['rpm_limited'][ri]),
        })
    return rows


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


def summarize(rows: List[Dict[str, Any]], settle: int = 0) -> Dict[str, Any]:
    """Mean and max absolute errors over the cycles after ``settle``, final K and b_hat."""
    sel = rows[settle:] if len(rows) > settle else rows
    if not sel:
        return {}
    def stat(key, fn):  # noqa: E306
        vals = [abs(r[key]) for r in sel if not math.isnan(r[key])]
        return float(fn(vals)) if vals else math.nan
    def missing(key):  # noqa: E306
        return sum(1 for r in sel if math.isnan(r[key]))
    return {
        'cycles': len(rows), 'settled_cycles': len(sel),
        'opening_events_missing': missing('opening_error_ms'),
        'closing_events_missing': missing('closing_error_ms'),
        'opening_error_ms_mean': stat('opening_error_ms', np.mean),
        'opening_error_ms_max': stat('opening_error_ms', np.max),
        'closing_error_ms_mean': stat('closing_error_ms', np.mean),
        'closing_error_ms_max': stat('closing_error_ms', np.max),
        'final_K': sel[-1]['K'], 'final_b_hat': sel[-1]['b_hat'],
        'landing_velocity_mps_max': stat('landing_velocity_mps', np.max),
    }
