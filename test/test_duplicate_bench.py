"""
A duplicate bench refuses to start: a process whose nodes run already exits 3, the first runs on.

A group process is started in a fresh namespace; once its nodes are in the graph the same group
is started again. The second exits with status 3 within a bound (its probe of the graph waits
at most 4 s here, plus Python's and rclpy's start-up on a loaded machine) and one error line that
names the names and the first process's pid; the first still publishes ``valve/state`` and
never raised ``duplicate_node`` (the refused process created no node).
"""

import os
import subprocess
import sys
import time
import uuid

from ceva_ros.ros.timesource import spin_until
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

GROUP = 'plant_emulator,open_detector,close_detector'


def _start(namespace, **env):
    return subprocess.Popen(
        [sys.executable, '-m', 'ceva_ros.nodes.group', GROUP, '--ros-args', '-r',
         f'__ns:={namespace}'], env=dict(os.environ, **env),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_a_second_bench_of_the_same_names_refuses_to_start(context):
    ns = f'/dup_{uuid.uuid4().hex[:8]}'
    first = _start(ns)
    ex = EventsExecutor(context=context)
    watcher = Node('dup_watcher', context=context)
    ex.add_node(watcher)
    states = []
    watcher.create_subscription(JointState, f'{ns}/valve/state',
                                lambda m: states.append(m), 10)
    diags = []  # (the first's faults, as /diagnostics says them)
    watcher.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(
        f'{st.name}: {v.value}' for st in m.status if ns in st.name for v in st.values
        if v.key in ('faults', 'faults_in_window')), 10)
    try:
        assert spin_until(ex, lambda: all(
            (n, ns) in watcher.get_node_names_and_namespaces()
            for n in GROUP.split(',')) and len(states) > 100, 30.0), 'the first did not run'
        t0 = time.monotonic()
        # participant discovery on loopback took 0.02-2.3 s here (the default probe's 1.5 s
        # misses about one start in five): a longer probe, which still ends at the names
        second = _start(ns, CEVA_DUPLICATE_CHECK_S='4')
        try:
            _, err = second.communicate(timeout=15.0)
        except subprocess.TimeoutExpired:
            second.kill()
            second.communicate()
            raise AssertionError('the second bench did not refuse to start')
        took = time.monotonic() - t0
        print(f'refused after {took:.2f} s')
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert second.returncode == 3, err
        assert len(lines) == 1, err
        assert lines[0] == (
            f'group: error: duplicate_node: {ns}/close_detector, {ns}/open_detector, '
            f'{ns}/plant_emulator run already (another process: pid {first.pid} on host '
            f'{os.uname().nodename}); refusing to start'), lines[0]
        assert took < 8.0  # 4 s probe at most, plus start-up on a loaded 2-core machine
        n, d = len(states), len(diags)
        assert spin_until(ex, lambda: len(states) >= n + 2000, 8.0), 'the first stopped'
        assert first.poll() is None
        assert len(diags) > d  # (its /diagnostics still arrive)
        assert not [x for x in diags if 'duplicate_node' in x], diags
    finally:
        first.terminate()
        first.communicate(timeout=10.0)
        ex.shutdown(timeout_sec=1.0)
        watcher.destroy_node()


def test_the_check_can_be_skipped(context):
    """``CEVA_DUPLICATE_CHECK_S=0`` (what the harness sets for its fresh namespaces)."""
    ns = f'/dup_{uuid.uuid4().hex[:8]}'
    first = _start(ns)
    second = None
    try:
        time.sleep(3.0)
        second = _start(ns, CEVA_DUPLICATE_CHECK_S='0')
        time.sleep(3.0)
        assert second.poll() is None and first.poll() is None
    finally:
        for p in (first, second):
            if p is not None:
                p.terminate()
                p.communicate(timeout=10.0)


def test_a_dead_predecessor_does_not_count():
    """A node whose process is gone (a zombie, then reaped) is not a duplicate: a restart."""
    from ceva_ros.ros.duplicates import process_of
    p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
    host = b'\x78\xfd'
    prefix = b'\x01\x0f' + host + bytes([p.pid & 0xff, (p.pid >> 8) & 0xff]) + bytes(6)
    try:
        assert process_of(prefix, host) == f'pid {p.pid} on host {os.uname().nodename}'
        assert process_of(prefix, b'\x00\x01').endswith('on another host')
        p.kill()
        assert spin_until_dead(p.pid)  # a zombie until reaped: dead already
        assert process_of(prefix, host) is None
    finally:
        p.kill()
        p.wait()
    assert process_of(prefix, host) is None


def spin_until_dead(pid, timeout_s=5.0):
    """Wait until process ``pid`` is a zombie or gone (not reaping it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with open(f'/proc/{pid}/stat') as f:
                if f.read().rpartition(')')[2].split()[0] in ('Z', 'X'):
                    return True
        except OSError:
            return True
        time.sleep(0.01)
    return False
