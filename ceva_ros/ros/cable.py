"""
The cable between process groups: what a group sends to the others, one message per sample.

The paper's bench joins its emulated hardware and its MicroAutoBox with one I/O cable; here a
process group that sends two or more 1 kHz wires to the other groups of its layout (the
hardware group: ``laser/lift`` and both detector states) sends them together on its cable
``_cable/<its first block>``, one ``sensor_msgs/JointState`` per sample, and the groups that
consume them take them from it. On this 2-core machine a message between processes costs
about the same whatever it carries (a loopback send and the wake-up of the receiver), so one
message instead of three is what the cross-process rounds of lockstep and the late samples of
real time are made of (docs/benchmarks.md).

Nothing else changes: every wire keeps its own topic, published for whoever subscribes to it
(``ros2 topic echo``, a recorder, a user's node of its own in another process: in lockstep a
wire with a consumer that no group of the layout holds is published on every sample, as
before); its stamps, checks, late-sample accounting and faults are those of the wire, at
the consumer. The cable is a hidden topic (its name starts with ``_``), so ``ros2 topic list``
leaves it out.

A group knows the layout from its ``cable_layout`` parameter (the harness and ``ceva-bench
run`` set it; both sides of a cable must give the same one). The message's joints are, per wire
in topology order, ``<wire>/k`` (position: the sample the wire's value is of, -1 when the
producer did not publish the wire at this sample) and ``<wire>/<channel>`` for each of the
wire's channels (position, velocity and effort: the wire's arrays, zeros where it has none).
"""

from typing import Dict, List, Optional, Sequence, Tuple

from ceva_ros.core.topology import cable_name
from ceva_ros.ros import topics
from ceva_ros.ros.codec import InputRefused, JointCodec
from ceva_ros.ros.timebase import NS_PER_S
from ceva_ros.ros.wires import WhileSubscribed

_FIELDS = ('position', 'velocity', 'effort')


def cable_topic(group: Tuple[str, ...], keys: Sequence[str]) -> topics.Topic:
    """Return the topic of ``group``'s cable carrying wires ``keys`` (not in the topic map)."""
    from sensor_msgs.msg import JointState
    consumers = sorted({c for k in keys for c in topics.topic(k).subscribers})
    return topics.Topic(
        key=f'cable_{group[0]}', name=cable_name(group), msg_type=JointState, rate='1 kHz',
        qos='signal', publisher=','.join(group), subscribers=tuple(consumers),
        content='the cable of a process group: ' + ', '.join(
            topics.topic(k).name for k in keys) + ' in one message per sample', wire='')


class CableLayout:
    """
    The joints of one cable: per wire, its ``/k`` joint and its channels (module docstring).

    ``slots``: per wire ``(key, offset of its /k joint, channels, fields it carries)``.
    """

    def __init__(self, keys: Sequence[str]):
        self.keys = tuple(keys)
        names: List[str] = []
        self.slots = []
        for key in self.keys:
            t = topics.topic(key)
            self.slots.append((key, len(names), len(t.channels), tuple(
                f in t.layout.fields for f in _FIELDS)))
            names.append(f'{key}/k')
            names += [f'{key}/{c}' for c in t.channels]
        self.codec = JointCodec(names, _FIELDS)
        self.size = len(names)
        self._zeros = {n: (0.0,) * n for _k, _o, n, _f in self.slots}

    def pack(self, k: int, ts_ns: int, sent) -> Optional[bytes]:
        """
        Return the cable message of sample ``k``, or None when no wire has a value of ``k``.

        ``sent``: per wire (in :attr:`keys` order) ``(sample, payload)`` of its last publish,
        the payload as :meth:`ceva_ros.ros.wires.JointOutput.publish` makes it.
        """
        pos: list = []
        vel: list = []
        eff: list = []
        any_sent = False
        zeros = self._zeros
        for (sample, payload), (_key, _off, n, (hp, hv, he)) in zip(sent, self.slots):
            z = zeros[n]
            if sample == k:
                any_sent = True
                _s, _ns, p, v, e = payload
                pos.append(float(k))
                pos.extend(p if hp else z)
                vel.append(0.0)
                vel.extend(v if hv else z)
                eff.append(0.0)
                eff.extend(e if he else z)
            else:
                pos.append(-1.0)
                pos.extend(z)
                vel.append(0.0)
                vel.extend(z)
                eff.append(0.0)
                eff.extend(z)
        if not any_sent:
            return None
        sec, nsec = divmod(k * ts_ns, NS_PER_S)
        return self.codec.pack(sec, nsec, pos, vel, eff)

    def split(self, data: bytes) -> List[Tuple[str, int, tuple]]:
        """
        Return ``(wire, stamp ns, payload)`` of every wire a cable message has a value of.

        Each payload is what the wire's own message decodes to (``JointCodec.unpack``).
        Raises :class:`ceva_ros.ros.codec.InputRefused` for a message of another layout.
        """
        sec, nsec, pos, vel, eff = self.codec.unpack(data)
        if len(pos) != self.size or len(vel) != self.size or len(eff) != self.size:
            raise InputRefused('wrong length')
        ns = sec * NS_PER_S + nsec
        out = []
        for key, off, n, (hp, hv, he) in self.slots:
            if pos[off] < 0.0:
                continue
            a, b = off + 1, off + 1 + n
            out.append((key, ns, (sec, nsec, pos[a:b] if hp else (), vel[a:b] if hv else (),
                                  eff[a:b] if he else ())))
        return out


