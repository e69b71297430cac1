"""
The platform's floor: the bench graph's topology at 1 kHz with nodes that do no work.

One process per node of :data:`ceva_ros.ros.topics.TOPICS` (same node names, same 1 kHz topics,
same publishers and subscribers, same QoS, ``EventsExecutor``, raw publish / raw take, the gc
tuning of the real nodes), but each tick only publishes a fixed-size payload carrying its sample
number and send time, and each subscription only records arrival. What the issue-4 goals ask of
the real graph, this asks of rclpy and Fast DDS alone on this machine: whatever this misses, no
Python node code can meet. Printed per node: achieved rate, period deviation p50 / p99 / max,
ticks later than 2 ms, stalls (periods over 20 ms), CPU; per topic and subscriber: messages lost
and one-hop latency p50 / p99.

    .venv/bin/python benchmarks/rclpy_floor.py --duration 30
    .venv/bin/python benchmarks/rclpy_floor.py --duration 30 --one-process
    .venv/bin/python benchmarks/rclpy_floor.py --duration 30 --work-us 40   # busy-wait per tick
    .venv/bin/python benchmarks/rclpy_floor.py --lockstep 5000 [--one-process]

``--lockstep N``: the lockstep protocol of :mod:`ceva_ros.ros.lockstep` reduced to its minimum,
on the same topology: a clock node publishes step ``k`` (reliable), every node runs step ``k``
once it has the step and every input stamped ``k - 1``, publishes its outputs stamped ``k`` and
acknowledges; the clock keeps ``--window`` steps ahead of the lowest step not acknowledged by
all. Printed: steps per second over ``N`` steps.
"""

import argparse
import json
import os
import struct
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

CLK_TCK = os.sysconf('SC_CLK_TCK')
#: Payload: CDR header, sample k, send time (steady ns), padding to a 3-channel JointState's size.
PAYLOAD = struct.Struct('<4xqq')
PAYLOAD_SIZE = 160


def fastdds_env() -> str:
    """Return the Fast DDS / rmw settings of the environment (they change the figures)."""
    keys = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_BUILTIN_TRANSPORTS',
            'RMW_FASTRTPS_PUBLICATION_MODE', 'RMW_IMPLEMENTATION')
    return ', '.join(f'{k}={os.environ[k]}' for k in keys if k in os.environ) or 'defaults'


def topology():
    """Return {node: (published topics, subscribed topics)} of the 1 kHz signals."""
    from ceva_ros.ros import topics
    nodes = {}
    for key, t in topics.TOPICS.items():
        if t.rate != '1 kHz':
            continue
        nodes.setdefault(t.publisher, ([], []))[0].append(key)
        for s in t.subscribers:
            if s != 'users':
                nodes.setdefault(s, ([], []))[1].append(key)
    return nodes


def pct(values, q):
    if not values:
        return float('nan')
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def make_node(context, name, pubs, subs, work_ns):
    """One floor node: a 1 ms timer that publishes ``pubs``; raw subscriptions to ``subs``."""
    from ceva_ros.ros import topics
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    node = Node(name, context=context, namespace='/floor')
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    st = {'ticks': [], 'k': 0, 'arrivals': {key: [] for key in subs},
          'recording': False}
    publishers = [node.create_publisher(JointState, topics.topic(key).name, topics.SIGNAL_PUB_QOS)
                  for key in pubs]
    buf = bytearray(PAYLOAD_SIZE)

    def tick():
        now = time.monotonic_ns()
        k = st['k'] = st['k'] + 1
        if st['recording']:
            st['ticks'].append(now)
        if work_ns:
            end = now + work_ns
            while time.monotonic_ns() < end:
                pass
        PAYLOAD.pack_into(buf, 0, k, time.monotonic_ns())
        data = bytes(buf)
        for p in publishers:
            p.publish(data)

    def on_msg(key):
        arr = st['arrivals'][key]

        def cb(data):
            if st['recording']:
                k, sent = PAYLOAD.unpack_from(data, 0)
                arr.append((k, time.monotonic_ns() - sent))
        return cb

    for key in subs:
        node.create_subscription(JointState, topics.topic(key).name, on_msg(key),
                                 topics.SIGNAL_SUB_QOS_REALTIME, raw=True)
    node.create_timer(1e-3, tick, clock=steady)
    return node, st


