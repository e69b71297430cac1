"""
One step per block: the work each of the bench's six blocks does per sample, written once.

A step (the update of a Drake ``LeafSystem``, or of a ros2_control controller) is a block of
:data:`ceva_ros.core.wiring.BLOCKS` with its core, that declares the wires it takes and gives
(keys of :data:`ceva_ros.core.wiring.WIRES`) and owns, per sample:

* its **input defaults** (:attr:`BlockStep.defaults`): what it sees on a wire before that wire's
  first sample (the plant: the servo de-energised; the controller: no schedule, no detector
  state, ``b_hat`` unknown);
* its **safe states** when an input is :data:`LOST` (not refreshed for ``input_timeout_s``;
  docs/architecture.md, "When something fails"): the plant de-energises the servo valve
  (command None, 0 V); the detectors freeze (contact state held, no event) and the identifier
  freezes (no adaptation of eq 7, ``b_hat`` held), or run on their default when they have no
  output yet; the controller gets None (schedule, detector state) or nan (``b_hat``) and falls
  back (eqs 13-15, :mod:`ceva_ros.core.controller`);
* its **injected faults** (:attr:`BlockStep.faults`, a :class:`ceva_ros.core.faults.FaultSet`
  or None): the plant's laser, servo valve and hydraulics, a detector's contact switch;
* its **monitors**: the timing controller's :class:`ceva_ros.core.monitors.SensorMonitor` and
  the degradation it and the wire monitors cause (:meth:`TimingControllerStep.observe`).

The interface, the same for the offline bench (:class:`ceva_ros.core.bench.Bench`) and the node
shells (:mod:`ceva_ros.nodes`)::

    record = step.step(k, t, period, inputs, outputs)

``inputs`` maps each of :attr:`BlockStep.inputs` to the value its wire delivered for sample
``k`` (the producer's sample ``k - 1``), or :data:`LOST`; the step writes each of
:attr:`BlockStep.outputs` into ``outputs`` by wire key and returns its **record**: the block's
core output of the sample (what the offline trace keeps and what the node publishes beyond the
wire values). ``t`` is the sample time ``k * Ts`` of the block's core and ``period`` Ts: no clock
is read inside. The wire values (what the consumers take):

================================ ===================================================
wire                             value
================================ ===================================================
``ecu_desired``                  :class:`ceva_ros.core.ecu.EcuOutput` (core sample frame)
``servo_command``                servo command delta(t) of eq (14), V (0..12)
``valve_state``                  the true lift x_valve,p, m (the detectors' contacts)
``laser_lift``                   the measured lift x_m, m (NaN: a lost laser sample)
``open/close_detector_state``    :class:`ceva_ros.core.sensors.DetectorOutput`
``b_hat``                        the identified damping b_hat of eq (10), N s/m
``controller_status``            :class:`ceva_ros.core.controller.ControllerOutput`
================================ ===================================================

A block that is down (a crashed process, offline) runs :meth:`BlockStep.down` instead: it
publishes nothing and returns what the trace shows meanwhile (its last record held);
:meth:`BlockStep.restart` brings it back from its initial state. :data:`STEP_TYPES` is the
registry of the built-in steps by block; a user's own step class (same interface) takes a
block's place in the offline bench (``Bench(scenario, steps={'timing_controller': MyStep})``).
"""

import math
from typing import Any, Callable, Dict, List, Mapping, MutableMapping, Optional, Tuple

from ceva_ros.core.controller import ControllerOutput, GAP
from ceva_ros.core.identifier import IdentifierOutput
from ceva_ros.core.monitors import controller_degradation, MonitorConfig, SensorMonitor
from ceva_ros.core.sensors import DetectorOutput
from ceva_ros.core.wiring import (
    inputs_of, make_controller, make_detector, make_ecu, make_identifier, make_plant_emulator,
    outputs_of)


