"""
Monitors of ceva_ros.core.monitors: planted faults with known effects, and healthy runs.

* WireMonitor on hand-made stamp sequences: what arrived is known, so is the answer.
* SensorMonitor on a hand-made valve (a trapezoid lift, contacts and a laser computed from it):
  healthy it raises nothing, each planted sensor fault is named, and cleared when it is gone.
* On the offline bench (the node graph's wiring and sample delays): every sensor and wire fault
  named within 2 engine cycles of its first effect, and no fault at all in long healthy runs at
  -20, -3, 40 and 100 degC with every controller.
"""

import math

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.faults import expected_detections, make_fault
from ceva_ros.core.monitors import (
    controller_degradation, MonitorConfig, SensorMonitor, WireMonitor, WireMonitorConfig)
import pytest


# -- wire monitor ------------------------------------------------------------------------------
def _wire(stamps_per_tick, **cfg):
    mon = WireMonitor('b_hat', WireMonitorConfig(**cfg))
    seen = []
    for k, stamps in enumerate(stamps_per_tick):
        seen.append(dict(mon.update(k, stamps)))
    return mon, seen


def test_wire_monitor_quiet_on_the_one_sample_wire():
    mon, seen = _wire([[]] + [[k - 1] for k in range(1, 500)])
    assert not any(seen) and mon.log == []


def test_wire_monitor_names_a_drop_after_the_reorder_window_and_clears_it():
    ticks = [[]] + [[k - 1] for k in range(1, 600)]
    ticks[101] = []                       # stamp 100 never comes
    mon, seen = _wire(ticks, reorder_samples=8, clear_samples=250)
    first = next(k for k, s in enumerate(seen) if s)
    assert first == 102 + 8 + 1           # stamp 101 came at 102; 100 missing past 102 + 8
    assert set(seen[first]) == {'b_hat_dropped'} and 'sample 100' in seen[first]['b_hat_dropped']
    assert not seen[first + 250] and mon.dropped == 1


def test_wire_monitor_delay_duplicate_and_loss():
    ticks = [[]] + [[k - 1] for k in range(1, 40)] + [[k - 4] for k in range(40, 60)]
    _, seen = _wire(ticks)
    assert 'b_hat_delayed' in seen[40 + 3] and '3 samples late' in seen[43]['b_hat_delayed']
    assert not any(seen[:40])
    ticks = [[]] + [[k - 1] for k in range(1, 30)] + [[29, 29]] + [[k - 1] for k in range(31, 40)]
    _, seen = _wire(ticks)
    assert set(seen[30]) == {'b_hat_duplicated'}
    # lost after timeout_samples without anything; cleared by the next arrival; the gap is a
    # loss, not 25 drops
    ticks = [[]] + [[k - 1] for k in range(1, 50)] + [[]] * 25 + [[k - 1] for k in range(75, 90)]
    _, seen = _wire(ticks, timeout_samples=20)
    assert not seen[69] and set(seen[70]) == {'b_hat_lost'} and set(seen[74]) == {'b_hat_lost'}
    assert not any(seen[75:])


# -- sensor monitor on a hand-made valve ------------------------------------------------------
X_MAX = 7.1e-3
CYCLE = 120


def _valve(k):
    """Lift of a made-up valve: 8 samples up, 40 at full lift, 7 down, rest seated."""
    j = k % CYCLE
    if j < 10:
        return 0.0
    if j < 18:
        return X_MAX * ((j - 10) / 8.0) ** 1.37   # not on any grid (a laser's resolution)
    if j < 58:
        return X_MAX
    if j < 65:
        return X_MAX * ((65 - j) / 7.0) ** 1.29
    return 0.0


def _command(k):
    return 8 <= k % CYCLE < 56


def _run_sensor_monitor(n, laser=None, open_c=None, close_c=None, lag=1):
    """Feed the monitor as the timing controller sees its inputs (stamps, wire delays)."""
    cfg = MonitorConfig()
    mon = SensorMonitor(cfg)
    top, seat = X_MAX - cfg.open_threshold_m, cfg.close_threshold_m
    history = []
    for k in range(1, n):
        j = k - 1                                   # laser and command stamped k - 1
        x = _valve(j)
        xm = laser(j, x) if laser else x
        d = k - 1                                   # detector output stamped k - 1 (lift k - 2)
        xd = _valve(d - lag)
        o = open_c(d, xd >= top) if open_c else xd >= top
        c = close_c(d, xd <= seat) if close_c else xd <= seat
        history.append(dict(mon.update(k, (j, xm), (d, o), (d, c), (j, _command(j)))))
    return mon, history


