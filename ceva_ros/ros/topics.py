"""
The one map of the node graph's topics: name, type, rate, QoS, publisher, subscribers, units.

Every node and test takes topic names, message types and QoS profiles from here, and
``docs/interfaces.md`` documents the same table. Names of per-valve signals are relative, so that
a namespace (``-r __ns:=/cyl1/intake``) puts several valves side by side; ``/clock`` and
``/diagnostics`` are absolute (one per graph).

Signals that carry named values without a better standard type use ``sensor_msgs/JointState``:
``header.stamp`` is the sample time ``k * Ts`` of the publishing node's clock, ``name`` the
joint names of the signal's :class:`Layout` and the values sit in ``position`` / ``velocity`` /
``effort`` (SI units). Each value is a named :class:`Channel` (name, joint, field, index, unit),
declared once here and used by the codec, the nodes, the decoders, the harness and the
examples. The bench wires they stand for are those of the paper's Figures 4, 11 and 12; which
block publishes and which consume each wire comes from :mod:`ceva_ros.core.wiring`.
"""

from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

from ceva_ros.core.topology import WIRES
from ceva_ros.ros.codec import JOINT_FIELDS, PAYLOAD_AT
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import UInt64

# --- QoS ---------------------------------------------------------------------------------------
#: Depth of the 1 kHz signals: 100 samples (0.1 s) so a burst never drops a sample.
SIGNAL_DEPTH = 100