class _Lost:
    """The marker of a lost input (:data:`LOST`)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return 'LOST'

    def __reduce__(self):
        return 'LOST'


#: An input not refreshed for ``input_timeout_s``: the consuming block enters its safe state.
LOST = _Lost()

#: The servo command state: on above half of the 12 V scale (``core.sensors.is_command_on``).
COMMAND_ON_V = 0.5 * 12.0

#: What the trace shows for a block that never ran (down from the start).
DETECTOR_REST = DetectorOutput(False, False, math.nan, 0, 0)
IDENTIFIER_REST = IdentifierOutput(math.nan, False, math.nan, 0.0, 0.0, 0.0, -1, False)
CONTROLLER_REST = ControllerOutput(0.0, False, 0, 0, 0, 0.0, 0.0, math.nan, math.nan, math.nan,
                                   math.nan, False, False, False, False, 'down', '')


class BlockStep:
    """
    The per-sample work of one block (see the module docstring).

    Subclasses set the class attributes and implement :meth:`build` and :meth:`step`.

    ``values`` are the block's parameter values by name (those the node declares,
    :func:`ceva_ros.core.wiring.scenario_parameters`), ``period`` the sample time Ts.
    Attributes: ``core`` (the block's core object), ``last`` (the last record, None before the
    first sample and after a restart), ``faults`` (the injected faults it applies, a
    :class:`ceva_ros.core.faults.FaultSet` (its ``faults`` tuple: those it holds), or None),
    ``findings`` (faults its monitors name
    now, ``{name: text}``).
    """

    #: The block of :data:`ceva_ros.core.wiring.BLOCKS` the step stands for.
    block: str = ''
    #: Wire keys it takes (a subset of ``inputs_of(block)``) and gives (``outputs_of(block)``).
    inputs: Tuple[str, ...] = ()
    outputs: Tuple[str, ...] = ()
    #: Per input: its value before the wire's first sample.
    defaults: Mapping[str, Any] = {}
    #: ``observe(k, arrivals, wire_faults)`` for a step with monitors (None: none).
    observe: Optional[Callable] = None
    #: The record while down before any sample (a subclass sets its rest output).
    rest: Any = None
    #: A user's block class's own parameters (:class:`ceva_ros.core.paramspec.ParamSpec`):
    #: the node that runs it declares them; :attr:`values` holds them checked, defaults filled.
    PARAMS: Tuple = ()

    def __init__(self, values: Optional[Mapping[str, Any]] = None, period: float = 1e-3):
        self.values = dict(values or {})
        for spec in self.PARAMS:  # (a block class's own parameters: their defaults, checked)
            self.values[spec.name] = spec.check(self.values.get(spec.name, spec.default))
        self.period = period
        self.faults = None
        self.findings: Mapping[str, str] = {}
        self.last = None
        self.core = None
        self.build()

    def build(self) -> None:
        """Build the block's core from :attr:`values` (its initial state)."""

    def set_core(self, core) -> None:
        """Use ``core`` as the block's core (a stand-in with the same ``update``)."""
        self.core = core

    def step(self, k: int, t: float, period: float, inputs: Mapping[str, Any],
             outputs: MutableMapping[str, Any]):
        """Run sample ``k`` at time ``t``: read ``inputs``, write ``outputs``; return a record."""
        raise NotImplementedError

    def down(self, k: int, t: float, period: float, inputs: Mapping[str, Any]):
        """Sample ``k`` while the block is down: nothing published; return its record held."""
        return self.last if self.last is not None else self.rest

    def restart(self) -> None:
        """Start again from the initial state (a restarted node)."""
        self.build()
        self.last = None

    def use_monitors(self, config=None) -> None:
        """Switch the block's monitors on (a block without any has nothing to switch)."""


def check_step(step) -> None:
    """Raise ValueError unless ``step`` declares wires of its block (a user's own step)."""
    block = getattr(step, 'block', None)
    if block is None or not isinstance(getattr(step, 'inputs', None), tuple):
        raise ValueError(f'step {step!r}: needs block and inputs / outputs tuples of wire keys')
    name = step.__name__ if isinstance(step, type) else type(step).__name__
    unknown = sorted(set(step.inputs) - set(inputs_of(block)))
    if unknown:
        raise ValueError(f'step {name}: {", ".join(unknown)} not an input of '
                         f'{block}; allowed: {", ".join(inputs_of(block))}')
    unknown = sorted(set(step.outputs) - set(outputs_of(block)))
    if unknown:
        raise ValueError(f'step {name}: {", ".join(unknown)} not an output of '
                         f'{block}; allowed: {", ".join(outputs_of(block))}')
    missing = sorted(set(step.inputs) - set(step.defaults))
    if missing:
        raise ValueError(f'step {name}: no default for {", ".join(missing)}')


