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

from typing import Dict, List, Tuple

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

    def __init__(self, logger=None):
        self.active: Dict[str, str] = {}
        self.events = 0
        self.raised: set = set()
        self._logger = logger

    def set(self, name: str, text: str) -> None:  # noqa: A003 (the natural verb)
        """Raise (or update the text of) fault ``name``."""
        if name not in self.active:
            self.events += 1
            self.raised.add(name)
            if self._logger is not None:
                self._logger.warning(f'fault {name}: {text}')
        self.active[name] = text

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


def node_status(node, now_steady_ns: int) -> DiagnosticStatus:
    """Return the DiagnosticStatus of a CevaNode (and start its next rate window)."""
    window = max(now_steady_ns - node._window_start, 1)
    rate = node._window_ticks * 1e9 / window
    node._window_ticks = 0
    node._window_start = now_steady_ns
    devs = sorted(node._period_dev_ns)
    node._period_dev_ns = []
    late = sum(inp.late for inp in node.inputs.values())
    refused = node.refused_total()
    # WARN reflects this window: inputs refused or cross-process samples late since the last
    new_refused = refused - getattr(node, '_diag_refused', 0)
    new_late = late - getattr(node, '_diag_late', 0)
    node._diag_refused, node._diag_late = refused, late
    in_window = node.faults.take_window()
    values: List[Tuple[str, str]] = [
        ('mode', 'lockstep' if node.lockstep else 'realtime'),
        ('group', ','.join(node.group.member_names())),
        ('Ts_s', f'{node.timebase.Ts:g}'),
        ('sample', str(node.k)),
        ('ticks', str(node.ticks)),
        ('achieved_rate_hz', f'{rate:.1f}'),
        ('late_ticks', str(node.late_ticks)),
        ('skipped_samples', str(node.skipped_samples)),
        ('late_samples', str(late)),
        ('period_dev_p50_ms', f'{_percentile(devs, 0.5):.3f}'),
        ('period_dev_p99_ms', f'{_percentile(devs, 0.99):.3f}'),
        ('period_dev_max_ms', f'{(devs[-1] / 1e6 if devs else 0.0):.3f}'),
        ('period_dev_p99_ms_run', f'{node.period_hist.percentile_ms(0.99):.3f}'),
        ('inputs_refused', str(refused)),
        ('inputs_stale', str(sum(i.stale_events for i in node.inputs.values()))),
        ('faults', node.faults.text()),
        ('warnings', '; '.join(f'{k}: {v}' for k, v in sorted(node.warnings.items()))),
        ('faults_in_window', ', '.join(in_window)),
        ('fault_events', str(node.faults.events)),
        ('tick_errors', str(node.tick_errors)),
    ]
    for inp in node.inputs.values():
        for reason, n in sorted(inp.refused.items()):
            values.append((f'refused {inp.topic.name}: {reason}', str(n)))
        if not inp.local:
            values.append((f'late {inp.topic.name}', str(inp.late)))
            values.append((f'latency_p99_ms_run {inp.topic.name}',
                           f'{inp.latency_hist.percentile_ms(0.99):.3f}'))
            lat = sorted(inp.latency_ns)
            inp.latency_ns = []
            if lat:
                values.append((f'latency_p50_ms {inp.topic.name}', f'{_percentile(lat, 0.5):.3f}'))
                values.append((f'latency_p99_ms {inp.topic.name}',
                               f'{_percentile(lat, 0.99):.3f}'))
        if not node.lockstep:
            values.append((f'fresh {inp.topic.name}', str(inp.fresh(now_steady_ns)).lower()))
    for key, out in node.outputs.items():
        n = getattr(out, 'published', None)
        if n is not None:
            values.append((f'published {out.topic.name}', str(n)))
    if node.lockstep:
        nxt = node.group.next_sample()
        values.append(('lockstep_next_sample', 'joining' if nxt is None else str(nxt)))
        values.append(('lockstep_waiting_for', ', '.join(node.group.waiting_for())))
    values.extend(node.extra_diagnostics())
    st = DiagnosticStatus()
    st.name = node.fqn
    st.hardware_id = node.get_namespace()
    if node.faults.active:
        st.level = DiagnosticStatus.ERROR
        st.message = 'fault: ' + ', '.join(sorted(node.faults.active))
    elif new_refused or new_late or node.warnings or in_window:
        st.level = DiagnosticStatus.WARN
        st.message = '; '.join(
            ([f'fault {", ".join(in_window)} raised and cleared'] if in_window else []) +
            ([f'{new_refused} input(s) refused'] if new_refused else []) +
            ([f'{new_late} cross-process sample(s) late'] if new_late else []) +
            [f'{k}: {v}' for k, v in sorted(node.warnings.items())])
    else:
        st.level = DiagnosticStatus.OK
        st.message = 'ok'
    st.values = [KeyValue(key=k, value=v) for k, v in values]
    return st
