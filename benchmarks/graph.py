"""
Node-graph benchmark: the six bench nodes at 1 kHz in real time, then lockstep speed.

Real time, for each layout (``processes``: one process per node, as ``ros2 run`` starts them;
``one-process``: all nodes in one process and one EventsExecutor, each node its own timer, DDS
between them; ``one-process-bus``: all nodes in one process on the in-process bus, one
:class:`ceva_ros.ros.scheduler.SampleScheduler` timer ticking every node), for ``--duration``
seconds after discovery:

* per node: achieved rate, period deviation p50 / p99 / max and late ticks (> 1 ms past the
  period, the node's own ``late_tick_margin_s``) from its ``/diagnostics``, and CPU (percent of
  one core, from /proc; the harness process for ``one-process``);
* per topic: samples lost on the way (a stamp the publisher's node ticked but the harness never
  received) and one-hop latency p50 / p99 (arrival at the harness minus the header stamp).

Then lockstep samples per second in one process (DDS, and the scheduled in-process bus) and
across processes. ``benchmarks/rclpy_floor.py`` measures the same topology with nodes that do
no work: the platform's floor. Goals on the 2-core machine (issue 4): every node >= 995 Hz in
its own process, period deviation p99 <= 0.5 ms, no message lost, latency p99 <= 1 ms;
lockstep >= 10,000 samples/s in one process and 2,000 across processes.

    .venv/bin/python benchmarks/graph.py --duration 60 --plot docs/figures/graph-realtime.png
    .venv/bin/python benchmarks/graph.py --duration 10 --skip-lockstep --json
"""

import argparse
import json
import os
import statistics
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ceva_ros.core.bench import Scenario  # noqa: E402
from ceva_ros.harness import Graph, NODE_EXECUTABLES, WATCHED  # noqa: E402

CLK_TCK = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (and its threads) from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def pct(values, q):
    if not values:
        return float('nan')
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def realtime(layout: str, duration: float, ts: float = 1e-3, watch=WATCHED,
             scheduler_params=None) -> dict:
    """Run the graph in real time for ``duration`` s; return per-node and per-topic figures."""
    sc = Scenario(oil_temp_c=20.0, cycles=10, controller='paper-sensorless')
    single = layout in ('one-process', 'one-process-bus')
    g = Graph(sc, 'realtime', single_process=single, bus=layout == 'one-process-bus',
              namespace='/bench', latency=True, watch=watch, scheduler_params=scheduler_params)
    with g:
        pids = [p.pid for p in g.procs] if not single else [os.getpid()]
        cpu0 = [cpu_seconds(p) for p in pids]
        g.collector.diag.clear()
        for key in g.collector.arrivals:
            g.collector.arrivals[key].clear()
        for store in g.collector.raw.values():
            store.clear()
        n = int(duration / ts)
        g.run(samples=n, timeout_s=duration * 4 + 30)
        cpu1 = [cpu_seconds(p) for p in pids]
        wall = g.wall_s
        nodes = {}
        for name, windows in sorted(g.collector.diag.items()):
            w = windows[1:] or windows  # the first window contains start-up
            nodes[name] = {
                'rate_hz': statistics.median(float(x['achieved_rate_hz']) for x in w),
                'period_dev_p50_ms': statistics.median(float(x['period_dev_p50_ms'])
                                                       for x in w),
                'period_dev_p99_ms': max(float(x['period_dev_p99_ms']) for x in w),
                'period_dev_max_ms': max(float(x['period_dev_max_ms']) for x in w),
                'late_ticks': int(windows[-1]['late_ticks']) - int(windows[0]['late_ticks']),
                'skipped_samples': int(windows[-1]['skipped_samples'])
                - int(windows[0]['skipped_samples']),
                'rate_series_hz': [float(x['achieved_rate_hz']) for x in w],
                'p99_series_ms': [float(x['period_dev_p99_ms']) for x in w],
            }
        if single:
            nodes['(whole process)'] = {'cpu_pct': 100.0 * (cpu1[0] - cpu0[0]) / wall}
        else:
            for (exe, _, _), a, b in zip(NODE_EXECUTABLES, cpu0, cpu1):
                nodes.setdefault(f'/bench/{exe}', {})['cpu_pct'] = 100.0 * (b - a) / wall
        topics = {}
        k0 = g.k0
        for key in watch:
            ks = sorted(k for k in g.collector.raw[key] if k >= k0)
            span = (ks[-1] - ks[0] + 1) if ks else 0
            lat = [x / 1e6 for x in g.collector.arrivals.get(key, [])]
            topics[key] = {'received': len(ks), 'span_samples': span,
                           'gaps': span - len(ks),
                           'latency_p50_ms': pct(lat, 0.5), 'latency_p99_ms': pct(lat, 0.99)}
    return {'layout': layout, 'duration_s': wall, 'nodes': nodes, 'topics': topics}


