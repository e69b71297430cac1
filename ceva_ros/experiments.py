"""
The paper's experiments on the offline bench: numbers (JSON) and plots (PNG).

Every experiment is a function ``fn(fast=False, progress=None, **options) -> (data, figure)``
registered in :data:`EXPERIMENTS`; :func:`run_experiment` writes ``DIR/NAME.json`` and
``DIR/NAME.png``. ``fast`` shortens the runs (for tests); the defaults are the settings used in
docs/results.md. ``progress(text)`` receives a line of progress for the long runs.

* ``fig3``: lift and velocity near the seat with and without the snubber at 40 degC
  (section 2.1, Figure 3), plant stepped at a fine period.
* ``fig7``: simplified linear model (eqs 1, 5) against the nonlinear model (eqs 1-4) for the
  same step command at 40 degC (Figure 7).
* ``fig9``: identified damping ``b_hat`` (eqs 6-12) and peak velocities at -3, 20, 40 degC.
* ``fig13`` / ``fig14``: lift and velocity over one engine cycle at -3 and 40 degC, open loop /
  with the paper's timing controller (eqs 13-15, Table 2), desired events marked (section 4.2).
* ``timing-sweep``: event timing errors for oil temperatures x controllers at 1000 rpm.
* ``cold-start``: a cold start (oil warming from -3 to 40 degC), per-cycle errors, K and b_hat.
"""

import json
import math
import os
import sys
from typing import Any, Callable, Dict, List, Optional, Tuple

from ceva_ros.core.bench import Bench, REFERENCE_TEMP_C, Scenario, summarize
from ceva_ros.core.calibration import FIG9_VELOCITY, run_case
from ceva_ros.core.plant import CevaPlant, PlantParams
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

DPI = 90
RPM = 1000.0

#: Controllers of the timing sweep: name -> (bench controller mode, control overrides).
#: ``-literal``: eq (14) read literally, one sample (1 ms) of advance per K, (K Ts)max = 3 ms.
LITERAL_CONTROL = {'advance_per_k_s': 1e-3, 'kts_max_s': 3e-3}
SWEEP_CONTROLLERS: Dict[str, Tuple[str, Dict[str, Any]]] = {
    'open-loop': ('open-loop', {}),
    'paper-sensorless': ('paper-sensorless', {}),
    'paper-identified': ('paper-identified', {}),
    'improved': ('improved', {}),
    'paper-sensorless-literal': ('paper-sensorless', dict(LITERAL_CONTROL)),
    'paper-identified-literal': ('paper-identified', dict(LITERAL_CONTROL)),
}
SWEEP_TEMPS_C = (-20.0, -3.0, 10.0, 20.0, 40.0, 60.0)
FIG9_TEMPS_C = (-3.0, 20.0, 40.0)
#: Figure 9 / section 3.1: identified damping at -3 and 40 degC (20 degC is not printed).
PAPER_B_HAT = {-3.0: 80.0, 40.0: 40.0}
#: Timing error the improved controller must reach where reachable (detector resolution Ts).
IMPROVED_TOL_MS = 1.0


# -- helpers ------------------------------------------------------------------------------------
def _clean(obj):
    """Return ``obj`` with numpy scalars as Python numbers and non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def _figure(figsize) -> Figure:
    """Return a matplotlib figure on the Agg canvas (no pyplot state, no display)."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _say(progress: Optional[Callable[[str], None]], text: str) -> None:
    if progress is not None:
        progress(text)


def stderr_progress(text: str) -> None:
    """Progress printer for long runs: one line on stderr."""
    print(f'  {text}', file=sys.stderr, flush=True)


def _run(oil_temp_c: float, controller: str = 'open-loop', cycles: int = 10,
         control: Optional[Dict[str, Any]] = None, **kw) -> Bench:
    sc = Scenario(oil_temp_c=oil_temp_c, rpm=kw.pop('rpm', RPM), cycles=cycles,
                  controller=controller, control=dict(control or {}), **kw)
    return Bench(sc).run()


