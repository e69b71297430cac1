"""
The camless engine (offline): layout, crank, timing, deactivation, spread and energy.

References: the one-valve bench (the 1x1 engine must give its cycles exactly), the crank
formula recomputed here for the desired command edges, an undisturbed run of the same engine
(deactivating one cylinder must not change another's cycles), the leakage flow of a valve at
rest (the supply then delivers exactly what leaks, ``C (p2 - p1) Ts`` per sample) and the
piston's swept volume (a pulse draws at least ``A1 x_max`` and little more).
"""

import math

from ceva_ros import cli
from ceva_ros.core.bench import run_scenario
from ceva_ros.core.ecu import half_up
from ceva_ros.core.emulator import PlantEmulator
from ceva_ros.core.engine import (check_firing_order, cylinder_phases, engine_valves, EngineConfig,
                                  EngineError, EngineLayout)
from ceva_ros.core.engine_bench import EngineBench, EngineChange, parse_change
from ceva_ros.core.scenario import Scenario
import pytest

NO_SPREAD = {'spread': {}, 'rail_gradient_c': 0.0}
KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps', 'command_open_s', 'command_close_s')


def _same(a, b):
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


# -- layout, crank, configuration -----------------------------------------------------------------
def test_layout_names_and_refusals():
    layout = EngineLayout.parse('4x4')
    names = layout.names()
    assert len(names) == 16 and names[:4] == ['cyl1_intake1', 'cyl1_intake2', 'cyl1_exhaust1',
                                              'cyl1_exhaust2']
    assert EngineLayout.parse('4x2').names()[:2] == ['cyl1_intake1', 'cyl1_exhaust1']
    assert EngineLayout.parse('1x1').names() == ['cyl1_intake1']
    assert len(EngineLayout.parse(' 6X4 ').names()) == 24
    for bad, says in (('0x4', '0 cylinders'), ('4x0', '0 valves'), ('abc', 'not understood'),
                      ('4x', 'not understood'), ('17x4', '17 cylinders')):
        with pytest.raises(EngineError, match=says):
            EngineLayout.parse(bad)


def test_firing_order_places_cylinders_720_over_c_apart():
    phases = cylinder_phases(check_firing_order([1, 3, 4, 2], 4))
    assert phases == {1: 0.0, 3: 180.0, 4: 360.0, 2: 540.0}
    six = cylinder_phases(check_firing_order((1, 5, 3, 6, 2, 4), 6))
    assert six[5] == 120.0 and six[4] == 600.0
    for bad in ([1, 2, 3], [1, 2, 2, 3], [0, 1, 2, 3], ['a', 1, 2, 3]):
        with pytest.raises(EngineError, match='firing_order'):
            check_firing_order(bad, 4)
    cfg = EngineConfig.from_dict({'firing_order': '1-2-4-3'})
    valves = {v.name: v for v in engine_valves(EngineLayout.parse('4x2'), cfg)}
    assert valves['cyl4_intake1'].phase_deg == 360.0 and valves['cyl3_exhaust1'].phase_deg == 540.0
    with pytest.raises(EngineError, match='not a permutation'):
        engine_valves(EngineLayout.parse('4x2'), EngineConfig(firing_order=(1, 2, 3, 3)))


def test_config_refuses_bad_values_by_name():
    for doc, says in (({'timing': {'intake': {'open_deg': 600, 'close_deg': 500}}}, 'after'),
                      ({'timing': {'intake': {'open_deg': 720, 'close_deg': 800}}}, 'open_deg'),
                      ({'timing': {'valve': {'open_deg': 1, 'close_deg': 2}}}, 'valve type'),
                      ({'spread': {'mass': 0.1}}, 'mass'),
                      ({'spread': {'supply_pressure_pa': 0.5}}, 'supply_pressure_pa'),
                      ({'seed': -1}, 'seed'), ({'rail_gradient_c': 100}, 'rail_gradient_c'),
                      ({'cylinders': 4}, 'unknown key')):
        with pytest.raises(EngineError, match=says):
            EngineConfig.from_dict(doc)


def test_shipped_config_is_the_default_engine():
    import os
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    shipped = EngineConfig.load(os.path.join(here, 'config', 'engine.yaml'))
    layout = EngineLayout.parse('4x4')
    assert engine_valves(layout, shipped) == engine_valves(layout, EngineConfig())


def test_spread_is_seeded_truncated_and_the_rail_warms_linearly():
    layout = EngineLayout.parse('4x4')
    a = engine_valves(layout, EngineConfig(seed=7))
    assert a == engine_valves(layout, EngineConfig(seed=7))
    b = engine_valves(layout, EngineConfig(seed=8))
    assert [v.scale for v in a] != [v.scale for v in b]
    cfg = EngineConfig()
    for v in a:
        for name, f in v.scale.items():
            assert abs(f - 1.0) <= 3 * cfg.spread[name] + 1e-12
        assert v.oil_offset_c == pytest.approx(6.0 * (v.cylinder - 1) / 3)
    supply = [v.scale['supply_pressure_pa'] for v in a]
    assert max(supply) - min(supply) > 0.02  # (the valves do differ)


