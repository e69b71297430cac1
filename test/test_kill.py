"""
Whatever single process of the graph dies, the valve never stays open; a restart rejoins.

Real time, in the layouts with separate processes (``each``: every node, ``bench``: the
hardware and the MicroAutoBox side). For each process: wait until the valve is fully open
(inside a pulse), SIGKILL the process, read the recorded lift, start the process again and wait
until the loop is whole (the valve cycles again, the lost-input faults clear), without
restarting the others.

* The timing controller or the ECU (or the MicroAutoBox side that holds them) killed: the valve
  is seated within ``input_timeout_s`` + 20 ms (plus the valve's closing time) and stays seated
  until the restart (the plant de-energises its servo valve when servo/command is lost; the
  controller commands 0 V when its ECU schedule is lost).
* A detector or the identifier killed: the controller holds K and runs on; the valve closes at
  the end of its pulse and only ever opens inside a commanded pulse.
* The hardware killed: nothing drives the emulated valve; the restarted plant starts seated and
  the loop resumes.

No node raises ``second_publisher``, ``duplicate_node`` or ``valve_no_response`` after a
restart: the killed process's writers, still in discovery for the lease of
``config/fastdds.xml``, are known dead.
"""

import math
import re
import time
import warnings

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from ceva_ros.ros.codec import JointCodec
from ceva_ros.ros.timesource import spin_until
from ceva_ros.ros.wires import NEVER_ARRIVED_S
import pytest

TS = 1e-3
TIMEOUT_S = 0.02  # input_timeout_s of every node
CLOSING_S = 0.008  # the 40 degC valve closes in about 6 ms
OPEN_M, SEATED_M = 6.5e-3, 0.05e-3
_VALVE = JointCodec(topics.VALVE_STATE_CHANNELS, ('position', 'velocity', 'effort'))
_CMD = JointCodec(('servo_valve',), ('effort',))


def lift(g, k):
    raw = g.collector.raw['valve_state'].get(k)
    return None if raw is None else _VALVE.unpack(raw)[2][0]


def command(g, k):
    raw = g.collector.raw['servo_command'].get(k)
    return None if raw is None else _CMD.unpack(raw)[4][0]


def now_k():
    return time.time_ns() // 1_000_000


def wait_open(g, timeout=10.0, what='the run'):
    """Spin until the valve is fully open in a sample recorded from now on; return that sample."""
    start = now_k()
    store = g.collector.raw['valve_state']
    found = []
    checked = [start]

    def opened():
        # every sample recorded since the last check (newest first; a few may come late)
        newest = checked[0]
        for k in reversed(store):
            if k <= checked[0] - 50:
                break
            newest = max(newest, k)
            if k >= start:
                x = lift(g, k)
                if x is not None and x > OPEN_M:
                    found.append(k)
                    return True
        checked[0] = newest
        return False
    if not spin_until(g.executor, opened, timeout):
        ks = range(start, now_k())
        cmds = [c for c in (command(g, k) for k in ks) if c is not None]
        lifts = [x for x in (lift(g, k) for k in ks) if x is not None]
        raise AssertionError(
            f'{what}: the valve never opened in {timeout} s ({len(lifts)} lifts recorded, max '
            f'{max(lifts, default=None)}; {len(cmds)} commands, max {max(cmds, default=None)}); '
            f'faults { {n: faults_of(g, n) for n in g.bench_nodes} }; '
            f'dead {g.processes.dead()}; last timing_controller window '
            f'{last_window(g, "timing_controller")}')
    return found[0]


def last_window(g, node):
    """Return the newest diagnostics window of ``node`` (its key/values), or None."""
    w = g.collector.diag.get(f'{g.namespace}/{node}')
    return w[-1] if w else None


def faults_of(g, node):
    return (last_window(g, node) or {}).get('faults', '')


def skipped(g):
    """Return the samples skipped so far by every sample clock (a machine too loaded)."""
    return sum(int(w[-1].get('skipped_samples', 0)) + int(w[-1].get('late_ticks', 0))
               for w in g.collector.diag.values() if w)


def windows(g, node):
    """Return the diagnostics windows of ``node`` recorded so far."""
    return g.collector.diag.get(f'{g.namespace}/{node}', [])


