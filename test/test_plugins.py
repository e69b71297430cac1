"""
A user's block class in a bench node's place.

It is loaded by spec and run offline, in-process and in the MicroAutoBox process, in lockstep
and real time; refused in one line when it cannot be used; in its node's safe state when it
raises.

The class under test advances both command edges of the open-loop schedule by a fixed number
of samples (a planted value: at constant oil temperature the valve's events move by exactly
that advance, so every cycle's opening and closing errors are the advance, negative).
"""

import os
import subprocess
import sys
import textwrap

from ceva_ros import cli
from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.plugins import load_block_class, PluginError
from ceva_ros.harness import run_graph
from ceva_ros.nodes import paramcheck
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CEVA = [sys.executable, '-m', 'ceva_ros.cli']

FIXED = """
import math
from ceva_ros.core.controller import ControllerOutput
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.steps import BlockStep, LOST


class Fixed(BlockStep):
    block = 'timing_controller'
    inputs = ('ecu_desired',)
    outputs = ('servo_command', 'controller_status')
    defaults = {'ecu_desired': None}
    PARAMS = (ParamSpec('advance_samples', 3, '1', 'advance of both edges', low=0, high=15),
              ParamSpec('raise_at', -1, '1', 'raise at this sample (-1: never)', low=-1,
                        high=10 ** 9))

    def step(self, k, t, period, inputs, outputs):
        if k == self.values['raise_at']:
            raise ZeroDivisionError('planted')
        ecu = inputs['ecu_desired']
        a = self.values['advance_samples']
        on = ecu is not None and ecu is not LOST and \\
            ecu.desired_open_cmd_sample - a <= k < ecu.desired_close_cmd_sample - a
        v = 12.0 if on else 0.0
        rec = ControllerOutput(v, on, a, a, a, a * period, a * period, math.nan, math.nan,
                               math.nan, math.nan, False, False, False, False, 'fixed')
        outputs['servo_command'] = v
        outputs['controller_status'] = rec
        return rec


class NotMine(Fixed):
    block = 'plant_emulator'


class NoStatus(Fixed):
    outputs = ('servo_command',)


class Clash(Fixed):
    PARAMS = (ParamSpec('fallback', 'hold', '1', 'a name the node has'),)


NOT_A_BLOCK = 3
"""


@pytest.fixture(scope='module')
def plugin(tmp_path_factory):
    """Return the path of the test's block-class file."""
    d = tmp_path_factory.mktemp('plugin')
    path = d / 'fixed.py'
    path.write_text(FIXED)
    (d / 'raises.py').write_text('raise RuntimeError("broken at import")\n')
    return str(path)


def _errors(cycles):
    return [e for c in cycles for e in (c['opening_error_ms'], c['closing_error_ms'])]


@pytest.mark.parametrize('spec, text', [
    ('{d}/nope.py:Fixed', 'no file'),
    ('{d}/fixed.py:Nope', 'no class Nope in'),
    ('no_such_package_xyz.mod:Fixed', 'no module no_such_package_xyz'),
    ('{d}/raises.py:Fixed', 'raised RuntimeError: broken at import'),
    ('{d}/fixed.py:NOT_A_BLOCK', 'not a block step'),
    ('{d}/fixed.py:NotMine', "stands for 'plant_emulator', not timing_controller"),
    ('{d}/fixed.py:NoStatus', 'gives no controller_status'),
    ('not_an_entry_point', 'no entry point'),
])
def test_a_block_class_that_cannot_be_used_is_named_in_one_line(plugin, spec, text):
    spec = spec.format(d=os.path.dirname(plugin))
    with pytest.raises(PluginError) as err:
        load_block_class(spec, 'timing_controller')
    assert text in str(err.value) and spec in str(err.value)
    assert '\n' not in str(err.value)


