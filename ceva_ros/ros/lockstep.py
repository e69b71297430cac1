"""
Lockstep clock: every sample completed by every node before the next begins.

Protocol (topics in :mod:`ceva_ros.ros.topics`):

1. The clock publishes step ``k`` on ``/lockstep/step`` (``rosgraph_msgs/Clock``, reliable,
   keep_last 1000, volatile) and the same time on ``/clock`` (best effort, for
   ``use_sim_time``; it may be dropped, nothing depends on it).
2. A node in lockstep (``lockstep:=true``) queues step ``k``; it runs it once every input topic
   has delivered its message stamped ``k - 1`` (the first step needs none), so tick ``k`` uses
   exactly the inputs of sample ``k - 1``, as the offline bench loop does. It publishes its
   outputs stamped ``k`` and then acknowledges on ``/lockstep/ack`` (``sensor_msgs/
   TimeReference``: header.stamp = ``k * Ts``, source = node FQN).
   On a *scheduled* in-process bus (:class:`ceva_ros.ros.bus.LocalBus` with ``scheduled``,
   as the harness builds a one-process bus graph) the clock runs each step on every node
   itself and delivers the step's messages after all of them ran: the same semantics without
   step and ack messages (:meth:`LockstepClock._run_batch`).
3. Pipelined by a window of ``W`` steps (:data:`WINDOW`; 1 on the in-process bus and until
   the first step is complete, so that every node has matched the step topic): the clock
   keeps the steps ``k .. k + W - 1`` published, where ``k`` is the lowest step not yet
   acknowledged by every expected node; when ``k`` completes it publishes ``k + W``. A node
   runs its queued steps in order, each as soon as its inputs stamped ``k - 1`` are there, so
   the data dependencies alone order the work (nodes run in parallel, steps overlap) and every
   tick still sees exactly the inputs of sample ``k - 1``: the results do not depend on ``W``
   or on timing. An acknowledgement of ``k`` means "every step up to ``k`` done" (the clock
   keeps each node's highest); a node acknowledges every
   :data:`ceva_ros.ros.base_node.LOCKSTEP_ACK_EVERY`-th step and whenever it has run every
   step it received (so the last published step is always acknowledged: no deadlock).
4. If the acknowledgements of ``k`` do not all arrive within ``ack_timeout_s`` (0.1 s while no
   acknowledgement at all has arrived yet: discovery), the clock re-sends the published steps
   from ``k``; a node that has done a re-sent step already re-acknowledges its last step and
   does nothing else, so a lost message delays the graph but never changes its results.

Step and acknowledgement travel as the CDR bytes of :mod:`ceva_ros.ros.codec` (ordinary
``rosgraph_msgs/Clock`` / ``sensor_msgs/TimeReference`` on the wire; no message objects); on
the in-process bus as ``k`` and ``(k, source)`` (:mod:`ceva_ros.ros.bus`).

The 1 kHz signals are transient_local (lockstep subscribers too), so a subscriber that matched
late still receives the first samples: no result depends on how fast discovery was. The step
and ack topics are volatile, so a stale clock or node of another run cannot replay history into
this one (still: one lockstep graph per ROS domain).
"""

import time
from typing import Dict, Iterable, Optional, Set, Union

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.ros import topics
from ceva_ros.ros.base_node import NS_PER_S, stamp_ns
from ceva_ros.ros.codec import ClockCodec, InputRefused, TimeReferenceCodec
from ceva_ros.ros.params import SpecParameters
from rclpy.clock import Clock as RclClock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import TimeReference

#: Bus mode: steps run back to back in-process before the executor gets a turn.
BUS_BATCH = 20

#: Steps published ahead of the lowest unfinished one (DDS transport; the bus uses 1). Well
#: below the signals' keep_last depth (100), so no reader can fall out of a writer's history.
WINDOW = 8

CLOCK_SPECS = (
    ParamSpec('Ts', 1e-3, 's', 'sample time Ts of the graph (Table 1)', low=1e-5, high=1.0,
              read_only=True),
    ParamSpec('expected_nodes', 1, '1', 'number of distinct nodes that must acknowledge '
              'each step', low=1, high=1000, read_only=True),
    ParamSpec('start_sample', 0, '1', 'first step k0', low=0, high=2 ** 62, read_only=True),
    ParamSpec('samples', 0, '1', 'number of steps to run (0: until stopped)', low=0,
              high=2 ** 62, read_only=True),
    ParamSpec('ack_timeout_s', 1.0, 's', 're-send the step if not every ack arrived in this '
              'wall time', low=0.001, high=600.0, read_only=True),
    ParamSpec('publish_clock', True, '1', 'also publish /clock for use_sim_time',
              read_only=True),
)


