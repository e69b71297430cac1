"""
Recorder benchmark: the bench's process groups at 1 kHz with ``bag_recorder`` for a set time.

Prints messages per second written, dropped messages per topic (published minus in the bag),
the recorder's CPU (percent of one core, from /proc) and the bag size per minute.

The graph (``--groups one``: the six nodes in one process, as ``ros2 run ceva_ros valve`` runs
them; ``bench``: the emulated hardware and the MicroAutoBox side in two processes; ``each``, or
any ``:``/``,`` list; ``synthetic``: five JointState and one TimeReference publishers at 1 kHz)
runs in child processes (one per group) that count every ``publish`` call. Each builds its
group held (``start_at_s`` -1) and waits until every publisher has matched the recorder (and
every other subscriber it has), so that no message is published before the recorder can take
it; then every group starts on one sample, runs ``--duration`` s of samples (its ``samples``
limit), waits for the acknowledgements of the reliable publishers, and prints its counts. Then
the recorder gets SIGINT and the bag's metadata is compared with the counts. For the bench
groups it also prints each node's ticks, achieved rate, skipped samples, late ticks, late
cross-process samples, fault events and stale-input events.

    .venv/bin/python benchmarks/recorder.py --duration 600 --groups one
    .venv/bin/python benchmarks/recorder.py --duration 300 --groups bench
    .venv/bin/python benchmarks/recorder.py --duration 5 --groups synthetic
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))  # a domain of its own
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

NAMESPACE = '/rec'
TS = 1e-3


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _emit(obj):
    print(json.dumps(obj), flush=True)


def _count_publishes(nodes):
    """Wrap every publisher's ``publish`` of ``nodes`` to count it; returns (counts, pubs)."""
    counts, publishers = {}, []
    for node in nodes:
        for pub in list(node.publishers):
            name = pub.topic_name
            if name in ('/rosout', '/parameter_events'):
                continue
            counts.setdefault(name, 0)
            publishers.append((node, pub))

            def counting(msg, _orig=pub.publish, _name=name):
                counts[_name] += 1
                return _orig(msg)
            pub.publish = counting
    return counts, publishers


