"""
A node's inputs and outputs: the bench's wires, in-process or across processes.

An :class:`Input` takes one topic of :mod:`ceva_ros.ros.topics`. When the topic's producing
block (:mod:`ceva_ros.core.wiring`) is a member of the node's process group it listens on the
group's :class:`ceva_ros.ros.bus.LocalBus` (the sample's messages, delivered after the sample);
otherwise it subscribes through DDS (raw CDR, decoded by :class:`ceva_ros.ros.codec.
JointCodec`). Both paths end in the same per-input buffer of ``(k, value)`` by sample index, and
at its tick ``k`` a node takes, from each input, the newest value stamped at most ``k - 1`` (the
one-sample wire): exactly ``k - 1`` unless that sample had not arrived in time, which a
cross-process input counts as a *late* sample (real time), and for which a lockstep group waits.

Cross-process inputs of one topic in one process share one DDS subscription (one delivery
per process, not per node), which the process group also polls directly right before a sample
(:meth:`ceva_ros.ros.group.ProcessGroup.poll`).

A message that cannot be used is refused and counted by reason (never raises): off the sample
grid, out of order, stamped ahead of the receiver's clock by more than ``max_stamp_ahead_s``
(refused, so it cannot block the messages that follow), stale on arrival, malformed, wrong
channel names or array length, non-finite or out of range (the topic's ``parse`` decides).

A :class:`JointOutput` publishes one signal: on the bus for in-process subscribers and, while
anything outside the group subscribes, through DDS as an ordinary ``sensor_msgs/JointState``.
"""

from collections import deque
from typing import Any, Callable, Dict, Optional

from ceva_ros.core.topology import wire as topology_wire
from ceva_ros.ros import topics
from ceva_ros.ros.codec import InputRefused, JointCodec, read_stamp
from ceva_ros.ros.diagnostics import Histogram, InputSnapshot
from ceva_ros.ros.duplicates import live_publishers
from ceva_ros.ros.signals import CANONICAL
from ceva_ros.ros.timebase import NS_PER_S
from sensor_msgs.msg import JointState

#: An input keeps at most this many samples not yet taken (a producer far ahead is refused
#: first by the ahead-of-clock check; this bounds the buffer whatever happens).
MAX_BUFFERED = 256


#: What :meth:`Input._decoded` returns for a message it refused.
_REFUSED = object()

#: An input without a good message this long after its node's first tick is lost: longer than
#: DDS discovery takes between processes on one machine (a fraction of a second to seconds).
NEVER_ARRIVED_S = 5.0


