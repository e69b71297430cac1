"""
Robustness: every fault of :mod:`ceva_ros.core.faults` against every controller.

``faults``: the offline bench (:class:`ceva_ros.core.bench.Bench` with ``faults=[...]``) at
-3 degC and 1000 rpm (the cold valve of Figures 13 and 14, 7 ms late in open loop, so that the
controllers have something to compensate), each fault injected once the controllers have
settled, for a few engine cycles, then removed. Per fault and controller one row: whether the
monitors (:mod:`ceva_ros.core.monitors`) named it and how many engine cycles after its first
effect, the opening and closing event errors (mean and max of |actual - desired|, plant
truth, section 4.2) over the cycles from the fault on, the largest landing velocity (section
2.1: at most 0.3 m/s) and whether the valve was ever off its seat outside its schedule.

"Outside its schedule": off the seat (lift above the close detector's 0.05 mm) at a sample
outside every window ``[desired opening command - the controller's largest advance - 1,
desired closing command + its largest retard + the slowest valve's closing time (19 ms,
-20 degC) + 2]`` of the ECU's desired pulses (eq 13; the advance bounds of eq 14).
"""

import math
from typing import Any, Dict, List, Optional, Sequence

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.ecu import SLOWEST_CLOSING_TIME_S
from ceva_ros.core.faults import expected_detections, make_fault
from ceva_ros.experiments.common import figure, Plan, RPM, Task
import numpy as np

CONTROLLERS = ('open-loop', 'paper-sensorless', 'paper-identified', 'improved')
OIL_TEMP_C = -3.0
#: Fault cases: name -> (fault type, target, parameters, when). ``when``: 'rest' (the valve
#: seated, mid-way between two pulses), 'pulse' (inside a pulse: the crashes, as the SIGKILL
#: of a process in test_kill.py), 'open' (the valve at full lift: a spool stuck open).
CASES: Dict[str, tuple] = {
    'laser_noise': ('laser_noise', None, {'std_m': 5e-6}, 'rest'),
    'laser_bias': ('laser_bias', None, {'bias_m': 0.1e-3}, 'rest'),
    'laser_gain': ('laser_gain', None, {'gain': 0.97}, 'rest'),
    'laser_dropout_nan': ('laser_dropout', None, {'mode': 'nan', 'rate': 0.05}, 'rest'),
    'laser_dropout_held': ('laser_dropout', None, {'mode': 'hold', 'rate': 0.1}, 'rest'),
    'laser_stuck': ('laser_stuck', None, {}, 'rest'),
    'laser_resolution': ('laser_resolution', None, {'resolution_m': 0.2e-3}, 'rest'),
    'open_detector_stuck_closed': ('detector_stuck_closed', 'open_detector', {}, 'rest'),
    'close_detector_stuck_closed': ('detector_stuck_closed', 'close_detector', {}, 'rest'),
    'open_detector_stuck_open': ('detector_stuck_open', 'open_detector', {}, 'rest'),
    'close_detector_stuck_open': ('detector_stuck_open', 'close_detector', {}, 'rest'),
    'open_detector_missed': ('detector_missed', 'open_detector', {'rate': 0.5}, 'rest'),
    'close_detector_missed': ('detector_missed', 'close_detector', {'rate': 0.5}, 'rest'),
    'open_detector_chatter': ('detector_chatter', 'open_detector',
                              {'count': 3, 'bounce_s': 1e-3}, 'rest'),
    'close_detector_chatter': ('detector_chatter', 'close_detector',
                               {'count': 3, 'bounce_s': 1e-3}, 'rest'),
    'open_detector_delay': ('detector_delay', 'open_detector', {'samples': 3}, 'rest'),
    'close_detector_delay': ('detector_delay', 'close_detector', {'samples': 3}, 'rest'),
    'servo_delay': ('servo_delay', None, {'samples': 3}, 'rest'),
    'servo_gain': ('servo_gain', None, {'gain': 0.8}, 'rest'),
    'servo_stuck_closed': ('servo_stuck', None, {}, 'rest'),
    'servo_stuck_open': ('servo_stuck', None, {}, 'open'),
    'supply_drop_step': ('supply_drop', None, {'scale': 0.6}, 'rest'),
    'supply_drop_ramp': ('supply_drop', None, {'scale': 0.6, 'ramp_s': 0.5}, 'rest'),
    'leakage': ('leakage', None, {'scale': 100.0}, 'rest'),
    'oil_step': ('oil_step', None, {'step_c': -17.0}, 'rest'),
    'wire_drop_1pct': ('wire_drop', '*', {'rate': 0.01}, 'rest'),
    'wire_drop_10pct_servo_command': ('wire_drop', 'servo_command', {'rate': 0.1}, 'rest'),
    'wire_delay_servo_command': ('wire_delay', 'servo_command', {'samples': 2}, 'rest'),
    'wire_delay_detector_states': ('wire_delay', 'open_detector_state', {'samples': 5}, 'rest'),
    'wire_delay_valve_state': ('wire_delay', 'valve_state', {'samples': 2}, 'rest'),
    'wire_duplicate': ('wire_duplicate', '*', {'rate': 1.0}, 'rest'),
    'crash_ecu_timing_generator': ('crash', 'ecu_timing_generator', {}, 'pulse'),
    'crash_timing_controller': ('crash', 'timing_controller', {}, 'pulse'),
    'crash_plant_emulator': ('crash', 'plant_emulator', {}, 'pulse'),
    'crash_open_detector': ('crash', 'open_detector', {}, 'pulse'),
    'crash_close_detector': ('crash', 'close_detector', {}, 'pulse'),
    'crash_damping_identifier': ('crash', 'damping_identifier', {}, 'pulse'),
}
#: The fault experiment's goal for the improved controller: within 1 ms mean error under these.
IMPROVED_GOAL_CASES = ('laser_noise', 'open_detector_chatter', 'close_detector_chatter',
                       'wire_drop_1pct')
