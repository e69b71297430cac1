"""
Plant core against independent references (the calibrated CEVA plant core).

* The linear model (eqs 1, 5) against the closed-form second-order pulse response.
* The nonlinear model (eqs 1-4) against scipy's Radau integrator with event location.
* Parameter validation: every invalid value is refused with the parameter's name.
"""

import math

from ceva_ros.core import hydraulics as hy
from ceva_ros.core.emulator import PlantEmulator
from ceva_ros.core.oil import OilModel
from ceva_ros.core.plant import CevaPlant, PlantParams
import numpy as np
import pytest
from scipy.integrate import solve_ivp

TS = 1e-3


def step_response(t, m, b, k):
    """Unit-force step response of m x'' + b x' + k x = 1 from rest (closed form)."""
    t = np.asarray(t, dtype=float)
    wn = math.sqrt(k / m)
    zeta = b / (2.0 * math.sqrt(k * m))
    out = np.zeros_like(t)
    pos = t > 0
    tp = t[pos]
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta ** 2)
        out[pos] = (1.0 - np.exp(-zeta * wn * tp) * (
            np.cos(wd * tp) + zeta / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * tp))) / k
    else:  # pragma: no cover - the test uses an underdamped case
        raise NotImplementedError
    return out


def test_linear_model_matches_closed_form_pulse():
    # F = 200 N keeps the free response inside (0, 7.1 mm): x_ss = (200 - 50) / k = 6 mm
    params = PlantParams(linear_force_n=200.0)
    plant = CevaPlant(params, oil_temp_c=40.0, model='linear')
    m, k, fp = params.moving_mass_kg, params.spring_rate_n_per_m, params.spring_preload_n
    b = plant.damping_b()
    assert b == pytest.approx(40.0, rel=1e-12)  # Figure 9 at 40 degC
    tau = plant.servo_delay_s()
    on_k, off_k = 3, 13  # command on over samples [3, 13): tau_on = 10 ms
    t_a, t_b = on_k * TS + tau, off_k * TS + tau
    times, lifts = [], []
    for i in range(30):
        out = plant.update(i * TS, TS, 12.0 if on_k <= i < off_k else 0.0)
        times.append(out.time)
        lifts.append(out.lift_m)
        if out.seated and i > off_k:
            break
    times = np.array(times)
    lifts = np.array(lifts)
    # eq (5): u = F [step(t - t_a) - step(t - t_b)], with the preload F_p from lift-off on
    ref = (params.linear_force_n - fp) * step_response(times - t_a, m, b, k) \
        - params.linear_force_n * step_response(times - t_b, m, b, k)
    free = (ref > 0.0) & (times < times[-1])
    assert free.sum() >= 10
    err = np.abs(lifts[free] - ref[free]).max()
    assert err <= 1e-9, f'linear ZOH model off the closed form by {err:.3e} m'
    assert ref.max() == pytest.approx(lifts.max(), abs=1e-9)


# ---- nonlinear model against scipy ------------------------------------------------------------