def lockstep(single: bool, bus: bool, samples: int, watch=WATCHED) -> float:
    """Lockstep samples per second for ``samples`` samples."""
    sc = Scenario(oil_temp_c=-3.0, cycles=10, controller='paper-sensorless')
    with Graph(sc, 'lockstep', single_process=single, bus=bus, namespace='/lock',
               watch=watch) as g:
        g.run(samples=samples)
        return samples / g.wall_s


def print_realtime(r: dict) -> None:
    print(f'\n== real time, {r["layout"]}, {r["duration_s"]:.1f} s')
    print(f'{"node":32s} {"rate Hz":>8} {"p50 ms":>7} {"p99 ms":>7} {"max ms":>7} '
          f'{"late":>6} {"skipped":>8} {"CPU %":>6}')
    for name, v in r['nodes'].items():
        def f(key, fmt):
            return format(v[key], fmt) if key in v else '-'
        print(f'{name:32s} {f("rate_hz", "8.1f"):>8} {f("period_dev_p50_ms", "7.3f"):>7} '
              f'{f("period_dev_p99_ms", "7.3f"):>7} {f("period_dev_max_ms", "7.2f"):>7} '
              f'{f("late_ticks", "d"):>6} {f("skipped_samples", "d"):>8} '
              f'{f("cpu_pct", "6.1f"):>6}')
    print(f'{"topic (at the harness)":32s} {"received":>9} {"gaps":>6} {"lat p50":>8} '
          f'{"lat p99":>8}')
    for key, v in r['topics'].items():
        lat = [v['latency_p50_ms'], v['latency_p99_ms']]
        p50, p99 = ('-', '-') if lat[0] != lat[0] else (f'{lat[0]:.3f}', f'{lat[1]:.3f}')
        print(f'{key:32s} {v["received"]:9d} {v["gaps"]:6d} {p50:>8} {p99:>8}')
    print('(gaps = samples missing between the first and last stamp received: ticks the '
          'publisher skipped plus messages lost; latency "-": the harness is on the in-process '
          'bus, delivered after the sample)')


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
            if 'rate_series_hz' not in v:
                continue
            label = name.rsplit('/', 1)[-1]
            ax_rate.plot(v['rate_series_hz'], lw=1, label=label)
            ax_p99.plot(v['p99_series_ms'], lw=1, label=label)
        ax_rate.axhline(995, color='k', ls='--', lw=0.8)
        ax_p99.axhline(0.5, color='k', ls='--', lw=0.8)
        ax_rate.set_title(f'{r["layout"]} ({r["duration_s"]:.0f} s)')
        ax_rate.set_ylabel('achieved rate per 1 s window [Hz]')
        ax_p99.set_ylabel('period deviation p99 per window [ms]')
        ax_p99.set_xlabel('diagnostics window [s]')
        ax_p99.set_yscale('log')
    axes[0][0].legend(fontsize=7, loc='lower left')
    fig.suptitle('node graph in real time (dashed: the goals 995 Hz and 0.5 ms)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=60.0, help='seconds of real time per layout')
    p.add_argument('--layouts', default='processes,one-process,one-process-bus')
    p.add_argument('--lockstep-samples', type=int, default=3000)
    p.add_argument('--skip-lockstep', action='store_true')
    p.add_argument('--json', action='store_true')
    p.add_argument('--plot', metavar='PNG', help='write the rate / p99 per window figure here')
    p.add_argument('--spin-margin', type=float, default=None, metavar='S',
                   help="one-process-bus: the SampleScheduler's spin_margin_s (0: its timer)")
    p.add_argument('--catch-up', type=int, default=None, metavar='N',
                   help="one-process-bus: the SampleScheduler's max_catch_up_samples")
    p.add_argument('--watch', default=','.join(WATCHED),
                   help='signals the harness subscribes to (default: all seven the run '
                        'reports need; e.g. servo_command for a light observer)')
    args = p.parse_args(argv)
    watch = tuple(w.strip() for w in args.watch.split(',') if w.strip())
    sched = {k: v for k, v in (('spin_margin_s', args.spin_margin),
                               ('max_catch_up_samples', args.catch_up)) if v is not None}
    print(f'settings: duration {args.duration:g} s per layout, layouts {args.layouts}, lockstep '
          f'{args.lockstep_samples} samples, harness watches {",".join(watch)}, '
          f'scheduler {sched or "defaults"}, ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, '
          f'discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, {os.cpu_count()} cores')
    out = {'realtime': [], 'lockstep': {}}
    for layout in [x for x in args.layouts.split(',') if x.strip()]:
        r = realtime(layout.strip(), args.duration, watch=watch, scheduler_params=sched)
        out['realtime'].append(r)
        print_realtime(r)
    if args.plot and out['realtime']:
        plot(out['realtime'], args.plot)
        print(f'wrote {args.plot}')
    if not args.skip_lockstep:
        print('\n== lockstep (samples per second)')
        for label, single, bus in (('one process, DDS', True, False),
                                   ('one process, scheduled bus', True, True),
                                   ('one process per node', False, False)):
            rate = lockstep(single, bus, args.lockstep_samples, watch)
            out['lockstep'][label] = rate
            print(f'{label:32s} {rate:10.0f}')
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