class CableOut:
    """
    A group's cable, sent after each sample from what its outputs published at it.

    ``outputs``: the :class:`ceva_ros.ros.wires.JointOutput` of each wire of the cable.
    """

    def __init__(self, node, group: Tuple[str, ...], keys: Sequence[str], outputs):
        self.layout = CableLayout(keys)
        self.topic = cable_topic(group, keys)
        self.outputs = tuple(outputs)
        for out in self.outputs:
            out.cabled = True
        self.publisher = node.create_publisher(self.topic.msg_type, self.topic.name,
                                               self.topic.pub_qos)
        self.resolved = node.resolve_topic_name(self.topic.name)
        self._ts_ns = node.timebase.ts_ns
        #: lockstep: on every sample (its history is what a late-matching consumer starts
        #: from); real time: while a reader is matched
        self._dds = WhileSubscribed(self.publisher, always=node.lockstep)
        self.sent = 0

    def send(self, k: int) -> None:
        """Publish the cable of sample ``k`` (nothing when no output of it published at ``k``)."""
        if not self._dds.now():
            return
        data = self.layout.pack(k, self._ts_ns, [(o.sent_k, o.sent_payload)
                                                 for o in self.outputs])
        if data is not None:
            self.publisher.publish(data)
            self.sent += 1


class CableIn:
    """
    Another group's cable taken in this process: each wire's value to the inputs of that wire.

    One DDS subscription per cable and process (raw CDR); a message that is not this cable's
    layout is refused by every input it would feed (counted, on /diagnostics).
    """

    def __init__(self, group, node, producer: Tuple[str, ...], keys: Sequence[str]):
        self.layout = CableLayout(keys)
        self.topic = cable_topic(producer, keys)
        self.resolved = node.resolve_topic_name(self.topic.name)
        self.inputs: Dict[str, list] = {k: [] for k in self.layout.keys}
        self.subscription = group.dds_subscribe(node, self.topic, self.resolved, True,
                                                self.on_raw, record=False)

    def add(self, inp) -> None:
        """Feed input ``inp`` (of a wire of this cable) from it."""
        self.inputs[inp.topic.key].append(inp)

    def on_raw(self, data: bytes) -> None:
        """Take one cable message: every wire in it to its inputs, as its own message would."""
        try:
            wires = self.layout.split(data)
        except InputRefused as exc:
            self._refuse(str(exc))
            return
        except Exception as exc:  # a malformed message never crashes the node
            self._refuse(f'unusable ({type(exc).__name__})')
            return
        for key, ns, payload in wires:
            for inp in self.inputs[key]:
                inp.arrive(ns, payload)

    def _refuse(self, reason: str) -> None:
        for inputs in self.inputs.values():
            for inp in inputs:
                inp.refuse(reason)
