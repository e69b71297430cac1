"""
Offline bench benchmark: how many times faster than real time one engine cycle runs.

The whole Figure 11 loop (``ceva_ros.core.bench.Bench``: nonlinear plant, laser, detectors,
identifier, ECU, controller) at Ts = 1 ms; one engine cycle at 1000 rpm is 120 samples = 120 ms
of real time. Goal (issue 3): at least 20 times real time. A warm-up run first (numba compiles
the plant kernel on first use, the 40 degC reference is cached). Then ``--repeat`` timed runs of
``--cycles`` cycles (best and median reported), and one instrumented run that times each
block's ``update`` call (per-sample cost per block; the rest is the loop's own bookkeeping: the
trace, the wire dict, event collection).

    .venv/bin/python benchmarks/offline_bench.py --cycles 50 --repeat 5
"""

import argparse
import json
import statistics
import sys
import time

from ceva_ros.core.bench import Bench, Scenario

GOAL_X_REAL_TIME = 20.0
BLOCKS = ('plant', 'laser', 'det_open', 'det_close', 'identifier', 'ecu', 'controller')


def _scenario(args, cycles):
    return Scenario(oil_temp_c=args.temp, rpm=args.rpm, cycles=cycles,
                    controller=args.controller, model=args.model)


def _instrument(bench):
    """Wrap each block's ``update`` with a perf_counter accumulator; return the totals."""
    totals = {name: [0.0, 0] for name in BLOCKS}
    for name in BLOCKS:
        block = getattr(bench, name)
        inner = block.update
        acc = totals[name]

        def timed(*a, _inner=inner, _acc=acc, **kw):
            t0 = time.perf_counter()
            out = _inner(*a, **kw)
            _acc[0] += time.perf_counter() - t0
            _acc[1] += 1
            return out
        block.update = timed
    return totals


def main(argv=None):
    """Run the benchmark and print its settings and table."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--cycles', type=int, default=50, help='engine cycles per timed run')
    p.add_argument('--repeat', type=int, default=5, help='timed runs')
    p.add_argument('--warmup-cycles', type=int, default=2, help='cycles of the warm-up run')
    p.add_argument('--temp', type=float, default=-3.0, help='oil temperature degC')
    p.add_argument('--rpm', type=float, default=1000.0)
    p.add_argument('--controller', default='paper-sensorless')
    p.add_argument('--model', default='nonlinear', choices=('nonlinear', 'linear'))
    p.add_argument('--json', metavar='FILE', help='write the results as JSON')
    args = p.parse_args(argv)
    if args.cycles < 1 or args.repeat < 1:
        p.error('--cycles and --repeat must be >= 1')

    t0 = time.perf_counter()
    Bench(_scenario(args, max(1, args.warmup_cycles))).run()
    warmup_s = time.perf_counter() - t0

    walls, samples = [], 0
    for _ in range(args.repeat):
        bench = Bench(_scenario(args, args.cycles))
        t0 = time.perf_counter()
        bench.run()
        walls.append(time.perf_counter() - t0)
        samples = bench.k
    real_s = samples * bench.Ts
    cycle_real_s = bench.cycle_samples * bench.Ts
    best, med = min(walls), statistics.median(walls)

    bench = Bench(_scenario(args, args.cycles))
    totals = _instrument(bench)
    t0 = time.perf_counter()
    bench.run()
    inst_wall = time.perf_counter() - t0

    print(f'offline bench: {args.model} plant, {args.controller}, {args.temp:g} degC, '
          f'{args.rpm:g} rpm, Ts = {bench.Ts * 1e3:g} ms, {args.cycles} cycles '
          f'({samples} samples = {real_s:.2f} s real time) x {args.repeat} runs; '
          f'warm-up {warmup_s:.2f} s ({args.warmup_cycles} cycles, numba compile + reference)')
    print()
    print(f'{"":<24}{"best":>10}{"median":>10}')
    print(f'{"wall per run [s]":<24}{best:>10.3f}{med:>10.3f}')
    print(f'{"wall per cycle [ms]":<24}{best / args.cycles * 1e3:>10.2f}'
          f'{med / args.cycles * 1e3:>10.2f}')
    print(f'{"us per sample":<24}{best / samples * 1e6:>10.1f}{med / samples * 1e6:>10.1f}')
    x_best, x_med = real_s / best, real_s / med
    print(f'{"x real time":<24}{x_best:>10.1f}{x_med:>10.1f}   goal >= {GOAL_X_REAL_TIME:g}: '
          f'{"PASS" if x_med >= GOAL_X_REAL_TIME else "FAIL"} (median)')
    print()
    print(f'per block (instrumented run, {inst_wall:.3f} s incl. timer overhead):')
    print(f'{"block":<14}{"us/sample":>10}{"share":>8}')
    rows = {}
    for name in BLOCKS:
        sec, n = totals[name]
        rows[name] = sec / max(n, 1) * 1e6
        print(f'{name:<14}{rows[name]:>10.2f}{sec / inst_wall:>8.1%}')
    rest = inst_wall - sum(v[0] for v in totals.values())
    rows['loop (rest)'] = rest / samples * 1e6
    print(f'{"loop (rest)":<14}{rows["loop (rest)"]:>10.2f}{rest / inst_wall:>8.1%}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'settings': vars(args), 'samples': samples, 'walls_s': walls,
                       'cycle_real_s': cycle_real_s, 'x_real_time_best': x_best,
                       'x_real_time_median': x_med, 'per_block_us': rows}, f, indent=1)
    return 0 if x_med >= GOAL_X_REAL_TIME else 1


if __name__ == '__main__':
    sys.exit(main())
