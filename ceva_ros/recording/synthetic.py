"""
Synthetic 1 kHz publishers for testing and benchmarking the recorder without the node graph.

``SyntheticPublishers`` publishes JointState topics (``valve/state``-like content: the sample
index k in ``header.stamp``, ``position = [k * 1e-6]``, ``velocity = [k * 1e-3]``) and
TimeReference topics (``time_ref`` = k ms) on one 1 ms timer, optionally stopping after exactly
``count`` messages per topic, and remembers how many it sent. ``expected_joint_state(k)``
rebuilds message k as plain data, the independent reference the tests compare bags against.
Run as ``python -m ceva_ros.recording.synthetic --duration S`` it publishes in its own process
and prints the per-topic counts as JSON at the end (the benchmark's publisher side).
"""

import argparse
import json
import signal
import sys
import threading
import time


def expected_joint_state(k, name='valve'):
    """Return JointState message k of a synthetic topic as a plain dict (the reference)."""
    return {'header': {'stamp': {'sec': k // 1000, 'nanosec': (k % 1000) * 1_000_000},
                       'frame_id': str(k)},
            'name': [name], 'position': [k * 1e-6], 'velocity': [k * 1e-3],
            'effort': [12.0 if (k // 50) % 2 == 0 else 0.0]}


def expected_time_reference(k):
    """Return TimeReference message k of a synthetic topic as a plain dict (the reference)."""
    return {'header': {'stamp': {'sec': k // 1000, 'nanosec': (k % 1000) * 1_000_000},
                       'frame_id': str(k)},
            'time_ref': {'sec': k // 1000, 'nanosec': (k % 1000) * 1_000_000 + 1},
            'source': 'synthetic'}


class SyntheticPublishers:
    """JointState and TimeReference publishers at 1 kHz in a given rclpy context."""

    def __init__(self, context, joint_topics=('valve/state',), time_topics=('events',),
                 count=None, period=0.001, transient_local=False, depth=100,
                 node_name='synthetic_publishers'):
        """Create the node and publishers (publishing starts with ``start()``)."""
        from rclpy.event_handler import PublisherEventCallbacks
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState, TimeReference
        self._JointState, self._TimeReference = JointState, TimeReference
        self.context = context
        self.count = count
        self.qos = QoSProfile(
            depth=depth, reliability=ReliabilityPolicy.RELIABLE,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                        else DurabilityPolicy.VOLATILE))
        self.node = Node(node_name, context=context, start_parameter_services=False)
        self._matched = threading.Condition()

        def events():
            return PublisherEventCallbacks(matched=self._on_matched)
        self.joint = {t: self.node.create_publisher(JointState, t, self.qos,
                                                    event_callbacks=events())
                      for t in joint_topics}
        self.time = {t: self.node.create_publisher(TimeReference, t, self.qos,
                                                   event_callbacks=events())
                     for t in time_topics}
        self.sent = {self.node.resolve_topic_name(t): 0
                     for t in list(joint_topics) + list(time_topics)}
        self.k = 0
        self.period = period
        self.done = threading.Event()
        self._timer = None
        self._executor = None
        self._thread = None
        self._running = False

    @property
    def topics(self):
        """Return the resolved names of the published topics."""
        return sorted(self.sent)

    def subscription_counts(self):
        """Return the number of matched subscriptions of each publisher."""
        pubs = list(self.joint.items()) + list(self.time.items())
        return {self.node.resolve_topic_name(t): p.get_subscription_count() for t, p in pubs}

    def _on_matched(self, _status):
        with self._matched:
            self._matched.notify_all()

    def _tick(self):
        if self.count is not None and self.k >= self.count:
            self.done.set()
            return
        k = self.k
        stamp_sec, stamp_ns = k // 1000, (k % 1000) * 1_000_000
        for topic, pub in self.joint.items():
            msg = self._JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_sec, stamp_ns
            msg.header.frame_id = str(k)
            msg.name = ['valve']
            msg.position = [k * 1e-6]
            msg.velocity = [k * 1e-3]
            msg.effort = [12.0 if (k // 50) % 2 == 0 else 0.0]
            pub.publish(msg)
            self.sent[self.node.resolve_topic_name(topic)] += 1
        for topic, pub in self.time.items():
            msg = self._TimeReference()
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_sec, stamp_ns
            msg.header.frame_id = str(k)
            msg.time_ref.sec, msg.time_ref.nanosec = stamp_sec, stamp_ns + 1
            msg.source = 'synthetic'
            pub.publish(msg)
            self.sent[self.node.resolve_topic_name(topic)] += 1
        self.k += 1
        if self.count is not None and self.k >= self.count:
            self.done.set()

    def spin_in_thread(self):
        """Spin the node in a background thread (EventsExecutor, finite timeouts)."""
        from rclpy.experimental import EventsExecutor
        self._executor = EventsExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._running = True

        def spin():
            while self._running and self.context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        self._thread = threading.Thread(target=spin, name='synthetic_publishers', daemon=True)
        self._thread.start()
        return self

    def wait_for_subscribers(self, n=1, timeout=10.0, topics=None):
        """Wait (bounded) until every publisher (of ``topics``) has ``n`` matched subscriptions."""
        deadline = time.monotonic() + timeout
        with self._matched:  # woken by the publishers' matched events
            while not all(c >= n for t, c in self.subscription_counts().items()
                          if topics is None or t in topics):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._matched.wait(min(left, 0.5))
        return True

    def start(self):
        """Start publishing (one 1 ms timer for all topics)."""
        self._timer = self.node.create_timer(self.period, self._tick)
        return self

    def stop_publishing(self):
        """Stop the timer (counts stay)."""
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None

    def close(self):
        """Stop publishing and spinning, destroy the node."""
        self.stop_publishing()
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def main(argv=None):
    """Publish synthetic topics until ``--duration`` passes or SIGINT/SIGTERM; print counts."""
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()
    p = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    p.add_argument('--duration', type=float, default=5.0)
    p.add_argument('--joint', type=int, default=5, help='number of JointState topics')
    p.add_argument('--time', type=int, default=1, help='number of TimeReference topics')
    p.add_argument('--wait-subscribers', type=int, default=0,
                   help='wait (up to 30 s) for this many subscribers before publishing')
    args = p.parse_args(argv)
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    pubs = SyntheticPublishers(
        context, joint_topics=[f'synthetic/joint{i}' for i in range(args.joint)],
        time_topics=[f'synthetic/time{i}' for i in range(args.time)])
    pubs.spin_in_thread()
    matched = True
    if args.wait_subscribers:
        matched = pubs.wait_for_subscribers(args.wait_subscribers, 30.0)
    print(json.dumps({'ready': True, 'matched': matched}), flush=True)
    t0 = time.monotonic()
    pubs.start()
    stop.wait(args.duration)
    pubs.stop_publishing()
    elapsed = time.monotonic() - t0
    sent = dict(pubs.sent)
    pubs.close()
    rclpy.shutdown(context=context)
    print(json.dumps({'sent': sent, 'elapsed_s': elapsed}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
