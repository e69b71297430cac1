"""
A process killed in a lockstep run stops the run; started again, it rejoins where the run stood.

Lockstep (simulated time): the other groups wait for the dead process's output of the sample
they need, so simulated time stands still (nothing moves the emulated valve meanwhile), and
their diagnostics name what they wait for, and after ``LOCKSTEP_STALL_S`` a ``lockstep_stalled``
fault names the dead producer. The process started again with ``start_sample`` -1
(what ``Graph.restart`` does in lockstep) starts at that sample: the run goes on without a
missing or repeated sample on any wire the harness records, and the valve cycles again.
"""

import time

from ceva_ros.core.bench import Scenario
from ceva_ros.core.wiring import WIRES
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from ceva_ros.ros.base_node import LOCKSTEP_STALL_S
from ceva_ros.ros.codec import JointCodec
from ceva_ros.ros.timesource import spin_until
import pytest

OPEN_M = 6.5e-3
_VALVE = JointCodec(topics.VALVE_STATE_CHANNELS, ('position', 'velocity', 'effort'))
WATCH = ('servo_command', 'valve_state', 'laser_lift', 'b_hat')


def newest(g, key):
    store = g.collector.raw[key]
    return next(reversed(store)) if store else -1


def diag_value(g, node, key):
    return last_window(g, node).get(key, '')


def last_window(g, node):
    """Return the newest diagnostics window of ``node`` (its key/values)."""
    w = g.collector.diag.get(f'{g.namespace}/{node}')
    return w[-1] if w else {}


def where(g):
    """Return each node's next sample and what it waits for (its latest diagnostics)."""
    return {n: (diag_value(g, n, 'lockstep_next_sample'), diag_value(g, n, 'lockstep_waiting_for'))
            for n in g.bench_nodes}


@pytest.mark.parametrize('layout, node', [
    ('each', 'timing_controller'),
    ('each', 'plant_emulator'),
    ('each', 'ecu_timing_generator'),
    ('bench', 'timing_controller'),
])
def test_a_restarted_process_rejoins_a_lockstep_run(layout, node):
    sc = Scenario(oil_temp_c=40.0, rpm=600.0, cycles=1, controller='open-loop')
    with Graph(sc, 'lockstep', layout, namespace=f'/rejoin_{layout}', watch=WATCH,
               params={'*': {'samples': 0}}) as g:
        g.release_groups()
        assert spin_until(g.executor, lambda: min(newest(g, k) for k in WATCH) > 1500, 60.0)
        g.kill(node)
        # the run stops: every wire stands still within a few samples of the kill
        before = {k: newest(g, k) for k in WATCH}
        # (what was published before the kill may reach this observer a while later on a
        # loaded machine: wait until the wires stand still for 1.5 s, at most 20 s)
        stood = dict(before)
        deadline = time.monotonic() + 20.0
        while True:
            spin_until(g.executor, lambda: False, 1.5)
            now = {k: newest(g, k) for k in WATCH}
            if now == stood:
                break
            assert time.monotonic() < deadline, 'the run went on without it'
            stood = now
        assert all(stood[k] - before[k] < 20 for k in WATCH), (before, stood)
        others = [n for n in g.bench_nodes if n not in g.group_of(node)]
        waits = {n: diag_value(g, n, 'lockstep_waiting_for') for n in others}
        assert any(node in w for w in waits.values()), waits

        def stalled():  # a fault once a sample waited LOCKSTEP_STALL_S, naming the producer
            return [n for n in others if 'lockstep_stalled' in diag_value(g, n, 'faults')
                    and node in diag_value(g, n, 'faults')]
        assert spin_until(g.executor, stalled, LOCKSTEP_STALL_S + 5.0), where(g)

        target = max(stood.values()) + 3000

        def moved():
            return min(newest(g, k) for k in WATCH) > max(stood.values()) + 50
        for attempt in range(1, 4):
            # Fast DDS 2.14's shared memory sometimes never delivers what a process restarted
            # after SIGKILL writes to a running reader (docs/faults.md): the run then stands
            # as before, and the process is killed and started once more
            t0 = time.monotonic()
            g.restart(node)
            if spin_until(g.executor, moved, 20.0):
                break
            assert attempt < 3, (
                f'{node} started again 3 times: the run stands at '
                f'{ {k: newest(g, k) for k in WATCH} } after {time.monotonic() - t0:.1f} s; '
                f'next sample, waiting for: {where(g)}')
            print(f'{node} started again: the run did not move; killed and started once more')
            g.kill(node)
        assert spin_until(g.executor, lambda: min(newest(g, k) for k in WATCH) > target, 60.0)
        assert spin_until(g.executor, lambda: not any(
            'lockstep_stalled' in diag_value(g, n, 'faults') for n in g.bench_nodes), 5.0)
        restarted = g.group_of(node)
        for key in WATCH:  # the others ran every sample across the restart
            if WIRES[key].producer in restarted:
                continue  # the harness is one more reader of it, which may match it late
            ks = [k for k in g.collector.raw[key] if stood[key] - 200 <= k <= target]
            assert ks == list(range(ks[0], ks[-1] + 1)), key
            assert ks[0] <= stood[key] - 150 and ks[-1] >= target - 10, key
        for n in g.bench_nodes:  # and the restarted one started where they stood: at worst
            # (its inputs' histories late on a loaded machine) it ran on through some of those
            # histories (100 samples deep), its outputs refused as older than what they had
            if n not in restarted:
                stale = sum(int(v) for k, v in last_window(g, n).items()
                            if k.startswith('refused ') and 'out of order' in k)
                assert stale < 100, (n, last_window(g, n))
        lifts = [_VALVE.unpack(g.collector.raw['valve_state'][k])[2][0]
                 for k in range(max(stood.values()) + 1, target)
                 if k in g.collector.raw['valve_state']]
        assert max(lifts) > OPEN_M, 'the valve did not open after the restart'
