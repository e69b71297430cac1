"""
The blocks' steps (ceva_ros.core.steps) and the offline loop over the wiring.

* The bench's loop gives exactly what a loop written out by hand gives, block by block, with
  the wiring's one-sample delays (the cores built from the same scenario values).
* Each step's safe state on a lost input, and its defaults before a wire's first sample.
* A user's own step of the timing controller's kind (a fixed advance, eq 14 with K Ts fixed)
  runs in the offline loop in place of the built-in one: its command edges are the ECU's
  desired edges less the advance, and the valve's events move by exactly that much.
* The node shell's channel writer puts each value at its channel's place in the message.
"""

import math

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.controller import ControllerOutput
from ceva_ros.core.faults import FaultSet
from ceva_ros.core.steps import (
    BlockStep, CloseDetectorStep, DampingIdentifierStep, LOST, make_step, OpenDetectorStep,
    PlantEmulatorStep, STEP_TYPES, TimingControllerStep)
from ceva_ros.core.wiring import (
    BLOCKS, inputs_of, make_controller, make_detector, make_ecu, make_identifier,
    make_plant_emulator, outputs_of, scenario_parameters)
import pytest

TS = 1e-3


def _same(a, b) -> bool:
    """Exactly equal (tolerance 0), NaN equal to NaN, field by field."""
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def _by_hand(scenario, n):
    """Run the Figure 11 loop written out: every core on its producers' outputs of k - 1."""
    bench = Bench(scenario)  # (only for its reference and parameters)
    v = scenario_parameters(scenario, bench.reference)
    emu = make_plant_emulator(v['plant_emulator'])
    d_open = make_detector(v['open_detector'], 'open')
    d_close = make_detector(v['close_detector'], 'close')
    ident = make_identifier(v['damping_identifier'])
    ecu = make_ecu(v['ecu_timing_generator'], TS)
    ctl = make_controller(v['timing_controller'], TS)
    cmd, lift, laser, b_hat, preview, o, c = 0.0, 0.0, 0.0, math.nan, None, None, None
    rows = []
    for k in range(n):
        t = k * TS
        p = emu.update(t, TS, cmd if k else None)
        oo = d_open.update(t, TS, lift, cmd > 6.0)
        cc = d_close.update(t, TS, lift, cmd > 6.0)
        ii = ident.update(t, TS, laser, cmd > 6.0)
        ee = ecu.update(t, TS, scenario.rpm)
        uu = ctl.update(t, TS, preview, o, c, b_hat)
        rows.append((k, p, oo, cc, ii, ee, uu))
        cmd, lift, laser, b_hat, preview, o, c = uu.command_v, p.lift_m, p.laser_m, ii.b_hat, \
            ee, oo, cc
    return rows


@pytest.mark.parametrize('controller', ['paper-sensorless', 'improved', 'paper-identified'])
def test_the_loop_over_the_wiring_is_the_loop_written_by_hand(controller):
    sc = Scenario(oil_temp_c=-3.0, cycles=4, controller=controller)
    bench = Bench(sc)
    n = bench.total_samples()
    bench.run()
    ref = _by_hand(sc, n)
    assert len(bench._rows) == n
    bad = [k for k, (a, b) in enumerate(zip(bench._rows, ref)) if not _same(a, b)]
    assert not bad, f'sample {bad[0]}: {bench._rows[bad[0]]} != {ref[bad[0]]}'  # tolerance 0
    cmds = [r[6].command_v for r in ref]
    assert cmds.count(12.0) > 4 * 5  # pulses were issued (not a trivial run)


def test_a_sample_at_a_time_is_the_whole_run():
    sc = Scenario(oil_temp_c=10.0, cycles=2, controller='improved')
    whole = Bench(sc).run()
    one = Bench(sc)
    records = [one.step() for _ in range(whole.k)]
    assert _same(tuple(tuple(r.values()) for r in records),
                 tuple(tuple(r.values()) for r in whole.trace))
    assert _same(tuple(tuple(r.values()) for r in one.cycles()),
                 tuple(tuple(r.values()) for r in whole.cycles()))


