"""``ceva-bench run``: start the whole node graph, run a scenario, stop it, write the report."""

import json
import math
import os
import sys

from ceva_ros.core.bench import Scenario
from ceva_ros.core.controller import MODES


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser(
        'run', help='run the node graph on a scenario and write a JSON report',
        description='Starts the six bench nodes in the process groups of --groups (all in this '
                    'process by default), leaves out the --external ones, runs the cycles in '
                    'real time or in lockstep, stops every process and writes '
                    '{"scenario", "cycles", "summary", "timing"}.')
    p.add_argument('--oil-temp', type=float, default=40.0, metavar='C',
                   help='oil temperature in degC (start of the ramp with --ramp-to)')
    p.add_argument('--ramp-to', type=float, default=None, metavar='C',
                   help='cold start: the oil warms linearly to this temperature')
    p.add_argument('--ramp-s', type=float, default=3.0, metavar='S',
                   help='duration of the warm-up ramp (default 3 s)')
    p.add_argument('--rpm', type=float, default=1000.0)
    p.add_argument('--cycles', type=int, default=20)
    p.add_argument('--controller', choices=MODES, default='paper-sensorless')
    p.add_argument('--mode', choices=('realtime', 'lockstep', 'offline'), default='lockstep',
                   help='lockstep (the node graph in simulated time, default), realtime (the '
                        'node graph at 1 kHz) or offline (the same blocks in one loop without '
                        'ROS: the cycles a lockstep run gives, in seconds)')
    p.add_argument('--groups', default='one', metavar='LAYOUT',
                   help='how the six nodes are grouped into processes: one (all in this '
                        'process, default), bench (emulated hardware | MicroAutoBox side), each '
                        '(one process per node), or groups separated by ":" of nodes separated '
                        'by "," (e.g. plant_emulator,open_detector,close_detector:'
                        'damping_identifier,timing_controller,ecu_timing_generator)')
    p.add_argument('--external', action='append', default=[], metavar='NODE',
                   help='leave NODE out and expect its topics from another process (your own '
                        'node; repeatable)')
    p.add_argument('--node', action='append', default=[], metavar='NODE=SPEC',
                   help="run a block class of yours in NODE's place, inside the bench's own "
                        'process group: SPEC is path/file.py:Class, package.module:Class or '
                        'an entry point of ceva_ros.blocks (docs/your-controller.md; '
                        'repeatable)')
    p.add_argument('-p', '--param', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='a node parameter (YAML value; *.PARAM: every node; repeatable)')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE.yaml',
                   help='node parameters in the ROS 2 params-file format (sections /** or '
                        'NODE with ros__parameters; repeatable; -p and --node win)')
    p.add_argument('--faults', metavar='FILE.yaml',
                   help='inject the faults of this scenario file (fault, start_s, duration_s, '
                        'target, parameters; docs/faults.md); every node applies what concerns '
                        'it, a crash kills and restarts a process (real time)')
    p.add_argument('--namespace', default='/ceva', help='namespace of the valve (default /ceva)')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID, else one from the '
                        'process id)')
    p.add_argument('--settle', type=int, default=None,
                   help='cycles left out of the summary (default: a third of them)')
    p.add_argument('--record', metavar='DIR', help='record every topic into a rosbag2 bag')
    p.add_argument('--report', metavar='FILE', help='write the JSON report here')
    p.add_argument('--live', type=int, default=None, metavar='PORT',
                   help='serve the run live to Foxglove on ws://127.0.0.1:PORT (needs '
                        "foxglove-sdk; from the run's own records, no DDS reader added; "
                        'config/foxglove-layout.json; docs/live.md)')
    p.add_argument('--live-hold', type=float, default=0.0, metavar='S',
                   help='with --live: keep serving S seconds after the run (default 0)')
    p.add_argument('--live-every', type=int, default=1, metavar='N',
                   help='with --live: every N-th sample of the lift signals (default 1: every '
                        'sample; K, b_hat and events always in full)')
    e = p.add_argument_group('engine', 'a whole camless engine (docs/engine.md)')
    e.add_argument('--engine', metavar='CxV',
                   help='run an engine of C cylinders x V valves (4x4, 6x4, 1x1: the one-valve '
                        'bench) instead of one valve: offline, or on the node graph (--groups '
                        'one or bench) in lockstep or real time')
    e.add_argument('--engine-config', metavar='FILE.yaml',
                   help='firing order, timing per valve type, spread and rail gradient '
                        '(default: the values of config/engine.yaml)')
    e.add_argument('--deactivate', action='append', default=[], metavar='CYL@S',
                   help='switch cylinder CYL off at S seconds: its valves stay seated from '
                        'their next cycle on (repeatable)')
    e.add_argument('--activate', action='append', default=[], metavar='CYL@S',
                   help='fire cylinder CYL again from S seconds on (repeatable)')
    e.add_argument('--fault-valve', metavar='VALVE',
                   help='with --faults: inject them into this valve only (e.g. cyl2_intake1); '
                        'every valve runs its monitors')
    e.add_argument('--timing', action='append', default=[], metavar='TARGET=OPEN:CLOSE@S',
                   help='from S seconds on, open and close the valves of TARGET (intake, '
                        'exhaust or a valve name, e.g. cyl2_intake1) at these crank degrees '
                        'after their firing TDC (repeatable)')
    e.add_argument('--workers', type=int, default=None, metavar='N',
                   help="processes the engine's valves run on, a share each (default: every "
                        'core; 1: serial in this process); the results are the same')
    p.set_defaults(func=run)