# -- the one-valve bench is the 1x1 engine --------------------------------------------------------
def test_the_1x1_engine_is_the_one_valve_bench():
    sc = Scenario(cycles=6, controller='paper-sensorless', oil_temp_c=10.0)
    eng = EngineBench(sc, '1x1', EngineConfig(timing={'intake': (0.0, 240.0)}, **NO_SPREAD))
    rows = eng.run().valve_cycles('cyl1_intake1')
    ref = run_scenario(sc).cycles()
    assert len(rows) == len(ref) == 6
    for r, q in zip(rows, ref):
        for key in KEYS:
            assert _same(r[key], q[key]), (r['cycle'], key, r[key], q[key])
        assert r['opening_s'] == q['opening_event_s']
        assert r['desired_closing_s'] == q['desired_close_event_s']


# -- timing, deactivation -------------------------------------------------------------------------
def _desired_open_cmd(eng, row):
    return int(round((row['desired_open_event_s'] - eng.reference.opening_time_s) / eng.Ts))


def test_desired_edges_follow_the_crank_and_a_timing_change_starts_next_cycle():
    sc = Scenario(cycles=8, controller='open-loop')
    change = EngineChange(0.5, 'timing', 'cyl2_intake1', (330.0, 600.0))
    eng = EngineBench(sc, '2x2', EngineConfig(**NO_SPREAD), [change]).run()
    ts, cyc, s0 = 1e-3, 0.12, 0.02
    first = eng.applied[0]['first_cycles']['cyl2_intake1']
    for v in eng.valves:
        rows = eng.valve_cycles(v.name)
        assert len(rows) == 8
        wrap = 720.0 * math.floor((v.phase_deg + v.open_deg) / 720.0)
        for n, r in enumerate(rows):
            o, c = v.open_deg, v.close_deg
            if v.name == 'cyl2_intake1' and n >= first:
                o, c = 330.0, 600.0
            want = half_up((s0 + n * cyc + (v.phase_deg - wrap + o) / 720 * cyc) / ts)
            assert _desired_open_cmd(eng, r) == want, (v.name, n)
            assert r['command_close_s'] == pytest.approx(
                half_up((s0 + n * cyc + (v.phase_deg - wrap + c) / 720 * cyc) / ts) * ts)
    # the first changed cycle is the first whose pulse the preview (L ahead) had not reached
    rows = eng.valve_cycles('cyl2_intake1')
    preview = round(0.5 / ts) + eng.ecu_config.lead_samples
    assert _desired_open_cmd(eng, rows[first - 1]) <= preview < _desired_open_cmd(eng, rows[first])


def test_refused_changes_change_nothing():
    sc = Scenario(cycles=4, controller='open-loop')
    for change, says in ((EngineChange(0.1, 'deactivate', 3), 'cylinders 1..2'),
                         (EngineChange(0.1, 'timing', 'intake', (600.0, 500.0)), 'after'),
                         (EngineChange(0.1, 'timing', 'cyl9_intake1', (1.0, 200.0)),
                          'not a valve'),
                         (EngineChange(0.1, 'timing', 'exhaust', (0.0, 0.1)), 'samples')):
        with pytest.raises(EngineError, match=says):
            EngineBench(sc, '2x2', EngineConfig(**NO_SPREAD), [change]).run()
    # all or nothing: cylinder 2's intake closes late (1000 deg), so an intake opening at 100
    # (820 after its previous opening's cycle) is refused for it, and cylinder 1's is undone
    eng = EngineBench(sc, '2x2', EngineConfig(**NO_SPREAD), [
        EngineChange(0.0, 'timing', 'cyl2_intake1', (350.0, 1000.0)),
        EngineChange(0.3, 'timing', 'intake', (100.0, 300.0))])
    ecu = eng.ecu('cyl1_intake1')
    before = (list(ecu._timings), ecu.timing)
    with pytest.raises(EngineError, match='before the previous cycle closes'):
        eng.run()
    assert (list(ecu._timings), ecu.timing) == before
    assert ecu._next_start == ecu._edges(ecu.cycle_index + 1)[0]
    assert [c['target'] for c in eng.applied] == ['cyl2_intake1']
    for text, says in (('intake=1@0.5', 'OPEN:CLOSE'), ('intake=1:200@x', 'not a time'),
                       ('2', 'CYLINDER@SECONDS'),
                       ('x@1', 'not a cylinder'), ('2@-1', 'out of range')):
        kind = 'timing' if text.startswith('intake') else 'deactivate'
        with pytest.raises(EngineError, match=says):
            parse_change(kind, text)