def _first(history, name):
    return next((k + 1 for k, h in enumerate(history) if name in h), None)


def test_sensor_monitor_quiet_on_a_healthy_valve():
    mon, history = _run_sensor_monitor(20 * CYCLE)
    assert not any(history) and mon.log == []


@pytest.mark.parametrize('name, laser, open_c, close_c', [
    ('laser_dropout', lambda j, x: math.nan if j == 610 else x, None, None),
    ('laser_held', lambda j, x: _valve(j - 1) if j % CYCLE == 14 and j > 600 else x, None,
     None),
    ('laser_bias', lambda j, x: x + 0.1e-3 if j > 600 else x, None, None),
    ('laser_gain', lambda j, x: 0.97 * x if j > 600 else x, None, None),
    ('laser_stuck', lambda j, x: 0.0 if j > 600 else x, None, None),
    ('laser_resolution', lambda j, x: round(x / 0.3e-3) * 0.3e-3 if j > 600 else x, None,
     None),
    ('laser_noise', lambda j, x: x + 5e-6 * math.sin(1.7 * j * j) if j > 600 else x, None,
     None),
    ('open_detector_stuck_closed', None, lambda d, o: True if d > 600 else o, None),
    ('close_detector_stuck_open', None, None, lambda d, c: False if d > 600 else c),
    ('open_detector_missed_edge', None, lambda d, o: False if 600 < d < 700 else o, None),
    ('close_detector_delay', None, None,
     lambda d, c: (_valve(d - 1 - 3) <= 0.05e-3) if d > 600 else c),
    ('open_detector_chatter', None,
     lambda d, o: (o and not (d % CYCLE in (20, 22))) if d > 600 else o, None),
])
def test_sensor_monitor_names_each_planted_fault_and_clears_it(name, laser, open_c, close_c):
    # the fault from lift sample 600 (cycle 5); two engine cycles = 240 samples
    mon, history = _run_sensor_monitor(20 * CYCLE, laser, open_c, close_c)
    first = _first(history, name)
    assert first is not None and 600 <= first <= 600 + 2 * CYCLE, (name, first, mon.log[:3])
    others = {n for h in history for n in h} - {name}
    # a missed edge twice in a row is named stuck open as well, and a stuck-open contact misses
    side = name.split('_detector_')[0]
    family = {f'{side}_detector_stuck_open', f'{side}_detector_missed_edge'}
    assert others <= (family if name in family else set()), others


def test_sensor_monitor_clears_when_the_cause_is_gone():
    # a laser bias for 3 cycles, then healthy: cleared after clear_edges (4) command edges
    mon, history = _run_sensor_monitor(
        14 * CYCLE, laser=lambda j, x: x + 0.1e-3 if 600 < j < 960 else x)
    raised = _first(history, 'laser_bias')
    cleared = next(k for k in range(raised, len(history)) if 'laser_bias' not in history[k])
    assert 960 < cleared <= 960 + 3 * CYCLE
    assert not any(history[-CYCLE:])
    assert [e[2] for e in mon.log] == ['raised', 'cleared']


def test_controller_degradation():
    d = controller_degradation({'open_detector_chatter': 'x', 'laser_noise': 'y',
                                'b_hat_dropped': 'z', 'open_detector_state_dropped': 'w',
                                'close_detector_state_lost': 'v'})
    assert d == {'open_detector': 'open_detector_chatter', 'damping_identifier': 'laser_noise',
                 'close_detector': 'close_detector_state_lost'}
    both = {'open_detector', 'close_detector'}
    assert set(controller_degradation({'valve_no_response': 't'})) == both
    assert controller_degradation({'servo_command_dropped': 's'}) == {}


# -- on the offline bench ----------------------------------------------------------------------
START = 0.02 + 6 * 0.12 + 0.06   # cycle 6, the valve seated
SENSOR_AND_WIRE = [
    ('laser_noise', None, {'std_m': 5e-6}), ('laser_bias', None, {}), ('laser_gain', None, {}),
    ('laser_dropout', None, {'mode': 'nan'}), ('laser_dropout', None, {'mode': 'hold'}),
    ('laser_stuck', None, {}), ('laser_resolution', None, {}),
    ('detector_stuck_closed', 'open_detector', {}),
    ('detector_stuck_closed', 'close_detector', {}),
    ('detector_stuck_open', 'open_detector', {}), ('detector_stuck_open', 'close_detector', {}),
    ('detector_missed', 'open_detector', {}), ('detector_missed', 'close_detector', {}),
    ('detector_chatter', 'open_detector', {}), ('detector_chatter', 'close_detector', {}),
    ('detector_delay', 'open_detector', {}), ('detector_delay', 'close_detector', {}),
    ('wire_drop', '*', {'rate': 0.01}), ('wire_delay', 'b_hat', {'samples': 3}),
    ('wire_duplicate', 'ecu_desired', {}),
]


