"""
Experiments of docs/results.md: each runs (fast settings), writes PNG + JSON with its keys.

The runner spreads independent runs over processes: its results must be the same, in the
same order, as the serial run of the same plans.
"""

import json
import math

from ceva_ros.cli import main
from ceva_ros.experiments import (
    EXPERIMENTS, PLANS, run_experiment, run_experiments, SWEEP_CONTROLLERS)
from ceva_ros.experiments.parallel import run_tasks
import pytest

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
SWEEP_KEYS = {'oil_temp_c', 'rpm', 'controller', 'opening_error_ms_mean',
              'opening_error_ms_max', 'closing_error_ms_mean', 'closing_error_ms_max',
              'final_K', 'final_b_hat', 'events_missing', 'feasible', 'rpm_limited'}
FIG9_KEYS = {'oil_temp_c', 'b_hat', 'peak_open_velocity_mps', 'peak_close_velocity_mps'}
FIG7_ROW_KEYS = {'oil_temp_c', 'linear_model', 'rms_lift_difference_mm', 'opening_time_diff_ms',
                 'closing_time_diff_ms'}


def _check_files(name, tmp_path, data):
    png = tmp_path / f'{name}.png'
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert 1000 < png.stat().st_size < 400_000
    on_disk = json.loads((tmp_path / f'{name}.json').read_text())
    assert on_disk == data
    assert on_disk['experiment'] == name
    return on_disk


def _run(name, tmp_path, workers=1, **options):
    return _check_files(name, tmp_path, run_experiment(name, str(tmp_path), fast=True,
                                                       workers=workers, **options))


def test_fig3_snubber_softens_the_landing(tmp_path):
    d = _run('fig3', tmp_path)
    cases = {c['snubber']: c for c in d['cases']}
    assert cases[True]['landing_velocity_mps'] <= 0.3
    assert cases[True]['bounces'] == 0
    assert cases[False]['landing_velocity_mps'] > 1.0
    assert cases[False]['bounces'] >= 1
    assert len(cases[True]['trace']['lift_mm']) == len(cases[True]['trace']['velocity_mps'])


def test_fig7_both_parameterisations(tmp_path):
    d = _run('fig7', tmp_path)
    # the keys of the Table 1 comparison at 40 degC keep their meaning
    assert len(d['lift_linear_mm']) == len(d['lift_nonlinear_mm']) == len(d['t_ms'])
    assert 0.0 < d['rms_lift_difference_mm'] <= d['peak_lift_difference_mm'] <= 7.2
    assert d['linear_model']['k_n_per_m'] == 25000.0
    assert 0.0 < d['linear_model']['damping_ratio'] < 1.0   # underdamped oscillator
    rows = {(r['oil_temp_c'], r['linear_model']): r for r in d['rows']}
    assert set(rows) == {(t, m) for t in (-3.0, 20.0, 40.0) for m in ('table1', 'nominal')}
    for r in d['rows']:
        assert FIG7_ROW_KEYS <= set(r)
    t1 = rows[(40.0, 'table1')]
    assert t1['rms_lift_difference_mm'] == pytest.approx(d['rms_lift_difference_mm'])
    assert t1['opening_time_diff_ms'] == pytest.approx(
        d['opening_time_ms']['linear'] - d['opening_time_ms']['nonlinear'])
    # Figure 7's goal for the nominal model (docs/results.md), even at the fast settings' step
    for t in (-3.0, 20.0, 40.0):
        n = rows[(t, 'nominal')]
        assert n['rms_lift_difference_mm'] <= 0.3, n
        assert abs(n['opening_time_diff_ms']) <= 0.5 and abs(n['closing_time_diff_ms']) <= 0.5, n
        assert n['rms_lift_difference_mm'] < rows[(t, 'table1')]['rms_lift_difference_mm']


def test_snubber_sweep_shows_the_trade_off(tmp_path):
    d = _run('snubber', tmp_path)
    default, best = d['default'], d['best_meeting_section_2_1']
    # the default meets the landing target and Table 1's closing time within 1 ms, but not
    # section 2.1's 0.3 m/s through the last millimetre (it enters it at the stroke's speed)
    assert default['landing_velocity_mps'] <= 0.3 and default['closing_time_ms'] <= 6.0
    assert default['max_velocity_last_mm_mps'] > 1.0
    assert best is not None and best['max_velocity_last_mm_mps'] < 0.3
    # 1 mm at 0.3 m/s alone is 3.3 ms: whatever meets section 2.1 closes far slower than 5 ms
    assert best['closing_time_ms'] > 5.0 + d['bound_last_mm_ms']
    for r in d['rows']:
        assert {'length_mm', 'exponent', 'seat_area_mm2', 'closing_time_ms',
                'max_velocity_last_mm_mps', 'landing_velocity_mps'} <= set(r)


def test_fig9_rows(tmp_path):
    d = _run('fig9', tmp_path)
    rows = d['rows']
    assert [r['oil_temp_c'] for r in rows] == [-3.0, 20.0, 40.0]
    for r in rows:
        assert FIG9_KEYS <= set(r)
        assert r['peak_open_velocity_mps'] > 0.0 > r['peak_close_velocity_mps']
    b = [r['b_hat'] for r in rows]
    assert b[0] > b[1] > b[2]


@pytest.mark.parametrize('name', ['fig13', 'fig14'])
def test_profiles_at_two_temperatures(tmp_path, name):
    d = _run(name, tmp_path)
    profs = d['profiles']
    assert [p['oil_temp_c'] for p in profs] == [-3.0, 40.0]
    for p in profs:
        assert len(p['t_ms']) == len(p['lift_mm']) == len(p['velocity_mps']) > 50
        assert p['desired_open_event_ms'] < p['desired_close_event_ms']
        assert max(p['lift_mm']) == pytest.approx(7.1, abs=0.01)
    if name == 'fig13':
        assert profs[0]['opening_error_ms'] > 3.0
    else:
        assert d['controller'] == 'paper-sensorless'
        assert profs[0]['K'] >= 1


