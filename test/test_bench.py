"""
Offline bench against the paper's targets (Figure 9, Figures 13/14, Table 2, eqs 6-15).

References are the paper's printed numbers (b_hat 80 / 40 N s/m at -3 / 40 degC, Figure 9) and
the bench's own open-loop run at the same temperature (the "at least half" targets of Figure 14).
"""

import functools
import gc
import json
import math

from ceva_ros.core.bench import Bench, Scenario, summarize
import numpy as np
import pytest

SWEEP_TEMPS_C = (-20.0, -3.0, 10.0, 20.0, 40.0, 60.0)
CYCLES, SETTLE = 20, 8
B_HAT_TOL = 0.15        # the identifier's target: b_hat within 15 % of the paper's b
IMPROVED_TOL_MS = 1.0   # detector resolution Ts


@functools.lru_cache(maxsize=None)
def _bench(temp, controller, cycles=CYCLES, control=()):
    return Bench(Scenario(oil_temp_c=temp, rpm=1000.0, cycles=cycles, controller=controller,
                          control=dict(control))).run()


def _summary(temp, controller, control=()):
    return summarize(_bench(temp, controller, control=control).cycles(), SETTLE)


def _settled(temp, controller, control=()):
    return _bench(temp, controller, control=control).cycles()[SETTLE:]


# -- damping identifier (eqs 6-12, Figure 9) ------------------------------------------------------
@pytest.mark.parametrize('temp,paper_b', [(-3.0, 80.0), (40.0, 40.0)])
def test_b_hat_converges_to_figure9(temp, paper_b):
    rows = _bench(temp, 'open-loop').cycles()
    assert rows[-1]['b_hat'] == pytest.approx(paper_b, rel=B_HAT_TOL)
    # converged: the last five cycles agree within 0.5 %
    last = [r['b_hat'] for r in rows[-5:]]
    assert max(last) - min(last) <= 0.005 * paper_b


def test_b_hat_rises_monotonically_as_oil_cools():
    temps = (60.0, 40.0, 20.0, -3.0, -20.0)
    b = [_bench(t, 'open-loop').cycles()[-1]['b_hat'] for t in temps]
    assert all(np.diff(b) > 0.0), dict(zip(temps, b))


# -- open loop (Figure 13) -----------------------------------------------------------------------
def test_open_loop_cold_events_late_by_several_ms():
    for r in _settled(-3.0, 'open-loop'):
        assert r['opening_error_ms'] >= 3.0, r
        assert r['closing_error_ms'] >= 3.0, r
        assert r['K'] == 0


def test_open_loop_reference_temperature_is_on_time():
    s = _summary(40.0, 'open-loop')
    assert s['opening_error_ms_max'] <= 0.05
    assert s['closing_error_ms_max'] <= 0.05


# -- paper controllers (Figure 14, Table 2) -----------------------------------------------------
@pytest.mark.parametrize('controller', ['paper-sensorless', 'paper-identified'])
def test_paper_controller_halves_cold_error(controller):
    ol = _summary(-3.0, 'open-loop')
    cl = _summary(-3.0, controller)
    for key in ('opening_error_ms_mean', 'closing_error_ms_mean'):
        assert cl[key] <= 0.5 * ol[key], (key, cl[key], ol[key])


@pytest.mark.parametrize('controller', ['paper-sensorless', 'paper-identified'])
@pytest.mark.parametrize('temp', SWEEP_TEMPS_C)
def test_paper_controller_k_settles_without_limit_cycle(controller, temp):
    ks = {r['K'] for r in _settled(temp, controller)}
    assert len(ks) == 1, ks
    if temp == -3.0:
        assert ks.pop() >= 2


