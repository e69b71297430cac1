"""
Injected faults in the node graph: from a scenario file and from run-time parameters.

Lockstep runs of the whole graph (``one``): the faults of a scenario file are applied by the
nodes that host them, published on ``faults/active`` while they are active, and the bench's
monitors name them (the consumers of a dropped wire, the timing controller's sensor monitor for
the laser); a fault enabled at run time by a parameter starts at the next sample and is named
too; the timing controller falls back while an input it needs is faulty. Bad scenario files
are refused naming the entry and the field.
"""

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
import pytest
from rclpy.parameter import Parameter

SCENARIO = """
- fault: laser_noise
  start_s: 0.15
  duration_s: 0.3
  std_m: 1.0e-4
- fault: wire_drop
  target: servo_command
  start_s: 0.2
  duration_s: 0.2
  rate: 0.3
"""


def node(g, name):
    return next(n for n in g.nodes if n.get_name() == name)


@pytest.fixture
def active_log(tmp_path):
    """Write the scenario above to a file; return its path."""
    path = tmp_path / 'faults.yaml'
    path.write_text(SCENARIO)
    return path


def _listen(g):
    log = []
    t = topics.topic('faults_active')
    g.collector.create_subscription(
        t.msg_type, t.name, lambda m: log.append(
            (m.header.frame_id, m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec,
             sorted(s.name for s in m.status))), t.sub_qos())
    return log


