"""
The engine on the node graph: speed, 1 kHz and CPU per sample, as ``ceva-bench run`` runs it.

Each row is one ``ceva-bench run --engine CxV --mode M --groups G --report R`` (a subprocess,
as a user types it), side by side in one run (this VM's speed drifts):

* lockstep ``bench`` and ``one``: samples per second, and whether the report's valves equal
  the offline engine's (``--mode offline``) exactly;
* real time ``bench`` and ``one`` for ``--seconds``: samples skipped, cross-process samples
  late (of those taken), the worst settled opening error over the valves;
* the **floor**: the same two processes taking and publishing the same messages at 1 kHz
  without running the blocks (the engine nodes' ``floor`` parameter, through the harness
  ``ceva-bench run`` uses), so that what the blocks cost is told from what the graph costs;
* real time ``bench`` with and without the hardware's cable (its three wires in one message
  per sample, or each on its own topic: ``cable_layout``), alternating, through the harness
  ``ceva-bench run`` uses;
* CPU per sample (all processes of the run, from their rusage) against the number of
  valves, real time ``one``.

Goals (2-core machine): 4x4 lockstep ``bench`` at least 1,000 samples/s with the offline
cycles; 4x4 real time ``bench`` 60 s with 0 skipped samples, late samples within 0.5 points of
the floor and every valve's settled error at most 1 ms (improved controller, -3 degC, 1000 rpm).

    .venv/bin/python benchmarks/engine_graph.py                 # 4x4, 20 s real time
    .venv/bin/python benchmarks/engine_graph.py --seconds 60 --scaling 1x1,2x2,4x2,4x4,6x4
"""

import argparse
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from engine import run  # noqa: E402 (ceva-bench run ARGV --report R: report, wall s, CPU s)


def late_share(graph) -> float:
    """Return the late cross-process samples as a share of those taken (%)."""
    inputs = sum(len(s['late_samples']) for s in graph['sides'].values())
    taken = graph['samples'] * max(inputs, 1)
    return 100.0 * graph['late_samples'] / taken if graph['groups'] == 'bench' else 0.0


def _values(spec, args, cycles, **extra) -> dict:
    values = {'engine': spec, 'engine_config': '', 'oil_temp_c': args.oil_temp,
              'oil_ramp_to_c': 0.0, 'oil_ramp_s': 0.0, 'rpm': args.rpm, 'cycles': cycles,
              'controller': args.controller, 'changes': ''}
    values.update(extra)
    return values


def floor(spec, args, cycles, domain) -> dict:
    """Run the two engine processes in real time without their blocks; return ``graph``."""
    from ceva_ros.harness.engine import run_engine_graph
    return run_engine_graph(_values(spec, args, cycles, floor=True), 'realtime', 'bench',
                            domain_id=domain)['graph']


def cable_pairs(args, domain) -> None:
    """Real time ``bench`` with and without the hardware's cable, alternating: a table."""
    from ceva_ros.harness.engine import run_engine_graph
    cycles = max(3, int(args.cable_seconds * args.rpm / 120.0))
    print(f'\n| pair ({cycles} cycles each) | late per controller input, cable / no cable | '
          'skipped | longest hold of a controller input, samples | refused as stale |')
    print('|---|---|---|---|---|')
    for i in range(args.cable_pairs):
        row = []
        for extra in ({}, {'cable_layout': ''}):
            g = run_engine_graph(_values(args.spec, args, cycles, **extra), 'realtime', 'bench',
                                 domain_id=domain)['graph']
            c = g['sides']['engine_controller']
            key = 'engine/laser/lift'
            row.append((c['late_samples'].get(key, 0), g['skipped_samples'],
                        c['held_age_max'].get(key, 0),
                        c['refused'].get(key, {}).get('stale', 0)))
        print(f'| {i + 1} | ' + ' | '.join(f'{a:,} / {b:,}' for a, b in zip(*row)) + ' |',
              flush=True)


