"""
What must be unique in a ROS domain is checked: a second graph is a fault, never a result.

A second lockstep graph in the same domain (same namespace, or only the same ``/clock``) makes
a lockstep run fail with a message naming the clash (``ceva-bench run`` exits 1); a second
publisher on a 1 kHz wire and a second node with the same name raise faults on /diagnostics
that clear when the other one is gone.
"""

import os
import re
import subprocess
import sys
import time

from ceva_ros.cli import main
from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.nodes.plant_emulator import PlantEmulatorNode
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


@pytest.fixture
def other_graph():
    """Start another lockstep valve (a process of its own) in a namespace; yield the starter."""
    procs = []

    def start(namespace):
        procs.append(subprocess.Popen(
            [sys.executable, '-m', 'ceva_ros.nodes.valve', '--ros-args', '-r',
             f'__ns:={namespace}', '-p', 'lockstep:=true'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    try:
        yield start
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _discovered(context, topic):
    """Spin a plain node until ``topic`` has a publisher (the other graph is discoverable)."""
    from rclpy.node import Node
    ex = EventsExecutor(context=context)
    node = Node('clash_probe', context=context)
    ex.add_node(node)
    try:
        return spin_until(ex, lambda: node.count_publishers(topic) >= 1, 20.0)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()


@pytest.mark.parametrize('other, ours', [('/clash_a', '/clash_a'), ('/elsewhere', '/clash_b')])
def test_a_second_lockstep_graph_makes_the_run_fail_naming_it(context, other_graph, other,
                                                              ours):
    other_graph(other)
    assert _discovered(context, f'{other}/servo/command') and _discovered(context, '/clock')
    with pytest.raises(RuntimeError) as exc:
        with Graph(Scenario(cycles=1), 'lockstep', 'one', namespace=ours) as g:
            # (start-up refuses a clash it sees; this graph's participant may still be in
            # discovery's first rounds: wait until it sees the other one, then run)
            spin_until(g.executor, lambda: bool(g.clashes()), 20.0)
            g.run()
    text = str(exc.value)
    assert 'another graph in ROS domain' in text
    if other == ours:  # the wires the other graph shares, as many as discovery showed yet
        assert re.search(f'{ours}/[a-z_/]+ has 2 publishers', text), text
    else:  # another namespace: only /clock is shared
        assert '/clock has 2 publishers' in text


def test_run_command_exits_1_naming_the_clash(context, other_graph, capfd):
    other_graph('/clash2')
    assert _discovered(context, '/clash2/servo/command')
    for _ in range(5):  # a run shorter than discovery's first rounds may not see it yet
        rc = main(['run', '--cycles', '40', '--mode', 'lockstep', '--namespace', '/clash2'])
        if rc:
            break
    err = capfd.readouterr().err
    assert rc == 1 and 'another graph in ROS domain' in err and 'Traceback' not in err


def test_second_publisher_and_duplicate_node_are_faults_that_clear(context):
    ex = EventsExecutor(context=context)
    p = {'input_timeout_s': 1.0, 'diagnostics_period_s': 0.1}
    plant = PlantEmulatorNode(context=context, namespace='/dup', parameter_overrides=[
        Parameter(k, value=v) for k, v in p.items()])
    twin = PlantEmulatorNode(context=context, namespace='/dup')  # the same name
    intruder = twin.create_publisher(JointState, 'servo/command', topics.SIGNAL_PUB_QOS)
    pubs = []
    try:
        for n in (plant, twin):
            ex.add_node(n)
        assert spin_until(ex, lambda: {'duplicate_node', 'second_publisher'} <=
                          set(plant.faults.active), 10.0), plant.faults.active
        assert 'valve/state (2 publishers)' in plant.faults.active['second_publisher']
        pubs.append(intruder)
        twin.destroy_publisher(intruder)
        twin.destroy_node()
        assert spin_until(ex, lambda: not {'duplicate_node', 'second_publisher'} &
                          set(plant.faults.active), 10.0), plant.faults.active
    finally:
        ex.shutdown(timeout_sec=1.0)
        plant.destroy_node()
        if twin.handle is not None:
            try:
                twin.destroy_node()
            except Exception:
                pass


_WRITER = """
import sys, time
from ceva_ros.ros.environment import apply_defaults
apply_defaults()
import rclpy
from sensor_msgs.msg import JointState
from ceva_ros.ros import topics
rclpy.init()
node = rclpy.create_node('ghost_writer', namespace='/ghost')
pub = node.create_publisher(JointState, 'valve/state', topics.SIGNAL_PUB_QOS)
while True:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def _writer(procs, profile=True):
    """Start a process that writes /ghost/valve/state (``profile``: config/fastdds.xml's lease)."""
    env = dict(os.environ)
    if not profile:  # (Fast DDS's own 20 s lease: the ghost stays while the test looks)
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = ''
    procs.append(subprocess.Popen([sys.executable, '-c', _WRITER], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return procs[-1]


def test_a_killed_predecessor_is_no_second_publisher(context):
    """
    A writer SIGKILLed and started again: its ghost stays in discovery, but is not counted.

    The writers run with Fast DDS's default 20 s lease, so the graph shows two publishers of
    ``valve/state`` (the dead one and its successor) for as long as the test looks: the
    detector raises no ``second_publisher`` meanwhile (it traces the dead one to its process),
    and a second live writer then is the fault as before.
    """
    from ceva_ros.nodes.detector import DetectorNode
    ex = EventsExecutor(context=context)
    det = DetectorNode(kind='open', context=context, namespace='/ghost', parameter_overrides=[
        Parameter('diagnostics_period_s', value=0.1), Parameter('input_timeout_s', value=1.0)])
    sub = det.inputs['valve_state'].subscription
    procs = []
    try:
        ex.add_node(det)
        first = _writer(procs, profile=False)
        assert spin_until(ex, lambda: sub.get_publisher_count() == 1, 20.0)
        first.kill()
        first.wait()
        _writer(procs, profile=False)
        assert spin_until(ex, lambda: sub.get_publisher_count() == 2, 20.0), \
            'the restarted writer was not seen beside the ghost'
        raised = []
        for _ in range(15):  # 1.5 s: 15 diagnostics periods with the ghost in the graph
            spin_until(ex, lambda: False, 0.1)
            raised.append('second_publisher' in det.faults.active)
        assert sub.get_publisher_count() == 2 and not any(raised), \
            det.faults.active.get('second_publisher')
        _writer(procs, profile=False)  # a second live writer
        assert spin_until(ex, lambda: 'second_publisher' in det.faults.active, 10.0)
    finally:
        ex.shutdown(timeout_sec=1.0)
        det.destroy_node()
        for p in procs:
            p.kill()
            p.wait()


def test_a_killed_writer_leaves_discovery_within_the_profile_s_lease(context):
    """config/fastdds.xml: a SIGKILLed writer is out of the graph about 3 s after its death."""
    from rclpy.node import Node
    ex = EventsExecutor(context=context)
    node = Node('lease_probe', context=context)
    ex.add_node(node)
    procs = []
    try:
        p = _writer(procs)
        assert spin_until(ex, lambda: node.count_publishers('/ghost/valve/state') == 1, 20.0)
        p.kill()
        p.wait()
        t0 = time.monotonic()
        assert spin_until(ex, lambda: node.count_publishers('/ghost/valve/state') == 0, 15.0)
        gone = time.monotonic() - t0
        assert 2.0 < gone < 8.0, f'gone after {gone:.1f} s (lease 3 s; Fast DDS default 20 s)'
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        for p in procs:
            p.kill()
            p.wait()