def reference_run(plant, command_edges, t_end):
    """
    Integrate the plant's vector field with scipy's Radau (rtol 1e-10) and exact events.

    ``command_edges``: list of (time, spool target). Impacts follow the same restitution rule as
    the model; held phases integrate the pressures only until the net force turns away.
    Returns a dense lift function and the first full-lift and seat-impact times after each edge.
    """
    P = plant.param_vector
    delay = plant.servo_delay_s()
    switches = sorted((t + delay, s) for t, s in command_edges)
    y = plant.equilibrium_closed()
    mode = hy.MODE_SEAT
    s_tgt = 0.0
    t = 0.0
    pieces = []
    top_times, seat_times = [], []
    scale = np.array([1e-9, 1e-6, 1.0, 1.0, 1e-9])
    buf = np.empty(5)

    def f(_t, yy, md, st):
        hy.rhs(np.ascontiguousarray(yy), md, st, P, buf)
        return buf.copy()

    while t < t_end - 1e-12:
        t_next = t_end
        for ts, _ in switches:
            if ts > t + 1e-12:
                t_next = min(t_next, ts)
                break
        events = []
        if mode == hy.MODE_FREE:
            def seat(_t, yy, *a):
                return yy[0]
            seat.terminal, seat.direction = True, -1

            def top(_t, yy, *a):
                return yy[0] - P[hy.I_XMAX]
            top.terminal, top.direction = True, 1
            events = [seat, top]
        else:
            sign = 1.0 if mode == hy.MODE_SEAT else -1.0

            def release(_t, yy, *a):
                return sign * hy.net_force(yy[0], 0.0, yy[2], yy[3], P)
            release.terminal, release.direction = True, 1
            events = [release]
        sol = solve_ivp(f, (t, t_next), y, method='Radau', rtol=1e-10, atol=scale,
                        events=events, dense_output=True, args=(mode, s_tgt))
        pieces.append((t, sol.t[-1], sol.sol))
        t = sol.t[-1]
        y = sol.y[:, -1].copy()
        if sol.status == 1:  # an event ended the piece
            if mode == hy.MODE_FREE:
                if len(sol.t_events[0]):
                    y[0] = 0.0
                    seat_times.append(t)
                    if abs(y[1]) > P[hy.I_VSTICK]:
                        y[1] = -P[hy.I_ESEAT] * y[1]
                    else:
                        y[1] = 0.0
                        mode = hy.MODE_SEAT
                else:
                    y[0] = P[hy.I_XMAX]
                    top_times.append(t)
                    if abs(y[1]) > P[hy.I_VSTICK]:
                        y[1] = -P[hy.I_ETOP] * y[1]
                    else:
                        y[1] = 0.0
                        mode = hy.MODE_TOP
            else:
                mode = hy.MODE_FREE
            continue
        for ts, s in switches:
            if abs(ts - t) < 1e-12:
                s_tgt = s

    def lift(tq):
        for a, b, sol in pieces:
            if a - 1e-15 <= tq <= b + 1e-15:
                return float(sol(tq)[0]) if mode is not None else None
        raise ValueError(tq)
    return lift, top_times, seat_times


@pytest.mark.parametrize('temp_c,off_k,n', [
    (-20.0, 34, 60), (-3.0, 24, 45), (40.0, 24, 45), (100.0, 24, 45)])
def test_nonlinear_model_matches_solve_ivp(temp_c, off_k, n):
    plant = CevaPlant(PlantParams(), oil_temp_c=temp_c)
    on_k = 2
    model_lift, model_top, model_seat = [], [], []
    for i in range(n):
        out = plant.update(i * TS, TS, 12.0 if on_k <= i < off_k else 0.0)
        model_lift.append((out.time, out.lift_m))
        if not math.isnan(out.full_lift_time_s):
            model_top.append(out.full_lift_time_s)
        if not math.isnan(out.seat_time_s):
            model_seat.append(out.seat_time_s)
    lift, ref_top, ref_seat = reference_run(
        plant, [(on_k * TS, 1.0), (off_k * TS, 0.0)], n * TS)
    err = max(abs(x - lift(t)) for t, x in model_lift)
    assert err <= 1e-6, f'lift differs from solve_ivp by {err * 1e6:.3f} um'
    # first arrival at full lift and first seat impact of the stroke
    assert model_top and ref_top and model_seat and ref_seat
    assert abs(model_top[0] - ref_top[0]) <= 20e-6
    assert abs(model_seat[0] - ref_seat[0]) <= 20e-6
    # the valve really did a full stroke in this window
    assert max(x for _, x in model_lift) == pytest.approx(7.1e-3, abs=1e-9)


def test_same_inputs_same_outputs_and_state_copy():
    def run(plant, cmds):
        return [plant.update(i * TS, TS, c) for i, c in enumerate(cmds)]
    cmds = [12.0 if 3 <= i < 20 else 0.0 for i in range(40)]
    a = run(CevaPlant(oil_temp_c=20.0), cmds)
    b = run(CevaPlant(oil_temp_c=20.0), cmds)
    assert repr(a) == repr(b)  # repr: exact floats, and nan equals nan
    plant = CevaPlant(oil_temp_c=20.0)
    run(plant, cmds[:10])
    snap = plant.state
    tail1 = [plant.update((10 + i) * TS, TS, c) for i, c in enumerate(cmds[10:])]
    plant.state = snap
    tail2 = [plant.update((10 + i) * TS, TS, c) for i, c in enumerate(cmds[10:])]
    assert repr(tail1) == repr(tail2)


