"""
Offline bench benchmark: the Figure 11 loop against its plant alone, and the experiments' cores.

1. The whole loop (``ceva_ros.core.bench.Bench``: plant emulator with the nonlinear plant and
   its laser, two detectors, identifier, ECU, controller) at Ts = 1 ms, and side by side in the
   same run the plant alone (a fresh ``CevaPlant`` stepping the same command sequence at the
   same times, through ``CevaPlant.advance``, its cheapest step): wall time of each, their
   ratio (goal: the loop costs at most 25 % on top of the plant, ratio <= 1.25) and the
   loop's speed against real time. Within each run the two alternate every ``--chunk``
   samples (loop, plant, loop, plant, ...) so that a slow phase of a shared machine, tens of
   milliseconds long, hits both alike. This runs in ``--processes`` fresh processes one after
   the other (one interpreter's figure moves by a few points with how its objects happen to
   lie in memory); the ratio judged is the median of all their runs' ratios.
2. ``--blocks``: what each block costs inside the loop: the loop again with that block replaced
   by a replay of its recorded outputs, paired with a whole-loop run; the difference is the
   block's cost (``every block``: all six replayed, the difference is all but the loop's own
   bookkeeping).
3. ``--experiments``: ``ceva-bench experiment all`` (``run_experiments``) in this process
   (``--workers 1``) and on every core, side by side: wall times, ratio (goal: parallel at most
   60 % of serial on 2 cores) and whether the JSON results are identical.

    .venv/bin/python benchmarks/offline_bench.py --cycles 50 --repeat 11 --processes 5
    .venv/bin/python benchmarks/offline_bench.py --cycles 50 --repeat 7 --processes 1 --blocks
    .venv/bin/python benchmarks/offline_bench.py --experiments-only --experiments
"""

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.plant import CevaPlant

GOAL_LOOP_RATIO = 1.25
GOAL_PARALLEL_SHARE = 0.60
BLOCKS = ('emulator', 'det_open', 'det_close', 'identifier', 'ecu', 'controller')
ROW_INDEX = {name: i + 1 for i, name in enumerate(BLOCKS)}


def _scenario(args, cycles):
    return Scenario(oil_temp_c=args.temp, rpm=args.rpm, cycles=cycles,
                    controller=args.controller, model=args.model)


class _Replay:
    """Stand-in for a block: returns the outputs a real run recorded, in order."""

    def __init__(self, outputs):
        self._next = iter(outputs).__next__

    def update(self, *_args):
        return self._next()


def _time_loop(args, replace=None, rows=None):
    bench = Bench(_scenario(args, args.cycles))
    n = bench.total_samples()
    for name in replace or ():
        setattr(bench, name, _Replay([r[ROW_INDEX[name]] for r in rows]))
    t0 = time.perf_counter()
    bench._advance(n)  # what Bench.run does
    return time.perf_counter() - t0, bench


def _time_interleaved(args, params, steps, ts, samples):
    """
    Time one whole loop and one plant alone, interleaved ``--chunk`` samples at a time.

    Chunk by chunk (loop, then the plant alone over the same samples), so that a slow phase of
    a shared machine, which lasts tens of milliseconds, hits both alike. Returns the two
    total wall times.
    """
    bench = Bench(_scenario(args, args.cycles))
    plant = CevaPlant(params, oil_temp_c=args.temp, model=args.model)
    # the cheapest way to step the plant: advance() (no output record) for the nonlinear model
    step = plant.update if args.model == 'linear' else plant.advance
    clock = time.perf_counter
    plant_s = loop_s = 0.0
    gc.collect()
    # the loop pauses the garbage collector while it runs (Bench._advance): paused here for
    # both sides, so that no collection the loop's rows call for falls into the plant's turn;
    # the young and middle collections after the run, the ones that would scan what the run
    # left there, go to the loop (Bench._advance hands its rows to the oldest generation)
    gc.disable()
    try:
        for a in range(0, samples, args.chunk):
            b = min(a + args.chunk, samples)
            t0 = clock()
            bench._advance(b - a)  # what Bench.run does
            t1 = clock()
            for t, cmd in steps[max(a, 1) - 1:b - 1]:
                step(t, ts, cmd)
            t2 = clock()
            loop_s += t1 - t0
            plant_s += t2 - t1
        t0 = clock()
        gc.collect(0)
        gc.collect(1)
        loop_s += clock() - t0
    finally:
        gc.enable()
    return plant_s, loop_s