def test_timing_sweep_rows_carry_rpm_and_unreachable_reason(tmp_path):
    temps, rpms = (-20.0, -3.0), (1000.0, 3000.0)
    d = _run('timing-sweep', tmp_path, workers=2, temps_c=temps, rpms=rpms)
    rows = d['rows']
    assert len(rows) == len(temps) * len(rpms) * len(SWEEP_CONTROLLERS)
    assert {r['controller'] for r in rows} == set(SWEEP_CONTROLLERS)
    assert {r['rpm'] for r in rows} == set(rpms)
    for r in rows:
        assert SWEEP_KEYS <= set(r)
        if not r['events_missing']:
            assert r['opening_error_ms_mean'] >= 0.0 and r['closing_error_ms_mean'] >= 0.0
    imp = {(r['oil_temp_c'], r['rpm']): r for r in rows if r['controller'] == 'improved'}
    # -20 degC at 3000 rpm: the valve needs 19.3 ms to close, the desired events are 12.4 ms
    # apart: physically out of reach, with that reason; everything else within 1 ms
    cold = imp[(-20.0, 3000.0)]
    assert cold['unreachable'] is True and '3000 rpm' in cold['reason']
    assert cold['feasible'] is False
    for key, r in imp.items():
        if key != (-20.0, 3000.0):
            assert 'unreachable' not in r and 'goal_missed' not in r, r
    # the paper controllers hold K = 0 above their 1000 rpm limit
    for r in rows:
        if r['mode'].startswith('paper') and r['rpm'] > 1000.0:
            assert r['rpm_limited'] and r['final_K'] == 0


def test_cold_start(tmp_path):
    d = _run('cold-start', tmp_path, controllers=('open-loop', 'paper-sensorless'))
    for rows in d['runs'].values():
        assert rows[0]['oil_temp_c'] == pytest.approx(-3.0, abs=1.0)
        assert rows[-1]['oil_temp_c'] == pytest.approx(40.0)
        assert {'opening_error_ms', 'closing_error_ms', 'K', 'b_hat'} <= set(rows[0])


def test_parallel_results_equal_serial_and_keep_their_order():
    plan = PLANS['timing-sweep'](fast=True, temps_c=(-3.0, 40.0), rpms=(1000.0, 2000.0),
                                 controllers=('improved', 'paper-sensorless', 'open-loop'),
                                 cycles=5, settle=2)
    serial = run_tasks(plan.tasks, workers=1)
    done = []
    parallel = run_tasks(plan.tasks, workers=2, done=lambda i, dt: done.append(i))
    assert json.dumps(parallel, default=repr) == json.dumps(serial, default=repr)
    assert sorted(done) == list(range(len(plan.tasks)))
    assert [(r['oil_temp_c'], r['rpm'], r['controller']) for r in parallel] == [
        (t.args[0], t.args[4], t.args[1]) for t in plan.tasks]


def test_run_experiments_shares_one_pool_and_matches_run_experiment(tmp_path):
    both = run_experiments(['fig9', 'fig13'], str(tmp_path / 'a'), fast=True, workers=2)
    one = run_experiment('fig13', str(tmp_path / 'b'), fast=True, workers=1)
    assert both['fig13'] == one
    assert math.isfinite(both['fig9']['rows'][0]['b_hat'])


def test_cli_experiment_prints_wall_time_and_refuses_unknown_names(tmp_path, capsys):
    assert main(['experiment', 'fig13', '--out', str(tmp_path), '--fast', '--workers', '2']) == 0
    out = capsys.readouterr()
    assert 'wall time' in out.out and '2 worker(s)' in out.out
    assert 'fig13: 2/2' in out.err                  # progress on stderr
    assert (tmp_path / 'fig13.png').exists() and (tmp_path / 'fig13.json').exists()
    assert 'all' not in EXPERIMENTS
    with pytest.raises(ValueError, match='experiment'):
        run_experiment('fig99', str(tmp_path))
    assert main(['experiment', 'fig99', '--out', str(tmp_path)]) == 2
    assert main(['experiment', 'fig13', '--out', str(tmp_path), '--workers', '0']) == 2
    assert '--workers' in capsys.readouterr().err


def test_engine_experiment(tmp_path):
    """A 2x2 engine: only the improved controller holds 1 ms on the ramp; the step's energy."""
    d = _run('engine', tmp_path, workers=2, spec='2x2')
    cold = d['cold_start']
    assert cold['improved']['within_tolerance'] and cold['improved']['worst_settled_ms'] <= 1.0
    assert not cold['paper-sensorless']['within_tolerance']
    assert len(cold['improved']['errors_ms']) == 4
    by = {(e['oil_c'], e['rpm']): e for e in d['energy']}
    # warm oil leaks more (the supply delivers the leakage too); power grows with the speed
    assert by[(40.0, 1000.0)]['energy_j'] > by[(-3.0, 1000.0)]['energy_j']
    assert by[(40.0, 1500.0)]['power_w'] > by[(40.0, 1000.0)]['power_w']
    step = d['deactivation']
    assert step['firing_cycles_changed'] == 0 and step['cylinders'] == [2]
    off = step['off_cycle']
    plain, got = step['plain_energy_j'], step['energy_j']
    # a whole deactivated engine cycle: cylinder 2's share is gone, all but its leakage
    assert 0.45 * plain[off + 2] < got[off + 2] < 0.6 * plain[off + 2]
    assert got[-1] == pytest.approx(plain[-1], rel=1e-6)