def test_scenario_file_faults_are_applied_published_and_named(active_log):
    sc = Scenario(oil_temp_c=40.0, cycles=6, controller='improved')
    with Graph(sc, 'lockstep', 'one', namespace='/fi', faults_file=str(active_log)) as g:
        log = _listen(g)
        plant, ctl = node(g, 'plant_emulator'), node(g, 'timing_controller')
        seen = {}

        def note():
            for n in g.nodes:
                for name in n.faults.active:
                    seen.setdefault((n.get_name(), name), n.k)
            return False
        g.run(samples=250)
        note()
        g.group.clock.extend(500)
        spin_until(g.executor, lambda: note() or g.group.clock.done, 30.0)
        spin_until(g.executor, lambda: len(log) >= 4, 5.0)
    # the laser noise starts at sample 150 (the plant applies it, the controller names it)
    assert ('timing_controller', 'laser_noise') in seen
    assert 150 <= seen[('timing_controller', 'laser_noise')] <= 150 + 2 * 120
    # every consumer of the dropped wire names the drop
    for consumer in ('plant_emulator', 'open_detector', 'close_detector', 'damping_identifier'):
        assert (consumer, 'servo_command_dropped') in seen, consumer
    assert not plant.faults.active.get('servo_command_lost')  # a drop is not a lost sender
    # faults/active: what was active when, by node
    by_node = {}
    for frame, ns, names in log:
        by_node.setdefault(frame, []).append((ns // 10 ** 6, names))
    plant_log = by_node['/fi/plant_emulator']
    assert plant_log[0] == (150, ['laser_noise@plant_emulator(std_m=0.0001)'])
    assert plant_log[-1] == (450, [])  # over at 0.15 + 0.3 s
    consumer_log = by_node['/fi/open_detector']
    assert consumer_log[0][0] == 200 and consumer_log[-1] == (400, [])
    assert ctl.last.fallback == ''  # the improved controller needs the detectors only


def test_a_fault_enabled_at_run_time_starts_at_the_next_sample_and_is_named():
    sc = Scenario(oil_temp_c=40.0, cycles=6, controller='paper-identified')
    with Graph(sc, 'lockstep', 'one', namespace='/fr') as g:
        log = _listen(g)
        plant, ctl = node(g, 'plant_emulator'), node(g, 'timing_controller')
        g.run(samples=300)
        r = plant.set_parameters([Parameter('fault.laser_bias.enabled', value=True),
                                  Parameter('fault.laser_bias.bias_m', value=0.3e-3)])
        assert all(x.successful for x in r)
        g.group.clock.extend(400)
        assert spin_until(g.executor, lambda: 'laser_bias' in ctl.faults.active, 30.0)
        # named within two engine cycles of the sample it started at (the monitor's own log
        # says at which sample; the run goes on in batches meanwhile)
        raised = [k for k, name, what, _ in ctl.monitor.log
                  if name == 'laser_bias' and what == 'raised']
        assert raised and 300 < raised[0] <= 300 + 2 * 120, raised
        assert 'damping_identifier' in ctl.degraded  # the identifier's input is faulty
        spin_until(g.executor, lambda: g.group.clock.done, 30.0)
        assert ctl.last.fallback == 'hold' and 'laser_bias' in ctl.last.reason
        spin_until(g.executor, lambda: any(n for f, _, n in log if f == '/fr/plant_emulator'),
                   5.0)
        assert ('/fr/plant_emulator', 300 * 10 ** 6, ['laser_bias@plant_emulator(bias_m=0.0003)']
                ) in log
        # off again: the fault ends, the monitor clears it (nothing latched)
        plant.set_parameters([Parameter('fault.laser_bias.enabled', value=False)])
        g.group.clock.extend(1500)
        assert spin_until(g.executor, lambda: 'laser_bias' not in ctl.faults.active, 30.0)


def test_run_time_fault_parameters_are_checked(context):
    from ceva_ros.nodes.group import build_group
    plant = build_group(context, ('plant_emulator',)).nodes[0]
    det = build_group(context, ('open_detector',)).nodes[0]
    try:
        r = plant.set_parameters([Parameter('fault.laser_noise.std_m', value=-1.0)])[0]
        assert not r.successful and 'std_m' in r.reason
        r = det.set_parameters([Parameter('fault.wire_drop.wires', value='laser_lift')])[0]
        assert not r.successful and "'laser_lift' is not an input" in r.reason
        r = det.set_parameters([Parameter('fault.wire_drop.wires', value='servo_command')])[0]
        assert r.successful
    finally:
        plant.destroy_node()
        det.destroy_node()


@pytest.mark.parametrize('text, words', [
    ('- {fault: laser_noise, std_m: -1}', ('entry 1', 'std_m')),
    ('- {fault: nope}', ('entry 1', 'nope')),
    ('- {fault: crash, target: plant_emulator, start_s: 0.1, duration_s: 0.1}',
     ('crash needs real time',)),
])
def test_bad_scenario_files_are_refused_naming_the_entry(tmp_path, text, words):
    path = tmp_path / 'bad.yaml'
    path.write_text(text + '\n')
    with pytest.raises(ValueError) as exc:
        Graph(Scenario(cycles=1), 'lockstep', 'one', faults_file=str(path))
    for w in words:
        assert w in str(exc.value)


def test_a_crash_needs_a_process_of_its_own(tmp_path):
    path = tmp_path / 'crash.yaml'
    path.write_text('- {fault: crash, target: plant_emulator, start_s: 0.1, duration_s: 0.1}\n')
    with pytest.raises(ValueError, match='no process of its own'):
        Graph(Scenario(cycles=1), 'realtime', 'one', faults_file=str(path))
    g = Graph(Scenario(cycles=1), 'realtime', 'each', faults_file=str(path))
    assert g.crashes == [[0.1, pytest.approx(0.2), 'plant_emulator', 'planned']]


def test_a_crash_in_the_scenario_kills_and_restarts_the_process(tmp_path):
    path = tmp_path / 'crash.yaml'
    path.write_text('- {fault: crash, target: damping_identifier, start_s: 0.3, '
                    'duration_s: 0.3}\n')
    # (30 cycles, 3.6 s: a loaded machine may run the harness's crash schedule a second late,
    # and the kill and the restart must still fall inside the run's samples)
    sc = Scenario(oil_temp_c=40.0, cycles=30, controller='open-loop')
    with Graph(sc, 'realtime', 'each', namespace='/fc', faults_file=str(path),
               watch=('b_hat',)) as g:
        g.run()
        assert [c[3] for c in g.crashes] == ['back']
        ks = sorted(g.collector.raw['b_hat'])
        gaps = [b - a for a, b in zip(ks, ks[1:]) if b - a > 1]
        assert gaps and max(gaps) >= 250  # the identifier was down for about 0.3 s
        assert ks[-1] - g.k0 > 900  # and back (its samples go on after the restart)
        windows = g.collector.diag['/fc/timing_controller']
        # reported in the window it happened in, however short (not only while active)
        assert any('b_hat_lost' in w.get('faults_in_window', '') for w in windows)