@pytest.mark.parametrize('temp_c', [-3.0, 40.0])
def test_emulator_output_equals_the_plant_output_record(temp_c):
    """The emulator (through ``CevaPlant.advance``) gives what ``update``'s record says."""
    emu = PlantEmulator({'oil_temp_c': temp_c})
    plant = CevaPlant(emu.params, oil_temp_c=temp_c)
    cmds = [12.0 if 5 <= i < 30 else 0.0 for i in range(80)]
    emu.update(0.0, TS, None)  # the rest state, nothing integrated
    events = 0
    for i, c in enumerate(cmds):
        out = emu.update((i + 1) * TS, TS, c)
        ref = plant.update((i + 1) * TS - TS, TS, c)  # the interval the emulator integrates
        got = (out.lift_m, out.velocity_mps, out.p1_pa, out.p2_pa, out.seated, out.full_open,
               out.full_lift_time_s, out.seat_time_s, out.landing_velocity_mps)
        want = (ref.lift_m, ref.velocity_mps, ref.p1_pa, ref.p2_pa, ref.seated, ref.full_open,
                ref.full_lift_time_s, ref.seat_time_s, ref.landing_velocity_mps)
        assert repr(got) == repr(want), i  # exact floats, nan equals nan
        assert out.net_hydraulic_force_n == pytest.approx(ref.net_hydraulic_force_n, rel=1e-12)
        assert out.laser_m == out.lift_m and not out.command_lost
        events += (not math.isnan(ref.full_lift_time_s)) + (not math.isnan(ref.seat_time_s))
    assert events >= 2  # the stroke reached full lift and the seat
    with pytest.raises(ValueError, match='nonlinear'):
        CevaPlant(model='linear').advance(0.0, TS, 0.0)


def test_emulator_short_path_equals_its_general_path():
    """
    The emulator's short path (constant oil, ideal laser) gives what its general path gives.

    The general path runs here through a cold-start "ramp" from the temperature to itself
    (the same oil throughout), and with a laser that has a resolution (its reading quantised,
    the rest the same); commands lost in between and a run-time oil temperature change go
    through all three.
    """
    short = PlantEmulator({'oil_temp_c': 20.0})
    general = PlantEmulator({'oil_temp_c': 20.0, 'oil_ramp_to_c': 20.0, 'oil_ramp_s': 10.0})
    res = 1e-4  # a laser with a resolution: the general path, the same plant
    quantised = PlantEmulator({'oil_temp_c': 20.0, 'laser.resolution_m': res})
    cmds = [12.0 if 5 <= i < 30 or 60 <= i < 90 else 0.0 for i in range(140)]
    cmds[40] = cmds[70] = None  # the command wire lost for a sample
    fields = 0
    for i, c in enumerate(cmds):
        if i == 50:  # both at the same new temperature from here on
            short.set_oil_temp(35.0)
            general.set_oil_temp(35.0)
            quantised.set_oil_temp(35.0)
            general.plant.oil_temp_c = 35.0
            general.ramp_to_c = None
        a, b = short.update(i * TS, TS, c), general.update(i * TS, TS, c)
        assert repr(a) == repr(b), i  # every field, exact floats, nan equals nan
        q = quantised.update(i * TS, TS, c)
        assert repr(q._replace(laser_m=a.laser_m)) == repr(a), i
        assert q.laser_m == round(a.lift_m / res) * res, i
        fields += not math.isnan(a.seat_time_s)
    assert short._fast is not None and general._fast is None and quantised._fast is None
    assert fields >= 2 and short.update(141 * TS, TS, 0.0).oil_temp_c == 35.0


def test_non_finite_command_de_energises():
    plant = CevaPlant(oil_temp_c=40.0)
    for i in range(12):
        plant.update(i * TS, TS, 12.0)
    assert plant.state.y[0] == pytest.approx(7.1e-3)
    for i in range(12, 30):
        out = plant.update(i * TS, TS, math.nan)
    assert out.seated


# ---- parameter validation ---------------------------------------------------------------------

@pytest.mark.parametrize('name,value', [
    ('moving_mass_kg', 0.0), ('moving_mass_kg', -0.05), ('moving_mass_kg', math.nan),
    ('spring_rate_n_per_m', 0.0), ('spring_rate_n_per_m', -1.0),
    ('max_lift_m', 0.0), ('max_lift_m', math.nan),
    ('piston_diameter_m', 0.0), ('rod_diameter_m', 0.02),
    ('supply_pressure_pa', -1.0), ('supply_orifice_area_m2', 0.0),
    ('cq_max', 1.5), ('substeps', 0), ('spring_preload_n', math.inf),
])
def test_invalid_plant_parameter_named(name, value):
    with pytest.raises(ValueError, match=name):
        PlantParams(**{name: value})


