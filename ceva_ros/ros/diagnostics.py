"""
A node's health on ``/diagnostics``: faults, sample-clock statistics, inputs.

Every bench node publishes one ``diagnostic_msgs/DiagnosticStatus`` (name = node FQN,
hardware_id = namespace) every ``diagnostics_period_s`` of steady time: level ERROR while a fault
is active, WARN when inputs were refused or cross-process samples arrived late during the
period (or a warning such as an unknown parameter stands), OK otherwise; values: achieved
rate, late ticks, skipped samples, period deviation p50/p99/max, late cross-process samples per
input, inputs refused by reason, stale inputs, active faults.

:class:`Faults` keeps a node's active faults: a fault is raised with a text, reported until it
is cleared, and never latched: whoever raises it clears it when the cause is gone.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

#: Run-wide histograms: bins of this width (ns) up to :data:`HIST_BINS` of them (and one more
#: for everything beyond), so a whole run's p99 is known, not only a window's.
HIST_BIN_NS = 10_000
HIST_BINS = 2_000


class Histogram:
    """A run-wide histogram of durations (ns) in 10 us bins up to 20 ms; percentiles in ms."""

    __slots__ = ('counts', 'n')

    def __init__(self):
        self.counts = [0] * (HIST_BINS + 1)
        self.n = 0

    def add(self, ns: int) -> None:
        """Count one duration."""
        i = ns // HIST_BIN_NS
        self.counts[i if 0 <= i < HIST_BINS else (HIST_BINS if i > 0 else 0)] += 1
        self.n += 1

    def percentile_ms(self, p: float) -> float:
        """Return the upper edge of the bin holding the p-quantile (ms); 0 when empty."""
        if not self.n:
            return 0.0
        want = p * self.n
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= want:
                return (i + 1) * HIST_BIN_NS / 1e6
        return (HIST_BINS + 1) * HIST_BIN_NS / 1e6


class Faults:
    """
    Active faults by name (text), with the number of times any was raised.

    ``raised`` holds the names raised since the last :meth:`take_window` (a fault shorter than
    a diagnostics period is still reported in the window it happened in).
    """

    def __init__(self, logger=None, on_raise=None):
        self.active: Dict[str, str] = {}
        self.events = 0
        self.raised: set = set()
        self._logger = logger
        #: called with the name of a fault that becomes active (publish /diagnostics now)
        self.on_raise = on_raise

    def set(self, name: str, text: str) -> None:  # noqa: A003 (the natural verb)
        """Raise (or update the text of) fault ``name``."""
        new = name not in self.active
        if new:
            self.events += 1
            self.raised.add(name)
            if self._logger is not None:
                self._logger.warning(f'fault {name}: {text}')
        self.active[name] = text
        if new and self.on_raise is not None:
            self.on_raise(name)

    def clear(self, name: str) -> None:
        """Clear fault ``name`` (no-op when not active)."""
        if self.active.pop(name, None) is not None and self._logger is not None:
            self._logger.info(f'fault {name} cleared')

    def take_window(self) -> List[str]:
        """Return the faults active now or raised since the last call (sorted), and reset."""
        names = sorted(set(self.active) | self.raised)
        self.raised = set()
        return names

    def text(self) -> str:
        """All active faults as one line, ``name: text; ...``."""
        return '; '.join(f'{k}: {v}' for k, v in sorted(self.active.items()))


def _percentile(sorted_values: List[int], p: float) -> float:
    if not sorted_values:
        return 0.0
    return sorted_values[min(len(sorted_values) - 1, int(p * len(sorted_values)))] / 1e6


@dataclass(frozen=True)
class InputSnapshot:
    """What one input of a node says of itself for one diagnostics window (plain values)."""

    topic: str
    local: bool
    refused: Tuple[Tuple[str, int], ...]
    late: int
    held_age_max: int
    latency_p99_run_ms: float
    latency_window_ns: Tuple[int, ...]
    fresh: Optional[bool]
    stale_events: int
    #: the cable the input is taken from (:mod:`ceva_ros.ros.cable`; empty: its own topic)
    via: str = ''


@dataclass(frozen=True)
class NodeSnapshot:
    """
    What a node says of itself for one diagnostics window: plain values, taken by the node.

    The node takes it (:meth:`ceva_ros.ros.base_node.CevaNode.snapshot`) and starts its next
    window itself; :func:`node_status` only formats it.
    """

    fqn: str
    namespace: str
    lockstep: bool
    group: str
    Ts: float
    k: Optional[int]
    ticks: int
    rate_hz: float
    late_ticks: int
    skipped_samples: int
    period_devs_ns: Tuple[int, ...]
    period_p99_run_ms: float
    refused_total: int
    new_refused: int
    new_late: int
    faults_active: Tuple[str, ...]
    faults_text: str
    faults_in_window: Tuple[str, ...]
    fault_events: int
    warnings: Tuple[Tuple[str, str], ...]
    tick_errors: int
    inputs: Tuple[InputSnapshot, ...]
    published: Tuple[Tuple[str, int], ...]
    lockstep_next_sample: Optional[str]
    lockstep_waiting_for: Tuple[str, ...]
    extra: Tuple[Tuple[str, str], ...] = field(default=())


#: DiagnosticStatus levels as integers (the message's constants are ``bytes``).
OK, WARN, ERROR = 0, 1, 2


def node_status(snap: NodeSnapshot) -> DiagnosticStatus:
    """Return the DiagnosticStatus (what /diagnostics carries) of a node's snapshot."""
    level, name, message, hardware_id, values = status_fields(snap)
    st = DiagnosticStatus()
    st.level = bytes([level])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=k, value=v) for k, v in values]
    return st


