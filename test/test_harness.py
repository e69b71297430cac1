"""
The launch-less harness and ``ceva-bench run``: the closed loop again, through ROS topics.

Lockstep runs must give per-cycle results identical to the offline bench (the same cores wired
with the same sample delays) in every layout; a real-time run must give the same numbers too,
through the real clock path, in every cycle that no late cross-process sample and no skipped
sample touched (:func:`compare_clean_cycles`), and at least ``MIN_CLEAN_CYCLES`` of them.
"""

import json
import math

from ceva_ros.cli import main
from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.harness import Graph, node_params, run_graph
import pytest

KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps')
NODES6 = ('ecu_timing_generator', 'timing_controller', 'plant_emulator', 'open_detector',
          'close_detector', 'damping_identifier')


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
    # the hardware's wires to the MicroAutoBox travel on its cable, the others on their topics
    via = {name.rsplit('/', 1)[1]: t['via_by_input'] for name, t in report['timing'].items()}
    if layout == 'bench':
        cable = '_cable/plant_emulator'
        assert via['timing_controller'] == {'laser/lift': cable, 'open_detector/state': cable,
                                            'close_detector/state': cable}
        assert via['damping_identifier'] == {'laser/lift': cable}
        assert via['plant_emulator'] == {}  # (servo/command alone: its own topic)


def test_cold_start_ramp_through_the_graph_equals_offline_bench():
    sc = Scenario(oil_temp_c=-3.0, ramp_to_c=40.0, ramp_s=0.4, cycles=4,
                  controller='paper-identified')
    report = run_graph(sc, 'lockstep', 'one', namespace='/h3')
    assert same(graph_cycles(report), offline(sc))
    temps = [c['oil_temp_c'] for c in report['cycles']]
    assert temps == sorted(temps) and temps[0] < 0.0 < temps[-1]


#: A real-time run must have at least this many cycles untouched by a late or skipped sample.
MIN_CLEAN_CYCLES = 10
#: Real time: a stall of the machine up to 100 samples is caught up (run late, back to back,
#: with the inputs it would have had) rather than skipped; a sample waits up to 0.3 ms for its
#: cross-process inputs.
REALTIME_PARAMS = {'input_wait_s': 3e-4, 'max_catch_up_samples': 100}


def dirty_samples(g):
    """
    Return the sample spans of a finished real-time graph a late or skipped sample may touch.

    Spans are ``(first, last)``, samples counted from the run's first. Skipped: every sample
    that a wire of a bench group lacks (each group records what its nodes publish: a skipped
    sample is a hole). Late: the nodes count them per input only (the report's
    ``late_samples_by_input``); each node's /diagnostics window carries the counts so far and
    the node's ``sample``, so a window in which a node's ``late <input>`` or
    ``inputs_refused`` counts rose marks every sample since the node's window before (one
    sample more on either side for where in the sample the window was taken).
    """
    from ceva_ros.core.wiring import WIRES
    k0, n = g.k0, g.samples_run
    spans = []
    for key, store in g.data().items():
        if key in WIRES and WIRES[key].producer in g.bench_nodes:
            spans += [(k - k0, k - k0) for k in range(k0, k0 + n) if k not in store]
    for windows in g.collector.diag.values():
        last_sample, last_count = k0 - 1, 0
        for w in windows:
            if not w.get('sample', '').lstrip('-').isdigit():
                continue  # held, before the first sample
            count = int(w.get('inputs_refused', 0)) + sum(
                int(v) for key, v in w.items() if key.startswith('late ') and key != 'late_ticks')
            if count > last_count:
                spans.append((last_sample - k0, int(w['sample']) - k0 + 1))
            last_sample, last_count = int(w['sample']), count
    return sorted(spans)