IMPROVED_GOAL_MS = 1.0
DETECTION_GOAL_CYCLES = 2.0
LANDING_GOAL_MPS = 0.3
#: Row keys every row of the fault experiment has (docs/faults.md), in this order.
ROW_KEYS = ('fault', 'kind', 'controller', 'detected', 'detection_cycles',
            'opening_error_ms_mean', 'opening_error_ms_max', 'closing_error_ms_mean',
            'closing_error_ms_max', 'landing_velocity_mps_max', 'opened_outside_schedule')


def case_fault(name: str, start_s: float, duration_s: Optional[float], seed: int = 0):
    """Return the :class:`ceva_ros.core.faults.Fault` of a case."""
    ftype, target, params, _ = CASES[name]
    return make_fault(ftype, target, start_s, duration_s, seed, **params)


def case_start(name: str, settle_cycles: int, cycle_s: float, offset_s: float) -> float:
    """
    Return the injection time of a case: in the cycle ``settle_cycles`` (0 = the first).

    'rest': 60 ms after the desired opening command (the valve is seated again, for every
    controller); 'pulse': 10 ms after it (every controller's pulse is on); 'open': 25 ms
    after it (the valve rests at full lift).
    """
    when = CASES[name][3]
    base = offset_s + settle_cycles * cycle_s
    return base + {'rest': 0.06 * cycle_s / 0.12, 'pulse': 0.01, 'open': 0.025}[when]


def _allowed_windows(bench: Bench, mode: str) -> List[tuple]:
    cfg = bench.controller.config
    ts = bench.Ts
    if mode == 'improved':
        adv, ret = cfg.improved_max_advance_samples, cfg.improved_max_retard_samples
    elif mode == 'open-loop':
        adv, ret = 0, 0
    else:
        adv, ret = cfg.k_cap * cfg.advance_per_k_samples, 0
    close = int(round(SLOWEST_CLOSING_TIME_S / ts))
    cols = bench.columns(('ecu_open_cmd', 'ecu_close_cmd'))
    pulses = sorted(set(zip(cols['ecu_open_cmd'], cols['ecu_close_cmd'])))
    return [(a - adv - 1, b + ret + close + 2) for a, b in pulses]


def opened_outside_schedule(bench: Bench, mode: str, from_k: int = 0) -> bool:
    """Return True when the valve was off its seat outside every allowed window (above)."""
    windows = _allowed_windows(bench, mode)
    level = bench.det_close.config.close_threshold_m
    lift = bench.columns(('lift',))['lift']
    for k in range(from_k, len(lift)):
        if lift[k] > level and not any(a <= k <= b for a, b in windows):
            return True
    return False


