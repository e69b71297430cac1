"""
The platform's floor: the bench graph's topology at 1 kHz with nodes that do no work.

Raw rclpy only (no ceva_ros runtime): the six blocks and their wires come from
:data:`ceva_ros.core.wiring.WIRES`, topic names and QoS from :mod:`ceva_ros.ros.topics`; every
message is a raw 160-byte payload carrying its sample index and send time (the size of a
3-channel JointState), published with ``publish(bytes)`` and taken raw. Whatever this misses,
no node code can meet; the gap between it and ``benchmarks/graph.py`` is what the node code
costs. Modes:

* ``--groups one|bench|each|LIST`` (real time): the process groups of the bench runtime. Each
  process runs ONE 1 kHz sample loop for its nodes, on the wall clock's grid, as the runtime's
  ``RealtimeClock`` does: it serves the executor until ``--margin-us`` before each sample, then
  busy-waits, polling its cross-process subscriptions
  (``sub.handle.take_message(sub.msg_type, sub.raw)``); it runs up to ``--catch-up`` late
  samples back to back and skips (counts) beyond. At sample ``k`` it counts, per cross-process
  input, a *late* sample when ``k - 1`` has not arrived, busy-waits ``--work-us``, and
  publishes the group's wires that another process consumes, stamped ``k``. Every process
  starts on one sample (0.5 s after all are matched) and runs ``--duration`` s of samples.
  ``LIST`` is groups separated by ``:`` of nodes separated by ``,``.
* ``--lockstep N --groups LAYOUT``: the runtime's data-driven lockstep reduced to its minimum:
  a group runs sample ``k`` once it has every cross-process input's sample ``k - 1`` (the first
  sample needs none) and publishes its outputs stamped ``k``; a group with no cross-process
  input paces itself on a consumer's output (it runs ``k`` once that output reached
  ``k - --window``). Printed: samples per second over ``N`` samples.
* no ``--groups`` (real time): every node its own ``rclpy`` 1 ms timer, one process per node
  (as six plain ``ros2 run`` nodes would), or ``--one-process``: all six timers in one process.

Printed as ``benchmarks/graph.py`` prints the bench (the same columns, one 1 s window rule):
per node rate, period deviation p50 / p99 (median and worst 1 s window) / max, skipped samples
and late cross-process samples; per cross-process input late samples and one-hop latency
(taken minus the ``k * Ts`` stamp, as the runtime's diagnostics measure it; and taken minus
the send time); CPU per process.

    .venv/bin/python benchmarks/rclpy_floor.py --groups each --duration 60
    .venv/bin/python benchmarks/rclpy_floor.py --groups bench --duration 60 --work-us 150
    .venv/bin/python benchmarks/rclpy_floor.py --lockstep 5000 --groups each
    .venv/bin/python benchmarks/rclpy_floor.py --duration 30 [--one-process]   # 1 ms timers
"""

import argparse
import json
import os
import statistics
import struct
import subprocess
import sys
import threading
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ceva_ros.core.topology import layout_text  # noqa: E402 (plain Python, no ROS)

#: Payload: CDR header, sample k, send time (ns), padding to a 3-channel JointState's size.
PAYLOAD = struct.Struct('<4xqq')
PAYLOAD_SIZE = 160
TS_NS = 1_000_000
WINDOW_NS = 1_000_000_000
NAMESPACE = '/floor'
#: Lockstep: samples run back to back before the executor gets a turn (as the runtime).
BATCH = 20
#: Real time: the executor is served at least this often (ns), as the runtime does.
SERVE_EVERY_NS = 10_000_000


# -- the bench's blocks and wires ---------------------------------------------------------------
def blocks():
    """Return the six blocks in build order."""
    from ceva_ros.core.wiring import BLOCKS
    return tuple(BLOCKS)


def presets():
    """Return the layouts one, bench and each (the registry's, built from the blocks here)."""
    b = blocks()
    return {'one': (b,),
            'bench': (('plant_emulator', 'open_detector', 'close_detector'),
                      ('damping_identifier', 'timing_controller', 'ecu_timing_generator')),
            'each': tuple((n,) for n in b)}


def parse_groups(text):
    """``one``, ``bench``, ``each`` or ``a,b:c,...`` -> tuple of groups (ValueError if bad)."""
    known = presets()
    if text in known:
        return known[text]
    groups = tuple(tuple(n.strip() for n in part.split(',') if n.strip())
                   for part in text.split(':'))
    seen = [n for g in groups for n in g]
    for n in seen:
        if n not in blocks():
            raise ValueError(f'unknown node {n!r}; known: {", ".join(blocks())}')
    if sorted(seen) != sorted(blocks()) or any(not g for g in groups):
        raise ValueError(f'layout {text!r}: every node exactly once ({", ".join(blocks())})')
    return groups


def process_label(nodes):
    """Name a process as the registry names its group (valve, hardware, microautobox, ...)."""
    p = presets()
    names = {frozenset(p['one'][0]): 'valve', frozenset(p['bench'][0]): 'hardware',
             frozenset(p['bench'][1]): 'microautobox'}
    nodes = tuple(nodes)
    if frozenset(nodes) in names:
        return names[frozenset(nodes)]
    return nodes[0] if len(nodes) == 1 else f'group_{nodes[0]}'