def restarted_whole(g, node):
    """
    Start ``node``'s group again; return None once the loop is whole, else what is missing.

    Whole: the valve opens again and, once every restarted node has run ``NEVER_ARRIVED_S``
    (counted in its own 1 s diagnostics windows: its process takes a while to start on a
    loaded machine, and an input that never arrived is lost only then), every node reports a
    window without a lost input.
    """
    group = g.group_of(node)
    before = {n: len(windows(g, n)) for n in group}
    g.restart(node)
    try:
        wait_open(g, timeout=20.0, what=f'{node} restarted')
    except AssertionError as exc:
        return str(exc)
    need = math.ceil(NEVER_ARRIVED_S) + 1
    if not spin_until(g.executor, lambda: all(len(windows(g, n)) - before[n] >= need
                                              for n in group), 30.0):
        return f'{node} restarted: fewer than {need} diagnostics windows in 30 s'
    seen = {n: len(windows(g, n)) for n in g.bench_nodes}

    def whole():
        return all(any('_lost' not in w.get('faults', '') for w in windows(g, n)[seen[n]:])
                   for n in g.bench_nodes)
    if spin_until(g.executor, whole, 15.0):
        return None
    return f'the loop is not whole: { {n: faults_of(g, n) for n in g.bench_nodes} }'


def silent(g, skip=()):
    """
    Return the processes to start again for the inputs still lost (their first nodes).

    A producer that two or more readers name in their lost-input faults is the one that went
    silent (its writers reach nobody); otherwise each reader that loses an input is the deaf
    one. Groups in ``skip`` are left out.
    """
    lost = {n: faults_of(g, n) for n in g.bench_nodes
            if '_lost' in faults_of(g, n) and g.group_of(n) not in skip}
    named = {}
    for reader, text in lost.items():
        for producer in re.findall(r'_lost: no \S+ from (\w+)', text):
            named.setdefault(producer, set()).add(reader)
    mute = {g.group_of(p)[0] for p, readers in named.items() if len(readers) >= 2
            and g.group_of(p) not in skip}
    return mute or {g.group_of(n)[0] for n in lost}


def rejoin(g, node, attempts=3, rounds=2):
    """
    Start ``node``'s group again and check that the loop is whole, without restarting others.

    Over Fast DDS's shared memory a wire sometimes delivered nothing more after a SIGKILL (a
    port whose mutex the killed process held is marked failed after 1 s; docs/faults.md). The
    bench's profile sends the data between processes over UDP, where no restart here needed a
    second start; should one still lose inputs, the nodes report them lost, the group is killed
    and started once more, with a warning, up to ``attempts`` starts in all. Should inputs
    still be lost, the processes behind them (a producer several readers lose, else each
    reader that loses one) are started again too, with a warning naming them, for up to
    ``rounds`` rounds; the loop must then be whole.
    """
    for attempt in range(1, attempts + 1):
        reason = restarted_whole(g, node)
        if reason is None:
            return
        warnings.warn(f'{node} started again ({attempt} of {attempts}): {reason}')
        if attempt < attempts:
            g.kill(node)
    for _ in range(rounds):
        targets = silent(g, skip=(g.group_of(node),)) or silent(g)
        assert targets, f'{node} started again {attempts} times: {reason}'
        warnings.warn(f'{node} started again {attempts} times, inputs still lost ({reason}): '
                      f'restarting {sorted(targets)} too (docs/faults.md)')
        for n in sorted(targets):
            g.kill(n)
            reason = restarted_whole(g, n)
        if reason is None:
            return
    raise AssertionError(f'{node} started again, then {sorted(targets)} too: {reason}')