class LockstepClock(Node):
    """
    The lockstep clock node (also used in-process by the harness).

    ``expected`` is either a number of distinct acknowledging nodes or the set of their FQNs.
    ``window``: steps kept published ahead (default :data:`WINDOW`; 1 with a ``bus``).
    ``run(n)`` lets it advance ``n`` more steps; ``done`` is True when the last allowed step has
    been acknowledged by all. Statistics: ``steps`` completed, ``resends``.
    """

    def __init__(self, node_name: str = 'lockstep_clock',
                 expected: Optional[Union[int, Iterable[str]]] = None, bus=None,
                 window: Optional[int] = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bus = bus
        # a scheduled bus: the clock runs every node's step itself (no step / ack messages)
        self.direct = bus is not None and getattr(bus, 'scheduled', False)
        self.window = 1 if bus is not None else max(1, WINDOW if window is None else window)
        self.params = SpecParameters(self, CLOCK_SPECS).values
        self.Ts = self.params['Ts']
        self.ts_ns = int(round(self.Ts * NS_PER_S))
        if expected is None:
            expected = self.params['expected_nodes']
        if isinstance(expected, int):
            self.expected_count = expected
            self.expected_names: Optional[Set[str]] = None
        else:
            self.expected_names = set(expected)
            self.expected_count = len(self.expected_names)
        self.k = self.params['start_sample']
        self.k0 = self.k
        self.limit: Optional[int] = None  # last step allowed to be published
        if self.params['samples']:
            self.limit = self.k0 + self.params['samples'] - 1
        self.steps = 0
        self.resends = 0
        self.published = False
        self.future: Optional[Future] = None
        self.done_by: Dict[str, int] = {}  # highest step each node acknowledged
        self.sent = self.k - 1  # highest step published
        self.sources: Set[str] = set()
        self._steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self._sent_ns = 0
        self._step_pub = self.create_publisher(
            Clock, topics.topic('lockstep_step').name, topics.LOCKSTEP_QOS)
        self._next = None
        if bus is not None:
            from ceva_ros.ros.bus import BusPublisher
            self._step_pub = BusPublisher(bus, self._step_pub, topics.topic('lockstep_step').name)
            # Bus mode: every BUS_BATCH steps the next step is published from the executor (a
            # re-armed timer; the EventsExecutor has no guard conditions), so that DDS
            # observers of this process get their turn before their keep_last(100) overflows.
            self._next = self.create_timer(1e-6, self._publish_next, clock=self._steady)
            self._next.cancel()
            self._batch = 0
        self._clock_pub = None
        if self.params['publish_clock']:
            self._clock_pub = self.create_publisher(
                Clock, topics.topic('clock').name, topics.CLOCK_QOS)
        if bus is not None:
            bus.subscribe(topics.topic('lockstep_ack').name, self._on_ack)
        else:
            self._ack_sub = self.create_subscription(
                TimeReference, topics.topic('lockstep_ack').name, self._on_ack,
                topics.LOCKSTEP_QOS, raw=True)
        timeout = self.params['ack_timeout_s']
        self._ack_timeout_ns = int(timeout * NS_PER_S)
        self._watchdog = self.create_timer(
            min(timeout / 2, 0.05), self._on_watchdog, clock=self._steady)

    @property
    def done(self) -> bool:
        """Return True when every allowed step has been acknowledged by all expected nodes."""
        return self.limit is not None and self.k > self.limit

    def run(self, n: int) -> Future:
        """
        Allow ``n`` more steps and publish the next one if the clock is idle.

        Returns a Future completed when the last allowed step has been acknowledged by all.
        """
        self.future = Future()
        if n <= 0 and self.done:
            self.future.set_result(self.k)
        if self.limit is None or self.k > self.limit:
            self.limit = self.k + n - 1
        else:
            self.limit += n
        self._release()
        return self.future

    def start(self) -> None:
        """Publish the first step (the node executable calls this at start-up)."""
        self._release()

    def _release(self) -> None:
        """Publish the steps of the window not yet published (up to ``limit``)."""
        if self.direct:
            if self.limit is None or self.k <= self.limit:
                self._next.reset()  # the steps run in batches from the executor
            return
        last = self.k + (self.window if self.steps else 1) - 1
        if self.limit is not None:
            last = min(last, self.limit)
        while self.sent < last:
            self._publish(self.sent + 1)

    def _publish(self, k: int) -> None:
        data = ClockCodec.pack(*divmod(k * self.ts_ns, NS_PER_S))
        if self.bus is not None:  # the bus carries k itself, DDS observers the message
            self._step_pub.publish(k, data)
        else:
            self._step_pub.publish(data)
        if self._clock_pub is not None:
            self._clock_pub.publish(data)
        self.sent = max(self.sent, k)
        self.published = True
        self._sent_ns = self._steady.now().nanoseconds

    def _complete(self, k: int) -> bool:
        done = self.done_by
        if self.expected_names is not None:
            return all(done.get(n, -1) >= k for n in self.expected_names)
        return sum(1 for v in done.values() if v >= k) >= self.expected_count

    def _on_ack(self, msg) -> None:
        if type(msg) is tuple:  # the bus carries (k, source)
            k, source = msg
        else:
            if type(msg) is bytes:
                try:
                    sec, nsec, _, _, source = TimeReferenceCodec.unpack(msg)
                except InputRefused:
                    return
                ns = sec * NS_PER_S + nsec
            else:
                ns, source = stamp_ns(msg.header.stamp), msg.source
            k = (ns + self.ts_ns // 2) // self.ts_ns
        if source not in self.sources:
            self.sources.add(source)
        if k <= self.done_by.get(source, -1):
            return  # a re-acknowledgement
        self.done_by[source] = k
        if k < self.k or not self._complete(self.k):
            return
        while True:  # self.k is complete
            self.steps += 1
            self.k += 1
            if (self.limit is not None and self.k > self.limit) or not self._complete(self.k):
                break
        self._sent_ns = self._steady.now().nanoseconds
        if self.limit is None or self.k <= self.limit:
            if self._next is not None:
                self._batch += 1
                if self._batch >= BUS_BATCH:
                    self._batch = 0
                    self._next.reset()
                    return
            self._release()
        elif self.future is not None and not self.future.done():
            self.future.set_result(self.k)

    def _publish_next(self) -> None:
        self._next.cancel()
        if self.direct:
            self._run_batch()
        else:
            self._release()

    def _run_batch(self) -> None:
        """
        Scheduled bus: run up to :data:`BUS_BATCH` steps, each on every node, then deliver.

        Every node runs step ``k`` with the deliveries of step ``k - 1`` (the bus holds the
        messages of step ``k`` until every node has run it), exactly what the acknowledged
        protocol guarantees, without its step and ack messages. ``/clock`` carries the batch's
        last step (once per batch). A node that cannot run its
        step (an input of ``k - 1`` missing) stops the clock; :meth:`missing` names it.
        """
        bus = self.bus
        k0 = self.k
        for _ in range(BUS_BATCH):
            if self.limit is not None and self.k > self.limit:
                break
            k = self.k
            bus.hold()
            try:
                ran = [node.step_lockstep(k) for node in bus.tickers]
            finally:
                bus.release()
            self.sent = k
            self.published = True
            if not all(ran):
                return  # stalled: run() times out and missing() says who
            self.k += 1
            self.steps += 1
        if self._clock_pub is not None and self.k > k0:
            # once per batch, the batch's last step: /clock is best effort and nothing in the
            # process depends on it (rclpy's TimeSource sees only a few per batch anyway)
            self._clock_pub.publish(ClockCodec.pack(*divmod((self.k - 1) * self.ts_ns,
                                                            NS_PER_S)))
        self._sent_ns = self._steady.now().nanoseconds
        if self.limit is None or self.k <= self.limit:
            self._next.reset()
        elif self.future is not None and not self.future.done():
            self.future.set_result(self.k)

    def missing(self) -> Set[str]:
        """Return the expected nodes (FQNs, when known) that have not acknowledged the step."""
        if self.direct:
            return {n.fqn for n in self.bus.tickers
                    if n._last_done is None or n._last_done < self.k}
        names = self.expected_names if self.expected_names is not None else self.sources
        return {n for n in names if self.done_by.get(n, -1) < self.k}

    def _on_watchdog(self) -> None:
        if self.direct or not self.published or self.done:
            return
        timeout = self._ack_timeout_ns
        if not self.sources:
            timeout = min(timeout, NS_PER_S // 10)
        if self._steady.now().nanoseconds - self._sent_ns > timeout:
            self.resends += 1
            for k in range(self.k, self.sent + 1):
                self._publish(k)


def spin_until(executor, condition, timeout_s: float, step_s: float = 0.05) -> bool:
    """
    Spin ``executor`` until ``condition()`` is true or ``timeout_s`` of wall time passed.

    Always with a finite ``spin_once`` timeout (the EventsExecutor otherwise hangs). Returns
    the final value of ``condition()``.
    """
    end = time.monotonic_ns() + int(timeout_s * NS_PER_S)  # rclpy's STEADY_TIME clock
    while not condition():
        if time.monotonic_ns() > end:
            return bool(condition())
        executor.spin_once(timeout_sec=step_s)
    return True


def run_lockstep(executor, clock: LockstepClock, samples: int, timeout_s: float) -> bool:
    """Let ``clock`` run ``samples`` more steps and spin until done (bounded by ``timeout_s``)."""
    future = clock.run(samples)
    executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    return clock.done