def test_a_deactivated_cylinder_stays_seated_and_the_others_do_not_notice():
    sc = Scenario(cycles=8, controller='improved', oil_temp_c=0.0)
    cfg = EngineConfig(seed=3)
    plain = EngineBench(sc, '2x2', cfg).run()
    t_off = 0.4
    eng = EngineBench(sc, '2x2', cfg, [EngineChange(t_off, 'deactivate', 2)]).run()
    for v in eng.valves:
        got, ref = eng.valve_cycles(v.name), plain.valve_cycles(v.name)
        if v.cylinder == 1:
            assert len(got) == len(ref) == 8
            for r, q in zip(got, ref):
                assert all(_same(r[k], q[k]) for k in KEYS + ('energy_j',))
            continue
        first = eng.applied[0]['first_cycles'][v.name]
        assert len(got) == first and 1 <= first <= 8
        assert all(_same(r[k], q[k]) for r, q in zip(got, ref) for k in KEYS)
        # the valve never leaves the seat after its last pulse closed
        bench = eng.benches[v.name]
        seat_after = got[-1]['closing_s'] + 0.005
        lifts = [row[1].lift_m for row in bench._rows if row[0] * 1e-3 > seat_after]
        assert lifts and max(lifts) == 0.0
    fire = EngineBench(sc, '2x2', cfg, [EngineChange(t_off, 'deactivate', 2),
                                        EngineChange(0.7, 'activate', 2)]).run()
    rows = fire.valve_cycles('cyl2_intake1')
    assert len(rows) > first and rows[-1]['command_open_s'] > 0.7


# -- energy ---------------------------------------------------------------------------------------
def test_supplied_volume_at_rest_is_the_leakage():
    emu = PlantEmulator({})
    outs = [emu.update(k * 1e-3, 1e-3, 0.0) for k in range(30)]
    c = emu.params.leakage_coeff_40_m3_per_s_pa  # (40 degC: the reference viscosity)
    for o in outs[-5:]:
        assert o.supplied_volume_m3 == pytest.approx(c * (o.p2_pa - o.p1_pa) * 1e-3, rel=1e-6)


def test_a_pulse_draws_the_swept_volume_and_energy_is_supply_times_volume():
    sc = Scenario(cycles=3, controller='open-loop')
    eng = EngineBench(sc, '1x1', EngineConfig(timing={'intake': (0.0, 240.0)}, **NO_SPREAD))
    rep = eng.run().report()
    p = eng.benches['cyl1_intake1'].emulator.params
    swept = p.area_1_m2 * p.max_lift_m
    for r in rep['valves']['cyl1_intake1']['cycles']:
        assert swept < r['supplied_volume_m3'] < 1.2 * swept
        assert r['energy_j'] == pytest.approx(p.supply_pressure_pa * r['supplied_volume_m3'])
    s = rep['engine']['summary']
    assert s['hydraulic_power_w'] == pytest.approx(s['energy_per_engine_cycle_j'] / 0.12)