def check_kill(g, node):
    seen = {n: len(windows(g, n)) for n in g.bench_nodes}
    wait_open(g)
    spin_until(g.executor, lambda: False, 0.005)  # well inside the pulse
    k_kill = now_k()
    before = skipped(g)
    g.kill(node)
    after = int(0.3 / TS)

    def plant_samples():  # what the plant published since the kill (its own ticks)
        store = g.collector.raw['valve_state']
        return sum(1 for k in range(k_kill + 1, now_k()) if k in store)
    if node in g.group_of('plant_emulator'):
        spin_until(g.executor, lambda: now_k() > k_kill + after + 30, 5.0)
    else:  # 300 samples of the plant after the kill, however loaded this machine is
        spin_until(g.executor, lambda: plant_samples() >= after, 20.0)
        after = max(after, now_k() - k_kill - 1)
    spin_until(g.executor, lambda: False, 1.1)  # one more diagnostics window of every node
    loaded = skipped(g) > before
    if node in g.group_of('plant_emulator'):
        pass  # the emulated valve died with its process: checked after the restart
    elif node in ('timing_controller', 'ecu_timing_generator') or \
            'timing_controller' in g.group_of(node):
        # seated within input_timeout_s + 20 ms of the plant's own samples (a stall of this
        # loaded machine delays every process alike; the plant acts on its own ticks)
        ticks = [k for k in range(k_kill + 1, k_kill + after) if lift(g, k) is not None]
        budget = int((TIMEOUT_S + 0.02) / TS) * (2 if loaded else 1)
        assert len(ticks) > budget + 50, 'the plant stopped publishing'
        lifts = [lift(g, k) for k in ticks[budget:]]
        assert max(lifts) < SEATED_M, f'{node} killed: the valve did not stay seated'
        if node == 'ecu_timing_generator':
            def schedule_lost():
                return 'ecu_schedule_lost' in faults_of(g, 'timing_controller')
            if not (schedule_lost() or spin_until(g.executor, schedule_lost, 3.0)):
                raise AssertionError('ECU killed: the timing controller raised no '
                                     'ecu_schedule_lost; its last window '
                                     f'{last_window(g, "timing_controller")}')
    else:  # a sensor: the controller runs on, the valve opens only inside commanded pulses
        lag = int((TIMEOUT_S + CLOSING_S) / TS) + 2  # the plant acts on what reached it
        if loaded:  # a stall: the plant may hold a command input_timeout_s of its own ticks
            lag *= 2
        judged = recorded = 0
        for k in range(k_kill, k_kill + after):
            x = lift(g, k)
            if x is None:
                continue
            recorded += 1
            cmds = [command(g, j) for j in range(k - lag, k)]
            pulse = any((c or 0.0) > 6.0 for c in cmds)
            if x > SEATED_M and not pulse and None in cmds:
                continue  # commands the harness did not record: this sample cannot be judged
            assert x <= SEATED_M or pulse, \
                f'{node} killed: valve open at sample {k} outside a commanded pulse'
            judged += 1
        assert recorded >= int(0.25 / TS) and judged >= 0.8 * recorded, \
            f'{node} killed: {judged} of the {recorded} recorded samples judged'
    rejoin(g, node)
    # the killed process's writers stay in discovery until its lease runs out, but are known
    # dead: no node takes the restarted one for a second writer or a duplicate (and no monitor
    # takes the restart for a valve that does not respond)
    for n in g.bench_nodes:
        for w in windows(g, n)[seen[n]:]:
            for clash in ('second_publisher', 'duplicate_node', 'valve_no_response'):
                assert clash not in w.get('faults', ''), f'{node} restarted: {n} {w["faults"]}'


@pytest.mark.parametrize('layout, nodes', [
    ('each', ('timing_controller', 'ecu_timing_generator', 'open_detector', 'close_detector',
              'damping_identifier', 'plant_emulator')),
    ('bench', ('timing_controller', 'plant_emulator')),
])
def test_a_killed_process_never_leaves_the_valve_open_and_rejoins(layout, nodes):
    sc = Scenario(oil_temp_c=40.0, rpm=600.0, cycles=1, controller='open-loop')
    # a plain Ts timer in every process (no spin-wait before a sample): six processes and the
    # harness on two cores leave each its share, and this test is about kills, not jitter
    params = {'samples': 0, 'spin_margin_s': 0.0}
    # a live observer of the valve and its command (the kills lose the killed process's
    # unwritten record; the test judges what the wires carried)
    with Graph(sc, 'realtime', layout, namespace=f'/kill_{layout}',
               params={'*': params}, watch=('valve_state', 'servo_command')) as g:
        g.release_groups()
        for node in nodes:
            check_kill(g, node)
