"""
The engine on the node graph: its two sides as processes, released on one sample, reported.

:func:`run_engine_graph` runs an engine (docs/engine.md) as the engine nodes of
:mod:`ceva_ros.nodes.engine`: layout ``bench`` starts ``engine_hardware`` and
``engine_controller`` as two processes (the paper's split), ``one`` both in one process. The
processes start held (``start_at_s`` -1) and are released on one sample through their
parameter services; each records what its blocks gave, per valve and sample, in its own
process (``record_dir``), and the report is the offline engine's report
(:meth:`ceva_ros.core.engine_bench.EngineBench.report`) of the joined records
(:func:`ceva_ros.core.engine_sides.merge_rows`), with a ``graph`` section: the time mode, the
layout, the samples, the wall time, and per side the samples skipped, the late cross-process
samples and the refused messages. In lockstep the cycles are the offline engine's, exactly.
Nothing of this adds a DDS reader to the graph: the harness's own node only calls the
parameter services at the start.
"""

import os
import pickle
import sys
import tempfile
import time
from typing import Any, Callable, Dict, Optional

from ceva_ros.core.engine_sides import merge_rows, SIDES
from ceva_ros.core.topology import layout_text

#: The engine's layouts: processes, each the engine nodes it runs (module argument).
ENGINE_LAYOUTS = {
    'one': (('engine', tuple(SIDES)),),
    'bench': (('hardware', ('engine_hardware',)), ('controller', ('engine_controller',))),
}

#: Seconds a run may take beyond its samples' time (real time) or in all (lockstep: at least).
START_TIMEOUT_S = 120.0


def run_engine_graph(values: Dict[str, Any], mode: str = 'lockstep', groups: str = 'bench',
                     domain_id: Optional[int] = None, settle: int = 0,
                     progress: Optional[Callable[[int, int], None]] = None,
                     log: Optional[Callable[[str], None]] = None,
                     timeout_s: Optional[float] = None,
                     record: Optional[str] = None, namespace: str = '/ceva') -> Dict[str, Any]:
    """
    Run the engine of the engine nodes' parameter ``values`` on the graph; return its report.

    ``mode``: ``lockstep`` or ``realtime``; ``groups``: a key of :data:`ENGINE_LAYOUTS`;
    ``namespace``: where the engine nodes and their topics are (``/ceva/engine/laser/lift``).
    ``record``: a bag directory (must not exist) for the run's rosbag2 MCAP bag, written after
    the run from the groups' sample logs (:mod:`ceva_ros.recording.runbag`: every engine
    signal, one message per sample for every valve; log times are the stamps). Raises
    RuntimeError naming a process that died or a run that did not end in time.
    """
    from ceva_ros.harness.launch import fqn, Processes
    from ceva_ros.nodes.engine import build_engine
    if groups not in ENGINE_LAYOUTS:
        raise ValueError(f'groups={groups!r} not allowed with an engine: one of '
                         f'{", ".join(ENGINE_LAYOUTS)}')
    if mode not in ('lockstep', 'realtime'):
        raise ValueError(f'mode={mode!r} not allowed: lockstep or realtime')
    log = log or (lambda text: None)
    engine = build_engine(values)
    samples = engine.total_samples()
    ts = engine.Ts
    procs = Processes(domain_id, log)
    records = tempfile.mkdtemp(prefix='ceva-engine-')
    if record is not None:
        from ceva_ros.recording.bagio import prepare_output
        prepare_output(record)  # (refused before anything starts: it exists, say)
    run_values = dict(values, samples=samples, lockstep=mode == 'lockstep', record_dir=records,
                      start_at_s=-1.0)
    if record is not None:
        run_values['sample_log_dir'] = records
    if len(ENGINE_LAYOUTS[groups]) > 1:  # (the hardware's three wires: one message a sample)
        run_values.setdefault('cable_layout', layout_text(
            sides for _, sides in ENGINE_LAYOUTS[groups]))
    nodes = [n for _, sides in ENGINE_LAYOUTS[groups] for n in sides]
    run_yaml = procs.write_params(namespace, {n: run_values for n in nodes})
    wall0 = time.monotonic()
    close = None
    try:
        for arg, sides in ENGINE_LAYOUTS[groups]:
            cmd = [sys.executable, '-m', 'ceva_ros.nodes.engine']
            if arg != 'engine':
                cmd.append(arg)
            cmd += ['--ros-args', '--params-file', run_yaml, '-r', f'__ns:={namespace}']
            procs.start(','.join(sides), cmd, f'engine process {",".join(sides)}',
                        env={'CEVA_DUPLICATE_CHECK_S': '0'})
        close = _release(procs, [fqn(namespace, n) for n in nodes], domain_id, mode, log)
        started = time.monotonic()
        limit = timeout_s if timeout_s is not None else \
            START_TIMEOUT_S + (samples * ts * (1.0 if mode == 'realtime' else 20.0))
        files = [os.path.join(records, f'{n}.rows.pickle') for n in nodes]
        last = -1.0
        while not all(os.path.exists(f) for f in files):
            dead = procs.dead()
            if dead:
                raise RuntimeError('; '.join(dead))
            if time.monotonic() - started > limit:
                raise RuntimeError(f'the engine run did not end within {limit:g} s')
            if progress is not None and time.monotonic() - last >= 1.0:
                last = time.monotonic()
                progress(min(_progress(records, nodes), samples), samples)
            time.sleep(0.05)
        wall = time.monotonic() - started
        procs.stop()
        docs = {}
        for n, f in zip(nodes, files):
            with open(f, 'rb') as fh:
                docs[n] = pickle.load(fh)
        bag = None
        if record is not None:
            bag = _write_bag(record, records, engine, namespace)
    finally:
        procs.stop()
        if close is not None:
            close()
        for name in os.listdir(records):
            os.unlink(os.path.join(records, name))
        os.rmdir(records)
    if progress is not None:
        progress(samples, samples)
    report_engine = build_engine(values)
    held = merge_rows(report_engine, docs['engine_hardware']['rows'],
                      docs['engine_controller']['rows'])
    report_engine.applied = docs['engine_controller']['applied']
    report = report_engine.report(settle)
    n_valves = len(report_engine.valves)
    report['graph'] = {
        'mode': mode, 'groups': groups,
        'processes': [','.join(s) for _, s in ENGINE_LAYOUTS[groups]],
        'samples': samples, 'wall_s': wall, 'start_s': started - wall0,
        'samples_per_s': samples / wall if wall > 0 else 0.0,
        'valve_samples_per_s': samples * n_valves / wall if wall > 0 else 0.0,
        'held_samples': held,
        'sides': {n: {k: docs[n][k] for k in ('ticks', 'skipped_samples', 'late_ticks',
                                              'late_samples', 'held_age_max', 'refused')}
                  for n in nodes},
    }
    if bag is not None:
        report['bag'] = bag
    report['graph']['skipped_samples'] = max(d['skipped_samples'] for d in docs.values())
    report['graph']['late_samples'] = sum(sum(d['late_samples'].values())
                                          for d in docs.values())
    return report