# -- command line ---------------------------------------------------------------------------------
@pytest.mark.parametrize('argv, says', [
    (['--engine', '0x4', '--mode', 'offline'], '0 cylinders'),
    (['--engine', 'abc', '--mode', 'offline'], 'not understood'),
    (['--engine', '4x4', '--groups', 'each'], 'one (both sides in one process) or bench'),
    (['--engine', '2x2', '--faults', 'f.yaml', '--fault-valve', 'cyl1_intake1'],
     'not with --engine on the node graph'),
    (['--deactivate', '2@0.1'], 'needs --engine'),
    (['--workers', '2'], 'needs --engine'),
    (['--engine', '2x2', '--mode', 'offline', '--workers', '0'], 'out of range'),
    (['--engine', '4x4', '--mode', 'offline', '--deactivate', '5@0.1'], 'cylinders 1..4'),
    (['--engine', '4x4', '--mode', 'offline', '--timing', 'intake=600:500@0.1'], 'after'),
    (['--engine', '2x2', '--mode', 'offline', '--engine-config', '/nonexistent/e.yaml'],
     'No such file'),
    (['--engine', '2x2', '--mode', 'offline', '--fault-valve', 'cyl1_intake1'], 'give both'),
    (['--engine', '2x2', '--mode', 'offline', '--node', 'timing_controller=x.py:C'],
     'not with --engine'),
])
def test_engine_mistakes_are_one_line(argv, says, capsys):
    code = cli.main(['run', '--cycles', '2', *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len([line for line in err if 'ceva-bench run:' in line]) == 1
    assert says in err[-1] and 'Traceback' not in '\n'.join(err)


def test_engine_report_from_the_command_line(tmp_path, capsys):
    import json
    out = tmp_path / 'engine.json'
    code = cli.main(['run', '--engine', '2x2', '--mode', 'offline', '--cycles', '4',
                     '--controller', 'improved', '--deactivate', '2@0.2', '--report', str(out)])
    assert code == 0
    rep = json.loads(out.read_text())
    assert set(rep['valves']) == {'cyl1_intake1', 'cyl1_exhaust1', 'cyl2_intake1',
                                  'cyl2_exhaust1'}
    row = rep['valves']['cyl1_intake1']['cycles'][0]
    for key in ('desired_opening_s', 'opening_s', 'desired_closing_s', 'closing_s', 'energy_j'):
        assert isinstance(row[key], float)
    assert rep['engine']['spec'] == '2x2' and rep['engine']['changes'][0]['kind'] == 'deactivate'
    assert len(rep['valves']['cyl2_intake1']['cycles']) < 4
    assert 'cyl2_exhaust1' in capsys.readouterr().out


def test_a_fault_on_one_valve_affects_that_valve_only_and_is_named():
    """A stuck-open close detector on cyl2_intake1: its monitors name it, the others run on."""
    from ceva_ros.core.faults import load_faults
    sc = Scenario(cycles=10, controller='improved', oil_temp_c=20.0)
    fault = load_faults('- {fault: detector_stuck_open, target: close_detector, start_s: 0.4, '
                        'duration_s: 0.5}')
    plain = EngineBench(sc, '2x2', EngineConfig()).run()
    eng = EngineBench(sc, '2x2', EngineConfig(), faults={'cyl2_intake1': fault}).run()
    rep = eng.report(3)
    assert rep['engine']['valves_with_monitor_events'] == ['cyl2_intake1']
    names = {e['name'] for e in rep['valves']['cyl2_intake1']['monitor_events']
             if e['event'] == 'raised'}
    assert 'close_detector_stuck_open' in names
    assert all(e['valve'] == 'cyl2_intake1' for e in rep['engine']['monitor_events'])
    for name in ('cyl1_intake1', 'cyl1_exhaust1', 'cyl2_exhaust1'):
        got, ref = eng.valve_cycles(name), plain.valve_cycles(name)
        assert len(got) == len(ref) == 10
        assert all(_same(r[k], q[k]) for r, q in zip(got, ref) for k in KEYS)
    with pytest.raises(EngineError, match='not a valve'):
        EngineBench(sc, '2x2', faults={'cyl3_intake1': fault})


# -- the valves on several processes -------------------------------------------------------------
def test_the_engine_on_two_processes_gives_the_results_of_one():
    """
    Valves shared between two forked processes: the report is the one-process report, exactly.

    With run-time changes (a cylinder off, then an intake timing) and a fault with its
    monitors on one valve, so that every part of the report crosses the process boundary.
    """
    import json
    from ceva_ros.core.faults import load_faults
    sc = Scenario(cycles=6, controller='improved', oil_temp_c=10.0)
    fault = load_faults('- {fault: detector_stuck_open, target: close_detector, start_s: 0.3, '
                        'duration_s: 0.3}')
    changes = [EngineChange(0.25, 'deactivate', 2),
               EngineChange(0.4, 'timing', 'intake', (20.0, 250.0))]
    reports, seen = [], []
    for workers in (1, 2):
        eng = EngineBench(sc, '2x2', EngineConfig(), changes, faults={'cyl2_exhaust1': fault})
        eng.run(lambda done, total: seen.append((workers, done, total)), workers=workers)
        reports.append(json.dumps(eng.report(2), sort_keys=True))
    assert reports[0] == reports[1]
    rep = json.loads(reports[1])
    assert rep['engine']['valves_with_monitor_events'] == ['cyl2_exhaust1']
    assert [c['kind'] for c in rep['engine']['changes']] == ['deactivate', 'timing']
    assert set(rep['engine']['changes'][1]['first_cycles']) == {'cyl1_intake1', 'cyl2_intake1'}
    total = eng.total_samples() * 4
    assert (2, total, total) in seen  # (the progress of the two processes reaches the total)


def test_a_change_refused_on_one_process_fails_the_run_as_on_one():
    sc = Scenario(cycles=4, controller='open-loop')
    changes = [EngineChange(0.0, 'timing', 'cyl2_intake1', (350.0, 1000.0)),
               EngineChange(0.3, 'timing', 'intake', (100.0, 300.0))]
    for workers in (1, 2):
        with pytest.raises(EngineError, match='cyl2_intake1.*before the previous cycle closes'):
            EngineBench(sc, '2x2', EngineConfig(**NO_SPREAD), changes).run(workers=workers)
    with pytest.raises(ValueError, match='workers=0'):
        EngineBench(sc, '2x2').run(workers=0)
