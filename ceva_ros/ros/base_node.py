"""
The common shell of every bench node: parameters, inputs, outputs, ticks, faults, diagnostics.

A node of the bench is a thin :class:`CevaNode` subclass: it declares its core's ParamSpecs,
builds the core object, registers its inputs (:meth:`CevaNode.add_input`) and outputs
(:class:`ceva_ros.ros.wires.JointOutput`), calls :meth:`CevaNode.start` and implements
:meth:`CevaNode.on_tick` (called once per sample ``k`` with ``t = (k - k_origin) * Ts``, the
sample time of eqs (1)-(15) with ``T = Ts``).

Every node belongs to a process group (:class:`ceva_ros.ros.group.ProcessGroup`): the nodes of
one process, ticked by one sample clock (:mod:`ceva_ros.ros.timesource`: wall clock in real
time, data-driven in lockstep), exchanging their messages in-process after each sample and
with other processes through DDS. A node built without a group is a group of one (what its
own executable runs). The jobs around the node are split by module: the sample timebase
(:mod:`ceva_ros.ros.timebase`), inputs and outputs (:mod:`ceva_ros.ros.wires`), diagnostics
(:mod:`ceva_ros.ros.diagnostics`) and the process runner (:mod:`ceva_ros.ros.runner`).
"""

import signal
import time
from typing import Any, Callable, Dict, Iterable, List, Optional

from ceva_ros.core.monitors import WireMonitor, WireMonitorConfig
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.plugins import block_param_specs, load_block_class, PluginError
from ceva_ros.core.topology import inputs_of
from ceva_ros.ros import topics
from ceva_ros.ros.codec import DiagnosticArrayCodec, finite, InputRefused, joint_values
from ceva_ros.ros.diagnostics import (Faults, Histogram, node_status, NodeSnapshot,
                                      status_fields)
from ceva_ros.ros.duplicates import live_nodes_named, live_publishers
from ceva_ros.ros.faults import node_fault_specs, NodeFaults
from ceva_ros.ros.group import GROUP_PARAMS, ProcessGroup
from ceva_ros.ros.params import SpecParameters
from ceva_ros.ros.runner import run_node, tune_gc
from ceva_ros.ros.timebase import NS_PER_S, stamp_ns, stamp_of, Timebase
from ceva_ros.ros.timemode import time_mode
from ceva_ros.ros.wires import Input, JointOutput
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ['BASE_SPECS', 'CevaNode', 'finite', 'GROUP_PARAMS', 'Input', 'InputRefused',
           'joint_values', 'JointOutput', 'NS_PER_S', 'run_node', 'stamp_ns', 'stamp_of',
           'tune_gc']