def wires():
    """Return ``{key: (producer, consumers)}`` of the 1 kHz wires."""
    from ceva_ros.core.wiring import WIRES
    return {k: (w.producer, tuple(w.consumers)) for k, w in WIRES.items()}


def topology():
    """Return {node: (published wires, consumed wires)} (every block, in build order)."""
    nodes = {b: ([], []) for b in blocks()}
    for key, (producer, consumers) in wires().items():
        nodes[producer][0].append(key)
        for c in consumers:
            nodes[c][1].append(key)
    return nodes


def topic_name(key):
    """Return the topic of a wire (relative, under :data:`NAMESPACE`)."""
    from ceva_ros.ros import topics
    return topics.TOPICS[key].name


# -- statistics (shared with benchmarks/graph.py) -----------------------------------------------
def pct(values, q):
    """Return the ``q`` quantile of ``values`` (nan for none)."""
    if not values:
        return float('nan')
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def by_window(times_ns, values, t0_ns):
    """Return the values grouped by 1 s window of their times (in window order)."""
    out = {}
    for t, v in zip(times_ns, values):
        out.setdefault((t - t0_ns) // WINDOW_NS, []).append(v)
    return [out[i] for i in sorted(out)]


def median(values):
    """Return the median of ``values`` (nan for none)."""
    values = [v for v in values if v == v]
    return statistics.median(values) if values else float('nan')


def worst(values):
    """Return the largest of ``values`` (nan for none)."""
    values = [v for v in values if v == v]
    return max(values) if values else float('nan')


def summarize(r):
    """
    Return the headline figures of a real-time result (both scripts' goal checks).

    ``rate_min_hz``: the slowest node; ``skipped``: the most any node skipped;
    ``p99_worst_ms`` / ``p99_median_ms``: period deviation p99 of the worst 1 s window / the
    median window, worst node; ``late_share``: late cross-process samples / samples taken over
    every cross-process input; ``late_worst_share``: the worst input's; ``latency_p99_ms``:
    the worst input's worst-window one-hop latency p99 (nan without cross-process inputs).
    """
    nodes = list(r['nodes'].values())
    inputs = r.get('inputs', [])
    taken = sum(i.get('taken', 0) for i in inputs)
    late = sum(i.get('late', 0) for i in inputs)
    return {
        'rate_min_hz': min((n['rate_hz'] for n in nodes), default=float('nan')),
        'skipped': max((n.get('skipped_samples', 0) for n in nodes), default=0),
        'p99_worst_ms': worst([n['period_dev_p99_worst_ms'] for n in nodes]),
        'p99_median_ms': worst([n['period_dev_p99_ms'] for n in nodes]),
        'late': late,
        'late_share': late / taken if taken else 0.0,
        'late_worst_share': max((i['late_share'] for i in inputs if 'late_share' in i),
                                default=0.0),
        'latency_p99_ms': worst([i.get('latency_p99_worst_ms', float('nan')) for i in inputs]),
        'latency_p50_ms': median([i.get('latency_p50_ms', float('nan')) for i in inputs]),
        'cpu_total_pct': sum(p.get('cpu_pct', 0.0) for p in r.get('processes', {}).values()),
        'cross_inputs': len(inputs),
    }


def _f(value, fmt, missing='-'):
    if value is None or (isinstance(value, float) and value != value):
        return missing
    return format(value, fmt)


def print_realtime(r, out=None):
    """Print a real-time result (bench or floor) as one table per nodes, inputs, processes."""
    out = out or sys.stdout
    n = f', {r["samples"]} samples per group' if r.get('samples') else ''
    print(f'\n== real time, {r["label"]} ({r["kind"]}), {r["duration_s"]:.1f} s{n}', file=out)
    print(f'{"node":22s} {"process":28s} {"rate Hz":>8} {"p50 ms":>7} {"p99 ms":>7} '
          f'{"p99 wst":>7} {"max ms":>7} {"ticks":>7} {"skipped":>7} {"late":>6} {"late %":>7}',
          file=out)
    for name, v in r['nodes'].items():
        print(f'{name:22s} {v.get("process", "-"):28s} {_f(v.get("rate_hz"), "8.1f"):>8} '
              f'{_f(v.get("period_dev_p50_ms"), "7.3f"):>7} '
              f'{_f(v.get("period_dev_p99_ms"), "7.3f"):>7} '
              f'{_f(v.get("period_dev_p99_worst_ms"), "7.3f"):>7} '
              f'{_f(v.get("period_dev_max_ms"), "7.2f"):>7} {_f(v.get("ticks"), "d"):>7} '
              f'{_f(v.get("skipped_samples"), "d"):>7} {_f(v.get("late_samples"), "d"):>6} '
              f'{_f(100.0 * v["late_share"] if "late_share" in v else None, "7.3f"):>7}',
              file=out)
    inputs = r.get('inputs', [])
    if inputs:
        print(f'{"cross-process input (topic -> node)":44s} {"late":>6} {"late %":>7} '
              f'{"lat p50":>7} {"lat p99":>7} {"p99 wst":>7} {"hop p50":>7} {"hop p99":>7}',
              file=out)
        for i in inputs:
            share = 100.0 * i['late_share'] if 'late_share' in i else None
            print(f'{i["topic"] + " -> " + i["node"]:44s} {_f(i.get("late"), "d"):>6} '
                  f'{_f(share, "7.3f"):>7} {_f(i.get("latency_p50_ms"), "7.3f"):>7} '
                  f'{_f(i.get("latency_p99_ms"), "7.3f"):>7} '
                  f'{_f(i.get("latency_p99_worst_ms"), "7.3f"):>7} '
                  f'{_f(i.get("hop_p50_ms"), "7.3f"):>7} {_f(i.get("hop_p99_ms"), "7.3f"):>7}',
                  file=out)
    else:
        print('(no cross-process input: every wire is in-process)', file=out)
    print(f'{"process":28s} {"CPU %":>6}  nodes (CPU: % of one core)', file=out)
    for label, p in r.get('processes', {}).items():
        print(f'{label:28s} {_f(p.get("cpu_pct"), "6.1f"):>6}  {",".join(p.get("nodes", []))}',
              file=out)
    s = summarize(r)
    print(f'summary: rate >= {_f(s["rate_min_hz"], ".1f")} Hz, skipped <= {s["skipped"]}, '
          f'period p99 {_f(s["p99_median_ms"], ".3f")} ms (median window, worst node), '
          f'{_f(s["p99_worst_ms"], ".3f")} ms (worst window), late {s["late"]} '
          f'({100.0 * s["late_share"]:.3f} %, worst input {100.0 * s["late_worst_share"]:.3f} '
          f'%), one-hop latency p99 {_f(s["latency_p99_ms"], ".3f")} ms (worst window), '
          f'CPU {s["cpu_total_pct"]:.0f} % of one core in all', file=out)
    print("(p50 / p99: median over the 1 s windows of each window's figure; p99 wst: the worst "
          'window; late: sample k - 1 of a cross-process input not there at tick k; lat: taken '
          'minus the k * Ts stamp, hop: taken minus the send time)', file=out)


def tick_stats(starts_ns, skipped, t0_ns):
    """Per-node figures from the steady start times of every tick."""
    devs = [abs((b - a) - TS_NS) / 1e6 for a, b in zip(starts_ns, starts_ns[1:])]
    wins = by_window(starts_ns[1:], devs, t0_ns)
    counts = by_window(starts_ns, [1] * len(starts_ns), t0_ns)
    span = (starts_ns[-1] - starts_ns[0]) / 1e9 if len(starts_ns) > 1 else 0.0
    return {
        'ticks': len(starts_ns),
        'rate_hz': (len(starts_ns) - 1) / span if span else float('nan'),
        'period_dev_p50_ms': median([pct(w, 0.5) for w in wins]),
        'period_dev_p99_ms': median([pct(w, 0.99) for w in wins]),
        'period_dev_p99_worst_ms': worst([pct(w, 0.99) for w in wins]),
        'period_dev_max_ms': worst([max(w) for w in wins]),
        'skipped_samples': skipped,
        'rate_series_hz': [float(len(c)) for c in counts[:-1]] or [float(len(starts_ns))],
        'p99_series_ms': [pct(w, 0.99) for w in wins],
    }


def latency_stats(arrivals, t0_ns):
    """Per-input latency figures from ``[(taken_ns, stamp_latency_ns, hop_ns)]``."""
    times = [a[0] for a in arrivals]
    lat = by_window(times, [a[1] / 1e6 for a in arrivals], t0_ns)
    hop = [a[2] / 1e6 for a in arrivals]
    return {'latency_p50_ms': median([pct(w, 0.5) for w in lat]),
            'latency_p99_ms': median([pct(w, 0.99) for w in lat]),
            'latency_p99_worst_ms': worst([pct(w, 0.99) for w in lat]),
            'hop_p50_ms': pct(hop, 0.5), 'hop_p99_ms': pct(hop, 0.99)}


# -- rclpy ---------------------------------------------------------------------------------------
def start_rclpy():
    """Return ``(rclpy, context, executor)``: a private Context and its EventsExecutor."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    return rclpy, context, EventsExecutor(context=context)


def tune_gc():
    """Freeze what start-up allocated and raise the gc thresholds, as the bench processes do."""
    import gc
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 50, 1_000_000_000)


def cpu_seconds():
    """Return user + system CPU time of this process (s)."""
    t = os.times()
    return t.user + t.system


def context_switches(pid='self'):
    """Return the voluntary context switches of a process, all its threads (/proc)."""
    n = 0
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return 0
    for tid in tasks:
        try:
            with open(f'/proc/{pid}/task/{tid}/status') as f:
                for line in f:
                    if line.startswith('voluntary_ctxt_switches'):
                        n += int(line.split()[1])
                        break
        except OSError:  # a thread that ended meanwhile
            pass
    return n


class FloorInput:
    """A cross-process input of one node: its subscription, newest sample, late count."""

    def __init__(self, node, key, qos, recording, topic=None):
        from sensor_msgs.msg import JointState
        self.key = key
        self.node_name = node.get_name()
        self.newest = -1
        self.late = 0
        self.taken = 0
        self.arrivals = []
        self.recording = recording  # a one-element list: record arrivals when true
        self.on_arrival = None
        self.sub = None
        if qos is None:  # (fed from a cable: no subscription of its own)
            return
        self.sub = node.create_subscription(JointState, topic or topic_name(key), self.on_msg,
                                            qos, raw=True)
        self._take = self.sub.handle.take_message
        self._args = (self.sub.msg_type, self.sub.raw)

    def on_msg(self, data):
        """Take one message: the newest sample index; arrival times while recording."""
        k, sent = PAYLOAD.unpack_from(data, 0)
        if k > self.newest:
            self.newest = k
        if self.recording[0]:
            now = time.time_ns()
            self.arrivals.append((now, now - k * TS_NS, now - sent))
        if self.on_arrival is not None:
            self.on_arrival()

    def poll(self):
        """Take every message waiting, without the executor (as the runtime's ``poll``)."""
        if self.sub is None:
            return
        take, args = self._take, self._args
        while True:
            got = take(*args)
            if got is None:
                return
            self.on_msg(got[0])


class FloorCable(FloorInput):
    """A cable taken in one process: each message is an arrival of every input it feeds."""

    def __init__(self, node, name, qos, recording):
        super().__init__(node, name, qos, [False], topic=name)
        self.fed = []

    def on_msg(self, data):
        """Take one cable message: an arrival of each of its inputs."""
        for inp in self.fed:
            inp.on_msg(data)


class FloorGroup:
    """
    One process group of the floor: its nodes, the wires it publishes, its inputs.

    Publishes only the wires another process consumes (the runtime publishes a wire to DDS
    only while something outside subscribes); takes every cross-process input of its nodes
    (one subscription per consuming node, as the runtime); lockstep: a group with no
    cross-process input also subscribes to a consumer's output to pace itself.
    """

    def __init__(self, context, layout, index, lockstep, cable=True):
        from ceva_ros.core.topology import cable_name, cable_wires
        from ceva_ros.ros import topics
        from rclpy.node import Node
        self.layout = layout
        self.members = tuple(layout[index])
        where = {n: i for i, g in enumerate(layout) for n in g}
        sub_qos = topics.SIGNAL_SUB_QOS_LOCKSTEP if lockstep else topics.SIGNAL_SUB_QOS_REALTIME
        self.recording = [False]
        self.nodes = {n: Node(n, context=context, namespace=NAMESPACE) for n in self.members}
        self.subscribers = self._subscriptions(where, lockstep)  # key -> subscriptions outside
        # the runtime's cables (ceva_ros.ros.cable): a group's wires to the others in one
        # message per sample, when it sends two or more
        on_cable = {k: g for g in layout for k in cable_wires(layout, tuple(g))} if cable else {}
        from sensor_msgs.msg import JointState
        self.publishers = []
        self.expected = []
        mine = cable_wires(layout, self.members) if cable else ()
        if mine:
            pub = self.nodes[self.members[0]].create_publisher(
                JointState, cable_name(self.members), topics.SIGNAL_PUB_QOS)
            self.publishers.append(pub)
            self.expected.append(len({where[c] for k in mine for c in wires()[k][1]
                                      if where.get(c, index) != index}))
        for n in self.members:
            for key in topology()[n][0]:
                want = self.subscribers.get(key, 0)
                if want and key not in mine:
                    pub = self.nodes[n].create_publisher(JointState, topic_name(key),
                                                         topics.SIGNAL_PUB_QOS)
                    self.publishers.append(pub)
                    self.expected.append(want)
        self.inputs = []
        self.cables = {}
        for n in self.members:
            for key in topology()[n][1]:
                if wires()[key][0] in self.members:
                    continue
                if key in on_cable:
                    name = cable_name(tuple(on_cable[key]))
                    if name not in self.cables:
                        self.cables[name] = FloorCable(self.nodes[self.members[0]], name,
                                                       sub_qos, self.recording)
                    inp = FloorInput(self.nodes[n], key, None, self.recording)
                    self.cables[name].fed.append(inp)
                else:
                    inp = FloorInput(self.nodes[n], key, sub_qos, self.recording)
                self.inputs.append(inp)
        self.pace = []
        if lockstep and not self.inputs:
            for key in self._pace_keys(self.members):
                self.pace.append(FloorInput(self.nodes[self.members[0]], key, sub_qos,
                                            self.recording))

    @staticmethod
    def _pace_keys(members):
        """Lockstep pacing: the first output of each consumer outside the group (runtime's)."""
        out, seen = [], set()
        for block in members:
            for key in topology()[block][0]:
                for consumer in wires()[key][1]:
                    if consumer in members or consumer in seen:
                        continue
                    seen.add(consumer)
                    outs = topology()[consumer][0]
                    if outs and wires()[outs[0]][0] not in members:
                        out.append(outs[0])
        return out

    def _subscriptions(self, where, lockstep):
        """Return how many subscriptions of other processes each wire has."""
        count = {}
        for i, g in enumerate(self.layout):
            for n in g:
                for key in topology()[n][1]:
                    if where[wires()[key][0]] != i:
                        count[key] = count.get(key, 0) + 1
            if lockstep and not any(where[wires()[key][0]] != i
                                    for n in g for key in topology()[n][1]):
                for key in self._pace_keys(tuple(g)):
                    count[key] = count.get(key, 0) + 1
        return count

    def matched(self):
        """Return True when every publisher and every subscription is matched."""
        for pub, want in zip(self.publishers, self.expected):
            if pub.get_subscription_count() < want:
                return False
        subs = [i for i in self.inputs + self.pace if i.sub is not None]
        subs += list(self.cables.values())
        return all(i.sub.get_publisher_count() >= 1 for i in subs)

    def poll(self):
        """Take what waits on every cross-process subscription."""
        for i in self.inputs:
            i.poll()
        for i in self.pace:
            i.poll()
        for c in self.cables.values():
            c.poll()

    def publish(self, k, buf):
        """Publish sample ``k`` (stamped with the send time) on every published wire."""
        PAYLOAD.pack_into(buf, 0, k, time.time_ns())
        data = bytes(buf)
        for pub in self.publishers:
            pub.publish(data)

    def destroy(self):
        """Destroy the nodes."""
        for node in self.nodes.values():
            node.destroy_node()


def _wait_matched(group, timeout_s):
    t0 = time.monotonic()
    while not group.matched():
        if time.monotonic() - t0 > timeout_s:
            return False
        time.sleep(0.05)  # graph polling before the run, not a wait for behaviour
    return True


def _emit(obj):
    print(json.dumps(obj), flush=True)


def group_child(args):
    """Child process of ``--groups``: one group; ready, wait for ``go``, run, print JSON."""
    from rclpy.task import Future
    layout = parse_groups(args.groups)
    index = args.group_child
    lockstep = bool(args.lockstep)
    rclpy, context, executor = start_rclpy()
    group = FloorGroup(context, layout, index, lockstep, cable=not args.no_cable)
    for node in group.nodes.values():
        executor.add_node(node)
    matched = _wait_matched(group, 60.0)
    tune_gc()
    _emit({'ready': matched})
    go = sys.stdin.readline().split()
    start_ns = int(go[1]) if len(go) > 1 else 0
    never = Future()
    buf = bytearray(PAYLOAD_SIZE)
    try:
        if lockstep:
            res = _lockstep_loop(group, executor, never, buf, args.lockstep, args.window)
        else:
            res = _realtime_loop(group, executor, buf, start_ns, args, index == 0)
    finally:
        executor.shutdown(timeout_sec=1.0)
        group.destroy()
        rclpy.try_shutdown(context=context)
    res['matched'] = matched
    _emit({'result': res})


def _realtime_loop(group, executor, buf, start_ns, args, show_progress):
    """Run the samples as the runtime's RealtimeClock.spin does, reduced to the minimum."""
    n = int(round(args.duration * 1000))
    margin = int(args.margin_us * 1000)
    work = int(args.work_us * 1000)
    catch_up = args.catch_up * TS_NS
    inputs = group.inputs
    poll = group.poll
    now_ns = time.time_ns
    mono = time.monotonic_ns
    starts = []
    ticks = skipped = 0
    last_k = None
    deadline = -(-start_ns // TS_NS) * TS_NS
    served = mono()
    cpu0 = t_cpu0 = None
    shown = time.monotonic()
    group.recording[0] = True
    while ticks < n:
        rem = deadline - now_ns()
        if rem > margin:
            executor.spin_once(timeout_sec=min(rem - margin, 50_000_000) / 1e9)
            served = mono()
            continue
        if mono() - served > SERVE_EVERY_NS:
            executor.spin_once(timeout_sec=0.0)
            served = mono()
        while now_ns() < deadline:
            poll()
        poll()
        k = deadline // TS_NS
        steady = mono()
        if last_k is not None and k > last_k + 1:
            skipped += k - last_k - 1
        last_k = k
        if cpu0 is None:
            cpu0, t_cpu0 = cpu_seconds(), steady
        starts.append(steady)
        for inp in inputs:
            inp.taken += 1
            if 0 <= inp.newest < k - 1:
                inp.late += 1
        if work:
            end = steady + work
            while mono() < end:
                pass
        group.publish(k, buf)
        ticks += 1
        deadline += TS_NS
        now = now_ns()
        if now >= deadline + catch_up:
            deadline = (now // TS_NS + 1) * TS_NS
        if show_progress and time.monotonic() - shown >= 10.0:
            shown = time.monotonic()
            print(f'  floor {args.label}: {ticks}/{n} samples', file=sys.stderr, flush=True)
    cpu1, t_cpu1 = cpu_seconds(), mono()
    group.recording[0] = False
    t0 = starts[0] if starts else 0
    stats = tick_stats(starts, skipped, t0)
    stats['late_samples'] = sum(i.late for i in inputs)
    taken = sum(i.taken for i in inputs)
    if inputs:
        stats['late_share'] = stats['late_samples'] / taken if taken else 0.0
    res_inputs = []
    for i in inputs:
        d = {'topic': topic_name(i.key), 'node': i.node_name, 'late': i.late,
             'taken': i.taken, 'late_share': i.late / i.taken if i.taken else 0.0}
        d.update(latency_stats(i.arrivals, t0))
        res_inputs.append(d)
    wall = (t_cpu1 - t_cpu0) / 1e9 if t_cpu0 is not None else 0.0
    return {'nodes': {m: dict(stats) for m in group.members}, 'inputs': res_inputs,
            'cpu_pct': 100.0 * (cpu1 - cpu0) / wall if wall else float('nan'),
            'wall_s': wall, 'samples': n}


def _lockstep_loop(group, executor, never, buf, samples, window):
    """Run the samples as the runtime's data-driven LockstepClock does, reduced to the minimum."""
    limit = samples - 1
    state = {'k': 0, 'running': False, 'again': False}
    inputs, pace = group.inputs, group.pace

    def ready(k):
        if k == 0:
            return True
        want = k - 1
        for i in inputs:
            if i.newest < want:
                return False
        lead = k - window
        if lead > 0:
            for p in pace:
                if p.newest < lead:
                    return False
        return True

    def poke():
        if state['running']:
            state['again'] = True
            return False
        state['running'] = True
        ran = 0
        try:
            while True:
                state['again'] = False
                group.poll()
                while state['k'] <= limit and ready(state['k']):
                    group.publish(state['k'], buf)
                    state['k'] += 1
                    ran += 1
                    if ran >= BATCH:
                        return state['k'] <= limit
                if not state['again']:
                    return False
        finally:
            state['running'] = False

    for i in inputs + pace:
        i.on_arrival = poke
    t0 = time.monotonic()
    cpu0 = cpu_seconds()
    ctx0 = context_switches()
    end = t0 + 600.0
    while state['k'] <= limit and time.monotonic() < end:
        if poke():
            executor.spin_until_future_complete(never, timeout_sec=0.0)
        else:
            executor.spin_until_future_complete(never, timeout_sec=0.02)
    t1 = time.monotonic()
    n = max(state['k'], 1)
    return {'samples': state['k'], 'start_mono': t0, 'end_mono': t1,
            'cpu_pct': 100.0 * (cpu_seconds() - cpu0) / max(t1 - t0, 1e-9),
            'cpu_us_per_sample': 1e6 * (cpu_seconds() - cpu0) / n,
            'switches_per_sample': (context_switches() - ctx0) / n}


class Children:
    """The child processes of one floor run (killed if a result does not come in time)."""

    def __init__(self, cmds):
        self.procs = [subprocess.Popen(c, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                       text=True) for c in cmds]
        self._timer = None

    def read(self, key, timeout_s):
        """Return the next JSON line carrying ``key`` of every child (killed after timeout)."""
        self._timer = threading.Timer(timeout_s, self.kill)
        self._timer.start()
        try:
            out = []
            for p in self.procs:
                while True:
                    line = p.stdout.readline()
                    if not line:
                        raise RuntimeError(f'a floor process ended without {key!r} '
                                           f'(exit {p.wait()})')
                    try:
                        obj = json.loads(line)
                    except ValueError:
                        continue
                    if key in obj:
                        out.append(obj[key])
                        break
            return out
        finally:
            self._timer.cancel()

    def send(self, line):
        """Write one line to every child."""
        for p in self.procs:
            p.stdin.write(line + '\n')
            p.stdin.flush()

    def kill(self):
        """SIGKILL every child still running."""
        for p in self.procs:
            if p.poll() is None:
                p.kill()

    def close(self):
        """Wait for (or kill) every child."""
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _child_cmd(args, layout, i):
    cmd = [sys.executable, os.path.abspath(__file__), '--group-child', str(i),
           '--groups', layout_text(layout), '--duration', str(args.duration),
           '--work-us', str(args.work_us), '--margin-us', str(args.margin_us),
           '--catch-up', str(args.catch_up), '--window', str(args.window),
           '--label', args.label]
    if args.lockstep:
        cmd += ['--lockstep', str(args.lockstep)]
    if args.no_cable:
        cmd.append('--no-cable')
    return cmd


def run_groups_realtime(args, layout):
    """Run the layout's groups in real time; return the result (graph.py's format)."""
    ch = Children([_child_cmd(args, layout, i) for i in range(len(layout))])
    try:
        ready = ch.read('ready', 90.0)
        start_ns = ((time.time_ns() + 500_000_000) // TS_NS + 1) * TS_NS
        ch.send(f'go {start_ns}')
        results = ch.read('result', args.duration * 3 + 60.0)
    finally:
        ch.close()
    nodes, inputs, procs = {}, [], {}
    for g, res in zip(layout, results):
        label = process_label(g)
        for name in g:
            nodes[name] = dict(res['nodes'][name], process=label)
        inputs += res['inputs']
        procs[label] = {'nodes': list(g), 'cpu_pct': res['cpu_pct']}
    order = {n: i for i, n in enumerate(blocks())}
    nodes = {n: nodes[n] for n in sorted(nodes, key=order.get)}
    return {'label': args.label, 'kind': 'floor', 'layout': layout_text(layout),
            'duration_s': max(r['wall_s'] for r in results), 'samples': results[0]['samples'],
            'matched_before_start': all(ready), 'nodes': nodes, 'inputs': inputs,
            'processes': procs, 'work_us': args.work_us}


def run_groups_lockstep(args, layout):
    """Run the layout's groups in lockstep; return samples per second."""
    ch = Children([_child_cmd(args, layout, i) for i in range(len(layout))])
    try:
        ready = ch.read('ready', 90.0)
        t_go = time.monotonic()
        ch.send('go 0')
        results = ch.read('result', 660.0)
    finally:
        ch.close()
    wall = max(r['end_mono'] for r in results) - t_go
    done = min(r['samples'] for r in results)
    return {'label': args.label, 'kind': 'floor', 'layout': layout_text(layout),
            'samples': args.lockstep, 'completed': done, 'wall_s': wall,
            'samples_per_s': done / wall if wall > 0 else float('nan'),
            'matched_before_start': all(ready),
            'processes': {process_label(g): {
                'nodes': list(g), 'cpu_pct': r['cpu_pct'],
                'cpu_us_per_sample': r['cpu_us_per_sample'],
                'switches_per_sample': r['switches_per_sample']}
                for g, r in zip(layout, results)}}


# -- the 1 ms timer modes -------------------------------------------------------------------------
def make_timer_node(context, name, pubs, subs, work_ns):
    """One floor node: a 1 ms timer that publishes ``pubs``; raw subscriptions to ``subs``."""
    from ceva_ros.ros import topics
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    node = Node(name, context=context, namespace=NAMESPACE)
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    st = {'ticks': [], 'k': 0, 'arrivals': {key: [] for key in subs}, 'seen': {},
          'recording': False}
    publishers = [node.create_publisher(JointState, topic_name(key), topics.SIGNAL_PUB_QOS)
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
        PAYLOAD.pack_into(buf, 0, k, time.time_ns())
        data = bytes(buf)
        for p in publishers:
            p.publish(data)

    def on_msg(key):
        arr = st['arrivals'][key]

        def cb(data):
            if st['recording']:
                k, sent = PAYLOAD.unpack_from(data, 0)
                now = time.time_ns()
                arr.append((k, now, now - sent))
        return cb

    for key in subs:
        node.create_subscription(JointState, topic_name(key), on_msg(key),
                                 topics.SIGNAL_SUB_QOS_REALTIME, raw=True)
    node.create_timer(1e-3, tick, clock=steady)
    return node, st


def timer_child(names, duration, settle, work_us):
    """Run the named 1 ms timer nodes in this process; print their statistics as JSON."""
    nodes = topology()
    rclpy, context, executor = start_rclpy()
    built = []
    for name in names:
        pubs, subs = nodes[name]
        node, st = make_timer_node(context, name, pubs, subs, int(work_us * 1000))
        executor.add_node(node)
        built.append((name, node, st))
    tune_gc()
    t_end = time.monotonic() + settle
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    for *_, st in built:
        st['recording'] = True
    cpu0 = cpu_seconds()
    t0 = time.monotonic()
    t_end = t0 + duration
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    cpu1 = cpu_seconds()
    wall = time.monotonic() - t0
    for *_, st in built:
        st['recording'] = False
    out = {'cpu_pct': 100.0 * (cpu1 - cpu0) / wall, 'wall_s': wall, 'nodes': {}, 'inputs': []}
    for name, node, st in built:
        ticks = st['ticks']
        t_first = ticks[0] if ticks else 0
        span = round((ticks[-1] - ticks[0]) / TS_NS) + 1 if ticks else 0
        out['nodes'][name] = tick_stats(ticks, max(span - len(ticks), 0), t_first)
        for key, arr in st['arrivals'].items():
            ks = [k for k, _, _ in arr]
            d = {'topic': topic_name(key), 'node': name, 'received': len(ks),
                 'lost': (max(ks) - min(ks) + 1 - len(set(ks))) if ks else 0}
            # no sample grid here: the latency is the hop (taken minus send time)
            hop = by_window([a[1] for a in arr], [a[2] / 1e6 for a in arr], t_first)
            d.update({'latency_p50_ms': median([pct(w, 0.5) for w in hop]),
                      'latency_p99_ms': median([pct(w, 0.99) for w in hop]),
                      'latency_p99_worst_ms': worst([pct(w, 0.99) for w in hop]),
                      'hop_p50_ms': pct([a[2] / 1e6 for a in arr], 0.5),
                      'hop_p99_ms': pct([a[2] / 1e6 for a in arr], 0.99)})
            out['inputs'].append(d)
        node.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown(context=context)
    _emit(out)


def run_timers(args):
    """Run the 1 ms timer modes: one process per node, or all in one process."""
    names = list(topology())
    groups = [names] if args.one_process else [[n] for n in names]
    procs = [subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), '--timer-child', ','.join(g),
         '--duration', str(args.duration), '--settle', str(args.settle),
         '--work-us', str(args.work_us)], stdout=subprocess.PIPE, text=True) for g in groups]
    results = []
    for pr in procs:
        out, _ = pr.communicate(timeout=args.duration + args.settle + 60)
        results.append(json.loads(out.strip().splitlines()[-1]))
    nodes, inputs, cpu = {}, [], {}
    for g, r in zip(groups, results):
        label = 'timers' if len(g) > 1 else g[0]
        for name in g:
            nodes[name] = dict(r['nodes'][name], process=label)
        inputs += r['inputs']  # every hop is DDS here, in one process too
        cpu[label] = {'nodes': list(g), 'cpu_pct': r['cpu_pct']}
    return {'label': args.label, 'kind': 'floor, 1 ms timers', 'duration_s':
            max(r['wall_s'] for r in results), 'samples': 0, 'nodes': nodes, 'inputs': inputs,
            'processes': cpu, 'work_us': args.work_us}


def fastdds_env():
    """Return the Fast DDS / rmw settings of the environment (they change the figures)."""
    keys = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_BUILTIN_TRANSPORTS',
            'RMW_FASTRTPS_PUBLICATION_MODE', 'RMW_IMPLEMENTATION')
    return ', '.join(f'{k}={os.environ[k]}' for k in keys if k in os.environ) or 'defaults'


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    p.add_argument('--groups', metavar='LAYOUT',
                   help='process groups: one, bench, each or a list (a,b:c,...); real time '
                        'with one spin-waiting sample loop per process, or lockstep with '
                        '--lockstep')
    p.add_argument('--duration', type=float, default=30.0, help='seconds of real time')
    p.add_argument('--settle', type=float, default=5.0,
                   help='1 ms timer modes: discovery time before measuring')
    p.add_argument('--one-process', action='store_true',
                   help='1 ms timer mode: all nodes in one process')
    p.add_argument('--work-us', type=float, default=0.0,
                   help="busy-wait this long in every sample (stands for the nodes' own work)")
    p.add_argument('--margin-us', type=float, default=300.0,
                   help='--groups, real time: busy-wait this long before each sample')
    p.add_argument('--catch-up', type=int, default=5,
                   help='--groups, real time: late samples run back to back before skipping')
    p.add_argument('--lockstep', type=int, default=0, metavar='N',
                   help='lockstep floor of --groups (default each): run N samples')
    p.add_argument('--window', type=int, default=8,
                   help='lockstep: how far a group without cross-process inputs may lead')
    p.add_argument('--no-cable', action='store_true',
                   help="every wire on its own topic (default: the runtime's cables, one "
                        'message per sample for a group that sends two or more wires)')
    p.add_argument('--label', default=None, help='name of the run in the output')
    p.add_argument('--json', action='store_true', help='print the result as JSON (last line)')
    p.add_argument('--group-child', type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument('--timer-child', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.group_child is not None:
        group_child(args)
        return 0
    if args.timer_child:
        timer_child(args.timer_child.split(','), args.duration, args.settle, args.work_us)
        return 0
    if args.lockstep and not args.groups:
        args.groups = 'each'
    layout = None
    if args.groups:
        try:
            layout = parse_groups(args.groups)
        except ValueError as exc:
            p.error(f'--groups: {exc}')
    if args.label is None:
        args.label = args.groups or ('timers, one process' if args.one_process
                                     else 'timers, one process per node')
    env = (f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, discovery '
           f'{os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, Fast DDS env: {fastdds_env()}, '
           f'{os.cpu_count()} cores')
    if args.lockstep:
        print(f'settings: lockstep floor, groups {layout_text(layout)}, {args.lockstep} '
              f'samples, window {args.window}, payload {PAYLOAD_SIZE} B, '
              f'{"no cables" if args.no_cable else "cables as the runtime"}, {env}')
        r = run_groups_lockstep(args, layout)
        print(f'\n== lockstep floor, {r["label"]}: {r["completed"]} of {r["samples"]} samples '
              f'in {r["wall_s"]:.2f} s: {r["samples_per_s"]:.0f} samples per second')
        for label, v in r['processes'].items():
            print(f'  {label:28s} CPU {v["cpu_pct"]:5.1f} % of one core, '
                  f'{v["cpu_us_per_sample"]:6.1f} us and {v["switches_per_sample"]:4.1f} '
                  f'voluntary context switches per sample  {",".join(v["nodes"])}')
    elif layout is not None:
        print(f'settings: real-time floor, groups {layout_text(layout)}, {args.duration:g} s '
              f'per group, one spin-waiting 1 kHz loop per process (margin {args.margin_us:g} '
              f'us, catch-up {args.catch_up}), work {args.work_us:g} us per sample, payload '
              f'{PAYLOAD_SIZE} B, {"no cables" if args.no_cable else "cables as the runtime"}, '
              f'{env}')
        r = run_groups_realtime(args, layout)
        print_realtime(r)
    else:
        print(f'settings: real-time floor, 1 ms rclpy timers, '
              f'{"one process" if args.one_process else "one process per node"}, '
              f'{args.duration:g} s after {args.settle:g} s settle, work {args.work_us:g} us per '
              f'tick, payload {PAYLOAD_SIZE} B, {env}')
        r = run_timers(args)
        print_realtime(r)
        print('(1 ms timers: no sample grid; skipped = periods without a tick, latency = hop)')
    if r.get('matched_before_start') is False:
        print('warning: not every publisher and subscription was matched before the start '
              '(discovery): the first samples may count as late', file=sys.stderr)
    if args.json:
        print(json.dumps(r))
    return 0


if __name__ == '__main__':
    sys.exit(main())
