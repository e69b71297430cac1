"""
The runtime of the node graph against an independent loop over the pure cores.

Checks that (a) every sample of a process group equals a loop over the cores wired with the
architecture's one-sample delays (tick k uses exactly the outputs of sample k - 1), in lockstep
and in real time through the real clock path (the wall-clock sample clock's spin loop), (b)
two runs are identical, (c) two valves in two namespaces do not cross-talk, (d) the sample
clock catches up late samples or skips and counts them, and keeps serving the executor.
Private Context, one EventsExecutor, bounded waits only.
"""

import math

from ceva_ros.core.controller import ControllerConfig, TimingController
from ceva_ros.core.ecu import EcuConfig, EcuTimingGenerator
from ceva_ros.core.identifier import DampingIdentifier, IdentifierConfig
from ceva_ros.core.plant import CevaPlant, PlantParams
from ceva_ros.core.sensors import (
    DetectorConfig, EventDetector, is_command_on, LaserConfig, LaserSensor)
from ceva_ros.nodes.group import build_group
from ceva_ros.nodes.registry import NODES
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

TS = 1e-3
SAMPLES = 450


def reference(samples, oil_temp_c, mode):
    """Run the bench loop over the cores: each block at k sees the outputs of k - 1."""
    ecu = EcuTimingGenerator(EcuConfig(sample_time_s=TS))
    ctrl = TimingController(ControllerConfig(mode=mode, sample_time_s=TS,
                                             lead_samples=ecu.config.lead_samples))
    plant = CevaPlant(PlantParams(), oil_temp_c=oil_temp_c)
    laser = LaserSensor(LaserConfig())
    d_open = EventDetector(DetectorConfig(kind='open'))
    d_close = EventDetector(DetectorConfig(kind='close'))
    ident = DampingIdentifier(IdentifierConfig())
    prev = {'ecu': None, 'open': None, 'close': None, 'b_hat': math.nan, 'cmd': 0.0,
            'lift': 0.0, 'laser': 0.0}
    rows = []
    for k in range(samples):
        t = k * TS
        e = ecu.update(t, TS)
        c = ctrl.update(t, TS, prev['ecu'], prev['open'], prev['close'], prev['b_hat'])
        lift = 0.0 if k == 0 else plant.update(t - TS, TS, prev['cmd']).lift_m
        meas = laser.update(t, TS, lift)
        on = is_command_on(prev['cmd'])
        do = d_open.update(t, TS, prev['lift'], on)
        dc = d_close.update(t, TS, prev['lift'], on)
        b = ident.update(t, TS, prev['laser'], on).b_hat
        prev = {'ecu': e, 'open': do, 'close': dc, 'b_hat': b, 'cmd': c.command_v,
                'lift': lift, 'laser': meas}
        rows.append((c.command_v, lift, b, float(c.k)))
    return rows


class Recorder:
    """Records command, lift, b_hat and K of one group from its bus, by sample index."""

    def __init__(self, group, namespace):
        self.data = {}
        for key, name in (('servo_command', 'command_v'), ('valve_state', 'lift'),
                          ('b_hat', 'b_hat'), ('controller_status', 'K')):
            t = topics.topic(key)
            layout = t.layout
            store = self.data.setdefault(key, {})
            resolved = f'{namespace.rstrip("/")}/{t.name}'
            group.bus.subscribe(resolved, lambda k, s, v, store=store, layout=layout, name=name:
                                store.__setitem__(k, layout.get(s, name)))

    def rows(self, k0, n):
        d = self.data
        return [(d['servo_command'][k], d['valve_state'][k], d['b_hat'][k],
                 d['controller_status'][k]) for k in range(k0, k0 + n)]

    def rows_until_missing(self, k0, n):
        """Return the rows of samples ``k0, k0 + 1, ...`` up to the first one not recorded."""
        k = k0
        while k < k0 + n and all(k in store for store in self.data.values()):
            k += 1
        return self.rows(k0, k - k0)


def valve_params(temp, mode, lockstep):
    return {'*': {'lockstep': lockstep, 'start_at_s': -1.0},
            'plant_emulator': {'oil_temp_c': temp}, 'timing_controller': {'mode': mode}}