#: Node-level parameters every bench node declares (besides its core's). Those marked "group"
#: configure the node's process group and its sample clock: every node of a group must agree
#: (they normally come from one ``-p`` or params file for the whole process).
BASE_SPECS = (
    ParamSpec('Ts', 1e-3, 's', 'group: sample time Ts (Table 1)', low=1e-5, high=1.0,
              read_only=True),
    ParamSpec('lockstep', False, '1', 'group: lockstep (simulated time; a sample runs once '
              'every input of the previous one has arrived) instead of the wall clock',
              read_only=True),
    ParamSpec('start_at_s', 0.0, 's', 'group: -1 holds the first sample until this is set at '
              'run time; 0 starts at once; t > 0 (real time) starts on the first sample at or '
              'after wall time t (s since the epoch), so that processes start on one sample',
              low=-1.0, high=1e10),
    ParamSpec('start_sample', 0, '1', 'group, lockstep: the first sample k0 (-1: join a graph '
              'that runs already, at the sample its other groups wait for)', low=-1,
              high=2 ** 62, read_only=True),
    ParamSpec('samples', 0, '1', 'group: stop after this many samples (0: never)',
              low=0, high=2 ** 62, read_only=True),
    ParamSpec('lockstep_window', 8, '1', 'group, lockstep: a group without inputs from other '
              'processes runs at most this many samples ahead of its consumers', low=1,
              high=50, read_only=True),
    ParamSpec('publish_clock', True, '1', 'group, lockstep: the group hosting the plant '
              'emulator publishes /clock (use_sim_time)', read_only=True),
    ParamSpec('spin_margin_s', 3e-4, 's', 'group, real time: wait for a sample serving the '
              'executor until this long before it, then busy-wait (0: a plain Ts timer)',
              low=0.0, high=1e-3, read_only=True),
    ParamSpec('max_catch_up_samples', 5, '1', 'group, real time: run up to this many samples '
              'late, back to back, before skipping them', low=0, high=100, read_only=True),
    ParamSpec('input_wait_s', 0.0, 's', 'group, real time: at sample k, wait up to this long '
              'for the cross-process inputs of k - 1 before running with what is there (0: '
              'sample the inputs at k * Ts, as the MicroAutoBox does)', low=0.0, high=5e-4,
              read_only=True),
    ParamSpec('lead_s', 8e-4, 's', 'group, real time: run sample k up to this long before '
              'k * Ts as soon as every cross-process input of k - 1 has arrived (sample k of '
              'a block depends only on its inputs of k - 1: the same values, computed ahead; '
              'its stamp stays k * Ts); 0: every sample at k * Ts', low=0.0, high=9e-4,
              read_only=True),
    ParamSpec('cable_layout', '', '1', "group: the layout of the graph's process groups (a "
              'preset such as bench, or groups separated by ":" of blocks separated by ","); '
              'a group that sends two or more wires to the others sends them as one message '
              'per sample on its cable _cable/<its first block> and takes theirs from theirs '
              '(every group of the graph must give the same one); empty: no cables, every '
              'wire on its own topic', read_only=True),
    ParamSpec('input_timeout_s', 0.02, 's', 'real time: an input not refreshed for this long '
              "(wall time, and as many of the node's own ticks) is stale", low=0.0, high=10.0,
              low_exclusive=True),
    ParamSpec('max_stamp_ahead_s', 0.01, 's', "a message stamped ahead of the receiver's "
              'clock by more than this is refused', low=0.0, high=10.0),
    ParamSpec('diagnostics_period_s', 1.0, 's', 'period of /diagnostics (steady time)',
              low=0.01, high=60.0, read_only=True),
    ParamSpec('faults_file', '', '1', 'a scenario file of injected faults (YAML: fault, '
              'start_s, duration_s, target, parameters; ceva_ros.core.faults.load_faults): '
              'the node applies what concerns it; empty: none', read_only=True),
    ParamSpec('sample_log_dir', '', '1', 'group: a directory the process group records its '
              'wires to by sample (what its nodes publish and take; the report and the bag of '
              'a run come from these records); empty: not recorded', read_only=True),
    ParamSpec('sample_log_flush_samples', 250, 'samples', 'group: the sample log of a process '
              'group writes a chunk to its file every this many samples (fewer: a reader, such '
              'as a live view, sees the samples sooner, at about 50 us of the loop per chunk)',
              low=1, high=100_000, read_only=True),
    ParamSpec('stop_at_run_end', True, '1', "end the node's process (as on SIGINT) when "
              'the bench run it belongs to ends (bench/end, published by ceva-bench run and '
              'the harness); false: run on', read_only=True),
    ParamSpec('late_tick_margin_s', 1e-3, 's', 'a tick whose period exceeds Ts by more than '
              'this counts as late', low=0.0, high=1.0),
)

#: The parameter of a step node that names a user's block class to run instead of the
#: block's built-in step (:mod:`ceva_ros.core.plugins`); empty: the built-in step.
BLOCK_CLASS_SPEC = ParamSpec(
    'block_class', '', '1', "a user's block class that takes this block's place: "
    'path/file.py:Class, package.module:Class or an entry point of ceva_ros.blocks '
    "(ceva_ros.core.plugins); empty: the block's own step", read_only=True)

