"""
Recorder benchmark: the graph at 1 kHz with ``bag_recorder`` for a set duration.

Prints messages per second written, dropped messages per topic (published minus in the bag),
the recorder's CPU (percent of one core, from /proc) and the bag size per minute.

The graph (``--graph real``: the six nodes of one valve from ``ceva_ros.ros.graph`` in one
process, each its own timer, DDS between them; ``--graph valve``: the same six on the scheduled
in-process bus, as ``ros2 run ceva_ros valve`` runs them, every topic still published to DDS for
the recorder; ``--graph synthetic``: five JointState and one TimeReference publishers at 1 kHz)
runs
in a child process that counts every ``publish`` call. It builds its nodes but does not spin
them until every publisher has matched the recorder, so that no message is published before the
recorder can receive it; after ``--duration`` s it stops, waits for the acknowledgements of the
reliable publishers, and prints its counts. Then the recorder gets SIGINT and the bag's metadata
is compared with the counts.

    .venv/bin/python benchmarks/recorder.py --duration 600 --graph real
    .venv/bin/python benchmarks/recorder.py --duration 600 --graph valve

For the bench graphs it also prints each node's ticks, achieved rate, skipped samples, late
ticks, fault events (e.g. ``servo_command_lost``) and stale-input events.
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


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def graph_main(args):
    """Child process: build the graph, wait for the recorder, publish, print counts."""
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    bench_nodes = []
    if args.graph == 'real':
        from ceva_ros.ros.graph import build_valve
        nodes = bench_nodes = build_valve(context)
    elif args.graph == 'valve':
        from ceva_ros.ros.bus import LocalBus
        from ceva_ros.ros.graph import build_valve
        from ceva_ros.ros.scheduler import SampleScheduler
        bus = LocalBus(scheduled=True)
        bench_nodes = build_valve(context, bus=bus)
        nodes = bench_nodes + [SampleScheduler(bus, 1e-3, context=context)]
    else:
        from ceva_ros.recording.synthetic import SyntheticPublishers
        pubs = SyntheticPublishers(
            context, joint_topics=[f'synthetic/joint{i}' for i in range(5)],
            time_topics=['synthetic/time0'])
        pubs.start()
        nodes = [pubs.node]
    counts, publishers = {}, []
    for node in nodes:
        for pub in list(node.publishers):
            name = pub.topic_name
            if name in ('/rosout', '/parameter_events'):
                continue
            counts.setdefault(name, 0)
            publishers.append(pub)

            def counting(msg, _orig=pub.publish, _name=name):
                counts[_name] += 1
                return _orig(msg)
            pub.publish = counting
    topics = sorted(counts)
    print(json.dumps({'topics': topics}), flush=True)
    # Wait (bounded) until the recorder subscribed to every topic and every publisher matched
    # every subscription the graph knows of; nothing spins yet, so nothing is published.
    probe = nodes[0]
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        ready = True
        for pub in publishers:
            infos = probe.get_subscriptions_info_by_topic(pub.topic_name)
            if not any(i.node_name == 'bag_recorder' for i in infos):
                ready = False
            elif pub.get_subscription_count() < len(infos):
                ready = False
        if ready:
            break
        time.sleep(0.05)  # graph polling in a benchmark harness, not a test
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    if bench_nodes:
        from ceva_ros.ros.base_node import tune_gc
        tune_gc()  # as the node executables do
    t0 = time.monotonic()
    print(json.dumps({'go': ready}), flush=True)
    driver = next((n for n in nodes if getattr(n, 'drives_executor', False)), None)
    if driver is not None:  # the valve executable's loop (SampleScheduler.spin)
        driver.spin(executor, lambda: time.monotonic() - t0 >= args.duration)
    while time.monotonic() - t0 < args.duration:
        executor.spin_once(timeout_sec=0.1)
    elapsed = time.monotonic() - t0
    executor.shutdown(timeout_sec=1.0)
    for node in nodes:
        for timer in list(node.timers):
            node.destroy_timer(timer)
    acked = all(p.wait_for_all_acked(Duration(seconds=10)) for p in publishers)
    node_stats = {n.fqn: {'ticks': n.ticks, 'rate_hz': round(n.ticks / elapsed, 1),
                          'skipped_samples': n.skipped_samples, 'late_ticks': n.late_ticks,
                          'fault_events': n.fault_events,
                          'stale_events': sum(i.stale_events for i in n.inputs.values())}
                  for n in bench_nodes}
    print(json.dumps({'sent': counts, 'elapsed_s': elapsed, 'acked': acked,
                      'nodes': node_stats}), flush=True)
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)
    return 0


def main(argv=None):
    """Run the benchmark and print its figures."""
    p = argparse.ArgumentParser(description='bag_recorder benchmark')
    p.add_argument('--duration', type=float, default=5.0, help='seconds of publishing')
    p.add_argument('--graph', choices=('real', 'valve', 'synthetic', 'auto'), default='auto')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--out', help='bag directory (default: a temporary one, removed)')
    p.add_argument('--json', action='store_true', help='print the figures as JSON')
    p.add_argument('--role', choices=('main', 'graph'), default='main', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.graph == 'auto':
        try:
            import ceva_ros.ros.graph  # noqa: F401
            args.graph = 'real'
        except ImportError:
            args.graph = 'synthetic'
    if args.role == 'graph':
        return graph_main(args)

    from ceva_ros.recording.bagtools import read_metadata
    from ceva_ros.recording.process import RecorderProcess
    tmp = None
    if args.out:
        bag = Path(args.out)
    else:
        tmp = Path(tempfile.mkdtemp(prefix='recorder_bench_'))
        bag = tmp / 'bag'
    graph = subprocess.Popen(
        [sys.executable, __file__, '--role', 'graph', '--graph', args.graph, '--duration',
         str(args.duration)], stdout=subprocess.PIPE, text=True)
    topics = json.loads(graph.stdout.readline())['topics']
    recorder = RecorderProcess(bag, topics=topics, storage=args.storage).start()
    try:
        go = json.loads(graph.stdout.readline())
        cpu0, t0 = _cpu_seconds(recorder.proc.pid), time.monotonic()
        result = json.loads(graph.stdout.readline())
        cpu1, t1 = _cpu_seconds(recorder.proc.pid), time.monotonic()
        graph.wait(timeout=60)
    finally:
        rc = recorder.stop()
    meta = read_metadata(bag)
    in_bag = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    size = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
    sent = result['sent']
    elapsed = result['elapsed_s']
    figures = {
        'graph': args.graph, 'storage': args.storage, 'duration_s': round(elapsed, 3),
        'matched_before_start': go['go'], 'acked': result['acked'], 'recorder_rc': rc,
        'messages_written': sum(in_bag.values()),
        'messages_per_s': round(sum(in_bag.values()) / elapsed, 1),
        'dropped': {t: sent[t] - in_bag.get(t, 0) for t in sorted(sent)},
        'published': sent,
        'recorder_cpu_percent_of_core': round(100.0 * (cpu1 - cpu0) / (t1 - t0), 1),
        'bag_mib_per_min': round(size / 2**20 / elapsed * 60.0, 2),
        'nodes': result.get('nodes', {}),
    }
    if tmp is not None:
        shutil.rmtree(tmp)
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f'graph {figures["graph"]}, storage {args.storage}, {elapsed:.1f} s, '
              f'recorder exit {rc}')
        print(f'messages written: {figures["messages_written"]} '
              f'({figures["messages_per_s"]} /s)')
        print(f'recorder CPU: {figures["recorder_cpu_percent_of_core"]} % of one core')
        print(f'bag size: {figures["bag_mib_per_min"]} MiB per minute')
        print('per topic: published / in bag / dropped')
        for t in sorted(sent):
            print(f'  {t}: {sent[t]} / {in_bag.get(t, 0)} / {figures["dropped"][t]}')
        if figures['nodes']:
            print('per node: ticks / rate Hz / skipped samples / late ticks / fault events / '
                  'stale-input events')
            for name, v in sorted(figures['nodes'].items()):
                print(f'  {name}: {v["ticks"]} / {v["rate_hz"]} / {v["skipped_samples"]} / '
                      f'{v["late_ticks"]} / {v["fault_events"]} / {v["stale_events"]}')
    return 0 if all(v == 0 for v in figures['dropped'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