def _ms(value: float) -> str:
    """Signed one-decimal ms without a '-0.0'."""
    return f'{round(value, 1) + 0.0:+.1f}'


def _series(values, digits: int = 6) -> List[Optional[float]]:
    return [None if not math.isfinite(float(v)) else round(float(v), digits) for v in values]


# -- fig3: snubber ------------------------------------------------------------------------------
def _fine_stroke(snubber: bool, oil_temp_c: float, period: float, on_s: float = 0.040,
                 lead_s: float = 0.005, after_s: float = 0.030) -> Dict[str, Any]:
    """One open-loop stroke with the plant stepped at ``period`` (finer than Ts for plotting)."""
    plant = CevaPlant(PlantParams().with_(snubber_enabled=snubber), oil_temp_c=oil_temp_c)
    k_on = int(round(lead_s / period))
    k_off = k_on + int(round(on_s / period))
    n = k_off + int(round(after_s / period))
    t, x, v = [0.0], [0.0], [0.0]
    seat_time = math.nan
    landing = 0.0
    impacts = 0
    bounces0 = 0
    for i in range(n):
        if i == k_off:
            bounces0 = plant.state.bounces
        out = plant.update(i * period, period, 12.0 if k_on <= i < k_off else 0.0)
        t.append(out.time)
        x.append(out.lift_m)
        v.append(out.velocity_mps)
        if i >= k_off:
            if math.isnan(seat_time) and not math.isnan(out.seat_time_s):
                seat_time = out.seat_time_s
            if not math.isnan(out.landing_velocity_mps):
                landing = max(landing, out.landing_velocity_mps)
                impacts += 1
    return {'t': np.asarray(t), 'lift': np.asarray(x), 'velocity': np.asarray(v),
            'close_command_s': k_off * period, 'seat_time_s': seat_time,
            'landing_velocity_mps': landing, 'bounces': int(plant.state.bounces - bounces0),
            'impact_samples': impacts}