def test_literal_eq14_cannot_halve_cold_opening_error():
    """Eq 14 read literally (1 ms per K, (K Ts)max = 3 ms) leaves most of the ~7 ms lateness."""
    literal = (('advance_per_k_s', 1e-3), ('kts_max_s', 3e-3))
    ol = _summary(-3.0, 'open-loop')
    cl = _summary(-3.0, 'paper-sensorless', control=literal)
    assert cl['final_K'] == 3
    assert cl['opening_error_ms_mean'] > 0.5 * ol['opening_error_ms_mean']
    assert cl['opening_error_ms_mean'] == pytest.approx(ol['opening_error_ms_mean'] - 3.0,
                                                        abs=0.01)


# -- improved controller -------------------------------------------------------------------------
def _reachable(temp):
    bench = _bench(temp, 'improved')
    rows = bench.cycles()
    start_k = int(round(rows[SETTLE]['command_open_s'] / bench.Ts)) - 20
    return not any(r['saturated'] for r in bench.trace if r['k'] >= start_k)


@pytest.mark.parametrize('temp', SWEEP_TEMPS_C)
def test_improved_within_detector_resolution_where_reachable(temp):
    s = _summary(temp, 'improved')
    if not _reachable(temp):
        # unreachable only when the advance sits at its bound and the open loop is later than it
        ol = _summary(temp, 'open-loop')
        bound_ms = _bench(temp, 'improved').controller.config.improved_max_advance_s * 1e3
        assert max(ol['opening_error_ms_mean'], ol['closing_error_ms_mean']) > bound_ms
        return
    assert s['opening_error_ms_mean'] <= IMPROVED_TOL_MS, s
    assert s['closing_error_ms_mean'] <= IMPROVED_TOL_MS, s


def test_improved_reaches_every_sweep_temperature():
    # the ECU preview and the advance bound cover the slowest valve (-20 degC, ecu.preview_bounds)
    assert [t for t in SWEEP_TEMPS_C if not _reachable(t)] == []


# -- determinism and configuration ---------------------------------------------------------------
def _dump(bench):
    return json.dumps([bench.trace, bench.cycles()], default=float)


def test_two_runs_of_one_scenario_are_identical():
    sc = Scenario(oil_temp_c=-3.0, ramp_to_c=40.0, ramp_s=0.5, cycles=6,
                  controller='paper-sensorless')
    a = Bench(sc).run()
    assert gc.isenabled()  # the loop pauses the garbage collector and gives it back
    gc.disable()
    try:
        b = Bench(sc).run()
        assert not gc.isenabled()  # ... as it was
    finally:
        gc.enable()
    assert _dump(a) == _dump(b)
    rows = a.cycles()
    assert rows[0]['oil_temp_c'] < rows[-1]['oil_temp_c'] == pytest.approx(40.0)
    assert all(math.isfinite(r['opening_error_ms']) for r in rows)


@pytest.mark.parametrize('changes,name', [
    ({'rpm': 0.0}, 'rpm'),
    ({'controller': 'pid'}, 'controller'),
    ({'cycles': 0}, 'cycles'),
    ({'rpm': float('nan')}, 'rpm'),
])
def test_bad_scenario_raises_naming_the_parameter(changes, name):
    with pytest.raises(ValueError, match=name):
        Scenario(**changes)


@pytest.mark.parametrize('controller', ('paper-sensorless', 'paper-identified'))
def test_paper_modes_flag_cold_oil_out_of_reach(controller):
    """At -20 degC the top K (6 ms) leaves the valve late by far more than Table 2's 1 ms."""
    cold = _bench(-20.0, controller)
    rows = cold.cycles()
    assert rows[-1]['K'] == 3
    assert min(rows[-1]['opening_error_ms'], rows[-1]['closing_error_ms']) > 1.0
    assert cold.trace[-1]['saturated']
    # at -3 degC K stays below its top (identified: K = 2) or the top K brings the events within
    # 1 ms (sensorless): in reach, not flagged
    mild = _bench(-3.0, controller)
    start_k = int(round(mild.cycles()[SETTLE]['command_open_s'] / mild.Ts))
    assert not any(r['saturated'] for r in mild.trace if r['k'] >= start_k)