def test_the_registry_has_a_step_per_block_with_the_wiring_s_wires():
    assert set(STEP_TYPES) == set(BLOCKS)
    for block, cls in STEP_TYPES.items():
        step = make_step(block, {}, TS)
        assert set(step.inputs) <= set(inputs_of(block))
        assert set(step.outputs) == set(outputs_of(block))
        assert set(step.defaults) == set(step.inputs)
    with pytest.raises(ValueError, match='not allowed'):
        make_step('no_such_block')


def test_a_lost_input_puts_each_block_in_its_safe_state():
    out = {}
    # detector: contact held, no event, no measurement while its lift is lost
    det = CloseDetectorStep({}, TS)
    first = det.step(0, 0.0, TS, {'valve_state': 0.0, 'servo_command': 0.0}, out)
    assert first.contact is True and out['close_detector_state'] is first
    held = det.step(1, TS, TS, {'valve_state': LOST, 'servo_command': 12.0}, out)
    assert held == first._replace(event=False)
    # ... and with nothing to hold, it runs on its default (lift 0: seated)
    fresh = OpenDetectorStep({}, TS).step(0, 0.0, TS, {'valve_state': LOST,
                                                       'servo_command': 0.0}, out)
    assert fresh.contact is False and fresh.count == 0
    # identifier: b_hat held, no adaptation
    ident = DampingIdentifierStep({}, TS)
    a = ident.step(0, 0.0, TS, {'laser_lift': 0.0, 'servo_command': 0.0}, out)
    b = ident.step(1, TS, TS, {'laser_lift': 0.0, 'servo_command': LOST}, out)
    assert b.b_hat == a.b_hat == out['b_hat'] and b.adapting is False
    # plant: a lost command de-energises the servo valve (the command it integrated: 0 V)
    plant = PlantEmulatorStep({}, TS)
    plant.faults = FaultSet([], 'plant_emulator', TS)  # none held (kept: the command applied)
    plant.step(0, 0.0, TS, {'servo_command': 12.0}, out)
    rec = plant.step(1, TS, TS, {'servo_command': LOST}, out)
    assert rec.command_lost is True and plant.applied == 0.0
    assert out['valve_state'] == rec.lift_m == 0.0
    # controller: a lost schedule is no schedule (0 V), a lost b_hat is unknown
    ctl = TimingControllerStep({'mode': 'open-loop'}, TS)
    rec = ctl.step(0, 0.0, TS, {'ecu_desired': LOST, 'open_detector_state': LOST,
                                'close_detector_state': LOST, 'b_hat': LOST,
                                'laser_lift': 0.0}, out)
    assert rec.command_v == 0.0 and out['servo_command'] == 0.0
    assert out['controller_status'] is rec


def test_the_plant_is_de_energised_before_its_first_command():
    assert PlantEmulatorStep.defaults['servo_command'] is None
    bench = Bench(Scenario(cycles=1))
    bench.step()
    assert bench._rows[0][1].command_lost is True  # the default: no command yet
    bench.step()
    assert bench._rows[1][1].command_lost is False  # the controller's command of sample 0


class FixedAdvanceStep(BlockStep):
    """A user's timing controller: every desired edge advanced by a fixed number of samples."""

    block = 'timing_controller'
    inputs = ('ecu_desired',)
    outputs = ('servo_command', 'controller_status')
    defaults = {'ecu_desired': None}
    ADVANCE = 3

    def step(self, k, t, period, inputs, outputs):
        ecu = inputs['ecu_desired']
        a = self.ADVANCE
        on = ecu is not None and ecu is not LOST and \
            ecu.desired_open_cmd_sample - a <= k < ecu.desired_close_cmd_sample - a
        v = 12.0 if on else 0.0
        rec = ControllerOutput(v, on, 0, a, a, a * period, a * period, math.nan, math.nan,
                               math.nan, math.nan, False, False, False, False, '', '')
        outputs['servo_command'] = v
        outputs['controller_status'] = rec
        return rec


