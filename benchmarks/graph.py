"""
Node-graph benchmark: every process-group preset side by side, real time then lockstep.

Real time, each layout for ``--duration`` seconds of samples (the groups' ``samples`` limit;
every group starts on one sample once everything is matched, so the run is the measured
window): ``one`` (all six nodes in one process, in this process as the harness runs it),
``bench`` (the emulated hardware | the MicroAutoBox side), ``bench+ext`` (``bench`` with the
timing controller as an external process: the package's own ``timing_controller`` executable,
so the work is the same) and ``each`` (one process per node). Per node, from the nodes' own
``/diagnostics`` (differences between the last window and the one before the first sample):
achieved rate, period deviation p50 / p99 (median and worst 1 s window) / max, skipped samples,
late cross-process samples (per input and in all, as a share of the samples taken), one-hop
latency p50 / p99 of every cross-process input (measured by the consumer: taken minus the
``k * Ts`` stamp); CPU per process (/proc, over the run).

Then lockstep samples per second per layout, and the platform's floor measured in the same run
(``benchmarks/rclpy_floor.py`` in a subprocess: the same topology doing no work, raw rclpy): in
real time for ``each`` and for every layout that misses a goal, in lockstep for every lockstep
layout. A final table gives goal, measured, floor and PASS / FAIL.

Goals (2-core machine): ``one``, ``bench`` and ``bench+ext`` in real time: every node 1000 Hz
with 0 skipped samples, period deviation p99 <= 0.5 ms, late cross-process samples <= 0.1 %,
one-hop latency p99 across processes <= 0.7 ms; lockstep ``one`` >= 10,000 samples/s,
``bench`` >= 3,000, ``each`` >= 1,500; ``each`` in real time is reported against its floor.

    .venv/bin/python benchmarks/graph.py --duration 60 --plot docs/figures/graph-realtime.png
    .venv/bin/python benchmarks/graph.py --duration 3 --lockstep-samples 500   # functional
    .venv/bin/python benchmarks/graph.py --layouts bench --skip-lockstep --json
"""

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from ceva_ros.core.bench import Scenario  # noqa: E402
from ceva_ros.harness import config_dir, Graph, node_params  # noqa: E402
from ceva_ros.nodes.registry import group_name, NODES, parse_layout  # noqa: E402
from rclpy_floor import (context_switches, median, print_realtime, summarize,  # noqa: E402,E501
                         worst)

LAYOUTS = ('one', 'bench', 'bench+ext', 'each')
#: Lockstep samples per layout unless --lockstep-samples says otherwise.
LOCKSTEP_SAMPLES = {'one': 20000}
LOCKSTEP_DEFAULT = 5000
#: Real-time goals of one, bench and bench+ext.
RT_GOAL = {'rate_hz': 1000.0, 'skipped': 0, 'p99_ms': 0.5, 'late_share': 0.001,
           'latency_p99_ms': 0.7}
#: Lockstep goals (samples per second).
LOCKSTEP_GOAL = {'one': 10000, 'bench': 3000, 'each': 1500}
CLK_TCK = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (and its threads) from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def external_command(scenario: Scenario, mode: str):
    """Return the command of the timing controller as an external process (its executable)."""
    from ceva_ros.ros.params import yaml_value
    cmd = [sys.executable, '-m', 'ceva_ros.nodes.timing_controller', '--ros-args',
           '--params-file', os.path.join(config_dir(), NODES['timing_controller'].params_file)]
    for name, value in node_params(scenario, mode)['timing_controller'].items():
        cmd += ['-p', f'{name}:={yaml_value(value)}']
    return cmd


def layout_of(name: str, scenario: Scenario, mode: str):
    """Return ``(groups, external)`` of a layout name (a preset, ``bench+ext`` or a list)."""
    if name == 'bench+ext':
        return 'bench', {'timing_controller': external_command(scenario, mode)}
    return name, {}


def floor_layout(name: str) -> str:
    """Return the floor's ``--groups`` LIST of a layout (an external node: its own process)."""
    groups, external = layout_of(name, Scenario(), 'realtime')
    layout = list(parse_layout(groups, external)) + [(n,) for n in external]
    return ':'.join(','.join(g) for g in layout)