def fig3(fast: bool = False, progress=None, oil_temp_c: float = REFERENCE_TEMP_C,
         period: Optional[float] = None):
    """Figure 3: the valve landing with and without the hydraulic snubber (section 2.1)."""
    period = period if period is not None else (1e-4 if fast else 1e-5)
    data: Dict[str, Any] = {'oil_temp_c': oil_temp_c, 'period_s': period,
                            'paper': {'landing_velocity_max_mps': 0.3,
                                      'snubber_engagement_m': 1e-3}, 'cases': []}
    fig = _figure((7, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for snubber in (False, True):
        _say(progress, f'fig3: snubber={snubber} at {oil_temp_c:g} degC, period {period:g} s')
        r = _fine_stroke(snubber, oil_temp_c, period)
        cal = run_case(oil_temp_c, snubber)
        t_rel = (r['t'] - r['close_command_s']) * 1e3
        sel = (t_rel >= 2.0) & (t_rel <= 10.0)
        step = max(1, int(round(5e-5 / period)))
        label = 'with snubber' if snubber else 'without snubber'
        ax1.plot(t_rel[sel], r['lift'][sel] * 1e3, label=label)
        ax2.plot(t_rel[sel], r['velocity'][sel], label=label)
        data['cases'].append({
            'snubber': snubber,
            'landing_velocity_mps': r['landing_velocity_mps'],
            'bounces': r['bounces'],
            'closing_time_ms': (r['seat_time_s'] - r['close_command_s']) * 1e3,
            'calibration_case': {k: cal[k] for k in (
                'landing_velocity_mps', 'bounces', 'closing_time_ms', 'opening_time_ms')},
            'trace': {'t_ms_from_close_command': _series(t_rel[sel][::step], 4),
                      'lift_mm': _series(r['lift'][sel][::step] * 1e3),
                      'velocity_mps': _series(r['velocity'][sel][::step], 4)},
        })
    ax1.axhline(1.0, color='grey', lw=0.8, ls=':', label='snubber engages (1 mm)')
    ax1.set_ylim(-0.1, 3.0)
    ax1.set_ylabel('lift [mm]')
    ax1.set_title(f'Fig. 3: valve landing at {oil_temp_c:g} degC (plant step {period:g} s)')
    ax1.legend(fontsize=8)
    ax2.axhline(-0.3, color='grey', lw=0.8, ls=':', label='-0.3 m/s target')
    ax2.set_ylabel('velocity [m/s]')
    ax2.set_xlabel('time from closing command [ms]')
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return data, fig


# -- fig7: linear vs nonlinear -------------------------------------------------------------------
def fig7(fast: bool = False, progress=None, oil_temp_c: float = REFERENCE_TEMP_C,
         period: Optional[float] = None, on_s: float = 0.030):
    """Figure 7: simplified linear model (eqs 1, 5) vs the nonlinear model for one step command."""
    period = period if period is not None else (2e-4 if fast else 1e-4)
    lead_s, after_s = 0.002, 0.030
    k_on = int(round(lead_s / period))
    k_off = k_on + int(round(on_s / period))
    n = k_off + int(round(after_s / period))
    out: Dict[str, Any] = {}
    for model in ('nonlinear', 'linear'):
        _say(progress, f'fig7: {model} model at {oil_temp_c:g} degC')
        plant = CevaPlant(PlantParams(), oil_temp_c=oil_temp_c, model=model)
        t, x, v = [0.0], [0.0], [0.0]
        t_top = t_seat = math.nan
        for i in range(n):
            o = plant.update(i * period, period, 12.0 if k_on <= i < k_off else 0.0)
            t.append(o.time)
            x.append(o.lift_m)
            v.append(o.velocity_mps)
            if math.isnan(t_top) and not math.isnan(o.full_lift_time_s):
                t_top = o.full_lift_time_s
            if i >= k_off and math.isnan(t_seat) and not math.isnan(o.seat_time_s):
                t_seat = o.seat_time_s
        out[model] = {'t': np.asarray(t), 'lift': np.asarray(x), 'velocity': np.asarray(v),
                      'opening_time_ms': (t_top - k_on * period) * 1e3,
                      'closing_time_ms': (t_seat - k_off * period) * 1e3,
                      'b': plant.damping_b() if model == 'linear' else math.nan}
    nl, li = out['nonlinear'], out['linear']
    diff = (li['lift'] - nl['lift']) * 1e3
    p = PlantParams()
    m, k, b = p.moving_mass_kg, p.spring_rate_n_per_m, li['b']
    wn = math.sqrt(k / m)
    zeta = b / (2.0 * math.sqrt(k * m))
    t_ms = nl['t'] * 1e3
    data = {
        'oil_temp_c': oil_temp_c, 'period_s': period, 'command_on_ms': k_on * period * 1e3,
        'command_off_ms': k_off * period * 1e3,
        'linear_model': {'m_kg': m, 'k_n_per_m': k, 'b_n_s_per_m': b,
                         'f_supply_n': p.linear_force_n, 'f_preload_n': p.spring_preload_n,
                         'natural_frequency_hz': wn / (2 * math.pi), 'damping_ratio': zeta,
                         'free_equilibrium_mm': (p.linear_force_n - p.spring_preload_n) / k
                         * 1e3},
        'rms_lift_difference_mm': float(np.sqrt(np.mean(diff ** 2))),
        'peak_lift_difference_mm': float(np.max(np.abs(diff))),
        'opening_time_ms': {'nonlinear': nl['opening_time_ms'], 'linear': li['opening_time_ms']},
        'closing_time_ms': {'nonlinear': nl['closing_time_ms'], 'linear': li['closing_time_ms']},
        'peak_velocity_mps': {mod: float(out[mod]['velocity'].max()) for mod in out},
        'min_velocity_mps': {mod: float(out[mod]['velocity'].min()) for mod in out},
        't_ms': _series(t_ms, 3),
        'lift_nonlinear_mm': _series(nl['lift'] * 1e3),
        'lift_linear_mm': _series(li['lift'] * 1e3),
    }
    fig = _figure((7, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t_ms, nl['lift'] * 1e3, label='nonlinear (eqs 1-4)')
    ax1.plot(t_ms, li['lift'] * 1e3, '--', label=f'linear (eqs 1, 5), b = {b:.0f} N s/m')
    ax1.axvspan(k_on * period * 1e3, k_off * period * 1e3, color='0.92', label='command on')
    ax1.set_ylabel('lift [mm]')
    ax1.set_title(f'Fig. 7: model comparison, step command at {oil_temp_c:g} degC '
                  f'(RMS diff {data["rms_lift_difference_mm"]:.2f} mm)')
    ax1.legend(fontsize=8)
    ax2.plot(t_ms, nl['velocity'], label='nonlinear')
    ax2.plot(t_ms, li['velocity'], '--', label='linear')
    ax2.set_ylabel('velocity [m/s]')
    ax2.set_xlabel('time [ms]')
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return data, fig


# -- fig9: b_hat vs velocity ---------------------------------------------------------------------
def fig9(fast: bool = False, progress=None, temps_c=FIG9_TEMPS_C,
         extra_temps_c=(-20.0, 60.0, 100.0), cycles: Optional[int] = None):
    """Figure 9: identified b_hat (eqs 6-12, open loop) and peak velocities vs oil temperature."""
    cycles = cycles if cycles is not None else (4 if fast else 10)
    extra = () if fast else tuple(extra_temps_c)

    def row(t):
        _say(progress, f'fig9: {t:g} degC, {cycles} open-loop cycles')
        bench = _run(t, 'open-loop', cycles)
        bh = [r['b_hat'] for r in bench.cycles()]
        case = run_case(t)
        return {'oil_temp_c': float(t), 'b_hat': bh[-1],
                'b_hat_per_cycle': bh,
                'peak_open_velocity_mps': case['peak_open_velocity_mps'],
                'peak_close_velocity_mps': case['peak_close_velocity_mps'],
                'paper_b_hat': PAPER_B_HAT.get(float(t)),
                'paper_open_velocity_mps': FIG9_VELOCITY.get(float(t), (None, None))[0],
                'paper_close_velocity_mps': FIG9_VELOCITY.get(float(t), (None, None))[1]}

    rows = [row(t) for t in temps_c]
    extra_rows = [row(t) for t in extra]
    data = {'cycles': cycles, 'rows': rows, 'extra_rows': extra_rows,
            'velocity_source': 'laser lift differenced at Ts = 1 ms (calibration.run_case)'}
    fig = _figure((7, 4.5))
    ax = fig.subplots()
    every = sorted(rows + extra_rows, key=lambda r: r['oil_temp_c'])
    vo = [r['peak_open_velocity_mps'] for r in every]
    vc = [-r['peak_close_velocity_mps'] for r in every]
    bh = [r['b_hat'] for r in every]
    ax.plot(vo, bh, 'k:', marker='o', label='bench: opening velocity')
    ax.plot(vc, bh, 'k:', marker='s', mfc='none', label='bench: |closing velocity|')
    for r, x in zip(every, vo):
        ax.annotate(f'{r["oil_temp_c"]:g} degC', (x, r['b_hat']), textcoords='offset points',
                    xytext=(6, 4), fontsize=8)
    for t, (po, pc) in FIG9_VELOCITY.items():
        if t in PAPER_B_HAT:
            ax.plot([po, -pc], [PAPER_B_HAT[t]] * 2, 'r^', ms=8,
                    label='paper (Fig. 9)' if t == -3.0 else None)
    ax.set_xlabel('peak valve velocity [m/s]')
    ax.set_ylabel('identified damping b_hat [N s/m]')
    ax.set_title('Fig. 9: identified damping vs valve velocity')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return data, fig


# -- fig13 / fig14: one engine cycle -------------------------------------------------------------
def _cycle_profile(bench: Bench, index: int = -1, before_ms: float = 10.0,
                   after_ms: float = 65.0) -> Dict[str, Any]:
    """One engine cycle of a bench run, time relative to the desired opening command."""
    rows = bench.cycles()
    row = rows[index]
    ref = bench.reference
    t0 = row['desired_open_event_s'] - ref.opening_time_s
    arr = bench.arrays()
    ts = bench.Ts
    vel = np.concatenate([[0.0], np.diff(arr['laser']) / ts])
    t_rel = (arr['t'] - t0) * 1e3
    sel = (t_rel >= -before_ms - 1e-9) & (t_rel <= after_ms + 1e-9)
    return {
        'cycle': row['cycle'], 'oil_temp_c': row['oil_temp_c'], 'K': row['K'],
        'advance_open_ms': row['advance_open_ms'], 'advance_close_ms': row['advance_close_ms'],
        'b_hat': row['b_hat'],
        'opening_error_ms': row['opening_error_ms'], 'closing_error_ms': row['closing_error_ms'],
        'desired_open_event_ms': (row['desired_open_event_s'] - t0) * 1e3,
        'desired_close_event_ms': (row['desired_close_event_s'] - t0) * 1e3,
        'desired_close_command_ms': (row['desired_close_event_s'] - ref.closing_time_s - t0)
        * 1e3,
        'actual_open_event_ms': (row['opening_event_s'] - t0) * 1e3,
        'actual_close_event_ms': (row['closing_event_s'] - t0) * 1e3,
        't_ms': _series(t_rel[sel], 3), 'lift_mm': _series(arr['lift'][sel] * 1e3),
        'velocity_mps': _series(vel[sel], 4), 'command_v': _series(arr['command_v'][sel], 2),
    }


def _profiles_figure(title: str, profiles: List[Dict[str, Any]], labels: List[str]):
    fig = _figure((7, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    colors = ('tab:blue', 'tab:red', 'tab:green', 'tab:purple')
    for prof, label, col in zip(profiles, labels, colors):
        ax1.plot(prof['t_ms'], prof['lift_mm'], color=col, marker='.', ms=3, label=label)
        ax2.plot(prof['t_ms'], prof['velocity_mps'], color=col, marker='.', ms=3, label=label)
    d = profiles[0]
    for key, txt in (('desired_open_event_ms', 'desired open'),
                     ('desired_close_event_ms', 'desired close')):
        for ax in (ax1, ax2):
            ax.axvline(d[key], color='k', ls=':', lw=1)
        ax1.annotate(txt, (d[key], 7.4), fontsize=8, ha='center')
    ax1.set_ylim(-0.3, 8.0)
    ax1.set_ylabel('(a) valve lift [mm]')
    ax1.set_title(title)
    ax1.legend(fontsize=8, loc='center right')
    ax2.set_ylabel('(b) valve velocity [m/s]')
    ax2.set_xlabel('time from the desired opening command [ms]')
    ax2.legend(fontsize=8, loc='upper right')
    fig.tight_layout()
    return fig


def _profiles(controller: str, fast: bool, progress, temps=(-3.0, 40.0),
              cycles: Optional[int] = None, control: Optional[Dict[str, Any]] = None):
    cycles = cycles if cycles is not None else (6 if fast else 12)
    profs = []
    for t in temps:
        _say(progress, f'{controller}: {t:g} degC, {cycles} cycles')
        bench = _run(t, controller, cycles, control=control)
        profs.append(_cycle_profile(bench))
    return profs


def fig13(fast: bool = False, progress=None, cycles: Optional[int] = None):
    """Figure 13: lift and velocity at -3 and 40 degC in open loop (section 4.2)."""
    profs = _profiles('open-loop', fast, progress, cycles=cycles)
    data = {'controller': 'open-loop', 'rpm': RPM, 'profiles': profs}
    labels = [f'{p["oil_temp_c"]:g} degC (open err {_ms(p["opening_error_ms"])} ms, '
              f'close err {_ms(p["closing_error_ms"])} ms)' for p in profs]
    fig = _profiles_figure('Fig. 13: open loop, 1000 rpm', profs, labels)
    return data, fig


def fig14(fast: bool = False, progress=None, controller: str = 'paper-sensorless',
          cycles: Optional[int] = None):
    """Figure 14: lift and velocity at -3 and 40 degC with the paper's timing controller."""
    mode, control = SWEEP_CONTROLLERS[controller]
    profs = _profiles(mode, fast, progress, cycles=cycles, control=control)
    data = {'controller': controller, 'control': control, 'rpm': RPM, 'profiles': profs}
    labels = [f'{p["oil_temp_c"]:g} degC, K={p["K"]}, advance {p["advance_open_ms"]:g} ms '
              f'(err {_ms(p["opening_error_ms"])} / {_ms(p["closing_error_ms"])} ms)'
              for p in profs]
    fig = _profiles_figure(f'Fig. 14: {controller}, 1000 rpm', profs, labels)
    return data, fig


# -- timing sweep --------------------------------------------------------------------------------
def sweep_row(oil_temp_c: float, name: str, cycles: int, settle: int,
              open_loop_lateness_ms: Optional[Tuple[float, float]] = None) -> Dict[str, Any]:
    """One row of the timing sweep (see :func:`timing_sweep`)."""
    mode, control = SWEEP_CONTROLLERS[name]
    bench = _run(oil_temp_c, mode, cycles, control=control)
    rows = bench.cycles()
    s = summarize(rows, settle)
    settled = rows[settle:] if len(rows) > settle else rows
    ks = sorted({r['K'] for r in settled})
    out = {'oil_temp_c': float(oil_temp_c), 'controller': name, 'mode': mode,
           'control': control, 'cycles': cycles, 'settle': settle,
           'opening_error_ms_mean': s['opening_error_ms_mean'],
           'opening_error_ms_max': s['opening_error_ms_max'],
           'closing_error_ms_mean': s['closing_error_ms_mean'],
           'closing_error_ms_max': s['closing_error_ms_max'],
           'opening_error_ms_signed_last': settled[-1]['opening_error_ms'],
           'closing_error_ms_signed_last': settled[-1]['closing_error_ms'],
           'final_K': s['final_K'], 'final_b_hat': s['final_b_hat'],
           'K_levels_settled': ks,
           'final_advance_open_ms': settled[-1]['advance_open_ms'],
           'final_advance_close_ms': settled[-1]['advance_close_ms'],
           'landing_velocity_mps_max': s['landing_velocity_mps_max']}
    first_settled_k = int(round(settled[0]['command_open_s'] / bench.Ts)) - 20
    saturated = any(r['saturated'] for r in bench.trace if r['k'] >= first_settled_k)
    out['saturated'] = saturated
    if mode == 'improved':
        cfg = bench.controller.config
        worst = max(s['opening_error_ms_mean'], s['closing_error_ms_mean'])
        if saturated or worst > IMPROVED_TOL_MS:
            bound = cfg.improved_max_advance_s * 1e3
            need = ''
            if open_loop_lateness_ms is not None:
                need = (f'; open-loop lateness {open_loop_lateness_ms[0]:.1f} / '
                        f'{open_loop_lateness_ms[1]:.1f} ms (open / close) = the advance needed')
            reason = (f'advance saturated at its bound improved_max_advance_s = {bound:g} ms'
                      if saturated else
                      f'error {worst:.2f} ms > {IMPROVED_TOL_MS:g} ms unsaturated')
            out['unreachable'] = True
            out['reason'] = reason + need
    return out


def timing_sweep(fast: bool = False, progress=None, temps_c=SWEEP_TEMPS_C,
                 controllers=tuple(SWEEP_CONTROLLERS), cycles: Optional[int] = None,
                 settle: Optional[int] = None):
    """Event timing errors for oil temperatures x controllers at 1000 rpm (Figure 14, Table 2)."""
    cycles = cycles if cycles is not None else (8 if fast else 25)
    settle = settle if settle is not None else (4 if fast else 10)
    rows = []
    n = len(temps_c) * len(controllers)
    for t in temps_c:
        lateness = None
        for name in controllers:
            _say(progress, f'timing-sweep {len(rows) + 1}/{n}: {t:g} degC, {name}')
            row = sweep_row(t, name, cycles, settle, lateness)
            if name == 'open-loop':
                lateness = (row['opening_error_ms_signed_last'],
                            row['closing_error_ms_signed_last'])
            rows.append(row)
    data = {'rpm': RPM, 'cycles': cycles, 'settle': settle, 'temps_c': list(temps_c),
            'controllers': list(controllers), 'literal_control': LITERAL_CONTROL, 'rows': rows}
    fig = _figure((10, 4.2))
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    for name in controllers:
        sel = [r for r in rows if r['controller'] == name]
        ls = '--' if name.endswith('-literal') else '-'
        for ax, key in ((ax1, 'opening_error_ms_mean'), (ax2, 'closing_error_ms_mean')):
            ax.plot([r['oil_temp_c'] for r in sel], [r[key] for r in sel], ls, marker='o',
                    label=name)
            for r in sel:
                if r.get('unreachable'):
                    ax.plot(r['oil_temp_c'], r[key], 'kx', ms=10)
    for ax, what in ((ax1, 'opening'), (ax2, 'closing')):
        ax.axhline(IMPROVED_TOL_MS, color='grey', lw=0.8, ls=':')
        ax.set_xlabel('oil temperature [degC]')
        ax.set_title(f'mean |{what} event error|')
        ax.grid(alpha=0.3)
    ax1.set_ylabel('error [ms] (x = unreachable)')
    ax2.legend(fontsize=7)
    fig.suptitle(f'Timing sweep at {RPM:g} rpm, {cycles} cycles, settled after {settle}')
    fig.tight_layout()
    return data, fig


# -- cold start ----------------------------------------------------------------------------------
def cold_start(fast: bool = False, progress=None, start_c: float = -3.0, end_c: float = 40.0,
               ramp_s: Optional[float] = None, cycles: Optional[int] = None,
               controllers=('open-loop', 'paper-sensorless', 'paper-identified', 'improved')):
    """Run a cold start (oil warming from -3 to 40 degC): per-cycle errors, K and b_hat."""
    ramp_s = ramp_s if ramp_s is not None else (1.2 if fast else 4.0)
    cycles = cycles if cycles is not None else (14 if fast else 45)
    runs = {}
    for name in controllers:
        _say(progress, f'cold-start: {name}, {start_c:g} -> {end_c:g} degC over {ramp_s:g} s, '
                       f'{cycles} cycles')
        mode, control = SWEEP_CONTROLLERS[name]
        sc = Scenario(oil_temp_c=start_c, ramp_to_c=end_c, ramp_s=ramp_s, rpm=RPM,
                      cycles=cycles, controller=mode, control=dict(control))
        rows = Bench(sc).run().cycles()
        runs[name] = [{k: r[k] for k in (
            'cycle', 'oil_temp_c', 'command_open_s', 'opening_error_ms', 'closing_error_ms',
            'opening_elapsed_ms', 'closing_elapsed_ms', 'K', 'advance_open_ms',
            'advance_close_ms', 'b_hat', 'landing_velocity_mps')} for r in rows]
    data = {'rpm': RPM, 'start_c': start_c, 'end_c': end_c, 'ramp_s': ramp_s, 'cycles': cycles,
            'runs': runs, 'summary': {
                name: {'opening_error_ms_mean_abs': float(np.nanmean(
                    [abs(r['opening_error_ms']) for r in rows])),
                       'closing_error_ms_mean_abs': float(np.nanmean(
                           [abs(r['closing_error_ms']) for r in rows])),
                       'opening_error_ms_max_abs': float(np.nanmax(
                           [abs(r['opening_error_ms']) for r in rows])),
                       'closing_error_ms_max_abs': float(np.nanmax(
                           [abs(r['closing_error_ms']) for r in rows]))}
                for name, rows in runs.items()}}
    fig = _figure((7, 9))
    axes = fig.subplots(4, 1, sharex=True)
    for name, rows in runs.items():
        c = [r['cycle'] for r in rows]
        axes[0].plot(c, [r['opening_error_ms'] for r in rows], marker='.', label=name)
        axes[1].plot(c, [r['closing_error_ms'] for r in rows], marker='.', label=name)
        axes[2].step(c, [r['advance_open_ms'] for r in rows], where='mid', label=name)
    first = next(iter(runs.values()))
    ax3b = axes[3].twinx()
    axes[3].plot([r['cycle'] for r in first], [r['b_hat'] for r in first], 'k', marker='.',
                 label='b_hat')
    ax3b.plot([r['cycle'] for r in first], [r['oil_temp_c'] for r in first], 'r--',
              label='oil temperature')
    axes[0].set_ylabel('opening err [ms]')
    axes[1].set_ylabel('closing err [ms]')
    axes[2].set_ylabel('opening advance [ms]')
    axes[3].set_ylabel('b_hat [N s/m]')
    ax3b.set_ylabel('oil [degC]', color='r')
    axes[3].set_xlabel('engine cycle')
    axes[0].legend(fontsize=7)
    axes[0].set_title(f'Cold start {start_c:g} -> {end_c:g} degC over {ramp_s:g} s, '
                      f'{RPM:g} rpm')
    for ax in axes[:2]:
        ax.axhline(0.0, color='grey', lw=0.8)
    fig.tight_layout()
    return data, fig


EXPERIMENTS: Dict[str, Callable] = {
    'fig3': fig3, 'fig7': fig7, 'fig9': fig9, 'fig13': fig13, 'fig14': fig14,
    'timing-sweep': timing_sweep, 'cold-start': cold_start,
}


def run_experiment(name: str, out_dir: str, fast: bool = False,
                   progress: Optional[Callable[[str], None]] = None,
                   **options) -> Dict[str, Any]:
    """Run experiment ``name``, write ``out_dir/name.json`` and ``.png``; return the data."""
    if name not in EXPERIMENTS:
        raise ValueError(f'parameter experiment={name!r} not allowed: one of '
                         f'{", ".join(EXPERIMENTS)}')
    os.makedirs(out_dir, exist_ok=True)
    data, fig = EXPERIMENTS[name](fast=fast, progress=progress, **options)
    data = _clean({'experiment': name, 'fast': fast} | data)
    png = os.path.join(out_dir, f'{name}.png')
    fig.savefig(png, dpi=DPI)
    with open(os.path.join(out_dir, f'{name}.json'), 'w') as f:
        json.dump(data, f, indent=1, allow_nan=False)
    return data


def sweep_table(rows: List[Dict[str, Any]]) -> str:
    """Format the timing sweep as a markdown table."""
    head = ('| oil degC | controller | open err mean / max ms | close err mean / max ms | '
            'final K | final b_hat | note |\n|---|---|---|---|---|---|---|')
    lines = [head]
    for r in rows:
        note = 'unreachable' if r.get('unreachable') else (
            'saturated' if r.get('saturated') else '')
        lines.append(
            f'| {r["oil_temp_c"]:g} | {r["controller"]} | {r["opening_error_ms_mean"]:.2f} / '
            f'{r["opening_error_ms_max"]:.2f} | {r["closing_error_ms_mean"]:.2f} / '
            f'{r["closing_error_ms_max"]:.2f} | {r["final_K"]} | {r["final_b_hat"]:.1f} | '
            f'{note} |')
    return '\n'.join(lines)