def _fmt(x, nd=2):
    if isinstance(x, float):
        return 'nan' if math.isnan(x) else f'{x:.{nd}f}'
    return str(x)


def print_report(report, out=None) -> None:
    """Print the per-cycle table, the summary and the timing table."""
    out = out if out is not None else sys.stdout
    print('cycle  oil C  open err ms  close err ms  open el ms  close el ms  K   b_hat  '
          'land m/s', file=out)
    for c in report['cycles']:
        print(f'{c["cycle"]:5d} {c["oil_temp_c"]:6.1f} {_fmt(c["opening_error_ms"]):>12} '
              f'{_fmt(c["closing_error_ms"]):>13} {_fmt(c["opening_elapsed_ms"]):>11} '
              f'{_fmt(c["closing_elapsed_ms"]):>12} {c["K"]:2d} {_fmt(c["b_hat"], 1):>7} '
              f'{_fmt(c["landing_velocity_mps"], 3):>9}', file=out)
    s = report['summary']
    print('\nsummary (settled cycles):', file=out)
    for key in ('settled_cycles', 'opening_error_ms_mean', 'opening_error_ms_max',
                'closing_error_ms_mean', 'closing_error_ms_max', 'final_K', 'final_b_hat',
                'landing_velocity_mps_max', 'samples', 'wall_s', 'samples_per_s',
                'skipped_samples', 'late_samples'):
        if key in s:
            print(f'  {key:26s} {_fmt(s[key], 3)}', file=out)
    if report['timing']:
        print('\nnode timing (from /diagnostics):', file=out)
        print(f'  {"node":34s} {"rate Hz":>8} {"late ticks":>10} {"skipped":>8} '
              f'{"late in":>8} {"p99 ms":>7}', file=out)
        for name, t in report['timing'].items():
            print(f'  {name:34s} {t["rate_hz"]:8.1f} {t["late_ticks"]:10d} '
                  f'{t.get("skipped_samples", 0):8d} {t.get("late_samples", 0):8d} '
                  f'{t["period_dev_p99_ms"]:7.3f}', file=out)


def _write_report(report, path) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w') as f:
        json.dump(report, f, indent=2, default=float)
    print(f'wrote {path}', file=sys.stderr)


def user_params(args):
    """
    Return node -> parameter values of ``--params-file``, ``-p`` and ``--node`` (in that order).

    Raises :class:`ceva_ros.nodes.paramcheck.ParamsRefused` naming what is wrong.
    """
    from ceva_ros.nodes import paramcheck
    layers = [paramcheck.load_params_file(path) for path in args.params_file]
    given: dict = {}
    for text in args.param:
        node, name, value = paramcheck.parse_assignment(text)
        given.setdefault(node, {})[name] = value
    plugins: dict = {}
    for text in args.node:
        node, spec = paramcheck.parse_node_option(text)
        plugins[node] = {'block_class': spec}
    return paramcheck.merge(*layers, given, plugins)


