"""
The node executables as ``ros2 run`` starts them: params file, refusal, publishing, SIGTERM.

Each runs as its own process (``python -m ceva_ros.nodes.<name>``, what the console script
calls) with the installed-style ``config/<name>.yaml``; waits are bounded, no sleeps.
"""

import os
import signal
import subprocess
import sys
import threading

from ceva_ros.nodes.group import build_group
from ceva_ros.nodes.registry import GROUP_EXECUTABLES, NODES
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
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
        assert NODES[node].params_file == f'{config}.yaml'
        group = build_group(ctx, (node,), params={node: values})
        n = group.nodes[0]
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
    from ceva_ros.nodes.configgen import render
    for name, text in render().items():
        with open(os.path.join(CONFIG, name)) as f:
            assert f.read() == text, (
                f'config/{name} differs from the ParamSpecs: run python -m '
                'ceva_ros.nodes.configgen')


@pytest.mark.parametrize('exe,lockstep', [
    ('valve', False), ('valve', True), ('hardware', False), ('microautobox', True)])
def test_group_executable_runs_its_nodes_in_one_process(exe, lockstep):
    """``ros2 run ceva_ros valve|hardware|microautobox``: its nodes, every topic on DDS."""
    args = ['-r', '__ns:=/vx', '-p', 'oil_temp_c:=-3.0', '-p', 'Ts:=0.001']
    if lockstep:
        args += ['-p', 'lockstep:=true']
    p = subprocess.Popen([sys.executable, '-m', 'ceva_ros.nodes.group', ','.join(
        GROUP_EXECUTABLES[exe]), '--ros-args', *args], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True) if exe != 'valve' else start('valve', *args)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('listener', context=ctx, namespace='/vx')
    got, diag = [], {}
    key = 'servo_command' if exe == 'microautobox' else 'valve_state'
    t = topics.topic(key)
    node.create_subscription(t.msg_type, t.name, got.append, t.sub_qos(lockstep))

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, topics.DIAGNOSTICS_QOS)
    ex.add_node(node)
    names = {f'/vx/{n}' for n in GROUP_EXECUTABLES[exe]}
    # lockstep with a group of another process missing: the first sample only (and the
    # microautobox's ECU a window ahead); real time: every sample
    want = 300 if not lockstep else 1
    try:
        assert spin_until(ex, lambda: (len(got) >= want and names <= set(diag))
                          or p.poll() is not None, 30.0)
        assert p.poll() is None, p.stderr.read()
        assert {diag[n]['group'] for n in names} == {','.join(GROUP_EXECUTABLES[exe])}
        if key == 'valve_state':
            oil = topics.VALVE_STATE.channel('oil_temp_c').index
            assert got[-1].position[oil] == pytest.approx(-3.0)  # -p reached the plant
        ks = [(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec) // 10 ** 6 for m in got]
        assert ks == sorted(ks) and len(set(ks)) == len(ks)  # one message per sample, in order
        if exe == 'hardware' and not lockstep:  # no controller: the inputs are waited for
            assert diag['/vx/plant_emulator']['fresh servo/command'] == 'false'
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
    finally:
        stop(p, ex, node, ctx)


def test_group_executable_refuses_unknown_nodes_and_reports_unknown_parameters():
    p = subprocess.run([sys.executable, '-m', 'ceva_ros.nodes.group', 'plant_emulator,nope'],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "unknown node 'nope'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and 'Traceback' not in p.stderr


@pytest.mark.parametrize('args, culprit', [
    (['--params-file', '/nonexistent/ceva.yaml'], '--params-file /nonexistent/ceva.yaml'),
    (['--params-file', os.path.join(ROOT, 'README.md')], 'not'),
    (['-r', '__ns:=/with space'], '__ns:=/with space'),
    (['-r', '__node:=1st'], '__node:=1st'),
    (['-p', 'oil_temp_c:=abc'], 'oil_temp_c'),
])
def test_a_users_mistake_is_one_line_and_status_2(args, culprit):
    p = subprocess.run([sys.executable, '-m', 'ceva_ros.nodes.plant_emulator', '--ros-args',
                        *args], capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and culprit in lines[0], p.stderr
    assert 'Traceback' not in p.stderr


def test_unknown_parameter_is_reported():
    p = start('ecu_timing_generator', '-p', 'no_such_parameter:=1.0', '-r', '__ns:=/unk')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('listener', context=ctx)
    diag = {}

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = (st.level, {kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, topics.DIAGNOSTICS_QOS)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: '/unk/ecu_timing_generator' in diag, 30.0)
        level, values = diag['/unk/ecu_timing_generator']
        assert level == DiagnosticStatus.WARN and 'no_such_parameter' in values['warnings']
    finally:
        stop(p, ex, node, ctx)


def test_an_undeclared_parameter_is_named_with_its_node(tmp_path):
    """At start-up (``-p``, a params file) it is reported, at run time refused: both name it."""
    params = tmp_path / 'unknown.yaml'
    params.write_text('/undecl/plant_emulator:\n  ros__parameters:\n    plant_typo: 2.0\n')
    p = subprocess.Popen(
        [sys.executable, '-m', 'ceva_ros.nodes.group', 'plant_emulator,open_detector',
         '--ros-args', '-r', '__ns:=/undecl', '-p', 'plant_emulator.nope:=1',
         '--params-file', str(params)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True).start()

    def warnings():  # (Fast DDS may say something of its own first)
        return [line.strip() for line in lines if line.startswith('group: warning:')]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('setter', context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: warnings() or p.poll() is not None, 60.0)
        assert p.poll() is None and len(warnings()) == 1, ''.join(lines)
        assert warnings()[0] == (
            'group: warning: no node of this process declares plant_emulator.nope (given to '
            '/undecl/plant_emulator, /undecl/open_detector); plant_typo (given to '
            '/undecl/plant_emulator)'), warnings()
        from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        client = node.create_client(SetParameters, '/undecl/plant_emulator/set_parameters')
        assert spin_until(ex, lambda: client.service_is_ready() or p.poll() is not None, 30.0)
        assert p.poll() is None
        value = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=1)
        future = client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name='nope', value=value)]))
        assert spin_until(ex, future.done, 30.0)
        result = future.result().results[0]
        assert not result.successful
        assert result.reason == '/undecl/plant_emulator: parameter nope is not declared by ' \
            'this node', result.reason
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
    finally:
        stop(p, ex, node, ctx)
