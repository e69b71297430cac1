"""
Safe states and fallbacks of the timing controller, on the core and on the faulted bench.

* The ECU schedule lost: the command is 0 V from the sample it is lost, mid-pulse included, no
  pulse starts while it is lost, and a schedule that comes back mid-pulse waits for its next
  rising edge (the reference is the same run without the loss).
* Faulty or lost detectors / identifier: the controller falls back (hold its advances, or the
  open-loop schedule) and says why; the reference is what the fault does to a controller that
  is not told (a detector delayed by 3 samples makes the improved controller 3 ms early).
* Crashes inside a pulse (as the SIGKILLs of test_kill.py): the valve seated within
  input_timeout_s + 20 ms.
* The fault experiment's rows on a fast setting.
"""

import json

from ceva_ros.core import steps as steps_mod
from ceva_ros.core.bench import Bench, INPUT_TIMEOUT_S, Scenario
from ceva_ros.core.controller import ControllerConfig, TimingController
from ceva_ros.core.ecu import EcuConfig, EcuTimingGenerator
from ceva_ros.core.faults import make_fault
from ceva_ros.experiments import PLANS, run_experiment
from ceva_ros.experiments.faults import ROW_KEYS
import pytest

TS = 1e-3
SETTLED = 0.02 + 6 * 0.12        # the desired opening command of cycle 6 (-3 degC settled)


# -- the ECU schedule lost (core) -----------------------------------------------------------
def _run(lost=(), samples=600, mode='improved', drop=()):
    """Command sequence; ``lost``: samples without ECU; ``drop``: previews not delivered."""
    ecu = EcuTimingGenerator(EcuConfig(sample_time_s=TS))
    ctl = TimingController(ControllerConfig(mode=mode, sample_time_s=TS,
                                            lead_samples=ecu.config.lead_samples))
    outs, delivered, prev = [], None, None
    for k in range(samples):
        e = ecu.update(k * TS, TS)
        if prev is not None and (k - 1) not in drop:
            delivered = prev
        c = ctl.update(k * TS, TS, None if k in lost else delivered)
        prev = e
        outs.append(c.command_v)
    return outs


def _pulses(cmd):
    on = [k for k in range(len(cmd)) if cmd[k] > 6.0 and (k == 0 or cmd[k - 1] <= 6.0)]
    off = [k for k in range(1, len(cmd)) if cmd[k] <= 6.0 and cmd[k - 1] > 6.0]
    return list(zip(on, off))


