"""
The bench recorder: raw (serialized) subscriptions written to a rosbag2 bag (``ros2 bag record``).

``Recorder`` discovers topics (all of them, a list, or a regular expression), subscribes with a
QoS compatible with every publisher (reliable when all publishers are reliable, transient-local
when all are), keeps the bytes as received, and writes them with ``BagWriter``: the offered QoS
of the publishers and the type description hashes they announce go into the bag. Topics that
appear later are picked up by a discovery timer. A flush timer closes the pending MCAP chunk (or
commits sqlite3) every ``flush_period`` seconds, which bounds what a SIGKILL can lose.
"""

import re
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from .bagio import (
    BagError, BagWriter, message_class, msgdef_and_hash, prepare_output, qos_from_rclpy)


def _normalize(name):
    return name if name.startswith('/') else '/' + name


def _is_hidden(name):
    return any(part.startswith('_') for part in name.split('/') if part)


def subscription_qos(publisher_profiles, depth=1000):
    """
    Return the QoS a recorder requests so that it matches every offered profile.

    Reliable only when every publisher is reliable, transient-local only when every publisher
    is, keep-last with a deep queue (``depth``) so that a 1 kHz topic is not dropped while the
    writer flushes a chunk.
    """
    profiles = list(publisher_profiles)
    reliable = bool(profiles) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = bool(profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


class Recorder:
    """
    Record topics of a ROS 2 graph into a rosbag2 bag (MCAP by default, or sqlite3).

    ``node_or_context``: an ``rclpy`` ``Node`` (the caller spins it; the recorder adds its
    subscriptions and timers to it), a ``Context`` (the recorder makes its own node and spins it
    in a thread), or None (the recorder also makes and shuts down its own context).
    ``topics``: list of names; ``regex``: a pattern searched in names; neither: every topic.
    ``exclude``: pattern of names never recorded. ``start()`` creates the bag (``BagError`` with
    a clear message if it exists and ``overwrite`` is false, or cannot be created); ``stop()``
    closes it and returns the per-topic message counts.
    """

    def __init__(self, node_or_context=None, out_dir='bag', topics=None, regex=None,
                 exclude=None, storage='mcap', overwrite=False, include_hidden=False,
                 discovery_period=0.2, flush_period=1.0, depth=1000, node_name='bag_recorder',
                 on_subscribe=None, on_flush=None):
        """Configure; nothing is created before ``start()``."""
        self.out_dir = out_dir
        self.storage = storage
        self.overwrite = overwrite
        self.topics = None if topics is None else {_normalize(t) for t in topics}
        self.regex = re.compile(regex) if regex else None
        self.exclude = re.compile(exclude) if exclude else None
        self.include_hidden = include_hidden
        self.discovery_period = discovery_period
        self.flush_period = flush_period
        self.depth = depth
        self.node_name = node_name
        self.on_subscribe = on_subscribe
        self.on_flush = on_flush
        self._given = node_or_context
        self._own_context = None
        self._node = None
        self._executor = None
        self._thread = None
        self._writer = None
        self._lock = threading.Lock()
        self._subs = {}
        self._conns = {}
        self._counts = {}
        self._skipped = set()
        self._timers = []
        self._running = False
        self._closed = True
        self.error = None
        self.failed = threading.Event()
        self.changed = threading.Condition()

    # -- selection -------------------------------------------------------------------------
    def wants(self, name):
        """Return True when topic ``name`` is selected for recording."""
        if self.exclude is not None and self.exclude.search(name):
            return False
        if self.topics is not None:
            if name in self.topics:
                return True
            return self.regex is not None and bool(self.regex.search(name))
        if self.regex is not None:
            return bool(self.regex.search(name))
        return self.include_hidden or not _is_hidden(name)

    # -- life cycle ------------------------------------------------------------------------
    def start(self):
        """Create the bag and begin discovering and recording topics."""
        path = prepare_output(self.out_dir, self.overwrite)
        writer = BagWriter(path, self.storage)
        try:
            writer.open()
        except OSError as exc:
            raise BagError(f'cannot create bag {path}: {exc.strerror or exc}') from exc
        except Exception as exc:
            raise BagError(f'cannot create bag {path}: {exc}') from exc
        self._writer = writer
        self._closed = False
        if isinstance(self._given, Node):
            self._node = self._given
        else:
            context = self._given
            if context is None:
                context = self._own_context = Context()
                rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
            self._node = Node(self.node_name, context=context, start_parameter_services=False,
                              enable_rosout=False)
        self._timers.append(self._node.create_timer(self.discovery_period, self.discover))
        self._timers.append(self._node.create_timer(self.flush_period, self.flush))
        self.discover()
        if not isinstance(self._given, Node):
            from rclpy.experimental import EventsExecutor
            self._executor = EventsExecutor(context=self._node.context)
            self._executor.add_node(self._node)
            self._running = True
            self._thread = threading.Thread(target=self._spin, name='bag_recorder', daemon=True)
            self._thread.start()
        return self

    def _spin(self):
        while self._running and self._node.context.ok():
            # EventsExecutor: always a finite timeout (an infinite spin never returns).
            self._executor.spin_once(timeout_sec=0.1)

    def _drain(self, limit=2.0):
        """Take what the subscriptions still hold (bounded), as rosbag2 does on shutdown."""
        if self._executor is None or not self._node.context.ok():
            return
        deadline = time.monotonic() + limit
        before = -1
        while time.monotonic() < deadline:
            total = sum(self._counts.values())
            if total == before:
                return
            before = total
            self._executor.spin_once(timeout_sec=0.05)

    def stop(self):
        """Stop recording, close the bag (writing ``metadata.yaml``) and return the counts."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
            self._drain()
        node = self._node
        if node is not None:
            for timer in self._timers:
                node.destroy_timer(timer)
            for sub in self._subs.values():
                node.destroy_subscription(sub)
        self._timers, self._subs = [], {}
        error = None
        with self._lock:
            self._closed = True
            if self._writer is not None and self._writer.storage is not None:
                try:
                    self._writer.close()
                except Exception as exc:  # disk full while writing the index, for instance
                    error = BagError(f'closing bag {self.out_dir} failed: {exc}')
                    try:
                        self._writer.abort()
                    except Exception:
                        pass
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
            self._executor = None
        if node is not None and node is not self._given:
            node.destroy_node()
        self._node = None
        if self._own_context is not None:
            rclpy.shutdown(context=self._own_context)
            self._own_context = None
        if error is not None:
            raise error
        if self.error is not None:
            raise self.error
        return dict(self._counts)

    def __enter__(self):
        """Start on entering a ``with`` block."""
        return self.start()

    def __exit__(self, *exc):
        """Stop on leaving a ``with`` block."""
        self.stop()
        return False

    # -- state -----------------------------------------------------------------------------
    @property
    def counts(self):
        """Messages written so far, per topic."""
        return dict(self._counts)

    @property
    def subscribed(self):
        """Names of the topics being recorded."""
        return sorted(self._subs)

    @property
    def node(self):
        """Return the recorder's ROS node, or None before it starts."""
        return self._node

    def wait_for_topics(self, names, timeout=10.0, matched=True):
        """
        Wait until every topic of ``names`` is recorded (and matched to a publisher).

        Returns True on success, False when ``timeout`` seconds passed first.
        """
        names = [_normalize(n) for n in names]
        deadline = time.monotonic() + timeout

        def ready():
            for name in names:
                sub = self._subs.get(name)
                if sub is None or (matched and sub.get_publisher_count() < 1):
                    return False
            return True

        with self.changed:
            while not ready():
                left = deadline - time.monotonic()
                if left <= 0 or self.failed.is_set():
                    return False
                self.changed.wait(min(left, 0.5))  # woken by discovery / matched events
        return True

    # -- callbacks -------------------------------------------------------------------------
    def discover(self):
        """Subscribe to every selected topic that has a publisher and is not recorded yet."""
        if self._closed or self._node is None:
            return
        node = self._node
        added = False
        for name, types in node.get_topic_names_and_types():
            if name in self._subs or name in self._skipped or not self.wants(name):
                continue
            infos = node.get_publishers_info_by_topic(name)
            if not infos:
                continue  # no publisher yet: its QoS and type hash are unknown
            msgtype = infos[0].topic_type
            infos = [i for i in infos if i.topic_type == msgtype]
            if len(types) > 1:
                node.get_logger().warning(
                    f'topic {name} has several types {types}; recording {msgtype}')
            try:
                cls = message_class(msgtype)
                msgdef, rihs01 = msgdef_and_hash(msgtype, str(infos[0].topic_type_hash))
            except Exception as exc:
                node.get_logger().error(f'cannot record {name} ({msgtype}): {exc}')
                self._skipped.add(name)
                continue
            with self._lock:
                if self._closed:
                    return
                conn = self._writer.add_connection(
                    name, msgtype, msgdef=msgdef, rihs01=rihs01,
                    offered_qos_profiles=[qos_from_rclpy(i.qos_profile) for i in infos])
                self._conns[name] = conn
                self._counts[name] = 0
            qos = subscription_qos([i.qos_profile for i in infos], self.depth)
            self._subs[name] = node.create_subscription(
                cls, name, self._callback(name, conn), qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(matched=self._on_matched))
            added = True
            if self.on_subscribe is not None:
                self.on_subscribe(name, msgtype)
        if added:
            with self.changed:
                self.changed.notify_all()

    def _on_matched(self, _status):
        with self.changed:
            self.changed.notify_all()

    def _callback(self, name, conn):
        writer = self._writer
        lock = self._lock
        counts = self._counts
        time_ns = time.time_ns

        def on_message(data):
            stamp = time_ns()
            with lock:
                if self._closed:
                    return
                try:
                    writer.write(conn, stamp, data)
                except Exception as exc:
                    self._fail(exc)
                    return
                counts[name] += 1
        return on_message

    def flush(self):
        """Make what was written durable (close the MCAP chunk / commit sqlite3)."""
        with self._lock:
            if self._closed or self._writer is None:
                return
            try:
                self._writer.flush()
            except Exception as exc:
                self._fail(exc)
                return
            total = sum(self._counts.values())
        if self.on_flush is not None:
            self.on_flush(total)
        with self.changed:
            self.changed.notify_all()

    def wait_for_counts(self, expected, timeout=10.0):
        """
        Wait until each topic of ``expected`` (name -> count) has at least that many messages.

        Returns True on success, False after ``timeout`` seconds.
        """
        expected = {_normalize(k): v for k, v in expected.items()}
        deadline = time.monotonic() + timeout
        with self.changed:
            while any(self._counts.get(k, 0) < v for k, v in expected.items()):
                left = deadline - time.monotonic()
                if left <= 0 or self.failed.is_set():
                    return False
                self.changed.wait(min(left, 0.05))
        return True

    def _fail(self, exc):
        """Stop writing after a storage error (disk full, file too large, I/O error)."""
        detail = getattr(exc, 'strerror', None) or str(exc)
        self.error = BagError(f'writing bag {self.out_dir} failed: {detail}')
        self._closed = True
        try:
            self._writer.abort()
        except Exception:
            pass
        self.failed.set()
        with self.changed:
            self.changed.notify_all()
