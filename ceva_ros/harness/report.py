"""
The harness's results: the collected samples as an offline-bench trace, cycles, the report.

The trace has the offline bench's format (:class:`ceva_ros.core.bench.Bench`), so the
per-cycle results come from the same :func:`ceva_ros.core.bench.evaluate_cycles`. Channels are
read by name (:mod:`ceva_ros.ros.topics`).
"""

import math
from typing import Any, Dict, List

from ceva_ros.core.bench import evaluate_cycles, summarize
from ceva_ros.ros import topics

#: Signals the trace needs.
TRACE_SIGNALS = ('servo_command', 'ecu_desired', 'valve_state', 'open_detector_state',
                 'close_detector_state', 'b_hat', 'controller_status')


def _reader(key: str, name: str):
    """Return a reader of channel ``name`` of signal ``key`` in a (pos, vel, eff) tuple."""
    f, i = topics.topic(key).layout.at(name)
    return lambda sample: sample[f][i]


_R = {(key, name): _reader(key, name) for key in TRACE_SIGNALS
      for name in topics.topic(key).layout.channels}


def _get(sample, key: str, name: str) -> float:
    return _R[(key, name)](sample)


def merge(logs, observed: Dict[str, Dict[int, tuple]], ts: float) -> Dict[str, Dict[int, tuple]]:
    """
    Every signal by sample index, ``(position, velocity, effort)``, from the groups' sample logs.

    ``logs``: a :class:`ceva_ros.ros.samplelog.LogReader` (what each group's nodes published,
    and the raw messages each group took from other processes); a signal no group produced
    comes from what a group took of it, then from ``observed`` (a live DDS observer's
    :attr:`data`). A message that does not decode as its signal is left out.
    """
    from ceva_ros.ros.codec import JointCodec
    ts_ns = int(round(ts * 1e9))
    half = ts_ns // 2
    out: Dict[str, Dict[int, tuple]] = {}
    for key in topics.TOPICS:
        t = topics.topic(key)
        if t.layout is None:
            continue
        store: Dict[int, tuple] = {}
        for sec, nsec, pos, vel, eff in logs.outputs.get(key, ()):
            store[(sec * 1_000_000_000 + nsec + half) // ts_ns] = (pos, vel, eff)
        if not store and logs.inputs.get(key):
            codec = JointCodec(t.channels, t.layout.fields)
            for data in logs.inputs[key]:
                try:
                    sec, nsec, pos, vel, eff = codec.unpack(data)
                except Exception:  # refused or malformed: not a sample of this signal
                    continue
                store.setdefault((sec * 1_000_000_000 + nsec + half) // ts_ns,
                                 (tuple(pos), tuple(vel), tuple(eff)))
        for k, sample in observed.get(key, {}).items():
            store.setdefault(k, sample)
        if store:
            out[key] = store
    return out


def trace(data: Dict[str, Dict[int, tuple]], k0: int, n: int, ts: float) -> Dict[str, Any]:
    """
    Return the samples ``k0 .. k0 + n - 1`` as an offline-bench trace and the plant's events.

    Sample indices and times count from ``k0`` (the run's first sample, the cores' time 0), as
    the offline bench counts them, so that a run gives the same numbers whatever its wire
    frame. A sample missing (real time) is filled with the last value received, and counted
    per signal in ``missing``.
    """
    missing = dict.fromkeys(TRACE_SIGNALS, 0)
    last = dict.fromkeys(TRACE_SIGNALS)
    data = {key: data.get(key, {}) for key in TRACE_SIGNALS}
    rows, events = [], []
    for k in range(k0, k0 + n):
        for key in TRACE_SIGNALS:
            if k in data[key]:
                last[key] = data[key][k]
            else:
                missing[key] += 1
        if any(last[key] is None for key in TRACE_SIGNALS):
            continue
        vs, st = last['valve_state'], last['controller_status']
        ecu, do, dc = last['ecu_desired'], last['open_detector_state'], \
            last['close_detector_state']
        fresh_o = k in data['open_detector_state'] and _get(do, 'open_detector_state', 'event')
        fresh_c = k in data['close_detector_state'] and _get(dc, 'close_detector_state',
                                                             'event')
        j = k - k0
        rows.append({
            'k': j, 't': j * ts, 'oil_temp_c': _get(vs, 'valve_state', 'oil_temp_c'),
            'lift': _get(vs, 'valve_state', 'lift'),
            'velocity': _get(vs, 'valve_state', 'velocity') if vs[1] else 0.0,
            'command_v': _get(last['servo_command'], 'servo_command', 'command_v'),
            'b_hat': _get(last['b_hat'], 'b_hat', 'b_hat'),
            'K': int(_get(st, 'controller_status', 'K')),
            'adv_open': int(_get(st, 'controller_status', 'k_open')),
            'adv_close': int(_get(st, 'controller_status', 'k_close')),
            'contact_open': _get(do, 'open_detector_state', 'contact') > 0.5,
            'contact_close': _get(dc, 'close_detector_state', 'contact') > 0.5,
            'elapsed_open': (_get(do, 'open_detector_state', 'elapsed_s') if fresh_o
                             else math.nan),
            'elapsed_close': (_get(dc, 'close_detector_state', 'elapsed_s') if fresh_c
                              else math.nan),
            'ecu_cycle': int(_get(ecu, 'ecu_desired', 'cycle_index')),
            'ecu_open_cmd': int(_get(ecu, 'ecu_desired', 'open_command_sample')) - k0,
            'ecu_close_cmd': int(_get(ecu, 'ecu_desired', 'close_command_sample')) - k0,
            'rpm_limited': _get(st, 'controller_status', 'rpm_limited') > 0.5,
            'saturated': _get(st, 'controller_status', 'saturated') > 0.5})
        if k in data['valve_state']:
            v = data['valve_state'][k]
            top = _get(v, 'valve_state', 'full_lift_time')
            seat = _get(v, 'valve_state', 'seat_time')
            impact = _get(v, 'valve_state', 'impact_velocity')
            # the event's exact time: the previous sample's time + dt, computed as the plant
            # emulator node computed dt (so it is bit-exact: Sterbenz)
            start = j * ts - ts
            if top >= 0.0:
                events.append({'kind': 'full_lift_time_s', 'time': start + top, 'k': j,
                               'landing': math.nan})
            if seat >= 0.0:
                events.append({'kind': 'seat_time_s', 'time': start + seat, 'k': j,
                               'landing': impact})
            elif impact > 0.0:
                events.append({'kind': 'impact', 'time': j * ts, 'k': j, 'landing': impact})
    return {'rows': rows, 'events': events, 'missing': missing}


def cycles(tr: Dict[str, Any], reference, ts: float) -> List[Dict[str, Any]]:
    """Per-cycle results of a trace, computed as the offline bench computes them."""
    return evaluate_cycles(tr['rows'], tr['events'], reference, ts)


def mark_gaps(cyc: List[Dict[str, Any]], gaps: Dict[str, List[int]], ts: float) -> None:
    """
    Mark each cycle with the late or skipped samples that fell in it (``late_inputs``).

    A cycle spans the samples from its issued rising edge to the next cycle's (the last: to
    the end); ``late_inputs`` counts the cross-process inputs that were late at a sample of
    it, and skipped samples (0: every input of the cycle was on time, as in lockstep).
    """
    starts = [int(round(c['command_open_s'] / ts)) for c in cyc]
    marks = sorted(k for ks in gaps.values() for k in ks)
    for i, c in enumerate(cyc):
        lo = starts[i]
        hi = starts[i + 1] if i + 1 < len(starts) else math.inf
        c['late_inputs'] = sum(1 for k in marks if lo <= k < hi)


def timing(diag: Dict[str, List[Dict[str, str]]]) -> Dict[str, Dict[str, Any]]:
    """Per node: rate, late ticks, skipped and late samples, period and latency p99."""
    out = {}
    for name, windows in sorted(diag.items()):
        if not windows:
            continue
        rates = [float(w.get('achieved_rate_hz', 'nan')) for w in windows]
        p99 = [float(w.get('period_dev_p99_ms', 'nan')) for w in windows]
        last = windows[-1]
        out[name] = {
            'rate_hz': rates[-1] if len(rates) < 3 else float(
                sorted(rates[1:])[len(rates[1:]) // 2]),
            'late_ticks': int(last.get('late_ticks', 0)),
            'skipped_samples': int(last.get('skipped_samples', 0)),
            'late_samples': int(last.get('late_samples', 0)),
            'late_by_input': {key[len('late '):]: int(v) for key, v in last.items()
                              if key.startswith('late ') and key != 'late_ticks'},
            'held_age_max_by_input': {key[len('held_age_max '):]: int(v)
                                      for key, v in last.items()
                                      if key.startswith('held_age_max ')},
            # one-hop latency (stamp to take) p99 of each cross-process input, the whole run
            'latency_p99_ms_by_input': {key[len('latency_p99_ms_run '):]: float(v)
                                        for key, v in last.items()
                                        if key.startswith('latency_p99_ms_run ')},
            # the cross-process inputs taken from another group's cable (ros/cable.py)
            'via_by_input': {key[len('via '):]: v for key, v in last.items()
                             if key.startswith('via ')},
            'period_dev_p99_ms': max(p99[1:] or p99),
            'inputs_refused': int(last.get('inputs_refused', 0)),
            'faults': last.get('faults', ''),
            'group': last.get('group', ''),
        }
    return out


def report(scenario, reference, cyc: List[Dict[str, Any]], tr: Dict[str, Any],
           tim: Dict[str, Dict[str, Any]], settle: int, run: Dict[str, Any]) -> Dict[str, Any]:
    """Return the JSON report of ``ceva-bench run`` (``run``: mode, layout, samples...)."""
    keys = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms',
            'closing_elapsed_ms', 'K', 'b_hat', 'landing_velocity_mps', 'late_inputs')
    summary = summarize(cyc, settle)
    late = {f'{node} {topic}': n for node, t in tim.items()
            for topic, n in t['late_by_input'].items() if n}
    summary.update(run)
    summary.update({
        'samples_per_s': (run['samples'] / run['wall_s'] if run.get('wall_s')
                          else math.nan),
        'missing_samples': tr['missing'],
        'late_samples': sum(late.values()),
        'late_samples_by_input': late,
        # (the hold policy: at a late sample the newest one before is held; how old it got)
        'held_age_max_samples_by_input': {
            f'{node} {topic}': n for node, t in tim.items()
            for topic, n in t.get('held_age_max_by_input', {}).items() if n},
        'skipped_samples': max((t['skipped_samples'] for t in tim.values()), default=0),
    })
    if any('late_inputs' in c for c in cyc):
        summary['cycles_with_late_inputs'] = [c['cycle'] for c in cyc if c.get('late_inputs')]
    return {
        'scenario': scenario.to_dict() | {k: run[k] for k in ('mode', 'layout', 'namespace')
                                          if k in run},
        'reference': {'opening_time_ms': reference.opening_time_s * 1e3,
                      'closing_time_ms': reference.closing_time_s * 1e3,
                      'opening_elapsed_ms': reference.opening_elapsed_s * 1e3,
                      'closing_elapsed_ms': reference.closing_elapsed_s * 1e3},
        'cycles': [{k: c[k] for k in keys if k in c}
                   | {'cycle': c['cycle'], 'oil_temp_c': c['oil_temp_c']} for c in cyc],
        'summary': summary,
        'timing': tim,
    }


def offline_report(bench, settle: int, wall_s: float) -> Dict[str, Any]:
    """
    Return the report of an offline run (:class:`ceva_ros.core.bench.Bench`, run).

    The keys of :func:`report`; the cycles are those a lockstep run of the scenario gives,
    ``timing`` is empty (no node ran) and nothing is missing.
    """
    tr = {'missing': {}}
    run = {'mode': 'offline', 'layout': 'offline', 'samples': bench.k, 'wall_s': wall_s}
    return report(bench.scenario, bench.reference, bench.cycles(), tr, {}, settle, run)
