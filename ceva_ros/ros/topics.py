"""
The one map of the node graph's topics: name, type, rate, QoS, publisher, subscribers, units.

Every node and test takes topic names, message types and QoS profiles from here, and
``docs/interfaces.md`` documents the same table. Names of per-valve signals are relative, so that
a namespace (``-r __ns:=/cyl1/intake``) puts several valves side by side; the lockstep clock,
``/clock`` and ``/diagnostics`` are absolute (one per graph).

Signals that carry named values without a better standard type use ``sensor_msgs/JointState``:
``header.stamp`` is the sample time ``k * Ts`` of the publishing node's clock, ``name`` the
channel names listed here and the values sit in ``position`` / ``velocity`` / ``effort`` (SI
units). The bench wires they stand for are those of the paper's Figures 4, 11 and 12.
"""

from dataclasses import dataclass, field
from typing import Dict, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference

# --- QoS ---------------------------------------------------------------------------------------
#: Depth of the 1 kHz signals: 100 samples (0.1 s) so a burst never drops a sample.
SIGNAL_DEPTH = 100

#: Publishers of 1 kHz signals: reliable, keep_last(100), transient_local. Transient local lets a
#: subscriber that matched late (discovery takes seconds) still receive the first samples, which
#: the lockstep mode needs; a volatile subscriber is compatible with it and sees live data only.
SIGNAL_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: Subscribers of 1 kHz signals in real time: reliable, keep_last(100), volatile (live data).
SIGNAL_SUB_QOS_REALTIME = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=SIGNAL_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: Subscribers of 1 kHz signals in lockstep: transient_local, so no sample is lost to discovery.
SIGNAL_SUB_QOS_LOCKSTEP = SIGNAL_PUB_QOS

#: Event topics (one message per detected event): reliable, keep_last(100), volatile.
EVENT_QOS = SIGNAL_SUB_QOS_REALTIME

#: ``/diagnostics``: reliable, keep_last(10), volatile (the ROS default).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: ``/clock``: best effort, keep_last(1), as rclpy's TimeSource subscribes to it.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

#: Lockstep step and acknowledgement: reliable, keep_last(1000), volatile. Volatile on purpose:
#: a stale clock or node of an earlier run must not replay its steps or acks into a new run; a
#: step or ack lost to late discovery is recovered by the clock's re-send on ack timeout.
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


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
    channels: Tuple[str, ...] = field(default=())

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
    'lockstep': LOCKSTEP_QOS,
}

#: Channel names of ``ecu/desired`` (all in ``position``; see docs/interfaces.md).
ECU_DESIRED_CHANNELS = (
    'v_desired_preview',      # V, desired command v_desired(k + L) of eq (13), L = preview
    'preview_samples',        # 1, L
    'cycle_index',            # 1, engine cycle of sample k
    'open_command_sample',    # sample index of the desired opening command edge of the cycle
    'close_command_sample',   # sample index of the desired closing command edge
    'desired_open_sample',    # sample index of the desired full-open event (40 C reference)
    'desired_close_sample',   # sample index of the desired seat event
    'rpm',                    # rev/min, engine speed
)

#: Channel names of ``valve/state``: lift, velocity and net hydraulic force, then pressures.
VALVE_STATE_CHANNELS = ('valve', 'p1', 'p2', 'seated', 'full_open', 'landing_velocity',
                        'oil_temp_c', 'full_lift_time', 'seat_time', 'impact_velocity')
#: In ``valve/state``: ``full_lift_time`` / ``seat_time`` are the exact (sub-sample) times, in
#: stamp-frame seconds, of a first arrival at full lift / first seat impact during this sample,
#: -1 when none; ``impact_velocity`` the largest seat impact speed during this sample, 0 if none.
NO_EVENT = -1.0

#: Channel names of ``<detector>/state`` (all in ``position``).
DETECTOR_STATE_CHANNELS = ('contact', 'elapsed_s', 'count', 'missed', 'event')

#: Channel names of ``identifier/b_hat`` (``position``).
B_HAT_CHANNELS = ('b_hat', 'adapting')

#: Channel names of ``controller/status`` (all in ``position``).
CONTROLLER_STATUS_CHANNELS = (
    'K', 'k_open', 'k_close', 'e_timing_open_s', 'e_timing_close_s', 'event_error_open_s',
    'event_error_close_s', 'cycle_updated', 'rpm_limited', 'saturated', 'late', 'command_on')