def _offline(args, sc, settle, params) -> int:
    """``--mode offline``: the blocks in one loop, no ROS; the report a lockstep run writes."""
    import time
    from ceva_ros.core.bench import Bench
    from ceva_ros.harness.report import offline_report
    faults = None
    if args.faults:
        from ceva_ros.core.faults import load_faults
        try:
            faults = load_faults(args.faults)
        except (ValueError, OSError) as exc:
            print(f'ceva-bench run: --faults {args.faults}: {exc}', file=sys.stderr)
            return 2
    from ceva_ros.core.plugins import load_block_class
    steps = {node: load_block_class(vals['block_class'], node)
             for node, vals in params.items() if vals.get('block_class')}
    values = {node: {k: v for k, v in vals.items() if k != 'block_class'}
              for node, vals in params.items() if node != '*'}  # ('*': group parameters)
    print(f'ceva-bench run: offline (no ROS), {sc.cycles} cycles', file=sys.stderr)
    # (its reference and plant kernels: not the run)
    bench = Bench(sc, faults=faults, steps=steps, params=values)
    t0 = time.monotonic()
    bench.run(lambda done, total: print(f'  {done}/{total} samples', file=sys.stderr))
    report = offline_report(bench, settle, time.monotonic() - t0)
    print_report(report)
    if args.report:
        _write_report(report, args.report)
    return 0


def _engine(args, sc, settle, domain=None) -> int:
    """``--engine CxV``: every valve of the engine (offline or on the graph); ``valves``."""
    import time
    from ceva_ros.core.engine import EngineConfig, EngineError, EngineLayout
    from ceva_ros.core.engine_bench import EngineBench, parse_change
    try:
        layout = EngineLayout.parse(args.engine)
        config = EngineConfig.load(args.engine_config) if args.engine_config else EngineConfig()
        changes = [parse_change(kind, text) for kind, texts in (
            ('deactivate', args.deactivate), ('activate', args.activate),
            ('timing', args.timing)) for text in texts]
        faults = None
        if args.faults:
            from ceva_ros.core.faults import load_faults
            try:
                faults = {args.fault_valve: load_faults(args.faults)}
            except (ValueError, OSError) as exc:
                print(f'ceva-bench run: --faults {args.faults}: {exc}', file=sys.stderr)
                return 2
        bench = EngineBench(sc, layout, config, changes, faults=faults)
    except EngineError as exc:
        print(f'ceva-bench run: {exc}', file=sys.stderr)
        return 2
    n = len(bench.valves)
    if args.mode != 'offline':
        return _engine_graph(args, sc, settle, domain, bench)
    from ceva_ros.experiments.parallel import default_workers
    workers = min(n, args.workers if args.workers is not None else default_workers())
    print(f'ceva-bench run: engine {layout.spec} offline (no ROS), {n} valves, '
          f'{sc.cycles} engine cycles, on {workers} process(es)', file=sys.stderr)
    t0 = time.monotonic()
    last = [0.0]

    def progress(done, total):
        now = time.monotonic()
        if now - last[0] >= 1.0 or done == total:
            last[0] = now
            print(f'  {done}/{total} valve samples', file=sys.stderr)
    try:
        bench.run(progress, workers=workers)
    except EngineError as exc:  # (a change refused at its time)
        print(f'ceva-bench run: {exc}', file=sys.stderr)
        return 2
    wall = time.monotonic() - t0
    report = bench.report(settle)
    samples = bench.total_samples()
    report['engine']['summary'].update(
        samples=samples, wall_s=wall, samples_per_s=samples / wall if wall > 0 else math.nan,
        valve_samples_per_s=samples * n / wall if wall > 0 else math.nan, workers=workers)
    print_engine_report(report)
    if args.report:
        _write_report(report, args.report)
    return 0