def make_lockstep_node(context, name, pubs, subs, on_ack=None):
    """
    One lockstep floor node; ``name == 'clock'`` makes the clock (``on_ack`` unused).

    Returns (node, state); the clock's state has ``start(n)`` and ``done``.
    """
    from ceva_ros.ros import topics
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, TimeReference
    node = Node(name, context=context, namespace='/floor')
    step_name, ack_name = topics.topic('lockstep_step').name, topics.topic('lockstep_ack').name
    qos = topics.LOCKSTEP_QOS
    step = struct.Struct('<4xq')
    ack = struct.Struct('<4xqq')
    if name == 'clock':
        st = {'done_by': {}, 'k': 1, 'sent': 0, 'limit': 0, 'window': 1, 'nodes': on_ack}
        pub = node.create_publisher(Clock, step_name, qos)

        def release():
            last = min(st['limit'], st['k'] + st['window'] - 1)
            while st['sent'] < last:
                st['sent'] += 1
                pub.publish(step.pack(st['sent']))

        def cb(data):
            k, who = ack.unpack(data)
            done = st['done_by']
            done[who] = max(done.get(who, 0), k)
            while st['k'] <= st['limit'] and len(done) == st['nodes'] and \
                    min(done.values()) >= st['k']:
                st['k'] += 1
            release()
        node.create_subscription(TimeReference, ack_name, cb, qos, raw=True)
        st['release'] = release
        st['pub'] = pub
        return node, st
    me = abs(hash(name)) % (2 ** 62)
    st = {'pending': [], 'have': {key: set() for key in subs}, 'done': 0}
    publishers = [node.create_publisher(JointState, topics.topic(key).name, topics.SIGNAL_PUB_QOS)
                  for key in pubs]
    ack_pub = node.create_publisher(TimeReference, ack_name, qos)
    buf = bytearray(PAYLOAD_SIZE)

    def attempt():
        while st['pending']:
            k = st['pending'][0]
            if k > 1 and not all((k - 1) in have for have in st['have'].values()):
                return
            st['pending'].pop(0)
            for have in st['have'].values():
                have.discard(k - 1)
            PAYLOAD.pack_into(buf, 0, k, time.monotonic_ns())
            data = bytes(buf)
            for p in publishers:
                p.publish(data)
            st['done'] = k
            ack_pub.publish(ack.pack(k, me))

    def on_step(data):
        (k,) = step.unpack(data)
        if k > st['done'] and k not in st['pending']:
            st['pending'].append(k)
            attempt()

    def on_input(key):
        have = st['have'][key]

        def cb(data):
            have.add(PAYLOAD.unpack_from(data, 0)[0])
            attempt()
        return cb

    node.create_subscription(Clock, step_name, on_step, qos, raw=True)
    for key in subs:
        node.create_subscription(JointState, topics.topic(key).name, on_input(key),
                                 topics.SIGNAL_PUB_QOS, raw=True)
    return node, st


