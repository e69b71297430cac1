"""A user's own controller node takes the timing controller's place in the graph."""

import os
import sys

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.harness import Graph
import pytest

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'examples')
sys.path.insert(0, EXAMPLES)

from fixed_advance_controller import FixedAdvanceController  # noqa: E402,I100


def _check(cycles, open_loop):
    assert len(cycles) == len(open_loop) == 4
    for own, ref in zip(cycles, open_loop):
        # the same valve, every command edge 6 ms earlier: events 6 ms earlier (plant truth),
        # to the microsecond (the plant is time-invariant at a constant oil temperature)
        assert abs(own['opening_error_ms'] - (ref['opening_error_ms'] - 6.0)) < 1e-3
        assert abs(own['closing_error_ms'] - (ref['closing_error_ms'] - 6.0)) < 1e-3
        assert own['K'] == 6


def test_fixed_advance_controller_replaces_the_timing_controller_in_process():
    sc = Scenario(oil_temp_c=-3.0, cycles=4, controller='open-loop')
    open_loop = Bench(sc).run().cycles()

    def factory(**kwargs):
        from rclpy.parameter import Parameter
        kwargs['parameter_overrides'] = list(kwargs.get('parameter_overrides', [])) + [
            Parameter('advance_samples', value=6)]
        kwargs['parameter_overrides'] = [p for p in kwargs['parameter_overrides']
                                         if p.name in ('lockstep', 'Ts', 'advance_samples')]
        return FixedAdvanceController(**kwargs)

    with Graph(sc, 'lockstep', 'one', namespace='/own',
               replace={'timing_controller': factory}) as g:
        g.run()
        _check(g.cycles(), open_loop)


@pytest.mark.parametrize('script', ('fixed_advance_controller.py', 'plain_controller.py'))
def test_own_controller_as_an_external_process_in_lockstep(script):
    """
    The user's controller in its own process, the bench in the paper's two processes.

    ``plain_controller.py`` is a plain rclpy node that knows nothing of this package: it
    answers every ``ecu/desired`` sample with one stamped ``servo/command``, and lockstep
    takes it in with no extra protocol.
    """
    sc = Scenario(oil_temp_c=-3.0, cycles=4, controller='open-loop')
    open_loop = Bench(sc).run().cycles()
    here = EXAMPLES if script.startswith('fixed') else os.path.dirname(os.path.abspath(__file__))
    cmd = [sys.executable, os.path.join(here, script), '--ros-args', '-p', 'advance_samples:=6']
    with Graph(sc, 'lockstep', 'bench', namespace='/own2',
               external={'timing_controller': cmd}) as g:
        g.run()
        _check(g.cycles(), open_loop)


def test_the_example_never_chatters_when_its_schedule_samples_are_dropped(tmp_path):
    """20 % of ecu/desired dropped on its way to the example: every pulse is one scheduled."""
    faults = tmp_path / 'drops.yaml'
    faults.write_text('- {fault: wire_drop, target: ecu_desired, start_s: 0.0, rate: 0.2}\n')
    sc = Scenario(oil_temp_c=40.0, cycles=8, controller='open-loop')
    cmd = [sys.executable, os.path.join(EXAMPLES, 'fixed_advance_controller.py')]
    with Graph(sc, 'lockstep', 'bench', external={'timing_controller': cmd},
               faults_file=str(faults), discovery_timeout_s=120.0) as g:
        g.run()
        rows = g.trace()['rows']
    on = [r['command_v'] > 6.0 for r in rows]
    rising = [i for i in range(1, len(on)) if on[i] and not on[i - 1]]
    falling = [i for i in range(1, len(on)) if not on[i] and on[i - 1]]
    advance = 4  # the example's default advance_samples
    # every edge is a scheduled edge, advanced: the schedule's own edges (ecu_open_cmd /
    # ecu_close_cmd, in the core's frame) as the plant's records show them
    opens = sorted({int(r['ecu_open_cmd']) - advance for r in rows if r['ecu_open_cmd'] > 0})
    closes = sorted({int(r['ecu_close_cmd']) - advance for r in rows if r['ecu_close_cmd'] > 0})
    assert len(rising) >= 8 and len(falling) in (len(rising), len(rising) - 1)  # (one open)
    assert set(rising) <= set(opens), (rising, opens)
    assert set(falling) <= set(closes), (falling, closes)


def test_the_example_stops_with_the_run():
    """bench/end: the example (an external process) ends by itself when the run ends."""
    sc = Scenario(oil_temp_c=40.0, cycles=3, controller='open-loop')
    cmd = [sys.executable, os.path.join(EXAMPLES, 'fixed_advance_controller.py')]
    with Graph(sc, 'lockstep', 'bench', external={'timing_controller': cmd},
               discovery_timeout_s=120.0) as g:
        g.run()
        user = g.processes.process('timing_controller')
        assert user is not None and user.poll() is None  # it runs on after its samples
        g._say_run_end()  # (what stop() does first: the processes are not stopped yet)
        assert user.poll() == 0  # ended by itself, cleanly