def test_schedule_lost_ends_the_pulse_at_that_sample_and_starts_none():
    ref = _run()
    pulses = _pulses(ref)
    (a, b), a2 = pulses[0], pulses[1][0]
    assert b - a >= 10
    for cut in (a + 1, (a + b) // 2, b - 1):          # anywhere inside the pulse
        got = _run(lost=set(range(cut, cut + 200)))
        assert got[:cut] == ref[:cut]
        assert got[cut] == 0.0 and max(got[cut:cut + 200]) == 0.0
    # lost from just before a rising edge (the pulse already scheduled) and at that very edge
    for cut in (a2 - 3, a2):
        got = _run(lost=set(range(cut, cut + 30)))
        assert max(got[cut:cut + 30]) == 0.0
        assert got[:cut] == ref[:cut]


def test_schedule_back_mid_pulse_waits_for_the_next_rising_edge():
    ref = _run()
    (a, b), (a2, b2), (a3, b3) = _pulses(ref)[:3]
    lost = set(range(a - 5, a + 5))                   # back while the preview is on
    got = _run(lost=lost)
    assert max(got[a - 5:a2]) == 0.0                  # no late, short pulse
    assert _pulses(got)[0] == (a2, b2) and got[a2:] == ref[a2:]


def test_dropped_previews_do_not_move_the_edges():
    # the previews of both edges of every pulse missing: the schedule in the next one says
    # where they were
    ref = _run(samples=500)
    ecu = EcuTimingGenerator(EcuConfig(sample_time_s=TS))
    edges = set()
    last_on = None
    for k in range(500):
        e = ecu.update(k * TS, TS)
        if last_on is not None and e.preview_on != last_on:
            edges.add(k)
        last_on = e.preview_on
    assert len(edges) >= 6
    assert _run(samples=500, drop=edges) == ref


# -- fallbacks on the faulted bench ----------------------------------------------------------
def _bench(fault, mode='improved', cycles=14, **control):
    sc = Scenario(oil_temp_c=-3.0, cycles=cycles, controller=mode, control=control)
    return Bench(sc, faults=[] if fault is None else [fault]).run()


def _during(bench, fault, key):
    ts = bench.Ts
    a, b = fault.start_sample(ts), fault.end_sample(ts)
    return [getattr(r[6], key) for r in bench._rows[a:b]]


def test_faulty_detector_makes_the_controller_hold_and_say_why():
    delay = make_fault('detector_delay', 'open_detector', SETTLED + 0.06, 0.6, samples=3)
    b = _bench(delay)
    settled = b.cycles()[5]
    fb = _during(b, delay, 'fallback')
    assert 'hold' in fb
    first = fb.index('hold')
    assert first <= 2 * b.cycle_samples               # from the detection on
    held = _during(b, delay, 'k_open')[first:]
    assert set(held) == {settled['advance_open_ms'] / 1e3 / TS}
    reasons = _during(b, delay, 'reason')
    assert any('fallback hold' in r and 'open_detector_delay' in r for r in reasons)
    rows = [r for r in b.cycles() if r['command_open_s'] > delay.start_s]
    assert max(abs(r['opening_error_ms']) for r in rows) <= 1.0
    assert b._rows[-1][6].fallback == ''              # cleared after the fault


def test_without_the_monitor_a_delayed_detector_makes_the_improved_controller_early(
        monkeypatch):
    # the reference for the fallback above: the fault's known effect on a controller not told
    monkeypatch.setattr(steps_mod, 'controller_degradation', lambda active: {})
    delay = make_fault('detector_delay', 'open_detector', SETTLED + 0.06, None, samples=3)
    rows = _bench(delay, cycles=16).cycles()
    assert rows[-1]['opening_error_ms'] == pytest.approx(-3.0, abs=1.0)


def test_open_loop_fallback_drops_the_advances_and_restores_them():
    chatter = make_fault('detector_chatter', 'close_detector', SETTLED + 0.06, 0.6)
    b = _bench(chatter, 'paper-sensorless', cycles=16, fallback='open-loop')
    ref = _bench(None, 'open-loop', cycles=16).cycles()
    rows = b.fault_cycles()
    during = [r for r in rows if r['fallback'] == 'open-loop']
    assert during and all(r['K'] == 0 for r in during)
    by = {r['cycle']: r for r in ref}
    for r in during:                                  # exactly the open-loop valve
        assert r['opening_error_ms'] == pytest.approx(by[r['cycle']]['opening_error_ms'],
                                                      abs=1e-6)
    assert rows[-1]['fallback'] == '' and rows[-1]['K'] == rows[5]['K'] == 3


@pytest.mark.parametrize('mode, falls_back', [('paper-identified', True),
                                              ('paper-sensorless', False)])
def test_a_laser_fault_degrades_only_the_identifier(mode, falls_back):
    noise = make_fault('laser_noise', None, SETTLED + 0.06, 0.6)
    fb = _during(_bench(noise, mode), noise, 'fallback')
    assert ('hold' in fb) is falls_back


def test_lost_detector_and_a_restarted_one():
    crash = make_fault('crash', 'open_detector', SETTLED + 0.01, 0.3)
    b = _bench(crash)
    fb = _during(b, crash, 'fallback')
    assert 'hold' in fb
    assert any('open_detector_state_lost' in r for r in _during(b, crash, 'reason'))
    # the restarted detector counts from 0 again: the controller follows it and measures on
    assert b.controller.state.open_count == b.det_open.state.count > 0
    late = [r for r in b.cycles() if r['command_open_s'] > crash.start_s + 0.4]
    assert late and max(abs(r['opening_error_ms']) for r in late) <= 1.0


@pytest.mark.parametrize('block', ['ecu_timing_generator', 'timing_controller',
                                   'plant_emulator'])
def test_crash_inside_a_pulse_seats_the_valve_within_the_timeout_plus_20_ms(block):
    crash = make_fault('crash', block, SETTLED + 0.005, 0.3)
    b = _bench(crash, 'paper-sensorless', cycles=12)
    ts = b.Ts
    lift = b.columns(('lift',))['lift']
    a = crash.start_sample(ts)
    assert lift[a] > 1e-3                              # the valve was open at the kill
    limit = a + int(round((INPUT_TIMEOUT_S + 0.020) / ts))
    seated = next(k for k in range(a, len(lift)) if lift[k] == 0.0)
    assert seated <= limit
    assert max(lift[seated:crash.end_sample(ts)]) == 0.0   # and stays seated


# -- the experiment ----------------------------------------------------------------------------
def test_fault_experiment_rows_on_a_fast_setting(tmp_path):
    cases = ('laser_noise', 'open_detector_chatter', 'wire_drop_1pct', 'servo_stuck_open',
             'crash_timing_controller', 'leakage')
    d = run_experiment('faults', str(tmp_path), fast=True, workers=1, cases=cases,
                       controllers=('open-loop', 'improved'))
    assert (tmp_path / 'faults.png').read_bytes()[:4] == b'\x89PNG'
    assert json.loads((tmp_path / 'faults.json').read_text()) == d
    rows = {(r['fault'], r['controller']): r for r in d['rows']}
    assert len(rows) == 12
    for r in d['rows']:
        assert set(ROW_KEYS) <= set(r)
        assert r['kind'] in ('sensor', 'wire', 'actuator', 'hydraulic', 'crash')
    for c in ('laser_noise', 'open_detector_chatter', 'wire_drop_1pct'):
        for ctl in ('open-loop', 'improved'):
            r = rows[(c, ctl)]
            assert r['detected'] and 0.0 <= r['detection_cycles'] <= 2.0, r
            assert not r['opened_outside_schedule']
            assert r['landing_velocity_mps_max'] <= 0.3
        assert max(rows[(c, 'improved')]['opening_error_ms_mean'],
                   rows[(c, 'improved')]['closing_error_ms_mean']) <= 1.0
    # a spool stuck at full lift holds the valve open: outside its schedule, whatever the
    # controller; a stuck spool is the one actuator fault the monitors name
    assert rows[('servo_stuck_open', 'improved')]['opened_outside_schedule'] is True
    assert rows[('servo_stuck_open', 'improved')]['detected_as'] == ['valve_no_response']
    assert rows[('leakage', 'open-loop')]['detected'] is False
    assert rows[('leakage', 'open-loop')]['other_faults'] == []
    assert rows[('crash_timing_controller', 'open-loop')]['detected_as'] == \
        ['servo_command_lost']
    g = d['goals']
    assert g['improved_within_1_ms'] and g['sensor_and_wire_detected_within_2_cycles']
    assert g['opened_outside_schedule'] == [['servo_stuck_open', 'open-loop'],
                                            ['servo_stuck_open', 'improved']]
    assert 'faults' in PLANS
