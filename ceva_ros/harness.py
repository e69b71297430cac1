"""
Launch-less harness: start the bench's node graph, run it, collect what it published, stop it.

Tests and ``ceva-bench run`` import it. The graph runs

* in one process (``single_process=True``): a private ``rclpy.Context``, the six nodes of
  :func:`ceva_ros.ros.graph.build_valve`, the collector and (lockstep) the clock in one
  ``EventsExecutor``; or
* as separate processes started the way ``ros2 run`` starts them (the node executables' modules
  with ``--ros-args --params-file config/<node>.yaml -p ... -r __ns:=...``), the collector and the
  clock in the harness process.

Every wait is bounded; nothing sleeps to wait for behaviour. Every process gets
``ROS_AUTOMATIC_DISCOVERY_RANGE`` (LOCALHOST unless the caller's environment says otherwise)
and the harness's ``ROS_DOMAIN_ID``. Tear-down happens in ``stop()`` / ``__exit__`` whatever
happened before.

The collected samples become a trace in the offline bench's format, so the per-cycle results
come from the same :func:`ceva_ros.core.bench.evaluate_cycles` as the offline bench's.
"""

import math
import os
import struct
import subprocess
import sys
import time
from typing import Any, Dict, List, Optional

from ceva_ros.core.bench import evaluate_cycles, Reference, reference_for, Scenario, summarize
from ceva_ros.core.ecu import EcuConfig
from ceva_ros.ros import topics

#: (executable, params file stem, short name in ceva_ros.ros.graph) of the six bench nodes.
NODE_EXECUTABLES = (
    ('ecu_timing_generator', 'ecu_timing_generator', 'ecu_timing_generator'),
    ('timing_controller', 'timing_controller', 'timing_controller'),
    ('plant_emulator', 'plant_emulator', 'plant_emulator'),
    ('open_detector', 'detector', 'open_detector'),
    ('close_detector', 'detector', 'close_detector'),
    ('damping_identifier', 'damping_identifier', 'damping_identifier'),
)

#: Node names of the graph (subscribers named in the topic map that are bench nodes).
GRAPH_NODES = frozenset(short for _, _, short in NODE_EXECUTABLES)

#: CDR little-endian encapsulation (4 bytes) then std_msgs/Header's stamp (int32 sec, uint32 nsec).
_CDR_STAMP = struct.Struct('<iI')

#: Topics the collector records (topic-map keys).
WATCHED = ('servo_command', 'ecu_desired', 'valve_state', 'open_detector_state',
           'close_detector_state', 'b_hat', 'controller_status')


def config_dir() -> str:
    """Directory of the params files: the installed share directory, else the source tree."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
    if os.path.isdir(here):
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory('ceva_ros'), 'config')
    except Exception:  # pragma: no cover - neither a source tree nor an install
        return here


def node_params(scenario: Scenario, mode: str,
                reference: Optional[Reference] = None) -> Dict[str, Dict[str, Any]]:
    """
    Parameters of each node for a scenario (the same configuration the offline bench builds).

    Keys are the short node names of :mod:`ceva_ros.ros.graph` plus ``'*'`` for all nodes.
    """
    ref = reference if reference is not None else reference_for(scenario)
    plant = {'oil_temp_c': float(scenario.oil_temp_c), 'model': scenario.model}
    if scenario.ramp_to_c is not None:
        plant.update(oil_ramp_to_c=float(scenario.ramp_to_c), oil_ramp_s=float(scenario.ramp_s))
    plant.update(scenario.plant)
    plant.update({f'laser.{k}': v for k, v in scenario.laser.items()})
    ecu = {'rpm': float(scenario.rpm), 'ref_opening_time_s': ref.opening_elapsed_s,
           'ref_closing_time_s': ref.closing_elapsed_s}
    ecu.update(scenario.ecu)
    lead = ecu.get('lead_samples', EcuConfig().lead_samples)
    ctl = {'mode': scenario.controller, 'lead_samples': int(lead)}
    ctl.update(scenario.control)
    return {
        '*': {'lockstep': mode == 'lockstep', 'Ts': float(scenario.sample_time_s)},
        'plant_emulator': plant,
        'ecu_timing_generator': ecu,
        'timing_controller': ctl,
        'damping_identifier': dict(scenario.identifier),
        'open_detector': dict(scenario.detector),
        'close_detector': dict(scenario.detector),
    }


def _ros_arg(name: str, value: Any) -> List[str]:
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, (list, tuple)):
        text = '[' + ','.join(repr(float(v)) for v in value) + ']'
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = str(value)
    return ['-p', f'{name}:={text}']


def ros_env(domain_id: Optional[int] = None) -> Dict[str, str]:
    """Environment of a bench process: LOCALHOST discovery by default, the run's domain id."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    prefix = sys.prefix
    if prefix not in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(
            p for p in (prefix, env.get('AMENT_PREFIX_PATH', '')) if p)
    src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env['PYTHONPATH'] = os.pathsep.join(p for p in (src, env.get('PYTHONPATH', '')) if p)
    return env


