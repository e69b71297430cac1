"""
The bench's node graph for one scenario: start its process groups, run, take the records, stop.

See :mod:`ceva_ros.harness` for the layouts, the release on one sample and what the results
come from.
"""


import os
import shutil
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

from ceva_ros.core.bench import reference_for, Scenario
from ceva_ros.core.ecu import EcuConfig
from ceva_ros.core.topology import (cable_name, cable_of, cable_wires, layout_text,
                                    parse_groups)
from ceva_ros.core.wiring import inputs_of, scenario_parameters, WIRES
from ceva_ros.harness import report as _report
from ceva_ros.harness.collect import make_collector, WATCHED
from ceva_ros.harness.launch import clean_shared_memory, fqn, Processes, release
from ceva_ros.nodes.registry import group_name, parse_layout, PRESETS
from ceva_ros.ros import topics
from ceva_ros.ros.environment import apply_defaults


#: Real time: the groups start this long after their release (s), on one sample.
START_DELAY_S = 0.5

#: Lockstep: before the release, this long (s) after this process joined the domain for another
#: graph of the domain to show up in discovery (a lockstep run that shares its names with
#: another is refused; the run is checked again when it ends).
CLASH_SETTLE_S = 0.5
#: Lockstep: a run's result is taken no sooner than this long (s) after this process joined the
#: domain, so that another graph sharing its names has had discovery's first rounds to show.
CLASH_FINAL_S = 1.0
#: A process died during the run: the others have this long (s) to stop on SIGINT before they
#: are killed, so that the run ends within seconds of the death.
DEAD_STOP_GRACE_S = 2.0


#: How long the harness gives external processes to end on ``bench/end`` before stopping them.
RUN_END_WAIT_S = 3.0
#: How long a run waits after its last sample for every group's last record.
FINAL_RECORD_S = 3.0
#: Refusals of an external node's wire for the other time mode's reason that name it.
EXTERNAL_REFUSED_MIN = 50
EXTERNAL_MARK = 'external: '
#: A real-time run with every group in another process: seconds between two reads of the
#: groups' records (each read unpickles their new chunks: a burst of CPU that, every 50 ms,
#: took a core from a sample loop often enough to make its samples late).
REALTIME_FOLLOW_S = 1.0
#: How much ``Graph.run(yield_cpu=True)`` lowers the watching thread's priority (nice).
OBSERVER_NICE = 10


def node_params(scenario: Scenario, mode: str, reference=None) -> Dict[str, Dict[str, Any]]:
    """Parameters of each node for a scenario and mode (``'*'``: every node)."""
    ref = reference if reference is not None else reference_for(scenario)
    values = scenario_parameters(scenario, ref)
    values['*']['lockstep'] = mode == 'lockstep'
    return values


