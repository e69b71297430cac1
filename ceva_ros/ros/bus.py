"""
The in-process wires of a process group: one sample's messages, taken one sample later.

Every node of a process group (:mod:`ceva_ros.ros.group`) publishes its 1 kHz signals of sample
``k`` to the group's subscribers of the same resolved topic (:class:`LocalBus`): a
:class:`ceva_ros.ros.wires.JointOutput` puts them straight into the consumers' buffers, which
give a tick ``k`` only what is stamped ``k - 1`` or before; other publishers queue them on the
bus, which delivers them after every node of the group has run sample ``k``, in publication
order. So every node's tick ``k`` uses its in-process inputs of sample ``k - 1``: the
one-sample wire of the paper's bench and of the offline bench, by construction and in real
time too. DDS subscribers (other processes, a recorder, ``ros2 topic echo``) get
the same samples as serialized messages from the same publish (:class:`ceva_ros.ros.wires.
JointOutput`).

A bus payload is the decoded tuple ``(sec, nsec, position, velocity, effort)`` of
:meth:`ceva_ros.ros.codec.JointCodec.unpack` (immutable; nothing is copied per subscriber),
delivered as ``callback(k, payload, value)`` with the sample index ``k`` and, when the
publisher gave it, the value the topic's canonical decoder makes of the payload (a float
signal's value: the in-process path then skips decoding what it just encoded).
"""

from typing import Callable, Dict, List


class LocalBus:
    """Held in-process delivery by resolved topic name (see the module docstring)."""

    __slots__ = ('subscribers', 'queue', 'delivered')

    def __init__(self):
        self.subscribers: Dict[str, List[Callable]] = {}
        self.queue: list = []
        self.delivered = 0

    def subscribe(self, topic: str, callback: Callable) -> None:
        """Register ``callback(k, payload)`` for the resolved topic name."""
        self.subscribers.setdefault(topic, []).append(callback)

    def unsubscribe_all(self, callbacks) -> None:
        """Remove the given callbacks (a node being destroyed)."""
        drop = set(map(id, callbacks))
        for cbs in self.subscribers.values():
            cbs[:] = [cb for cb in cbs if id(cb) not in drop]

    def has_subscribers(self, topic: str) -> bool:
        """Return True when an in-process node subscribes to ``topic``."""
        return bool(self.subscribers.get(topic))

    def publish(self, topic: str, k: int, payload, value=None) -> None:
        """
        Queue ``payload`` of sample ``k`` for every in-process subscriber of ``topic``.

        ``value``: what the topic's canonical decoder (:data:`ceva_ros.ros.signals.CANONICAL`)
        makes of ``payload``, when the publisher has it at hand (an input decoding with that
        decoder takes it as it is).
        """
        cbs = self.subscribers.get(topic)
        if cbs:
            self.queue.append((cbs, k, payload, value))

    def deliver(self) -> None:
        """Run the deliveries queued during the sample, in publication order."""
        q = self.queue
        if not q:
            return
        self.queue = []
        n = 0
        for cbs, k, payload, value in q:
            for cb in cbs:
                cb(k, payload, value)
                n += 1
        self.delivered += n