def fault_row(case: str, controller: str, cycles: int, settle_cycles: int,
              fault_cycles: int, seed: int = 0) -> Dict[str, Any]:
    """
    Run one case with one controller; return its row (see the module docstring).

    The fault starts in cycle ``settle_cycles`` (:func:`case_start`) and lasts
    ``fault_cycles`` engine cycles (a crash: 0.3 s); ``cycles`` in all.
    """
    sc = Scenario(oil_temp_c=OIL_TEMP_C, rpm=RPM, cycles=cycles, controller=controller)
    probe = Bench(sc)
    ts = probe.Ts
    cycle_s = probe.cycle_samples * ts
    offset = probe.ecu.config.start_offset_s
    start = case_start(case, settle_cycles, cycle_s, offset)
    ftype = CASES[case][0]
    duration = 0.3 if ftype == 'crash' else fault_cycles * cycle_s
    fault = case_fault(case, start, duration, seed)
    bench = Bench(sc, faults=[fault]).run()
    k_start = fault.start_sample(ts)
    k_end = fault.end_sample(ts)
    onsets = [fs.onset_sample(fault) for fs in bench.fault_sets.values()]
    onsets = [o for o in onsets if o is not None]
    onset = min(onsets) if onsets else None
    expected = expected_detections(fault)
    events = bench.monitor_events()
    raised = {}
    for e in events:
        if e['event'] == 'raised' and e['k'] >= k_start:
            raised.setdefault(e['name'], e['k'])
    hits = {n: raised[n] for n in expected if n in raised}
    first = min(hits.values()) if hits else None
    n_cycle = bench.cycle_samples
    detection_cycles = None
    if first is not None and onset is not None:
        detection_cycles = round((first - onset) / n_cycle, 3)
    # still active at the end, or cleared after the fault ended (nothing latched)
    active = {}
    for e in events:
        if e['event'] == 'raised':
            active[e['name']] = e['k']
        else:
            active.pop(e['name'], None)
    last_clear = max((e['k'] for e in events if e['event'] == 'cleared'), default=None)
    rows = bench.fault_cycles()
    sel = [r for r in rows if r['command_close_s'] >= start]

    def stat(key, fn):
        vals = [abs(r[key]) for r in sel if not math.isnan(r[key])]
        return float(fn(vals)) if vals else math.nan
    landings = [abs(e['landing']) for e in bench.events
                if e['k'] >= k_start and not math.isnan(e['landing'])]
    fallbacks = sorted({r['fallback'] for r in sel if r['fallback']})
    kind = fault.kind
    row = {
        'fault': case, 'kind': kind, 'controller': controller,
        'detected': bool(hits), 'detection_cycles': detection_cycles,
        'opening_error_ms_mean': stat('opening_error_ms', np.mean),
        'opening_error_ms_max': stat('opening_error_ms', np.max),
        'closing_error_ms_mean': stat('closing_error_ms', np.mean),
        'closing_error_ms_max': stat('closing_error_ms', np.max),
        'landing_velocity_mps_max': max(landings) if landings else math.nan,
        'opened_outside_schedule': opened_outside_schedule(bench, controller, k_start),
        'fault_type': ftype, 'target': fault.target, 'label': fault.label,
        'params': dict(fault.params), 'start_s': start, 'duration_s': duration,
        'onset_s': None if onset is None else onset * ts,
        'expected': list(expected), 'detected_as': sorted(hits),
        'detected_at_s': {n: k * ts for n, k in sorted(hits.items())},
        'other_faults': sorted(set(raised) - set(expected)),
        'active_at_end': sorted(active),
        'cleared_after_end_s': (None if k_end is None or active or last_clear is None
                                else max(0.0, (last_clear - k_end) * ts)),
        'fallback': fallbacks,
        'events_missing': sum(1 for r in sel if math.isnan(r['opening_error_ms'])
                              or math.isnan(r['closing_error_ms'])),
        'cycles_evaluated': len(sel),
    }
    return row