def namespace_of(prefix: str, name: str) -> str:
    """Return a namespace per layout and mode (runs never share one)."""
    return '/' + prefix + '_' + ''.join(c if c.isalnum() else '_' for c in name)


class DiagLog:
    """Every ``/diagnostics`` status of one namespace, with its header stamp, by node name."""

    def __init__(self, g):
        from ceva_ros.ros import topics
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        self.g = g
        self.ns = g.namespace.rstrip('/')
        self.windows = {}
        self.node = Node('graph_bench_diagnostics', context=g.context)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      topics.DIAGNOSTICS_QOS)
        g.executor.add_node(self.node)

    def _on_diag(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for st in msg.status:
            if st.hardware_id.rstrip('/') != self.ns:
                continue
            name = st.name.rsplit('/', 1)[-1]
            self.windows.setdefault(name, []).append(
                (stamp, {kv.key: kv.value for kv in st.values}))

    def ticks(self, name: str) -> int:
        w = self.windows.get(name)
        return int(w[-1][1].get('ticks', 0)) if w else -1

    def wait(self, condition, timeout_s: float) -> bool:
        """Serve the harness's executor until ``condition()`` (bounded)."""
        from ceva_ros.ros.timesource import spin_until
        return spin_until(self.g.executor, condition, timeout_s)

    def close(self):
        self.g.executor.remove_node(self.node)
        self.node.destroy_node()


def node_figures(windows, n: int, ts: float):
    """
    One node's real-time figures from its diagnostics windows (``[(stamp_ns, values)]``).

    Counters are differences between the last window and the last one before the first sample
    (the groups are held until released, so their counters start at 0 there); the rate is the
    ticks between the first and the last window whose stamps lie inside the run, over the time
    between them (the rate series: the windows wholly inside the run); percentiles come from the
    windows that contain ticks.
    """
    def ticks(w):
        return int(w[1].get('ticks', 0))

    base = {}
    for w in windows:
        if ticks(w) > 0:
            break
        base = w[1]
    last = windows[-1][1]

    def delta(key):
        return int(last.get(key, 0)) - int(base.get(key, 0))
    active = [w for prev, w in zip(windows, windows[1:]) if ticks(w) > ticks(prev)]
    inner = [w for w in windows if 0 < ticks(w) < n]
    full = [w for prev, w in zip(windows, windows[1:]) if ticks(prev) > 0 and ticks(w) < n]
    done = delta('ticks')
    skipped = delta('skipped_samples')
    if len(inner) >= 2 and inner[-1][0] > inner[0][0]:
        rate = (ticks(inner[-1]) - ticks(inner[0])) * 1e9 / (inner[-1][0] - inner[0][0])
    else:  # a run shorter than two windows: the ticks over the samples they span
        rate = done / ((done + skipped) * ts) if done else float('nan')

    def series(key):
        return [float(w[1][key]) for w in active if key in w[1]]
    topics = sorted(k[len('late '):] for k in last if k.startswith('late ') and
                    k != 'late_ticks')
    inputs = []
    for t in topics:
        late = delta(f'late {t}')
        inputs.append({'topic': t, 'late': late, 'taken': done,
                       'late_share': late / done if done else 0.0,
                       'latency_p50_ms': median(series(f'latency_p50_ms {t}')),
                       'latency_p99_ms': median(series(f'latency_p99_ms {t}')),
                       'latency_p99_worst_ms': worst(series(f'latency_p99_ms {t}'))})
    late = delta('late_samples')
    out = {
        'ticks': done, 'rate_hz': rate,
        'period_dev_p50_ms': median(series('period_dev_p50_ms')),
        'period_dev_p99_ms': median(series('period_dev_p99_ms')),
        'period_dev_p99_worst_ms': worst(series('period_dev_p99_ms')),
        'period_dev_max_ms': worst(series('period_dev_max_ms')),
        'skipped_samples': skipped, 'late_samples': late,
        'late_ticks': delta('late_ticks'), 'fault_events': delta('fault_events'),
        'inputs_refused': delta('inputs_refused'),
        'rate_series_hz': [float(w[1]['achieved_rate_hz']) for w in full],
        'p99_series_ms': series('period_dev_p99_ms'),
        'group': last.get('group', ''),
    }
    if inputs:
        out['late_share'] = late / (done * len(inputs)) if done else 0.0
    return out, inputs


def _progress(label: str, cpu_pids, state):
    """Return a Graph.run progress callback: CPU from its first call on, a line every 10 s."""
    def progress(done, total):
        now = time.monotonic()
        if state.get('t0') is None:
            state['t0'], state['cpu0'] = now, {k: cpu_seconds(p) for k, p in cpu_pids.items()}
            state['ctx0'] = {k: context_switches(p) for k, p in cpu_pids.items()}
            state['shown'], state['done0'] = now, done
        if done >= total:
            state['t1'], state['cpu1'] = now, {k: cpu_seconds(p) for k, p in cpu_pids.items()}
            state['ctx1'] = {k: context_switches(p) for k, p in cpu_pids.items()}
        if (now - state['shown'] >= 10.0 or done >= total) and not state.get('finished'):
            state['shown'] = now
            state['finished'] = done >= total
            print(f'  {label}: {done}/{total} samples', file=sys.stderr, flush=True)
    return progress


def _node_process(g, external) -> dict:
    """Node -> the label of its process (as :func:`_pids` names the processes)."""
    node_proc = {}
    for g_nodes in g.layout:
        label = group_name(g_nodes) + (' (harness)' if g.in_process else '')
        for x in g_nodes:
            node_proc[x] = label
    for x in external:
        node_proc[x] = f'{x} (external)'
    return node_proc


def _pids(g):
    """Process label -> PID of every process of the run (the harness itself too)."""
    pids = {}
    if g.in_process:
        pids[f'{group_name(g.layout[0])} (harness)'] = os.getpid()
    else:
        pids['harness (collector)'] = os.getpid()
    for label, p in (g.processes.procs if g.processes is not None else []):
        names = tuple(label.split(','))
        tag = ' (external)' if label in g.external else ''
        pids[group_name(names) + tag] = p.pid
    return pids


def realtime(name: str, duration: float, watch, sched, ts: float = 1e-3) -> dict:
    """Run one layout in real time for ``duration`` s of samples; return its figures."""
    from ceva_ros.ros.runner import tune_gc
    sc = Scenario(oil_temp_c=20.0, cycles=10, controller='paper-sensorless')
    groups, external = layout_of(name, sc, 'realtime')
    n = int(round(duration / ts))
    g = Graph(sc, 'realtime', groups=groups, external=external,
              namespace=namespace_of('rt', name), watch=watch,
              params={'*': sched}, discovery_timeout_s=60.0)
    state = {}
    try:
        g.start(samples=n)
        log = DiagLog(g)
        names = list(g.bench_nodes) + list(external)
        if not log.wait(lambda: all(log.windows.get(x) for x in names), 15.0):
            print(f'  {name}: no /diagnostics yet from '
                  f'{", ".join(x for x in names if not log.windows.get(x))}', file=sys.stderr)
        pids = _pids(g)
        tune_gc()  # as every bench executable does (this process runs `one` in-process)
        g.run(samples=n, timeout_s=duration * 4 + 60, progress=_progress(name, pids, state))
        log.wait(lambda: all(log.ticks(x) >= n for x in names), 5.0)
        cpu_wall = state['t1'] - state['t0'] if state.get('t1') else 0.0
        procs = {}
        node_proc = _node_process(g, external)
        for label, pid in pids.items():
            cpu = None
            if state.get('cpu1') and cpu_wall > 0:
                cpu = 100.0 * (state['cpu1'][label] - state['cpu0'][label]) / cpu_wall
            procs[label] = {'nodes': [x for x, lab in node_proc.items() if lab == label],
                            'cpu_pct': cpu}
        nodes, inputs = {}, []
        for x in NODES:
            if x not in log.windows:
                continue
            figs, ins = node_figures(log.windows[x], n, ts)
            figs['process'] = node_proc.get(x, '?')
            nodes[x] = figs
            for i in ins:
                i['node'] = x
            inputs += ins
        observer = {}
        for key, arr in g.collector.arrivals.items():
            lat = [v / 1e6 for v in arr]
            observer[key] = {'received': len(arr), 'latency_p50_ms': median(lat) if lat else
                             float('nan'), 'latency_p99_ms': sorted(lat)[int(0.99 * len(lat))]
                             if lat else float('nan')}
        log.close()
    finally:
        g.stop()
    return {'label': name, 'kind': 'bench', 'layout': g.layout_name,
            'groups': [list(x) for x in g.layout], 'external': sorted(external),
            'duration_s': n * ts, 'cpu_window_s': cpu_wall, 'wall_s': g.wall_s,
            'samples': n, 'nodes': nodes, 'inputs': inputs,
            'processes': procs, 'observer': observer}


def lockstep(name: str, samples: int, watch) -> dict:
    """Lockstep samples per second of one layout over ``samples`` samples."""
    sc = Scenario(oil_temp_c=-3.0, cycles=10, controller='paper-sensorless')
    groups, external = layout_of(name, sc, 'lockstep')
    g = Graph(sc, 'lockstep', groups=groups, external=external,
              namespace=namespace_of('ls', name), watch=watch, discovery_timeout_s=60.0)
    state = {}
    try:
        g.start(samples=samples)
        pids = _pids(g)
        g.run(samples=samples, progress=_progress(f'{name} lockstep', pids, state))
        wall = g.wall_s
    finally:
        g.stop()
    procs = {}
    n = samples - state.get('done0', 0)
    node_proc = _node_process(g, external)
    if state.get('cpu1') and n > 0:  # from the first progress call to the last
        for label in pids:
            procs[label] = {
                'nodes': [x for x, lab in node_proc.items() if lab == label],
                'cpu_us_per_sample': 1e6 * (state['cpu1'][label] - state['cpu0'][label]) / n,
                'switches_per_sample': (state['ctx1'][label] - state['ctx0'][label]) / n}
    return {'label': name, 'samples': samples, 'wall_s': wall, 'samples_per_s': samples / wall,
            'processes': procs}


def print_lockstep_cpu(out) -> None:
    """Print CPU time and context switches per sample of each process, layout beside floor."""
    names = [x for x in out['lockstep'] if out['lockstep'][x].get('processes')]
    if not names:
        return
    print('\n== lockstep CPU per sample and process (us), voluntary context switches per sample'
          ' (all threads), layout | its floor')
    for name in names:
        fl = out['floor']['lockstep'].get(name, {}).get('processes', {})
        by_nodes = {frozenset(v['nodes']): v for v in fl.values()}
        total = [0.0, 0.0]
        for label, v in out['lockstep'][name]['processes'].items():
            f = by_nodes.get(frozenset(v['nodes']), {}) if v['nodes'] else {}
            fcpu, fsw = f.get('cpu_us_per_sample'), f.get('switches_per_sample')
            total[0] += v['cpu_us_per_sample']
            total[1] += fcpu or 0.0
            print(f'{name:10s} {label:32s} {v["cpu_us_per_sample"]:7.1f} {_fmt(fcpu, "7.1f"):>7}'
                  f'   {v["switches_per_sample"]:5.1f} {_fmt(fsw, "5.1f"):>5}')
        print(f'{name:10s} {"all processes":32s} {total[0]:7.1f} '
              f'{_fmt(total[1] if fl else None, "7.1f"):>7}')


def floor(argv, label: str, timeout_s: float) -> dict:
    """Run ``benchmarks/rclpy_floor.py`` in a subprocess; return its JSON (and settings line)."""
    cmd = [sys.executable, os.path.join(HERE, 'rclpy_floor.py'), *argv, '--label', label,
           '--json']
    try:
        out = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f'rclpy_floor.py {" ".join(argv)}: no result in {timeout_s:g} s')
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        raise RuntimeError(f'rclpy_floor.py {" ".join(argv)} failed (exit {out.returncode})')
    try:
        r = json.loads(lines[-1])
    except ValueError:
        raise RuntimeError(f'rclpy_floor.py {" ".join(argv)}: no JSON result') from None
    r['settings'] = lines[0] if lines[0].startswith('settings:') else ''
    return r