def _engine_graph(args, sc, settle, domain, bench) -> int:
    """``--engine CxV --mode lockstep|realtime``: the engine nodes, ``--groups one|bench``."""
    from ceva_ros.harness.engine import ENGINE_LAYOUTS, run_engine_graph
    changes = '; '.join(f'{kind} {text}' for kind, texts in (
        ('deactivate', args.deactivate), ('activate', args.activate),
        ('timing', args.timing)) for text in texts)
    ramp = sc.ramp_to_c is not None
    values = {'engine': bench.layout.spec,
              'engine_config': os.path.abspath(args.engine_config) if args.engine_config
              else '',
              'oil_temp_c': sc.oil_temp_c, 'oil_ramp_to_c': sc.ramp_to_c if ramp else 0.0,
              'oil_ramp_s': sc.ramp_s if ramp else 0.0, 'rpm': sc.rpm, 'cycles': sc.cycles,
              'controller': sc.controller, 'changes': changes}
    if domain is None:
        domain = 1 + os.getpid() % 100
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    procs = ' | '.join(','.join(sides) for _, sides in ENGINE_LAYOUTS[args.groups])
    print(f'ceva-bench run: engine {bench.layout.spec} on the node graph, {args.mode}, '
          f'{len(bench.valves)} valves, processes: {procs}, ROS_DOMAIN_ID={domain}, discovery '
          f'{os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}', file=sys.stderr)

    def progress(done, total):
        print(f'  {done}/{total} samples', file=sys.stderr)
    try:
        report = run_engine_graph(values, args.mode, args.groups, domain_id=domain,
                                  settle=settle, progress=progress,
                                  log=lambda t: print(t, file=sys.stderr), record=args.record,
                                  namespace=args.namespace)
    except (RuntimeError, ValueError) as exc:
        print(f'ceva-bench run: {exc}', file=sys.stderr)
        return 1
    if args.record:
        bag = report['bag']
        print(f"recorded {args.record}: {bag['messages']} messages on {bag['topics']} topics",
              file=sys.stderr)
    print_engine_report(report)
    g = report['graph']
    print(f"graph: {g['mode']}, {g['groups']}, {g['samples']} samples in {g['wall_s']:.1f} s "
          f"({g['samples_per_s']:.0f} samples/s), {g['skipped_samples']} skipped, "
          f"{g['late_samples']} cross-process samples late", file=sys.stderr)
    if args.mode == 'realtime' and (g['skipped_samples'] or g['late_samples']):
        print(f"note: {g['skipped_samples']} sample(s) skipped and {g['late_samples']} "
              'cross-process sample(s) late (graph.sides): the graph did not hold 1 kHz on '
              'this machine, so the per-cycle results may differ from lockstep'
              + ('; --groups one runs both sides on one sample clock' if args.groups != 'one'
                 else ''), file=sys.stderr)
    if args.report:
        _write_report(report, args.report)
    return 0


def print_engine_report(report, out=None) -> None:
    """Print one line per valve (its settled errors, K, b_hat, energy) and the engine's."""
    out = out if out is not None else sys.stdout
    print('valve              cyl  phase  open..close deg  cycles  open err max ms  '
          'close err max ms  K   b_hat  energy J', file=out)
    for name, v in report['valves'].items():
        s = v['summary']
        rows = v['cycles']
        energy = sum(r['energy_j'] for r in rows) / len(rows) if rows else math.nan
        print(f'{name:18s} {v["cylinder"]:3d} {v["phase_deg"]:6.0f} '
              f'{v["open_deg"]:7.0f}..{v["close_deg"]:<7.0f} {len(rows):6d} '
              f'{_fmt(s.get("opening_error_ms_max", math.nan)):>16} '
              f'{_fmt(s.get("closing_error_ms_max", math.nan)):>17} '
              f'{s.get("final_K", 0):2d} {_fmt(s.get("final_b_hat", math.nan), 1):>7} '
              f'{_fmt(energy, 2):>9}', file=out)
    raised = report['engine'].get('valves_with_monitor_events')
    if raised is not None:
        print(f'\nmonitors raised faults on: {", ".join(raised) or "no valve"}', file=out)
    e = report['engine']['summary']
    print('\nengine summary (settled cycles):', file=out)
    for key in ('opening_error_ms_max', 'closing_error_ms_max', 'events_missing',
                'energy_per_engine_cycle_j', 'hydraulic_power_w', 'samples', 'wall_s',
                'samples_per_s', 'valve_samples_per_s'):
        if key in e:
            print(f'  {key:26s} {_fmt(e[key], 3)}', file=out)


