"""
The whole engine (docs/engine.md): a 4x4 cold start, its energy, a deactivation step.

* **Cold start.** The oil warms from -3 to 40 degC on a 4x4 engine with the default spread and
  rail gradient, under each of the paper's controllers (one common calibration: Table 2's
  thresholds for every valve) and the improved one. The result is a valve x cycle heat map of
  the timing error (the larger of the opening and closing errors of each pulse) per
  controller, and the worst error of each from the third cycle on (the ramp included) beside
  the 1 ms line.
* **Lift diagram.** Every valve's lift over crank angle in one settled engine cycle of the
  improved controller's run, after the ramp.
* **Energy.** Hydraulic energy per engine cycle (the supply pressure times the supplied oil of
  every pulse, :mod:`ceva_ros.core.engine_bench`) against the oil temperature at several
  engine speeds, at steady oil, with the improved controller.
* **Deactivation step.** Cylinders 2 and 3 are switched off and on again. The figure shows
  the energy per engine cycle and the lift of one valve of a deactivated cylinder against one
  that fires on, and the firing valves' errors must not change.
"""

import math
from typing import Any, Dict, List, Sequence

from ceva_ros.core.engine import EngineConfig, EngineLayout
from ceva_ros.core.engine_bench import EngineBench, EngineChange
from ceva_ros.core.scenario import Scenario
from ceva_ros.experiments.common import figure, Plan, RPM, series, Task
import numpy as np

#: The controllers compared on the cold start: the paper's (one calibration) and the improved.
CONTROLLERS = ('paper-sensorless', 'paper-identified', 'improved')
#: The 1 ms every valve must hold (the improved controller, despite the spread).
TOLERANCE_MS = 1.0
ENERGY_TEMPS_C = (-3.0, 10.0, 20.0, 40.0)
ENERGY_RPMS = (1000.0, 1500.0, 2000.0)
DEACTIVATED = (2, 3)


def _error(row) -> float:
    vals = [abs(row[k]) for k in ('opening_error_ms', 'closing_error_ms')
            if not math.isnan(row[k])]
    return max(vals) if vals else math.nan


def _cold_start(spec: str, controller: str, start_c: float, end_c: float, ramp_s: float,
                cycles: int, settle: int, lift_cycle: int) -> Dict[str, Any]:
    sc = Scenario(oil_temp_c=start_c, ramp_to_c=end_c, ramp_s=ramp_s, rpm=RPM, cycles=cycles,
                  controller=controller)
    eng = EngineBench(sc, spec, EngineConfig()).run()
    rep = eng.report(settle)
    names = [v.name for v in eng.valves]
    errors = [[_error(r) for r in rep['valves'][n]['cycles']] for n in names]
    # the lift of every valve over one engine cycle (crank angle from its start)
    cycle_n = int(round(120.0 / RPM / eng.Ts))
    k0 = int(round(eng.ecu_config.start_offset_s / eng.Ts)) + lift_cycle * cycle_n
    lifts = {}
    for n in names:
        rows = eng.benches[n]._rows
        lifts[n] = series([rows[k][1].lift_m * 1e3 for k in range(k0, k0 + cycle_n + 1)], 5)
    return {'valves': names, 'errors_ms': errors,
            'worst_settled_ms': max(float(np.nanmax(e[settle:])) for e in errors),
            'summary': rep['engine']['summary'],
            'oil_c': [rep['valves'][n]['cycles'][0]['oil_temp_c'] for n in names],
            'lift_mm': lifts, 'lift_cycle': lift_cycle,
            'kinds': [v.kind for v in eng.valves]}


def _energy(spec: str, oil_c: float, rpm: float, cycles: int, settle: int) -> Dict[str, Any]:
    sc = Scenario(oil_temp_c=oil_c, rpm=rpm, cycles=cycles, controller='improved')
    s = EngineBench(sc, spec, EngineConfig()).run().report(settle)['engine']['summary']
    return {'oil_c': oil_c, 'rpm': rpm, 'energy_j': s['energy_per_engine_cycle_j'],
            'power_w': s['hydraulic_power_w'], 'worst_ms': max(
                s['opening_error_ms_max'], s['closing_error_ms_max'])}


