"""
Soak: the one-process layout in real time for a long time with the recorder on.

Starts ``ros2 run ceva_ros valve`` as a user would (``python -m ceva_ros.nodes.valve --ros-args
-r __ns:=/soak``, held with ``-p start_at_s:=-1.0`` and limited to ``--duration`` s of samples
with ``-p samples:=N``) and the recorder in its own process (``bag_recorder``, as ``ceva-bench
record -e '^/soak/'`` runs it: every topic of the valve). Once the recorder has subscribed to
every topic, the valve is started (its ``start_at_s`` set through the parameter service, as
the harness does). A light observer takes only ``/diagnostics`` and the two event topics. At
the end it prints, per topic, the messages published against those recorded (the bag's
metadata): every node publishes each of its 1 kHz signals once per tick, so a signal's
published count is its producer's ticks (from ``/diagnostics``); the event topics are counted
by the observer. Then per node, counted from the first sample on: ticks, skipped samples, fault
events (``fault_events``), tick errors, inputs refused and stale, and the faults still active;
per process (valve, recorder): RSS
(``VmRSS`` of ``/proc/PID/status``) at the start, after the first minute and at the end.
Progress every ``--progress`` s on stderr.

Goals: 0 messages lost on every topic, 0 spurious faults (none is injected), memory growth
(end minus start) under 5 MB per process.

    .venv/bin/python benchmarks/soak.py                    # 1800 s
    .venv/bin/python benchmarks/soak.py --duration 5       # functional
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(51 + os.getpid() % 100))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

NAMESPACE = '/soak'
TS = 1e-3
#: Memory growth allowed per process (bytes).
RSS_GROWTH_GOAL = 5 * 2 ** 20
#: The recorder has taken everything once no flush reported new messages for this long (s).
QUIET_S = 3.0


def rss_bytes(pid: int) -> int:
    """Return the resident set size of a process (``VmRSS`` of /proc/PID/status)."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    return 0


def _mib(n) -> str:
    return '-' if n is None else f'{n / 2 ** 20:.1f}'


