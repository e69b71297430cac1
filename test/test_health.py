"""
One health view: the aggregation logic, the health_monitor node and ``ceva-bench status``.

The aggregator (``ceva_ros.health``, no rclpy) is fed planted statuses at chosen times; the node
and the command run against planted bench nodes (each a plain rclpy node named like a bench
node, publishing its own ``/diagnostics`` status with the keys ``CevaNode`` publishes) in a
private Context, every wait a bounded spin until a condition holds. Staleness is judged on a
clock the test drives (``ManualClock``, ``_ViewClock``), never on a short wall-clock window: a
loaded machine that delays a planted node's status does not make it STALE, and a node the test
silences turns STALE as the test's clock runs on.
"""

import math
import threading
import time

from ceva_ros import cli
from ceva_ros.health import (
    ERROR, format_line, HealthAggregator, level_of, namespace_of, OK, STALE, WARN)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy


def values(rate='1000.0', skipped='0', faults=''):
    return {'achieved_rate_hz': rate, 'skipped_samples': skipped, 'faults': faults,
            'inputs_refused': '0'}


# --- the aggregation logic --------------------------------------------------------------------

def test_latest_status_per_node_and_worst_per_namespace():
    agg = HealthAggregator(stale_periods=3.0)
    agg.update('/cyl1/plant_emulator', OK, 'ok', values(), 0.0, '/cyl1')
    agg.update('/cyl1/timing_controller', WARN, '2 input(s) refused', values('999.5', '3'), 0.0,
               '/cyl1')
    agg.update('/cyl2/plant_emulator', b'\x02', 'fault: servo_command_lost',
               values('1000.0', '0', 'servo_command_lost: no command for 0.02 s'), 0.0, '/cyl2')
    agg.update('/cyl1/plant_emulator', ERROR, 'fault: tick', values(faults='tick: boom'), 0.5,
               '/cyl1')  # the latest status replaces the earlier one
    nodes = {n.name: n for n in agg.nodes(0.6)}
    assert sorted(nodes) == ['/cyl1/plant_emulator', '/cyl1/timing_controller',
                             '/cyl2/plant_emulator']
    plant = nodes['/cyl1/plant_emulator']
    assert (plant.level, plant.message, plant.faults) == (ERROR, 'fault: tick', 'tick: boom')
    ctrl = nodes['/cyl1/timing_controller']
    assert ctrl.level == WARN and ctrl.rate_hz == 999.5 and ctrl.skipped == 3
    summaries = {s.namespace: s for s in agg.namespaces(0.6)}
    assert summaries['/cyl1'].level == ERROR and summaries['/cyl1'].counts == {ERROR: 1, WARN: 1}
    assert summaries['/cyl1'].message.startswith('1 of 2 node(s) ERROR: /cyl1/plant_emulator')
    assert summaries['/cyl2'].level == ERROR
    assert agg.worst(0.6) == ERROR


def test_stale_after_a_few_of_the_nodes_own_periods():
    agg = HealthAggregator(stale_periods=3.0, default_period_s=1.0)
    for k in range(5):  # reports every 0.1 s
        agg.update('/b/fast', OK, 'ok', values(), 0.1 * k, '/b')
        agg.update('/b/slow', OK, 'ok', values(), 1.0 * k, '/b')
    assert agg.period_s('/b/fast') == pytest.approx(0.1)
    assert agg.period_s('/b/slow') == pytest.approx(1.0)
    # 0.4 + 3 * 0.1 = 0.7: fast is stale after it, slow (last at 4.0) is not
    at = {n.name: n for n in agg.nodes(4.05)}
    assert at['/b/fast'].level == STALE and at['/b/fast'].reported_level == OK
    assert at['/b/fast'].message.startswith('stale: no diagnostics for 3.6 s (last: OK ok)')
    assert at['/b/slow'].level == OK
    assert {n.name: n.level for n in agg.nodes(7.1)}['/b/slow'] == STALE
    agg.update('/b/fast', OK, 'ok', values(), 7.2, '/b')  # it came back
    assert {n.name: n.level for n in agg.nodes(7.25)}['/b/fast'] == OK
    assert agg.namespaces(7.25)[0].level == STALE  # slow still is


