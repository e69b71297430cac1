"""
In-process transport for a whole graph in one process (rclpy has no intra-process comms).

With a :class:`LocalBus` passed to every node of one process (``bus=`` of
:class:`ceva_ros.ros.base_node.CevaNode` and :class:`ceva_ros.ros.lockstep.LockstepClock`), a
publish hands the payload to the in-process subscribers of the same resolved topic through
one FIFO queue (drained by the outermost publisher, so callbacks never re-enter), and goes to
DDS only when some other subscriber exists (a recorder, a plot, another process). Stamps,
validation and the lockstep protocol are unchanged; only the transport (and the
serialization) is skipped.

Bus payloads are immutable Python values, already decoded (nothing is copied per subscriber):

* a 1 kHz ``JointState`` signal: the tuple ``(sec, nsec, position, velocity, effort)`` of
  :meth:`ceva_ros.ros.codec.JointCodec.unpack` (channel names are right by construction);
* ``/lockstep/step``: the step index ``k`` (an int);
* ``/lockstep/ack``: ``(k, source)``;
* anything else (events, diagnostics): the message object, which its publisher does not touch
  again before the deliveries ran (the FIFO guarantees it for the lockstep protocol).

DDS subscribers of the same topics receive ordinary serialized messages.
"""

from collections import deque
from typing import Callable, Dict, List


class LocalBus:
    """
    FIFO in-process delivery by resolved topic name.

    ``scheduled``: real time, the nodes register in ``tickers`` instead of creating their own
    timers, and one :class:`ceva_ros.ros.scheduler.SampleScheduler` ticks them all per sample
    between :meth:`hold` and :meth:`release` (deliveries after every tick of the sample).
    """

    def __init__(self, scheduled: bool = False):
        self.subscribers: Dict[str, List[Callable]] = {}
        self.queue: deque = deque()
        self.draining = False
        self.delivered = 0
        self.scheduled = scheduled
        self.tickers: list = []

    def hold(self) -> None:
        """Queue deliveries without running them until :meth:`release`."""
        self.draining = True

    def release(self) -> None:
        """Run the deliveries queued since :meth:`hold`."""
        self.draining = False
        self.drain()

    def subscribe(self, topic: str, callback: Callable) -> None:
        """Register ``callback(msg)`` for the resolved topic name."""
        self.subscribers.setdefault(topic, []).append(callback)

    def unsubscribe_all(self, callbacks) -> None:
        """Remove the given callbacks (a node being destroyed)."""
        drop = set(map(id, callbacks))
        for topic, cbs in self.subscribers.items():
            cbs[:] = [cb for cb in cbs if id(cb) not in drop]

    def publish(self, topic: str, msg) -> None:
        """Queue ``msg`` for every in-process subscriber of ``topic`` and drain the queue."""
        for cb in self.subscribers.get(topic, ()):
            self.queue.append((cb, msg))
        self.drain()

    def drain(self) -> None:
        """Run queued deliveries in order (no-op when already draining higher up the stack)."""
        if self.draining:
            return
        self.draining = True
        try:
            q = self.queue
            while q:
                cb, msg = q.popleft()
                self.delivered += 1
                cb(msg)
        finally:
            self.draining = False


class BusPublisher:
    """
    A DDS publisher that also delivers in-process through a :class:`LocalBus`.

    It publishes to DDS only while DDS subscribers are matched (checked at every publish while
    none is, then every 50 publishes): an observer must be matched before the samples it wants,
    since an unpublished sample leaves no transient_local history. A bus graph runs as fast as
    the CPU allows; a DDS observer that falls more than the QoS depth (100 samples) behind
    loses samples, so an in-process observer that needs every sample subscribes on the bus.
    """

    def __init__(self, bus: LocalBus, publisher, topic: str):
        self.bus = bus
        self.publisher = publisher
        self.topic = topic
        self._count = 0
        self._dds = True
        # rclpy's get_subscription_count() wraps this call in the handle's context manager
        # (2-3 us); the bound pybind method is the same query at a tenth of the cost.
        self._matched = publisher.handle.get_subscription_count

    def publish(self, msg, wire=None) -> None:
        """
        Deliver ``msg`` in-process, and through DDS if anything outside the bus subscribes.

        ``wire``: what DDS gets instead of ``msg`` (CDR bytes, or a callable returning them,
        called only when DDS subscribers exist); default ``msg`` itself.
        """
        if self._count <= 0 or not self._dds:
            self._dds = self._matched() > 0
            self._count = 50
        self._count -= 1
        if self._dds:
            if wire is None:
                self.publisher.publish(msg)
            else:
                self.publisher.publish(wire() if callable(wire) else wire)
        self.bus.publish(self.topic, msg)

    def get_subscription_count(self) -> int:
        """DDS subscriptions (other processes / non-bus nodes)."""
        return self.publisher.get_subscription_count()
