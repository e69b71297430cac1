"""
Shared memory against UDP loopback for the bench's wires, in real time, run after run.

Each repeat runs ``ceva-bench run --mode realtime --groups bench --cycles N --report R`` (40
degC, 1000 rpm, open loop) once per transport, the transports alternating, every process of the
run on the profile of ``benchmarks/profiles.py``: ``udp`` (``config/fastdds.xml``, the data
between processes over UDP on loopback, the default) and ``shm`` (the same profile letting
Fast DDS use shared memory between processes). Per run, from its own report and
``/proc``: the share of late cross-process samples, skipped samples, the worst one-hop latency
p99 of any cross-process input (stamp to take, the run's histogram), and the CPU seconds of
each group process. The seat time after a peer's kill per transport is ``benchmarks/kills.py``.

    .venv/bin/python benchmarks/transports.py                     # 5 repeats of 30 s each
    .venv/bin/python benchmarks/transports.py --repeats 2 --cycles 100
"""

import argparse
import os
import statistics
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(51 + os.getpid() % 60))
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import profiles  # noqa: E402
from runs import _cross_taken, user_run  # noqa: E402

TRANSPORTS = profiles.NAMES


def one_run(transport: str, a) -> dict:
    """Run the real-time bench on ``transport``; return its late share, latency and CPU."""
    profiles.use(transport)
    r = user_run('realtime', 'bench', a.cycles, a, watch_cpu=True)
    rep = r['report']
    s = rep['summary']
    lat = [v for t in rep['timing'].values()
           for v in t.get('latency_p99_ms_by_input', {}).values()]
    return {'late_share': s['late_samples'] / max(_cross_taken(rep), 1),
            'skipped': s['skipped_samples'], 'latency_p99_ms': max(lat, default=float('nan')),
            'cpu_s': sum(r['cpu_s'].values()), 'wall_s': r['wall_s']}


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--cycles', type=int, default=250, help='cycles per run (250: 30 s)')
    a = ap.parse_args(argv)
    a.oil_temp, a.rpm, a.controller = 40.0, 1000.0, 'open-loop'
    print(f'settings: bench layout, real time, {a.cycles} cycles per run (40 degC, 1000 rpm, '
          f'open loop), {a.repeats} runs per transport alternating; ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}; {os.cpu_count()} cores', flush=True)
    rows = {t: [] for t in TRANSPORTS}
    for i in range(a.repeats):
        for t in TRANSPORTS:
            r = one_run(t, a)
            rows[t].append(r)
            print(f'  {t} {i + 1}/{a.repeats}: late {100 * r["late_share"]:.2f} %, skipped '
                  f'{r["skipped"]}, latency p99 {r["latency_p99_ms"]:.2f} ms, CPU '
                  f'{r["cpu_s"]:.1f} s', file=sys.stderr, flush=True)
    print(f'\n{"transport":>10} {"runs":>5} {"late % median":>14} {"late % range":>14} '
          f'{"skipped median":>15} {"latency p99 ms median":>22} {"CPU s per run":>14}')
    for t, out in rows.items():
        late = [100 * r['late_share'] for r in out]
        print(f'{t:>10} {len(out):5d} {statistics.median(late):14.2f} '
              f'{min(late):6.2f}-{max(late):<7.2f} '
              f'{statistics.median(r["skipped"] for r in out):15g} '
              f'{statistics.median(r["latency_p99_ms"] for r in out):22.2f} '
              f'{statistics.median(r["cpu_s"] for r in out):14.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