def _fmt(x, fmt):
    return '-' if x is None or (isinstance(x, float) and x != x) else format(x, fmt)


def realtime_rows(name: str, r: dict, fl) -> list:
    """Goal rows of one real-time layout: (layout, what, goal, measured, floor, verdict)."""
    s = summarize(r)
    f = summarize(fl) if fl else None
    has_goal = name in ('one', 'bench', 'bench+ext')
    rows = []

    def verdict(ok):
        return ('PASS' if ok else 'FAIL') if has_goal else 'vs floor'
    rate = f'{_fmt(s["rate_min_hz"], ".1f")} Hz, {s["skipped"]} skipped'
    frate = f'{_fmt(f["rate_min_hz"], ".1f")} Hz, {f["skipped"]} skipped' if f else '-'
    rows.append((name, 'rate, skipped', '1000 Hz, 0 skipped' if has_goal else '-', rate, frate,
                 verdict(s['skipped'] == RT_GOAL['skipped'] and s['rate_min_hz'] >= 999.5)))
    rows.append((name, 'period p99 (median / worst window)',
                 '<= 0.5 ms' if has_goal else '-',
                 f'{_fmt(s["p99_median_ms"], ".3f")} / {_fmt(s["p99_worst_ms"], ".3f")} ms',
                 f'{_fmt(f["p99_median_ms"], ".3f")} / {_fmt(f["p99_worst_ms"], ".3f")} ms'
                 if f else '-', verdict(s['p99_worst_ms'] <= RT_GOAL['p99_ms'])))
    if not s['cross_inputs']:
        rows.append((name, 'late cross-process samples', '<= 0.1 %' if has_goal else '-',
                     'no cross-process input', '-', verdict(True)))
        rows.append((name, 'one-hop latency p99', '<= 0.7 ms' if has_goal else '-',
                     'no cross-process input', '-', verdict(True)))
        return rows
    rows.append((name, 'late cross-process samples (all / worst input)',
                 '<= 0.1 %' if has_goal else '-',
                 f'{100 * s["late_share"]:.3f} / {100 * s["late_worst_share"]:.3f} %',
                 f'{100 * f["late_share"]:.3f} / {100 * f["late_worst_share"]:.3f} %' if f
                 else '-', verdict(s['late_share'] <= RT_GOAL['late_share'])))
    rows.append((name, 'one-hop latency p99 (worst window)', '<= 0.7 ms' if has_goal else '-',
                 f'{_fmt(s["latency_p99_ms"], ".3f")} ms',
                 f'{_fmt(f["latency_p99_ms"], ".3f")} ms' if f else '-',
                 verdict(s['latency_p99_ms'] <= RT_GOAL['latency_p99_ms'])))
    return rows


