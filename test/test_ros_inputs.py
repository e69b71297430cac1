"""
Input validation, /diagnostics and the plant's servo de-energising, in real time.

One private Context and one EventsExecutor per test; every wait is a bounded spin until a
condition holds (no sleeps).
"""

import math

from ceva_ros.nodes.plant_emulator import PlantEmulatorNode
from ceva_ros.ros import topics
from ceva_ros.ros.base_node import stamp_of
from ceva_ros.ros.timesource import spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

TS_NS = 1_000_000


@pytest.fixture
def graph():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = []
    ex = EventsExecutor(context=ctx)
    try:
        yield ctx, ex, nodes
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


class Bench(Node):
    """The test's side of the wires: publishes servo/command, listens to the plant."""

    def __init__(self, context):
        super().__init__('test_bench', context=context)
        t = topics.topic('servo_command')
        self.pub = self.create_publisher(t.msg_type, t.name, t.pub_qos)
        self.diag = []
        self.lift = []
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append,
                                 topics.DIAGNOSTICS_QOS)
        v = topics.topic('valve_state')
        self.create_subscription(v.msg_type, v.name, lambda m: self.lift.append(m.position[0]),
                                 v.sub_qos())
        self.volts = None
        self.last_k = -1
        self.timer = self.create_timer(1e-3, self._tick)

    def command(self, volts, names=('servo_valve',), effort=None):
        msg = JointState(name=list(names), effort=[volts] if effort is None else effort)
        now = self.get_clock().now().nanoseconds
        # one writer stamps each sample once and in order (a timer that fires twice within
        # one sample on a loaded machine must not stamp it twice: that reads as two writers)
        k = max((now + TS_NS // 2) // TS_NS, self.last_k + 1)
        self.last_k = k
        stamp_of(k, TS_NS, msg.header.stamp)
        self.pub.publish(msg)

    def _tick(self):
        if self.volts is not None:
            self.command(self.volts)

    def plant_status(self, fqn='/plant_emulator', first_with=None):
        """Return the newest status of ``fqn`` (the oldest with the key/value ``first_with``)."""
        for arr in (self.diag if first_with else reversed(self.diag)):
            for st in arr.status:
                values = {kv.key: kv.value for kv in st.values}
                if st.name == fqn and (not first_with or
                                       values.get(first_with[0]) == first_with[1]):
                    return st, values
        return None, {}


def make(ctx, ex, nodes):
    plant = PlantEmulatorNode(context=ctx, parameter_overrides=[
        Parameter('diagnostics_period_s', value=0.1), Parameter('input_timeout_s', value=0.02)])
    bench = Bench(ctx)
    nodes.extend([plant, bench])
    ex.add_node(plant)
    ex.add_node(bench)
    assert spin_until(ex, lambda: plant.command.subscription.get_publisher_count() > 0, 10.0)
    return plant, bench


def test_bad_messages_refused_counted_and_reported(graph):
    ctx, ex, nodes = graph
    plant, bench = make(ctx, ex, nodes)
    bad = [{'volts': math.nan}, {'volts': math.inf}, {'volts': 13.0},
           {'volts': 0.0, 'effort': [1.0, 2.0]}, {'volts': 0.0, 'names': ('other',)},
           {'volts': -1.0}]
    for b in bad:
        bench.command(**b)
    assert spin_until(ex, lambda: plant.refused_total() >= len(bad), 10.0)
    assert plant.refused_total() == len(bad)
    reasons = plant.command.refused
    assert reasons['non-finite value'] == 2
    assert reasons['servo command out of range'] == 2
    assert reasons['wrong length'] == 1 and reasons['wrong names'] == 1
    ticks = plant.ticks
    # the diagnostics window in which the refusals happened is at WARN, and says so
    assert spin_until(ex, lambda: bench.plant_status()[1].get('inputs_refused') == '6', 10.0)
    # the first window with all six (a loaded machine may have delivered a later one too)
    st, values = bench.plant_status(first_with=('inputs_refused', '6'))
    assert st.level == DiagnosticStatus.WARN and '6 input(s) refused' in st.message
    assert values['refused servo/command: wrong length'] == '1'
    # a later window without new refusals is OK again (the counts stay)
    n = len(bench.diag)
    assert spin_until(ex, lambda: len(bench.diag) > n and bench.plant_status()[0].level ==
                      DiagnosticStatus.OK, 10.0)
    assert bench.plant_status()[1]['inputs_refused'] == '6'
    assert spin_until(ex, lambda: plant.ticks > ticks + 5, 5.0)  # still running
    assert plant.tick_errors == 0
    assert plant.command.value == 0.0  # the last good value (the default)


def test_plant_deenergises_when_commands_stop(graph):
    ctx, ex, nodes = graph
    plant, bench = make(ctx, ex, nodes)
    bench.volts = 12.0
    assert spin_until(ex, lambda: plant.state_out.position[0] > 6e-3, 10.0), 'valve never opened'
    assert not plant.deenergised and not plant.faults.active
    bench.volts = None  # the controller dies
    assert spin_until(ex, lambda: plant.deenergised, 5.0)
    assert 'servo_command_lost' in plant.faults.active
    assert spin_until(ex, lambda: plant.state_out.position[0] < 0.05e-3, 5.0), 'not closed'
    assert spin_until(ex, lambda: 'servo_command_lost' in bench.plant_status()[1].get(
        'faults', ''), 5.0)
    st, values = bench.plant_status()
    assert st.level == DiagnosticStatus.ERROR and values['servo_deenergised'] == 'true'
    assert int(values['inputs_stale']) >= 1
    bench.volts = 0.0  # commands again: the fault clears
    assert spin_until(ex, lambda: not plant.faults.active, 5.0)


def _hand_ticked_plant(graph):
    """
    Return a plant emulator ticked by hand on a fake steady clock (no executor).

    Returns ``(plant, fake, deliver, k)``: ``fake[0]`` its steady ns, ``deliver(k, volts)``
    hands it a raw command stamped ``k``, ``k`` the wall clock's sample now.
    """
    import time
    from ceva_ros.ros.codec import JointCodec
    ctx, ex, nodes = graph
    plant = PlantEmulatorNode(context=ctx, parameter_overrides=[
        Parameter('input_timeout_s', value=0.02), Parameter('max_stamp_ahead_s', value=1.0)])
    nodes.append(plant)
    plant.group.clock._timer.cancel()
    fake = [0]
    plant._steady_ns = lambda: fake[0]
    codec = JointCodec(('servo_valve',), ('effort',))

    def deliver(k, volts):
        plant.command._on_raw(codec.pack(*divmod(k * TS_NS, 10 ** 9), (), (), (volts,)))
    return plant, fake, deliver, time.time_ns() // TS_NS


def test_a_stall_of_the_receiver_itself_is_not_a_lost_command(graph):
    """
    Stale needs input_timeout_s of wall time *and* of the node's own ticks without a message.

    The plant is ticked by hand on a fake steady clock (no executor): after a 60 ms freeze of
    its own process (one late tick) the command is still fresh; 21 ticks without a command
    later it is stale and the servo is de-energised.
    """
    plant, fake, send, k = _hand_ticked_plant(graph)

    def deliver(k):
        send(k, 12.0)

    deliver(k)
    plant.tick(k + 1, fake[0])
    assert plant.command.value == 12.0 and not plant.deenergised
    fake[0] += 60 * TS_NS  # the whole process froze for 60 ms
    plant.tick(k + 61, fake[0])
    assert not plant.deenergised and 'servo_command_lost' not in plant.faults.active
    for i in range(21):  # the process runs again, but no command arrives
        fake[0] += TS_NS
        plant.tick(k + 62 + i, fake[0])
    assert plant.deenergised and 'servo_command_lost' in plant.faults.active
    deliver(k + 83)  # commands again: fresh at once
    fake[0] += TS_NS
    plant.tick(k + 84, fake[0])
    assert not plant.deenergised


def test_an_input_that_never_arrives_is_a_fault_after_the_grace_and_clears_on_arrival(graph):
    """
    A node whose input never arrived (a producer that never started, a wire that never connected).

    Ticked by hand on a fake steady clock: no fault before NEVER_ARRIVED_S of both wall time and
    the node's own ticks, then ``servo_command_lost`` naming the topic and the grace, and the
    fault clears with the first command.
    """
    import time
    from ceva_ros.ros.codec import JointCodec
    from ceva_ros.ros.wires import NEVER_ARRIVED_S
    ctx, ex, nodes = graph
    plant = PlantEmulatorNode(context=ctx, parameter_overrides=[
        Parameter('max_stamp_ahead_s', value=10.0)])
    nodes.append(plant)
    plant.group.clock._timer.cancel()
    fake = [0]
    k0 = time.time_ns() // TS_NS
    grace = int(round(NEVER_ARRIVED_S / 1e-3))
    plant.tick(k0, fake[0])
    fake[0] += (grace + 10) * TS_NS  # a frozen process: wall time passed, its ticks did not
    plant.tick(k0 + 1, fake[0])
    assert 'servo_command_lost' not in plant.faults.active
    for i in range(2, grace - 5):
        plant.tick(k0 + i, fake[0] + i * TS_NS)
    assert 'servo_command_lost' not in plant.faults.active, 'raised before the grace'
    for i in range(grace - 5, grace + 5):
        plant.tick(k0 + i, fake[0] + i * TS_NS)
    text = plant.faults.active.get('servo_command_lost', '')
    assert 'since this node started' in text and 'servo/command' in text, text
    codec = JointCodec(('servo_valve',), ('effort',))
    k = k0 + grace + 5
    plant.command._on_raw(codec.pack(*divmod((k - 1) * TS_NS, 10 ** 9), (), (), (0.0,)))
    plant.tick(k, fake[0] + (grace + 5) * TS_NS)
    assert 'servo_command_lost' not in plant.faults.active


def test_a_fault_shorter_than_a_diagnostics_window_is_reported_in_it():
    from ceva_ros.ros.diagnostics import Faults
    f = Faults()
    f.set('b_hat_lost', 'gone')
    f.clear('b_hat_lost')
    assert f.take_window() == ['b_hat_lost'] and f.active == {}
    assert f.take_window() == []              # the next window: nothing happened in it
    f.set('tick', 'raised')
    assert f.take_window() == ['tick'] and f.take_window() == ['tick']  # active: every window
    assert f.events == 2


def test_a_late_sample_holds_the_newest_one_and_reports_its_age(graph):
    """
    The hold policy: at a tick whose input sample has not arrived, the newest one is held.

    The plant, ticked by hand: command samples k and k + 3 arrive, k + 1 and k + 2 do not;
    ticks k + 2 and k + 3 hold sample k (1 and 2 samples old), and /diagnostics reports 2
    late samples and the oldest hold, 2 samples.
    """
    plant, fake, deliver, k = _hand_ticked_plant(graph)

    def tick(k):
        fake[0] += TS_NS
        plant.tick(k, fake[0])
    deliver(k, 12.0)
    tick(k + 1)
    tick(k + 2)  # sample k + 1 is late: k held, 1 sample old
    tick(k + 3)  # k + 2 too: k held, 2 samples old
    assert plant.command.value == 12.0 and plant.command.value_sample == k
    deliver(k + 3, 6.0)
    tick(k + 4)
    assert plant.command.value == 6.0
    assert (plant.command.late, plant.command.held_age_max) == (2, 2)
    values = {kv.key: kv.value for kv in plant.diagnostic_status().values}
    assert values['late servo/command'] == '2'
    assert values['held_age_max servo/command'] == '2'


def test_a_best_effort_writer_drives_the_real_time_plant(graph):
    """
    A user's node publishing servo/command best effort (the sensor-data QoS) reaches the plant.

    Real-time inputs subscribe best effort, so a best-effort writer matches them (a reliable
    reader would not match it, and the valve would stay seated): 12 V opens the valve to
    its full lift, 0 V seats it again.
    """
    from rclpy.qos import qos_profile_sensor_data
    ctx, ex, nodes = graph
    plant = PlantEmulatorNode(context=ctx, parameter_overrides=[
        Parameter('input_timeout_s', value=0.05)])
    bench = Bench(ctx)
    t = topics.topic('servo_command')
    bench.destroy_publisher(bench.pub)
    bench.pub = bench.create_publisher(t.msg_type, t.name, qos_profile_sensor_data)
    nodes.extend([plant, bench])
    ex.add_node(plant)
    ex.add_node(bench)
    assert spin_until(ex, lambda: plant.command.subscription.get_publisher_count() > 0, 10.0)
    bench.volts = 12.0
    assert spin_until(ex, lambda: bench.lift and bench.lift[-1] > 7.0e-3, 10.0), \
        f'the valve did not open: lift {bench.lift[-1:] or "none"}'
    bench.volts = 0.0
    assert spin_until(ex, lambda: bench.lift[-1] <= 1e-6, 10.0)