def compare_clean_cycles(realtime, lockstep, starts, dirty):
    """
    Compare a real-time run's cycles with the lockstep run's; return the untouched ones.

    ``starts``: the first sample of each cycle (its issued rising edge, in the offline bench).
    Cycle ``i`` spans the samples from the start of cycle ``i - 1`` (its K and its advances are
    latched there) to the sample before cycle ``i + 1`` (its b_hat is taken there); it is
    touched when a span of ``dirty`` (:func:`dirty_samples`) meets it. The cycles are compared
    in order. A late or skipped sample can change the state the run carries on (b_hat, K, the
    plant), so the first cycle that differs ends the comparison: it must be touched, or come
    after a touched cycle (else real time computed something else than lockstep with nothing
    late: AssertionError). Returns the indices of the untouched cycles that were compared
    equal.
    """
    ends = [s - 1 for s in starts[1:]] + [math.inf]
    clean, touched = [], False
    for i, (r, l) in enumerate(zip(realtime, lockstep)):
        lo, hi = (starts[i - 1] if i else 0), ends[i]
        here = any(a <= hi and b >= lo for a, b in dirty)
        touched = touched or here
        if not same([r], [l]):
            assert touched, f'cycle {i}: real time {r} != lockstep {l} with no late or ' \
                            f'skipped sample up to it'
            return clean
        if not here:
            clean.append(i)
    assert touched or len(realtime) == len(lockstep), (len(realtime), len(lockstep))
    return clean


def test_compare_clean_cycles_judges_the_untouched_cycles_and_stops_at_a_late_one():
    def cyc(err):
        return dict.fromkeys(KEYS, 1.0) | {'opening_error_ms': err}
    lock = [cyc(0.0) for _ in range(6)]
    starts = [20, 140, 260, 380, 500, 620]
    # a late sample at 300 touches cycles 2 and 3 (3 latches its K in 2); 3 differs: the end
    rt = lock[:3] + [cyc(0.5)] + lock[4:]
    assert compare_clean_cycles(rt, lock, starts, [(300, 301)]) == [0, 1]
    # touched cycles that equal lockstep (the late sample changed nothing) are passed over
    assert compare_clean_cycles(lock, lock, starts, [(300, 301)]) == [0, 1, 4, 5]
    with pytest.raises(AssertionError, match='cycle 3: .* no late or skipped sample'):
        compare_clean_cycles(rt, lock, starts, [(600, 601)])
    with pytest.raises(AssertionError):  # a cycle lost with nothing late
        compare_clean_cycles(lock[:5], lock, starts, [])


def _realtime_equals_lockstep(sc, layout, namespace, params=None, **kwargs):
    lock = run_graph(sc, 'lockstep', layout, namespace=namespace + 'l', **kwargs)
    with Graph(sc, 'realtime', layout, namespace=namespace,
               params={'*': REALTIME_PARAMS | (params or {})}, **kwargs) as g:
        g.run()
        report = g.report()
        dirty = dirty_samples(g)
    s = report['summary']
    late, skipped = s['late_samples'], max(s['missing_samples'].values())
    assert bool(late) == bool(s['late_samples_by_input']), s  # what is late is reported
    starts = [round(c['command_open_s'] / sc.sample_time_s) for c in Bench(sc).run().cycles()]
    clean = compare_clean_cycles(report['cycles'], lock['cycles'], starts, dirty)
    assert len(clean) >= MIN_CLEAN_CYCLES, (
        f'{len(clean)} of {len(lock["cycles"])} cycles untouched by a late or skipped sample '
        f'({late} late, {skipped} skipped: {s["late_samples_by_input"]}), fewer than '
        f'{MIN_CLEAN_CYCLES}: this machine did not hold real time')
    return report, lock


def test_realtime_one_process_equals_lockstep():
    sc = Scenario(oil_temp_c=-3.0, cycles=14, controller='paper-sensorless')
    report, lock = _realtime_equals_lockstep(sc, 'one', '/h4')
    assert same(graph_cycles(lock), offline(sc))  # and so every clean real-time cycle
    assert set(report['timing']) == {f'/h4/{n}' for n in NODES6}
    assert report['summary']['late_samples'] == 0  # one process: no cross-process input
    for t in report['timing'].values():
        assert t['inputs_refused'] == 0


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
