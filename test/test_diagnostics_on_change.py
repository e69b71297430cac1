"""/diagnostics on change: a fault a node raises is published at once, not at the next period."""

import time

from ceva_ros.nodes.plant_emulator import PlantEmulatorNode
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

PERIOD_S = 10.0  # the node's diagnostics period: far longer than the test waits


def test_a_new_fault_goes_out_at_once(context):
    node = PlantEmulatorNode(context=context, namespace='/on_change', parameter_overrides=[
        Parameter('diagnostics_period_s', value=PERIOD_S)])
    ex = EventsExecutor(context=context)
    got = []
    listener = node.create_subscription(
        DiagnosticArray, topics.topic('diagnostics').name,
        lambda m: got.extend((time.monotonic(), st.values) for st in m.status),
        topics.DIAGNOSTICS_QOS)
    try:
        ex.add_node(node)
        assert spin_until(ex, lambda: node.count_subscribers('/diagnostics') >= 1, 10.0)
        spin_until(ex, lambda: False, 0.2)
        t0 = time.monotonic()
        node.set_fault('planted', 'a fault planted by the test')
        assert spin_until(ex, lambda: any(
            any(kv.key == 'faults' and 'planted' in kv.value for kv in values)
            for _, values in got), PERIOD_S / 2)
        first = min(t for t, values in got
                    if any(kv.key == 'faults' and 'planted' in kv.value for kv in values))
        assert first - t0 < PERIOD_S / 2
        n = len(got)
        node.set_fault('planted', 'the same fault, new text')  # not a change of faults
        spin_until(ex, lambda: False, 0.3)
        assert len(got) == n
    finally:
        node.destroy_subscription(listener)
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