def status_fields(snap: NodeSnapshot) -> Tuple[int, str, str, str, List[Tuple[str, str]]]:
    """
    Return a node's DiagnosticStatus as plain values.

    ``(level, name, message, hardware_id, values)``, ``values`` its ``(key, value)`` pairs:
    what :class:`ceva_ros.ros.codec.DiagnosticArrayCodec` serializes with no message objects.
    """
    devs = sorted(snap.period_devs_ns)
    late = sum(i.late for i in snap.inputs)
    warnings = dict(snap.warnings)
    values: List[Tuple[str, str]] = [
        ('mode', 'lockstep' if snap.lockstep else 'realtime'),
        ('group', snap.group),
        ('Ts_s', f'{snap.Ts:g}'),
        ('sample', str(snap.k)),
        ('ticks', str(snap.ticks)),
        ('achieved_rate_hz', f'{snap.rate_hz:.1f}'),
        ('late_ticks', str(snap.late_ticks)),
        ('skipped_samples', str(snap.skipped_samples)),
        ('late_samples', str(late)),
        ('period_dev_p50_ms', f'{_percentile(devs, 0.5):.3f}'),
        ('period_dev_p99_ms', f'{_percentile(devs, 0.99):.3f}'),
        ('period_dev_max_ms', f'{(devs[-1] / 1e6 if devs else 0.0):.3f}'),
        ('period_dev_p99_ms_run', f'{snap.period_p99_run_ms:.3f}'),
        ('inputs_refused', str(snap.refused_total)),
        ('inputs_stale', str(sum(i.stale_events for i in snap.inputs))),
        ('faults', snap.faults_text),
        ('warnings', '; '.join(f'{k}: {v}' for k, v in sorted(warnings.items()))),
        ('faults_in_window', ', '.join(snap.faults_in_window)),
        ('fault_events', str(snap.fault_events)),
        ('tick_errors', str(snap.tick_errors)),
    ]
    for inp in snap.inputs:
        for reason, n in inp.refused:
            values.append((f'refused {inp.topic}: {reason}', str(n)))
        if not inp.local:
            if inp.via:
                values.append((f'via {inp.topic}', inp.via))
            values.append((f'late {inp.topic}', str(inp.late)))
            values.append((f'held_age_max {inp.topic}', str(inp.held_age_max)))
            values.append((f'latency_p99_ms_run {inp.topic}', f'{inp.latency_p99_run_ms:.3f}'))
            lat = sorted(inp.latency_window_ns)
            if lat:
                values.append((f'latency_p50_ms {inp.topic}', f'{_percentile(lat, 0.5):.3f}'))
                values.append((f'latency_p99_ms {inp.topic}', f'{_percentile(lat, 0.99):.3f}'))
        if inp.fresh is not None:
            values.append((f'fresh {inp.topic}', str(inp.fresh).lower()))
    for topic, n in snap.published:
        values.append((f'published {topic}', str(n)))
    if snap.lockstep_next_sample is not None:
        values.append(('lockstep_next_sample', snap.lockstep_next_sample))
        values.append(('lockstep_waiting_for', ', '.join(snap.lockstep_waiting_for)))
    values.extend(snap.extra)
    if snap.faults_active:
        level = ERROR
        message = 'fault: ' + ', '.join(sorted(snap.faults_active))
    elif snap.new_refused or snap.new_late or warnings or snap.faults_in_window:
        level = WARN
        message = '; '.join(
            ([f'fault {", ".join(snap.faults_in_window)} raised and cleared']
             if snap.faults_in_window else []) +
            ([f'{snap.new_refused} input(s) refused'] if snap.new_refused else []) +
            ([f'{snap.new_late} cross-process sample(s) late'] if snap.new_late else []) +
            [f'{k}: {v}' for k, v in sorted(warnings.items())])
    else:
        level = OK
        message = 'ok'
    return level, snap.fqn, message, snap.namespace, values