def runs_table(args, common, rt_cycles, domain, rep) -> None:
    """Print the main table: offline, lockstep and real time runs, and the floor."""
    off, _, _ = run(common + ['--mode', 'offline', '--cycles', str(args.lockstep_cycles),
                              '--workers', '1'], rep)
    print('\n| run | samples/s | wall s | skipped | late % | worst settled opening error '
          'ms | = offline |')
    print('|---|---|---|---|---|---|---|')
    s = off['engine']['summary']
    print(f"| offline (1 process) | {s['samples_per_s']:.0f} | {s['wall_s']:.1f} | - | - | "
          f"{s['opening_error_ms_max']:.2f} | - |")
    for groups in ('bench', 'one'):
        r, wall, _ = run(common + ['--mode', 'lockstep', '--groups', groups, '--cycles',
                                   str(args.lockstep_cycles)], rep)
        g = r['graph']
        same = json.dumps(r['valves'], sort_keys=True) == \
            json.dumps(off['valves'], sort_keys=True)
        print(f"| lockstep `{groups}` | {g['samples_per_s']:.0f} | {wall:.1f} | "
              f"{g['skipped_samples']} | - | "
              f"{r['engine']['summary']['opening_error_ms_max']:.2f} | {same} |",
              flush=True)
    for groups in ('bench', 'one'):
        r, wall, _ = run(common + ['--mode', 'realtime', '--groups', groups, '--cycles',
                                   str(rt_cycles)], rep)
        g = r['graph']
        print(f"| real time `{groups}` | {g['samples_per_s']:.0f} | {wall:.1f} | "
              f"{g['skipped_samples']} | {late_share(g):.2f} | "
              f"{r['engine']['summary']['opening_error_ms_max']:.2f} | - |", flush=True)
    g = floor(args.spec, args, rt_cycles, domain)
    print(f"| floor: real time `bench`, no blocks | {g['samples_per_s']:.0f} | "
          f"{g['wall_s']:.1f} | {g['skipped_samples']} | {late_share(g):.2f} | - | - |")


def main() -> int:
    """Run the table."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--spec', default='4x4')
    ap.add_argument('--seconds', type=float, default=20.0, help='real-time run length')
    ap.add_argument('--lockstep-cycles', type=int, default=30)
    ap.add_argument('--oil-temp', type=float, default=-3.0)
    ap.add_argument('--rpm', type=float, default=1000.0)
    ap.add_argument('--controller', default='improved')
    ap.add_argument('--scaling', default='1x1,2x2,4x2,4x4,6x4',
                    help='engines of the CPU-per-sample table (empty: none)')
    ap.add_argument('--scaling-seconds', type=float, default=10.0)
    ap.add_argument('--cable-pairs', type=int, default=3,
                    help='real-time bench runs with and without the cable, alternating')
    ap.add_argument('--cable-seconds', type=float, default=20.0)
    ap.add_argument('--skip-runs', action='store_true',
                    help='leave out the main table (offline, lockstep, real time, floor)')
    args = ap.parse_args()
    domain = 1 + os.getpid() % 100
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    common = ['--engine', args.spec, '--oil-temp', str(args.oil_temp), '--rpm', str(args.rpm),
              '--controller', args.controller, '--domain-id', str(domain)]
    rt_cycles = max(3, int(args.seconds * args.rpm / 120.0))
    print(f'# engine {args.spec} on the node graph; {args.oil_temp:g} degC, {args.rpm:g} rpm, '
          f'controller {args.controller}; lockstep {args.lockstep_cycles} cycles, real time '
          f'{rt_cycles} cycles (~{args.seconds:g} s); ROS_DOMAIN_ID={domain}; '
          f'{os.cpu_count()} cores')
    with tempfile.TemporaryDirectory() as d:
        rep = os.path.join(d, 'r.json')
        if not args.skip_runs:
            runs_table(args, common, rt_cycles, domain, rep)
        if args.cable_pairs:
            cable_pairs(args, domain)
        specs = [x for x in args.scaling.split(',') if x]
        if specs:
            print('\n| engine | valves | real time `one`: CPU ms per sample | per valve us | '
                  'skipped |')
            print('|---|---|---|---|---|')
            n_cycles = max(3, int(args.scaling_seconds * args.rpm / 120.0))
            for spec in specs:
                argv = ['--engine', spec] + common[2:] + ['--mode', 'realtime', '--groups',
                                                          'one', '--cycles', str(n_cycles)]
                r, wall, cpu = run(argv, rep)
                g = r['graph']
                n = r['engine']['valves']
                per = cpu / g['samples'] * 1e3
                skipped = g['skipped_samples']
                print(f'| {spec} | {n} | {per:.3f} | {per / n * 1e3:.0f} | {skipped} |',
                      flush=True)
    print('\nCPU per sample: every process of the run (ceva-bench and its engine process), '
          'start-up included, over the samples run.')
    return 0


if __name__ == '__main__':
    sys.exit(main())