class PlantEmulatorStep(BlockStep):
    """
    The plant emulator (eqs 1-5, oil temperature, Table 1's laser): the hardware of Fig. 4, 12.

    Integrates the previous sample's servo command over one Ts; gives the true lift
    (``valve_state``) and the measured lift x_m (``laser_lift``, with the injected laser faults).
    Safe state: a lost command (or none yet) de-energises the servo valve (0 V). Injected
    faults: servo valve (delay, gain, stuck spool), hydraulics (supply pressure ``P_s``, leakage
    ``C``, oil temperature step), laser. ``applied`` is the command it integrated (V; kept while
    :attr:`faults` is set). Down (its process crashed), the emulated valve still moves,
    de-energised, and publishes nothing.
    """

    block = 'plant_emulator'
    inputs = ('servo_command',)
    outputs = ('valve_state', 'laser_lift')
    defaults = {'servo_command': None}

    def build(self) -> None:
        """Build the :class:`ceva_ros.core.emulator.PlantEmulator`."""
        self.set_core(make_plant_emulator(self.values))
        self.applied = 0.0

    def set_core(self, core) -> None:
        """Use ``core`` as the emulator (and cache its update)."""
        self.core = core
        self._update = core.update

    def step(self, k, t, period, inputs, outputs):
        """Sample k: eqs (1)-(5) over [t - Ts, t) with the command of k - 1."""
        cmd = inputs['servo_command']
        if cmd is LOST:
            cmd = None
        fs = self.faults
        if fs is None:  # (no fault can be injected: the offline bench without faults)
            rec = self._update(t, period, cmd)
            outputs['valve_state'] = rec.lift_m
            outputs['laser_lift'] = rec.laser_m
            return rec
        self.applied = 0.0 if cmd is None else cmd
        if fs.faults:  # injected faults of the servo valve, the hydraulics and the laser
            supply, leak, offset, stuck = fs.conditions(t, period)
            plant = self.core.plant
            plant.set_conditions(supply, leak, offset)
            plant.set_spool_stuck(stuck)
            if cmd is not None:
                cmd = fs.command(t, period, cmd)
            rec = self._update(t, period, cmd)
            outputs['valve_state'] = rec.lift_m
            outputs['laser_lift'] = fs.laser(t, period, rec.laser_m)
        else:
            rec = self._update(t, period, cmd)
            outputs['valve_state'] = rec.lift_m
            outputs['laser_lift'] = rec.laser_m
        return rec

    def down(self, k, t, period, inputs):
        """Down: the valve still moves, the servo de-energised (nothing published)."""
        return self.step(k, t, period, _ALL_LOST, {})

    def restart(self) -> None:
        """Back up: the emulated valve is where the de-energised servo left it (not rebuilt)."""


class _AllLost(dict):
    """Every input lost (what a block that is down takes)."""

    def __missing__(self, key):
        return LOST


_ALL_LOST = _AllLost()


class DetectorStep(BlockStep):
    """
    An open or close detector (Figure 11): eq (15)'s Delta t_measured, command edge -> contact.

    A contact on the true lift (``valve_state``), armed by the command edges (``servo_command``).
    Safe state: either input lost, the detector freezes (contact state held, no measurement, no
    event). Injected faults act on its raw contact (stuck closed or open, missed edges, chatter,
    delay).
    """

    kind = 'open'
    inputs = ('valve_state', 'servo_command')
    defaults = {'valve_state': 0.0, 'servo_command': 0.0}
    rest = DETECTOR_REST

    def build(self) -> None:
        """Build the :class:`ceva_ros.core.sensors.EventDetector`."""
        self.set_core(make_detector(self.values, self.kind))
        self._key = self.outputs[0]

    def set_core(self, core) -> None:
        """Use ``core`` as the detector (and cache its update)."""
        self.core = core
        self._update = core.update

    def step(self, k, t, period, inputs, outputs):
        """Sample k: the detector on the previous sample's lift and command (eq 15)."""
        lift = inputs['valve_state']
        cmd = inputs['servo_command']
        if lift is LOST or cmd is LOST:
            last = self.last
            if last is not None:  # no measurement on stale values: state held
                rec = last._replace(event=False)
                self.last = outputs[self._key] = rec
                return rec
            if lift is LOST:
                lift = 0.0
            if cmd is LOST:
                cmd = 0.0
        fs = self.faults
        if fs is not None and fs.faults:  # an injected fault of the switch: on its raw contact
            core = self.core
            rec = core.update_contact(t, period, fs.contact(t, period, core.condition(lift)),
                                      cmd > COMMAND_ON_V)
        else:
            rec = self._update(t, period, lift, cmd > COMMAND_ON_V)
        self.last = outputs[self._key] = rec
        return rec