def _deactivation(spec: str, oil_c: float, cycles: int, off_cycle: int, on_cycle: int,
                  cylinders: Sequence[int]) -> Dict[str, Any]:
    sc = Scenario(oil_temp_c=oil_c, rpm=RPM, cycles=cycles, controller='improved')
    cycle_s = 120.0 / RPM
    start = 0.02
    changes = [EngineChange(start + off_cycle * cycle_s, 'deactivate', c) for c in cylinders]
    changes += [EngineChange(start + on_cycle * cycle_s, 'activate', c) for c in cylinders]
    plain = EngineBench(sc, spec, EngineConfig()).run()
    eng = EngineBench(sc, spec, EngineConfig(), changes).run()
    rep = eng.report(0)
    off = [v.name for v in eng.valves if v.cylinder in cylinders]
    firing = [v.name for v in eng.valves if v.cylinder not in cylinders]
    changed = 0
    for n in firing:
        a, b = eng.valve_cycles(n), plain.valve_cycles(n)
        changed += sum(1 for r, q in zip(a, b) if _error(r) != _error(q)) + abs(len(a) - len(b))
    watch = (off[0], firing[0])
    rows = {n: eng.benches[n]._rows for n in watch}
    n_samples = len(rows[watch[0]])
    return {'energy_j': rep['engine']['summary']['energy_per_engine_cycle_j_by_cycle'],
            'plain_energy_j': plain.report(0)['engine']['summary'][
                'energy_per_engine_cycle_j_by_cycle'],
            'pulses': {n: len(rep['valves'][n]['cycles']) for n in off + firing},
            'firing_cycles_changed': changed, 'watch': list(watch),
            't_s': series([k * eng.Ts for k in range(0, n_samples, 2)], 4),
            'lift_mm': {n: series([rows[n][k][1].lift_m * 1e3 for k in range(0, n_samples, 2)],
                                  5) for n in watch}}