def loop_vs_plant(args):
    """Section 1 (and 2): the loop and its plant alone, side by side."""
    t0 = time.perf_counter()
    ref = Bench(_scenario(args, args.cycles)).run()  # warm-up: numba kernels, reference
    warmup_s = time.perf_counter() - t0
    ts = ref.Ts
    rows = ref._rows
    # the plant emulator at sample k integrates the command of k - 1 from (k - 1) Ts
    steps = [(k * ts - ts, rows[k - 1][6].command_v) for k in range(1, len(rows))]
    params = ref.plant.params
    samples = len(rows)
    plant_s, loop_s = [], []
    for _ in range(args.repeat):
        pl, lo = _time_interleaved(args, params, steps, ts, samples)
        plant_s.append(pl)
        loop_s.append(lo)
    ratios = [lo / pl for lo, pl in zip(loop_s, plant_s)]
    ratio = statistics.median(ratios)
    real_s = samples * ts
    print(f'offline bench: {args.model} plant, {args.controller}, {args.temp:g} degC, '
          f'{args.rpm:g} rpm, Ts = {ts * 1e3:g} ms, {args.cycles} cycles ({samples} samples = '
          f'{real_s:.2f} s real time) x {args.repeat} runs, loop and plant alone alternating '
          f'every {args.chunk} samples; warm-up '
          f'{warmup_s:.2f} s')
    print()
    print(f'{"":<28}{"plant alone":>14}{"whole loop":>14}')
    for label, fn in (('wall per run [s], best', min), ('wall per run [s], median',
                                                        statistics.median)):
        print(f'{label:<28}{fn(plant_s):>14.3f}{fn(loop_s):>14.3f}')
    print(f'{"us per sample, median":<28}{statistics.median(plant_s) / samples * 1e6:>14.1f}'
          f'{statistics.median(loop_s) / samples * 1e6:>14.1f}')
    print(f'{"x real time, median":<28}{real_s / statistics.median(plant_s):>14.1f}'
          f'{real_s / statistics.median(loop_s):>14.1f}')
    ok = ratio <= GOAL_LOOP_RATIO
    print(f'\nloop / plant = {ratio:.3f} (median of the {len(ratios)} pairs; best pair '
          f'{min(ratios):.3f}, best / best {min(loop_s) / min(plant_s):.3f}): the loop costs '
          f'{(ratio - 1.0) * 100:.1f} % on top of the plant; goal <= '
          f'{(GOAL_LOOP_RATIO - 1) * 100:.0f} %: {"PASS" if ok else "FAIL"}')
    out = {'samples': samples, 'plant_s': plant_s, 'loop_s': loop_s, 'ratios': ratios,
           'ratio_median': ratio, 'x_real_time_loop_median': real_s / statistics.median(loop_s)}
    if args.blocks:
        print(f'\nper block inside the loop: the loop with that block replayed, paired with a '
              f'whole-loop run, median of {args.repeat} differences:')
        diffs = {name: [] for name in BLOCKS + ('every block',)}
        for _ in range(args.repeat):
            for name in diffs:
                base = _time_loop(args)[0]
                replace = BLOCKS if name == 'every block' else (name,)
                diffs[name].append(base - _time_loop(args, replace, rows)[0])
        base = statistics.median(loop_s)
        print(f'{"block":<14}{"us/sample":>10}{"share":>8}')
        blocks = {}
        for name, d in diffs.items():
            cost = statistics.median(d)
            blocks[name] = cost / samples * 1e6
            print(f'{name:<14}{blocks[name]:>10.2f}{cost / base:>8.1%}')
        out['blocks_us'] = blocks
    return ok, out


def loop_vs_plant_processes(args):
    """
    Section 1 in ``--processes`` fresh processes, one after the other; the verdict on all pairs.

    One process's figure depends on how that interpreter happened to lay out its objects and
    on the machine's phase while it ran (the ratio of one run of 11 pairs lands anywhere
    between about 18 and 26 % on this VM); the median of the pairs of several processes is
    the figure to judge.
    """
    ratios, per_process, loops, plants = [], [], [], []
    samples = None
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.processes):
            out = os.path.join(tmp, f'{i}.json')
            cmd = [sys.executable, os.path.abspath(__file__), '--processes', '1', '--json', out,
                   '--cycles', str(args.cycles), '--repeat', str(args.repeat), '--chunk',
                   str(args.chunk), '--temp', str(args.temp), '--rpm', str(args.rpm),
                   '--controller', args.controller, '--model', args.model]
            print(f'== process {i + 1} of {args.processes}', flush=True)
            subprocess.run(cmd, check=False)
            try:
                with open(out) as f:
                    loop = json.load(f)['loop']
            except (OSError, ValueError, KeyError):
                raise SystemExit(f'offline_bench.py: process {i + 1} gave no result')
            samples = loop['samples']
            ratios += loop['ratios']
            per_process.append(loop['ratio_median'])
            loops += loop['loop_s']
            plants += loop['plant_s']
            print()
    ratio = statistics.median(ratios)
    ok = ratio <= GOAL_LOOP_RATIO
    print(f'== {args.processes} processes x {args.repeat} pairs: loop / plant = {ratio:.3f} '
          f'(median of all {len(ratios)} pairs; per process '
          f'{", ".join(f"{r:.3f}" for r in per_process)}; plant alone '
          f'{statistics.median(plants) / samples * 1e6:.1f} us, whole loop '
          f'{statistics.median(loops) / samples * 1e6:.1f} us per sample): the loop costs '
          f'{(ratio - 1.0) * 100:.1f} % on top of the plant; goal <= '
          f'{(GOAL_LOOP_RATIO - 1) * 100:.0f} %: {"PASS" if ok else "FAIL"}')
    return ok, {'samples': samples, 'ratios': ratios, 'ratio_median': ratio,
                'per_process_median': per_process, 'plant_s': plants, 'loop_s': loops}


