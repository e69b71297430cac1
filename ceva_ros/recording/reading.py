"""
Reading bags offline (no rclpy): decoded messages as plain dicts, topic lookup by suffix.

Types come from the bag itself (``AnyReader`` registers the stored message definitions), so a
bag written elsewhere with other types still reads.
"""

from pathlib import Path

from rosbags.highlevel import AnyReader

from .bagio import BagError, typestore
from .bagtools import read_metadata
from .msgconv import msg_to_dict


def open_any(bag_dir):
    """Open ``bag_dir`` with rosbags' ``AnyReader`` (clear ``BagError`` when it cannot)."""
    read_metadata(bag_dir)
    try:
        reader = AnyReader([Path(bag_dir)], default_typestore=typestore())
        reader.open()
    except Exception as exc:
        raise BagError(f'cannot open bag {bag_dir}: {exc}') from exc
    return reader


def decode(reader, data, msgtype):
    """
    Decode one message to a dict with rosbags; fall back to rclpy's lenient deserializer.

    ``rclpy.serialization.serialize_message`` (rclpy 7.1.6 here) appends a few bytes after the
    CDR payload, which rosbags refuses ("CDR message size mismatch"); bags written that way are
    still read when rclpy is importable.
    """
    try:
        return msg_to_dict(reader.deserialize(data, msgtype))
    except Exception:
        try:
            from rclpy.serialization import deserialize_message
            from .bagio import message_class
            cls = message_class(msgtype)
        except Exception:
            raise BagError(f'cannot decode a {msgtype} message of the bag') from None
        return msg_to_dict(deserialize_message(bytes(data), cls))


def find_topic(names, suffix):
    """Return the topic of ``names`` equal to ``suffix`` or ending in ``/suffix`` (or None)."""
    suffix = suffix.strip('/')
    exact = [n for n in names if n.strip('/') == suffix]
    if exact:
        return exact[0]
    ending = sorted(n for n in names if n.endswith('/' + suffix))
    return ending[0] if ending else None


def read_topics(bag_dir, topics):
    """
    Return ``{topic: [(log_time_ns, dict), ...]}`` for the given topics of a bag.

    Topics that the bag lacks map to an empty list.
    """
    out = {t: [] for t in topics if t}
    reader = open_any(bag_dir)
    try:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, stamp, data in reader.messages(connections=conns):
            out[conn.topic].append((stamp, decode(reader, data, conn.msgtype)))
    finally:
        reader.close()
    return out


def topic_names(bag_dir):
    """Return the topic names of a bag (from its metadata)."""
    meta = read_metadata(bag_dir)
    return [t['topic_metadata']['name'] for t in meta.get('topics_with_message_count') or []]