def _start_live(args):
    """``--live PORT``: start the Foxglove server now, before anything; an exit status if not."""
    from ceva_ros.harness import live as _live
    where = f'ceva-bench run: --live {args.live}'
    problem = None
    if not 1 <= args.live <= 65535:
        problem = 'not a port (1-65535)'
    elif args.live_hold < 0 or not math.isfinite(args.live_hold):
        problem = f'--live-hold {args.live_hold:g}: must be 0 or more seconds'
    elif args.live_every < 1:
        problem = f'--live-every {args.live_every}: must be 1 or more'
    else:
        problem = _live.available()
    if problem is None:
        try:
            view = _live.LiveView(args.live, args.namespace, args.live_every)
        except RuntimeError as exc:
            text = str(exc)
            problem = (f'port in use on {_live.HOST} (choose another port)'
                       if 'in use' in text else text)
    if problem is not None:
        print(f'{where}: {problem}', file=sys.stderr)
        return 2
    print(f'ceva-bench run: live on {view.url} (Foxglove: Open connection, Foxglove '
          'WebSocket; layout config/foxglove-layout.json)', file=sys.stderr)
    return view


def _stop_live(view, hold_s: float) -> None:
    """Keep the live view up ``hold_s`` seconds more (Ctrl-C ends it), then stop it."""
    if view is None:
        return
    import time
    try:
        if hold_s > 0:
            print(f'ceva-bench run: serving {view.url} {hold_s:g} s more (Ctrl-C ends it)',
                  file=sys.stderr)
            time.sleep(hold_s)
    except KeyboardInterrupt:
        pass
    finally:
        view.close()