def test_the_class_s_parameters_are_checked_with_the_node_s(plugin):
    spec = f'{plugin}:Fixed'
    ok = paramcheck.check({'timing_controller': {'block_class': spec, 'advance_samples': 5.0}},
                          ['timing_controller'])
    assert ok['timing_controller']['advance_samples'] == 5
    with pytest.raises(paramcheck.ParamsRefused, match=r'advance_samples=99 out of range'):
        paramcheck.check({'timing_controller': {'block_class': spec, 'advance_samples': 99}},
                         ['timing_controller'])
    with pytest.raises(paramcheck.ParamsRefused,
                       match=r'timing_controller.gain: not declared by timing_controller'):
        paramcheck.check({'timing_controller': {'block_class': spec, 'gain': 1.0}},
                         ['timing_controller'])
    with pytest.raises(paramcheck.ParamsRefused, match='declares fallback, which'):
        paramcheck.check({'timing_controller': {'block_class': f'{plugin}:Clash'}},
                         ['timing_controller'])


def test_the_same_class_gives_the_planted_advance_offline_in_process_and_in_the_bench(plugin):
    sc = Scenario(oil_temp_c=40.0, cycles=6, controller='open-loop')
    cls = load_block_class(f'{plugin}:Fixed', 'timing_controller')
    offline = Bench(sc, steps={'timing_controller': cls},
                    params={'timing_controller': {'advance_samples': 4}}).run().cycles()
    base = Bench(sc).run().cycles()
    for own, ref in zip(offline, base):  # the planted advance: 4 samples = 4 ms earlier
        assert own['opening_error_ms'] == pytest.approx(ref['opening_error_ms'] - 4.0, abs=1e-3)
        assert own['closing_error_ms'] == pytest.approx(ref['closing_error_ms'] - 4.0, abs=1e-3)
    params = {'timing_controller': {'block_class': f'{plugin}:Fixed', 'advance_samples': 4}}
    for groups in ('one', 'bench'):
        report = run_graph(sc, 'lockstep', groups, params=params)
        assert len(report['cycles']) == len(offline) == 6
        assert _errors(report['cycles']) == pytest.approx(_errors(offline), abs=1e-9), groups
        assert report['summary']['final_K'] == 4  # (its status: K = the advance)


def test_a_block_class_in_the_microautobox_process_in_real_time(plugin):
    sc = Scenario(oil_temp_c=40.0, cycles=8, controller='open-loop')
    params = {'timing_controller': {'block_class': f'{plugin}:Fixed', 'advance_samples': 4},
              '*': {'input_wait_s': 3e-4, 'max_catch_up_samples': 100}}
    report = run_graph(sc, 'realtime', 'bench', params=params)
    assert len(report['cycles']) == 8
    # the command follows the schedule it holds (the hold policy): in a cycle without a late
    # input every event is the planted 4 ms early (to 0.5 ms); a late sample moves an edge by
    # at most the samples that were late (the report counts them per cycle: ``late_inputs``)
    checked = 0
    for c in report['cycles']:
        late = c.get('late_inputs', 0)
        for e in (c['opening_error_ms'], c['closing_error_ms']):
            if late == 0:
                assert abs(e + 4.0) <= 0.5, c
                checked += 1
            elif e == e:  # (an event a long stall of a loaded machine lost: nothing to judge)
                assert abs(e + 4.0) <= 0.5 + late * sc.sample_time_s * 1e3, c
                checked += 1
    assert checked >= 8, report['cycles']