@pytest.mark.parametrize('name, target, params', SENSOR_AND_WIRE)
def test_bench_names_every_sensor_and_wire_fault_within_two_cycles(name, target, params):
    fault = make_fault(name, target, START, 0.6, **params)
    bench = Bench(Scenario(oil_temp_c=-3.0, cycles=14, controller='improved'),
                  faults=[fault]).run()
    onset = min(o for o in (fs.onset_sample(fault) for fs in bench.fault_sets.values())
                if o is not None)
    found = bench.detections()
    hits = [found[n] for n in expected_detections(fault) if n in found]
    assert hits, (fault.label, found)
    assert 0 <= min(hits) - onset <= 2 * bench.cycle_samples, (fault.label, min(hits), onset)
    # nothing raised before the fault, everything cleared by the end (nothing latched)
    events = bench.monitor_events()
    assert all(e['k'] >= fault.start_sample(bench.Ts) for e in events)
    assert events[-1]['event'] == 'cleared'
    active = set()
    for e in events:
        (active.add if e['event'] == 'raised' else active.discard)(e['name'])
    assert not active
    # the improved controller holds its settled advances: within 1 ms all along
    rows = bench.cycles()[6:]
    assert max(abs(r['opening_error_ms']) for r in rows) <= 1.0
    assert max(abs(r['closing_error_ms']) for r in rows) <= 1.0


@pytest.mark.parametrize('temp', [-20.0, -3.0, 40.0, 100.0])
def test_no_fault_in_long_healthy_runs(temp):
    for mode in ('open-loop', 'paper-sensorless', 'paper-identified', 'improved'):
        bench = Bench(Scenario(oil_temp_c=temp, cycles=30, controller=mode), faults=[]).run()
        assert bench.monitor_events() == [], (temp, mode, bench.monitor_events()[:3])


def test_no_fault_with_a_real_laser_a_cold_start_and_other_speeds():
    for sc in (Scenario(oil_temp_c=-20.0, cycles=20, controller='improved',
                        laser={'resolution_m': 0.5e-6, 'noise_std_m': 0.3e-6, 'seed': 2}),
               Scenario(oil_temp_c=-3.0, ramp_to_c=40.0, ramp_s=2.0, cycles=20,
                        controller='paper-sensorless'),
               Scenario(oil_temp_c=-20.0, rpm=3000.0, cycles=30, controller='open-loop'),
               Scenario(oil_temp_c=40.0, rpm=600.0, cycles=10, controller='improved'),
               Scenario(oil_temp_c=40.0, cycles=10, plant={'snubber_enabled': False})):
        bench = Bench(sc, faults=[]).run()
        assert bench.monitor_events() == [], (sc, bench.monitor_events()[:3])


def _run_seated_cycle(skip=()):
    """Run the hand-made valve, cycle 5 seated throughout its command; ``skip``: ticks not run."""
    cfg = MonitorConfig()
    mon = SensorMonitor(cfg)
    top, seat = X_MAX - cfg.open_threshold_m, cfg.close_threshold_m

    def lift(j):
        return 0.0 if j // CYCLE == 5 else _valve(j)

    history = []
    for k in range(1, 9 * CYCLE):
        if k in skip:
            continue
        j = k - 1
        xd = lift(j - 1)
        history.append(dict(mon.update(k, (j, lift(j)), (j, xd >= top), (j, xd <= seat),
                                       (j, _command(j)))))
    return history


def test_sensor_monitor_does_not_judge_a_stroke_its_host_skipped_samples_of():
    # reference: the valve that stays at the seat for a whole opening command is named
    assert any('valve_no_response' in h for h in _run_seated_cycle())
    # the same, with 30 ticks of that command not run (a frozen real-time process): silent
    history = _run_seated_cycle(skip=range(5 * CYCLE + 15, 5 * CYCLE + 45))
    assert not any(history)
    # the freeze covers the command's rising edge: the stroke the host sees start late (six
    # ticks before the falling edge) is not judged either
    history = _run_seated_cycle(skip=range(5 * CYCLE + 5, 5 * CYCLE + 50))
    assert not any(history)