class Observer:
    """The soak's listener: /diagnostics of the valve's nodes and the event topics."""

    def __init__(self, context, namespace):
        from ceva_ros.ros import topics
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        self.node = Node('soak_observer', context=context)
        self.ns = namespace
        self.diag = {}
        self.windows = {}
        self.events = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      topics.DIAGNOSTICS_QOS)
        for key in ('open_detector_event', 'close_detector_event'):
            t = topics.topic(key)
            name = f'{namespace}/{t.name}'
            self.events[name] = 0
            self.node.create_subscription(t.msg_type, name, self._counter(name), t.sub_qos())

    def _counter(self, name):
        def cb(_msg):
            self.events[name] += 1
        return cb

    def _on_diag(self, msg):
        for st in msg.status:
            if st.hardware_id.rstrip('/') == self.ns:
                name = st.name.rsplit('/', 1)[-1]
                self.diag[name] = {kv.key: kv.value for kv in st.values}
                self.windows[name] = self.windows.get(name, 0) + 1

    def value(self, node, key, default=0):
        return int(self.diag.get(node, {}).get(key, default))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    p.add_argument('--duration', type=float, default=1800.0,
                   help='seconds of samples in real time (default 1800)')
    p.add_argument('--progress', type=float, default=60.0, help='progress every S s (stderr)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--out', help='bag directory (default: a temporary one, removed)')
    p.add_argument('--json', action='store_true', help='print the figures as JSON at the end')
    p.add_argument('ros_args', nargs='*', help='extra --ros-args for the valve (after --)')
    args = p.parse_args(argv)
    import rclpy
    from ceva_ros.core.wiring import WIRES
    from ceva_ros.harness.launch import release, ros_env
    from ceva_ros.nodes.registry import GROUP_EXECUTABLES
    from ceva_ros.recording.baginfo import read_metadata
    from ceva_ros.recording.process import RecorderProcess
    from ceva_ros.ros import topics
    from ceva_ros.ros.timesource import spin_until
    from rclpy.experimental import EventsExecutor

    names = list(GROUP_EXECUTABLES['valve'])
    n = int(round(args.duration / TS))
    cmd = [sys.executable, '-m', 'ceva_ros.nodes.valve', '--ros-args', '-r',
           f'__ns:={NAMESPACE}', '-p', 'start_at_s:=-1.0', '-p', f'samples:={n}',
           *args.ros_args]
    print(f'settings: {args.duration:g} s ({n} samples), valve: {" ".join(cmd[1:])}, recorder: '
          f"bag_recorder -e '^{NAMESPACE}/' -s {args.storage}, "
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, discovery '
          f'{os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, {os.cpu_count()} cores')
    tmp = None
    if args.out:
        bag = Path(args.out)
    else:
        tmp = Path(tempfile.mkdtemp(prefix='soak_'))
        bag = tmp / 'bag'
    signals = {f'{NAMESPACE}/{topics.topic(k).name}': w.producer for k, w in WIRES.items()}
    env = ros_env()
    recorder = RecorderProcess(bag, regex=f'^{NAMESPACE}/', storage=args.storage,
                               extra_args=['--report-flush'], env=env).start()
    valve = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = EventsExecutor(context=context)
    obs = Observer(context, NAMESPACE)
    executor.add_node(obs.node)
    rss = {'valve': {}, 'recorder': {}}
    pids = {'valve': valve.pid, 'recorder': recorder.proc.pid}

    def sample_rss(when):
        for label, pid in pids.items():
            try:
                rss[label][when] = rss_bytes(pid)
            except OSError:
                rss[label][when] = None

    def alive():
        return valve.poll() is None and recorder.proc.poll() is None
    t0 = time.monotonic()
    base = {}
    try:
        # the recorder subscribed to every topic of the valve (and the observer matched)
        def subscribed():
            return not alive() or (
                all(obs.node.count_subscribers(t) >= 1 for t in signals) and
                all(obs.node.count_subscribers(t) >= 2 for t in obs.events) and
                all(n_ in obs.diag for n_ in names))
        if not spin_until(executor, subscribed, 60.0) or not alive():
            raise RuntimeError('the valve or the recorder did not come up (discovery)')
        # the publishers' own match lags the graph's view a little: one diagnostics window
        spin_until(executor, lambda: False, 1.0)
        failed = release(obs.node, executor, [f'{NAMESPACE}/{names[0]}'], 0.0, 30.0)
        if failed:
            raise RuntimeError(f'could not start the valve ({", ".join(failed)})')
        t0 = time.monotonic()
        base = {x: dict(obs.diag[x]) for x in names}  # counters before the first sample
        sample_rss('start')
        shown = t0
        budget = args.duration * 2 + 60.0

        def done():
            return not alive() or all(obs.value(x, 'ticks') >= n for x in names)
        while not done() and time.monotonic() - t0 < budget:
            spin_until(executor, done, min(args.progress, 1.0))
            now = time.monotonic()
            if 'minute' not in rss['valve'] and now - t0 >= 60.0:
                sample_rss('minute')
            if now - shown >= args.progress:
                shown = now
                sample_rss('now')
                ticks = min(obs.value(x, 'ticks') for x in names)
                print(f'  {now - t0:.0f} s: {ticks}/{n} samples, skipped '
                      f'{max(obs.value(x, "skipped_samples") for x in names)}, fault events '
                      f'{sum(obs.value(x, "fault_events") for x in names)}, RSS valve '
                      f'{_mib(rss["valve"]["now"])} MiB, recorder {_mib(rss["recorder"]["now"])}'
                      f' MiB', file=sys.stderr, flush=True)
        sample_rss('end')
        if not alive():
            raise RuntimeError(f'a process ended early: valve exit {valve.poll()}, recorder '
                               f'exit {recorder.proc.poll()} {" ".join(recorder.errors[-3:])}')
        if not done():
            raise RuntimeError(f'the valve did not run {n} samples in {budget:g} s')
        # one more diagnostics window (final counters), then the recorder's last flushes
        seen = dict(obs.windows)
        spin_until(executor, lambda: all(obs.windows[x] > seen[x] for x in names), 3.0)
        last = [len(recorder.lines), time.monotonic()]

        def quiet():
            if len(recorder.lines) != last[0]:
                last[:] = [len(recorder.lines), time.monotonic()]
            return time.monotonic() - last[1] >= QUIET_S
        spin_until(executor, quiet, 60.0)
    finally:
        rc = recorder.stop() if recorder.proc.poll() is None else recorder.proc.returncode
        if valve.poll() is None:
            valve.send_signal(signal.SIGINT)
            try:
                valve.wait(timeout=10)
            except subprocess.TimeoutExpired:
                valve.kill()
                valve.wait()
        executor.shutdown(timeout_sec=1.0)
        obs.node.destroy_node()
        rclpy.try_shutdown(context=context)
    wall = time.monotonic() - t0
    meta = read_metadata(bag)
    in_bag = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    rows = []
    for t, producer in sorted(signals.items()):
        rows.append({'topic': t, 'published': obs.value(producer, 'ticks'),
                     'counted_by': f'{producer} ticks', 'recorded': in_bag.get(t, 0)})
    for t, count in sorted(obs.events.items()):
        rows.append({'topic': t, 'published': count, 'counted_by': 'observer',
                     'recorded': in_bag.get(t, 0)})
    for r in rows:
        r['lost'] = r['published'] - r['recorded']
    extra = sorted(set(in_bag) - {r['topic'] for r in rows})

    def delta(x, key):
        return obs.value(x, key) - int(base.get(x, {}).get(key, 0))
    nodes = {x: {key: delta(x, key) for key in (
        'ticks', 'skipped_samples', 'late_ticks', 'fault_events', 'tick_errors',
        'inputs_refused', 'inputs_stale')} for x in names}
    for x in names:
        nodes[x]['faults'] = obs.diag[x].get('faults', '')
    growth = {label: (v['end'] - v['start']) if v.get('end') and v.get('start') else None
              for label, v in rss.items()}
    lost = sum(abs(r['lost']) for r in rows)  # a recorded surplus is as wrong as a loss
    faults = sum(v['fault_events'] for v in nodes.values())
    goals = {
        '0 lost': lost == 0,
        '0 spurious faults': faults == 0,
        'memory growth < 5 MB per process': all(g is not None and g < RSS_GROWTH_GOAL
                                                for g in growth.values()),
    }
    print(f'\n== soak, {n} samples, {wall:.0f} s, recorder exit {rc}')
    print(f'{"topic":32s} {"published":>10} {"recorded":>10} {"lost":>6}  published counted by')
    for r in rows:
        print(f'{r["topic"]:32s} {r["published"]:10d} {r["recorded"]:10d} {r["lost"]:6d}  '
              f'{r["counted_by"]}')
    for t in extra:
        print(f'{t:32s} {"-":>10} {in_bag[t]:10d} {"-":>6}  (not counted)')
    print(f'{"node":22s} {"ticks":>9} {"skipped":>8} {"late tk":>8} {"faults":>7} '
          f'{"tick err":>8} {"refused":>8} {"stale":>6}  active faults')
    for x, v in nodes.items():
        print(f'{x:22s} {v["ticks"]:9d} {v["skipped_samples"]:8d} {v["late_ticks"]:8d} '
              f'{v["fault_events"]:7d} {v["tick_errors"]:8d} {v["inputs_refused"]:8d} '
              f'{v["inputs_stale"]:6d}  {v["faults"] or "-"}')
    print(f'{"process":10s} {"RSS start MiB":>13} {"after 60 s":>10} {"end MiB":>8} '
          f'{"growth MiB":>10}')
    for label, v in rss.items():
        print(f'{label:10s} {_mib(v.get("start")):>13} {_mib(v.get("minute")):>10} '
              f'{_mib(v.get("end")):>8} {_mib(growth[label]):>10}')
    print('goals: ' + ', '.join(f'{k}: {"PASS" if ok else "FAIL"}' for k, ok in goals.items()))
    if args.json:
        print(json.dumps({'samples': n, 'wall_s': wall, 'recorder_rc': rc, 'topics': rows,
                          'nodes': nodes, 'rss_bytes': rss, 'rss_growth_bytes': growth,
                          'goals': goals}))
    if tmp is not None:
        shutil.rmtree(tmp)
    return 0 if all(goals.values()) and rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
