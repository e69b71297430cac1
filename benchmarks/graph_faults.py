"""
Graph faults, each repeated: a second writer, a duplicate bench, a dead group, orphans.

What the bench promises when its process graph goes wrong, measured the way a user meets it,
``--repeats`` times each (default 20), side by side in one run:

* **second writer**: a real-time ``bench`` graph (40 degC, 1000 rpm, open loop) runs; an
  intruder publishes 12 V on ``servo/command`` on the sample grid for 3 s beside the
  controller. Counted from the plant's own records: valve samples open (lift > 0.5 mm) outside
  the controller's pulses and their closing strokes (30 samples). Goal: at most 30.
* **duplicate**: a hardware group process (``python -m ceva_ros.nodes.group ...``) runs in a
  fresh namespace; the same group is started again with the product's default probe. Timed
  from the second's start to its exit; refused means exit status 3. Goal: refused within 2 s.
* **dead group**: ``ceva-bench run --groups bench --mode lockstep`` runs; its hardware group is
  SIGKILLed. Timed from the kill to the command's exit (non-zero, the group named in its first
  error line). Goal: within 5 s.
* **orphans**: ``ceva-bench run --groups bench --mode realtime`` is SIGKILLed while both group
  processes run. Counted: group processes still alive 10 s later, and the time until the last
  was gone. Goal: 0 left.

The seat time after a peer's kill is ``benchmarks/kills.py`` (20 kills per DDS transport).

    .venv/bin/python benchmarks/graph_faults.py                  # 20 repeats (about 12 minutes)
    .venv/bin/python benchmarks/graph_faults.py --repeats 3 --only duplicate,dead-group
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(11 + os.getpid() % 80))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

BIN = os.path.join(os.path.dirname(sys.executable), 'ceva-bench')
HARDWARE = 'plant_emulator,open_detector,close_detector'
#: second writer: the injection (samples after the release, how many) and the closing stroke
INJECT_AT, INJECT_FOR, CLOSING_SAMPLES = 1000, 3000, 30
GOALS = {'second writer': 30, 'duplicate': 2.0, 'dead group': 5.0, 'orphans': 0}
START_S = 120.0  # a process's start on a loaded machine (interpreter, rclpy, discovery)
GONE_S = 10.0


# -- processes --------------------------------------------------------------------------------
def _stat(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _running(pid) -> bool:
    st = _stat(pid)
    return st is not None and st[0] not in ('Z', 'X')


def _children(pid, marker):
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            st = _stat(int(d))
            if st is None or st[1] != pid:
                continue
            try:
                with open(f'/proc/{d}/cmdline', 'rb') as f:
                    cmd = f.read().replace(b'\0', b' ').decode(errors='replace')
            except OSError:
                continue
            if marker in cmd:
                out.append(int(d))
    return out


def _until(condition, timeout_s: float, step_s: float = 0.02) -> bool:
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            return bool(condition())
        time.sleep(step_s)
    return True


def _env(tmp: str) -> dict:
    env = dict(os.environ, TMPDIR=tmp)
    env.pop('CEVA_PARENT_PID', None)
    env.pop('CEVA_DUPLICATE_CHECK_S', None)
    return env


def _bench_command(tmp: str, mode: str, cycles: int):
    """Start ``ceva-bench run --groups bench``; return it and the list its stderr fills."""
    p = subprocess.Popen([BIN, 'run', '--groups', 'bench', '--mode', mode, '--cycles',
                          str(cycles)], cwd=tmp, env=_env(tmp), stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    lines: list = []
    threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True).start()
    return p, lines


def _bench_running(p, lines) -> bool:
    return _until(lambda: p.poll() is not None or (
        len(_children(p.pid, 'ceva_ros.nodes.group')) == 2 and
        any(ln.strip().endswith(' samples') for ln in lines)), START_S) and p.poll() is None


# -- the four measurements --------------------------------------------------------------------
def second_writer(i: int) -> dict:
    """Inject a 3 s intruder on ``servo/command``; count valve samples open off schedule."""
    from ceva_ros.core.bench import Scenario
    from ceva_ros.harness import Graph
    from ceva_ros.ros import topics
    from sensor_msgs.msg import JointState
    ns = f'/graph_faults_writer_{i}'
    done, stats = threading.Event(), {}

    def intruder(graph):
        import rclpy
        from rclpy.context import Context
        ctx = Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node('intruder', namespace=ns, context=ctx)
        pub = node.create_publisher(JointState, 'servo/command', topics.SIGNAL_PUB_QOS)
        msg = JointState(name=list(topics.topic('servo_command').channels), effort=[12.0])
        try:
            while graph.k0 is None and not done.is_set():
                time.sleep(0.01)
            last = None
            while not done.is_set():
                k = time.time_ns() // 1_000_000
                if k >= graph.k0 + INJECT_AT + INJECT_FOR:
                    break
                if k >= graph.k0 + INJECT_AT and k != last:
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                            1_000_000_000)
                    pub.publish(msg)
                    stats.setdefault('first', k)
                    stats['last'] = last = k
                    stats['sent'] = stats.get('sent', 0) + 1
                time.sleep(0.0002)
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)

    sc = Scenario(oil_temp_c=40.0, cycles=40, controller='open-loop')
    with Graph(sc, 'realtime', 'bench', namespace=ns) as g:
        t = threading.Thread(target=intruder, args=(g,), daemon=True)
        t.start()
        try:
            g.run()
        finally:
            done.set()
            t.join(10)
        rows = g.trace()['rows']
    if 'first' not in stats:
        return {'error': 'the intruder sent nothing'}
    a, b = stats['first'] - g.k0, stats['last'] - g.k0
    allowed = set()
    for j, r in enumerate(rows):
        if r['command_v'] > 6.0:
            allowed.update(range(j, j + CLOSING_SAMPLES + 1))
    outside = [r['k'] for r in rows if a <= r['k'] <= b + CLOSING_SAMPLES and
               r['lift'] > 0.5e-3 and r['k'] not in allowed]
    return {'value': len(outside), 'sent': stats['sent']}


def duplicate(i: int) -> dict:
    """Start the same hardware group twice; return the second's exit status and time."""
    ns = f'/graph_faults_dup_{uuid.uuid4().hex[:8]}'
    cmd = [sys.executable, '-m', 'ceva_ros.nodes.group', HARDWARE, '--ros-args', '-r',
           f'__ns:={ns}']
    with tempfile.TemporaryDirectory() as tmp:
        first = subprocess.Popen(cmd, env=_env(tmp), stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        try:
            if not _first_runs(ns):
                return {'error': 'the first group did not come up'}
            t0 = time.monotonic()
            second = subprocess.Popen(cmd, env=_env(tmp), stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True)
            try:
                _, err = second.communicate(timeout=30.0)
            except subprocess.TimeoutExpired:
                second.kill()
                second.communicate()
                return {'value': float('inf'), 'refused': False}
            took = time.monotonic() - t0
            return {'value': took, 'refused': second.returncode == 3,
                    'first_runs': first.poll() is None}
        finally:
            first.terminate()
            first.communicate(timeout=10.0)


def _first_runs(ns: str) -> bool:
    """Wait until the group in ``ns`` publishes ``valve/state`` (its nodes are in the graph)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from ceva_ros.ros.timesource import spin_until
    from sensor_msgs.msg import JointState
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('graph_faults_watch', context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(JointState, f'{ns}/valve/state', got.append, 10)
    try:
        return spin_until(ex, lambda: len(got) > 200, START_S)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def dead_group(i: int) -> dict:
    """SIGKILL the hardware group of a lockstep run: the seconds until the run has exited."""
    with tempfile.TemporaryDirectory() as tmp:
        p, lines = _bench_command(tmp, 'lockstep', 400)
        groups = []
        try:
            if not _bench_running(p, lines):
                return {'error': 'the run did not start'}
            groups = _children(p.pid, 'ceva_ros.nodes.group')
            hardware = _children(p.pid, HARDWARE)
            before = len(lines)
            t0 = time.monotonic()
            os.kill(hardware[0], signal.SIGKILL)
            rc = p.wait(timeout=60)
            took = time.monotonic() - t0
            time.sleep(0.2)  # (the stderr pump)
            errors = [ln for ln in lines[before:] if ln.startswith('ceva-bench run:')]
            named = bool(errors) and HARDWARE in errors[0] and 'SIGKILL' in errors[0]
            return {'value': took, 'rc': rc, 'named': named}
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
            for g in groups:
                if _running(g):
                    os.kill(g, signal.SIGKILL)


def orphans(i: int) -> dict:
    """SIGKILL ``ceva-bench run`` while its groups run: group processes left after 10 s."""
    with tempfile.TemporaryDirectory() as tmp:
        p, lines = _bench_command(tmp, 'realtime', 200)
        groups = []
        try:
            if not _bench_running(p, lines):
                return {'error': 'the run did not start'}
            groups = _children(p.pid, 'ceva_ros.nodes.group')
            t0 = time.monotonic()
            p.kill()
            p.wait(timeout=30)
            _until(lambda: not any(_running(g) for g in groups), GONE_S)
            took = time.monotonic() - t0
            left = [g for g in groups if _running(g)]
            return {'value': len(left), 'gone_s': took}
        finally:
            for g in groups:
                if _running(g):
                    os.kill(g, signal.SIGKILL)


MEASURES = {'second-writer': ('second writer', 'valve samples open outside the schedule',
                              second_writer),
            'duplicate': ('duplicate', 's from the second start to its refusal', duplicate),
            'dead-group': ('dead group', "s from the kill to the run's exit", dead_group),
            'orphans': ('orphans', 'group processes left 10 s after the kill', orphans)}


def _verdict(name: str, rows) -> bool:
    goal = GOALS[name]
    good = [r for r in rows if 'error' not in r]
    if len(good) < len(rows):
        return False
    if name == 'duplicate' and not all(r['refused'] and r['first_runs'] for r in good):
        return False
    if name == 'dead group' and not all(r['rc'] != 0 and r['named'] for r in good):
        return False
    return max(r['value'] for r in good) <= goal


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeats', type=int, default=20)
    ap.add_argument('--only', default=','.join(MEASURES),
                    help=f'a comma list of {", ".join(MEASURES)}')
    a = ap.parse_args(argv)
    chosen = [m.strip() for m in a.only.split(',') if m.strip()]
    bad = [m for m in chosen if m not in MEASURES]
    if bad:
        ap.error(f'--only: {", ".join(bad)} not one of {", ".join(MEASURES)}')
    print(f'settings: {a.repeats} repeats each; bench layout; ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}; {os.cpu_count()} cores', flush=True)
    results = {}
    for key in chosen:
        name, _, fn = MEASURES[key]
        rows = []
        for i in range(a.repeats):
            try:
                r = fn(i)
            except Exception as exc:  # a repeat that breaks is a row of the table
                r = {'error': f'{type(exc).__name__}: {exc}'}
            rows.append(r)
            print(f'  {name} {i + 1}/{a.repeats}: {r}', file=sys.stderr, flush=True)
        results[key] = rows
    print(f'\n{"measure":>14} {"unit":>42} {"n":>3} {"min":>7} {"median":>7} {"max":>7} '
          f'{"goal":>5} {"errors":>6} verdict')
    for key, rows in results.items():
        name, unit, _ = MEASURES[key]
        vals = sorted(r['value'] for r in rows if 'error' not in r)
        med = vals[len(vals) // 2] if vals else float('nan')
        lo = vals[0] if vals else float('nan')
        hi = vals[-1] if vals else float('nan')
        errors = sum(1 for r in rows if 'error' in r)
        extra = ''
        if key == 'duplicate':
            extra = f' (refused {sum(1 for r in rows if r.get("refused"))}/{len(rows)})'
        if key == 'dead-group':
            extra = f' (named {sum(1 for r in rows if r.get("named"))}/{len(rows)})'
        print(f'{name:>14} {unit:>42} {len(rows):3d} {lo:7.3g} {med:7.3g} {hi:7.3g} '
              f'{GOALS[name]:5g} {errors:6d} {"PASS" if _verdict(name, rows) else "FAIL"}'
              f'{extra}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
