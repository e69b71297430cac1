"""
The launch-less harness and ``ceva-bench run``: the closed loop again, through ROS topics.

Lockstep runs must give per-cycle results identical to the offline bench (the same cores wired
with the same sample delays) in every layout; a real-time run with no late cross-process
sample and no skipped sample must give the same numbers too, through the real clock path.
"""

import json
import math
import os
import sys

from ceva_ros.cli import main
from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.harness import Graph, node_params, run_graph
import pytest

KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps')
NODES6 = ('ecu_timing_generator', 'timing_controller', 'plant_emulator', 'open_detector',
          'close_detector', 'damping_identifier')
EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'examples')


def offline(scenario):
    return [{k: c[k] for k in KEYS} for c in Bench(scenario).run().cycles()]


def graph_cycles(report):
    return [{k: c[k] for k in KEYS} for c in report['cycles']]


def same(a, b):
    """Cycle lists equal, NaN equal to NaN."""
    def eq(x, y):
        return x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
    return len(a) == len(b) and all(eq(r[k], s[k]) for r, s in zip(a, b) for k in KEYS)


def test_lockstep_one_process_equals_offline_bench_and_halves_cold_error():
    cold = Scenario(oil_temp_c=-3.0, cycles=5, controller='paper-sensorless')
    report = run_graph(cold, 'lockstep', 'one', namespace='/h1', settle=3)
    assert same(graph_cycles(report), offline(cold))  # exact, cycle by cycle
    open_loop = offline(Scenario(oil_temp_c=-3.0, cycles=5, controller='open-loop'))
    late = open_loop[-1]['opening_error_ms']
    assert late > 5.0  # Figure 13: the cold valve is several ms late
    assert abs(report['cycles'][-1]['opening_error_ms']) <= 0.5 * late  # Figure 14
    assert report['summary']['final_K'] == 3
    assert report['scenario']['controller'] == 'paper-sensorless'
    assert report['summary']['layout'] == 'one' and report['summary']['late_samples'] == 0


@pytest.mark.parametrize('layout', ['bench', 'each',
                                    'plant_emulator,open_detector:close_detector,'
                                    'damping_identifier,timing_controller:ecu_timing_generator'])
def test_lockstep_across_processes_equals_offline_bench(layout):
    sc = Scenario(oil_temp_c=10.0, cycles=2 if layout == 'each' else 3, controller='improved')
    report = run_graph(sc, 'lockstep', layout, namespace='/h2')
    assert same(graph_cycles(report), offline(sc))
    assert len(report['cycles']) == sc.cycles
    groups = report['summary']['groups']
    assert sorted(n for g in groups for n in g) == sorted(NODES6)
    # lockstep: every input of k - 1 there at k, nothing refused
    assert report['summary']['late_samples'] == 0
    assert all(t['inputs_refused'] == 0 for t in report['timing'].values()), report['timing']
    assert {t['group'] for t in report['timing'].values()} == {','.join(g) for g in groups}


def test_cold_start_ramp_through_the_graph_equals_offline_bench():
    sc = Scenario(oil_temp_c=-3.0, ramp_to_c=40.0, ramp_s=0.4, cycles=4,
                  controller='paper-identified')
    report = run_graph(sc, 'lockstep', 'one', namespace='/h3')
    assert same(graph_cycles(report), offline(sc))
    temps = [c['oil_temp_c'] for c in report['cycles']]
    assert temps == sorted(temps) and temps[0] < 0.0 < temps[-1]


def _realtime_equals_lockstep(sc, layout, namespace, **kwargs):
    lock = run_graph(sc, 'lockstep', layout, namespace=namespace + 'l', **kwargs)
    with Graph(sc, 'realtime', layout, namespace=namespace,
               scheduler_params={'input_wait_s': 3e-4}, **kwargs) as g:
        g.run()
        report = g.report()
    s = report['summary']
    late, skipped = s['late_samples'], max(s['missing_samples'].values())
    if late or skipped:  # a loaded machine; what is late is counted and reported
        assert s['late_samples_by_input'] or skipped
        pytest.skip(f'{late} late and {skipped} skipped samples on this machine')
    assert same(graph_cycles(report), graph_cycles(lock))
    return report, lock


def test_realtime_one_process_equals_lockstep():
    sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='paper-sensorless')
    report, lock = _realtime_equals_lockstep(sc, 'one', '/h4')
    assert same(graph_cycles(report), offline(sc))
    assert set(report['timing']) == {f'/h4/{n}' for n in NODES6}
    for t in report['timing'].values():
        assert t['skipped_samples'] == 0 and t['inputs_refused'] == 0


def test_realtime_bench_with_an_external_controller_process_equals_lockstep():
    """The paper's wiring in two processes plus the user's controller as a third one."""
    sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='open-loop')
    cmd = [sys.executable, os.path.join(EXAMPLES, 'fixed_advance_controller.py')]
    report, lock = _realtime_equals_lockstep(sc, 'bench', '/h7',
                                             external={'timing_controller': cmd})
    assert report['summary']['external'] == ['timing_controller']
    assert all(c['K'] == 4 for c in report['cycles'])  # the example's advance


