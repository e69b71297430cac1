"""Calibration targets of the default plant (the calibrated CEVA plant core)."""

import json

from ceva_ros.cli import main
from ceva_ros.core.calibration import calibration_rows, check_targets, run_case
import pytest


@pytest.fixture(scope='module')
def rows():
    return calibration_rows(temps_c=tuple(float(t) for t in range(-20, 101, 10)) + (-3.0,))


def test_every_target_met(rows):
    failed = [c for c in check_targets(rows) if not c['ok']]
    assert not failed, failed


@pytest.mark.parametrize('temp,v_open,v_close', [(-3.0, 0.6, -0.8), (20.0, 0.9, -1.1),
                                                 (40.0, 1.2, -1.5)])
def test_figure9_velocities_within_10_percent(temp, v_open, v_close):
    r = run_case(temp)
    assert r['peak_open_velocity_mps'] == pytest.approx(v_open, rel=0.10)
    assert r['peak_close_velocity_mps'] == pytest.approx(v_close, rel=0.10)


def test_table1_times_at_40c():
    r = run_case(40.0)
    assert abs(r['opening_time_ms'] - 6.0) <= 1.0
    assert abs(r['closing_time_ms'] - 5.0) <= 1.0


def test_landing_soft_with_snubber_everywhere(rows):
    for r in rows:
        if r['snubber']:
            assert r['landing_velocity_mps'] <= 0.3, r
            assert r['bounces'] == 0, r


def test_no_snubber_bounces_hard():
    r = run_case(40.0, snubber=False)
    assert r['landing_velocity_mps'] > 1.0
    assert r['bounces'] >= 1


def test_colder_is_never_faster(rows):
    snub = sorted((r for r in rows if r['snubber']), key=lambda r: r['oil_temp_c'])
    for a, b in zip(snub, snub[1:]):
        assert a['peak_open_velocity_mps'] <= b['peak_open_velocity_mps']
        assert a['peak_close_velocity_mps'] >= b['peak_close_velocity_mps']
        assert a['opening_time_ms'] >= b['opening_time_ms']
        assert a['closing_time_ms'] >= b['closing_time_ms']


def test_calibrate_command_writes_json(tmp_path, capsys):
    out = tmp_path / 'cal.json'
    assert main(['calibrate', '--json', str(out)]) == 0
    data = json.loads(out.read_text())
    temps = {r['oil_temp_c'] for r in data['rows'] if r['snubber']}
    assert {-20.0, -3.0, 20.0, 40.0, 60.0, 100.0} <= temps
    assert any(r['oil_temp_c'] == 40.0 and not r['snubber'] for r in data['rows'])
    keys = {'oil_temp_c', 'snubber', 'peak_open_velocity_mps', 'peak_close_velocity_mps',
            'opening_time_ms', 'closing_time_ms', 'landing_velocity_mps', 'bounces'}
    for r in data['rows']:
        assert keys <= set(r)
        assert r['peak_open_velocity_mps'] > 0 > r['peak_close_velocity_mps']
    assert 'v_open' in capsys.readouterr().out