def test_a_block_class_that_raises_seats_the_valve_and_ends_the_run_non_zero(plugin):
    env = dict(os.environ)
    r = subprocess.run(CEVA + ['run', '--groups', 'bench', '--cycles', '40', '--controller',
                               'open-loop', '--node', f'timing_controller={plugin}:Fixed',
                               '-p', 'timing_controller.raise_at=300'],
                       capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert 'timing_controller: Fixed raised ZeroDivisionError: planted at sample 300' in last
    assert '0 V (valve seated)' in last
    assert 'died' not in r.stderr  # the hardware process ran on until the run stopped it
    assert 'Traceback' not in r.stderr


def test_the_node_in_its_safe_state_commands_0_v(plugin):
    from ceva_ros.harness import Graph
    sc = Scenario(oil_temp_c=40.0, cycles=3, controller='open-loop')
    params = {'timing_controller': {'block_class': f'{plugin}:Fixed', 'raise_at': 200}}
    with Graph(sc, 'lockstep', 'one', params=params) as g:
        with pytest.raises(RuntimeError, match='Fixed raised ZeroDivisionError'):
            g.run()
        node = next(n for n in g.nodes if n.get_name() == 'timing_controller')
        assert node.block_failure is not None and 'block_raised' in node.faults.active
        k = node.k
        g.group.run_sample(k + 1, 0)  # sample after sample: 0 V, the class not called again
        assert node.command_out.effort[0] == 0.0 and node.k == k + 1


@pytest.mark.parametrize('argv, text', [
    (['-p', 'timing_controller.gain=3'], 'parameter timing_controller.gain: not declared'),
    (['-p', 'gain=3'], 'expected NODE.PARAM=VALUE'),
    (['-p', 'plant_emulator.oil_temp_c=500'], 'oil_temp_c=500.0 out of range'),
    (['--oil-temp', '500'], 'oil_temp_c=500.0 out of range: allowed [-20, 100] degC'),
    (['--node', 'timing_controller=/nonexistent/x.py:C'], 'no file /nonexistent/x.py'),
    (['--node', 'nozzle=x.py:C'], "'nozzle' is not a bench node"),
    (['--node', 'timing_controller=x.py:C', '--external', 'timing_controller'], 'external'),
])
def test_run_refuses_node_parameters_before_anything_starts(argv, text, capsys):
    assert cli.main(['run', '--cycles', '2'] + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    bad = [line for line in err if line.startswith('ceva-bench run: error:')]
    assert len(bad) == 1 and text in bad[0], err
    assert 'processes:' not in '\n'.join(err)  # (nothing was started)


def test_a_params_file_in_the_ros_format(tmp_path, plugin):
    good = tmp_path / 'p.yaml'
    good.write_text(textwrap.dedent(f"""
        /**:
          ros__parameters:
            input_timeout_s: 0.03
        /ceva/timing_controller:
          ros__parameters:
            block_class: {plugin}:Fixed
            advance_samples: 2
        """))
    got = paramcheck.load_params_file(str(good))
    assert got == {'*': {'input_timeout_s': 0.03},
                   'timing_controller': {'block_class': f'{plugin}:Fixed',
                                         'advance_samples': 2}}
    bad = tmp_path / 'bad.yaml'
    bad.write_text('nozzle:\n  ros__parameters:\n    x: 1\n')
    with pytest.raises(paramcheck.ParamsRefused, match="section 'nozzle' names no bench"):
        paramcheck.load_params_file(str(bad))
    r = cli.main(['run', '--mode', 'offline', '--cycles', '4', '--controller', 'open-loop',
                  '--params-file', str(good), '--oil-temp', '40'])
    assert r == 0


def test_the_microautobox_executable_takes_a_block_class_for_one_node(plugin, context):
    from ceva_ros.nodes.group import build_group, main
    from rclpy.parameter import Parameter
    assert main(['group', 'damping_identifier,timing_controller', '--ros-args', '-p',
                 'timing_controller.block_class:=/nonexistent/x.py:C']) == 2
    group = build_group(context, ('damping_identifier', 'timing_controller'),
                        params={'*': {}})
    assert all(n.block_class is None for n in group.nodes)
    for n in group.nodes:
        n.destroy_node()
    # a -p for the whole process names one node: the others keep their own step
    from ceva_ros.nodes.timing_controller import TimingControllerNode
    from ceva_ros.nodes.damping_identifier import DampingIdentifierNode
    over = [Parameter('timing_controller.block_class', value=f'{plugin}:Fixed')]
    ctl = TimingControllerNode(context=context, parameter_overrides=over)
    ident = DampingIdentifierNode(context=context, parameter_overrides=over)
    try:
        assert ctl.block_class.__name__ == 'Fixed' and type(ctl.step).__name__ == 'Fixed'
        assert ctl.get_parameter('block_class').value == f'{plugin}:Fixed'
        assert ctl.params['advance_samples'] == 3  # the class's parameter, declared
        assert ident.block_class is None
    finally:
        ctl.destroy_node()
        ident.destroy_node()