def start_rclpy():
    """Return ``(rclpy, context, executor)``: a private Context and its EventsExecutor."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    return rclpy, context, EventsExecutor(context=context)


def lockstep_child(names, steps, n_nodes, window):
    """Run the named lockstep floor nodes (and the clock, if named); print JSON."""
    from ceva_ros.ros.base_node import tune_gc
    nodes = topology()
    rclpy, context, executor = start_rclpy()
    built = []
    clock = None
    for name in names:
        if name == 'clock':
            node, clock = make_lockstep_node(context, 'clock', (), (), n_nodes)
        else:
            node, _ = make_lockstep_node(context, name, *nodes[name])
        executor.add_node(node)
        built.append(node)
    tune_gc()
    out = {}
    if clock is None:  # a node process: spin until the clock's process ends us
        end = time.monotonic() + 600
        while time.monotonic() < end and context.ok():
            executor.spin_once(timeout_sec=0.05)
    else:
        # wait until every node matched the step topic, run one step (discovery), then measure
        end = time.monotonic() + 30
        while clock['pub'].get_subscription_count() < n_nodes and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        for phase in ('warm-up', 'measure'):
            n = 1 if phase == 'warm-up' else steps
            clock['limit'] += n
            clock['window'] = 1 if phase == 'warm-up' else window
            t0 = time.monotonic()
            clock['release']()
            end = t0 + 120
            while clock['k'] <= clock['limit'] and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            wall = time.monotonic() - t0
        out = {'steps': steps, 'wall_s': wall, 'steps_per_s': steps / wall,
               'completed': clock['k'] - 2}
        print(json.dumps(out), flush=True)
    for node in built:
        node.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=context)


def run_lockstep(args) -> int:
    """Parent of ``--lockstep``: start the processes, print steps per second."""
    names = list(topology())
    groups = [names + ['clock']] if args.one_process else [[n] for n in names] + [['clock']]
    print(f'settings: lockstep floor, {len(names)} nodes + clock, '
          f'{"one process" if args.one_process else "one process per node"}, {args.lockstep} '
          f'steps, window {args.window}, ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, '
          f'discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, {os.cpu_count()} cores')
    procs = [subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), '--lockstep-child', ','.join(g),
         '--lockstep', str(args.lockstep), '--window', str(args.window)],
        stdout=subprocess.PIPE, text=True) for g in groups]
    try:
        out, _ = procs[-1].communicate(timeout=300)
        r = json.loads(out.strip().splitlines()[-1])
    finally:
        for pr in procs[:-1]:
            pr.terminate()
        for pr in procs[:-1]:
            pr.wait(timeout=30)
    print(f'steps {r["steps"]} (completed {r["completed"]}) in {r["wall_s"]:.2f} s: '
          f'{r["steps_per_s"]:.0f} steps per second '
          f'(goal {"10,000" if args.one_process else "2,000"} for the real graph)')
    return 0


def child(names, duration, settle, work_us):
    """Run the named floor nodes in this process; print their statistics as JSON."""
    from ceva_ros.ros.base_node import tune_gc
    nodes = topology()
    rclpy, context, executor = start_rclpy()
    built = []
    for name in names:
        pubs, subs = nodes[name]
        node, st = make_node(context, name, pubs, subs, int(work_us * 1000))
        executor.add_node(node)
        built.append((name, pubs, subs, node, st))
    tune_gc()
    t_end = time.monotonic() + settle
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    for *_, st in built:
        st['recording'] = True
    cpu0 = os.times()
    t0 = time.monotonic()
    t_end = t0 + duration
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    cpu1 = os.times()
    wall = time.monotonic() - t0
    for *_, st in built:
        st['recording'] = False
    out = {'cpu_pct': 100.0 * ((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)) / wall,
           'nodes': {}}
    for name, pubs, subs, node, st in built:
        ticks = st['ticks']
        dev = [abs((b - a) - 1_000_000) / 1e6 for a, b in zip(ticks, ticks[1:])]
        late = sum(1 for a, b in zip(ticks, ticks[1:]) if b - a > 2_000_000)
        stalls = sum(1 for a, b in zip(ticks, ticks[1:]) if b - a > 20_000_000)
        topics_out = {}
        for key, arr in st['arrivals'].items():
            ks = [k for k, _ in arr]
            span = (max(ks) - min(ks) + 1) if ks else 0
            lat = [ns / 1e6 for _, ns in arr]
            topics_out[key] = {'received': len(ks), 'lost': span - len(set(ks)),
                               'lat_p50_ms': pct(lat, 0.5), 'lat_p99_ms': pct(lat, 0.99)}
        out['nodes'][name] = {
            'rate_hz': (len(ticks) - 1) / ((ticks[-1] - ticks[0]) / 1e9) if len(ticks) > 1
            else 0.0,
            'dev_p50_ms': pct(dev, 0.5), 'dev_p99_ms': pct(dev, 0.99),
            'dev_max_ms': max(dev) if dev else float('nan'), 'late_2ms': late,
            'stalls_20ms': stalls,
            'subs': topics_out}
        node.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=context)
    print(json.dumps(out))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=30.0)
    p.add_argument('--settle', type=float, default=5.0, help='discovery time before measuring')
    p.add_argument('--one-process', action='store_true', help='all nodes in one process')
    p.add_argument('--work-us', type=float, default=0.0,
                   help="busy-wait this long in every tick (stands for the node's own work)")
    p.add_argument('--lockstep', type=int, default=0, metavar='N',
                   help='lockstep floor: run N steps instead of the real-time test')
    p.add_argument('--window', type=int, default=8, help='lockstep: steps kept ahead')
    p.add_argument('--child', help=argparse.SUPPRESS)
    p.add_argument('--lockstep-child', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.lockstep_child:
        names = args.lockstep_child.split(',')
        lockstep_child(names, args.lockstep, len(topology()), args.window)
        return 0
    if args.lockstep:
        return run_lockstep(args)
    if args.child:
        child(args.child.split(','), args.duration, args.settle, args.work_us)
        return 0
    names = list(topology())
    groups = [names] if args.one_process else [[n] for n in names]
    layout = 'one process' if args.one_process else 'one process per node'
    print(f'settings: {len(names)} nodes, {layout}, '
          f'duration {args.duration:g} s after {args.settle:g} s settle, work {args.work_us:g} us '
          f'per tick, payload {PAYLOAD_SIZE} B, ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, '
          f'discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, '
          f'Fast DDS env: {fastdds_env()}, {os.cpu_count()} cores')
    procs = [subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), '--child', ','.join(g),
         '--duration', str(args.duration), '--settle', str(args.settle),
         '--work-us', str(args.work_us)], stdout=subprocess.PIPE, text=True) for g in groups]
    results = []
    for pr in procs:
        out, _ = pr.communicate(timeout=args.duration + args.settle + 60)
        results.append(json.loads(out.strip().splitlines()[-1]))
    print(f'\n{"node":24s} {"rate Hz":>8} {"p50 ms":>7} {"p99 ms":>7} {"max ms":>7} '
          f'{"late>2ms":>8} {">20ms":>6} {"CPU %":>6}')
    lats = []
    for g, r in zip(groups, results):
        for name in g:
            v = r['nodes'][name]
            cpu = f'{r["cpu_pct"]:6.1f}' if len(g) == 1 else '-'
            print(f'{name:24s} {v["rate_hz"]:8.1f} {v["dev_p50_ms"]:7.3f} {v["dev_p99_ms"]:7.3f} '
                  f'{v["dev_max_ms"]:7.2f} {v["late_2ms"]:8d} {v["stalls_20ms"]:6d} {cpu:>6}')
    if len(groups) == 1:
        print(f'{"(whole process)":24s} {"":8} {"":7} {"":7} {"":7} {"":8} {"":6} '
              f'{results[0]["cpu_pct"]:6.1f}')
    print(f'\n{"topic -> subscriber":48s} {"received":>8} {"lost":>5} {"lat p50":>8} '
          f'{"lat p99":>8}')
    for g, r in zip(groups, results):
        for name in g:
            for key, v in r['nodes'][name]['subs'].items():
                lats.append(v['lat_p99_ms'])
                print(f'{key + " -> " + name:48s} {v["received"]:8d} {v["lost"]:5d} '
                      f'{v["lat_p50_ms"]:8.3f} {v["lat_p99_ms"]:8.3f}')
    rates = [r['nodes'][n]['rate_hz'] for g, r in zip(groups, results) for n in g]
    p99s = [r['nodes'][n]['dev_p99_ms'] for g, r in zip(groups, results) for n in g]
    print(f'\nsummary: rate {min(rates):.1f}-{max(rates):.1f} Hz (goal >= 995), period p99 '
          f'{min(p99s):.3f}-{max(p99s):.3f} ms (goal <= 0.5), latency p99 {min(lats):.3f}-'
          f'{max(lats):.3f} ms (goal <= 1), CPU total '
          f'{sum(r["cpu_pct"] for r in results):.0f} % of one core')
    return 0


if __name__ == '__main__':
    sys.exit(main())