#: /diagnostics on change: at most one extra publication per this many ns of steady time.
DIAG_ON_CHANGE_NS = 50_000_000
#: The phase between the periodic /diagnostics of two nodes of one process group (s).
DIAGNOSTICS_STAGGER_S = 0.1

#: Lockstep: a sample that has waited this long (s of wall time) for an input of a node is a
#: fault of that node (``lockstep_stalled``), so that a dead producer shows in the health view.
LOCKSTEP_STALL_S = 5.0

#: Node-level parameters that may change at run time.
BASE_SETTABLE = ('input_timeout_s', 'late_tick_margin_s', 'max_stamp_ahead_s', 'start_at_s')


class CevaNode(Node):
    """
    Common node shell (see the module docstring); subclasses implement :meth:`on_tick`.

    ``block``: the block of :mod:`ceva_ros.core.wiring` the node stands for (a subclass sets
    it; a user's own controller that takes the timing controller's place says
    ``'timing_controller'``). ``group``: the process group (default: a group of one).
    ``core_specs`` are the ParamSpecs of the wrapped core, ``node_specs`` extra node-level ones;
    ``settable`` names those a running node applies (:meth:`on_parameter`), all others are
    declared read-only. ``self.params`` holds the checked values after construction.
    """

    block: Optional[str] = None
    #: True for a node whose block a user's block class may take (``block_class``)
    pluggable = False
    #: what the user's block class raised (None: it never did); the node is in its safe state
    #: (:meth:`tick_safe`) for the rest of the run
    block_failure = None

    def __init__(self, node_name: str, core_specs: Iterable[ParamSpec] = (),
                 node_specs: Iterable[ParamSpec] = (), settable: Iterable[str] = (),
                 group=None, block: Optional[str] = None, **kwargs):
        super().__init__(node_name, **kwargs)
        if block is not None:
            self.block = block
        if group is None:
            group = ProcessGroup([self.block] if self.block else [], private=True)
        self.group = group
        fault_specs = node_fault_specs(self.block, inputs_of(self.block) if self.block else [])
        specs = list(BASE_SPECS) + list(node_specs) + list(core_specs) + fault_specs
        #: the user's block class the node runs (``block_class``; None: the built-in step)
        self.block_class = None
        if self.pluggable:
            specs += [BLOCK_CLASS_SPEC] + self._block_class_specs({s.name for s in specs})
        self._params = SpecParameters(
            self, specs, tuple(BASE_SETTABLE) + tuple(settable) +
            tuple(s.name for s in fault_specs), self._on_param_change, self.check_parameter)
        self.params: Dict[str, Any] = self._params.values
        self.timebase = Timebase(self.params['Ts'])
        self.Ts: float = self.timebase.Ts
        self.ts_ns: int = self.timebase.ts_ns
        #: real time or lockstep (:mod:`ceva_ros.ros.timemode`), chosen once
        self.mode = time_mode(self.params['lockstep'])
        self.lockstep: bool = self.mode.lockstep
        self.input_timeout_ns = int(self.params['input_timeout_s'] * NS_PER_S)
        self.late_margin_ns = int(self.params['late_tick_margin_s'] * NS_PER_S)
        self.ahead_ns = int(self.params['max_stamp_ahead_s'] * NS_PER_S)
        if self.mode.sim_time:
            self.set_parameters([Parameter('use_sim_time', value=True)])
        self.fqn = self.get_fully_qualified_name()
        self.inputs: Dict[str, Input] = {}
        self.outputs: Dict[str, Any] = {}
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Sample bookkeeping.
        self.k: Optional[int] = None
        self.ticks = 0
        self.late_ticks = 0
        self.skipped_samples = 0
        self._period_dev_ns: List[int] = []
        self.period_hist = Histogram()  # the run's period deviations
        self._window_ticks = 0
        self._window_start = time.monotonic_ns()
        self._diag_refused = self._diag_late = 0  # counts at the last snapshot
        self.faults = Faults(self.get_logger(), on_raise=self._fault_raised)
        #: /diagnostics on change: a new fault is published at the end of the tick (at most
        #: every DIAG_ON_CHANGE_NS; one raised sooner goes out at the first tick after that)
        self._diag_pending = False
        self._diag_changed_ns = 0
        self._diag_publishing = False
        #: Conditions worth a WARN on /diagnostics that are not faults (name -> text).
        self.warnings: Dict[str, str] = {}
        self.tick_errors = 0
        self.tick_steady_ns = 0
        self.k_origin: Optional[int] = None
        #: steady time of the node's first tick (the start of its never-arrived grace)
        self.first_tick_steady_ns: Optional[int] = None
        self.injected: Optional[NodeFaults] = None  # built at start(), once the inputs are
        self._started = False
        self._stall_k, self._stall_since = None, 0
        if self.params['stop_at_run_end']:  # the run's end ends the process (its runner)
            t = topics.topic('run_end')
            self.create_subscription(t.msg_type, t.name, self._on_run_end, t.sub_qos())
        self._diag_pub = self.create_publisher(
            DiagnosticArray, topics.topic('diagnostics').name, topics.DIAGNOSTICS_QOS)
        # the nodes of a group publish at staggered phases of the period (node i of the group
        # DIAGNOSTICS_STAGGER_S x i later), so that no sample serves all of them at once
        phase = len(group.nodes) * DIAGNOSTICS_STAGGER_S
        period = self.params['diagnostics_period_s']
        self._diag_timer = self.create_timer(period, self.publish_diagnostics,
                                             clock=self._steady, autostart=not phase)
        if phase:
            def begin():  # (once: cancelled, not destroyed inside its own callback)
                self._diag_begin.cancel()
                self._diag_timer.reset()
            self._diag_begin = self.create_timer(phase % period, begin, clock=self._steady)
        group.add(self)

    def _block_class_specs(self, taken) -> List[ParamSpec]:
        """Load the ``block_class`` given to this node, if any; return the parameters it adds."""
        # ``-p NODE.block_class:=SPEC`` names one node of a group process (a plain ``-p``
        # applies to all of them); ``block_class`` in the node's params-file section, or
        # given to this node alone, works as well
        ov = self._parameter_overrides
        given = ov.get(f'{self.get_name()}.block_class') or ov.get('block_class')
        spec = str(given.value) if given is not None and given.value else ''
        if not spec:
            return []
        ov['block_class'] = Parameter('block_class', value=spec)  # (what the node declares)
        cls = load_block_class(spec, self.block)  # PluginError: one line naming the spec
        own = list(block_param_specs(cls))
        clash = sorted(s.name for s in own if s.name in taken)
        if clash:
            raise PluginError(f'{spec}: PARAMS declares {", ".join(clash)}, which the '
                              f'{self.block} node declares already (choose other names)')
        self.block_class = cls
        return own

    # --- building blocks for subclasses ---------------------------------------------------------
    def add_input(self, key: str, parse: Callable[[Any], Any], default: Any,
                  required: bool = True, safe_state: str = '',
                  fault: Optional[str] = None) -> Input:
        """
        Take topic ``key`` of :mod:`topics` as an input; returns the :class:`Input`.

        ``safe_state``: what the node does while the input is lost (stale after it arrived
        once, real time); the fault ``fault`` (default ``<key>_lost``) says so at ERROR on
        /diagnostics until the input is back.
        """
        inp = Input(self, key, parse, default, required)
        inp.fault = fault or f'{key}_lost'
        inp.safe_state = safe_state
        self.inputs[key] = inp
        return inp

    def add_output(self, key: str):
        """Create the (DDS only) publisher of a non-signal topic ``key`` with its QoS."""
        t = topics.topic(key)
        pub = self.create_publisher(t.msg_type, t.name, t.pub_qos)
        self.outputs[key] = pub
        return pub

    def core_values(self, specs: Iterable[ParamSpec], prefix: str = '',
                    fixed: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
        """
        Return the checked values of a core's specs (declared as ``prefix + name``).

        ``fixed`` supplies values the node sets itself (e.g. ``sample_time_s`` = ``Ts``).
        """
        out = {}
        for spec in specs:
            if fixed and spec.name in fixed:
                out[spec.name] = fixed[spec.name]
            else:
                out[spec.name] = self.params[prefix + spec.name]
        return out

    def set_fault(self, name: str, text: str) -> None:
        """Raise an active fault (reported at ERROR on /diagnostics until cleared)."""
        self.faults.set(name, text)

    def clear_fault(self, name: str) -> None:
        """Clear an active fault."""
        self.faults.clear(name)

    def start(self) -> None:
        """Start ticking (call at the end of the subclass constructor)."""
        if self._started:
            return
        self._started = True
        self._params.running = True
        self.injected = NodeFaults(self)
        #: the inputs the node takes at each tick (the group hands the linked ones over)
        self.takes = tuple(self.inputs.values())
        timeout = max(1, int(round(self.input_timeout_ns / self.ts_ns)))
        for inp in self.inputs.values():
            # the wire monitor: as the time mode says (cross-process wires in lockstep, exact
            # there: real time has its late samples counted instead), and any wire with
            # injected faults
            if self.mode.monitors_wire(inp) or inp.wire_faults is not None:
                inp.monitor = WireMonitor(inp.topic.key, WireMonitorConfig(
                    timeout_samples=timeout))
        if self.group.private:
            self.group.start()

    # --- to implement ---------------------------------------------------------------------------
    def on_tick(self, k: int, t: float) -> None:
        """
        Compute and publish sample ``k`` from ``self.inputs[...].value``.

        ``k`` is the wire sample index (stamps are ``k * Ts``); ``t = (k - k_origin) * Ts`` is
        the core's time, counted from the node's first sample (lockstep: ``start_sample``, 0
        by default, so the core sees exactly the offline bench's times). Sample indices on the
        wire are always wire indices: convert with :meth:`core_sample` / :meth:`wire_sample`.
        """
        raise NotImplementedError

    def core_sample(self, wire_k: int) -> int:
        """Sample index of the core's frame for a wire sample index."""
        return wire_k - self.k_origin

    def wire_sample(self, core_k: int) -> int:
        """Wire sample index for a sample index of the core's frame."""
        return core_k + self.k_origin

    def is_fresh(self, inp: Input) -> bool:
        """
        Whether ``inp.value`` is current at this tick.

        Lockstep: True once the input's publisher delivered a sample (the value is then exactly
        the one stamped ``k - 1``). Real time: a good message arrived within ``input_timeout_s``.
        """
        return self.mode.is_fresh(self, inp)

    def on_parameter(self, name: str, value: Any) -> None:
        """Apply an accepted run-time parameter change (override for node parameters)."""

    def check_parameter(self, name: str, value: Any) -> None:
        """
        Refuse a run-time value that is in range but not possible (override; ValueError).

        Called after the range check of the parameter's spec, before the change is applied, so
        a run-time change is validated as the start-up configuration is. (An override calls
        this one too: it checks the wires of the wire faults.)
        """
        if name.startswith('fault.') and name.endswith('.wires') and value:
            known = inputs_of(self.block) if self.block else ()
            for w in (x.strip() for x in str(value).split(',')):
                if w and w not in known:
                    raise ValueError(f'parameter {name}={value!r}: {w!r} is not an input of '
                                     f'{self.fqn}; allowed: {", ".join(known)}')

    def extra_diagnostics(self) -> List[tuple]:
        """Node-specific (key, value) pairs for /diagnostics (override)."""
        return []

    # --- the sample clock's calls ---------------------------------------------------------------
    def _steady_ns(self) -> int:
        # rclpy's STEADY_TIME clock is CLOCK_MONOTONIC: the same reading without a Time object
        return time.monotonic_ns()

    def check_stamp(self, k: int, ns: int) -> None:
        """
        Refuse (:class:`InputRefused`) a message of sample ``k`` stamped ``ns`` that cannot be.

        Ahead of the receiver's clock by more than ``max_stamp_ahead_s`` ('ahead of clock'; in
        lockstep the clock is the group's next sample, and a producer may lead it by the
        lockstep window), or, in real time, older than ``input_timeout_s`` ('stale').
        """
        self.mode.check_stamp(self, k, ns)

    def ready(self, k: int) -> bool:
        """Lockstep: True when every required input's sample ``k - 1`` has arrived."""
        if k == self.group.k0:
            return True
        for inp in self.inputs.values():
            if not inp.ready(k):
                return False
        return True

    def tick(self, k: int, steady_ns: int) -> None:
        """
        Run sample ``k``: account it, take every input's value of ``k - 1``, :meth:`on_tick`.

        ``steady_ns``: when the group's sample started (every node of a group accounts the
        period of the one sample clock that drives it).
        """
        if self.block_failure is not None:  # (a user's block class raised: its safe state)
            self.tick_safe(k)
            return
        mode = self.mode
        last = self.k
        if last is None:
            self.k_origin = k
            self.first_tick_steady_ns = steady_ns
        elif k > last + 1:
            self.skipped_samples += k - last - 1
        if mode.per_tick:
            mode.account_tick(self, steady_ns)  # (from the previous tick's tick_steady_ns)
        self.tick_steady_ns = steady_ns
        self.k = k
        self.ticks += 1
        self._window_ticks += 1
        for inp in self.takes:
            inp.take(k)
        if mode.per_tick:
            mode.watch_inputs(self, steady_ns)
        t = (k - self.k_origin) * self.Ts
        injected = self.injected
        if injected is not None:
            injected.update(k, t)
        try:
            self.on_tick(k, t)
        except Exception as exc:  # never crash: report and keep ticking
            self.tick_errors += 1
            self.on_tick_error(k, t, exc)
        else:
            if 'tick' in self.faults.active:
                self.clear_fault('tick')
        if self._diag_pending and steady_ns - self._diag_changed_ns >= DIAG_ON_CHANGE_NS:
            self._diag_changed_ns = steady_ns
            self._diag_pending = False
            self.publish_diagnostics()

    def tick_safe(self, k: int) -> None:
        """Run sample ``k`` in the node's safe state (a node whose block can raise overrides)."""

    def on_tick_error(self, k: int, t: float, exc: Exception) -> None:
        """Sample ``k`` raised ``exc``: the ``tick`` fault names it (a subclass may do more)."""
        self.set_fault('tick', f'{type(exc).__name__}: {exc}')

    # --- parameters -----------------------------------------------------------------------------
    def _on_param_change(self, name: str, value: Any) -> None:
        if name == 'input_timeout_s':
            self.input_timeout_ns = int(value * NS_PER_S)
        elif name == 'late_tick_margin_s':
            self.late_margin_ns = int(value * NS_PER_S)
        elif name == 'max_stamp_ahead_s':
            self.ahead_ns = int(value * NS_PER_S)
        elif name == 'start_at_s':
            self.group.set_start(value)
        elif name.startswith('fault.') and self.injected is not None:
            # a run-time injection starts at the next sample
            t = 0.0 if self.k is None else (self.k + 1 - self.k_origin) * self.Ts
            self.injected.rebuild(t)
            timeout = max(1, int(round(self.input_timeout_ns / self.ts_ns)))
            for inp in self.inputs.values():
                if inp.wire_faults is not None and inp.monitor is None:
                    inp.monitor = WireMonitor(inp.topic.key, WireMonitorConfig(
                        timeout_samples=timeout))
            if self.group.clock is not None:  # (a wire with faults now takes its buffer)
                self.group.relink()
        self.on_parameter(name, value)

    # --- diagnostics ----------------------------------------------------------------------------
    def refused_total(self) -> int:
        """Messages refused on every input, all reasons."""
        return sum(inp.refused_total for inp in self.inputs.values())

    def snapshot(self, now_steady_ns: Optional[int] = None) -> NodeSnapshot:
        """
        Return what the node says of itself for the window that ends now, and start the next.

        The window's tick count and period deviations (and each input's latencies) start
        again here; the run-wide counters and histograms go on.
        """
        now = time.monotonic_ns() if now_steady_ns is None else now_steady_ns
        rate = self._window_ticks * 1e9 / max(now - self._window_start, 1)
        self._window_ticks, self._window_start = 0, now
        devs, self._period_dev_ns = tuple(self._period_dev_ns), []
        inputs = tuple(inp.snapshot(now) for inp in self.inputs.values())
        late = sum(i.late for i in inputs)
        refused = self.refused_total()
        new_refused, new_late = refused - self._diag_refused, late - self._diag_late
        self._diag_refused, self._diag_late = refused, late
        group = self.group
        nxt, waiting = self.mode.snapshot(self)
        return NodeSnapshot(
            fqn=self.fqn, namespace=self.get_namespace(), lockstep=self.lockstep,
            group=','.join(group.member_names()), Ts=self.timebase.Ts, k=self.k,
            ticks=self.ticks, rate_hz=rate, late_ticks=self.late_ticks,
            skipped_samples=self.skipped_samples, period_devs_ns=devs,
            period_p99_run_ms=self.period_hist.percentile_ms(0.99), refused_total=refused,
            new_refused=new_refused, new_late=new_late,
            faults_active=tuple(sorted(self.faults.active)), faults_text=self.faults.text(),
            faults_in_window=tuple(self.faults.take_window()),
            fault_events=self.faults.events, warnings=tuple(sorted(self.warnings.items())),
            tick_errors=self.tick_errors, inputs=inputs,
            published=tuple((out.topic.name, out.published) for out in self.outputs.values()
                            if getattr(out, 'published', None) is not None) + (
                ((group.cable_out.topic.name, group.cable_out.sent),)
                if group.cable_out is not None and group.host is self else ()),
            lockstep_next_sample=nxt, lockstep_waiting_for=waiting,
            extra=tuple(self.extra_diagnostics()))

    def diagnostic_status(self):
        """Return the node's DiagnosticStatus (what /diagnostics carries) of a new snapshot."""
        return node_status(self.snapshot())

    def check_clashes(self) -> None:
        """
        Faults for what must be unique in a domain (checked every diagnostics period).

        ``second_publisher``: a 1 kHz wire of this node (out or in) has more than one
        publisher (another node publishes it: a second graph in this namespace and domain, or
        a user's node beside the bench's); ``duplicate_node``: another node has this node's
        fully qualified name; ``second_lockstep_graph``: more than one publisher of ``/clock``
        in lockstep (another lockstep graph in this domain). Each clears when the other one is
        gone. A killed process of this host does not count from its death on (its endpoints
        stay in discovery until its lease runs out, 3 s with ``config/fastdds.xml``, but are
        traced to its process: :func:`ceva_ros.ros.duplicates.live_publishers`), so a
        restarted process is not taken for a second writer beside its predecessor.
        """
        wires = [(o.topic.name, o.resolved, self.count_publishers(o.resolved))
                 for o in self.outputs.values() if isinstance(o, JointOutput)]
        wires += [(i.topic.name, i.resolved, i.subscription.get_publisher_count())
                  for i in self.inputs.values() if i.subscription is not None]
        # (more than one in the graph: leave out a killed predecessor's ghost writers)
        wires = [(name, n if n <= 1 else live_publishers(self, resolved))
                 for name, resolved, n in wires]
        many = sorted({f'{name} ({n} publishers)' for name, n in wires if n > 1})
        if many:
            self.set_fault('second_publisher', 'more than one publisher on ' + ', '.join(many))
        else:
            self.clear_fault('second_publisher')
        me = (self.get_name(), self.get_namespace())
        if sum(1 for n in self.get_node_names_and_namespaces() if n == me) > 1 and \
                live_nodes_named(self, *me) > 1:
            self.set_fault('duplicate_node', f'another node is named {self.fqn}')
        else:
            self.clear_fault('duplicate_node')
        self.mode.check_graph(self)

    def check_stall(self) -> None:
        """
        Lockstep: ``lockstep_stalled`` while the group's next sample waits for this node's input.

        Raised once the sample has waited :data:`LOCKSTEP_STALL_S` (a producer that died or
        never started: simulated time stands still, nothing moves the valve), naming the
        inputs; cleared when the sample runs. Checked every diagnostics period.
        """
        clock = self.group.clock
        if clock is None:
            return
        k = self.group.next_sample()
        now = time.monotonic_ns()
        if k != self._stall_k:
            self._stall_k, self._stall_since = k, now
            self.clear_fault('lockstep_stalled')
            return
        if k is None or clock.held or clock.done or k == self.group.k0:
            return
        missing = self.group.missing_inputs(self, k)
        if missing and now - self._stall_since >= LOCKSTEP_STALL_S * 1e9:
            text = (f'sample {k} has waited more than {LOCKSTEP_STALL_S:g} s for '
                    f'{", ".join(missing)}')
            since = self.tick_steady_ns or 0  # refused while this sample waits
            ahead = [i for i in self.inputs.values() if not i.ready(k) and
                     i.ahead_sample is not None and i.ahead_ns >= since]
            if ahead:  # a process started plainly into a lockstep graph that runs already
                i = max(ahead, key=lambda i: i.ahead_sample)
                text += (f'; {i.topic.name} comes stamped at sample {i.ahead_sample}, refused as '
                         'ahead of this group: a lockstep graph runs already, start this '
                         'process with start_sample:=-1 to join it')
            self.set_fault('lockstep_stalled', text)
        elif not missing:
            self.clear_fault('lockstep_stalled')

    def _on_run_end(self, msg) -> None:
        """
        ``bench/end``: the run is over; stop this process as SIGINT does (once).

        Only a process whose SIGINT handler is its own (the process runner's: ``ros2 run``,
        the group executables, the examples) is stopped; in a Python process that keeps
        Python's default handler (a harness, a test) SIGINT would be a KeyboardInterrupt.
        """
        if getattr(self, '_run_ended', False):
            return
        self._run_ended = True
        handler = signal.getsignal(signal.SIGINT)
        if handler in (signal.default_int_handler, signal.SIG_DFL, signal.SIG_IGN, None):
            return
        self.get_logger().info(f'the run ended at sample {msg.data}: stopping')
        signal.raise_signal(signal.SIGINT)

    def _fault_raised(self, name: str) -> None:
        """
        Fault ``name`` was raised: /diagnostics goes out at the end of the node's tick.

        (At the end of the sample, so that the status shows what the node did about it, e.g.
        the plant de-energised; at most every ``DIAG_ON_CHANGE_NS``.)
        """
        self._diag_pending = True

    def publish_diagnostics(self) -> None:
        """Publish the DiagnosticArray on /diagnostics."""
        if self._diag_publishing:
            return
        self._diag_publishing = True
        try:
            self._publish_diagnostics()
        finally:
            self._diag_publishing = False

    def _publish_diagnostics(self) -> None:
        try:
            self.check_clashes()  # (and the time mode's own checks: the lockstep stall)
            sec, nsec = divmod(self.get_clock().now().nanoseconds, 1_000_000_000)
            self._diag_pub.publish(DiagnosticArrayCodec.pack(
                sec, nsec, [status_fields(self.snapshot())]))
        except Exception as exc:  # pragma: no cover - diagnostics never crash the node
            self.get_logger().error(f'diagnostics failed: {exc}')