def test_node_params_map_the_scenario():
    from ceva_ros.core.ecu import EcuConfig
    sc = Scenario(oil_temp_c=-3.0, ramp_to_c=20.0, ramp_s=2.0, rpm=800.0,
                  controller='improved', control={'improved_gain': 1.0})
    p = node_params(sc, 'lockstep')
    assert p['*'] == {'lockstep': True, 'Ts': 1e-3}
    assert p['plant_emulator']['oil_ramp_to_c'] == 20.0
    assert p['ecu_timing_generator']['rpm'] == 800.0
    assert p['timing_controller'] == {'mode': 'improved', 'lead_samples': EcuConfig().lead_samples,
                                      'improved_gain': 1.0}
    assert p['ecu_timing_generator']['ref_opening_time_s'] == pytest.approx(7e-3)


def test_layout_refusals():
    sc = Scenario(cycles=1)
    with pytest.raises(ValueError, match="unknown node 'nope'"):
        Graph(sc, groups='plant_emulator,nope')
    with pytest.raises(ValueError, match='leaves out'):
        Graph(sc, groups='plant_emulator:timing_controller')
    with pytest.raises(ValueError, match='in two groups'):
        Graph(sc, groups='plant_emulator:plant_emulator,' + ','.join(NODES6[:2]))
    with pytest.raises(ValueError, match='replace'):
        Graph(sc, groups='bench', replace={'timing_controller': object})


def test_run_command_writes_report(tmp_path, capfd):
    out = tmp_path / 'report.json'
    rc = main(['run', '--oil-temp', '20', '--cycles', '3', '--controller', 'improved',
               '--mode', 'lockstep', '--groups', 'one', '--namespace', '/h5',
               '--report', str(out)])
    assert rc == 0
    report = json.loads(out.read_text())
    assert set(report) >= {'scenario', 'cycles', 'summary', 'timing'}
    assert report['scenario']['oil_temp_c'] == 20.0 and report['scenario']['layout'] == 'one'
    assert len(report['cycles']) == 3
    for c in report['cycles']:
        assert set(KEYS) <= set(c)
    assert 'summary (settled cycles)' in capfd.readouterr().out


def test_run_command_refuses_bad_scenario_and_layout(capfd):
    assert main(['run', '--rpm', '0', '--cycles', '1']) == 2
    assert 'rpm' in capfd.readouterr().err
    assert main(['run', '--cycles', '1', '--groups', 'plant_emulator,x']) == 2
    err = capfd.readouterr().err
    assert "--groups plant_emulator,x: unknown node 'x'" in err and 'Traceback' not in err


@pytest.mark.parametrize('layout', ('one', 'bench'))
def test_run_command_records_every_sample(tmp_path, capfd, layout):
    from ceva_ros.recording.baginfo import read_metadata
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    out = tmp_path / 'report.json'
    rc = main(['run', '--oil-temp', '40', '--cycles', '2', '--controller', 'open-loop',
               '--mode', 'lockstep', '--groups', layout, '--namespace', '/h6',
               '--record', str(bag), '--report', str(out)])
    assert rc == 0, capfd.readouterr().err
    samples = json.loads(out.read_text())['summary']['samples']
    meta = read_metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    for name in ('servo/command', 'valve/state', 'controller/status', 'identifier/b_hat'):
        assert counts[f'/h6/{name}'] == samples, name
    # read back independently of the metadata: the lift of every sample is there
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/h6/valve/state']
        lifts = [reader.deserialize(raw, c.msgtype).position[0]
                 for c, _, raw in reader.messages(connections=conns)]
    assert len(lifts) == samples and max(lifts) == pytest.approx(7.1e-3)


@pytest.mark.parametrize('missing, late, layout, note', [
    (0, 0, 'each', None), (50, 0, 'each', '--groups one'), (0, 7, 'one', 'late')])
def test_run_command_says_when_real_time_skipped_or_was_late(monkeypatch, capfd, missing, late,
                                                             layout, note):
    """A real-time report with skipped or late samples gets a note (and the way out)."""
    import ceva_ros.harness as harness
    report = {'cycles': [], 'timing': {},
              'summary': {'samples': 1000, 'missing_samples': {'servo_command': missing},
                          'late_samples': late}}
    monkeypatch.setattr(harness, 'run_graph', lambda *a, **k: report)
    rc = main(['run', '--mode', 'realtime', '--cycles', '1', '--groups', layout])
    assert rc == 0
    err = capfd.readouterr().err
    if note is None:
        assert 'skipped' not in err
    else:
        assert f'{missing} sample(s) skipped and {late} cross-process sample(s) late' in err
        assert note in err
