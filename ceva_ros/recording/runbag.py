"""
A run's bag from the groups' own records: one rosbag2 MCAP bag, written after the run.

The bench records itself (:mod:`ceva_ros.ros.samplelog`): what every group's nodes published,
by sample. :func:`write_run_bag` turns those records into the messages the nodes put on DDS
(the same CDR bytes: :class:`ceva_ros.ros.codec.JointCodec`), under their resolved topic
names, with the publishers' QoS and the type hashes Jazzy announces, plus the low-rate
messages the harness heard (``/diagnostics``, ``faults/active``). A message's log time is its
header stamp (``k * Ts``): simulated time in lockstep, as ``ros2 bag record --use-sim-time``
records it, and the sample's wall-clock grid time in real time. No DDS reader is added to the
graph to record it. The MCAP chunks are flushed every :data:`CHUNK_MESSAGES` messages, so a
run killed while its bag is written leaves a bag that ``ceva-bench bag repair`` reads up to its
last complete chunk.
"""

import heapq
from typing import Dict, Iterable, List, Tuple

from ceva_ros.recording.bagio import BagWriter, msgdef_and_hash, prepare_output, qos_from_rclpy

#: Messages written between two flushes of the bag (complete MCAP chunks).
CHUNK_MESSAGES = 20_000


def _stamp_ns(sec: int, nsec: int) -> int:
    return sec * 1_000_000_000 + nsec


def wire_messages(logs, namespace: str) -> Dict[str, Tuple[object, List[Tuple[int, bytes]]]]:
    """
    Return ``{resolved topic: (Topic, [(stamp ns, CDR bytes), ...])}`` of a run's 1 kHz wires.

    ``logs``: a :class:`ceva_ros.ros.samplelog.LogReader`. A wire published by a group comes
    from its payloads (encoded as its node encoded them); one that only a group took (an
    external node's) from the raw messages it took. A sample recorded twice is written once.
    """
    from ceva_ros.ros import topics
    from ceva_ros.ros.codec import JointCodec, read_stamp
    ns = namespace.rstrip('/')
    out = {}
    for key, t in topics.TOPICS.items():
        if t.layout is None:
            continue
        items: Dict[int, bytes] = {}
        payloads = logs.outputs.get(key)
        if payloads:
            pack = JointCodec(t.channels, t.layout.fields).pack
            for p in payloads:
                items[_stamp_ns(p[0], p[1])] = pack(*p)
        else:
            for data in logs.inputs.get(key, ()):
                try:
                    items.setdefault(_stamp_ns(*read_stamp(data)), data)
                except Exception:  # malformed: not a message of this wire
                    continue
        if items:
            out[f'{ns}/{t.name}'] = (t, sorted(items.items()))
    return out


def write_run_bag(path: str, logs, namespace: str,
                  extra: Iterable[Tuple[str, object, List[Tuple[int, bytes]]]] = (),
                  storage: str = 'mcap') -> Dict[str, int]:
    """
    Write the run's bag at ``path`` (must not exist); return the messages per topic.

    ``extra``: ``(resolved topic, Topic, [(log time ns, CDR bytes)])`` of other topics (the
    harness's ``/diagnostics`` and ``faults/active``).
    """
    prepare_output(path)
    series = [(name, t, msgs) for name, (t, msgs) in wire_messages(logs, namespace).items()]
    series += [(name, t, sorted(msgs)) for name, t, msgs in extra if msgs]
    writer = BagWriter(path, storage)
    writer.open()
    counts: Dict[str, int] = {}
    try:
        conns = {}
        for name, t, _msgs in series:
            msgtype = _msgtype(t.msg_type)
            msgdef, rihs01 = msgdef_and_hash(msgtype)
            conns[name] = writer.add_connection(
                name, msgtype, msgdef=msgdef, rihs01=rihs01,
                offered_qos_profiles=[qos_from_rclpy(t.pub_qos)])
            counts[name] = len(_msgs)
        merged = heapq.merge(*[_tagged(name, msgs) for name, _t, msgs in series])
        n = 0
        for stamp, name, data in merged:
            writer.write(conns[name], stamp, data)
            n += 1
            if n % CHUNK_MESSAGES == 0:
                writer.flush()
    finally:
        writer.close()
    return counts


def _tagged(name: str, msgs):
    """Yield ``(log time, topic, data)`` of one topic's time-ordered messages."""
    for stamp, data in msgs:
        yield stamp, name, data


def _msgtype(cls) -> str:
    """Return ``pkg/msg/Type`` of a ROS message class."""
    module = cls.__module__.split('.')
    return f'{module[0]}/msg/{cls.__name__}'