def plan_faults(fast: bool = False, cases: Optional[Sequence[str]] = None,
                controllers: Sequence[str] = CONTROLLERS, cycles: Optional[int] = None,
                settle_cycles: Optional[int] = None, fault_cycles: Optional[int] = None,
                seed: int = 0) -> Plan:
    """Every fault case against every controller: detection, errors, landing, schedule."""
    cases = tuple(CASES) if cases is None else tuple(cases)
    for c in cases:
        if c not in CASES:
            raise ValueError(f'parameter cases: {c!r} not allowed: one of {", ".join(CASES)}')
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f'parameter controllers: {c!r} not allowed: one of '
                             f'{", ".join(CONTROLLERS)}')
    settle_cycles = settle_cycles if settle_cycles is not None else (3 if fast else 6)
    fault_cycles = fault_cycles if fault_cycles is not None else (3 if fast else 6)
    cycles = cycles if cycles is not None else settle_cycles + fault_cycles + (3 if fast else 5)
    tasks = [Task(fault_row, (case, ctl, cycles, settle_cycles, fault_cycles, seed),
                  cost=cycles * 120.0, label=f'{case} {ctl}')
             for case in cases for ctl in controllers]
    return Plan(tasks, finish_faults, {'cases': list(cases), 'controllers': list(controllers),
                                       'cycles': cycles, 'settle_cycles': settle_cycles,
                                       'fault_cycles': fault_cycles, 'seed': seed})


def goals(rows: List[Dict[str, Any]]) -> Dict[str, Any]:
    """Check the fault experiment's goals; each entry lists the rows that miss it (empty: met)."""
    missed_detection = [
        (r['fault'], r['controller'], r['detection_cycles']) for r in rows
        if r['kind'] in ('sensor', 'wire') and not (
            r['detected'] and r['detection_cycles'] is not None
            and r['detection_cycles'] <= DETECTION_GOAL_CYCLES)]
    outside = [(r['fault'], r['controller']) for r in rows if r['opened_outside_schedule']]
    landing = [(r['fault'], r['controller'], r['landing_velocity_mps_max']) for r in rows
               if r['landing_velocity_mps_max'] is not None
               and not math.isnan(r['landing_velocity_mps_max'])
               and r['landing_velocity_mps_max'] > LANDING_GOAL_MPS]
    improved = []
    for r in rows:
        if r['controller'] == 'improved' and r['fault'] in IMPROVED_GOAL_CASES:
            worst = max(r['opening_error_ms_mean'], r['closing_error_ms_mean'])
            if not worst <= IMPROVED_GOAL_MS:
                improved.append((r['fault'], worst))
    spurious = [(r['fault'], r['controller'], r['other_faults']) for r in rows
                if r['other_faults'] and r['kind'] in ('actuator', 'hydraulic')]
    latched = [(r['fault'], r['controller'], r['active_at_end']) for r in rows
               if r['active_at_end']]
    return {
        'sensor_and_wire_detected_within_2_cycles': not missed_detection,
        'missed_detection': missed_detection,
        'never_open_outside_schedule': not outside, 'opened_outside_schedule': outside,
        'landing_at_most_0_3_mps': not landing, 'landing_above_0_3_mps': landing,
        'improved_within_1_ms': not improved, 'improved_above_1_ms': improved,
        'sensor_blamed_under_actuator_or_hydraulic': spurious,
        'still_active_at_end': latched,
    }


def finish_faults(rows, cases, controllers, cycles, settle_cycles, fault_cycles, seed):
    """Return the data and figure of the fault experiment."""
    data = {'oil_temp_c': OIL_TEMP_C, 'rpm': RPM, 'cycles': cycles,
            'settle_cycles': settle_cycles, 'fault_cycles': fault_cycles, 'seed': seed,
            'controllers': controllers, 'cases': {c: {
                'fault': CASES[c][0], 'target': CASES[c][1], 'params': CASES[c][2],
                'when': CASES[c][3]} for c in cases},
            'improved_goal_cases': list(IMPROVED_GOAL_CASES), 'goals': goals(rows),
            'rows': rows}
    return data, fault_figure(rows, cases, controllers)