def realtime_passes(name: str, r: dict) -> bool:
    """Return True when a layout with real-time goals meets every one."""
    rows = realtime_rows(name, r, None)
    return all(row[-1] != 'FAIL' for row in rows)


def print_goals(rows) -> None:
    print('\n== goals: measured against the floor of the same run')
    print(f'{"layout":10s} {"figure":48s} {"goal":>20} {"measured":>22} {"floor":>22}  verdict')
    for layout, what, goal, measured, fl, verdict in rows:
        print(f'{layout:10s} {what:48s} {goal:>20} {measured:>22} {fl:>22}  {verdict}')


def plot(results, path: str) -> None:
    """PNG: per layout, every node's achieved rate and period p99 per diagnostics window."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(results), figsize=(5 * len(results), 6), sharey='row',
                             squeeze=False)
    for col, r in enumerate(results):
        ax_rate, ax_p99 = axes[0][col], axes[1][col]
        for name, v in r['nodes'].items():
            if not v.get('rate_series_hz'):
                continue
            ax_rate.plot(v['rate_series_hz'], lw=1, label=name)
            ax_p99.plot(v['p99_series_ms'], lw=1, label=name)
        ax_rate.axhline(RT_GOAL['rate_hz'], color='k', ls='--', lw=0.8)
        ax_p99.axhline(RT_GOAL['p99_ms'], color='k', ls='--', lw=0.8)
        ax_rate.set_title(f'{r["label"]} ({r["duration_s"]:.0f} s)')
        ax_rate.set_ylabel('achieved rate per 1 s window [Hz]')
        ax_p99.set_ylabel('period deviation p99 per window [ms]')
        ax_p99.set_xlabel('diagnostics window [s]')
        ax_p99.set_yscale('log')
    axes[0][0].legend(fontsize=7, loc='lower left')
    fig.suptitle('process groups in real time (dashed: the goals 1000 Hz and 0.5 ms)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _names(text: str):
    names = [x.strip() for x in text.split(',') if x.strip()]
    for x in names:
        if x not in LAYOUTS:
            raise SystemExit(f'graph.py: error: unknown layout {x!r}; known: {", ".join(LAYOUTS)}')
    return names


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    p.add_argument('--duration', type=float, default=60.0,
                   help='seconds of real time per layout (default 60)')
    p.add_argument('--layouts', default=','.join(LAYOUTS), help='real-time layouts')
    p.add_argument('--lockstep-layouts', default=','.join(LAYOUTS))
    p.add_argument('--lockstep-samples', type=int, default=None, metavar='N',
                   help=f'lockstep samples per layout (default {LOCKSTEP_SAMPLES["one"]} for '
                        f'one, {LOCKSTEP_DEFAULT} for the others)')
    p.add_argument('--skip-realtime', action='store_true')
    p.add_argument('--skip-lockstep', action='store_true')
    p.add_argument('--floor', default='auto', metavar='LAYOUTS',
                   help='real-time floors to measure: auto (each and every layout that misses '
                        'a goal), none, or a list of layouts')
    p.add_argument('--skip-floor', action='store_true', help='no floor at all')
    p.add_argument('--floor-duration', type=float, default=None,
                   help='seconds of the real-time floors (default --duration)')
    p.add_argument('--json', action='store_true', help='print every figure as JSON at the end')
    p.add_argument('--plot', metavar='PNG', help='write the rate / p99 per window figure here')
    p.add_argument('--spin-margin', type=float, default=None, metavar='S',
                   help="every group's spin_margin_s (0: a plain Ts timer)")
    p.add_argument('--catch-up', type=int, default=None, metavar='N',
                   help="every group's max_catch_up_samples")
    p.add_argument('--input-wait', type=float, default=None, metavar='S',
                   help="every group's input_wait_s")
    p.add_argument('--watch', default='servo_command',
                   help='signals the harness observes (default servo_command: a light observer; '
                        'the run needs at least one)')
    args = p.parse_args(argv)
    watch = tuple(w.strip() for w in args.watch.split(',') if w.strip())
    rt_layouts = [] if args.skip_realtime else _names(args.layouts)
    ls_layouts = [] if args.skip_lockstep else _names(args.lockstep_layouts)
    sched = {k: v for k, v in (('spin_margin_s', args.spin_margin),
                               ('max_catch_up_samples', args.catch_up),
                               ('input_wait_s', args.input_wait)) if v is not None}
    ls_samples = {x: args.lockstep_samples or LOCKSTEP_SAMPLES.get(x, LOCKSTEP_DEFAULT)
                  for x in ls_layouts}
    floor_s = args.floor_duration if args.floor_duration is not None else args.duration
    print(f'settings: real time {args.duration:g} s per layout ({", ".join(rt_layouts) or "-"}),'
          f' lockstep {", ".join(f"{x} {n}" for x, n in ls_samples.items()) or "-"} samples, '
          f'floor {"none" if args.skip_floor else args.floor} ({floor_s:g} s), harness watches '
          f'{",".join(watch)}, group parameters {sched or "defaults"}, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, discovery '
          f'{os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, {os.cpu_count()} cores')
    out = {'realtime': {}, 'lockstep': {}, 'floor': {'realtime': {}, 'lockstep': {}}}
    failed = {}
    for name in rt_layouts:
        print(f'real time {name} ...', file=sys.stderr, flush=True)
        try:
            r = realtime(name, args.duration, watch, sched)
        except (RuntimeError, TimeoutError, ValueError) as exc:  # the next layout still runs
            failed[f'{name} real time'] = ' '.join(str(exc).split())[:300]
            print(f'\n== real time, {name}: did not run: {failed[f"{name} real time"]}')
            continue
        out['realtime'][name] = r
        print_realtime(r)
        if r['observer']:
            print('harness observer: ' + '; '.join(
                f'{k} received {v["received"]}, latency p50 {_fmt(v["latency_p50_ms"], ".3f")}'
                f' / p99 {_fmt(v["latency_p99_ms"], ".3f")} ms' for k, v in r['observer'].items()))
    if args.plot and out['realtime']:
        plot(list(out['realtime'].values()), args.plot)
        print(f'wrote {args.plot}')
    for name in ls_layouts:
        print(f'lockstep {name} ...', file=sys.stderr, flush=True)
        try:
            out['lockstep'][name] = lockstep(name, ls_samples[name], watch)
        except (RuntimeError, TimeoutError, ValueError) as exc:
            failed[f'{name} lockstep'] = ' '.join(str(exc).split())[:300]
            print(f'\n== lockstep, {name}: did not run: {failed[f"{name} lockstep"]}')
    if ls_layouts:
        print('\n== lockstep (samples per second)')
        for name, v in out['lockstep'].items():
            print(f'{name:12s} {v["samples_per_s"]:10.0f}  ({v["samples"]} samples in '
                  f'{v["wall_s"]:.2f} s)')
    # the floor's sample loop waits as the groups' sample clocks do
    clock = []
    if 'spin_margin_s' in sched:
        clock += ['--margin-us', str(sched['spin_margin_s'] * 1e6)]
    if 'max_catch_up_samples' in sched:
        clock += ['--catch-up', str(sched['max_catch_up_samples'])]
    if not args.skip_floor:
        if args.floor == 'auto':
            wanted = [x for x in rt_layouts if x == 'each' or x not in out['realtime'] or
                      not realtime_passes(x, out['realtime'][x])]
        elif args.floor == 'none':
            wanted = []
        else:
            wanted = list(_names(args.floor))
        for name in wanted:
            print(f'floor, real time {name} ...', file=sys.stderr, flush=True)
            try:
                fl = floor(['--groups', floor_layout(name), '--duration', str(floor_s)] + clock,
                           name, floor_s * 3 + 180)
            except RuntimeError as exc:
                failed[f'{name} real-time floor'] = str(exc)[:300]
                print(f'\n== floor, real time {name}: did not run: {exc}')
                continue
            out['floor']['realtime'][name] = fl
            print(f'\n{fl["settings"]}')
            print_realtime(fl)
        for name in ls_layouts:
            print(f'floor, lockstep {name} ...', file=sys.stderr, flush=True)
            try:
                fl = floor(['--groups', floor_layout(name), '--lockstep',
                            str(ls_samples[name])], name, 900)
            except RuntimeError as exc:
                failed[f'{name} lockstep floor'] = str(exc)[:300]
                print(f'\n== floor, lockstep {name}: did not run: {exc}')
                continue
            out['floor']['lockstep'][name] = fl
        if ls_layouts:
            print('\n== lockstep floor (samples per second, nodes doing no work)')
            for name, v in out['floor']['lockstep'].items():
                print(f'{name:12s} {v["samples_per_s"]:10.0f}  ({v["completed"]} samples in '
                      f'{v["wall_s"]:.2f} s)')
    print_lockstep_cpu(out)
    rows = []
    for name, r in out['realtime'].items():
        rows += realtime_rows(name, r, out['floor']['realtime'].get(name))
    for name, v in out['lockstep'].items():
        goal = LOCKSTEP_GOAL.get(name)
        fl = out['floor']['lockstep'].get(name)
        rows.append((name, 'lockstep samples/s', f'>= {goal:,}' if goal else '-',
                     f'{v["samples_per_s"]:,.0f}', f'{fl["samples_per_s"]:,.0f}' if fl else '-',
                     ('PASS' if v['samples_per_s'] >= goal else 'FAIL') if goal else '-'))
    for what, text in failed.items():
        rows.append((what.split()[0], f'{what.split(None, 1)[1]}: did not run', '-',
                     text[:22], '-', 'FAIL' if 'floor' not in what else '-'))
    print_goals(rows)
    out['failed'] = failed
    out['goals'] = [dict(zip(('layout', 'figure', 'goal', 'measured', 'floor', 'verdict'), r))
                    for r in rows]
    if args.json:
        print(json.dumps(out, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
