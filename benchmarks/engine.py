"""
The offline engine's speed against its number of valves: what ``ceva-bench run --engine`` does.

Each row is one ``ceva-bench run --engine CxV --mode offline --report R`` (a subprocess, as a
user types it); its report gives the engine samples per second (every valve stepped once),
the valve samples per second and so the CPU time per valve sample. Beside them, in the same
run, the one-valve offline bench (``ceva-bench run --mode offline``), which the 1x1 engine
must match.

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


def main(argv=None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--cycles', type=int, default=20)
    ap.add_argument('--specs', default='1x1,2x2,4x2,4x4,6x4')
    ap.add_argument('--controller', default='improved')
    ap.add_argument('--oil-temp', type=float, default=-3.0)
    args = ap.parse_args(argv)
    common = ['--mode', 'offline', '--cycles', str(args.cycles), '--controller',
              args.controller, '--oil-temp', str(args.oil_temp)]
    print(f'settings: {args.cycles} engine cycles at 1000 rpm, {args.oil_temp:g} degC, '
          f'{args.controller}; {os.cpu_count()} cores; python {sys.version.split()[0]}')
    with tempfile.TemporaryDirectory() as tmp:
        one, _, _ = run(common, os.path.join(tmp, 'one.json'))
        s = one['summary']
        print(f'one-valve offline bench: {s["samples_per_s"]:,.0f} samples/s '
              f'({1e6 / s["samples_per_s"]:.1f} us per sample)\n')
        print(f'{"engine":>7} {"valves":>6} {"engine samples/s":>17} {"x real time":>11} '
              f'{"valve samples/s":>16} {"us per valve sample":>20} {"wall s":>7}')
        for spec in args.specs.split(','):
            rep, wall, _cpu = run(common + ['--engine', spec], os.path.join(tmp, 'e.json'))
            e = rep['engine']['summary']
            n = rep['engine']['valves']
            print(f'{spec:>7} {n:6d} {e["samples_per_s"]:17,.0f} '
                  f'{e["samples_per_s"] / 1000:11.2f} {e["valve_samples_per_s"]:16,.0f} '
                  f'{1e6 / e["valve_samples_per_s"]:20.1f} {wall:7.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