def fault_figure(rows, cases, controllers):
    """Heat map of the mean event errors, detection latency per case, safety marks."""
    by = {(r['fault'], r['controller']): r for r in rows}
    n = len(cases)
    fig = figure((11, 0.28 * n + 2.2))
    ax_err, ax_det = fig.subplots(1, 2, gridspec_kw={'width_ratios': [3, 1.3]}, sharey=True)
    grid = np.full((n, len(controllers)), math.nan)
    vmax = 10.0
    for i, case in enumerate(cases):
        for j, ctl in enumerate(controllers):
            r = by.get((case, ctl))
            if r is None:
                continue
            v = max(r['opening_error_ms_mean'], r['closing_error_ms_mean'])
            grid[i, j] = v
            txt = 'no ev.' if math.isnan(v) else (f'{v:.0f}' if v >= 9.95 else f'{v:.1f}')
            if r['opened_outside_schedule']:
                txt += ' OUT'
            land = r['landing_velocity_mps_max']
            if land is not None and not math.isnan(land) and land > LANDING_GOAL_MPS:
                txt += ' L'
            ax_err.text(j, i, txt, ha='center', va='center', fontsize=6,
                        color='w' if (not math.isnan(v) and v < 0.6 * vmax) else 'k')
    ax_err.imshow(np.ma.masked_invalid(np.minimum(grid, vmax)), cmap='viridis', vmin=0.0,
                  vmax=vmax, aspect='auto')
    ax_err.set_facecolor('0.8')
    ax_err.set_xticks(range(len(controllers)))
    ax_err.set_xticklabels(controllers, fontsize=7)
    ax_err.set_yticks(range(n))
    ax_err.set_yticklabels(cases, fontsize=6)
    ax_err.set_title('max(mean |open err|, mean |close err|) [ms] from the fault on\n'
                     '(OUT: off the seat outside its schedule, L: landing > 0.3 m/s)',
                     fontsize=8)
    colors = {'sensor': 'tab:blue', 'wire': 'tab:orange', 'crash': 'tab:red',
              'actuator': 'tab:grey', 'hydraulic': 'tab:grey'}
    for i, case in enumerate(cases):
        vals = [by[(case, c)]['detection_cycles'] for c in controllers
                if (case, c) in by and by[(case, c)]['detection_cycles'] is not None]
        kind = next((by[(case, c)]['kind'] for c in controllers if (case, c) in by), 'sensor')
        if vals:
            ax_det.barh(i, max(vals), color=colors[kind], height=0.7)
        else:
            ax_det.text(0.02, i, 'not named' if kind in ('actuator', 'hydraulic')
                        else 'MISSED', va='center', fontsize=6)
    ax_det.axvline(DETECTION_GOAL_CYCLES, color='r', ls='--', lw=1)
    ax_det.set_xlabel('engine cycles from the first effect to the name\n(worst controller; '
                      'red: the 2-cycle goal)', fontsize=7)
    ax_det.set_xlim(0, 2.5)
    ax_det.tick_params(labelsize=7)
    fig.suptitle(f'Faults at {OIL_TEMP_C:g} degC, {RPM:g} rpm: blue sensor, orange wire, red '
                 'crash (grey: actuator / hydraulic, not a monitor goal)', fontsize=9)
    fig.tight_layout()
    return fig


def faults_table(rows: List[Dict[str, Any]], controllers: Sequence[str] = CONTROLLERS) -> str:
    """Format the rows as markdown: per case, detection and per controller mean errors."""
    by = {(r['fault'], r['controller']): r for r in rows}
    cases = list(dict.fromkeys(r['fault'] for r in rows))
    out = ['| fault | kind | named as | cycles | ' + ' | '.join(controllers) + ' |',
           '|---|---|---|---|' + '---|' * len(controllers)]
    for case in cases:
        rs = [by[(case, c)] for c in controllers if (case, c) in by]
        dets = [r['detection_cycles'] for r in rs if r['detection_cycles'] is not None]
        names = sorted({n for r in rs for n in r['detected_as']})
        if len(names) > 2:
            suffix = names[0].rsplit('_', 1)[-1]
            if all(n.endswith('_' + suffix) for n in names):
                names = [f'{len(names)} wires *_{suffix}']
        cells = []
        for r in rs:
            o, c = r['opening_error_ms_mean'], r['closing_error_ms_mean']
            cell = ('-' if math.isnan(o) else f'{o:.2f}') + ' / ' + \
                ('-' if math.isnan(c) else f'{c:.2f}')
            marks = []
            if r['opened_outside_schedule']:
                marks.append('OUT')
            land = r['landing_velocity_mps_max']
            if land is not None and not math.isnan(land) and land > LANDING_GOAL_MPS:
                marks.append(f'L {land:.2f}')
            if r['fallback']:
                marks.append('fb')
            if marks:
                cell += ' ' + ','.join(marks)
            cells.append(cell)
        det = f'{max(dets):.2f}' if dets else ('-' if not rs[0]['expected'] else 'MISSED')
        out.append(f'| {case} | {rs[0]["kind"]} | {", ".join(names) or "-"} | {det} | '
                   + ' | '.join(cells) + ' |')
    return '\n'.join(out)