def test_first_status_uses_the_default_period():
    agg = HealthAggregator(stale_periods=3.0, default_period_s=1.0)
    agg.update('/n', OK, 'ok', {}, 10.0)
    assert agg.nodes(12.9)[0].level == OK
    assert agg.nodes(13.1)[0].level == STALE


def test_expected_node_that_never_reports_is_stale():
    agg = HealthAggregator()
    agg.expect('/ceva/ecu_timing_generator', 5.0, '/ceva')
    node = agg.nodes(5.5)[0]
    assert node.level == STALE and node.message.startswith('stale: no diagnostics received')
    agg.update('/ceva/ecu_timing_generator', OK, 'ok', values(), 6.0, '/ceva')
    node = agg.nodes(6.1)[0]
    assert node.level == OK and agg.period_s(node.name) == 1.0  # the wait was no period


def test_namespace_filter_forget_and_levels():
    agg = HealthAggregator(namespace='/cyl1', forget_s=10.0)
    assert agg.update('/cyl1/plant_emulator', OK, 'ok', {}, 0.0, '/cyl1')
    assert agg.update('/cyl1/intake/plant_emulator', OK, 'ok', {}, 0.0, '/cyl1/intake')
    assert not agg.update('/cyl10/plant_emulator', OK, 'ok', {}, 0.0, '/cyl10')
    assert not agg.update('/other', OK, 'ok', {}, 0.0, '/')
    assert not agg.update('', OK, 'ok', {}, 0.0)
    assert len(agg.nodes(1.0)) == 2 and agg.nodes(11.0) == []
    assert [level_of(x) for x in (b'\x00', b'\x01', b'\x02', b'\x03', 2, b'', 7, 'x')] == [
        OK, WARN, ERROR, STALE, ERROR, OK, ERROR, ERROR]
    assert namespace_of('/a/b/node') == '/a/b' and namespace_of('/node') == '/'
    assert namespace_of('/x/node', 'cyl') == '/cyl'
    with pytest.raises(ValueError):
        HealthAggregator(stale_periods=0)


def test_status_line_shows_level_rate_skipped_faults():
    agg = HealthAggregator()
    agg.update('/ceva/plant_emulator', ERROR, 'fault: servo_command_lost',
               values('998.2', '17', 'servo_command_lost: no command'), 0.0, '/ceva')
    agg.update('/ceva/odd', OK, 'ok', {'achieved_rate_hz': 'n/a'}, 0.0, '/ceva')
    lines = {n.name: format_line(n, 24) for n in agg.nodes(0.1)}
    line = lines['/ceva/plant_emulator']
    assert line.split()[:4] == ['ERROR', '/ceva/plant_emulator', '998.2', '17']
    assert 'servo_command_lost: no command' in line
    assert lines['/ceva/odd'].split()[:4] == ['OK', '/ceva/odd', '-', '-']
    assert math.isnan({n.name: n for n in agg.nodes(0.1)}['/ceva/odd'].rate_hz)


# --- planted bench nodes, the node and the command --------------------------------------------

class PlantedNode(Node):
    """A node publishing its own /diagnostics status (FQN, hardware_id = namespace)."""

    def __init__(self, context, name, namespace, level=DiagnosticStatus.OK, message='ok',
                 faults='', period=0.05):
        super().__init__(name, namespace=namespace, context=context,
                         start_parameter_services=False, enable_rosout=False)
        self.level, self.message, self.faults = level, message, faults
        self.silent = False
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self.create_timer(period, self._publish)

    def _publish(self):
        if self.silent:
            return
        st = DiagnosticStatus(name=self.get_fully_qualified_name(),
                              hardware_id=self.get_namespace(), level=self.level,
                              message=self.message)
        st.values = [KeyValue(key=k, value=v)
                     for k, v in values('1000.0', '2', self.faults).items()]
        self.pub.publish(DiagnosticArray(status=[st]))


@pytest.fixture
def planted(context):
    """Yield (context, executor, nodes list); the executor spins in a thread when asked."""
    ex = EventsExecutor(context=context)
    nodes = []
    stop = threading.Event()
    thread = []

    def spin_in_thread():
        def run():
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.05)
        t = threading.Thread(target=run, daemon=True)
        t.start()
        thread.append(t)

    try:
        yield context, ex, nodes, spin_in_thread
    finally:
        stop.set()
        for t in thread:
            t.join(5.0)
        ex.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()