#: Publishers of 1 kHz signals: reliable, keep_last(100), transient_local. Transient local lets a
#: subscriber that matched late (discovery takes seconds) still receive the first samples, which
#: the lockstep mode needs; a volatile subscriber is compatible with it and sees live data only.
SIGNAL_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Subscribers of 1 kHz signals in real time: best effort, keep_last(100), volatile (live
#: data). A real-time block samples the newest value at k * Ts and holds it when a sample is
#: late, so a repair of a lost sample would come too late to be used; a best-effort reader
#: sends no acknowledgements and the writer keeps no repair state for it, which takes about a
#: tenth of each group's CPU off the 1 kHz path (docs/benchmarks.md). On loopback a sample
#: is lost only when the reader does not read for longer than its socket buffer holds.
SIGNAL_SUB_QOS_REALTIME = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_DEPTH,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

#: Subscribers of 1 kHz signals in lockstep: transient_local, so no sample is lost to discovery.
SIGNAL_SUB_QOS_LOCKSTEP = SIGNAL_PUB_QOS

#: Event topics (one message per detected event): reliable, keep_last(100), volatile.
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: ``/diagnostics``: reliable, keep_last(10), volatile (the ROS default).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: ``faults/active``: reliable, keep_last(10), transient_local (a late subscriber, a recorder,
#: gets what is active now).
FAULTS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: ``/clock``: best effort, keep_last(1), as rclpy's TimeSource subscribes to it.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class Channel:
    """
    One named value of a JointState signal: where it sits and what it means.

    ``joint`` is the entry of ``JointState.name`` it belongs to and ``field`` the array
    (``position``, ``velocity`` or ``effort``) holding it; ``index`` is the joint's position in
    ``name`` (and so in the array).
    """

    name: str
    joint: str
    field: str
    index: int
    unit: str
    description: str


class Layout:
    """
    The channels of one JointState signal, declared once: names, fields, indices, units.

    ``joints`` is ``JointState.name``; ``fields`` the arrays the signal fills (one value per
    joint; the others are empty). ``channel(name)`` gives a :class:`Channel`; ``get(decoded,
    name)`` reads a channel from the decoded tuple ``(sec, nsec, position, velocity, effort)``.
    """

    def __init__(self, fields: Tuple[str, ...], channels: Tuple[Tuple[str, ...], ...]):
        joints: list = []
        for _, joint, _f, _u, _d in channels:
            if joint not in joints:
                joints.append(joint)
        self.joints = tuple(joints)
        self.fields = tuple(fields)
        self.channels: Dict[str, Channel] = {}
        for name, joint, fld, unit, text in channels:
            if fld not in self.fields:
                raise ValueError(f'channel {name}: field {fld} not among {self.fields}')
            self.channels[name] = Channel(name, joint, fld, self.joints.index(joint), unit, text)

    def channel(self, name: str) -> Channel:
        """Return the channel ``name`` (``KeyError`` naming the known ones otherwise)."""
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f'unknown channel {name!r}; known: {", ".join(self.channels)}') \
                from None

    def index(self, name: str) -> int:
        """Index of channel ``name`` in its array."""
        return self.channel(name).index

    def get(self, decoded, name: str) -> float:
        """Value of channel ``name`` in a decoded ``(sec, nsec, position, velocity, effort)``."""
        ch = self.channel(name)
        return decoded[PAYLOAD_AT[ch.field]][ch.index]

    def at(self, name: str) -> Tuple[int, int]:
        """Return where channel ``name`` sits in a ``(position, velocity, effort)`` sample."""
        ch = self.channel(name)
        return JOINT_FIELDS.index(ch.field), ch.index

    def describe(self) -> str:
        """One line per channel: ``name`` (joint/field) [unit]: description."""
        return '; '.join(f'{c.name} ({c.field}[{c.index}]) [{c.unit}]: {c.description}'
                         for c in self.channels.values())


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: the single source of its name, type, rate, QoS and meaning."""

    key: str
    name: str
    msg_type: type
    rate: str
    qos: str
    publisher: str
    subscribers: Tuple[str, ...]
    content: str
    wire: str
    layout: Optional[Layout] = field(default=None)

    @property
    def channels(self) -> Tuple[str, ...]:
        """``JointState.name`` of a signal (empty for other types)."""
        return self.layout.joints if self.layout is not None else ()

    @property
    def pub_qos(self) -> QoSProfile:
        """Return the QoS profile of the publisher."""
        return _PUB_QOS[self.qos]

    def sub_qos(self, lockstep: bool = False) -> QoSProfile:
        """Return the QoS profile of a subscriber (real-time or lockstep)."""
        if self.qos == 'signal':
            return SIGNAL_SUB_QOS_LOCKSTEP if lockstep else SIGNAL_SUB_QOS_REALTIME
        return _PUB_QOS[self.qos]


_PUB_QOS = {
    'signal': SIGNAL_PUB_QOS,
    'event': EVENT_QOS,
    'diagnostics': DIAGNOSTICS_QOS,
    'clock': CLOCK_QOS,
    'faults': FAULTS_QOS,
}

_P, _V, _E = 'position', 'velocity', 'effort'

#: ``ecu/desired``: the ECU's preview of the desired command and the previewed cycle's schedule.
ECU_DESIRED = Layout((_P,), (
    ('v_desired_preview', 'v_desired_preview', _P, 'V',
     'desired command v_desired(k + L) of eq (13), L = preview_samples'),
    ('preview_samples', 'preview_samples', _P, '1', 'the preview L, in samples'),
    ('cycle_index', 'cycle_index', _P, '1', 'engine cycle of the previewed sample'),
    ('open_command_sample', 'open_command_sample', _P, 'sample',
     'desired opening command edge of that cycle (wire sample index)'),
    ('close_command_sample', 'close_command_sample', _P, 'sample',
     'desired closing command edge (wire sample index)'),
    ('desired_open_sample', 'desired_open_sample', _P, 'sample',
     'desired full-open event (40 degC reference; wire sample index)'),
    ('desired_close_sample', 'desired_close_sample', _P, 'sample',
     'desired seat event (wire sample index)'),
    ('rpm', 'rpm', _P, 'rev/min', 'engine speed'),
))

#: ``servo/command``: the servo valve command delta(t) of eq (14).
SERVO_COMMAND = Layout((_E,), (
    ('command_v', 'servo_valve', _E, 'V', 'servo valve command delta(t) of eq (14), 0..12'),
))

#: ``valve/state``: the real valve (truth) and the chamber pressures.
VALVE_STATE = Layout((_P, _V, _E), (
    ('lift', 'valve', _P, 'm', 'valve lift x_valve,p'),
    ('velocity', 'valve', _V, 'm/s', 'valve velocity'),
    ('force', 'valve', _E, 'N', 'net hydraulic force P1 A1 - P2 A2 (eq 5)'),
    ('p1', 'p1', _P, 'Pa', 'forward chamber pressure P1 (eq 2)'),
    ('p2', 'p2', _P, 'Pa', 'return chamber pressure P2 (eq 3)'),
    ('seated', 'seated', _P, '1', 'seat contact (0/1)'),
    ('full_open', 'full_open', _P, '1', 'full-lift stop contact (0/1)'),
    ('landing_velocity', 'landing_velocity', _P, 'm/s', 'speed of the last seat impact'),
    ('oil_temp_c', 'oil_temp_c', _P, 'degC', 'oil temperature'),
    ('full_lift_time', 'full_lift_time', _P, 's',
     "a first full-lift arrival during this sample: its time after the previous sample's "
     'stamp, in [0, Ts] (the exact event time is stamp - Ts + this), -1 if none'),
    ('seat_time', 'seat_time', _P, 's',
     "a first seat impact during this sample: its time after the previous sample's stamp, "
     'in [0, Ts], -1 if none'),
    ('impact_velocity', 'impact_velocity', _P, 'm/s',
     'largest seat impact speed within this sample, 0 if none'),
))

#: ``laser/lift``: the laser sensor's measured lift (Table 1).
LASER_LIFT = Layout((_P,), (
    ('lift', 'valve', _P, 'm', 'measured lift x_m (laser sensor, Table 1)'),
))

#: ``<kind>_detector/state``: a cheap open or close detector (Figure 11, eq 15).
DETECTOR_STATE = Layout((_P,), (
    ('contact', 'contact', _P, '1', 'contact (0/1, debounced)'),
    ('elapsed_s', 'elapsed_s', _P, 's',
     'last Delta t_measured of eq (15), command edge -> detected edge (0 while count = 0)'),
    ('count', 'count', _P, '1', 'measurements so far'),
    ('missed', 'missed', _P, '1', 'edges missed so far'),
    ('event', 'event', _P, '1', '1 on the sample a measurement completes'),
))

#: ``identifier/b_hat``: the identified damping (eqs 6-12).
B_HAT = Layout((_P,), (
    ('b_hat', 'b_hat', _P, 'N s/m', 'identified damping b_hat_n (eqs 6-12)'),
    ('adapting', 'adapting', _P, '1', 'eq (7) applied this sample (0/1)'),
))

#: ``controller/status``: the valve timing controller's state (eq 14, Table 2).
CONTROLLER_STATUS = Layout((_P,), (
    ('K', 'K', _P, '1', 'timing compensation factor K (eq 14)'),
    ('k_open', 'k_open', _P, 'samples', 'advance of the opening edge'),
    ('k_close', 'k_close', _P, 'samples', 'advance of the closing edge'),
    ('e_timing_open_s', 'e_timing_open_s', _P, 's',
     'E_timing of the opening (eq 15; NaN before the first measurement)'),
    ('e_timing_close_s', 'e_timing_close_s', _P, 's', 'E_timing of the closing (eq 15)'),
    ('event_error_open_s', 'event_error_open_s', _P, 's',
     'actual - desired opening event (+ = late)'),
    ('event_error_close_s', 'event_error_close_s', _P, 's',
     'actual - desired closing event (+ = late)'),
    ('cycle_updated', 'cycle_updated', _P, '1', 'K updated at this sample (0/1)'),
    ('rpm_limited', 'rpm_limited', _P, '1', 'advances held at 0 above the rpm limit (0/1)'),
    ('saturated', 'saturated', _P, '1', 'the desired event is out of reach (0/1)'),
    ('late', 'late', _P, '1', 'an advanced edge was applied late (0/1)'),
    ('command_on', 'command_on', _P, '1', 'servo command on (0/1)'),
))

#: ``JointState.name`` of each signal (the joint names, in array order).
ECU_DESIRED_CHANNELS = ECU_DESIRED.joints
VALVE_STATE_CHANNELS = VALVE_STATE.joints
DETECTOR_STATE_CHANNELS = DETECTOR_STATE.joints
B_HAT_CHANNELS = B_HAT.joints

#: In ``valve/state``: ``full_lift_time`` / ``seat_time`` when no such event happened.
NO_EVENT = -1.0


def _w(key: str) -> Tuple[str, Tuple[str, ...]]:
    """Return publisher and subscribers of a 1 kHz signal: the wire's (ceva_ros.core.wiring)."""
    wire = WIRES[key]
    return wire.producer, wire.consumers or ('users',)


_TOPICS = (
    Topic('ecu_desired', 'ecu/desired', JointState, '1 kHz', 'signal', *_w('ecu_desired'),
          "the preview v_desired(k+L) of eq (13) and the previewed cycle's schedule",
          'ECU -> MicroAutoBox: engine speed, crank angle and desired valve timing (Fig. 11 '
          '"valve timing generator")', ECU_DESIRED),
    Topic('servo_command', 'servo/command', JointState, '1 kHz', 'signal',
          *_w('servo_command'), 'the servo valve command delta(t) of eq (14)',
          'MicroAutoBox analogue output -> servo valve driver (Fig. 4, 12)', SERVO_COMMAND),
    Topic('valve_state', 'valve/state', JointState, '1 kHz', 'signal', *_w('valve_state'),
          'the real valve (truth; the detectors are contacts on it) and the chamber pressures',
          'the valve stem and the CEVA chambers (Fig. 4, 5)', VALVE_STATE),
    Topic('laser_lift', 'laser/lift', JointState, '1 kHz', 'signal', *_w('laser_lift'),
          'the measured lift (laser sensor, Table 1)',
          'Micro-Epsilon optoNCDT 1700 laser -> MicroAutoBox analogue input (Fig. 12)',
          LASER_LIFT),
    Topic('open_detector_state', 'open_detector/state', JointState, '1 kHz', 'signal',
          *_w('open_detector_state'), 'the opening time detector (eq 15)',
          'opening time detector -> MicroAutoBox digital input (Fig. 11)', DETECTOR_STATE),
    Topic('close_detector_state', 'close_detector/state', JointState, '1 kHz', 'signal',
          *_w('close_detector_state'), 'the closing time detector (eq 15)',
          'closing time detector -> MicroAutoBox digital input (Fig. 11)', DETECTOR_STATE),
    Topic('open_detector_event', 'open_detector/event', TimeReference, 'per event', 'event',
          'open_detector', ('users',),
          'header.stamp = detection time, time_ref = command edge time, source = detector',
          'oscilloscope view of the detector edge (Fig. 12)'),
    Topic('close_detector_event', 'close_detector/event', TimeReference, 'per event', 'event',
          'close_detector', ('users',),
          'header.stamp = detection time, time_ref = command edge time, source = detector',
          'oscilloscope view of the detector edge (Fig. 12)'),
    Topic('b_hat', 'identifier/b_hat', JointState, '1 kHz', 'signal', *_w('b_hat'),
          'the identified damping b_hat (eqs 6-12)',
          'parameter identification block of Fig. 8 inside the MicroAutoBox', B_HAT),
    Topic('controller_status', 'controller/status', JointState, '1 kHz', 'signal',
          *_w('controller_status'), "the valve timing controller's state (Table 2)",
          'valve timing controller state (Fig. 11, Table 2)', CONTROLLER_STATUS),
    Topic('diagnostics', '/diagnostics', DiagnosticArray, '1 Hz', 'diagnostics', 'every node',
          ('users',),
          'one DiagnosticStatus per node (name = node FQN): achieved rate, late ticks, '
          'skipped samples, late cross-process samples, inputs refused, stale inputs, faults',
          'bench operator console'),
    Topic('faults_active', 'faults/active', DiagnosticArray, 'on change', 'faults',
          'every node with injected faults', ('users', 'recorders', 'ceva-bench plot'),
          'one DiagnosticStatus per injected fault active now (name = the fault, message = '
          'what it does, hardware_id = the node applying it, values = kind, target, start_s, '
          'duration_s and its parameters); empty when none is',
          "the bench operator's fault log (ceva_ros.ros.faults)"),
    Topic('run_end', 'bench/end', UInt64, 'once, when a run ends', 'faults',
          'the harness (ceva-bench run, Graph.run)',
          ('every bench node (stop_at_run_end)', 'external nodes'),
          "the run's last sample: the run is over; a node with stop_at_run_end ends its "
          'process (as on SIGINT); a plain rclpy node may subscribe and stop',
          'none (the end of a test run)'),
    Topic('clock', '/clock', Clock, 'per lockstep sample', 'clock',
          'the lockstep group hosting the plant emulator', ('every node (use_sim_time)',),
          'simulated time k * Ts', 'none (simulation only)'),
)

#: Topics by key.
TOPICS: Dict[str, Topic] = {t.key: t for t in _TOPICS}

#: The arrays each JointState signal fills (one value per joint; the others are empty), from
#: its layout: what the codec's template of the signal is built from.
SIGNAL_FIELDS: Dict[str, Tuple[str, ...]] = {
    t.key: t.layout.fields for t in _TOPICS if t.layout is not None}


#: The engine's signals (:mod:`ceva_ros.core.engine_sides`): key -> (topic name, the valve
#: wire it carries, publisher, what it holds). One ``JointState`` per sample with one joint per
#: valve, named as the valve (``cyl2_intake1``), as a robot publishes all its joints.
ENGINE_SIGNALS = {
    'engine_servo_command': ('engine/servo/command', 'servo_command', 'engine_controller',
                             "every valve's servo command delta(t) of eq (14): effort, V"),
    'engine_laser_lift': ('engine/laser/lift', 'laser_lift', 'engine_hardware',
                          "every valve's measured lift x_m (laser, Table 1): position, m "
                          '(NaN: a lost laser sample)'),
    'engine_open_detector_state': (
        'engine/open_detector/state', 'open_detector_state', 'engine_hardware',
        "every valve's opening time detector (eq 15): position contact (0/1), velocity "
        'Delta t_measured (s, 0 before the first), effort measurements so far; joint '
        '<valve>/missed: position edges missed so far'),
    'engine_close_detector_state': (
        'engine/close_detector/state', 'close_detector_state', 'engine_hardware',
        "every valve's closing time detector (eq 15), as engine/open_detector/state"),
    'engine_controller_status': (
        'engine/controller/status', 'controller_status', 'engine_controller',
        "every valve's timing controller and identifier: position K (eq 14), velocity b_hat "
        '(eqs 6-12, N s/m; NaN before the first), effort E_timing of the opening (eq 15, s; '
        'NaN before the first); joint <valve>/close: effort E_timing of the closing'),
}


def engine_layout(key: str, valves) -> Layout:
    """Return the layout of engine signal ``key`` for the valves ``valves`` (their names)."""
    valves = tuple(valves)
    if key == 'engine_servo_command':
        return Layout((_E,), tuple((f'{v}.command_v', v, _E, 'V', f'servo command of {v}')
                                   for v in valves))
    if key == 'engine_laser_lift':
        return Layout((_P,), tuple((f'{v}.lift', v, _P, 'm', f'measured lift of {v}')
                                   for v in valves))
    if key in ('engine_open_detector_state', 'engine_close_detector_state'):
        chans = []
        for v in valves:
            chans += [(f'{v}.contact', v, _P, '1', 'contact (0/1, debounced)'),
                      (f'{v}.elapsed_s', v, _V, 's', 'last Delta t_measured of eq (15)'),
                      (f'{v}.count', v, _E, '1', 'measurements so far')]
        chans += [(f'{v}.missed', f'{v}/missed', _P, '1', 'edges missed so far')
                  for v in valves]
        return Layout((_P, _V, _E), tuple(chans))
    if key == 'engine_controller_status':
        chans = []
        for v in valves:
            chans += [(f'{v}.K', v, _P, '1', 'timing compensation factor K (eq 14)'),
                      (f'{v}.b_hat', v, _V, 'N s/m', 'identified damping b_hat (eqs 6-12)'),
                      (f'{v}.e_timing_open_s', v, _E, 's', 'E_timing of the opening (eq 15)')]
        chans += [(f'{v}.e_timing_close_s', f'{v}/close', _E, 's',
                   'E_timing of the closing (eq 15)') for v in valves]
        return Layout((_P, _V, _E), tuple(chans))
    raise KeyError(f'unknown engine signal {key!r}; known: {", ".join(ENGINE_SIGNALS)}')


def engine_topics(valves) -> Dict[str, Topic]:
    """
    Return (and enter into the topic map) the engine's signals for the valves ``valves``.

    Their joint names depend on the engine (``ceva_ros.core.engine.engine_valves``), so they
    join :data:`TOPICS` when an engine node is built; every process of one engine builds the
    same ones.
    """
    from ceva_ros.core.topology import ENGINE_WIRES
    out = {}
    for key, (name, _valve_wire, publisher, content) in ENGINE_SIGNALS.items():
        layout = engine_layout(key, valves)
        t = Topic(key, name, JointState, '1 kHz', 'signal', publisher,
                  ENGINE_WIRES[key].consumers, content, "the engine's valves side by side",
                  layout)
        TOPICS[key] = out[key] = t
        SIGNAL_FIELDS[key] = layout.fields
    return out


def topic(key: str) -> Topic:
    """Return the topic with this key (``KeyError`` naming it otherwise)."""
    try:
        return TOPICS[key]
    except KeyError:
        raise KeyError(f'unknown topic key {key!r}; known: {", ".join(TOPICS)}') from None


def markdown_table() -> str:
    """Render the topic map as the Markdown table of docs/interfaces.md."""
    rows = ['| topic | type | rate | QoS | publisher | subscribers | content (SI units) | '
            'bench wire |', '|---|---|---|---|---|---|---|---|']
    qos_text = {
        'signal': 'reliable, keep_last 100, transient_local (subscribers: volatile in real '
                  'time, transient_local in lockstep)',
        'event': 'reliable, keep_last 100, volatile',
        'diagnostics': 'reliable, keep_last 10, volatile',
        'clock': 'best_effort, keep_last 1, volatile',
        'faults': 'reliable, keep_last 10, transient_local',
    }
    for t in _TOPICS:
        mod = t.msg_type.__module__.split('.')[0]
        rows.append(
            f'| `{t.name}` | {mod}/{t.msg_type.__name__} | {t.rate} | {qos_text[t.qos]} | '
            f'{t.publisher} | {", ".join(t.subscribers)} | {t.content} | {t.wire} |')
    return '\n'.join(rows)


def channels_markdown() -> str:
    """Render every signal's channels as the Markdown table of docs/interfaces.md."""
    rows = ['| topic | channel | JointState name | array[index] | unit | meaning |',
            '|---|---|---|---|---|---|']
    for t in _TOPICS:
        if t.layout is None:
            continue
        for c in t.layout.channels.values():
            rows.append(f'| `{t.name}` | `{c.name}` | `{c.joint}` | {c.field}[{c.index}] | '
                        f'{c.unit} | {c.description} |')
    return '\n'.join(rows)