def _write_bag(path: str, records: str, engine, namespace: str) -> Dict[str, Any]:
    """Write the run's bag at ``path`` from the sample logs in ``records``; say what it holds."""
    from ceva_ros.recording.runbag import write_run_bag
    from ceva_ros.ros import topics
    from ceva_ros.ros.samplelog import LogReader
    logs = LogReader(records)
    logs.update()
    topics.engine_topics([v.name for v in engine.valves])
    counts = write_run_bag(path, logs, namespace)
    return {'path': path, 'topics': len(counts), 'messages': sum(counts.values()),
            'by_topic': counts}


def _progress(record: str, nodes) -> int:
    """Return the samples the slowest node has run (its progress file), 0 before any."""
    done = []
    for n in nodes:
        try:
            with open(os.path.join(record, f'{n}.progress')) as f:
                done.append(int(f.read().strip() or 0))
        except (OSError, ValueError):
            done.append(0)
    return min(done) if done else 0


def _release(procs, targets, domain_id, mode: str, log) -> Callable[[], None]:
    """
    Start the held engine nodes on one sample (their ``start_at_s``), once all are up.

    Returns the function that ends the harness's own node: called after the run, so that its
    leaving the graph is not an event the nodes' sample loops serve while they run.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from ceva_ros.harness.launch import release
    from ceva_ros.ros.environment import apply_defaults
    apply_defaults()
    if domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = executor = None

    def close() -> None:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    try:
        node = rclpy.create_node('ceva_engine_harness', context=ctx)
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        from rcl_interfaces.srv import SetParameters
        from ceva_ros.ros.timesource import spin_until
        log('matching: waiting for the engine nodes')
        clients = [node.create_client(SetParameters, f'{t}/set_parameters') for t in targets]
        end = time.monotonic() + START_TIMEOUT_S
        while not all(c.service_is_ready() for c in clients):
            dead = procs.dead()
            if dead:
                raise RuntimeError('; '.join(dead))
            if time.monotonic() > end:
                raise RuntimeError(f'the engine nodes did not start within '
                                   f'{START_TIMEOUT_S:g} s')
            spin_until(executor, lambda: False, 0.1)
        for c in clients:
            node.destroy_client(c)
        value = 0.0 if mode == 'lockstep' else time.time() + 0.5
        failed = release(node, executor, targets, value, 10.0)
        if failed:
            raise RuntimeError(f'the engine nodes {", ".join(failed)} refused their start')
    except BaseException:
        close()
        raise
    return close