def run(args) -> int:
    """Run the scenario on the node graph."""
    from ceva_ros import checks
    try:
        sc = Scenario(oil_temp_c=args.oil_temp, rpm=args.rpm, cycles=args.cycles,
                      controller=args.controller, ramp_to_c=args.ramp_to,
                      ramp_s=args.ramp_s if args.ramp_to is not None else 0.0)
    except ValueError as exc:
        print(f'ceva-bench run: {exc}', file=sys.stderr)
        return 2
    try:  # names, numbers and output paths, before anything starts
        domain = checks.run_arguments(args)
        engine_only = [opt for opt, given in (
            ('--engine-config', args.engine_config), ('--deactivate', args.deactivate),
            ('--activate', args.activate), ('--timing', args.timing),
            ('--fault-valve', args.fault_valve),
            ('--workers', args.workers is not None)) if given]
        if args.engine is None and engine_only:
            raise checks.UsageError(f'{engine_only[0]}: needs --engine CxV')
        if args.engine is not None:
            if args.mode != 'offline':
                if args.groups not in ('one', 'bench'):
                    raise checks.UsageError(f'--groups {args.groups}: with --engine, one (both '
                                            'sides in one process) or bench (two)')
                for opt, given in (('--faults', args.faults),
                                   ('--external', args.external),
                                   ('--live', args.live is not None),
                                   ('--workers', args.workers is not None)):
                    if given:
                        raise checks.UsageError(f'{opt}: not with --engine on the node graph '
                                                '(docs/engine.md; --mode offline for --faults '
                                                'and --workers)')
            for opt, given in (('--node', args.node), ('-p', args.param),
                               ('--params-file', args.params_file)):
                if given:
                    raise checks.UsageError(f'{opt}: not with --engine (docs/engine.md)')
            checks.number('--workers', args.workers, low=1)
            if bool(args.faults) != bool(args.fault_valve):
                raise checks.UsageError('--faults and --fault-valve: with --engine, give both '
                                        '(the faults go into that valve only)')
        if args.mode == 'offline':
            for opt, given in (('--record', args.record), ('--external', args.external),
                               ('--live', args.live is not None)):
                if given:
                    raise checks.UsageError(f'{opt}: an offline run has no ROS topics (use '
                                            '--mode lockstep)')
    except checks.ArgumentRefused as exc:
        return checks.refuse('ceva-bench run', exc)
    settle = args.settle if args.settle is not None else args.cycles // 3
    from ceva_ros.nodes import paramcheck
    from ceva_ros.nodes.registry import parse_layout
    try:
        layout = parse_layout(args.groups, args.external)
    except ValueError as exc:
        print(f'ceva-bench run: --groups {args.groups}: {exc}', file=sys.stderr)
        return 2
    try:  # the node parameters against the nodes' specs, before anything starts
        params = user_params(args)
        bench_nodes = [n for g in layout for n in g]
        external = [n for n in args.external if n in params and n != '*']
        if external:
            raise paramcheck.ParamsRefused(
                f'parameters for {external[0]}: it is --external (its own process takes its '
                'parameters)')
        params = paramcheck.merge(params, paramcheck.check(params, bench_nodes))
        # the scenario's values too (the ECU's reference times are the run's own: the
        # graph computes them and checks them again)
        from types import SimpleNamespace
        from ceva_ros.core.wiring import scenario_parameters
        ref = SimpleNamespace(opening_elapsed_s=7e-3, closing_elapsed_s=6e-3)
        paramcheck.check(paramcheck.merge(scenario_parameters(sc, ref), params), bench_nodes)
    except ValueError as exc:
        return checks.refuse('ceva-bench run', checks.UsageError(str(exc)))
    if args.engine is not None:
        return _engine(args, sc, settle, domain)
    if args.mode == 'offline':
        try:
            return _offline(args, sc, settle, params)
        except ValueError as exc:  # (a scenario value out of its node's range)
            return checks.refuse('ceva-bench run', checks.UsageError(str(exc)))
    if domain is None:
        domain = 1 + os.getpid() % 100
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    groups = args.groups
    if args.faults:
        from ceva_ros.core.faults import load_faults
        try:
            load_faults(args.faults)
        except (ValueError, OSError) as exc:
            print(f'ceva-bench run: --faults {args.faults}: {exc}', file=sys.stderr)
            return 2
    live = None
    if args.live is not None:
        live = _start_live(args)
        if isinstance(live, int):
            return live
    procs = ' | '.join(','.join(g) for g in layout)
    ext = f', external: {", ".join(args.external)}' if args.external else ''
    print(f'ceva-bench run: {args.mode}, processes: {procs}{ext}, '
          f'ROS_DOMAIN_ID={domain}, discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}',
          file=sys.stderr)
    from ceva_ros import harness
    if live is not None:
        params = paramcheck.merge(params, {'*': live.group_params()})

    def progress(done, total):
        print(f'  {done}/{total} samples', file=sys.stderr)
    try:
        report = harness.run_graph(
            sc, args.mode, groups, record=args.record, external=dict.fromkeys(args.external),
            faults_file=args.faults, discovery_timeout_s=120.0 if args.external else 30.0,
            namespace=args.namespace, domain_id=domain, settle=settle, progress=progress,
            log=lambda t: print(t, file=sys.stderr), live=live,
            params=params, yield_cpu=True)
    except paramcheck.ParamsRefused as exc:  # (the scenario's values: before any start)
        _stop_live(live, 0.0)
        return checks.refuse('ceva-bench run', checks.UsageError(str(exc)))
    except (RuntimeError, TimeoutError, ValueError) as exc:
        print(f'ceva-bench run: {exc}', file=sys.stderr)
        _stop_live(live, 0.0)
        return 1
    _stop_live(live, args.live_hold)
    bag = report.get('bag', {})
    record_problem = bag.get('error')
    if args.record and record_problem is None:
        print(f'recorded {args.record}: {bag.get("messages", 0)} messages on '
              f'{bag.get("topics", 0)} topics', file=sys.stderr)
    print_report(report)
    if args.mode == 'realtime':
        s = report['summary']
        missing = max(s.get('missing_samples', {}).values(), default=0)
        late = s.get('late_samples', 0)
        if missing or late:
            hint = ('' if len(layout) == 1 else
                    '; --groups one runs every node on one 1 kHz sample clock, which holds '
                    '1 kHz where one process per node does not (docs/benchmarks.md)')
            print(f'note: {missing} sample(s) skipped and {late} cross-process sample(s) late '
                  '(see summary.late_samples_by_input): the graph did not hold 1 kHz on this '
                  f'machine, so the per-cycle results may differ from lockstep{hint}',
                  file=sys.stderr)
    if args.report:
        _write_report(report, args.report)
    if record_problem is not None:
        print(f'ceva-bench run: --record {args.record}: {record_problem}', file=sys.stderr)
        return 1
    lost = {key: n for key, n in report['summary'].get('missing_samples', {}).items() if n}
    if args.mode == 'lockstep' and lost:
        print('ceva-bench run: error: lockstep lost samples on '
              + ', '.join(f'{key} ({n})' for key, n in sorted(lost.items()))
              + ': a lockstep run delivers every sample, so this run is no result',
              file=sys.stderr)
        return 1
    return 0