class OpenDetectorStep(DetectorStep):
    """The opening time detector (full-lift contact)."""

    kind = 'open'
    block = 'open_detector'
    outputs = ('open_detector_state',)


class CloseDetectorStep(DetectorStep):
    """The closing time detector (seat contact)."""

    kind = 'close'
    block = 'close_detector'
    outputs = ('close_detector_state',)


class DampingIdentifierStep(BlockStep):
    """
    The damping identifier (eqs 6-12, Figure 8): b_hat by the MIT-rule gradient method.

    Takes the measured lift x_m (``laser_lift``) and the known input (``servo_command``); gives
    ``b_hat`` (eq 10). Safe state: either input lost, no adaptation (eq 7 not applied), b_hat
    held.
    """

    block = 'damping_identifier'
    inputs = ('laser_lift', 'servo_command')
    outputs = ('b_hat',)
    defaults = {'laser_lift': 0.0, 'servo_command': 0.0}
    rest = IDENTIFIER_REST

    def build(self) -> None:
        """Build the :class:`ceva_ros.core.identifier.DampingIdentifier`."""
        self.set_core(make_identifier(self.values))

    def set_core(self, core) -> None:
        """Use ``core`` as the identifier (and cache its update)."""
        self.core = core
        self._update = core.update

    def step(self, k, t, period, inputs, outputs):
        """Sample k: one update of eq (7) from the previous sample's lift and command."""
        x = inputs['laser_lift']
        cmd = inputs['servo_command']
        if x is LOST or cmd is LOST:
            last = self.last
            if last is not None:  # no adaptation on stale values: b_hat held
                rec = self.last = last._replace(adapting=False)
                outputs['b_hat'] = rec.b_hat
                return rec
            if x is LOST:
                x = 0.0
            if cmd is LOST:
                cmd = 0.0
        rec = self.last = self._update(t, period, x, cmd > COMMAND_ON_V)
        outputs['b_hat'] = rec.b_hat
        return rec


class EcuTimingGeneratorStep(BlockStep):
    """
    The ECU timing generator (eq 13): the desired command v previewed ``L`` samples ahead.

    No inputs (the engine speed ``rpm`` is an attribute, settable: it takes effect at the next
    cycle of the preview). With ``reference`` (offline, when the ECU may crash) a second core
    that never stops gives the trace the schedule an uninterrupted ECU has.
    """

    block = 'ecu_timing_generator'
    inputs = ()
    outputs = ('ecu_desired',)
    defaults = {}

    def build(self) -> None:
        """Build the :class:`ceva_ros.core.ecu.EcuTimingGenerator` (engine speed ``rpm``)."""
        self.set_core(make_ecu(self.values, self.period))
        self.rpm = float(self.core.config.rpm)
        self.reference = getattr(self, 'reference', None)

    def set_core(self, core) -> None:
        """Use ``core`` as the ECU (and cache its update)."""
        self.core = core
        self._update = core.update

    def keep_reference(self) -> None:
        """Run an uninterrupted second core for the trace (a crash must not change it)."""
        self.reference = make_ecu(self.values, self.period)
        self.step = self._step_with_reference

    def step(self, k, t, period, inputs, outputs):
        """Sample k: the preview of sample k + L (eq 13)."""
        rec = self.last = outputs['ecu_desired'] = self._update(t, period, self.rpm)
        return rec

    def _step_with_reference(self, k, t, period, inputs, outputs):
        """:meth:`step`, the record from the reference core."""
        self.last = outputs['ecu_desired'] = self._update(t, period, self.rpm)
        return self.reference.update(t, period, self.rpm)

    def down(self, k, t, period, inputs):
        """Down: nothing published; the trace keeps the uninterrupted schedule."""
        ref = self.reference
        return ref.update(t, period, self.rpm) if ref is not None else super().down(
            k, t, period, inputs)

    def restart(self) -> None:
        """Start again from the initial state; the reference core runs on."""
        ref, rpm = self.reference, self.rpm
        self.build()
        self.reference, self.rpm = ref, rpm
        self.last = None