def run_lockstep(context, valves, samples=SAMPLES):
    """Run each valve (namespace -> (oil_temp_c, mode)) as one lockstep group; rows by ns."""
    ex = EventsExecutor(context=context)
    groups, recorders = {}, {}
    try:
        for ns, (temp, mode) in valves.items():
            g = build_group(context, NODES, ns, valve_params(temp, mode, True))
            g.start()
            groups[ns], recorders[ns] = g, Recorder(g, ns)
            for n in g.nodes:
                ex.add_node(n)
        for g in groups.values():
            g.clock.extend(samples)
            g.set_start(0.0)
        assert spin_until(ex, lambda: all(g.clock.done for g in groups.values()), 120.0)
        for g in groups.values():
            for n in g.nodes:
                assert n.ticks == samples and n.refused_total() == 0, n.fqn
                assert not n.faults.active and n.tick_errors == 0, n.fqn
        return {ns: recorders[ns].rows(0, samples) for ns in valves}
    finally:
        ex.shutdown(timeout_sec=1.0)
        for g in groups.values():
            for n in g.nodes:
                n.destroy_node()


def test_lockstep_group_equals_core_loop_and_repeats(context):
    ref = reference(SAMPLES, -3.0, 'paper-sensorless')
    first = run_lockstep(context, {'/v': (-3.0, 'paper-sensorless')})['/v']
    assert first == ref  # exact, sample by sample
    assert any(r[0] > 0 for r in ref) and max(r[1] for r in ref) > 6e-3  # the valve moved
    assert max(r[3] for r in ref) > 0  # the controller advanced the command (K > 0)
    second = run_lockstep(context, {'/v2': (-3.0, 'paper-sensorless')})['/v2']
    assert second == first


def test_two_valves_in_two_namespaces_do_not_cross_talk(context):
    valves = {'/cyl1/intake': (40.0, 'open-loop'), '/cyl1/exhaust': (-3.0, 'paper-sensorless')}
    rows = run_lockstep(context, valves)
    for ns, (temp, mode) in valves.items():
        assert rows[ns] == reference(SAMPLES, temp, mode), ns
    assert rows['/cyl1/intake'] != rows['/cyl1/exhaust']


#: Real time: the group runs this many samples (10 engine cycles at 1000 rpm and the ECU's
#: 20 ms offset), and every one before the first skipped sample must equal the core loop.
REALTIME_SAMPLES = 20 + 10 * 120 + 30


def test_realtime_group_through_the_wall_clock_equals_core_loop(context):
    """
    The real-time sample clock's spin loop drives the group: same rows as the core loop.

    Deliveries after every node's tick give every node its inputs of sample k - 1 by
    construction, so a real-time run computes what the core loop computes, sample by sample,
    up to its first skipped sample (a stall of the machine longer than the catch-up: from
    there on the plant has lost time). A stall of up to 100 samples is caught up, and the run
    must reach ``REALTIME_SAMPLES`` without a skipped sample.
    """
    ex = EventsExecutor(context=context)
    params = valve_params(-3.0, 'paper-sensorless', False)
    params['*']['max_catch_up_samples'] = 100
    group = build_group(context, NODES, '/rt', params)
    try:
        group.start()
        rec = Recorder(group, '/rt')
        for n in group.nodes:
            ex.add_node(n)
        clock = group.clock
        assert clock.drives_executor and clock.held
        group.set_start(0.0)
        assert clock.spin(ex, lambda: clock.ticks >= REALTIME_SAMPLES, timeout_s=60.0)
        rows = rec.rows_until_missing(clock.k0, REALTIME_SAMPLES)
        assert rows == reference(len(rows), -3.0, 'paper-sensorless')
        assert len(rows) == REALTIME_SAMPLES, (
            f'{clock.skipped} samples skipped, the first at sample {len(rows)}: this machine '
            f'did not hold real time')
        assert all(n.k_origin == clock.k0 for n in group.nodes)
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in group.nodes:
            n.destroy_node()


