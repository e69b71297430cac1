"""
The offline engine's speed against its number of valves: what ``ceva-bench run --engine`` does.

Each row is one ``ceva-bench run --engine CxV --mode offline --report R`` (a subprocess, as a
user types it); its report gives the engine samples per second (every valve stepped once),
the valve samples per second and so the time per valve sample, on one process
(``--workers 1``) and on every core (the default: the valves shared between processes).
Beside them, in the same run, the one-valve offline bench (``ceva-bench run --mode
offline``), which the 1x1 engine must match. The last columns are the floor that no change
to the blocks can go below: the same run in this process with the plant's compiled
integration (``hydraulics.advance``, numba) timed alone, as microseconds per valve sample,
and the engine samples per second the run would make if everything else (the Python of the
six blocks, the loop) took no time at all.

Goal (2-core machine): 4x4 offline at least 10x real time (10,000 engine samples/s).

    .venv/bin/python benchmarks/engine.py                  # 1, 4, 8, 16, 24 valves, 20 cycles
    .venv/bin/python benchmarks/engine.py --cycles 10 --specs 1x1,4x4
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(os.path.dirname(sys.executable), 'ceva-bench')


def run(argv, report):
    """Run ``ceva-bench run ARGV --report REPORT``; return (report dict, wall s, CPU s)."""
    t0 = time.monotonic()
    before = os.times()
    subprocess.run([BIN, 'run', *argv, '--report', report], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = os.times()
    cpu = (after.children_user - before.children_user) + \
        (after.children_system - before.children_system)
    with open(report) as f:
        return json.load(f), time.monotonic() - t0, cpu


def kernel_floor(spec: str, args) -> tuple:
    """Return (us of the plant's kernel per valve sample, engine samples/s on the kernel alone)."""
    from ceva_ros.core import hydraulics
    from ceva_ros.core.engine_bench import EngineBench
    from ceva_ros.core.scenario import Scenario
    sc = Scenario(oil_temp_c=args.oil_temp, rpm=1000.0, cycles=args.cycles,
                  controller=args.controller)
    kernel = hydraulics.advance
    spent = [0.0]

    def timed(*a):
        t0 = time.perf_counter()
        out = kernel(*a)
        spent[0] += time.perf_counter() - t0
        return out
    hydraulics.advance = timed
    try:
        eb = EngineBench(sc, spec).run()
    finally:
        hydraulics.advance = kernel
    n = eb.total_samples()
    return 1e6 * spent[0] / (n * len(eb.valves)), n / spent[0]


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--cycles', type=int, default=20)
    ap.add_argument('--specs', default='1x1,2x2,4x2,4x4,6x4')
    ap.add_argument('--controller', default='improved')
    ap.add_argument('--oil-temp', type=float, default=-3.0)
    args = ap.parse_args(argv)
    cores = len(os.sched_getaffinity(0))
    common = ['--mode', 'offline', '--cycles', str(args.cycles), '--controller',
              args.controller, '--oil-temp', str(args.oil_temp)]
    print(f'settings: {args.cycles} engine cycles at 1000 rpm, {args.oil_temp:g} degC, '
          f'{args.controller}; {cores} cores; python {sys.version.split()[0]}')
    with tempfile.TemporaryDirectory() as tmp:
        one, _, _ = run(common, os.path.join(tmp, 'one.json'))
        s = one['summary']
        print(f'one-valve offline bench: {s["samples_per_s"]:,.0f} samples/s '
              f'({1e6 / s["samples_per_s"]:.1f} us per sample)')
        kernel_floor('1x1', args)  # (the kernel loaded in this process before it is timed)
        print(f'engine samples/s: --workers 1 and --workers {cores} (the default here); '
              'kernel: the plant integration alone, one process\n')
        print(f'{"engine":>7} {"valves":>6} {"1 process /s":>13} {"x real time":>11} '
              f'{"us per valve sample":>20} {f"{cores} processes /s":>15} {"x real time":>11} '
              f'{"kernel us/valve sample":>23} {"kernel-only /s":>15}')
        for spec in args.specs.split(','):
            rates = []
            for workers in (1, cores):
                rep, _wall, _cpu = run(common + ['--engine', spec, '--workers', str(workers)],
                                       os.path.join(tmp, 'e.json'))
                rates.append(rep['engine']['summary'])
            n = rep['engine']['valves']
            k_us, k_rate = kernel_floor(spec, args)
            print(f'{spec:>7} {n:6d} {rates[0]["samples_per_s"]:13,.0f} '
                  f'{rates[0]["samples_per_s"] / 1000:11.2f} '
                  f'{1e6 / rates[0]["valve_samples_per_s"]:20.1f} '
                  f'{rates[1]["samples_per_s"]:15,.0f} {rates[1]["samples_per_s"] / 1000:11.2f} '
                  f'{k_us:23.1f} {k_rate:15,.0f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