class TimingControllerStep(BlockStep):
    """
    The valve timing controller (eqs 13-15, Table 2): the servo command and K.

    Takes the ECU's preview (``ecu_desired``), both detectors' states (eq 15's elapsed times),
    ``b_hat`` (eq 10) and, for its sensor monitor only, the laser lift; gives the servo command
    delta(t) of eq (14) and its status (K, advances, E_timing). Safe state: a lost input is None
    (schedule: command 0 V at once; detector state: no new measurement) or nan (``b_hat``): K
    held, or the open-loop schedule (``fallback``) while the mode needs it. With monitors on
    (:meth:`use_monitors`), :meth:`observe` runs the
    :class:`ceva_ros.core.monitors.SensorMonitor` on what arrived and maps its findings and
    the wire monitors' (:func:`ceva_ros.core.monitors.controller_degradation`) to the inputs the
    controller must not trust (``degraded``: it falls back).
    """

    block = 'timing_controller'
    inputs = ('ecu_desired', 'open_detector_state', 'close_detector_state', 'b_hat',
              'laser_lift')
    outputs = ('servo_command', 'controller_status')
    defaults = {'ecu_desired': None, 'open_detector_state': None, 'close_detector_state': None,
                'b_hat': math.nan, 'laser_lift': 0.0}
    rest = CONTROLLER_REST

    def __init__(self, values=None, period=1e-3):
        self.monitor: Optional[SensorMonitor] = None
        #: sensor monitors of earlier runs of the block (before a restart), oldest first
        self.retired_monitors: List[SensorMonitor] = []
        self.monitor_config = None
        #: inputs the monitors make unusable now, ``{input: reason}``; and each change
        self.degraded: Dict[str, str] = {}
        self.degraded_log: List[tuple] = []
        #: the inputs had a gap (lost, or samples skipped): no measurement up to this sample
        self._gap_until: Optional[int] = None
        self._last_k: Optional[int] = None
        #: one engine cycle in samples at the schedule's speed (the gap hold)
        self._gap_hold = GAP_HOLD_SAMPLES
        self._gap_rpm = None
        super().__init__(values, period)

    def build(self) -> None:
        """Build the :class:`ceva_ros.core.controller.TimingController`."""
        self.set_core(make_controller(self.values, self.period))

    def set_core(self, core) -> None:
        """Use ``core`` as the controller (and cache its update)."""
        self.core = core
        self._update = core.update

    def use_monitors(self, config=None) -> None:
        """Run the sensor monitor (``config``: a :class:`MonitorConfig`, default its own)."""
        self.monitor_config = config if config is not None else MonitorConfig()
        self.monitor = SensorMonitor(self.monitor_config)
        self.observe = self._observe

    def _observe(self, k: int, arrivals: Mapping[str, tuple],
                 wire_faults: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
        """
        Tick ``k`` of the monitors: what arrived, ``{wire: (stamp, value)}``, and the wire faults.

        ``wire_faults``: the active findings of the wire monitors of the inputs
        (``{name: text}``). Sets :attr:`findings` (the sensor monitor's) and
        :attr:`degraded`; returns :attr:`degraded`.
        """
        last = self.last
        o = arrivals.get('open_detector_state')
        c = arrivals.get('close_detector_state')
        found = self.monitor.update(
            k, arrivals.get('laser_lift'), o if o is not None and o[1] is not None else None,
            c if c is not None and c[1] is not None else None,
            (k - 1, last.command_on) if last is not None else None)
        self.findings = found
        watched = found
        if wire_faults:
            watched = dict(found)
            watched.update(wire_faults)
        degraded = controller_degradation(watched) if watched else {}
        if degraded != self.degraded:
            self.degraded_log.append((k, dict(degraded)))
        self.degraded = degraded
        return degraded

    def step(self, k, t, period, inputs, outputs):
        """Sample k: eq (14)'s command from the previous sample's preview, elapsed times, b_hat."""
        ecu = inputs['ecu_desired']
        d_open = inputs['open_detector_state']
        d_close = inputs['close_detector_state']
        b_hat = inputs['b_hat']
        last_k, self._last_k = self._last_k, k
        if ecu is LOST or d_open is LOST or d_close is LOST or b_hat is LOST:
            ecu = None if ecu is LOST else ecu
            d_open = None if d_open is LOST else d_open
            d_close = None if d_close is LOST else d_close
            b_hat = math.nan if b_hat is LOST else b_hat
            self._gap_until = k + self._gap_hold
        else:
            if ecu is not None and ecu.rpm != self._gap_rpm:  # (one engine cycle: 120 / rpm)
                self._gap_rpm = ecu.rpm
                self._gap_hold = max(1, int(math.ceil(120.0 / (ecu.rpm * period) - 1e-9)))
            if last_k is not None and k > last_k + 1:  # samples skipped (a frozen process)
                self._gap_until = k + self._gap_hold
        degraded = self.degraded or None
        if self._gap_until is not None:
            if k <= self._gap_until:  # a gap is no measurement: K and the advances stay
                degraded = dict(degraded or {}, **{GAP: GAP_TEXT})
            else:
                self._gap_until = None
        rec = self.last = outputs['controller_status'] = self._update(
            t, period, ecu, d_open, d_close, b_hat, degraded)
        outputs['servo_command'] = rec.command_v
        return rec

    def down(self, k, t, period, inputs):
        """Down: nothing published; the trace shows 0 V and K as last seen."""
        last = self.last
        if last is None:
            return CONTROLLER_REST
        return last._replace(command_v=0.0, command_on=False, cycle_updated=False)

    def restart(self) -> None:
        """Start again from the initial state (K = 0), with a new sensor monitor."""
        super().restart()
        if self.monitor is not None:
            self.retired_monitors.append(self.monitor)
            self.monitor = SensorMonitor(self.monitor_config)
            self.findings = {}

    def monitors(self) -> List[SensorMonitor]:
        """Return every sensor monitor the block ran, oldest first."""
        return self.retired_monitors + ([self.monitor] if self.monitor is not None else [])


#: After a gap in the controller's inputs (an input lost, samples skipped), the measurements
#: that complete within one engine cycle (``120 / rpm`` s at the schedule's speed; this many
#: samples, 1000 rpm, before any schedule) are not used: the cycle the gap fell in yields
#: none, K and the advances stay as they were.
GAP_HOLD_SAMPLES = 120
GAP_TEXT = 'a gap in the inputs (lost or skipped samples): no measurement'


#: The built-in step of each block (the registry a bench builds its blocks from).
STEP_TYPES: Dict[str, type] = {cls.block: cls for cls in (
    EcuTimingGeneratorStep, TimingControllerStep, PlantEmulatorStep, OpenDetectorStep,
    CloseDetectorStep, DampingIdentifierStep)}


def make_step(block: str, values: Optional[Mapping[str, Any]] = None, period: float = 1e-3,
              factory: Optional[Callable] = None):
    """
    Build the step of ``block`` (``factory(values, period)``, default :data:`STEP_TYPES`).

    Raises ValueError for an unknown block or a step that does not declare wires of its block.
    """
    if factory is None:
        try:
            factory = STEP_TYPES[block]
        except KeyError:
            raise ValueError(f'block={block!r} not allowed: one of {", ".join(STEP_TYPES)}') \
                from None
    step = factory(values or {}, period)
    if step.block != block:
        raise ValueError(f'step {type(step).__name__} stands for {step.block!r}, not {block!r}')
    check_step(step)
    return step