def test_a_user_step_takes_the_controller_s_place_in_the_offline_loop():
    sc = Scenario(oil_temp_c=40.0, cycles=5, controller='open-loop')
    own = Bench(sc, steps={'timing_controller': FixedAdvanceStep}).run()
    ref = Bench(sc).run()
    assert isinstance(own.steps['timing_controller'], FixedAdvanceStep)
    rows, base = own.cycles(), ref.cycles()
    assert len(rows) == len(base) == 5
    a = FixedAdvanceStep.ADVANCE * TS
    for r, b in zip(rows, base):
        # the planted advance: the issued edges are the open-loop ones, a samples earlier
        assert r['command_open_s'] == pytest.approx(b['command_open_s'] - a, abs=1e-12)
        assert r['command_close_s'] == pytest.approx(b['command_close_s'] - a, abs=1e-12)
        # the valve at constant oil temperature: its events move by a as well (to 1 us)
        assert r['opening_event_s'] == pytest.approx(b['opening_event_s'] - a, abs=1e-6)
        assert r['closing_event_s'] == pytest.approx(b['closing_event_s'] - a, abs=1e-6)
        assert r['opening_error_ms'] == pytest.approx(b['opening_error_ms'] - 3.0, abs=1e-3)


def test_a_user_step_must_declare_wires_of_its_block():
    class Wrong(FixedAdvanceStep):
        inputs = ('valve_state',)
        defaults = {'valve_state': 0.0}
    with pytest.raises(ValueError, match='valve_state not an input of timing_controller'):
        Bench(Scenario(cycles=1), steps={'timing_controller': Wrong})
    with pytest.raises(ValueError, match='not a block'):
        Bench(Scenario(cycles=1), steps={'controller': FixedAdvanceStep})


def test_a_crashed_step_restarts_from_its_initial_state():
    from ceva_ros.core.faults import make_fault
    crash = make_fault('crash', 'timing_controller', start_s=0.3, duration_s=0.1)
    b = Bench(Scenario(oil_temp_c=-3.0, cycles=6, controller='paper-sensorless'),
              faults=[crash]).run()
    ctl = [r[6] for r in b._rows]
    a, z = crash.start_sample(TS), crash.end_sample(TS)
    assert ctl[a - 1].k == 3                                  # settled before the crash
    assert all(c.command_v == 0.0 and c.reason == ctl[a].reason for c in ctl[a:z])
    assert ctl[a].k == 3 and ctl[z].k == 0                    # K held while down, 0 after
    assert ctl[-1].k == 3                                     # and learnt again


def test_the_node_shell_writes_each_channel_at_its_place():
    from ceva_ros.ros import topics
    from ceva_ros.ros.stepnode import channel_writer

    class Out:
        layout = topics.VALVE_STATE
        position = [0.0] * len(topics.VALVE_STATE.joints)
        velocity = [0.0] * len(topics.VALVE_STATE.joints)
        effort = [0.0] * len(topics.VALVE_STATE.joints)
    names = ('oil_temp_c', 'velocity', 'lift', 'force', 'p2')
    write = channel_writer(Out, names)
    write((40.0, 0.5, 7e-3, 100.0, 2e6))
    for name, value in zip(names, (40.0, 0.5, 7e-3, 100.0, 2e6)):
        ch = topics.VALVE_STATE.channel(name)
        assert getattr(Out, ch.field)[ch.index] == value
    assert Out.position[topics.VALVE_STATE.index('p1')] == 0.0  # untouched
    # every channel, the arrays in their order (the plant node's): one slice per array
    from ceva_ros.nodes.plant_emulator import STATE_CHANNELS
    write = channel_writer(Out, STATE_CHANNELS)
    planted = tuple(float(i + 1) for i in range(len(STATE_CHANNELS)))
    write(planted)
    for name, value in zip(STATE_CHANNELS, planted):
        ch = topics.VALVE_STATE.channel(name)
        assert getattr(Out, ch.field)[ch.index] == value
    assert set(STATE_CHANNELS) == set(topics.VALVE_STATE.channels)
