"""
Open-loop calibration cases of the plant (section 2, Table 1, Figures 3 and 9).

One case: the valve at rest on its seat, one opening command pulse long enough to reach full
lift and rest there, then the closing command; everything measured from the plant's own output:

* ``peak_open_velocity_mps`` / ``peak_close_velocity_mps``: extremes of the velocity the bench
  derives from the laser lift sampled at Ts = 1 ms, v_k = (x_k - x_{k-1}) / Ts (Figure 9 plots
  bench-measured velocities). The instantaneous model peaks are reported beside them
  (``true_peak_*``): they include the sub-millisecond hydraulic ringing after a command edge.
* ``opening_time_ms``: command edge to the first arrival at full lift (sub-sample event time).
* ``closing_time_ms``: command edge to the first seat impact.
* ``landing_velocity_mps``: the largest seat impact speed of the landing, ``bounces`` the number
  of rebounds that clear 10 um.
"""

import math
from typing import Dict, List, Optional

from ceva_ros.core.plant import CevaPlant, PlantParams
import numpy as np

DEFAULT_TEMPS_C = (-20.0, -3.0, 0.0, 20.0, 40.0, 60.0, 80.0, 100.0)

# Paper targets (Figure 9 velocities, Table 1 times at 40 degC, section 2.1 landing).
FIG9_VELOCITY = {-3.0: (0.6, -0.8), 20.0: (0.9, -1.1), 40.0: (1.2, -1.5)}
VELOCITY_TOL = 0.10
TIME_TARGET_MS = {'opening_time_ms': 6.0, 'closing_time_ms': 5.0}
TIME_TOL_MS = 1.0
LANDING_MAX_MPS = 0.3


def run_case(oil_temp_c: float, snubber: bool = True, params: Optional[PlantParams] = None,
             period: float = 1e-3, lead_s: float = 0.005, on_s: float = 0.040,
             after_s: float = 0.040) -> Dict[str, object]:
    """Run one open-loop stroke and measure it (see the module docstring)."""
    base = params if params is not None else PlantParams()
    plant = CevaPlant(base.with_(snubber_enabled=snubber), oil_temp_c=oil_temp_c)
    k_on = int(round(lead_s / period))
    k_off = k_on + int(round(on_s / period))
    n = k_off + int(round(after_s / period))
    lifts = [0.0]
    true_max, true_min = 0.0, 0.0
    t_top = t_seat = math.nan
    landing = 0.0
    bounces_before_close = 0
    for i in range(n):
        if i == k_off:
            bounces_before_close = plant.state.bounces
        out = plant.update(i * period, period, 12.0 if k_on <= i < k_off else 0.0)
        lifts.append(out.lift_m)
        true_max = max(true_max, out.peak_velocity_mps)
        true_min = min(true_min, out.min_velocity_mps)
        if i >= k_on and math.isnan(t_top) and not math.isnan(out.full_lift_time_s):
            t_top = out.full_lift_time_s
        if i >= k_off:
            if math.isnan(t_seat) and not math.isnan(out.seat_time_s):
                t_seat = out.seat_time_s
            if not math.isnan(out.landing_velocity_mps):
                landing = max(landing, out.landing_velocity_mps)
    laser_v = np.diff(np.asarray(lifts)) / period
    return {
        'oil_temp_c': float(oil_temp_c),
        'snubber': bool(snubber),
        'peak_open_velocity_mps': float(laser_v.max()),
        'peak_close_velocity_mps': float(laser_v.min()),
        'true_peak_open_velocity_mps': float(true_max),
        'true_peak_close_velocity_mps': float(true_min),
        'opening_time_ms': (t_top - k_on * period) * 1e3,
        'closing_time_ms': (t_seat - k_off * period) * 1e3,
        'landing_velocity_mps': float(landing),
        'bounces': int(plant.state.bounces - bounces_before_close),
        'servo_delay_ms': plant.servo_delay_s() * 1e3,
        'kinematic_viscosity_mm2_s': base.oil.kinematic_viscosity(oil_temp_c) * 1e6,
    }


def calibration_rows(params: Optional[PlantParams] = None,
                     temps_c=DEFAULT_TEMPS_C) -> List[Dict[str, object]]:
    """All calibration cases: every temperature with the snubber, and 40 degC without it."""
    rows = [run_case(t, True, params) for t in temps_c]
    rows.append(run_case(40.0, False, params))
    return rows


def check_targets(rows: List[Dict[str, object]]) -> List[Dict[str, object]]:
    """Compare rows with the paper's targets; one entry per check with ``ok`` and the values."""
    checks = []
    snub = {r['oil_temp_c']: r for r in rows if r['snubber']}
    for t, (vo, vc) in FIG9_VELOCITY.items():
        r = snub.get(t)
        if r is None:
            continue
        for key, target in (('peak_open_velocity_mps', vo), ('peak_close_velocity_mps', vc)):
            got = r[key]
            checks.append({'check': f'{key} at {t:g} degC (Figure 9)', 'target': target,
                           'value': got, 'ok': abs(got - target) <= VELOCITY_TOL * abs(target)})
    r40 = snub.get(40.0)
    if r40 is not None:
        for key, target in TIME_TARGET_MS.items():
            checks.append({'check': f'{key} at 40 degC (Table 1)', 'target': target,
                           'value': r40[key], 'ok': abs(r40[key] - target) <= TIME_TOL_MS})
    for t, r in sorted(snub.items()):
        checks.append({'check': f'landing velocity at {t:g} degC with snubber <= 0.3 m/s',
                       'target': LANDING_MAX_MPS, 'value': r['landing_velocity_mps'],
                       'ok': r['landing_velocity_mps'] <= LANDING_MAX_MPS})
    for r in rows:
        if not r['snubber']:
            checks.append({'check': f'no snubber at {r["oil_temp_c"]:g} degC: landing > 1 m/s '
                                    'and a bounce', 'target': 1.0,
                           'value': r['landing_velocity_mps'],
                           'ok': r['landing_velocity_mps'] > 1.0 and r['bounces'] >= 1})
    temps = sorted(snub)
    mono = all(
        snub[a]['peak_open_velocity_mps'] <= snub[b]['peak_open_velocity_mps']
        and snub[a]['peak_close_velocity_mps'] >= snub[b]['peak_close_velocity_mps']
        and snub[a]['opening_time_ms'] >= snub[b]['opening_time_ms']
        and snub[a]['closing_time_ms'] >= snub[b]['closing_time_ms']
        for a, b in zip(temps, temps[1:]))
    checks.append({'check': 'monotonic: colder oil is never faster', 'target': True,
                   'value': mono, 'ok': mono})
    return checks
