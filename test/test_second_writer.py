"""
A second writer on an actuating wire is found from the data; its consumer goes safe at once.

An intruder publishes 12 V on ``servo/command`` on the sample grid beside the running
controller (real time, the paper's two processes; one process per node does not hold 1 kHz on
two cores, and its late commands seat the valve for their own reason). Two samples with
one stamp (or a stamp going back) are two writers: the plant emulator de-energises the servo
valve until there is one writer again, and the fault is on /diagnostics at once.
"""

import threading
import time

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from sensor_msgs.msg import JointState

NS = '/second_writer'
START, LENGTH = 1000, 3000  # the injection: samples after the release, how many
#: the valve may be open this long after the controller's command ended (its closing stroke)
CLOSING_SAMPLES = 30
#: goal: valve samples open outside the schedule during the injection
GOAL_OPEN_SAMPLES = 30


def _intruder(graph, done, stats, ns):
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('intruder', namespace=ns, context=ctx)
    pub = node.create_publisher(JointState, 'servo/command', topics.SIGNAL_PUB_QOS)
    layout = topics.topic('servo_command')
    msg = JointState(name=list(layout.channels), effort=[12.0])
    try:
        while graph.k0 is None and not done.is_set():
            done.wait(0.01)  # (until the graph releases sample 0, or the run ends)
        k0 = graph.k0
        first = last = None
        while not done.is_set():
            k = time.time_ns() // 1_000_000
            if k >= k0 + START + LENGTH:
                break
            if k >= k0 + START and k != last:
                msg.header.stamp.sec, ns = divmod(k * 1_000_000, 1_000_000_000)
                msg.header.stamp.nanosec = ns
                pub.publish(msg)
                first = k if first is None else first
                last = k
                stats['sent'] = stats.get('sent', 0) + 1
            done.wait(0.0002)  # (pacing: one message per 1 ms sample of the grid)
        stats['first'], stats['last'] = first, last
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_second_writer_on_servo_command_seats_the_valve():
    layout = 'bench'
    sc = Scenario(oil_temp_c=40.0, cycles=40, controller='open-loop')
    done, stats = threading.Event(), {}
    ns = f'{NS}_{layout}'
    with Graph(sc, 'realtime', layout, namespace=ns) as g:
        t = threading.Thread(target=_intruder, args=(g, done, stats, ns), daemon=True)
        t.start()
        try:
            g.run()
        finally:
            done.set()
            t.join(10)
        rows = g.trace()['rows']
        diag = g.collector.diag.get(f'{ns}/plant_emulator', [])
    assert stats.get('sent', 0) > 0.5 * LENGTH, stats  # (a loaded machine's thread: gaps)
    k0 = g.k0
    a, b = stats['first'] - k0, stats['last'] - k0
    # the samples the valve may be open: the controller's pulses and their closing strokes
    allowed = set()
    on = [r['command_v'] > 6.0 for r in rows]
    for i, o in enumerate(on):
        if o:
            allowed.update(range(i, i + CLOSING_SAMPLES + 1))
    outside = [r['k'] for r in rows if a <= r['k'] <= b + CLOSING_SAMPLES
               and r['lift'] > 0.5e-3 and r['k'] not in allowed]
    assert len(outside) <= GOAL_OPEN_SAMPLES, (len(outside), outside[:20])
    # the plant de-energised: nothing open outside the schedule after the first closing stroke
    # (where the intruder's thread paused for input_timeout_s, the one writer left is the
    # controller, and its own pulses may open the valve: inside the schedule)
    late = [k for k in outside if k > a + CLOSING_SAMPLES + 20]
    assert late == [], late[:20]
    faults = ' '.join(w.get('faults_in_window', '') + ' ' + w.get('faults', '') for w in diag)
    assert 'servo_command_second_writer' in faults, faults
    # and back to the schedule after it: the valve opens again on the controller's pulses
    after = [r for r in rows if r['k'] > b + 200]
    assert any(r['lift'] > 0.5e-3 for r in after)
