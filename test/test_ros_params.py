"""
ROS parameters of the bench nodes: descriptors from ParamSpecs, refusal at start-up and run time.

Private rclpy Context per test, nodes built with ``context=`` and ``parameter_overrides=``; no
executor is needed (parameter calls are local).
"""

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.nodes.plant_emulator import PlantEmulatorNode
from ceva_ros.ros.params import descriptor
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter


def test_descriptor_from_spec():
    d = descriptor(ParamSpec('m', 0.05, 'kg', 'piston mass m (Table 1)', low=0.0,
                             low_exclusive=True, high=1.0))
    assert d.type == ParameterType.PARAMETER_DOUBLE
    assert 'piston mass' in d.description and '[kg]' in d.description
    assert '(0, 1] kg' in d.description
    assert d.floating_point_range[0].from_value == 0.0
    assert d.floating_point_range[0].to_value == 1.0
    di = descriptor(ParamSpec('n', 20, '1', 'sub-steps', low=1, high=10000, read_only=True))
    assert di.type == ParameterType.PARAMETER_INTEGER and di.read_only
    assert (di.integer_range[0].from_value, di.integer_range[0].to_value) == (1, 10000)
    ds = descriptor(ParamSpec('mode', 'a', '1', 'mode', choices=('a', 'b')))
    assert ds.type == ParameterType.PARAMETER_STRING and 'one of a, b' in ds.description


def test_plant_descriptors(context):
    node = PlantEmulatorNode(context=context)
    try:
        ts, temp, supply = node.describe_parameters(['Ts', 'oil_temp_c', 'supply_pressure_pa'])
        assert ts.read_only and ts.type == ParameterType.PARAMETER_DOUBLE
        assert '[s]' in ts.description
        assert not temp.read_only and '[degC]' in temp.description
        assert temp.floating_point_range[0].from_value == -20.0
        assert temp.floating_point_range[0].to_value == 100.0
        assert supply.read_only and '[Pa]' in supply.description
        assert node.describe_parameters(['laser.noise_std_m'])[0].type == \
            ParameterType.PARAMETER_DOUBLE
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name,value,text', [
    ('oil_temp_c', 150.0, '[-20, 100] degC'),
    ('Ts', 0.0, 'Ts'),
    ('input_timeout_s', 0.0, '(0, 10] s'),
    ('model', 'quadratic', 'one of nonlinear, linear'),
    ('supply_pressure_pa', -1.0, 'supply_pressure_pa'),
])
def test_startup_refusal_names_parameter(context, name, value, text):
    with pytest.raises(ValueError) as exc:
        PlantEmulatorNode(context=context, parameter_overrides=[Parameter(name, value=value)])
    msg = str(exc.value)
    assert name in msg and text in msg


def test_runtime_refusal_and_change(context):
    node = PlantEmulatorNode(context=context)
    try:
        r = node.set_parameters([Parameter('oil_temp_c', value=120.0)])[0]
        assert not r.successful and 'oil_temp_c' in r.reason
        assert node.core.plant.oil_temp_c == 40.0
        r = node.set_parameters([Parameter('input_timeout_s', value=0.0)])[0]
        assert not r.successful and 'input_timeout_s' in r.reason
        r = node.set_parameters([Parameter('Ts', value=2e-3)])[0]
        assert not r.successful  # read-only
        r = node.set_parameters([Parameter('supply_pressure_pa', value=5e6)])[0]
        assert not r.successful  # structural: read-only while running
        r = node.set_parameters([Parameter('oil_temp_c', value=-3.0)])[0]
        assert r.successful
        assert node.core.plant.oil_temp_c == -3.0 and node.params['oil_temp_c'] == -3.0
    finally:
        node.destroy_node()


def test_group_parameters_refused_and_members_must_agree(context):
    from ceva_ros.nodes.group import build_group
    with pytest.raises(ValueError) as exc:
        PlantEmulatorNode(context=context, parameter_overrides=[
            Parameter('lockstep_window', value=0)])
    assert 'lockstep_window' in str(exc.value) and '[1, 50]' in str(exc.value)
    group = build_group(context, ('plant_emulator', 'open_detector'), params={
        'plant_emulator': {'spin_margin_s': 0.0}})
    try:
        with pytest.raises(ValueError) as exc:
            group.start()
        msg = str(exc.value)
        assert 'spin_margin_s' in msg and '/plant_emulator' in msg and '/open_detector' in msg
    finally:
        for n in group.nodes:
            n.destroy_node()


def test_an_undeclared_parameter_is_named_with_its_node(context):
    from ceva_ros.ros.runner import unknown_parameters, unknown_parameters_text
    from rclpy.exceptions import ParameterNotDeclaredException
    node = PlantEmulatorNode(context=context, namespace='/und', parameter_overrides=[
        Parameter('nope', value=1), Parameter('oil_temp_c', value=-3.0)])
    try:
        assert node.params['oil_temp_c'] == -3.0 and not node.has_parameter('nope')
        assert unknown_parameters_text([node], unknown_parameters([node])) == \
            'no node of this process declares nope (given to /und/plant_emulator)'
        with pytest.raises(ParameterNotDeclaredException) as exc:
            node.set_parameters([Parameter('nope', value=2)])
        assert str(exc.value) == '/und/plant_emulator: parameter nope is not declared by this node'
        with pytest.raises(ParameterNotDeclaredException) as exc:
            node.set_parameters_atomically([Parameter('oil_temp_c', value=1.0),
                                            Parameter('nope', value=2), Parameter('nix', value=3)])
        assert str(exc.value) == \
            '/und/plant_emulator: parameters nope, nix are not declared by this node'
        assert node.params['oil_temp_c'] == -3.0  # all or nothing: nothing changed
        assert node.set_parameters([Parameter('oil_temp_c', value=10.0)])[0].successful
    finally:
        node.destroy_node()


def test_the_in_process_graph_refuses_an_undeclared_parameter_naming_it_and_the_node():
    from ceva_ros.core.bench import Scenario
    from ceva_ros.harness import Graph
    with pytest.raises(ValueError) as exc:
        Graph(Scenario(cycles=1), 'lockstep', 'one', params={'plant_emulator': {'nope': 1}})
    assert str(exc.value) == 'parameter plant_emulator.nope: not declared by plant_emulator'