def test_lockstep_stalls_on_a_missing_input_and_says_which(context):
    """A group whose cross-process input never arrives runs its first sample, then waits."""
    ex = EventsExecutor(context=context)
    group = build_group(context, ('plant_emulator',), '/st', {'*': {'lockstep': True}})
    try:
        group.start()
        for n in group.nodes:
            ex.add_node(n)
        group.clock.extend(10)
        spin_until(ex, lambda: False, 0.3)
        assert group.clock.ticks == 1 and group.clock.k_next == 1
        assert group.waiting_for() == ['servo/command from timing_controller']
        status = {kv.key: kv.value for kv in group.host.diagnostic_status().values}
        assert status['lockstep_waiting_for'] == 'servo/command from timing_controller'
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in group.nodes:
            n.destroy_node()


def _ecu_group(context, **params):
    overrides = {'*': dict(params)}
    group = build_group(context, ('ecu_timing_generator',), '/fake', overrides)
    group.start()
    return group


@pytest.mark.parametrize('catch_up, skipped', [(5, 0), (0, 3)])
def test_clock_spin_catches_up_a_late_sample_or_skips_it(context, catch_up, skipped):
    """
    The real-time spin loop on a fake wall clock: one tick takes 3.5 ms.

    With ``max_catch_up_samples`` 5 the three samples it overran run late, back to back (no
    sample lost); with 0 they are skipped and counted. The timer is back on afterwards.
    """
    fake = [10 ** 15]

    def now():
        fake[0] += 50_000  # every reading of the clock moves it on by 50 us
        return fake[0]

    ex = EventsExecutor(context=context)
    group = _ecu_group(context, max_catch_up_samples=catch_up, spin_margin_s=1e-3)
    try:
        ks = []

        def run_sample(k, steady_ns):
            ks.append(k)
            if len(ks) == 10:
                fake[0] += 3_500_000  # a long tick
        group.run_sample = run_sample
        clock = group.clock
        clock._now_ns = now  # never sleeps either: a 1 ms margin, the clock is fake
        ex.add_node(group.host)
        assert clock.spin(ex, lambda: len(ks) >= 30, timeout_s=10.0)
        assert all(b > a for a, b in zip(ks, ks[1:]))  # in order, each sample once
        gaps = sum(b - a - 1 for a, b in zip(ks, ks[1:]))
        assert gaps == skipped and clock.skipped == skipped
        assert not clock._timer.is_canceled()
    finally:
        ex.shutdown(timeout_sec=1.0)
        group.host.destroy_node()


def test_clock_spin_serves_the_executor_when_ticks_leave_no_time(context):
    """Ticks of 1.5 ms, a 1 ms spin margin: no sample leaves time to wait, timers still fire."""
    import time as _time
    ex = EventsExecutor(context=context)
    group = _ecu_group(context, spin_margin_s=1e-3)
    other = Node('other', context=context)
    try:
        ticks = []

        def run_sample(k, steady_ns):
            ticks.append(k)
            end = _time.monotonic_ns() + 1_500_000
            while _time.monotonic_ns() < end:
                pass
        group.run_sample = run_sample
        fired = []
        other.create_timer(0.02, lambda: fired.append(1))
        ex.add_node(group.host)
        ex.add_node(other)
        assert group.clock.spin(ex, lambda: len(fired) >= 5, timeout_s=10.0)
        assert ticks
    finally:
        ex.shutdown(timeout_sec=1.0)
        group.host.destroy_node()
        other.destroy_node()


def test_held_group_waits_for_start_at_and_starts_on_that_sample(context):
    """``start_at_s`` set at run time: the first sample is the grid point at or after it."""
    import time as _time
    ex = EventsExecutor(context=context)
    group = _ecu_group(context, start_at_s=-1.0)
    try:
        ex.add_node(group.host)
        clock = group.clock
        assert not clock.spin(ex, lambda: clock.ticks > 0, timeout_s=0.2)  # held
        start = _time.time() + 0.1
        r = group.host.set_parameters([Parameter('start_at_s', value=start)])[0]
        assert r.successful
        assert clock.spin(ex, lambda: clock.ticks >= 5, timeout_s=5.0)
        assert clock.k0 == math.ceil(round(start * 1e9) / 1e6)
    finally:
        ex.shutdown(timeout_sec=1.0)
        group.host.destroy_node()
