"""A user's own controller node takes the timing controller's place in the graph."""

import os
import sys

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.harness import Graph
import pytest

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'examples')
sys.path.insert(0, EXAMPLES)

from fixed_advance_controller import FixedAdvanceController  # noqa: E402,I100


@pytest.mark.parametrize('bus', (False, True), ids=('dds', 'scheduled-bus'))
def test_fixed_advance_controller_replaces_the_timing_controller(bus):
    sc = Scenario(oil_temp_c=-3.0, cycles=4, controller='open-loop')
    open_loop = Bench(sc).run().cycles()

    def factory(**kwargs):
        from rclpy.parameter import Parameter
        kwargs['parameter_overrides'] = list(kwargs.get('parameter_overrides', [])) + [
            Parameter('advance_samples', value=6)]
        kwargs['parameter_overrides'] = [p for p in kwargs['parameter_overrides']
                                         if p.name in ('lockstep', 'Ts', 'advance_samples')]
        return FixedAdvanceController(**kwargs)

    with Graph(sc, 'lockstep', single_process=True, namespace='/own', bus=bus,
               replace={'timing_controller': factory}) as g:
        g.run()
        cycles = g.cycles()
    assert len(cycles) == len(open_loop) == 4
    for own, ref in zip(cycles, open_loop):
        # the same valve, every command edge 6 ms earlier: events 6 ms earlier (plant truth),
        # to the microsecond (the plant is time-invariant at a constant oil temperature)
        assert abs(own['opening_error_ms'] - (ref['opening_error_ms'] - 6.0)) < 1e-3
        assert abs(own['closing_error_ms'] - (ref['closing_error_ms'] - 6.0)) < 1e-3
        assert own['K'] == 6
