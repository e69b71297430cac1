"""
Reading bags offline (no rclpy): decoded messages as plain dicts, topic lookup by suffix.

Types come from the bag itself (``AnyReader`` registers the stored message definitions), so a
bag written elsewhere with other types still reads.
"""

import contextlib
import os
from pathlib import Path
import sys

from rosbags.highlevel import AnyReader

from .baginfo import inspect_bag, read_metadata, repair_hint
from .bagio import BagError, typestore
from .msgconv import msg_to_dict


def _one_line(text):
    return ' '.join(str(text).split())


def open_any(bag_dir):
    """
    Open ``bag_dir`` with rosbags' ``AnyReader``; ``BagError`` when it cannot.

    The bag is inspected first (``baginfo.inspect_bag``): a missing, empty, unclosed,
    truncated or corrupt bag is refused with its verdict, before a reader trips over it.
    """
    found = inspect_bag(bag_dir)
    if not found.ok:
        hint = repair_hint(found)
        raise BagError(found.reason + (f'; {hint}' if hint else ''))
    try:
        reader = AnyReader([Path(bag_dir)], default_typestore=typestore())
        reader.open()
    except Exception as exc:
        raise BagError(f'cannot open bag {bag_dir}: {_one_line(exc)}') from None
    return reader


def messages(reader, bag_dir, connections=None):
    """
    Yield ``(connection, log time, data)`` of ``reader``; a reader error becomes ``BagError``.

    The error names the bag and how many messages were read before it.
    """
    done = 0
    it = reader.messages(connections=connections) if connections is not None else (
        reader.messages())
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as exc:
            raise BagError(f'{bag_dir}: corrupt: reading failed after {done} messages: '
                           f'{_one_line(exc)}') from None
        done += 1
        yield item


@contextlib.contextmanager
def _quiet_stderr():
    """Silence file descriptor 2 (rclpy's deserializer prints C-level notes on bad bytes)."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (captured): nothing to silence
        yield
        return
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 2)
        finally:
            os.close(null)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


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
        try:
            with _quiet_stderr():
                msg = deserialize_message(bytes(data), cls)
            return msg_to_dict(msg)
        except Exception:
            raise BagError(f'corrupt: cannot decode a {msgtype} message of the bag '
                           f'({len(data)} bytes)') from None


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
        for conn, stamp, data in messages(reader, bag_dir, conns):
            try:
                out[conn.topic].append((stamp, decode(reader, data, conn.msgtype)))
            except BagError as exc:
                raise BagError(f'{bag_dir}: {conn.topic}: {exc}') from None
    finally:
        reader.close()
    return out


def topic_names(bag_dir):
    """Return the topic names of a bag (from its metadata)."""
    meta = read_metadata(bag_dir)
    return [t['topic_metadata']['name'] for t in meta.get('topics_with_message_count') or []]
