"""
Per-cycle results of a bench run: from the per-sample trace and the valve's events.

:data:`TRACE_KEYS` are the fields of a trace record (one per sample, as
:meth:`ceva_ros.core.bench.Bench.step` returns it). :func:`plant_events` takes the valve's
events (full lift, seat, seat impact: plant truth) from the plant emulator's outputs,
:func:`evaluate_cycles` makes one row per issued command pulse (the actual and desired events,
their errors, eq 15's elapsed times, K of eq 14 and Table 2, b_hat of eq 10) and
:func:`summarize` the mean and largest errors over the settled cycles. The same figures come
from a recording of the node graph (:mod:`ceva_ros.harness.report`).
"""

import bisect
import math
from typing import Any, Dict, List

from ceva_ros.core.scenario import Reference
import numpy as np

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


def plant_events(k: int, t: float, pout, events: List[Dict[str, Any]]) -> None:
    """
    Append the valve's events of sample ``k`` at time ``t`` (plant truth) to ``events``.

    ``pout`` is the plant emulator's :class:`ceva_ros.core.emulator.EmulatorOutput`: a first
    full-lift arrival (``full_lift_time_s``), a seat arrival (``seat_time_s``) or, without one,
    a seat impact (a bounce: ``impact`` at the sample's time), each with the sample's landing
    velocity.
    """
    landing = pout.landing_velocity_mps
    top, seat = pout.full_lift_time_s, pout.seat_time_s
    if top == top or seat == seat or landing == landing:  # x == x: not nan
        if not math.isnan(top):
            events.append({'kind': 'full_lift_time_s', 'time': top, 'k': k,
                           'landing': landing})
        if not math.isnan(seat):
            events.append({'kind': 'seat_time_s', 'time': seat, 'k': k,
                           'landing': landing})
        elif not math.isnan(landing):
            events.append({'kind': 'impact', 'time': t, 'k': k, 'landing': landing})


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