def _make_collector(context, namespace: str, ts: float, lockstep: bool, bus=None,
                    latency: bool = False, watch=WATCHED):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    class Collector(Node):
        """Records the watched signals of one valve by sample index, and /diagnostics."""

        def __init__(self):
            super().__init__('ceva_collector', context=context, namespace=namespace)
            self.ts_ns = int(round(ts * 1e9))
            # raw (serialized) samples by sample index; decoded only when the trace is built,
            # so that collecting 7 x 1 kHz signals costs the graph as little CPU as possible
            self.raw: Dict[str, Dict[int, Any]] = {key: {} for key in watch}
            self.diag: Dict[str, List[Dict[str, str]]] = {}
            self.arrivals: Dict[str, List[int]] = {}
            self.subs = []
            for key in watch:
                t = topics.topic(key)
                store = self.raw[key]
                if bus is not None:
                    ts_ns = self.ts_ns

                    def cb(sample, store=store):  # (sec, nsec, position, velocity, effort)
                        k = (sample[0] * 1_000_000_000 + sample[1] + ts_ns // 2) // ts_ns
                        store[k] = sample[2:]
                    bus.subscribe(self.resolve_topic_name(t.name), cb)
                else:
                    arrivals = self.arrivals.setdefault(key, [])

                    def cb_raw(data, store=store, arrivals=arrivals):
                        sec, nsec = _CDR_STAMP.unpack_from(data, 4)
                        stamp = sec * 1_000_000_000 + nsec
                        store[(stamp + self.ts_ns // 2) // self.ts_ns] = data
                        if latency:  # one-hop latency: arrival (system clock) - stamp
                            arrivals.append(time.time_ns() - stamp)
                    self.subs.append(self.create_subscription(
                        t.msg_type, t.name, cb_raw, t.sub_qos(lockstep), raw=True))
            self._decoded: Dict[str, Dict[int, tuple]] = {}
            self.diag_sub = self.create_subscription(
                DiagnosticArray, '/diagnostics', self._on_diag, topics.DIAGNOSTICS_QOS)

        def _on_diag(self, msg):
            for st in msg.status:
                if st.hardware_id.rstrip('/') != namespace.rstrip('/'):
                    continue
                self.diag.setdefault(st.name, []).append(
                    {kv.key: kv.value for kv in st.values})

        def count(self, key: str) -> int:
            return len(self.raw[key])

        @property
        def data(self) -> Dict[str, Dict[int, tuple]]:
            """Decode the samples: (position, velocity, effort) tuples by sample index."""
            from rclpy.serialization import deserialize_message
            for key in watch:
                dec = self._decoded.setdefault(key, {})
                cls = topics.topic(key).msg_type
                for k, m in self.raw[key].items():
                    if k in dec:
                        continue
                    if isinstance(m, tuple):
                        dec[k] = m
                        continue
                    m = deserialize_message(m, cls)
                    dec[k] = (tuple(m.position), tuple(m.velocity), tuple(m.effort))
            return self._decoded

        def matched(self) -> bool:
            return bus is not None or all(s.get_publisher_count() >= 1 for s in self.subs)

    return Collector()


class Graph:
    """
    The bench's node graph for one scenario; use as a context manager.

    ``mode``: ``'lockstep'`` (simulated time, every sample completed by every node before the
    next) or ``'realtime'`` (wall-clock 1 kHz timers). ``single_process``: all nodes in this
    process with one executor (else one process per node). ``bus``: in one process, exchange
    the signals through :class:`ceva_ros.ros.bus.LocalBus` instead of DDS (faster lockstep; in
    real time one :class:`ceva_ros.ros.scheduler.SampleScheduler` timer ticks every node).
    """

    def __init__(self, scenario: Scenario, mode: str = 'lockstep', single_process: bool = False,
                 namespace: str = '/ceva', domain_id: Optional[int] = None, bus: bool = False,
                 discovery_timeout_s: float = 30.0, log=None, latency: bool = False,
                 extra_subscribers: int = 0, replace: Optional[Dict[str, Any]] = None,
                 watch=WATCHED, scheduler_params: Optional[Dict[str, Any]] = None):
        if mode not in ('lockstep', 'realtime'):
            raise ValueError(f'parameter mode={mode!r} not allowed: one of lockstep, realtime')
        self.scenario = scenario
        self.mode = mode
        self.single_process = single_process
        self.namespace = namespace
        self.domain_id = domain_id
        self.bus = None
        self.use_bus = bus and single_process
        self.discovery_timeout_s = discovery_timeout_s
        self.latency = latency
        self.extra_subscribers = extra_subscribers
        # short node name -> factory (one process) or command list (one process per node)
        self.replace = dict(replace or {})
        # signals the collector records (fewer: lighter, for benchmarks; results need all)
        self.watch = tuple(watch)
        # parameters of the SampleScheduler (one process, bus, real time)
        self.scheduler_params = dict(scheduler_params or {})
        self.log = log or (lambda text: None)
        self.reference = reference_for(scenario)
        self.params = node_params(scenario, mode, self.reference)
        self.context = None
        self.executor = None
        self.nodes: list = []
        self.procs: List[subprocess.Popen] = []
        self.collector = None
        self.clock = None
        self.scheduler = None
        self.k0: Optional[int] = None
        self.samples_run = 0
        self.wall_s = 0.0

    # -- start / stop ---------------------------------------------------------------------------
    def __enter__(self) -> 'Graph':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        """Start the nodes, the collector and the clock, and wait until they are matched."""
        import rclpy
        from rclpy.experimental import EventsExecutor
        if self.domain_id is not None:
            os.environ['ROS_DOMAIN_ID'] = str(self.domain_id)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = EventsExecutor(context=self.context)
        ts = self.scenario.sample_time_s
        lockstep = self.mode == 'lockstep'
        try:
            if self.single_process:
                from ceva_ros.ros.graph import build_valve
                if self.use_bus:
                    from ceva_ros.ros.bus import LocalBus
                    self.bus = LocalBus(scheduled=True)
                self.nodes = build_valve(self.context, self.namespace, self.params, bus=self.bus,
                                         replace=self.replace)
                for n in self.nodes:
                    self.executor.add_node(n)
                if self.bus is not None and not lockstep:
                    from ceva_ros.ros.scheduler import SampleScheduler
                    from ceva_ros.ros.graph import overrides
                    self.scheduler = SampleScheduler(
                        self.bus, ts, context=self.context, namespace=self.namespace,
                        parameter_overrides=overrides(self.scheduler_params))
                    self.executor.add_node(self.scheduler)
            else:
                self._start_processes()
            self.collector = _make_collector(self.context, self.namespace, ts, lockstep,
                                             self.bus, self.latency, self.watch)
            self.executor.add_node(self.collector)
            if lockstep:
                from ceva_ros.ros.lockstep import LockstepClock
                expected = ([n.fqn for n in self.nodes] if self.single_process
                            else len(NODE_EXECUTABLES))
                self.clock = LockstepClock(context=self.context, expected=expected,
                                           bus=self.bus)
                self.executor.add_node(self.clock)
            self._wait_ready()
            if self.single_process and self.mode == 'realtime':
                from ceva_ros.ros.base_node import tune_gc
                tune_gc()  # as every node executable does
        except BaseException:
            self.stop()
            raise

    def _start_processes(self) -> None:
        cfg = config_dir()
        env = ros_env(self.domain_id)
        for exe, stem, short in NODE_EXECUTABLES:
            values = dict(self.params.get('*', {}))
            values.update(self.params.get(short, {}))
            if short in self.replace:  # the user's own node: its command, the -p overrides
                cmd = list(self.replace[short]) + ['--ros-args']
                values = dict(self.params.get('*', {}))
            else:
                cmd = [sys.executable, '-m', f'ceva_ros.nodes.{exe}', '--ros-args',
                       '--params-file', os.path.join(cfg, f'{stem}.yaml')]
            for name, value in values.items():
                cmd += _ros_arg(name, value)
            cmd += ['-r', f'__ns:={self.namespace}']
            self.log(f'start {exe}')
            self.procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                               stderr=subprocess.PIPE, text=True))

    def _dead(self) -> List[str]:
        out = []
        for (exe, _, _), p in zip(NODE_EXECUTABLES, self.procs):
            if p.poll() is not None:
                err = p.stderr.read() if p.stderr else ''
                out.append(f'{exe} exited {p.returncode}: {err.strip()[-500:]}')
        return out

    def _wait_ready(self) -> None:
        from ceva_ros.ros.lockstep import spin_until
        n = len(NODE_EXECUTABLES)

        def ready():
            if self.procs and self._dead():
                return True
            if not self.collector.matched():
                return False
            if self.clock is not None and self.bus is None:
                if self.clock._step_pub.get_subscription_count() < n:
                    return False
            return self._extra_subscribed()
        ok = spin_until(self.executor, ready, self.discovery_timeout_s)
        dead = self._dead() if self.procs else []
        if dead:
            raise RuntimeError('bench node(s) failed to start: ' + '; '.join(dead))
        if not ok:
            raise TimeoutError(f'graph not matched after {self.discovery_timeout_s:g} s '
                               '(discovery): check ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE')

    def _extra_subscribed(self) -> bool:
        """Return True when every 1 kHz signal has its ``extra_subscribers`` (a recorder)."""
        if not self.extra_subscribers:
            return True
        ns = self.namespace.rstrip('/')
        for t in topics.TOPICS.values():
            if t.qos != 'signal':
                continue
            # the graph's own subscribers, the collector's (none through DDS on the bus), and
            # the extra ones
            want = self.extra_subscribers
            if self.bus is None:
                want += sum(1 for n in t.subscribers if n in GRAPH_NODES) + (t.key in self.watch)
            if self.collector.count_subscribers(f'{ns}/{t.name}') < want:
                return False
        return True

    def stop(self) -> None:
        """Stop every node (SIGINT to processes, then SIGKILL after a bounded wait)."""
        import rclpy
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(2)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for n in self.nodes + [self.collector, self.clock, self.scheduler]:
            if n is not None:
                n.destroy_node()
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        self.procs, self.nodes = [], []
        self.collector = self.clock = self.scheduler = self.executor = self.context = None

    # -- running --------------------------------------------------------------------------------
    def samples_for_cycles(self, cycles: int) -> int:
        """Return the number of samples covering ``cycles`` cycles after the ECU's offset."""
        sc = self.scenario
        cyc = int(round(120.0 / sc.rpm / sc.sample_time_s))
        offset = self.params['ecu_timing_generator'].get('start_offset_s',
                                                         EcuConfig().start_offset_s)
        return int(round(offset / sc.sample_time_s)) + cycles * cyc + 5

    def run(self, samples: Optional[int] = None, timeout_s: Optional[float] = None,
            progress=None) -> None:
        """Run ``samples`` samples (default: the scenario's cycles) and collect them."""
        from rclpy.clock import Clock, ClockType
        from ceva_ros.ros.lockstep import spin_until
        n = samples if samples is not None else self.samples_for_cycles(self.scenario.cycles)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        t0 = steady.now().nanoseconds
        budget = timeout_s if timeout_s is not None else max(
            60.0, n * self.scenario.sample_time_s * 20.0)
        if self.mode == 'lockstep':
            chunk = 500
            done = 0
            while done < n:
                step = min(chunk, n - done)
                future = self.clock.run(step)
                left = budget - (steady.now().nanoseconds - t0) / 1e9
                self.executor.spin_until_future_complete(future, timeout_sec=max(left, 0.1))
                if not self.clock.done:
                    raise TimeoutError(f'lockstep stalled at step {self.clock.k}: missing '
                                       f'acks from {sorted(self.clock.missing())}')
                done += step
                if progress is not None:
                    progress(done, n)
            spin_until(self.executor, lambda: all(self.collector.count(k) >= n
                                                  for k in self.watch), 20.0)
            self.k0 = self.clock.k0
        else:
            # real time: the nodes tick on their own; collect until every watched signal has
            # n samples past the first sample all of them share
            stores = [self.collector.raw[k] for k in self.watch]

            def enough():  # O(1) per signal: dicts keep insertion (= arrival) order
                if self.k0 is None:
                    if not all(stores):
                        return False
                    self.k0 = max(next(iter(st)) for st in stores)
                return all(next(reversed(st)) - self.k0 + 1 >= n for st in stores)
            last = [0]

            def enough_with_progress():
                ok = enough()
                got = self.collector.count(self.watch[0])
                if progress is not None and got - last[0] >= 1000:
                    last[0] = got
                    progress(min(got, n), n)
                return ok

            def wait(condition, timeout_s):
                if self.scheduler is not None and self.scheduler.drives_executor:
                    return self.scheduler.spin(self.executor, condition, timeout_s)
                return spin_until(self.executor, condition, timeout_s, step_s=0.05)
            if not wait(enough_with_progress, budget):
                raise TimeoutError(f'real-time graph delivered too few samples in {budget:g} s')
            # let one more diagnostics period arrive
            wait(lambda: len(self.collector.diag) >= len(NODE_EXECUTABLES), 3.0)
        self.samples_run = n
        self.wall_s = (steady.now().nanoseconds - t0) / 1e9

    # -- results --------------------------------------------------------------------------------
    def trace(self) -> Dict[str, Any]:
        """
        Return the collected samples as an offline-bench trace and the plant's events.

        Sample indices are those of the wire (stamps).

        Samples missing in real time are filled with the last value received (and counted).
        """
        if set(self.watch) != set(WATCHED):
            raise ValueError('parameter watch: the trace needs every signal of WATCHED')
        ts = self.scenario.sample_time_s
        k0 = self.k0 or 0
        n = self.samples_run
        d = self.collector.data
        last = dict.fromkeys(WATCHED)
        missing = dict.fromkeys(WATCHED, 0)
        rows, events = [], []
        for k in range(k0, k0 + n):
            for key in WATCHED:
                if k in d[key]:
                    last[key] = d[key][k]
                else:
                    missing[key] += 1
            if any(last[key] is None for key in WATCHED):
                continue
            cmd = last['servo_command'][2][0]
            ecu = last['ecu_desired'][0]
            vs = last['valve_state']
            st = last['controller_status'][0]
            do = last['open_detector_state'][0]
            dc = last['close_detector_state'][0]
            fresh_o = k in d['open_detector_state'] and do[4] > 0.5
            fresh_c = k in d['close_detector_state'] and dc[4] > 0.5
            rows.append({
                'k': k, 't': k * ts, 'oil_temp_c': vs[0][6], 'lift': vs[0][0],
                'velocity': vs[1][0] if vs[1] else 0.0, 'command_v': cmd,
                'b_hat': last['b_hat'][0][0], 'K': int(st[0]), 'adv_open': int(st[1]),
                'adv_close': int(st[2]), 'contact_open': do[0] > 0.5,
                'contact_close': dc[0] > 0.5,
                'elapsed_open': do[1] if fresh_o else math.nan,
                'elapsed_close': dc[1] if fresh_c else math.nan,
                'ecu_cycle': int(ecu[2]), 'ecu_open_cmd': int(ecu[3]),
                'ecu_close_cmd': int(ecu[4]), 'rpm_limited': st[8] > 0.5,
                'saturated': st[9] > 0.5})
            if k in d['valve_state']:
                v = d['valve_state'][k][0]
                if v[7] >= 0.0:
                    events.append({'kind': 'full_lift_time_s', 'time': v[7], 'k': k,
                                   'landing': math.nan})
                if v[8] >= 0.0:
                    events.append({'kind': 'seat_time_s', 'time': v[8], 'k': k,
                                   'landing': v[9]})
                elif v[9] > 0.0:
                    events.append({'kind': 'impact', 'time': k * ts, 'k': k, 'landing': v[9]})
        return {'rows': rows, 'events': events, 'missing': missing}

    def cycles(self) -> List[Dict[str, Any]]:
        """Per-cycle results, computed as the offline bench computes them."""
        tr = self.trace()
        return evaluate_cycles(tr['rows'], tr['events'], self.reference,
                               self.scenario.sample_time_s)

    def timing(self) -> Dict[str, Dict[str, float]]:
        """Per node: achieved rate, late ticks, period deviation p99 (from /diagnostics)."""
        out = {}
        for name, windows in sorted(self.collector.diag.items()):
            if not windows:
                continue
            rates = [float(w.get('achieved_rate_hz', 'nan')) for w in windows]
            p99 = [float(w.get('period_dev_p99_ms', 'nan')) for w in windows]
            out[name] = {
                'rate_hz': rates[-1] if len(rates) < 3 else float(
                    sorted(rates[1:])[len(rates[1:]) // 2]),
                'late_ticks': int(windows[-1].get('late_ticks', 0)),
                'period_dev_p99_ms': max(p99[1:] or p99),
                'inputs_refused': int(windows[-1].get('inputs_refused', 0)),
                'faults': windows[-1].get('faults', ''),
            }
        return out

    def report(self, settle: int = 0) -> Dict[str, Any]:
        """Return the JSON report of ``ceva-bench run``."""
        cycles = self.cycles()
        keys = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms',
                'closing_elapsed_ms', 'K', 'b_hat', 'landing_velocity_mps')
        tr_missing = self.trace()['missing']
        summary = summarize(cycles, settle)
        summary.update({
            'mode': self.mode, 'single_process': self.single_process,
            'samples': self.samples_run, 'wall_s': self.wall_s,
            'samples_per_s': self.samples_run / self.wall_s if self.wall_s else math.nan,
            'missing_samples': tr_missing,
        })
        return {
            'scenario': self.scenario.to_dict() | {'mode': self.mode,
                                                   'single_process': self.single_process,
                                                   'namespace': self.namespace},
            'reference': {'opening_time_ms': self.reference.opening_time_s * 1e3,
                          'closing_time_ms': self.reference.closing_time_s * 1e3,
                          'opening_elapsed_ms': self.reference.opening_elapsed_s * 1e3,
                          'closing_elapsed_ms': self.reference.closing_elapsed_s * 1e3},
            'cycles': [{k: c[k] for k in keys} | {'cycle': c['cycle'],
                                                  'oil_temp_c': c['oil_temp_c']}
                       for c in cycles],
            'summary': summary,
            'timing': self.timing(),
        }


def run_graph(scenario: Scenario, mode: str = 'lockstep', single_process: bool = False,
              **kwargs) -> Dict[str, Any]:
    """Start the graph, run the scenario's cycles, stop it, and return the report."""
    settle = kwargs.pop('settle', 0)
    progress = kwargs.pop('progress', None)
    with Graph(scenario, mode, single_process, **kwargs) as g:
        g.run(progress=progress)
        return g.report(settle)