def _matched(publishers, deadline_s=60.0):
    """Wait (bounded) until the recorder and every subscriber known matched every publisher."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        ready = True
        for node, pub in publishers:
            infos = node.get_subscriptions_info_by_topic(pub.topic_name)
            if not any(i.node_name == 'bag_recorder' for i in infos):
                ready = False
            elif pub.get_subscription_count() < len(infos):
                ready = False
        if ready:
            return True
        time.sleep(0.05)  # graph polling before the run, not a wait for behaviour
    return False


def graph_main(args):
    """Child process: build one group (or the synthetic publishers), wait, publish, count."""
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = EventsExecutor(context=context)
    n = int(round(args.duration / TS))
    group = None
    if args.groups == 'synthetic':
        from ceva_ros.recording.synthetic import SyntheticPublishers
        pubs = SyntheticPublishers(
            context, joint_topics=[f'synthetic/joint{i}' for i in range(5)],
            time_topics=['synthetic/time0'], count=n)
        pubs.start()  # its timer fires once the executor spins, after the go
        nodes = [pubs.node]
    else:
        from ceva_ros.nodes.group import build_group
        from ceva_ros.nodes.registry import parse_layout
        names = parse_layout(args.groups)[args.index]
        group = build_group(context, names, NAMESPACE,
                            {'*': {'start_at_s': -1.0, 'samples': n}})
        group.start()
        nodes = list(group.nodes)
    for node in nodes:
        executor.add_node(node)
    counts, publishers = _count_publishes(nodes)
    _emit({'topics': sorted(counts)})
    ready = _matched(publishers)
    if group is not None:
        from ceva_ros.ros.runner import tune_gc
        tune_gc()  # as the node executables do
    _emit({'ready': ready})
    go = sys.stdin.readline().split()
    start_ns = int(go[1]) if len(go) > 1 else time.time_ns()
    if group is not None:
        group.set_start(start_ns / 1e9)
        group.clock.spin(executor, lambda: group.clock.done, args.duration * 3 + 60.0)
        t0 = start_ns / 1e9
    else:
        from ceva_ros.ros.timesource import spin_until
        t0 = time.time()
        spin_until(executor, pubs.done.is_set, args.duration * 3 + 60.0)
    elapsed = time.time() - t0
    executor.shutdown(timeout_sec=1.0)
    for node in nodes:
        for timer in list(node.timers):
            node.destroy_timer(timer)
    acked = all(p.wait_for_all_acked(Duration(seconds=10)) for _, p in publishers)
    node_stats = {}
    if group is not None:
        node_stats = {n.fqn: {'ticks': n.ticks, 'rate_hz': round(n.ticks / elapsed, 1),
                              'skipped_samples': n.skipped_samples, 'late_ticks': n.late_ticks,
                              'late_samples': sum(i.late for i in n.inputs.values()),
                              'fault_events': n.faults.events,
                              'stale_events': sum(i.stale_events for i in n.inputs.values())}
                      for n in group.nodes}
    _emit({'result': {'sent': counts, 'elapsed_s': elapsed, 'acked': acked,
                      'nodes': node_stats}})
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


def _read(proc, key):
    """Return the next JSON line of a child carrying ``key``."""
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f'a graph process ended without {key!r} (exit {proc.wait()})')
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if key in obj:
            return obj[key]


def main(argv=None):
    """Run the benchmark and print its figures."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    p.add_argument('--duration', type=float, default=5.0, help='seconds of samples')
    p.add_argument('--groups', default='one', metavar='LAYOUT',
                   help='one (default), bench, each, a list a,b:c,..., or synthetic')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--out', help='bag directory (default: a temporary one, removed)')
    p.add_argument('--json', action='store_true', help='print the figures as JSON')
    p.add_argument('--role', choices=('main', 'graph'), default='main', help=argparse.SUPPRESS)
    p.add_argument('--index', type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == 'graph':
        return graph_main(args)
    if args.groups == 'synthetic':
        groups = [('synthetic',)]
    else:
        from ceva_ros.nodes.registry import parse_layout
        try:
            groups = list(parse_layout(args.groups))
        except ValueError as exc:
            p.error(f'--groups: {exc}')
    from ceva_ros.recording.baginfo import read_metadata
    from ceva_ros.recording.process import RecorderProcess
    print(f'settings: groups {args.groups} ({" | ".join(",".join(g) for g in groups)}), '
          f'{args.duration:g} s, storage {args.storage}, ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}, discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}'
          f', {os.cpu_count()} cores')
    tmp = None
    if args.out:
        bag = Path(args.out)
    else:
        tmp = Path(tempfile.mkdtemp(prefix='recorder_bench_'))
        bag = tmp / 'bag'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        x for x in (ROOT, os.environ.get('PYTHONPATH', '')) if x))
    children = [subprocess.Popen(
        [sys.executable, __file__, '--role', 'graph', '--groups', args.groups, '--index',
         str(i), '--duration', str(args.duration)], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, text=True, env=env) for i in range(len(groups))]
    recorder = None
    try:
        topics = sorted({t for c in children for t in _read(c, 'topics')})
        recorder = RecorderProcess(bag, topics=topics, storage=args.storage).start()
        ready = [_read(c, 'ready') for c in children]
        start_ns = ((time.time_ns() + 500_000_000) // 1_000_000 + 1) * 1_000_000
        for c in children:
            c.stdin.write(f'go {start_ns}\n')
            c.stdin.flush()
        cpu0, t0 = _cpu_seconds(recorder.proc.pid), time.monotonic()
        results = [_read(c, 'result') for c in children]
        cpu1, t1 = _cpu_seconds(recorder.proc.pid), time.monotonic()
        for c in children:
            c.wait(timeout=60)
    finally:
        for c in children:
            if c.poll() is None:
                c.kill()
                c.wait()
        rc = recorder.stop() if recorder is not None else None
    meta = read_metadata(bag)
    in_bag = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    size = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
    sent = {}
    nodes = {}
    for r in results:
        for t, v in r['sent'].items():
            sent[t] = sent.get(t, 0) + v
        nodes.update(r['nodes'])
    elapsed = max(r['elapsed_s'] for r in results)
    figures = {
        'groups': args.groups, 'storage': args.storage, 'duration_s': round(elapsed, 3),
        'matched_before_start': all(ready), 'acked': all(r['acked'] for r in results),
        'recorder_rc': rc,
        'messages_written': sum(in_bag.values()),
        'messages_per_s': round(sum(in_bag.values()) / elapsed, 1),
        'dropped': {t: sent[t] - in_bag.get(t, 0) for t in sorted(sent)},
        'published': sent,
        'recorder_cpu_percent_of_core': round(100.0 * (cpu1 - cpu0) / (t1 - t0), 1),
        'bag_mib_per_min': round(size / 2**20 / elapsed * 60.0, 2),
        'nodes': nodes,
    }
    if tmp is not None:
        shutil.rmtree(tmp)
    print(f'groups {figures["groups"]}, storage {args.storage}, {elapsed:.1f} s, '
          f'recorder exit {rc}, matched before the start: {figures["matched_before_start"]}, '
          f'every message acknowledged: {figures["acked"]}')
    print(f'messages written: {figures["messages_written"]} ({figures["messages_per_s"]} /s)')
    print(f'recorder CPU: {figures["recorder_cpu_percent_of_core"]} % of one core')
    print(f'bag size: {figures["bag_mib_per_min"]} MiB per minute')
    print(f'{"topic":36s} {"published":>10} {"in bag":>10} {"dropped":>8}')
    for t in sorted(sent):
        print(f'{t:36s} {sent[t]:10d} {in_bag.get(t, 0):10d} {figures["dropped"][t]:8d}')
    if nodes:
        print(f'{"node":34s} {"ticks":>8} {"rate Hz":>8} {"skipped":>8} {"late tk":>8} '
              f'{"late in":>8} {"faults":>7} {"stale":>6}')
        for name, v in sorted(nodes.items()):
            print(f'{name:34s} {v["ticks"]:8d} {v["rate_hz"]:8.1f} {v["skipped_samples"]:8d} '
                  f'{v["late_ticks"]:8d} {v["late_samples"]:8d} {v["fault_events"]:7d} '
                  f'{v["stale_events"]:6d}')
    if args.json:
        print(json.dumps(figures, indent=2))
    return 0 if all(v == 0 for v in figures['dropped'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
