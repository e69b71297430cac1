"""
The lockstep clock's pipelined window (docs/interfaces.md, lockstep protocol steps 3 and 4).

Acknowledgements are fed to the clock directly as the bytes a node publishes; the steps it
publishes are recorded from its step publisher. Private Context, no spinning needed.
"""

from ceva_ros.ros.codec import read_stamp, TimeReferenceCodec
from ceva_ros.ros.lockstep import LockstepClock
import pytest
import rclpy

TS_NS = 1_000_000


class _Recorder:
    def __init__(self):
        self.steps = []

    def publish(self, data):
        sec, nsec = read_stamp(data)
        self.steps.append((sec * 1_000_000_000 + nsec) // TS_NS)


@pytest.fixture
def clock():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = LockstepClock(context=ctx, expected=['/a', '/b'], window=4)
        node._step_pub = _Recorder()
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def ack(clock, source, k):
    sec, nsec = divmod(k * TS_NS, 1_000_000_000)
    clock._on_ack(TimeReferenceCodec(source).pack(sec, nsec, sec, nsec))


def test_window_opens_after_the_first_step_and_slides(clock):
    pub = clock._step_pub
    future = clock.run(20)
    assert pub.steps == [0]  # window 1 until every node matched and acknowledged
    ack(clock, '/a', 0)
    assert pub.steps == [0] and clock.k == 0 and clock.missing() == {'/b'}
    ack(clock, '/b', 0)
    assert clock.k == 1 and pub.steps == [0, 1, 2, 3, 4]  # steps k .. k + W - 1
    ack(clock, '/a', 3)  # an ack of 3 means 1, 2, 3 done
    ack(clock, '/b', 2)
    assert clock.k == 3 and pub.steps[-1] == 6
    ack(clock, '/b', 1)  # a re-acknowledgement changes nothing
    assert clock.k == 3 and clock.missing() == {'/b'}
    ack(clock, '/b', 3)
    assert clock.k == 4 and pub.steps == list(range(8))
    assert not future.done()
    while not clock.done:  # the nodes catch up with every published step
        last = pub.steps[-1]
        ack(clock, '/a', last)
        ack(clock, '/b', last)
    assert future.done() and future.result() == 20
    assert pub.steps == list(range(20))  # each step once, never past the allowed ones
    assert clock.steps == 20


def test_resend_repeats_the_published_window(clock):
    pub = clock._step_pub
    clock.run(10)
    ack(clock, '/a', 0)
    ack(clock, '/b', 0)
    ack(clock, '/a', 2)
    n = len(pub.steps)
    clock._sent_ns -= 10 * clock._ack_timeout_ns  # the acks of step 1 are overdue
    clock._on_watchdog()
    assert clock.resends == 1 and pub.steps[n:] == [1, 2, 3, 4]