class Input:
    """
    One input topic of a node: a buffer by sample index, the value of the tick, refusals.

    ``parse(decoded)`` returns the value the node uses or raises :class:`InputRefused`.
    ``value`` is ``default`` until a good message arrived; ``value_sample`` is the wire sample
    index of ``value`` (None for the default); ``sample`` the newest accepted stamp.
    ``required``: a lockstep group waits for this input's sample ``k - 1`` before running
    ``k`` (every bench input is).
    """

    def __init__(self, node, key: str, parse: Callable[[Any], Any], default: Any,
                 required: bool = True):
        self.node = node
        self.topic = topics.topic(key)
        self.parse = parse
        self.default = default
        self.value = default
        self.value_sample: Optional[int] = None
        self.sample: Optional[int] = None
        self.received_ns: Optional[int] = None
        self.received_tick = 0
        self.required = required
        self.refused: Dict[str, int] = {}
        #: the stamp (sample index) of the newest message refused as ahead of the clock, and
        #: when (steady ns)
        self.ahead_sample: Optional[int] = None
        self.ahead_ns = 0
        self.accepted = 0
        self.late = 0
        #: the oldest a held sample was (samples): at a late tick the newest sample before is
        #: held, ``k - 1 - its stamp`` old (the hold policy, docs/your-controller.md)
        self.held_age_max = 0
        #: the group's sample-log list of this input's late samples (None: not recorded)
        self.gap_record = None
        #: Cross-process: one-hop latencies (ns) since the last diagnostics window, of the run.
        self.latency_ns: list = []
        self.latency_hist = Histogram()
        self.stale_events = 0
        self.was_fresh = False
        #: ``(taken at tick - 1, value, sample)`` by tick; injected wire faults (a
        #: :class:`ceva_ros.core.faults.FaultSet`) move, drop or repeat entries
        self.buffer: deque = deque()
        self._taken: Optional[int] = None
        #: a value was taken at this tick (a new message for the node)
        self.new = False
        self.wire_faults = None
        #: the wire monitor (:class:`ceva_ros.core.monitors.WireMonitor`), when on
        self.monitor = None
        self._arrived: list = []
        self._flagged: set = set()
        self.subscription = None
        self.cable = None
        self.fault = f'{key}_lost'
        #: a second writer was seen: the input is held lost up to this sample (None: one)
        self.mixed_until: Optional[int] = None
        self.mixed_fault = f'{key}_second_writer'
        self.mixed_events = 0
        self.safe_state = ''
        self.codec = None
        if self.topic.layout is not None:
            self.codec = JointCodec(self.topic.channels, self.topic.layout.fields)
        self.resolved = node.resolve_topic_name(self.topic.name)
        #: In-process: the producing block is a member of the node's process group.
        self.local = node.group.produces(self.topic.key)
        self._mode = node.mode
        #: the time mode keeps freshness per accepted message (real time; lockstep: not)
        self._track_accepted = getattr(node.mode, 'tracks_accepted', True)
        #: the input decodes as the topic's canonical decoder does (takes a bus value as is)
        self._canonical = CANONICAL.get(key) is parse
        if self.local:
            node.group.bus.subscribe(self.resolved, self._on_bus)
        else:
            #: the producer group's cable this input is fed from (None: the wire's own topic)
            self.cable = node.group.cable_in(node, self) if self.codec is not None else None
            if self.cable is not None:
                self.resolved = self.cable.resolved
                self.subscription = self.cable.subscription
            else:  # one DDS subscription per topic and process, shared by its inputs: raw
                # CDR bytes when the topic has a codec, else message objects
                raw = self.codec is not None
                self.subscription = node.group.dds_subscribe(
                    node, self.topic, self.resolved, raw, self._on_raw if raw else self._on_msg)

    @property
    def refused_total(self) -> int:
        """Messages refused on this input, all reasons."""
        return sum(self.refused.values())

    @property
    def producer(self) -> str:
        """Return the block that publishes this input (topic map)."""
        return self.topic.publisher

    def lost_text(self, never: bool = False) -> str:
        """
        Return the fault text while this input is lost: how long, from whom, safe state.

        ``never``: it never arrived since the node started (:meth:`never_arrived`).
        """
        if never:
            text = (f'no {self.topic.name} from {self.producer} since this node started '
                    f'({NEVER_ARRIVED_S:g} s)')
        else:
            timeout = self.node.input_timeout_ns / 1e9
            text = f'no {self.topic.name} from {self.producer} for {timeout:g} s'
        return f'{text}: {self.safe_state}' if self.safe_state else text

    def never_arrived(self, now_steady_ns: int) -> bool:
        """
        Real time: True when no good message arrived in the node's first ``NEVER_ARRIVED_S``.

        Both the wall time since the node's first tick and its own ticks must span it (as in
        :meth:`fresh`): a producer that never started, or a wire that never connected.
        """
        node = self.node
        first = node.first_tick_steady_ns
        if self.received_ns is not None or first is None:
            return False
        grace = int(NEVER_ARRIVED_S * 1e9)
        return now_steady_ns - first > grace and node.ticks * node.timebase.ts_ns > grace

    def refuse(self, reason: str) -> None:
        """Count one refused message."""
        self.refused[reason] = self.refused.get(reason, 0) + 1

    # -- arrival --------------------------------------------------------------------------------
    def _decoded(self, decoded):
        """Return ``parse(decoded)``, or :data:`_REFUSED` after counting why it was refused."""
        try:
            return self.parse(decoded)
        except InputRefused as exc:
            self.refuse(str(exc))
        except Exception as exc:  # a malformed message never crashes the node
            self.refuse(f'unusable ({type(exc).__name__})')
        return _REFUSED

    def _on_bus(self, k: int, decoded, value=None) -> None:
        if value is None or not self._canonical:
            value = self._decoded(decoded)
            if value is _REFUSED:
                return
        # _accept, for the in-process path (the freshness the time mode keeps, no poke)
        self.accepted += 1
        self.sample = k
        if self.wire_faults is None:
            self.buffer.append((k, value, k))
        else:
            self._deliver(k, value)
        if self._track_accepted:
            self._mode.on_accepted(self)

    def _on_raw(self, data: bytes) -> None:
        """Take a raw CDR message from another process (a topic with a codec)."""
        try:
            sec, nsec = read_stamp(data)
        except InputRefused as exc:
            self.refuse(str(exc))
            return
        except Exception as exc:  # a malformed message never crashes the node
            self.refuse(f'unusable ({type(exc).__name__})')
            return
        self._arrive(sec * NS_PER_S + nsec, data, self.codec.unpack)

    def _on_msg(self, msg) -> None:
        """Take a message object from another process (a topic without a codec)."""
        try:
            ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        except Exception as exc:  # a malformed message never crashes the node
            self.refuse(f'unusable ({type(exc).__name__})')
            return
        self._arrive(ns, msg, None)

    def arrive(self, ns: int, payload) -> None:
        """Take the wire's message stamped ``ns`` as its bus payload (from a cable)."""
        self._arrive(ns, payload, None)

    def _arrive(self, ns: int, msg, decode) -> None:
        node = self.node
        k = None
        try:
            k = node.timebase.sample(ns)
            if self.sample is not None and k <= self.sample:
                self._second_writer(k)
                raise InputRefused('out of order')
            self._mode.on_arrival(self, ns)
            node.check_stamp(k, ns)
            value = self.parse(decode(msg) if decode is not None else msg)
        except InputRefused as exc:
            reason = str(exc)
            if reason == 'ahead of clock':  # (lockstep: a graph that runs already?)
                self.ahead_sample = max(k, self.ahead_sample or k)
                self.ahead_ns = node._steady_ns()
            self.refuse(reason)
            return
        except Exception as exc:  # a malformed message never crashes the node
            self.refuse(f'unusable ({type(exc).__name__})')
            return
        self._accept(k, value)

    def _second_writer(self, k: int) -> None:
        """
        Take a message stamped ``k`` at or before the newest one as a second writer's.

        One writer stamps each sample once and in order; two samples with one stamp, or a
        stamp going back, mean another process writes the wire too, and the data mixes both.
        The input is then held lost (the consumer's safe state: the plant de-energises the
        servo valve) until ``input_timeout_s`` has passed without a mixed sample and the graph
        shows one publisher of the topic again (a writer that pauses does not get a sample
        through when it resumes); the fault
        ``<wire>_second_writer`` is raised at ERROR (/diagnostics on change: at once).
        """
        node = self.node
        hold = max(1, node.input_timeout_ns // node.ts_ns)
        first = self.mixed_until is None
        self.mixed_until = max(self.sample, k) + hold
        self.mixed_events += 1
        if first:
            node.faults.set(self.mixed_fault, f'two writers on {self.topic.name} ({k} stamped '
                            f'again at or before {self.sample}): '
                            f'{self.safe_state or "input held lost"} until one writer again')

    def _store(self, k: int, value) -> None:
        """Buffer sample ``k``: taken at tick ``k + 1``, or as the injected wire faults say."""
        if self.wire_faults is None:
            self.buffer.append((k, value, k))
        else:
            self._deliver(k, value)

    def _deliver(self, k: int, value) -> None:
        """Buffer sample ``k`` as the injected wire faults deliver it (dropped, delayed, twice)."""
        buf = self.buffer
        for arrival, v in self.wire_faults.deliveries(self.topic.key, k, value):
            entry = (arrival - 1, v, k)  # taken at tick ``arrival``: as if stamped arrival - 1
            i = len(buf)
            while i and buf[i - 1][0] > entry[0]:
                i -= 1
            buf.insert(i, entry)

    def _accept(self, k: int, value) -> None:
        self.accepted += 1
        self.sample = k
        buf = self.buffer
        self._store(k, value)
        if len(buf) > MAX_BUFFERED:
            buf.popleft()
        self.received_ns = self.node._steady_ns()
        self.received_tick = self.node.ticks
        if not self.local:
            self.node.group.input_arrived()

    def linkable(self) -> bool:
        """
        Return True when the group may hand this input its producer's value after each sample.

        In-process, decoded with the topic's canonical decoder, and no injected wire fault
        or wire monitor (those need the buffer by sample: :meth:`_deliver`, :meth:`_watch`).
        """
        return self.local and self._canonical and self.wire_faults is None and \
            self.monitor is None

    def drain(self, k: Optional[int]) -> None:
        """
        Leave the buffer for a link, after sample ``k``: take what tick ``k + 1`` would take.

        What the bus delivered up to sample ``k`` becomes the value; a delivery held for a
        later tick (an injected delay that is gone now) is dropped.
        """
        buf = self.buffer
        if k is not None:
            self.take(k + 1)
        buf.clear()

    def take_linked(self, k: int, payload) -> None:
        """
        Take sample ``k`` of a linked output whose publisher gave no value: decode ``payload``.

        As the bus path would (refused and counted, or accepted); the value is current at once
        (the group calls this after sample ``k``, for tick ``k + 1``).
        """
        self.new = False
        value = self._decoded(payload)
        if value is _REFUSED:
            return
        self.accepted += 1
        self.value = value
        self.sample = self.value_sample = k
        self.new = True
        if self._track_accepted:
            self._mode.on_accepted(self)

    # -- at the tick ----------------------------------------------------------------------------
    def take(self, k: int) -> None:
        """
        Tick ``k``: make ``value`` the newest sample stamped at most ``k - 1``.

        A cross-process input whose sample ``k - 1`` is not there (after its first one
        arrived) counts one late sample; the value then stays the newest one before.
        """
        buf = self.buffer
        want = k - 1
        monitor = self.monitor
        self.new = False
        if self.mixed_until is not None and k > self.mixed_until:
            node = self.node
            if node.count_publishers(self.resolved) > 1 and \
                    live_publishers(node, self.resolved) > 1:  # the other writer is still there
                self.mixed_until = k + max(1, node.input_timeout_ns // node.ts_ns)
            else:  # one writer again
                self.mixed_until = None
                node.faults.clear(self.mixed_fault)
        while buf and buf[0][0] <= want:
            self._taken, self.value, self.value_sample = buf.popleft()
            self.new = True
            if monitor is not None:
                self._arrived.append(self.value_sample)
        if self._taken is not None and self._taken != want and not self.local:
            self.late += 1
            age = want - self.value_sample
            if age > self.held_age_max:
                self.held_age_max = age
            if self.gap_record is not None:
                self.gap_record(k)
        if monitor is not None:
            self._watch(k)

    def _watch(self, k: int) -> None:
        """Tick ``k`` of the wire monitor: its faults become the node's (lost: the node's own)."""
        found = self.monitor.update(k, self._arrived)
        self._arrived = []
        faults = self.node.faults
        now = {n: t for n, t in found.items() if not n.endswith('_lost')}
        for name in self._flagged - set(now):
            faults.clear(name)
        for name, text in now.items():
            faults.set(name, text)
        self._flagged = set(now)

    def ready(self, k: int) -> bool:
        """Lockstep: True when sample ``k - 1`` has arrived (or the input is not required)."""
        return not self.required or (self.sample is not None and self.sample >= k - 1)

    def snapshot(self, now_steady_ns: int) -> InputSnapshot:
        """Return what the input says of itself for a diagnostics window; start the next."""
        lat, self.latency_ns = tuple(self.latency_ns), []
        return InputSnapshot(
            topic=self.topic.name, local=self.local, refused=tuple(sorted(self.refused.items())),
            late=self.late, held_age_max=self.held_age_max,
            latency_p99_run_ms=self.latency_hist.percentile_ms(0.99), latency_window_ns=lat,
            fresh=self._mode.freshness(self, now_steady_ns),
            stale_events=self.stale_events,
            via=self.cable.topic.name if self.cable is not None else '')

    def fresh(self, now_steady_ns: int) -> bool:
        """
        Real time: True unless no good message arrived for ``input_timeout_s``.

        Stale needs both: ``input_timeout_s`` of wall time since the last good message, and
        the node's own ticks since then spanning ``input_timeout_s`` (``ticks * Ts``). A stall
        of the receiving process itself (every node of it frozen for tens of ms, then one late
        tick before the queued messages are taken) is therefore not taken for a lost sender;
        a sender that stopped is still caught after ``input_timeout_s`` of ticking.
        """
        if self.received_ns is None:
            return False
        node = self.node
        timeout = node.input_timeout_ns
        if now_steady_ns - self.received_ns <= timeout:
            return True
        return (node.ticks - self.received_tick) * node.timebase.ts_ns <= timeout


class WhileSubscribed:
    """
    Whether a publisher's messages go to DDS now: while a reader is matched, or ``always``.

    Checked at the first message, then every :attr:`CHECK_MESSAGES` (an observer must be
    matched before the samples it wants: a harness or recorder is, before a run's first
    sample; one that joins later misses at most that many). The bound pybind method is the
    same query as ``get_subscription_count()`` at a tenth of the cost.
    """

    CHECK_MESSAGES = 50

    def __init__(self, publisher, always: bool = False):
        self._matched = (lambda: 1) if always else publisher.handle.get_subscription_count
        self._count = 0
        self._open = True

    def now(self) -> bool:
        """Return True when this message goes to DDS."""
        if self._count <= 0:
            self._open = self._matched() > 0
            self._count = self.CHECK_MESSAGES
        self._count -= 1
        return self._open


class JointOutput:
    """
    A ``sensor_msgs/JointState`` publisher of one signal of :mod:`topics`.

    ``position`` / ``velocity`` / ``effort`` are the message's arrays (one entry per joint,
    zeros). A node sets values by channel name, ``out['K'] = 2.0`` (see the topic's
    :class:`ceva_ros.ros.topics.Layout`), or by index on the arrays in a hot path, and calls
    ``out.publish(k)``.
    """

    def __init__(self, node, key: str):
        self.node = node
        self.topic = topics.topic(key)
        self.layout = self.topic.layout
        fields = self.layout.fields
        self.codec = JointCodec(self.topic.channels, fields)
        self._pack = self.codec.pack
        n = len(self.topic.channels)
        self.position = [0.0] * n if 'position' in fields else []
        self.velocity = [0.0] * n if 'velocity' in fields else []
        self.effort = [0.0] * n if 'effort' in fields else []
        self.resolved = node.resolve_topic_name(self.topic.name)
        self.bus = node.group.bus
        self.publisher = node.create_publisher(self.topic.msg_type, self.topic.name,
                                               self.topic.pub_qos)
        self.published = 0
        #: the group's sample log's append for this wire (None: not recorded)
        self.record = None
        wire = topology_wire(key)
        #: the group sends this wire on its cable too (:mod:`ceva_ros.ros.cable`)
        self.cabled = False
        # in lockstep a wire a block of another process takes from this topic is always
        # published: its transient_local history is what a consumer that matches late
        # (discovery) starts from
        self._dds = WhileSubscribed(self.publisher, bool(
            node.lockstep and wire is not None
            and node.group.own_topic_readers(node, key, wire.consumers)))
        self._ts_ns = node.timebase.ts_ns
        self._bus_subscribers = self.bus.subscribers
        #: the in-process inputs the group feeds from this output by value after each sample
        #: (:meth:`ceva_ros.ros.group.ProcessGroup.relink`); ``sent_*``: the last publish
        self.links: tuple = ()
        self.sent_k: Optional[int] = None
        self.sent_value = None
        self.sent_payload = None
        node.outputs[key] = self

    def __setitem__(self, name: str, value: float) -> None:
        """Set channel ``name`` (of the topic's layout) to ``value``."""
        ch = self.layout.channel(name)
        getattr(self, ch.field)[ch.index] = value

    def __getitem__(self, name: str) -> float:
        """Return the current value of channel ``name``."""
        ch = self.layout.channel(name)
        return getattr(self, ch.field)[ch.index]

    def message(self, k: int) -> JointState:
        """Return sample ``k`` as a ``JointState`` object (tests, tools)."""
        msg = JointState(name=list(self.topic.channels), position=list(self.position),
                         velocity=list(self.velocity), effort=list(self.effort))
        msg.header.stamp = self.node.timebase.stamp(k)
        return msg

    def publish(self, k: int, value=None) -> None:
        """
        Stamp with ``k * Ts`` and publish on the bus and, if subscribed, through DDS.

        ``value``: what the topic's canonical decoder makes of this message (a float signal's
        one value), for the in-process inputs that decode with it (see :mod:`ceva_ros.ros.bus`).
        """
        sec, nsec = divmod(k * self._ts_ns, NS_PER_S)
        payload = (sec, nsec, tuple(self.position), tuple(self.velocity), tuple(self.effort))
        self.published += 1
        record = self.record
        if record is not None:
            record(payload)
        if self.links or self.cabled:  # (the group hands it on after the sample)
            self.sent_k = k
            self.sent_value = value
            self.sent_payload = payload
        cbs = self._bus_subscribers.get(self.resolved)
        if cbs:  # (straight into the consumers' buffers: each takes it at its tick k + 1)
            for cb in cbs:
                cb(k, payload, value)
        if self._dds.now():
            self.publisher.publish(self._pack(*payload))
