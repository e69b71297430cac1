"""
The node executables as ``ros2 run`` starts them: params file, refusal, publishing, SIGTERM.

Each runs as its own process (``python -m ceva_ros.nodes.<name>``, what the console script
calls) with the installed-style ``config/<name>.yaml``; waits are bounded, no sleeps.
"""

import os
import signal
import subprocess
import sys

from ceva_ros.ros import topics
from ceva_ros.ros.graph import node_factories, overrides
from ceva_ros.ros.lockstep import spin_until
from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')


def start(module, *ros_args):
    cmd = [sys.executable, '-m', f'ceva_ros.nodes.{module}', '--ros-args', *ros_args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(p, ex, node, ctx):
    """Tear down a test's process, executor, listener node and context (in ``finally``)."""
    if p.poll() is None:
        p.kill()
        p.wait()
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def config_values(name):
    with open(os.path.join(CONFIG, f'{name}.yaml')) as f:
        doc = yaml.safe_load(f)
    values = {}

    def flat(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                flat(prefix + k + '.', v)
            else:
                values[prefix + k] = v
    flat('', doc['/**']['ros__parameters'])
    return values


@pytest.mark.parametrize('node,config', [
    ('plant_emulator', 'plant_emulator'), ('open_detector', 'detector'),
    ('close_detector', 'detector'), ('damping_identifier', 'damping_identifier'),
    ('timing_controller', 'timing_controller'), ('ecu_timing_generator', 'ecu_timing_generator')])
def test_config_files_match_declared_parameters(node, config):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        values = config_values(config)
        n = node_factories()[node](context=ctx, parameter_overrides=overrides(values))
        try:
            ignored = {'use_sim_time', 'kind', 'start_type_description_service'}
            declared = set(n._parameters) - ignored
            assert declared == set(values)
        finally:
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_out_of_range_refused_at_startup():
    p = start('plant_emulator', '--params-file', os.path.join(CONFIG, 'plant_emulator.yaml'),
              '-p', 'oil_temp_c:=500.0')
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2
    assert 'oil_temp_c' in err and '[-20, 100] degC' in err


def test_executable_publishes_and_stops_on_sigterm():
    p = start('ecu_timing_generator', '--params-file',
              os.path.join(CONFIG, 'ecu_timing_generator.yaml'), '-r', '__ns:=/exe_test')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('listener', context=ctx, namespace='/exe_test')
    got = []
    t = topics.topic('ecu_desired')
    node.create_subscription(t.msg_type, t.name, got.append, t.sub_qos())
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: len(got) >= 50 or p.poll() is not None, 30.0)
        assert p.poll() is None, p.stderr.read()
        assert list(got[-1].name) == list(topics.ECU_DESIRED_CHANNELS)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
    finally:
        stop(p, ex, node, ctx)


def test_config_files_are_current():
    from ceva_ros.ros.configgen import render
    for name, text in render().items():
        with open(os.path.join(CONFIG, name)) as f:
            assert f.read() == text, (
                f'config/{name} differs from the ParamSpecs: run python -m ceva_ros.ros.configgen')


@pytest.mark.parametrize('lockstep', (False, True), ids=('realtime', 'lockstep'))
def test_valve_executable_runs_the_whole_graph_in_one_process(lockstep):
    """``ros2 run ceva_ros valve``: six nodes on the bus, every topic on DDS, one sample clock."""
    args = ['-r', '__ns:=/vx', '-p', 'oil_temp_c:=-3.0']
    if lockstep:
        args += ['-p', 'lockstep:=true']
    p = start('valve', *args)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('listener', context=ctx, namespace='/vx')
    states, diag = [], {}
    t = topics.topic('valve_state')
    node.create_subscription(t.msg_type, t.name, states.append, t.sub_qos())

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, topics.DIAGNOSTICS_QOS)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: (len(states) >= 300 and len(diag) >= 6)
                          or p.poll() is not None, 30.0)
        assert p.poll() is None, p.stderr.read()
        names = {f'/vx/{n}' for n in ('plant_emulator', 'open_detector', 'close_detector',
                                      'damping_identifier', 'timing_controller',
                                      'ecu_timing_generator')}
        assert names <= set(diag)
        oil = list(topics.VALVE_STATE_CHANNELS).index('oil_temp_c')
        assert states[-1].position[oil] == pytest.approx(-3.0)  # -p reached the plant
        ks = [(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec) // 10 ** 6 for m in states]
        assert ks == sorted(ks) and len(set(ks)) == len(ks)  # one message per sample, in order
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
    finally:
        stop(p, ex, node, ctx)
