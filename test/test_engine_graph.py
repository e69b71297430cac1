"""
The engine on the node graph: its two sides, one message per signal for every valve.

References: the offline engine (:class:`ceva_ros.core.engine_bench.EngineBench`), whose report
a lockstep run must give exactly, valve by valve and change by change (in one process and
on two); the wire encodings read back through the codec; and the servo valve's safe state: a
hardware side whose commands stop must seat every valve.
"""

import contextlib
import json
import math
import os
import subprocess
import sys
import time

from ceva_ros.core.engine_bench import EngineBench, parse_change
from ceva_ros.core.engine_sides import EngineSide, merge_rows
from ceva_ros.core.scenario import Scenario
from ceva_ros.core.sensors import DetectorOutput
from ceva_ros.nodes.engine import build_engine, build_engine_group
from ceva_ros.ros import topics
from ceva_ros.ros.codec import InputRefused, JointCodec
from ceva_ros.ros.signals import (engine_detector_arrays, parse_engine_command,
                                  parse_engine_detectors, parse_engine_lift)
from ceva_ros.ros.timesource import spin_until
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

CHANGES = 'deactivate 2@0.15; timing intake=340:600@0.1'
VALUES = {'engine': '2x2', 'engine_config': '', 'oil_temp_c': 20.0, 'oil_ramp_to_c': 0.0,
          'oil_ramp_s': 0.0, 'rpm': 1000.0, 'cycles': 4, 'controller': 'improved',
          'changes': CHANGES}


def _json(report):
    return json.dumps({k: report[k] for k in ('valves', 'engine')}, sort_keys=True, default=str)


def _offline():
    return build_engine(VALUES).run().report(1)


def test_the_two_sides_wired_by_valve_give_the_offline_engine():
    sc = Scenario(oil_temp_c=20.0, rpm=1000.0, cycles=4, controller='improved')
    changes = [parse_change('deactivate', '2@0.15'), parse_change('timing', 'intake=340:600@0.1')]
    hw = EngineSide(EngineBench(sc, '2x2', changes=changes), 'engine_hardware')
    ctl = EngineSide(EngineBench(sc, '2x2', changes=changes), 'engine_controller')
    assert hw.takes == ctl.gives == ('servo_command',)
    assert ctl.takes == hw.gives == ('laser_lift', 'open_detector_state', 'close_detector_state')
    to_hw, to_ctl = {'servo_command': None}, dict.fromkeys(ctl.takes)
    for k in range(ctl.engine.total_samples()):
        from_hw, from_ctl = hw.step(k, to_hw), ctl.step(k, to_ctl)
        to_hw, to_ctl = from_ctl, from_hw
        assert len(from_hw['laser_lift']) == 4
    joined = EngineBench(sc, '2x2', changes=changes)
    assert merge_rows(joined, hw.rows, ctl.rows) == {'engine_hardware': 0,
                                                     'engine_controller': 0}
    joined.applied = ctl.engine.applied
    offline = EngineBench(sc, '2x2', changes=changes).run()
    assert _json(joined.report(1)) == _json(offline.report(1))
    assert len(offline.report(1)['valves']['cyl2_intake1']['cycles']) < 4  # (deactivated)


def test_merged_rows_hold_a_skipped_sample_and_count_it():
    sc = Scenario(oil_temp_c=20.0, rpm=3000.0, cycles=1, controller='improved')
    hw = EngineSide(EngineBench(sc, '1x1'), 'engine_hardware')
    ctl = EngineSide(EngineBench(sc, '1x1'), 'engine_controller')
    to_hw, to_ctl = {'servo_command': None}, dict.fromkeys(ctl.takes)
    for k in range(20):
        from_hw = hw.step(k, to_hw)
        if k != 7:  # (the controller skips sample 7, as a late real-time tick does)
            to_hw = ctl.step(k, to_ctl)
        to_ctl = from_hw
    joined = EngineBench(sc, '1x1')
    assert merge_rows(joined, hw.rows, ctl.rows) == {'engine_hardware': 0,
                                                     'engine_controller': 1}
    rows = joined.benches['cyl1_intake1']._rows
    assert [r[0] for r in rows] == list(range(20))
    assert rows[7][4:] == rows[6][4:] and rows[7][1:4] == tuple(hw.rows[0][7][1:])