class ManualClock:
    """A clock the test sets (seconds): the one the monitor or the command judges staleness on."""

    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def _spin_until(ex, condition, timeout=15.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        ex.spin_once(timeout_sec=0.05)
    return True


def test_health_monitor_aggregates_and_marks_stale(planted):
    from ceva_ros.nodes.health_monitor import HEALTH_QOS, HEALTH_TOPIC, HealthMonitor
    context, ex, nodes, _ = planted
    plant = PlantedNode(context, 'plant_emulator', '/hm')
    ctrl = PlantedNode(context, 'timing_controller', '/hm', DiagnosticStatus.ERROR,
                       'fault: ecu_lost', 'ecu_lost: no schedule')
    clock = ManualClock()  # stands still: every status arrives at 0, no node can be stale
    monitor = HealthMonitor(context=context, clock=clock, parameter_overrides=[
        Parameter('period_s', value=0.1), Parameter('stale_periods', value=4)])
    views = []
    listener = Node('listener', context=context)
    listener.create_subscription(DiagnosticArray, HEALTH_TOPIC, views.append, HEALTH_QOS)
    nodes.extend([plant, ctrl, monitor, listener])
    for n in nodes:
        ex.add_node(n)

    def latest():
        if not views:
            return {}
        return {st.name: st for st in views[-1].status}

    def both_seen():
        v = latest()
        return '/hm/plant_emulator' in v and '/hm/timing_controller' in v
    assert _spin_until(ex, both_seen), latest()
    v = latest()
    names = [st.name for st in views[-1].status]
    assert names.index('/hm') < names.index('/hm/plant_emulator')  # summary, then its nodes
    assert level_of(v['/hm'].level) == ERROR
    assert {kv.key: kv.value for kv in v['/hm'].values}['nodes'] == '2'
    assert level_of(v['/hm/plant_emulator'].level) == OK
    st = v['/hm/timing_controller']
    assert level_of(st.level) == ERROR and st.hardware_id == '/hm'
    kv = {k.key: k.value for k in st.values}
    assert kv['faults'] == 'ecu_lost: no schedule' and kv['achieved_rate_hz'] == '1000.0'
    assert kv['skipped_samples'] == '2' and kv['reported_level'] == 'ERROR'

    def plant_level():
        return level_of(latest().get('/hm/plant_emulator', DiagnosticStatus()).level)

    def stale_as_the_clock_runs():
        clock.t += 1.0  # a second of the monitor's clock per spin
        return plant_level() == STALE
    plant.silent = True  # its diagnostics stop: STALE after 4 of its periods on the clock
    assert _spin_until(ex, stale_as_the_clock_runs), latest()
    assert latest()['/hm/plant_emulator'].message.startswith('stale: no diagnostics')
    plant.silent = False  # the clock stands still again: its next status makes it OK
    assert _spin_until(ex, lambda: plant_level() == OK), latest()


def test_health_monitor_refuses_a_bad_parameter(context):
    from ceva_ros.nodes.health_monitor import HealthMonitor
    with pytest.raises(ValueError, match='period_s'):
        HealthMonitor(context=context, parameter_overrides=[Parameter('period_s', value=0.0)])


def _status(argv, capfd, clock=None):
    """Run ``ceva-bench status ARGV`` (on ``clock`` when given); return (rc, stdout, stderr)."""
    from ceva_ros.commands import status
    capfd.readouterr()
    if clock is None:
        rc = cli.main(['status'] + argv)
    else:
        rc = status.run(cli.build_parser().parse_args(['status'] + argv), clock=clock)
    out, err = capfd.readouterr()
    return rc, out, err


def test_status_prints_every_node_and_fails_on_error(planted, capfd):
    context, ex, nodes, spin = planted
    for n in (PlantedNode(context, 'plant_emulator', '/st'),
              PlantedNode(context, 'timing_controller', '/st', DiagnosticStatus.ERROR,
                          'fault: ecu_lost', 'ecu_lost: no schedule'),
              PlantedNode(context, 'plant_emulator', '/elsewhere')):
        nodes.append(n)
        ex.add_node(n)
    spin()
    clock = ManualClock()  # stands still: a late status on a loaded machine is no staleness
    rc, out, err = _status(['--namespace', '/st', '--timeout', '20'], capfd, clock)
    assert rc == 1, (out, err)
    lines = out.splitlines()
    assert lines[0].split()[:5] == ['LEVEL', 'NODE', 'RATE', 'Hz', 'SKIPPED']
    rows = {ln.split()[1]: ln.split() for ln in lines[1:] if ln.split()[1].startswith('/st/')}
    assert sorted(rows) == ['/st/plant_emulator', '/st/timing_controller']
    assert rows['/st/plant_emulator'][0] == 'OK' and rows['/st/plant_emulator'][2:4] == [
        '1000.0', '2']
    assert rows['/st/timing_controller'][0] == 'ERROR'
    assert 'ecu_lost: no schedule' in out and '/elsewhere' not in out
    assert lines[-1].startswith('/st: ERROR (1 of 2 node(s) ERROR')
    nodes[1].level, nodes[1].message, nodes[1].faults = DiagnosticStatus.OK, 'ok', ''
    rc, out, err = _status(['--namespace', '/st', '--timeout', '20'], capfd, clock)
    assert rc == 0, (out, err)
    assert out.splitlines()[-1].startswith('/st: OK')


class _SilenceAfterFirstView:
    """An output stream that silences a node once the first view is printed."""

    def __init__(self, node):
        self.node, self.text = node, []

    def write(self, text):
        self.text.append(text)
        if text.startswith('/wa:'):  # the namespace summary ends a view
            self.node.silent = True

    def flush(self):
        pass


class _ViewClock:
    """
    The command's clock in the watch test: it stands still while a view is listened for.

    It reads 0 up to the first view, 1e3 at the second and 1e6 at the third (it moves on when
    the command writes the blank line between two views). Up to the first view every status
    arrives at 0: no period is measured (the aggregator's default of 1 s), and however late a
    loaded machine delivers them the node is not stale. A status already on its way when the
    node was silenced arrives before the second view, or at worst at 1e3 (a period of 1e3):
    the third view is still far more than 3 of its periods past it.
    """

    def __init__(self, stream):
        self.stream = stream

    def __call__(self):
        gaps = sum(1 for text in self.stream.text if text == '\n')
        return (0.0, 1e3, 1e6)[min(gaps, 2)]


def test_status_watch_sees_a_node_go_stale(planted, capfd):
    from ceva_ros.commands import status
    context, ex, nodes, spin = planted
    node = PlantedNode(context, 'plant_emulator', '/wa', period=0.05)
    nodes.append(node)
    ex.add_node(node)
    spin()
    args = cli.build_parser().parse_args(['status', '--namespace', '/wa', '--timeout', '20',
                                          '--watch', '--views', '3', '--period', '1.0'])
    out = _SilenceAfterFirstView(node)
    rc = status.run(args, out=out, clock=_ViewClock(out))
    views = ''.join(out.text).split('LEVEL')[1:]
    assert len(views) == 3
    assert 'OK     /wa/plant_emulator' in views[0]
    assert 'STALE  /wa/plant_emulator' in views[2]  # > 3 of its periods without one
    assert rc == 1
    # a node that publishes but never reports within the timeout is STALE too (the timeout
    # leaves time for discovery on a loaded machine)
    rc, out, _ = _status(['--namespace', '/wa', '--timeout', '4'], capfd)
    assert rc == 1 and 'STALE  /wa/plant_emulator' in out and 'no diagnostics received' in out


def test_status_with_nobody_answering(capfd):
    rc, out, err = _status(['--namespace', '/nobody_here', '--timeout', '0.5'], capfd)
    assert rc == 1 and out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'no node answered on /diagnostics in namespace /nobody_here' in (
        lines[0])


def test_status_reads_the_health_monitor(planted, capfd):
    from ceva_ros.nodes.health_monitor import HealthMonitor
    context, ex, nodes, spin = planted
    clock = ManualClock()  # the monitor's and the command's: no node can be stale
    for n in (PlantedNode(context, 'plant_emulator', '/hs', DiagnosticStatus.WARN,
                          '1 input(s) refused'),
              HealthMonitor(context=context, clock=clock, parameter_overrides=[
                  Parameter('period_s', value=0.1)])):
        nodes.append(n)
        ex.add_node(n)
    spin()
    rc, out, err = _status(['--health', '--namespace', '/hs', '--timeout', '20'], capfd,
                           clock)
    assert rc == 0, (out, err)  # WARN is not a failure
    assert 'WARN   /hs/plant_emulator' in out and out.splitlines()[-1].startswith('/hs: WARN')
