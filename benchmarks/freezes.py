"""
Short freezes of the MicroAutoBox process, and whether the plant's sample loop runs on.

One real-time ``bench`` graph per transport (the harness, as ``ceva-bench run --groups bench
--mode realtime`` does; 40 degC, 600 rpm, open loop). The MicroAutoBox process (damping
identifier, timing controller, ECU) is stopped with SIGSTOP for ``--stop`` seconds and
continued, ``--stops`` times, at random phases 50-150 ms apart. For each stop, the largest gap
between the plant's own samples (its group's sample log) during the stop shows whether the
hardware process waited for the frozen one: a gap as long as the stop is a stall; the plant's
loop alone never leaves one over a few ms.

Transports, one after the other, chosen for every process by ``benchmarks/profiles.py``:
``udp`` (``config/fastdds.xml``, the default) and ``shm`` (shared memory between processes,
whose writer waits on a mutex in shared memory that a stopped reader may hold).

    .venv/bin/python benchmarks/freezes.py                   # 300 stops of 0.1 s each
    .venv/bin/python benchmarks/freezes.py --stops 50 --stop 0.3
"""

import argparse
import os
import random
import signal
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(21 + os.getpid() % 60))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))

from ceva_ros.core.scenario import Scenario  # noqa: E402
from ceva_ros.harness import Graph  # noqa: E402
from ceva_ros.ros.timesource import spin_until  # noqa: E402
import profiles  # noqa: E402

STALL_MS = 20


def freezes(namespace: str, stops: int, stop_s: float, seed: int = 1) -> list:
    """Stop and continue the MicroAutoBox ``stops`` times; return the plant's gap per stop (ms)."""
    sc = Scenario(oil_temp_c=40.0, rpm=600.0, cycles=1, controller='open-loop')
    params = {'samples': 0, 'spin_margin_s': 0.0}
    windows = []
    with Graph(sc, 'realtime', 'bench', namespace=namespace, params={'*': params},
               watch=('valve_state',)) as g:
        g.release_groups()
        store = g.collector.raw['valve_state']
        if not spin_until(g.executor, lambda: len(store) > 500, 20.0):
            raise RuntimeError('the plant did not run')
        proc = g.processes.process(','.join(g.group_of('timing_controller')))
        rng = random.Random(seed)
        for i in range(stops):
            spin_until(g.executor, lambda: False, rng.uniform(0.05, 0.15))
            k0 = time.time_ns() // 1_000_000
            proc.send_signal(signal.SIGSTOP)
            try:
                spin_until(g.executor, lambda: False, stop_s)
            finally:
                proc.send_signal(signal.SIGCONT)
            windows.append((k0, time.time_ns() // 1_000_000))
            if (i + 1) % 50 == 0:
                print(f'    {i + 1}/{stops} stops', file=sys.stderr, flush=True)
        spin_until(g.executor, lambda: False, 0.2)
        g.logs.update()
        own = sorted(g.data().get('valve_state', {}))
    gaps = []
    for k0, k1 in windows:
        ks = [k for k in own if k0 - 5 <= k <= k1 + 5]
        gaps.append(max((b - a for a, b in zip(ks, ks[1:])), default=k1 - k0 + 10))
    return gaps


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--stops', type=int, default=300)
    ap.add_argument('--stop', type=float, default=0.1, help='length of each stop (s)')
    ap.add_argument('--transports', default=','.join(profiles.NAMES))
    a = ap.parse_args(argv)
    print(f'settings: bench layout, real time, 40 degC, 600 rpm, open loop; {a.stops} SIGSTOPs '
          f'of {1e3 * a.stop:.0f} ms of the MicroAutoBox process per transport, 50-150 ms '
          f"apart; a stall is a gap of the plant's own samples over {STALL_MS} ms; "
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}; {os.cpu_count()} cores', flush=True)
    rows = {}
    for t in a.transports.split(','):
        profiles.use(t)
        print(f'  {t} ...', file=sys.stderr, flush=True)
        rows[t] = freezes(f'/freezes_{t}_{os.getpid()}', a.stops, a.stop)
    print(f'\n{"transport":>24} {"stops":>6} {"stalls":>7} {"stall ms (largest)":>19} '
          f'{"gap ms median":>14}')
    for t, gaps in rows.items():
        stalls = [x for x in gaps if x > STALL_MS]
        print(f'{profiles.LABELS[t]:>24} {len(gaps):6d} {len(stalls):7d} '
              f'{max(stalls, default=0):19d} {sorted(gaps)[len(gaps) // 2]:14d}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
