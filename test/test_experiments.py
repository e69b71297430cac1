"""Experiments of docs/results.md: each runs (fast settings), writes PNG + JSON with its keys."""

import json

from ceva_ros.cli import main
from ceva_ros.experiments import EXPERIMENTS, run_experiment, SWEEP_CONTROLLERS
import pytest

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
SWEEP_KEYS = {'oil_temp_c', 'controller', 'opening_error_ms_mean', 'opening_error_ms_max',
              'closing_error_ms_mean', 'closing_error_ms_max', 'final_K', 'final_b_hat'}
FIG9_KEYS = {'oil_temp_c', 'b_hat', 'peak_open_velocity_mps', 'peak_close_velocity_mps'}


def _run(name, tmp_path, **options):
    data = run_experiment(name, str(tmp_path), fast=True, **options)
    png = tmp_path / f'{name}.png'
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert 1000 < png.stat().st_size < 300_000
    on_disk = json.loads((tmp_path / f'{name}.json').read_text())
    assert on_disk == data
    assert on_disk['experiment'] == name
    return on_disk


def test_fig3_snubber_softens_the_landing(tmp_path):
    d = _run('fig3', tmp_path)
    cases = {c['snubber']: c for c in d['cases']}
    assert cases[True]['landing_velocity_mps'] <= 0.3
    assert cases[True]['bounces'] == 0
    assert cases[False]['landing_velocity_mps'] > 1.0
    assert cases[False]['bounces'] >= 1
    assert len(cases[True]['trace']['lift_mm']) == len(cases[True]['trace']['velocity_mps'])


def test_fig7_both_models_and_their_difference(tmp_path):
    d = _run('fig7', tmp_path)
    assert len(d['lift_linear_mm']) == len(d['lift_nonlinear_mm']) == len(d['t_ms'])
    assert 0.0 < d['rms_lift_difference_mm'] <= d['peak_lift_difference_mm'] <= 7.2
    assert d['linear_model']['k_n_per_m'] == 25000.0
    assert 0.0 < d['linear_model']['damping_ratio'] < 1.0   # underdamped oscillator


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


def test_timing_sweep_rows(tmp_path):
    temps = (-20.0, -3.0)
    d = _run('timing-sweep', tmp_path, temps_c=temps)
    rows = d['rows']
    assert len(rows) == len(temps) * len(SWEEP_CONTROLLERS)
    assert {r['controller'] for r in rows} == set(SWEEP_CONTROLLERS)
    for r in rows:
        assert SWEEP_KEYS <= set(r)
        assert r['opening_error_ms_mean'] >= 0.0 and r['closing_error_ms_mean'] >= 0.0
    imp = {r['oil_temp_c']: r for r in rows if r['controller'] == 'improved'}
    assert imp[-20.0]['unreachable'] is True and imp[-20.0]['reason']
    assert 'unreachable' not in imp[-3.0]


def test_cold_start(tmp_path):
    d = _run('cold-start', tmp_path, controllers=('open-loop', 'paper-sensorless'))
    for rows in d['runs'].values():
        assert rows[0]['oil_temp_c'] == pytest.approx(-3.0, abs=1.0)
        assert rows[-1]['oil_temp_c'] == pytest.approx(40.0)
        assert {'opening_error_ms', 'closing_error_ms', 'K', 'b_hat'} <= set(rows[0])


def test_cli_experiment_and_unknown_name(tmp_path, capsys):
    assert main(['experiment', 'fig7', '--out', str(tmp_path), '--fast', '--quiet']) == 0
    assert (tmp_path / 'fig7.png').exists() and (tmp_path / 'fig7.json').exists()
    assert 'all' not in EXPERIMENTS
    with pytest.raises(ValueError, match='experiment'):
        run_experiment('fig99', str(tmp_path))
    with pytest.raises(SystemExit):
        main(['experiment', 'fig99', '--out', str(tmp_path)])