@pytest.mark.parametrize('temp', [-30.0, 120.0, math.nan])
def test_temperature_outside_oil_range(temp):
    with pytest.raises(ValueError, match='oil_temp_c'):
        CevaPlant(oil_temp_c=temp)


def test_oil_model_cited_points_and_validation():
    oil = OilModel()
    assert oil.kinematic_viscosity(40.0) == pytest.approx(32.0e-6, rel=1e-12)
    assert oil.kinematic_viscosity(100.0) == pytest.approx(5.4e-6, rel=1e-12)
    nus = [oil.kinematic_viscosity(t) for t in range(-20, 101, 5)]
    assert all(a > b for a, b in zip(nus, nus[1:]))
    with pytest.raises(ValueError, match='nu100_mm2_s'):
        OilModel(nu100_mm2_s=40.0)
    with pytest.raises(ValueError, match='density15_kg_m3'):
        OilModel(density15_kg_m3=-1.0)


def test_profiles():
    printed = PlantParams.profile('as-printed')
    assert printed.supply_pressure_pa == 100e6
    assert printed.linear_force_n == pytest.approx(100e6 * math.pi / 4 * 0.012 ** 2)
    assert PlantParams.profile('effective') == PlantParams()
    with pytest.raises(ValueError, match='profile'):
        PlantParams.profile('nope')


@pytest.mark.parametrize('snubber,expected', [(False, 1), (True, 0)])
def test_bounce_count_does_not_depend_on_step_size(snubber, expected):
    # a rebound off the seat lasts ~40 us, less than a sub-step: its apex comes from the
    # sub-step's interpolant, so the count is the same for 1 ms samples and 20 us samples
    counts = []
    for period, substeps in ((1e-3, 14), (1e-3, 40), (2e-5, 1)):
        plant = CevaPlant(PlantParams(snubber_enabled=snubber, substeps=substeps),
                          oil_temp_c=40.0)
        n = int(round(0.08 / period))
        for i in range(n):
            t = i * period
            plant.update(t, period, 12.0 if 0.005 <= t < 0.040 else 0.0)
        counts.append(plant.state.bounces)
    assert counts == [expected] * 3


def _pulses(plant, samples=400):
    """Two 12 V pulses; return (lift, p1, p2) after every sample."""
    out = []
    for k in range(samples):
        on = 40 <= k < 100 or 240 <= k < 300
        plant.update(k * TS, TS, 12.0 if on else 0.0)
        y = plant._state.y
        out.append((float(y[0]), float(y[2]), float(y[3]), plant._state.quiet))
    return out


def test_a_valve_at_rest_is_left_as_it_is_and_moves_as_if_integrated(monkeypatch):
    """
    The rest shortcut (held on a stop, pressures settled) against integrating every sample.

    With the shortcut off (``QUIET_PA`` negative: never at rest) the same pulses give the
    same lift to 1 nm and the same pressures to 1 Pa, and the shortcut covers most of the
    samples between the strokes.
    """
    from ceva_ros.core import plant as plant_mod
    fast = _pulses(CevaPlant(PlantParams(), oil_temp_c=20.0))
    monkeypatch.setattr(plant_mod, 'QUIET_PA', -1.0)
    slow = _pulses(CevaPlant(PlantParams(), oil_temp_c=20.0))
    assert not any(q for *_, q in slow)
    assert sum(q for *_, q in fast) > 0.5 * len(fast)
    for (x, p1, p2, _), (xs, p1s, p2s, _) in zip(fast, slow):
        assert abs(x - xs) < 1e-9 and abs(p1 - p1s) < 1.0 and abs(p2 - p2s) < 1.0


def test_a_change_of_oil_temperature_wakes_a_valve_at_rest():
    plant = CevaPlant(PlantParams(), oil_temp_c=20.0)
    for k in range(60):
        plant.update(k * TS, TS, 0.0)
    assert plant._state.quiet
    plant.oil_temp_c = 30.0
    assert not plant._state.quiet
    p1 = float(plant._state.y[2])
    for k in range(60, 120):
        plant.update(k * TS, TS, 0.0)
    assert plant._state.quiet and plant._state.y[2] != p1  # (the new rest pressure)