def plan_engine(fast: bool = False, spec: str = '4x4') -> Plan:
    """Plan the engine experiment (cold start per controller, energy grid, deactivation)."""
    # (the same warming in fast runs: a faster ramp is a harder test than the paper's)
    ramp_s = 4.0
    cycles = 38 if fast else 45
    settle = 3  # (every controller has updated twice: the ramp is judged too)
    lift_cycle = cycles - 2
    temps = ENERGY_TEMPS_C[::3] if fast else ENERGY_TEMPS_C
    rpms = ENERGY_RPMS[:2] if fast else ENERGY_RPMS
    e_cycles = 4 if fast else 8
    tasks = [Task(_cold_start, (spec, c, -3.0, 40.0, ramp_s, cycles, settle, lift_cycle),
                  cost=16 * 120 * cycles, label=c) for c in CONTROLLERS]
    tasks += [Task(_energy, (spec, t, r, e_cycles, e_cycles // 2), cost=16 * 120 * e_cycles,
                   label=f'{t:g} degC {r:g} rpm') for t in temps for r in rpms]
    d_cycles = 9 if fast else 18
    cylinders = EngineLayout.parse(spec).cylinders
    off = tuple(c for c in DEACTIVATED if c <= cylinders) or (1,)
    tasks.append(Task(_deactivation, (spec, 20.0, d_cycles, d_cycles // 3,
                                      2 * d_cycles // 3, off),
                      cost=2 * 16 * 120 * d_cycles, label='deactivation'))
    return Plan(tasks, finish_engine, {'spec': spec, 'ramp_s': ramp_s, 'cycles': cycles,
                                       'settle': settle, 'temps': list(temps),
                                       'rpms': list(rpms), 'd_cycles': d_cycles, 'off': off})


def finish_engine(results, spec, ramp_s, cycles, settle, temps, rpms, d_cycles, off):
    """Return the data and figure of the engine experiment."""
    n = len(CONTROLLERS)
    cold = dict(zip(CONTROLLERS, results[:n]))
    energy = results[n:n + len(temps) * len(rpms)]
    deact = results[-1]
    data: Dict[str, Any] = {
        'spec': spec, 'rpm': RPM, 'ramp_s': ramp_s, 'cycles': cycles, 'settled_from': settle,
        'tolerance_ms': TOLERANCE_MS,
        'cold_start': {c: {'worst_settled_ms': r['worst_settled_ms'],
                           'within_tolerance': r['worst_settled_ms'] <= TOLERANCE_MS,
                           'valves': r['valves'], 'errors_ms': r['errors_ms'],
                           'summary': r['summary']} for c, r in cold.items()},
        'energy': energy, 'deactivation': dict(
            {k: v for k, v in deact.items() if k != 'lift_mm'}, cylinders=list(off),
            off_cycle=d_cycles // 3, on_cycle=2 * d_cycles // 3)}
    fig = figure((13, 11))
    grid = fig.add_gridspec(3, n, hspace=0.5)
    names = cold[CONTROLLERS[0]]['valves']
    for i, c in enumerate(CONTROLLERS):
        ax = fig.add_subplot(grid[0, i])
        errs = np.array([row[:cycles] + [math.nan] * (cycles - len(row))
                         for row in cold[c]['errors_ms']], dtype=float)
        im = ax.imshow(errs, aspect='auto', cmap='magma_r', vmin=0.0, vmax=3.0,
                       interpolation='nearest')
        ax.axvline(settle - 0.5, color='c', lw=1)
        ax.set_title(f'{c}: worst from cycle {settle}: {cold[c]["worst_settled_ms"]:.2f} ms',
                     fontsize=9)
        ax.set_xlabel('engine cycle')
        ax.set_yticks(range(len(names)))
        ax.set_yticklabels(names if i == 0 else [''] * len(names), fontsize=6)
    fig.colorbar(im, ax=fig.axes[:n], label='timing error [ms]', shrink=0.8)
    ax = fig.add_subplot(grid[1, :2])
    imp = cold['improved']
    n_cycle = len(next(iter(imp['lift_mm'].values())))
    crank = np.linspace(0.0, 720.0, n_cycle)
    for name, kind in zip(imp['valves'], imp['kinds']):
        ax.plot(crank, [math.nan if v is None else v for v in imp['lift_mm'][name]],
                color='tab:blue' if kind == 'intake' else 'tab:red', lw=0.9)
    ax.set_xlabel('crank angle [deg] (0: cylinder 1 firing TDC)')
    ax.set_ylabel('lift [mm]')
    ax.set_title(f'Lift diagram, improved, engine cycle {imp["lift_cycle"]} (blue intake, '
                 'red exhaust)', fontsize=9)
    ax.set_xlim(0, 720)
    ax = fig.add_subplot(grid[1, 2])
    for rpm in rpms:
        pts = [e for e in energy if e['rpm'] == rpm]
        ax.plot([e['oil_c'] for e in pts], [e['energy_j'] for e in pts], marker='o',
                label=f'{rpm:g} rpm ({np.mean([e["power_w"] for e in pts]) / 1e3:.1f} kW)')
    ax.set_xlabel('oil [degC]')
    ax.set_ylabel('energy per engine cycle [J]')
    ax.legend(fontsize=7)
    ax.set_title('Hydraulic energy', fontsize=9)
    ax = fig.add_subplot(grid[2, :2])
    off, on = deact['watch']
    t = deact['t_s']
    for name in (off, on):
        ax.plot(t, [math.nan if v is None else v for v in deact['lift_mm'][name]], lw=0.8,
                label=name + (' (deactivated cylinder)' if name == off else ''))
    cyc_s = 120.0 / RPM
    for c in (d_cycles // 3, 2 * d_cycles // 3):
        ax.axvline(0.02 + c * cyc_s, color='grey', ls='--', lw=0.8)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('lift [mm]')
    ax.legend(fontsize=7, loc='upper right')
    ax.set_title(f'Cylinder(s) {", ".join(map(str, off))} off and on again '
                 '(dashed: requests)', fontsize=9)
    ax = fig.add_subplot(grid[2, 2])
    ax.plot(deact['plain_energy_j'], marker='.', label='all firing')
    ax.plot(deact['energy_j'], marker='.', label='with the step')
    ax.set_xlabel('engine cycle')
    ax.set_ylabel('energy per engine cycle [J]')
    ax.legend(fontsize=7)
    fig.suptitle(f'Engine {spec}, cold start -3 -> 40 degC over {ramp_s:g} s, {RPM:g} rpm')
    return data, fig


def engine_table(data: Dict[str, Any]) -> str:
    """Return the worst settled error per controller beside the tolerance (text)."""
    lines = [f'{"controller":20s} {"worst ms from cycle " + str(data["settled_from"]):>22} '
             f'{"within 1 ms":>12}']
    for c, r in data['cold_start'].items():
        lines.append(f'{c:20s} {r["worst_settled_ms"]:22.2f} '
                     f'{"yes" if r["within_tolerance"] else "no":>12}')
    return '\n'.join(lines)


__all__: List[str] = ['CONTROLLERS', 'engine_table', 'plan_engine', 'TOLERANCE_MS']
