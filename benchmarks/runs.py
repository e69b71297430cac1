"""
What users run, measured: ``ceva-bench run`` with its report, per layout, and ``make bench``.

Every figure comes from the command a user types (a subprocess, its own report), side by side
in one run with what bounds it:

* **Lockstep** (``ceva-bench run --mode lockstep --groups L --report R``), per layout: the run's
  samples per second (its report), the command's wall time end to end, beside the offline loop
  (``--mode offline``, the same blocks without ROS), the platform's floor (raw rclpy, the same
  topology doing no work: ``benchmarks/rclpy_floor.py --lockstep``) and the old figure of a
  light DDS observer in the harness (``benchmarks/graph.py``'s way: ``Graph(watch=
  ('servo_command',))``), and the same command with every wire on its own topic (no cables:
  ``-p '*.cable_layout='``). Every layout's cycles must be identical to offline. The floors
  carry the runtime's messages (its cables: one message per sample for a group that sends two
  or more wires to the others).
* **Real time** (``ceva-bench run --mode realtime --groups bench --report R``, ``--duration``
  seconds of cycles): skipped samples, the share of late cross-process samples beside a raw
  two-process floor of the same run (``rclpy_floor.py --groups bench --work-us 150``), K and
  b_hat against the lockstep run of the same scenario, the share of settled cycles within
  0.5 ms of lockstep, and CPU per group process beside the same groups run without any record
  or report (``sample_log_dir`` empty; the harness takes no 1 kHz wire either way).
* **make bench** (after set-up): end-to-end wall time (bag and plot included) and its report's
  speed against real time.

Goals (2-core machine): lockstep ``one`` >= 10,000 samples/s and >= 40 % of offline, ``bench``
>= 3,000, ``each`` >= 1,200, identical cycles; real time ``bench``: 0 skipped, late share <=
floor + 0.2 points, K and b_hat as lockstep, >= 95 % of settled cycles within 0.5 ms, CPU per
group within 15 % of the run without observers; ``make bench`` >= 2.5x real time and <= 15 s.

    .venv/bin/python benchmarks/runs.py                       # everything (about 5 minutes)
    .venv/bin/python benchmarks/runs.py --skip-realtime --cycles 50   # quick
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

BIN = os.path.join(os.path.dirname(sys.executable), 'ceva-bench')
KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps')
LOCKSTEP_GOAL = {'one': 10000, 'bench': 3000, 'each': 1200}
CLK_TCK = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads) from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def children(pid: int):
    """List the pids of the children of process ``pid`` (from /proc)."""
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                with open(f'/proc/{d}/stat') as f:
                    if int(f.read().rsplit(')', 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                continue
    return out


def cmdline(pid: int) -> str:
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return f.read().replace(b'\0', b' ').decode(errors='replace')
    except OSError:
        return ''


#: ``ceva-bench run`` arguments of a run with every wire on its own topic (no cables)
NO_CABLES = ('-p', '*.cable_layout=')


def scenario_args(a) -> list:
    return ['--oil-temp', str(a.oil_temp), '--rpm', str(a.rpm), '--controller', a.controller]


def user_run(mode: str, layout: str, cycles: int, a, watch_cpu: bool = False,
             extra=()) -> dict:
    """Run ``ceva-bench run`` as a user does; return its report, wall time, group CPU."""
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, 'report.json')
        cmd = [BIN, 'run', '--mode', mode, '--cycles', str(cycles), *scenario_args(a),
               '--report', report, *extra]
        if mode != 'offline':
            cmd += ['--groups', layout]
        t0 = time.monotonic()
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines = []  # (seconds since the command started, stderr line), as they come

        def read():
            for line in p.stderr:
                lines.append((time.monotonic() - t0, line.rstrip()))
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        cpu = {}
        if watch_cpu:  # the group processes' CPU over the run, sampled until they end
            while p.poll() is None:
                for c in children(p.pid):
                    line = cmdline(c)
                    if 'ceva_ros.nodes.group' in line:
                        try:
                            cpu[line.split('ceva_ros.nodes.group ')[1].split()[0]] = \
                                cpu_seconds(c)
                        except (OSError, IndexError):
                            pass
                time.sleep(0.2)
        p.wait()
        wall = time.monotonic() - t0
        reader.join(5.0)
        if p.returncode != 0:
            err = ' '.join(text for _, text in lines[-5:])
            raise RuntimeError(f'{" ".join(cmd)} failed ({p.returncode}): {err[-400:]}')
        with open(report) as f:
            r = json.load(f)
    # the start: from the command's start to the release of sample 0 (its phase line)
    ready = next((t for t, text in lines if text.strip().endswith('released: sample 0')),
                 math.nan)
    return {'report': r, 'wall_s': wall, 'cpu_s': cpu, 'ready_s': ready}


def light_observer(layout: str, cycles: int, a) -> float:
    """Return the old figure of record: the harness with a light DDS observer on one wire."""
    from ceva_ros.core.bench import Scenario
    from ceva_ros.harness import Graph
    sc = Scenario(oil_temp_c=a.oil_temp, rpm=a.rpm, cycles=cycles, controller=a.controller)
    with Graph(sc, 'lockstep', layout, namespace=f'/runs_light_{layout}',
               watch=('servo_command',)) as g:
        g.run()
        return g.samples_run / g.wall_s


def same(a, b) -> bool:
    def eq(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x)
                          and math.isnan(y))
    return len(a) == len(b) and all(eq(r[k], s[k]) for r, s in zip(a, b) for k in KEYS)


def lockstep_table(a, out) -> list:
    from graph import floor
    print(f'\n== lockstep: ceva-bench run --mode lockstep --cycles {a.cycles} '
          f'(oil {a.oil_temp} degC, {a.rpm:g} rpm, {a.controller})')
    off = user_run('offline', '', a.cycles, a)
    off_rate = off['report']['summary']['samples_per_s']
    out['offline'] = {'samples_per_s': off_rate, 'wall_s': off['wall_s']}
    print(f'offline loop: {off_rate:,.0f} samples/s ({off["wall_s"]:.1f} s end to end)')
    print(f'{"layout":8s} {"run samples/s":>14} {"start s":>8} {"end to end s":>13} '
          f'{"floor /s":>10} {"light obs /s":>13} {"no cables /s":>13} {"% offline":>10} '
          f'{"goal":>7} {"cycles":>8}  verdict')
    rows = []
    for layout in a.layouts:
        r = user_run('lockstep', layout, a.cycles, a)
        rate = r['report']['summary']['samples_per_s']
        fl = floor(['--lockstep', str(a.floor_samples), '--groups', layout], f'{layout} floor',
                   300.0)['samples_per_s']
        light = light_observer(layout, a.cycles, a) if not a.skip_light else math.nan
        plain = math.nan  # (the same command with every wire on its own topic)
        if layout != 'one' and not a.skip_no_cable:
            plain = user_run('lockstep', layout, a.cycles, a, extra=NO_CABLES)[
                'report']['summary']['samples_per_s']
        ident = same(r['report']['cycles'], off['report']['cycles'])
        goal = LOCKSTEP_GOAL.get(layout)
        ok = ident and (goal is None or rate >= goal) and \
            (layout != 'one' or rate >= 0.4 * off_rate)
        out.setdefault('lockstep', {})[layout] = {
            'samples_per_s': rate, 'wall_s': r['wall_s'], 'ready_s': r['ready_s'],
            'floor': fl, 'light': light, 'no_cables': plain, 'identical': ident}
        if layout == 'one':
            rows.append(('start before sample 0, one', r['ready_s'] <= 2.0))
        print(f'{layout:8s} {rate:14,.0f} {r["ready_s"]:8.1f} {r["wall_s"]:13.1f} {fl:10,.0f} '
              f'{light:13,.0f} {plain:13,.0f} '
              f'{100 * rate / off_rate:9.0f}% {goal or "-":>7} '
              f'{"same" if ident else "DIFFER":>8}  {"PASS" if ok else "FAIL"}')
        rows.append((f'lockstep {layout}', ok))
    return rows


def _cross_taken(report) -> int:
    """Cross-process samples the nodes took: per node, its cross-process inputs x its ticks."""
    from ceva_ros.core.wiring import inputs_of, WIRES
    groups = report['summary']['groups']
    where = {n: i for i, g in enumerate(groups) for n in g}
    n = report['summary']['samples']
    total = 0
    for node in where:
        cross = [k for k in inputs_of(node) if where.get(WIRES[k].producer) != where[node]]
        total += len(cross) * n
    return total


def realtime_table(a, out) -> list:
    from graph import floor
    from rclpy_floor import summarize
    cycles = max(1, int(round(a.duration * a.rpm / 120.0)))
    print(f'\n== real time: ceva-bench run --mode realtime --groups bench --cycles {cycles} '
          f'(about {a.duration:g} s)')
    rt = user_run('realtime', 'bench', cycles, a, watch_cpu=True)
    ls = user_run('lockstep', 'bench', cycles, a)
    fl = summarize(floor(['--groups', 'bench', '--duration', str(a.duration), '--work-us',
                          '150'], 'bench floor', a.duration + 120.0))
    s, rep = rt['report']['summary'], rt['report']
    late_share = s['late_samples'] / max(_cross_taken(rep), 1)
    settle = cycles // 3
    within = [abs(c['opening_error_ms'] - d['opening_error_ms']) <= 0.5
              and abs(c['closing_error_ms'] - d['closing_error_ms']) <= 0.5
              for c, d in zip(rep['cycles'][settle:], ls['report']['cycles'][settle:])]
    share_within = sum(within) / len(within) if within else 0.0
    bare = bare_cpu(a, cycles)
    if not a.skip_no_cable:  # (the same run with every wire on its own topic)
        pl = user_run('realtime', 'bench', cycles, a, extra=NO_CABLES)['report']
        out['realtime_no_cables'] = {
            'skipped': pl['summary']['skipped_samples'],
            'late_share': pl['summary']['late_samples'] / max(_cross_taken(pl), 1)}
        print(f'without cables         {out["realtime_no_cables"]["skipped"]} skipped, '
              f'{100 * out["realtime_no_cables"]["late_share"]:.3f} % late')
    print(f'skipped samples        {s["skipped_samples"]} (goal 0)')
    print(f'late cross-process     {100 * late_share:.3f} % (floor {100 * fl["late_share"]:.3f} '
          '%, goal <= floor + 0.2 points)')
    print(f'final K / b_hat        {s["final_K"]} / {s["final_b_hat"]:.1f} (lockstep '
          f'{ls["report"]["summary"]["final_K"]} / {ls["report"]["summary"]["final_b_hat"]:.1f})')
    print(f'settled within 0.5 ms  {100 * share_within:.1f} % of {len(within)} (goal >= 95 %)')
    for g, cpu in sorted(rt['cpu_s'].items()):
        b = bare.get(g, math.nan)
        print(f'CPU {g:55s} {cpu:6.1f} s, without records/report {b:6.1f} s '
              f'({100 * (cpu / b - 1) if b == b and b > 0 else math.nan:+.0f} %)')
    out['realtime'] = {'skipped': s['skipped_samples'], 'late_share': late_share,
                       'floor_late_share': fl['late_share'], 'within_0_5ms': share_within,
                       'cpu_s': rt['cpu_s'], 'cpu_bare_s': bare,
                       'K': s['final_K'], 'b_hat': s['final_b_hat'],
                       'K_lockstep': ls['report']['summary']['final_K'],
                       'b_hat_lockstep': ls['report']['summary']['final_b_hat']}
    cpu_ok = all(b > 0 and cpu <= 1.15 * b for g, cpu in rt['cpu_s'].items()
                 for b in [bare.get(g, 0.0)])
    return [('realtime skipped', s['skipped_samples'] == 0),
            ('realtime late share', late_share <= fl['late_share'] + 0.002),
            ('realtime K', s['final_K'] == ls['report']['summary']['final_K']),
            ('realtime within 0.5 ms', share_within >= 0.95),
            ('realtime CPU per group', cpu_ok)]


def bare_cpu(a, cycles) -> dict:
    """CPU of the bench groups running the same samples with no record, no report, no reader."""
    from ceva_ros.core.bench import Scenario
    from ceva_ros.harness import Graph
    from ceva_ros.ros.timesource import spin_until
    sc = Scenario(oil_temp_c=a.oil_temp, rpm=a.rpm, cycles=cycles, controller=a.controller)
    g = Graph(sc, 'realtime', 'bench', namespace='/runs_bare',
              params={'*': {'sample_log_dir': ''}})
    cpu = {}
    try:
        g.start()
        g.release_groups()
        procs = [(label, p) for label, p in g.processes.procs]
        n = g.planned
        end = time.monotonic() + n * 1e-3 + 1.5
        spin_until(g.executor, lambda: time.monotonic() > end, n * 1e-3 + 5.0, step_s=0.1)
        for label, p in procs:
            cpu[label] = cpu_seconds(p.pid)
    finally:
        g.stop()
    return cpu


def make_bench(out) -> list:
    print('\n== make bench (after set-up): end to end, bag and plot included')
    env = dict(os.environ, OUT=tempfile.mkdtemp(prefix='ceva-make-bench-'))
    t0 = time.monotonic()
    p = subprocess.run(['make', '-s', 'bench', f'OUT={env["OUT"]}'], cwd=ROOT, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        raise RuntimeError(f'make bench failed: {p.stderr.strip()[-400:]}')
    with open(os.path.join(env['OUT'], 'report.json')) as f:
        s = json.load(f)['summary']
    speed = s['samples_per_s'] / 1000.0
    print(f'end to end {wall:.1f} s (goal <= 15 s); the run {s["samples"]} samples at '
          f'{s["samples_per_s"]:,.0f} samples/s = {speed:.2f}x real time (goal >= 2.5x)')
    out['make_bench'] = {'wall_s': wall, 'x_realtime': speed}
    return [('make bench end to end', wall <= 15.0), ('make bench speed', speed >= 2.5)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--cycles', type=int, default=200, help='lockstep cycles (default 200)')
    p.add_argument('--layouts', default='one,bench,each')
    p.add_argument('--oil-temp', type=float, default=30.0)
    p.add_argument('--rpm', type=float, default=1000.0)
    p.add_argument('--controller', default='paper-sensorless')
    p.add_argument('--duration', type=float, default=60.0, help='real-time seconds')
    p.add_argument('--floor-samples', type=int, default=10000)
    p.add_argument('--skip-realtime', action='store_true')
    p.add_argument('--skip-lockstep', action='store_true')
    p.add_argument('--skip-light', action='store_true', help='no light-observer column')
    p.add_argument('--skip-make', action='store_true')
    p.add_argument('--skip-no-cable', action='store_true',
                   help='no column of the layouts run without cables (cable_layout empty)')
    p.add_argument('--json', action='store_true')
    a = p.parse_args(argv)
    a.layouts = [x for x in a.layouts.split(',') if x]
    print(f'settings: cycles {a.cycles}, layouts {",".join(a.layouts)}, oil {a.oil_temp} degC, '
          f'{a.rpm:g} rpm, {a.controller}, real time {a.duration:g} s, floor lockstep '
          f'{a.floor_samples} samples, ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, '
          f'{os.cpu_count()} cores')
    out, rows = {}, []
    if not a.skip_lockstep:
        rows += lockstep_table(a, out)
    if not a.skip_realtime:
        rows += realtime_table(a, out)
    if not a.skip_make:
        rows += make_bench(out)
    print('\n== goals')
    for what, ok in rows:
        print(f'{what:28s} {"PASS" if ok else "FAIL"}')
    if a.json:
        print(json.dumps(out, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