_TOPICS = (
    Topic('ecu_desired', 'ecu/desired', JointState, '1 kHz', 'signal', 'ecu_timing_generator',
          ('timing_controller',),
          'position[] by name: v_desired_preview [V] = v_desired(k+L) of eq (13), '
          'preview_samples L, cycle_index, open/close_command_sample (desired command edges, '
          'sample index), desired_open/close_sample (desired events, sample index), rpm [rev/min]',
          'ECU -> MicroAutoBox: engine speed, crank angle and desired valve timing (Fig. 11 '
          '"valve timing generator")', ECU_DESIRED_CHANNELS),
    Topic('servo_command', 'servo/command', JointState, '1 kHz', 'signal', 'timing_controller',
          ('plant_emulator', 'open_detector', 'close_detector', 'damping_identifier'),
          "name ['servo_valve'], effort [V] 0..12: the servo valve command delta(t) of eq (14)",
          'MicroAutoBox analogue output -> servo valve driver (Fig. 4, 12)', ('servo_valve',)),
    Topic('valve_state', 'valve/state', JointState, '1 kHz', 'signal', 'plant_emulator',
          ('open_detector', 'close_detector'),
          "name ['valve', 'p1', 'p2', 'seated', 'full_open', 'landing_velocity', 'oil_temp_c', "
          "'full_lift_time', 'seat_time', 'impact_velocity']: valve "
          'position = lift [m], velocity [m/s], effort = net hydraulic force P1*A1 - P2*A2 '
          '[N]; p1/p2 position = chamber pressures [Pa]; seated/full_open position = stop '
          'contact flag (0/1); landing_velocity position = speed of the last seat impact '
          '[m/s]; oil_temp_c [degC]; full_lift_time / seat_time = exact time [s, stamp frame] '
          'of a first full-lift arrival / first seat impact within this sample, -1 if none; '
          'impact_velocity = largest seat impact speed within this sample [m/s], 0 if none; '
          'unused velocity/effort entries are 0',
          'the real valve stem (truth; the detectors are contacts on it) and the chamber '
          'pressures (Fig. 4, 5)', VALVE_STATE_CHANNELS),
    Topic('laser_lift', 'laser/lift', JointState, '1 kHz', 'signal', 'plant_emulator',
          ('damping_identifier',),
          "name ['valve'], position = measured lift [m] (laser sensor, Table 1)",
          'Micro-Epsilon optoNCDT 1700 laser -> MicroAutoBox analogue input (Fig. 12)',
          ('valve',)),
    Topic('open_detector_state', 'open_detector/state', JointState, '1 kHz', 'signal',
          'open_detector', ('timing_controller',),
          'position[] by name: contact (0/1, debounced), elapsed_s [s] = last Delta '
          't_measured of eq (15), command edge -> detected edge (0 while count = 0), count of '
          'measurements, missed edges, event (1 on the sample a measurement completes)',
          'opening time detector -> MicroAutoBox digital input (Fig. 11)',
          DETECTOR_STATE_CHANNELS),
    Topic('close_detector_state', 'close_detector/state', JointState, '1 kHz', 'signal',
          'close_detector', ('timing_controller',),
          'as open_detector/state, for the seat contact',
          'closing time detector -> MicroAutoBox digital input (Fig. 11)',
          DETECTOR_STATE_CHANNELS),
    Topic('open_detector_event', 'open_detector/event', TimeReference, 'per event', 'event',
          'open_detector', ('users',),
          'header.stamp = detection time, time_ref = command edge time, source = detector',
          'oscilloscope view of the detector edge (Fig. 12)'),
    Topic('close_detector_event', 'close_detector/event', TimeReference, 'per event', 'event',
          'close_detector', ('users',),
          'header.stamp = detection time, time_ref = command edge time, source = detector',
          'oscilloscope view of the detector edge (Fig. 12)'),
    Topic('b_hat', 'identifier/b_hat', JointState, '1 kHz', 'signal', 'damping_identifier',
          ('timing_controller',),
          "name ['b_hat', 'adapting'], position = identified damping b_hat_n [N s/m] "
          '(eqs 6-12) and adapting flag (0/1, eq 7 applied this sample)',
          'parameter identification block of Fig. 8 inside the MicroAutoBox', B_HAT_CHANNELS),
    Topic('controller_status', 'controller/status', JointState, '1 kHz', 'signal',
          'timing_controller', ('users',),
          'position[] by name: K (eq 14), k_open/k_close advances [samples], '
          'e_timing_open_s/e_timing_close_s [s] (eq 15; NaN before the first measurement), '
          'event_error_open_s/event_error_close_s [s] (actual - desired event, + = late), '
          'flags cycle_updated, rpm_limited, saturated, late, command_on (0/1)',
          'valve timing controller state (Fig. 11, Table 2)', CONTROLLER_STATUS_CHANNELS),
    Topic('diagnostics', '/diagnostics', DiagnosticArray, '1 Hz', 'diagnostics', 'every node',
          ('users',),
          'one DiagnosticStatus per node (name = node FQN): achieved rate, late ticks, '
          'inputs refused, stale inputs, faults', 'bench operator console'),
    Topic('clock', '/clock', Clock, 'per lockstep step', 'clock', 'lockstep clock',
          ('every node (use_sim_time)',), 'simulated time k * Ts', 'none (simulation only)'),
    Topic('lockstep_step', '/lockstep/step', Clock, 'per lockstep step', 'lockstep',
          'lockstep clock', ('every node in lockstep',),
          'clock = k * Ts: the step every node must complete (reliable copy of /clock)',
          'none (simulation only)'),
    Topic('lockstep_ack', '/lockstep/ack', TimeReference, 'per step per node', 'lockstep',
          'every node in lockstep', ('lockstep clock',),
          'header.stamp = k * Ts of the completed step, source = node FQN (published after the '
          "node's outputs of step k)", 'none (simulation only)'),
)

#: Topics by key.
TOPICS: Dict[str, Topic] = {t.key: t for t in _TOPICS}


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
        'lockstep': 'reliable, keep_last 1000, volatile',
    }
    for t in _TOPICS:
        mod = t.msg_type.__module__.split('.')[0]
        rows.append(
            f'| `{t.name}` | {mod}/{t.msg_type.__name__} | {t.rate} | {qos_text[t.qos]} | '
            f'{t.publisher} | {", ".join(t.subscribers)} | {t.content} | {t.wire} |')
    return '\n'.join(rows)