class Graph:
    """
    The bench's node graph for one scenario; use as a context manager.

    ``mode``: ``'lockstep'`` (simulated time, data-driven) or ``'realtime'`` (wall clock,
    1 kHz). ``groups``: the layout (see the module docstring). ``external``: node name ->
    command (argv list) of a process that takes its place, or None (someone else starts it).
    ``replace``: node name -> class/factory of an in-process replacement (in-process layout).
    ``params``: node -> parameter values over the scenario's (``'*'``: every node; the group
    parameters ``spin_margin_s``, ``samples``, ...; ``block_class``: a user's block class in
    that node's place, :mod:`ceva_ros.core.plugins`), checked against the nodes' specs
    before anything starts (:class:`ceva_ros.nodes.paramcheck.ParamsRefused`).
    ``watch``: signals a DDS observer in this process takes live, with their one-hop latency
    (``collector.raw``, ``collector.arrivals``: kill tests, the benchmark's light-observer
    figure); the results never need it. ``prefixes``: group
    name (``hardware``, ``microautobox``, ...; :func:`ceva_ros.nodes.registry.group_name`) ->
    a command prefix for that group's process (``['ip', 'netns', 'exec', 'hw']``: another
    host, see docs/networking.md). ``faults_file``: a scenario of injected faults
    (:func:`ceva_ros.core.faults.load_faults`) every node applies; its ``crash`` entries (real
    time, a block with a process of its own, with a duration) kill that process at
    ``start_s`` and start it again ``duration_s`` later.
    """

    def __init__(self, scenario: Scenario, mode: str = 'lockstep',
                 groups: Union[str, Sequence[Sequence[str]]] = 'one',
                 namespace: str = '/ceva', domain_id: Optional[int] = None,
                 external: Optional[Dict[str, Optional[Sequence[str]]]] = None,
                 replace: Optional[Dict[str, Callable[..., Any]]] = None,
                 discovery_timeout_s: float = 30.0, log=None, watch=None,
                 params: Optional[Dict[str, Dict[str, Any]]] = None,
                 prefixes: Optional[Dict[str, Sequence[str]]] = None,
                 faults_file: Optional[str] = None):
        if mode not in ('lockstep', 'realtime'):
            raise ValueError(f'parameter mode={mode!r} not allowed: one of lockstep, realtime')
        self.external = dict(external or {})
        if isinstance(groups, str):
            self.layout = parse_layout(groups, self.external)
            self.layout_name = groups
        else:
            self.layout = tuple(tuple(g) for g in groups)
            self.layout_name = layout_text(self.layout)
        #: a layout of one group runs in this process (its nodes on this process's executor)
        self.in_process = len(self.layout) == 1
        #: the layout the groups' cables follow (``cable_layout``; () without cables)
        self.cables: tuple = ()
        self.replace = dict(replace or {})
        self.prefixes = dict(prefixes or {})
        if self.replace and not self.in_process:
            raise ValueError('parameter replace: needs the in-process layout (use external= '
                             'for a node in its own process)')
        self.scenario = scenario
        self.mode = mode
        self.lockstep = mode == 'lockstep'
        self.namespace = namespace
        self.domain_id = domain_id
        self.discovery_timeout_s = discovery_timeout_s
        #: signals an extra DDS observer in this process takes live (tests of kills, the
        #: benchmark's light-observer column); None: only the signals no group records (what
        #: an external node alone produces). The report comes from the groups' sample logs.
        self.observe = watch is not None
        self.watch = tuple(watch) if watch is not None else self._unrecorded()
        self.log = log or (lambda text: None)
        self._t0 = time.monotonic()
        self._phase('the 40 degC reference (compiles the plant kernels on a cold cache)')
        self.reference = reference_for(scenario)
        from ceva_ros.nodes import paramcheck
        self.params = paramcheck.merge(node_params(scenario, mode, self.reference), params)
        # (ParamsRefused: one line naming the node, the parameter and its range)
        self.params = paramcheck.merge(self.params, paramcheck.check(self.params,
                                                                     self.bench_nodes))
        self.params['*']['start_at_s'] = -1.0  # held until released on one sample
        self.crashes: List[list] = []
        if faults_file:
            self._faults(faults_file)
        self.context = None
        self.executor = None
        self.group = None
        self.nodes: list = []
        self.processes: Optional[Processes] = None
        self.collector = None
        self.log_dir: Optional[str] = None
        self.logs = None
        self.k0: Optional[int] = None
        self.samples_run = 0
        self.wall_s = 0.0
        self.released = False
        self._mistakes_checked = 0.0

    def _phase(self, what: str) -> None:
        """Say which start-up phase begins (and how long the start has taken so far)."""
        self.log(f'  [{time.monotonic() - self._t0:5.1f} s] {what}')

    def _unrecorded(self) -> tuple:
        """Signals of the trace that no group's sample log holds: an external node's alone."""
        mine = set(self.bench_nodes)
        return tuple(key for key in WATCHED if WIRES[key].producer not in mine
                     and not any(c in mine for c in WIRES[key].consumers))

    def _faults(self, path: str) -> None:
        """Check a scenario file of faults and give it to every node; plan its crashes."""
        from ceva_ros.core.faults import load_faults
        faults = load_faults(path)  # ValueError naming the entry and the field
        for f in faults:
            if f.kind != 'crash':
                continue
            if self.lockstep:
                raise ValueError(f'{path}: {f.label}: a crash needs real time (a lockstep '
                                 'graph waits for the crashed block for ever)')
            if f.duration_s is None:
                raise ValueError(f'{path}: {f.label}: a crash needs duration_s (the process '
                                 'is started again after it)')
            if self.in_process or f.target not in self.bench_nodes:
                raise ValueError(f'{path}: {f.label}: {f.target} has no process of its own '
                                 f'in the layout {self.layout_name!r} (try --groups each)')
            self.crashes.append([f.start_s, f.start_s + f.duration_s, f.target, 'planned'])
        self.params['*']['faults_file'] = os.path.abspath(path)

    def _crash_schedule(self) -> None:
        """Real time: kill and restart the processes of the planned crashes when they are due."""
        if not self.crashes or self.k0 is None:
            return
        t = (time.time_ns() // int(round(self.ts * 1e9)) - self.k0) * self.ts
        for c in self.crashes:
            start, end, node, state = c
            if state == 'planned' and t >= start:
                self.log(f'crash {node} at {t:.3f} s')
                self.kill(node)
                c[3] = 'down'
            elif state == 'down' and t >= end:
                self.log(f'restart {node} at {t:.3f} s')
                self.restart(node)
                c[3] = 'back'

    # -- start / stop ---------------------------------------------------------------------------
    def __enter__(self) -> 'Graph':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def ts(self) -> float:
        """Return the sample time Ts (s)."""
        return self.scenario.sample_time_s

    @property
    def bench_nodes(self) -> List[str]:
        """Return the bench nodes of the layout (without the external ones)."""
        return [n for g in self.layout for n in g]

    def start(self, samples: Optional[int] = None) -> None:
        """Start the groups, the external nodes and the collector; wait until matched."""
        import rclpy
        from rclpy.experimental import EventsExecutor
        if self.domain_id is not None:
            os.environ['ROS_DOMAIN_ID'] = str(self.domain_id)
        apply_defaults()  # LOCALHOST discovery, the Fast DDS profile
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self._joined = time.monotonic()  # (the process's participant: with its first node)
        n = samples if samples is not None else self.samples_for_cycles(self.scenario.cycles)
        self.planned = n
        from ceva_ros.ros.samplelog import LogReader, SampleLog
        self.log_dir = tempfile.mkdtemp(prefix='ceva-run-')
        # (params '*' sample_log_dir '': no group records, as a benchmark's bare run)
        self.params['*'].setdefault('sample_log_dir', self.log_dir)
        self.logs = LogReader(self.log_dir)
        try:
            if self.in_process:
                from ceva_ros.nodes.group import build_group
                self.group = build_group(self.context, self.layout[0], self.namespace,
                                         self.params, self.replace)
                self.nodes = list(self.group.nodes)
                for node in self.nodes:
                    self.executor.add_node(node)
                self.group.keep_log(SampleLog(','.join(self.layout[0])))
                self._phase('building the in-process group')
                self.group.start()
            others = self.layout[1:] if self.in_process else self.layout
            if others or self.external:
                self._phase(f'starting {len(others) + len(self.external)} process(es)')
                self._start_processes(others, n)
            self.collector = make_collector(
                self.context, self.namespace, self.ts, self.lockstep,
                self.group.bus if self.group is not None else None, self.observe,
                self.watch, local=self._local_keys() if self.observe else (),
                log_time=self._log_time)
            self.executor.add_node(self.collector)
            self._phase('matching (discovery)')
            self._wait_ready()
            self._phase('ready')
            if self.lockstep:  # discovery's first rounds: another graph in the domain shows
                from ceva_ros.ros.timesource import spin_until
                left = CLASH_SETTLE_S - (time.monotonic() - self._joined)
                if left > 0:
                    spin_until(self.executor, lambda: bool(self.clashes()), left)
            self._refuse_clashes()
            if self.group is not None and not self.lockstep:
                from ceva_ros.ros.runner import tune_gc
                tune_gc()  # as every executable does before its sample clock runs
        except BaseException:
            self.stop()
            raise

    def _local_keys(self) -> set:
        if self.group is None or not self.observe:
            return set()
        return {k for k in self.watch if self.group.produces(k)}

    def _start_processes(self, groups, n: int) -> None:
        clean_shared_memory()  # ports and segments left by processes killed before
        self.processes = Processes(self.domain_id, self.log)
        values = {}
        common = dict(self.params['*'])
        common.setdefault('samples', int(n))  # params '*' samples=0: run until stopped
        if len(groups) > 1:  # (the groups' cables: one message per sample between them)
            common.setdefault('cable_layout', layout_text(groups))
        text = str(common.get('cable_layout', '') or '')
        self.cables = parse_groups(text, PRESETS) if text else ()
        for g in groups:
            for name in g:
                values[name] = common | self.params.get(name, {})
        for name in self.external:
            values[name] = dict(common)
        run_yaml = self.processes.write_params(self.namespace, values)
        for g in groups:
            self.processes.start_group(g, run_yaml, self.namespace,
                                       self.prefixes.get(group_name(g), ()))
        for name, cmd in self.external.items():
            if cmd is not None:
                self.processes.start_external(name, cmd, run_yaml, self.namespace)

    def _say_run_end(self) -> None:
        """
        Publish ``bench/end`` (the run's last sample) and give the external nodes a moment.

        A node with ``stop_at_run_end`` (every bench node and the examples, by default) ends
        its process on it, as on SIGINT; an external process the harness started gets up to
        ``RUN_END_WAIT_S`` to end by itself before it is stopped.
        """
        if self.collector is None or self.context is None or not self.context.ok():
            return
        from std_msgs.msg import UInt64
        t = topics.topic('run_end')
        try:
            pub = self.collector.create_publisher(
                t.msg_type, f'{self.namespace.rstrip("/")}/{t.name}', t.pub_qos)
            last = (self.k0 or 0) + max(self.samples_run - 1, 0)
            pub.publish(UInt64(data=max(int(last), 0)))
        except Exception:  # pragma: no cover - the end of a run never fails on this
            return
        if self.processes is None or not self.external:
            return
        from ceva_ros.ros.timesource import spin_until
        started = [p for label, p in self.processes.procs if label in self.external]
        spin_until(self.executor, lambda: all(p.poll() is not None for p in started),
                   RUN_END_WAIT_S)

    def _dead(self) -> List[str]:
        return self.processes.dead() if self.processes is not None else []

    def _wait_ready(self) -> None:
        from ceva_ros.ros.timesource import spin_until
        ns = self.namespace.rstrip('/')
        expected = self._expected_subscribers()

        mistakes: List[str] = []
        checked = [time.monotonic()]

        def ready():
            if self._dead():
                return True
            now = time.monotonic()
            if self.external and now - checked[0] > 0.5:  # (an external node's mistakes)
                checked[0] = now
                mistakes[:] = self.external_mistakes()
                if mistakes:
                    return True
            if not self.collector.matched():
                return False
            for name, want in expected.items():
                if self.collector.count_subscribers(f'{ns}/{name}') < want:
                    return False
            return True
        ok = spin_until(self.executor, ready, self.discovery_timeout_s)
        dead = self._dead()
        if dead:
            raise RuntimeError('bench process(es) failed to start: ' + '; '.join(dead))
        if mistakes:
            raise RuntimeError('an external node does not fit the bench: ' + '; '.join(mistakes))
        if not ok:
            raise TimeoutError(f'graph not matched after {self.discovery_timeout_s:g} s '
                               '(discovery): check ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE')

    def clashes(self) -> List[str]:
        """
        Return what says another graph shares this one's names in this ROS domain.

        A 1 kHz wire of this layout with more than one publisher, a node name of this layout
        twice, more than one ``/clock`` publisher in lockstep, or a clash a node reported on
        /diagnostics (``second_publisher``, ``duplicate_node``, ``second_lockstep_graph``).
        """
        ns = self.namespace.rstrip('/')
        out = []
        cables = [cable_name(g) for g in self.cables if cable_wires(self.cables, g)]
        for rel in [topics.topic(key).name for key in WIRES] + cables:
            name = f'{ns}/{rel}'
            n = self.collector.count_publishers(name)
            if n > 1:
                out.append(f'{name} has {n} publishers')
        names = self.collector.get_node_names_and_namespaces()
        for node in self.bench_nodes + list(self.external):
            n = sum(1 for nm, nsp in names if nm == node and nsp.rstrip('/') == ns)
            if n > 1:
                out.append(f'{fqn(self.namespace, node)} exists {n} times')
        if self.lockstep:
            n = self.collector.count_publishers('/clock')
            if n > 1:
                out.append(f'/clock has {n} publishers (another lockstep graph)')
        for name, windows in sorted(self.collector.diag.items()):
            faults = windows[-1].get('faults', '') if windows else ''
            for f in ('second_publisher', 'duplicate_node', 'second_lockstep_graph'):
                if f in faults:
                    out.append(f'{name}: {f}')
        return out

    def external_mistakes(self) -> List[str]:
        """
        Return what says an external node cannot work with this bench, from the graph.

        Found from what the bench sees, within a second or two: an external node of this
        name in another namespace (and none in this one); one whose /diagnostics says another
        time mode or another ``Ts``; or, for any node (a plain rclpy one too), its wires
        refused by the bench's consumers as a node of the other time mode stamps them
        (``ahead of clock`` in lockstep: wall-clock stamps; ``stale`` in real time: sample
        times from zero).
        """
        if not self.external:
            return []
        ns = self.namespace.rstrip('/')
        out = []
        names = self.collector.get_node_names_and_namespaces()
        want = 'lockstep' if self.lockstep else 'realtime'
        fix = '-p lockstep:=true' if self.lockstep else 'without -p lockstep:=true'
        for ext in self.external:
            if not any(nm == ext and nsp.rstrip('/') == ns for nm, nsp in names):
                other = sorted({nsp for nm, nsp in names if nm == ext})
                if other:
                    out.append(f'{ext} runs in namespace {other[0]}, the bench in '
                               f'{self.namespace} (start it with -r __ns:={self.namespace})')
                continue
            windows = self.collector.diag.get(fqn(self.namespace, ext), [])
            if windows:
                v = windows[-1]
                mode = v.get('mode')
                if mode and mode != want:
                    out.append(f'{ext} runs {mode}, the bench {want} (start it {fix})')
                ts = v.get('Ts_s')
                if ts and abs(float(ts) - self.ts) > 1e-12:
                    out.append(f'{ext} has Ts {ts} s, the bench {self.ts:g} s (start it with '
                               f'-p Ts:={self.ts:g})')
        reason = 'ahead of clock' if self.lockstep else 'stale'
        produced = {topics.topic(k).name: WIRES[k].producer for k in WIRES
                    if WIRES[k].producer in self.external}
        for name, windows in sorted(self.collector.diag.items()):
            if not windows:
                continue
            for key, value in windows[-1].items():
                if not key.startswith('refused ') or not key.endswith(f': {reason}'):
                    continue
                topic = key[len('refused '):-len(f': {reason}')]
                ext = produced.get(topic)
                if ext is not None and int(value) >= EXTERNAL_REFUSED_MIN:
                    other = 'real time' if self.lockstep else 'lockstep'
                    text = (f'{topic} from {ext} is stamped as {other} stamps it ({value} '
                            f'refused by {name}: {reason}); the bench runs {want} (start it '
                            f'{fix})')
                    if text not in out:
                        out.append(text)
        return list(dict.fromkeys(out))

    def _refuse_clashes(self) -> None:
        found = self.clashes()
        if found:
            raise RuntimeError(f'another graph in ROS domain {os.environ.get("ROS_DOMAIN_ID")} '
                               f'uses this one\'s names: {"; ".join(found)} (choose another '
                               '--domain-id or --namespace)')

    def _external_mistakes_now(self) -> List[str]:
        """:meth:`external_mistakes`, at most every half second, marked for :meth:`run`."""
        now = time.monotonic()
        if not self.external or now - self._mistakes_checked < 0.5:
            return []
        self._mistakes_checked = now
        return [EXTERNAL_MARK + m for m in self.external_mistakes()]

    def block_failures(self) -> List[str]:
        """
        Return ``node: what it raised`` for every node whose user's block class raised.

        In-process nodes say it themselves; those of other processes on /diagnostics
        (``block_raised``, published at once when it happens).
        """
        out = []
        for node in self.nodes:
            if getattr(node, 'block_failure', None) is not None:
                out.append(f'{node.get_name()}: {node.faults.active.get("block_raised")}')
        if self.collector is not None:
            ns = self.namespace.rstrip('/')
            for name in self.bench_nodes:
                if self.group is not None and name in self.group.members:
                    continue
                for values in self.collector.diag.get(f'{ns}/{name}', [])[-1:]:
                    for part in values.get('faults', '').split('; '):
                        if part.startswith('block_raised: '):
                            out.append(f'{name}: {part[len("block_raised: "):]}')
        return out

    def _takes(self, node: str) -> tuple:
        """Return the wires ``node`` takes (its block class's inputs, if it is given one)."""
        spec = self.params.get(node, {}).get('block_class')
        if spec:
            from ceva_ros.core.plugins import load_block_class
            return load_block_class(spec, node).inputs
        return inputs_of(node)

    def _expected_subscribers(self) -> Dict[str, int]:
        """DDS subscribers every 1 kHz signal must have before the release."""
        where = {n: i for i, g in enumerate(self.layout) for n in g}
        out: Dict[str, int] = {}
        on_cables: Dict[str, set] = {}
        for key, wire in WIRES.items():
            t = topics.topic(key)
            if wire.producer not in where:
                continue  # an external producer: its subscribers are ours, counted below
            own = where[wire.producer]
            # one subscription per consuming process (its inputs of a topic share it)
            cross = {where[c] for c in wire.consumers
                     if c in where and where[c] != own and key in self._takes(c)}
            cable = cable_of(self.cables, key) if self.cables else None
            if cable is not None:  # (those processes take it from the producer's cable)
                on_cables.setdefault(cable_name(cable), set()).update(cross)
                cross = set()
            via_dds = key in self.watch and key not in self._local_keys()
            out[t.name] = len(cross) + int(via_dds)
        out.update({name: len(procs) for name, procs in on_cables.items()})
        return out

    def release_groups(self) -> None:
        """Start every group on one sample (real time: ``START_DELAY_S`` ahead)."""
        if self.released:
            return
        self.released = True
        self._phase('released: sample 0')
        value = 0.0
        if not self.lockstep:
            value = (time.time_ns() / 1e9) + START_DELAY_S
            ts_ns = int(round(self.ts * 1e9))
            self.k0 = -(-int(round(value * 1e9)) // ts_ns)
        else:
            self.k0 = self.params['*'].get('start_sample', 0)
        if self.group is not None:
            self.group.set_start(value)
        if self.processes is not None:
            hosts = [fqn(self.namespace, g[0]) for g in
                     (self.layout[1:] if self.in_process else self.layout)]
            ext = [fqn(self.namespace, name) for name in self.external]
            failed = release(self.collector, self.executor, hosts, value,
                             self.discovery_timeout_s, optional=ext)
            if failed:
                raise TimeoutError(f'could not start the group(s) of {", ".join(failed)}')

    def group_of(self, node: str) -> Sequence[str]:
        """Return the group (tuple of node names) of the layout that holds ``node``."""
        for g in self.layout:
            if node in g:
                return g
        raise ValueError(f'node {node!r} is not in the layout {self.layout_name!r}')

    def kill(self, node: str, sig: int = 9) -> None:
        """Kill the process of ``node``'s group (SIGKILL by default): a crash."""
        p = self.processes.process(','.join(self.group_of(node))) if self.processes else None
        if p is None:
            raise ValueError(f'node {node!r} has no process of its own that runs')
        p.killed = True  # on purpose: not a failure of the run
        p.send_signal(sig)
        p.wait(timeout=10)

    def restart(self, node: str) -> None:
        """
        Start ``node``'s group again (it starts at once and rejoins the running others).

        Lockstep: with ``start_sample`` -1, at the sample the other groups wait for.
        """
        g = self.group_of(node)
        # the run's file holds the group (start_at_s -1, keyed by node name): a later file
        # keyed the same way starts it at once, running until stopped
        again_params = {'start_at_s': 0.0, 'samples': 0}
        if self.lockstep:
            again_params['start_sample'] = -1
        again = self.processes.write_params(
            self.namespace, {n: dict(again_params) for n in g}, 'restart.yaml')
        clean_shared_memory()  # the dead process's ports and segments
        self.processes.start_group(g, self.processes.run_yaml, self.namespace,
                                   self.prefixes.get(group_name(g), ()),
                                   extra=('--params-file', again), duplicate_check=True)

    def stop(self) -> None:
        """Say the run ended (``bench/end``: external nodes stop with it), stop everything."""
        import rclpy
        self._say_run_end()
        if self.processes is not None:
            self._phase('stopping the processes')
            self.processes.stop()
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for n in self.nodes + [self.collector]:
            if n is not None:
                n.destroy_node()
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        self.processes, self.nodes, self.group = None, [], None
        self.collector = self.executor = self.context = None
        if self.log_dir is not None:
            shutil.rmtree(self.log_dir, ignore_errors=True)
            self.log_dir = None

    # -- running --------------------------------------------------------------------------------
    def samples_for_cycles(self, cycles: int) -> int:
        """Return the number of samples covering ``cycles`` cycles after the ECU's offset."""
        sc = self.scenario
        cyc = int(round(120.0 / sc.rpm / sc.sample_time_s))
        offset = self.params['ecu_timing_generator'].get('start_offset_s',
                                                         EcuConfig().start_offset_s)
        return int(round(offset / sc.sample_time_s)) + cycles * cyc + 5

    def _spin(self, condition, timeout_s: float) -> bool:
        from ceva_ros.ros.timesource import spin_until
        clock = self.group.clock if self.group is not None else None
        if clock is not None and clock.drives_executor:
            return clock.spin(self.executor, condition, timeout_s)
        return spin_until(self.executor, condition, timeout_s, step_s=0.05)

    def run(self, samples: Optional[int] = None, timeout_s: Optional[float] = None,
            progress=None, live=None, yield_cpu: bool = False) -> None:
        """
        Run ``samples`` samples (default: the scenario's cycles) and take the groups' records.

        Every group records its own wires (:mod:`ceva_ros.ros.samplelog`); the run is over
        when every group has run its samples and written its last chunk. A group process that
        dies meanwhile ends the run at once (RuntimeError naming it and its exit status).
        ``live``: an object whose ``feed(graph)`` takes what the records hold so far, called
        each time the wait loop checks the run (between samples for the in-process group,
        about every 50 ms otherwise) and once at the end (:class:`.live.LiveView`).

        A real-time run whose groups all run in other processes is watched lightly, so that
        watching it does not take the cores from its sample loops: the groups' records are
        read every :data:`REALTIME_FOLLOW_S` (every 50 ms with a live view, in lockstep and
        with a group in this process), and with ``yield_cpu`` this thread's scheduling
        priority is lowered by :data:`OBSERVER_NICE` for good (``ceva-bench run`` does;
        docs/benchmarks.md).
        """
        n = samples if samples is not None else self.planned
        watched_lightly = not self.lockstep and not self.in_process and live is None
        follow_s = REALTIME_FOLLOW_S if watched_lightly else 0.05
        if watched_lightly and yield_cpu:
            try:
                os.nice(OBSERVER_NICE)
            except OSError:  # pragma: no cover - a platform without nice
                pass
        t0 = time.monotonic()
        budget = timeout_s if timeout_s is not None else max(60.0, n * self.ts * 20.0)
        if self.group is not None and self.params['*'].get('samples', n):
            self.group.clock.extend(n)
        self.release_groups()
        procs = len(self.layout) - (1 if self.in_process else 0)
        last = [0, time.monotonic()]
        dead: List[str] = []
        failed: List[str] = []

        def enough():
            self._crash_schedule()
            if live is not None:
                live.feed(self)
            now = time.monotonic()
            own_only = self.group is not None and not procs
            if now - last[1] < follow_s and not (own_only and self.group.clock.done):
                return False
            last[1] = now
            self.logs.update()
            dead[:] = self._dead()
            failed[:] = self.block_failures() + self._external_mistakes_now()
            if dead or failed:
                return True
            got = self._progress()
            if progress is not None and got - last[0] >= 1000:
                last[0] = got
                progress(min(got, n), n)
            own = self.group is None or self.group.clock.done
            return own and got >= n
        ok = self._spin(enough, budget)
        if live is not None:
            live.feed(self)
        if dead:  # the run is lost: the others get a short grace, the run ends at once
            self.processes.stop(DEAD_STOP_GRACE_S)
            raise RuntimeError(f'a bench process died during the run: {"; ".join(dead)}')
        failed = failed or self.block_failures()
        if ok and self.external and not failed:  # (a short run: what the graph says by now)
            failed = [EXTERNAL_MARK + m for m in self.external_mistakes()]
        mistakes = [f for f in failed if f.startswith(EXTERNAL_MARK)]
        if mistakes:
            raise RuntimeError('an external node does not fit the bench: ' + '; '.join(
                f[len(EXTERNAL_MARK):] for f in mistakes))
        if failed:
            raise RuntimeError('a block class raised, its node is in its safe state: '
                               + '; '.join(failed))
        if not ok:
            stall = ''
            if self.lockstep:
                stall = '; ' + self._waiting_for()
            dead = self._dead()
            self._refuse_clashes()
            raise TimeoutError(f'the graph delivered too few samples in {budget:g} s'
                               f'{stall}' + (f'; {"; ".join(dead)}' if dead else ''))
        if self.group is not None:
            self.logs.add(self.group.sample_log)
        if progress is not None:
            progress(n, n)
        if self.lockstep:  # a lockstep run shared with another graph is no result; a short
            # run looks as long as discovery's first rounds take to show another graph
            from ceva_ros.ros.timesource import spin_until
            left = CLASH_FINAL_S - (time.monotonic() - self._joined)
            if left > 0:
                spin_until(self.executor, lambda: bool(self.clashes()), left)
            self._refuse_clashes()
        self.samples_run = n
        self.wall_s = time.monotonic() - t0
        self._phase(f'ran {n} samples in {self.wall_s:.2f} s')
        # every group's last record (a group that has run its samples writes it at once; one
        # that ran ahead of the others may come after their last stamps)
        recorded = procs if self.params['*'].get('sample_log_dir', True) else 0
        if recorded and len(self.logs.done) < recorded:
            from ceva_ros.ros.timesource import spin_until
            spin_until(self.executor, lambda: self.logs.update() >= 0 and
                       len(self.logs.done) >= recorded, FINAL_RECORD_S)
        # every node's last diagnostics window, from its group's last record (or, for a group
        # that wrote none: a process restarted to run until stopped, one more period)
        finals = list(self.logs.done.values())
        if self.group is not None:
            finals.append(self.group.log_meta())
        names = {fqn(self.namespace, name) for name in self.bench_nodes}
        for meta in finals:
            for name, values in meta.get('diagnostics', {}).items():
                if name in names:
                    self.collector.diag.setdefault(name, []).append(values)
                    names.discard(name)
        seen = {name: len(self.collector.diag.get(name, [])) for name in names}
        if names:
            self._spin(lambda: all(len(self.collector.diag.get(name, [])) > seen[name]
                                   for name in names), 3.0)

    def _log_time(self) -> int:
        """Return the log time (ns) of a low-rate message heard now: sample time in lockstep."""
        if not self.lockstep:
            return time.time_ns()
        if self.logs is None:
            return 0
        k = (self.k0 or 0) + max(self._progress() - 1, 0)
        return k * int(round(self.ts * 1e9))

    def write_bag(self, path: str) -> Dict[str, int]:
        """
        Write the run's rosbag2 MCAP bag from the groups' records; return messages per topic.

        Every 1 kHz wire as its producer published it, plus the ``/diagnostics`` and
        ``faults/active`` messages heard (see :mod:`ceva_ros.recording.runbag`).
        """
        from ceva_ros.recording.runbag import write_run_bag
        extra = []
        for name, msgs in self.collector.low_rate.items():
            key = 'diagnostics' if name == '/diagnostics' else 'faults_active'
            extra.append((name, topics.topic(key), list(msgs)))
        return write_run_bag(path, self.logs, self.namespace, extra)

    def _progress(self) -> int:
        """Return how many samples from the first every wire of the groups has recorded."""
        ts_ns = int(round(self.ts * 1e9))
        k0 = self.k0 or 0
        outputs = self.logs.outputs
        mine = set(self.bench_nodes)
        in_proc = self.group
        got = None
        for key in WATCHED:
            if WIRES[key].producer not in mine:
                continue
            if in_proc is not None and in_proc.produces(key):
                n = in_proc.clock.ticks
            else:
                items = outputs.get(key)
                if not items:
                    return 0
                sec, nsec = items[-1][0], items[-1][1]
                n = (sec * 1_000_000_000 + nsec + ts_ns // 2) // ts_ns - k0 + 1
            got = n if got is None else min(got, n)
        return got or 0

    def _waiting_for(self) -> str:
        """Lockstep stall: what the groups wait for (from their /diagnostics)."""
        parts = []
        for name, windows in sorted(self.collector.diag.items()):
            if windows and windows[-1].get('lockstep_waiting_for'):
                parts.append(f'{name} waits for {windows[-1]["lockstep_waiting_for"]}')
        return '; '.join(parts) or 'no group reports what it waits for'

    # -- results --------------------------------------------------------------------------------
    def data(self) -> Dict[str, Dict[int, tuple]]:
        """
        Every signal of the run by sample index: ``(position, velocity, effort)`` tuples.

        From the groups' sample logs (what each producer published; a signal of an external
        node from what a group took of it) and the live observer (``watch=``).
        """
        return _report.merge(self.logs, self.collector.data if self.observe or self.watch
                             else {}, self.ts)

    def trace(self) -> Dict[str, Any]:
        """Return the recorded samples in the offline bench's format, see :mod:`.report`."""
        return _report.trace(self.data(), self.k0 or 0, self.samples_run, self.ts)

    def cycles(self) -> List[Dict[str, Any]]:
        """Per-cycle results, computed as the offline bench computes them."""
        return _report.cycles(self.trace(), self.reference, self.ts)

    def timing(self) -> Dict[str, Dict[str, Any]]:
        """Per node: achieved rate, late ticks, skipped and late samples (from /diagnostics)."""
        return _report.timing(self.collector.diag)

    def report(self, settle: int = 0) -> Dict[str, Any]:
        """Return the JSON report of ``ceva-bench run``."""
        tr = self.trace()
        run = {'mode': self.mode, 'layout': self.layout_name, 'namespace': self.namespace,
               'groups': [list(g) for g in self.layout], 'external': sorted(self.external),
               'samples': self.samples_run, 'wall_s': self.wall_s}
        cyc = _report.cycles(tr, self.reference, self.ts)
        _report.mark_gaps(cyc, self.gaps(), self.ts)
        return _report.report(self.scenario, self.reference, cyc, tr, self.timing(), settle,
                              run)

    def gaps(self) -> Dict[str, List[int]]:
        """
        Return the run's gaps: late cross-process inputs and skipped samples, by sample.

        ``'<node> <topic>'`` -> the samples (from the run's first) at which that input was
        late; ``'skipped'`` -> the samples a group's clock skipped.
        """
        k0 = self.k0 or 0
        out: Dict[str, List[int]] = {}
        logs = [self.logs.gaps]
        if self.group is not None and self.group.sample_log is not None:
            logs.append(self.group.sample_log.gaps)
        for gaps in logs:
            for label, ks in gaps.items():
                out.setdefault(label, []).extend(k - k0 for k in ks)
        return out


def run_graph(scenario: Scenario, mode: str = 'lockstep', groups='one', record=None,
              **kwargs):
    """
    Start the graph, run the scenario's cycles, stop it, and return the report.

    ``record``: a bag directory to write the run's bag to (from the groups' records, after the
    run); the report's ``bag`` then says what was written, or the ``error`` that kept it from
    being written (the report is returned all the same). ``live``, ``yield_cpu``: see
    :meth:`Graph.run`.
    """
    settle = kwargs.pop('settle', 0)
    progress = kwargs.pop('progress', None)
    live = kwargs.pop('live', None)
    yield_cpu = kwargs.pop('yield_cpu', False)
    with Graph(scenario, mode, groups, **kwargs) as g:
        g.run(progress=progress, live=live, yield_cpu=yield_cpu)
        report = g.report(settle)
        if record is not None:
            try:
                counts = g.write_bag(record)
                report['bag'] = {'path': str(record), 'messages': sum(counts.values()),
                                 'topics': len(counts)}
            except (OSError, RuntimeError, ValueError) as exc:
                report['bag'] = {'path': str(record), 'error': str(exc)}
        return report
