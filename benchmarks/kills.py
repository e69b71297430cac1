"""
The seat time after the MicroAutoBox process is SIGKILLed, repeated, per DDS transport.

Each repeat starts a real-time ``bench`` graph (the harness, as ``ceva-bench run --groups
bench --mode realtime`` does; 40 degC, 600 rpm, open loop), waits until the valve is fully open
inside a pulse, SIGKILLs the MicroAutoBox process (damping identifier, timing controller, ECU)
and reads, from the plant's own ``valve/state`` samples, how long after the kill the valve was
seated for good. The plant de-energises its servo valve once ``servo/command`` is lost
(``input_timeout_s`` = 20 ms), so the design's bound is 20 ms + 20 ms + the closing stroke
(about 6 ms). The largest gap between the plant's samples after the kill shows a stall of the
surviving process (Fast DDS's shared memory has been seen to stall it for about 1 s).

Transports, one after the other in the same run, chosen for every process by the profiles of
``benchmarks/profiles.py``: ``udp`` (``config/fastdds.xml``, the default) and ``shm``.

    .venv/bin/python benchmarks/kills.py                   # 20 repeats each (about 5 minutes)
    .venv/bin/python benchmarks/kills.py --repeats 3
"""

import argparse
import os
import signal
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(31 + os.getpid() % 60))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))

from ceva_ros.core.scenario import Scenario  # noqa: E402
from ceva_ros.harness import Graph  # noqa: E402
from ceva_ros.ros import topics  # noqa: E402
from ceva_ros.ros.codec import JointCodec  # noqa: E402
from ceva_ros.ros.timesource import spin_until  # noqa: E402
import profiles  # noqa: E402

OPEN_M, SEATED_M = 6.5e-3, 0.05e-3
BOUND_MS = 20 + 20 + 8
_VALVE = JointCodec(topics.VALVE_STATE_CHANNELS, ('position', 'velocity', 'effort'))


def _lift(store, k):
    raw = store.get(k)
    return None if raw is None else _VALVE.unpack(raw)[2][0]


def one_kill(namespace: str) -> dict:
    """Start a graph, kill its MicroAutoBox inside a pulse; return the seat time and stall."""
    sc = Scenario(oil_temp_c=40.0, rpm=600.0, cycles=1, controller='open-loop')
    params = {'samples': 0, 'spin_margin_s': 0.0}
    with Graph(sc, 'realtime', 'bench', namespace=namespace, params={'*': params},
               watch=('valve_state',)) as g:
        g.release_groups()
        store = g.collector.raw['valve_state']
        start = time.time_ns() // 1_000_000

        def opened():
            return any(k >= start and (_lift(store, k) or 0.0) > OPEN_M
                       for k in list(store)[-100:])
        if not spin_until(g.executor, opened, 20.0):
            return {'error': 'the valve never opened'}
        spin_until(g.executor, lambda: False, 0.005)
        k_kill = time.time_ns() // 1_000_000
        g.kill('timing_controller', signal.SIGKILL)
        spin_until(g.executor, lambda: False, 1.5)
        ks = sorted(k for k in store if k > k_kill)
        if len(ks) < 100:
            return {'error': f'only {len(ks)} plant samples after the kill'}
        open_after = [k for k in ks if (_lift(store, k) or 0.0) > SEATED_M]
        seat = (max(open_after) + 1 - k_kill) if open_after else 0
        gaps = [b - a for a, b in zip([k_kill] + ks, ks)]
        return {'seat_ms': seat, 'max_gap_ms': max(gaps), 'samples': len(ks)}


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeats', type=int, default=20)
    ap.add_argument('--transports', default=','.join(profiles.NAMES))
    args = ap.parse_args(argv)
    print(f'settings: bench layout, real time, 40 degC, 600 rpm, open loop, input_timeout_s '
          f'20 ms; {args.repeats} kills per transport; bound {BOUND_MS} ms; '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}; {os.cpu_count()} cores')
    rows = {}
    for transport in args.transports.split(','):
        profiles.use(transport)
        out = []
        for i in range(args.repeats):
            r = one_kill(f'/kills_{transport}_{i}')
            out.append(r)
            print(f'  {transport} {i + 1}/{args.repeats}: {r}', file=sys.stderr, flush=True)
        rows[transport] = out
    print(f'\n{"transport":>10} {"kills":>6} {"seat ms max":>12} {"seat ms median":>15} '
          f'{"over bound":>11} {"max gap ms":>11} {"errors":>7}')
    for transport, out in rows.items():
        good = [r for r in out if 'error' not in r]
        seats = sorted(r['seat_ms'] for r in good)
        over = sum(1 for s in seats if s > BOUND_MS)
        gap = max((r['max_gap_ms'] for r in good), default=0)
        med = seats[len(seats) // 2] if seats else float('nan')
        print(f'{transport:>10} {len(out):6d} {max(seats, default=float("nan")):12} '
              f'{med:15} {over:11d} {gap:11d} {len(out) - len(good):7d}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
