"""``ceva-bench experiment NAME --out DIR``: the paper's experiments on the offline bench."""

import os
import sys
import time

#: The experiments (``ceva_ros.experiments.PLANS``) and fig14's controllers
#: (``SWEEP_CONTROLLERS``), named here so that building the command line does not import
#: them (matplotlib and the experiments take about half a second; ``test_cli_errors`` checks
#: that both lists match).
NAMES = ('fig3', 'snubber', 'fig7', 'fig9', 'fig13', 'fig14', 'timing-sweep', 'cold-start',
         'faults', 'engine')
CONTROLLERS = ('open-loop', 'paper-sensorless', 'paper-identified', 'improved',
               'paper-sensorless-literal', 'paper-identified-literal')
_LAZY = ('default_workers', 'engine_table', 'EXPERIMENTS', 'faults_table', 'run_experiment',
         'run_experiments', 'stderr_progress', 'SWEEP_CONTROLLERS', 'sweep_table')


def __getattr__(name):
    """Import ``ceva_ros.experiments``'s functions on first use (PEP 562)."""
    if name in _LAZY:
        from ceva_ros import experiments
        value = getattr(experiments, name)
        globals()[name] = value
        return value
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('experiment', help='run a paper experiment (figures 3, 7, 9, 13, 14, '
                                          'snubber, timing sweep, cold start, faults, '
                                          'engine)',
                       description='Run one experiment of docs/results.md on the offline bench '
                                   'and write DIR/NAME.png and DIR/NAME.json.')
    p.add_argument('name', choices=NAMES + ('all',), help='experiment, or all')
    p.add_argument('--out', metavar='DIR', default='out/experiments',
                   help='output directory (default: out/experiments)')
    p.add_argument('--fast', action='store_true', help='short runs (smoke test)')
    p.add_argument('--controller', default=None, choices=CONTROLLERS,
                   help='fig14 only: controller (default paper-sensorless; e.g. '
                        'paper-identified, paper-sensorless-literal, improved)')
    p.add_argument('--workers', type=int, default=None, metavar='N',
                   help='processes for the independent runs (default: every core, '
                        f'{_cores()} here; 1 = serial in this process)')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(func=run)


def run(args) -> int:
    """Run the experiment(s), report the files written."""
    from ceva_ros import checks
    prog = 'ceva-bench experiment'
    try:
        if args.controller and args.name not in ('fig14', 'all'):
            raise checks.UsageError(f'--controller {args.controller}: applies to fig14 only, '
                                    f'not to {args.name}')
        checks.output_dir('--out', args.out)
        checks.number('--workers', args.workers, low=1)
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    api = sys.modules[__name__]  # (its functions: imported now, or a test's stand-ins)
    names = NAMES if args.name == 'all' else (args.name,)
    progress = None if args.quiet else api.stderr_progress
    options = {'fig14': {'controller': args.controller}} if args.controller else {}
    workers = args.workers if args.workers is not None else api.default_workers()
    t0 = time.perf_counter()
    if progress:
        print(f'experiment {args.name}: {workers} worker(s)', file=sys.stderr, flush=True)
    try:
        if len(names) == 1:
            data = {names[0]: api.run_experiment(names[0], args.out, fast=args.fast,
                                                 progress=progress, workers=workers,
                                                 **options.get(names[0], {}))}
        else:
            data = api.run_experiments(names, args.out, fast=args.fast, progress=progress,
                                       workers=workers, options=options)
    except OSError as exc:
        print(f'{prog}: error: --out {args.out}: cannot write: '
              f'{exc.strerror or exc}', file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    if 'timing-sweep' in data:
        print(api.sweep_table(data['timing-sweep']['rows']))
    if 'faults' in data:
        print(api.faults_table(data['faults']['rows']))
    if 'engine' in data:
        print(api.engine_table(data['engine']))
    for name in names:
        print(f'wrote {args.out}/{name}.png and {name}.json')
    print(f'experiment {args.name}: wall time {wall:.1f} s with {workers} worker(s)')
    return 0
