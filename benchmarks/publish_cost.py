"""
What one cross-process publish costs the publisher, with the receiver asleep or busy-waiting.

A real-time group process spends most of its sample in ``Publisher.publish`` of the wires that
another process consumes. This measures that call alone, raw rclpy, the bench's QoS (reliable,
keep_last 100, transient_local) and a 5-channel ``JointState`` (a detector state): a publisher
process at 1 kHz, busy-waiting to each sample's start as the bench's real-time clock does,
publishes ``--topics`` messages per sample to a receiver process that either

* **sleeps** between messages (an ``EventsExecutor`` waiting in ``spin_once``), or
* **busy-waits**, taking each message itself (``take_message`` in a loop), as a bench group
  does before each sample.

Both variants run one after the other in the same run. Printed: the publish call's time per
message (p50, p90, p99, mean) and the messages the receiver got.

    .venv/bin/python benchmarks/publish_cost.py                   # 4,000 samples each
    .venv/bin/python benchmarks/publish_cost.py --samples 10000 --topics 3
"""

import argparse
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(121 + os.getpid() % 60))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def receiver(mode: str, topics: int, seconds: float) -> None:
    """Take the messages (``mode`` sleep or busy) for ``seconds``; print how many."""
    import rclpy
    from ceva_ros.ros.topics import SIGNAL_SUB_QOS_REALTIME
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('publish_cost_receiver')
    got = [0]

    def count(_msg):
        got[0] += 1
    subs = [node.create_subscription(JointState, f'/publish_cost/t{i}', count,
                                     SIGNAL_SUB_QOS_REALTIME, raw=True) for i in range(topics)]
    ex = EventsExecutor()
    ex.add_node(node)
    print('ready', flush=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if mode == 'sleep':
            ex.spin_once(timeout_sec=0.05)
            continue
        for s in subs:  # busy: the group's own take, as before a sample
            while s.handle.take_message(s.msg_type, True) is not None:
                got[0] += 1
    print(f'received {got[0]}', flush=True)
    ex.shutdown(timeout_sec=1.0)
    rclpy.shutdown()


def publisher(topics: int, samples: int) -> dict:
    """Publish ``topics`` messages per 1 ms sample; return the publish times (us)."""
    import rclpy
    from ceva_ros.ros.topics import SIGNAL_PUB_QOS
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('publish_cost_publisher')
    pubs = [node.create_publisher(JointState, f'/publish_cost/t{i}', SIGNAL_PUB_QOS)
            for i in range(topics)]
    end = time.monotonic() + 30.0
    while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = serialize_message(JointState(name=['contact', 'elapsed_s', 'count', 'missed',
                                             'event'], position=[0.0] * 5))
    times = []
    nxt = time.monotonic_ns()
    for _ in range(samples):
        nxt += 1_000_000
        while time.monotonic_ns() < nxt:  # busy-wait to the sample, as the real-time clock
            pass
        for p in pubs:
            t = time.perf_counter_ns()
            p.publish(msg)
            times.append((time.perf_counter_ns() - t) / 1e3)
    rclpy.shutdown()
    times.sort()
    n = len(times)
    return {'p50': times[n // 2], 'p90': times[int(n * 0.9)], 'p99': times[int(n * 0.99)],
            'mean': sum(times) / n, 'sent': n}


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--samples', type=int, default=4000)
    ap.add_argument('--topics', type=int, default=3, help='messages per sample (default 3)')
    ap.add_argument('--role', choices=('sleep', 'busy'), help=argparse.SUPPRESS)
    ap.add_argument('--seconds', type=float, default=0.0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role:
        receiver(a.role, a.topics, a.seconds)
        return 0
    print(f'settings: {a.samples} samples at 1 kHz, {a.topics} topics, reliable keep_last 100 '
          f'transient_local, raw 5-channel JointState; ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}; {os.cpu_count()} cores')
    print(f'\n{"receiver":>9} {"p50 us":>7} {"p90 us":>7} {"p99 us":>7} {"mean us":>8} '
          f'{"sent":>6} {"received":>9}')
    for mode in ('sleep', 'busy'):
        seconds = a.samples / 1000 + 8.0
        r = subprocess.Popen([sys.executable, __file__, '--role', mode, '--topics',
                              str(a.topics), '--seconds', str(seconds)],
                             stdout=subprocess.PIPE, text=True)
        r.stdout.readline()  # ready
        out = publisher(a.topics, a.samples)
        got = r.stdout.read().strip().split()[-1]
        r.wait()
        print(f'{mode:>9} {out["p50"]:7.1f} {out["p90"]:7.1f} {out["p99"]:7.1f} '
              f'{out["mean"]:8.1f} {out["sent"]:6d} {got:>9}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