def test_engine_wires_read_back_through_the_codec():
    names = ['cyl1_intake1', 'cyl1_exhaust1']
    made = topics.engine_topics(names)
    det = made['engine_open_detector_state']
    assert det.channels == ('cyl1_intake1', 'cyl1_exhaust1', 'cyl1_intake1/missed',
                            'cyl1_exhaust1/missed')
    outs = (DetectorOutput(True, True, 6.5e-3, 3, 1), DetectorOutput(False, False, math.nan, 0, 0))
    codec = JointCodec(det.channels, det.layout.fields)
    pos, vel, eff = engine_detector_arrays(outs)
    back = parse_engine_detectors(codec.unpack(codec.pack(5, 0, tuple(pos), tuple(vel),
                                                          tuple(eff))))
    assert back[0] == DetectorOutput(True, False, 6.5e-3, 3, 1)  # (the event flag stays home)
    assert back[1].count == 0 and math.isnan(back[1].elapsed_s)
    cmd = made['engine_servo_command']
    assert cmd.layout.fields == ('effort',) and cmd.channels == tuple(names)
    codec = JointCodec(cmd.channels, cmd.layout.fields)
    assert parse_engine_command(codec.unpack(codec.pack(0, 0, (), (), (12.0, 0.0)))) == (12.0, 0.0)
    with pytest.raises(InputRefused, match='servo command out of range'):
        parse_engine_command(codec.unpack(codec.pack(0, 0, (), (), (12.5, 0.0))))
    assert math.isnan(parse_engine_lift((0, 0, (1e-3, math.nan), (), ()))[1])
    with pytest.raises(InputRefused, match='lift out of range'):
        parse_engine_lift((0, 0, (1e-3, 0.2), (), ()))


def _overrides(values):
    return [Parameter(k, value=v) for k, v in values.items()]


@contextlib.contextmanager
def _lockstep_group(context, values):
    """Yield (executor, group) of both engine nodes in one lockstep group, released."""
    ex = EventsExecutor(context=context)
    group = build_engine_group(context, parameter_overrides=_overrides(values))
    try:
        group.start()
        for node in group.nodes:
            ex.add_node(node)
        group.set_start(0.0)
        yield ex, group
    finally:
        ex.shutdown(timeout_sec=1.0)
        for node in group.nodes:
            node.destroy_node()


def _joined_report(hw, ctl, values):
    """Return the engine report of what the two nodes ran (their records joined)."""
    joined = build_engine(values)
    merge_rows(joined, hw.side.rows, ctl.side.rows)
    joined.applied = ctl.engine.applied
    return joined.report(1)


def test_both_sides_in_one_lockstep_group_give_the_offline_engine(context, tmp_path):
    values = dict(VALUES, lockstep=True, record_dir=str(tmp_path))
    values['samples'] = n = build_engine(VALUES).total_samples()
    with _lockstep_group(context, values) as (ex, group):
        assert spin_until(ex, lambda: group.clock.done, 60.0)
        hw, ctl = group.nodes
        for node in group.nodes:
            assert node.ticks == n and node.refused_total() == 0 and not node.faults.active
        assert all(inp.local for inp in ctl.inputs.values())  # (in-process: the group's bus)
        assert _json(_joined_report(hw, ctl, VALUES)) == _json(_offline())
        assert (tmp_path / 'engine_hardware.rows.pickle').exists()