def _tree(path):
    files = {}
    for name in sorted(os.listdir(path)):
        if name.endswith('.json'):
            with open(os.path.join(path, name)) as f:
                files[name] = json.load(f)
    return files


def experiments_side_by_side(args):
    """Section 3: every experiment serial and on every core, side by side."""
    from ceva_ros.experiments import default_workers, PLANS, run_experiments
    workers = args.workers or default_workers()
    names = list(PLANS)
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        run_experiments(['fig13'], os.path.join(tmp, 'warm'), fast=True, workers=1)
        for label, n in (('serial', 1), ('parallel', workers)):
            t0 = time.perf_counter()
            run_experiments(names, os.path.join(tmp, label), fast=args.fast, workers=n)
            walls[label] = time.perf_counter() - t0
        same = _tree(os.path.join(tmp, 'serial')) == _tree(os.path.join(tmp, 'parallel'))
    share = walls['parallel'] / walls['serial']
    ok = share <= GOAL_PARALLEL_SHARE and same
    print(f'\nexperiment all{" --fast" if args.fast else ""}: serial {walls["serial"]:.1f} s, '
          f'{workers} workers {walls["parallel"]:.1f} s = {share:.0%} of serial (goal <= '
          f'{GOAL_PARALLEL_SHARE:.0%}); JSON results identical: {same}: '
          f'{"PASS" if ok else "FAIL"}')
    return ok, {'walls_s': walls, 'workers': workers, 'share': share, 'identical': same}


def main(argv=None):
    """Run the benchmark and print its settings and tables."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--cycles', type=int, default=50, help='engine cycles per timed run')
    p.add_argument('--repeat', type=int, default=7, help='alternating plant / loop runs')
    p.add_argument('--chunk', type=int, default=200,
                   help='samples per turn when the loop and the plant alone alternate')
    p.add_argument('--temp', type=float, default=-3.0, help='oil temperature degC')
    p.add_argument('--rpm', type=float, default=1000.0)
    p.add_argument('--controller', default='paper-sensorless')
    p.add_argument('--model', default='nonlinear', choices=('nonlinear', 'linear'))
    p.add_argument('--processes', type=int, default=3,
                   help='fresh processes the loop benchmark runs in, one after the other')
    p.add_argument('--blocks', action='store_true', help='cost of each block inside the loop')
    p.add_argument('--experiments', action='store_true',
                   help='experiment all serial and on every core, side by side')
    p.add_argument('--experiments-only', action='store_true', help='skip the loop benchmark')
    p.add_argument('--fast', action='store_true', help='the experiments with --fast settings')
    p.add_argument('--workers', type=int, default=None, help='workers of the parallel run')
    p.add_argument('--json', metavar='FILE', help='write the results as JSON')
    args = p.parse_args(argv)
    if args.cycles < 1 or args.repeat < 1 or args.processes < 1:
        p.error('--cycles, --repeat and --processes must be >= 1')
    ok, out = True, {'settings': vars(args)}
    if not args.experiments_only:
        if args.processes > 1:
            good, out['loop'] = loop_vs_plant_processes(args)
            if args.blocks:  # in this process: its own loop / plant pairs, then the blocks
                print()
                out['blocks'] = loop_vs_plant(args)[1].get('blocks_us')
        else:
            good, out['loop'] = loop_vs_plant(args)
        ok = ok and good
    if args.experiments or args.experiments_only:
        good, out['experiments'] = experiments_side_by_side(args)
        ok = ok and good
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(out, f, indent=1)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