def _run(tmp_path, *argv):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = tmp_path / 'report.json'
    p = subprocess.run([sys.executable, '-m', 'ceva_ros.cli', 'run', '--engine', '2x2',
                        '--cycles', '4', '--controller', 'improved', '--oil-temp', '20',
                        '--deactivate', '2@0.15', '--timing', 'intake=340:600@0.1',
                        '--report', str(out), *argv],
                       env=env, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(out.read_text()), p.stderr


def test_the_engine_on_two_processes_in_lockstep_gives_the_offline_engine(tmp_path, capsys):
    """And its bag: one message per signal and sample, every valve; one valve selected."""
    from ceva_ros import cli
    bag = tmp_path / 'bag'
    report, err = _run(tmp_path, '--mode', 'lockstep', '--groups', 'bench', '--record', str(bag))
    offline = _offline()
    assert _json(report) == _json(offline)
    g = report['graph']
    assert g['processes'] == ['engine_hardware', 'engine_controller']
    assert g['skipped_samples'] == 0 and g['late_samples'] == 0
    assert 'graph: lockstep, bench' in err
    n = g['samples']
    assert report['bag']['by_topic'] == {f'/ceva/engine/{t}': n for t in (
        'servo/command', 'laser/lift', 'open_detector/state', 'close_detector/state',
        'controller/status')}
    # one valve of it: its command rises where the offline engine's pulses were issued
    assert cli.main(['export', str(bag), '--csv', str(tmp_path / 'csv'), '--valve',
                     'cyl2_intake1', '--quiet']) == 0
    import csv
    with open(tmp_path / 'csv' / 'ceva__engine__servo__command.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n and {r['name[0]'] for r in rows} == {'cyl2_intake1'}
    on = [float(r['effort[0]']) > 6.0 for r in rows]
    rises = [i for i in range(1, n) if on[i] and not on[i - 1]]
    issued = [round(c['command_open_s'] * 1000)
              for c in offline['valves']['cyl2_intake1']['cycles']]
    assert rises[:len(issued)] == issued and issued
    assert int(rows[5]['header.stamp.nanosec']) == 5_000_000  # (lockstep: the sample time)
    assert cli.main(['plot', str(bag), '--out', str(tmp_path / 'v.png'), '--valve',
                     'cyl2_intake1']) == 0
    assert (tmp_path / 'v.png').stat().st_size > 10_000
    capsys.readouterr()
    assert cli.main(['plot', str(bag), '--out', str(tmp_path / 'w.png'), '--valve',
                     'cyl9_intake1']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no joint 'cyl9_intake1'" in err[0]
    assert cli.main(['export', str(bag), '--csv', str(tmp_path / 'c2'), '--valve', 'nope',
                     '--quiet']) == 1


def test_one_valve_of_an_engine_signal_is_selected_by_name():
    from ceva_ros.recording.msgconv import select_joints
    msg = {'header': {}, 'name': ['cyl1_intake1', 'cyl2_intake1', 'cyl1_intake1/missed',
                                  'cyl2_intake1/missed'],
           'position': [1.0, 0.0, 3.0, 4.0], 'velocity': [0.5, 0.6, 0.0, 0.0], 'effort': []}
    got = select_joints(msg, 'cyl2_intake1')
    assert got['name'] == ['cyl2_intake1', 'cyl2_intake1/missed']
    assert got['position'] == [0.0, 4.0] and got['velocity'] == [0.6, 0.0]
    assert got['effort'] == []
    with pytest.raises(KeyError, match='joints: cyl1_intake1, cyl2_intake1'):
        select_joints(msg, 'cyl3_intake1')
    with pytest.raises(KeyError, match='not a sensor_msgs/JointState'):
        select_joints({'data': 1}, 'cyl1_intake1')


def test_the_engine_in_real_time_on_one_sample_clock_gives_the_offline_cycles(tmp_path):
    """One process, one sample clock: unless the machine skipped samples, exactly offline."""
    report, err = _run(tmp_path, '--mode', 'realtime', '--groups', 'one')
    offline = _offline()
    g = report['graph']
    assert g['mode'] == 'realtime' and g['late_samples'] == 0  # (no cross-process input)
    if g['skipped_samples'] == 0:
        assert _json(report) == _json(offline)
        return
    # a stall of the machine skipped samples (the first ones, mostly: a process that slept
    # until its start): the valves lost that time and maybe a pulse, the others go on
    for name, valve in offline['valves'].items():
        got = report['valves'][name]['cycles']
        assert len(got) >= len(valve['cycles']) - 1, name
        for a in got:
            b = min(valve['cycles'], key=lambda c: abs(c['command_open_s'] - a['command_open_s']))
            if abs(b['command_open_s'] - a['command_open_s']) < 5e-3 and b['cycle'] > 0:
                assert abs(a['opening_error_ms'] - b['opening_error_ms']) < 2.5, name


@contextlib.contextmanager
def _hardware_with_commander(context, values, volts, period_s=1e-3):
    """
    Yield (executor, group, hardware node, sending flag) of a real-time test, released.

    The engine's hardware side alone, and a plain rclpy node that publishes
    ``engine/servo/command`` at ``volts`` for every valve while ``sending[0]``, each message
    stamped with the sample the wall clock is in (once per sample).
    """
    import rclpy
    from sensor_msgs.msg import JointState
    ex = EventsExecutor(context=context)
    group = build_engine_group(context, ('engine_hardware',),
                               parameter_overrides=_overrides(values))
    sender = rclpy.create_node('commander', context=context)
    t = topics.topic('engine_servo_command')
    pub = sender.create_publisher(JointState, t.name, topics.SIGNAL_PUB_QOS)
    sending, sent = [True], set()

    def send():
        k = time.time_ns() // 1_000_000
        if sending[0] and k not in sent:
            sent.add(k)
            msg = JointState(name=list(t.channels), effort=[volts] * len(t.channels))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                    1_000_000_000)
            pub.publish(msg)
    sender.create_timer(period_s, send)
    hw = group.nodes[0]
    try:
        group.start()
        ex.add_node(hw)
        ex.add_node(sender)
        group.set_start(0.0)
        yield ex, group, hw, sending
    finally:
        ex.shutdown(timeout_sec=1.0)
        hw.destroy_node()
        sender.destroy_node()


def test_a_hardware_side_whose_commands_stop_seats_every_valve(context):
    """Real time: 12 V from a plain publisher opens both valves; when it stops, both seat."""
    values = dict(VALUES, engine='1x2', cycles=200, changes='')
    with _hardware_with_commander(context, values, 12.0) as (ex, group, hw, sending):
        def last():
            return [rows[-1][1] for rows in hw.side.rows] if hw.side.rows[0] else []
        clock = group.clock
        assert clock.spin(ex, lambda: last() and min(o.lift_m for o in last()) > 6e-3,
                          timeout_s=20.0), 'the valves did not open on 12 V'
        assert 'engine_servo_command_lost' not in hw.faults.active
        sending[0] = False
        assert clock.spin(ex, lambda: 'engine_servo_command_lost' in hw.faults.active and
                          all(o.seated for o in last()), timeout_s=10.0), \
            'a valve stayed open after its commands stopped'
        assert all(o.lift_m < 1e-4 for o in last())


@pytest.mark.parametrize('lead_s', [0.0, 8e-4])
def test_lead_runs_a_sample_ahead_once_its_inputs_are_in(context, lead_s):
    """``lead_s``: sample k runs before k Ts when the command of k - 1 is in; 0: never early."""
    values = dict(VALUES, engine='1x1', cycles=200, changes='', lead_s=lead_s)
    with _hardware_with_commander(context, values, 0.0, 2e-4) as (ex, group, hw, _):
        early = []
        run_sample = group.run_sample

        def timed(k, steady_ns):
            early.append(k * 1_000_000 - time.time_ns())
            run_sample(k, steady_ns)
        group.run_sample = timed
        clock = group.clock
        assert clock.spin(ex, lambda: clock.ticks >= 400, timeout_s=30.0)
        early = sorted(early[100:])
        median = early[len(early) // 2]
        if lead_s:
            assert median > 100_000, f'median {median} ns ahead: not run ahead'
            assert early[-1] <= lead_s * 1e9 + 50_000  # (never more than lead_s ahead)
        else:
            assert early[-1] <= 20_000, f'{early[-1]} ns ahead without lead_s'


def test_a_run_time_change_applies_from_the_next_sample_or_is_refused(context):
    """``change`` on the running controller: as the offline engine with that change then."""
    n = build_engine(dict(VALUES, changes='')).total_samples()
    values = dict(VALUES, changes='', lockstep=True, samples=200)
    with _lockstep_group(context, values) as (ex, group):
        hw, ctl = group.nodes
        assert spin_until(ex, lambda: group.clock.done, 30.0)  # (samples 0..199)
        refused = ctl.set_parameters([Parameter('change', value='deactivate 3')])[0]
        assert not refused.successful and 'cylinders 1..2' in refused.reason
        refused = hw.set_parameters([Parameter('change', value='deactivate 2')])[0]
        assert not refused.successful and 'engine_controller' in refused.reason
        assert ctl.engine.applied == []  # (nothing changed)
        assert ctl.set_parameters([Parameter('change', value='deactivate 2')])[0].successful
        group.clock.extend(n - 200)
        assert spin_until(ex, lambda: group.clock.done, 60.0)
        (applied,) = ctl.engine.applied
        assert applied['time_s'] == 0.2 and applied['kind'] == 'deactivate'  # (sample 200)
        got = _joined_report(hw, ctl, dict(VALUES, changes=''))
        offline = build_engine(dict(VALUES, changes=f'deactivate 2@{applied["time_s"]!r}'))
        assert _json(got) == _json(offline.run().report(1))
        plain = build_engine(dict(VALUES, changes='')).run().report(1)
        assert len(got['valves']['cyl2_intake1']['cycles']) < \
            len(plain['valves']['cyl2_intake1']['cycles'])  # (the change did something)
        assert ctl.side.rows[0][n - 1][0] == n - 1
