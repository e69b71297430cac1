"""
The common shell of every bench node: sample clock, inputs, stamping, diagnostics, lockstep.

A node of the bench is a thin :class:`CevaNode` subclass: it declares its core's ParamSpecs,
builds the core object, registers its inputs (:meth:`CevaNode.add_input`) and outputs, and
implements :meth:`CevaNode.on_tick` (called once per sample ``k`` with ``t = k * Ts``, the
sample time of eqs (1)-(15) with ``T = Ts``). The shell does the rest:

- **Sample clock.** Real time: a ``Ts`` timer on the node's clock; the sample index is
  ``k = round(now / Ts)``, so every node of a machine shares the same sample grid and a missed
  tick shows as a skipped sample. (All nodes in one process on a scheduled bus: one
  :class:`ceva_ros.ros.scheduler.SampleScheduler` timer ticks them all, same ``k``.)
  Lockstep: no timer; step ``k`` comes from the reliable ``/lockstep/step`` topic
  (:mod:`ceva_ros.ros.lockstep`) and runs once the inputs stamped ``k - 1`` of every input
  topic have arrived, then the node acknowledges it.
- **Stamping.** ``header.stamp = k * Ts`` exactly (integer nanoseconds). Sample indices carried
  in messages are wire indices too; the core's time starts at the node's first sample
  (:meth:`CevaNode.on_tick`).
- **Input validation.** A message that cannot be used (NaN, infinite, out of range, wrong
  channel names or array length, off the sample grid, out of order, stale) is refused and
  counted by topic and reason; the node keeps the last good value and never raises.
- **Staleness.** Real time: an input not refreshed within ``input_timeout_s`` is stale
  (``Input.fresh`` false); the node decides what that means (the plant de-energises its servo).
- **Diagnostics.** A ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` every
  ``diagnostics_period_s`` of steady (wall) time: achieved rate, late ticks, skipped samples,
  period deviation, inputs refused and stale, active faults.
"""

from collections import deque
import gc
import math
import os
import signal
import sys
import time
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

from builtin_interfaces.msg import Time
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.ros import topics
from ceva_ros.ros.codec import (
    InputRefused, JointCodec, read_stamp, SIGNAL_FIELDS, TimeReferenceCodec)
from ceva_ros.ros.params import SpecParameters
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState, TimeReference

NS_PER_S = 1_000_000_000

#: Node-level parameters every bench node declares (besides its core's).
BASE_SPECS = (
    ParamSpec('Ts', 1e-3, 's', 'sample time Ts of the node (Table 1)', low=1e-5, high=1.0,
              read_only=True),
    ParamSpec('lockstep', False, '1', 'lockstep mode: steps come from /lockstep/step under '
              'use_sim_time instead of a wall-clock timer', read_only=True),
    ParamSpec('input_timeout_s', 0.02, 's', 'real time: an input not refreshed for this long '
              "(wall time, and as many of the node's own ticks) is stale", low=0.0, high=10.0,
              low_exclusive=True),
    ParamSpec('diagnostics_period_s', 1.0, 's', 'period of /diagnostics (steady time)',
              low=0.01, high=60.0, read_only=True),
    ParamSpec('late_tick_margin_s', 1e-3, 's', 'a tick whose period exceeds Ts by more than '
              'this counts as late', low=0.0, high=1.0),
)

#: Lockstep: a node acknowledges every this many steps, and whenever it has run every step it
#: received (an ack of k means "all steps up to k done"; see ceva_ros.ros.lockstep).
LOCKSTEP_ACK_EVERY = 4

#: Node-level parameters that may change at run time.
BASE_SETTABLE = ('input_timeout_s', 'late_tick_margin_s')


# InputRefused (a message that cannot be used; str(exc) is the reason counted on /diagnostics)
# is defined in ceva_ros.ros.codec, whose decoder refuses too, and exported from here.

#: Index of each JointState array in a decoded tuple ``(sec, nsec, position, velocity, effort)``.
_FIELD_INDEX = {'position': 2, 'velocity': 3, 'effort': 4}


def stamp_of(k: int, ts_ns: int, out: Optional[Time] = None) -> Time:
    """Return (or fill ``out`` with) the stamp of sample ``k``: ``k * Ts`` in integer ns."""
    ns = k * ts_ns
    if out is None:
        out = Time()
    out.sec = ns // NS_PER_S
    out.nanosec = ns % NS_PER_S
    return out


def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def finite(x: float, what: str, low: float = -math.inf, high: float = math.inf) -> float:
    """Return ``x`` if finite and inside ``[low, high]``, else raise :class:`InputRefused`."""
    if not math.isfinite(x):
        raise InputRefused(f'non-finite {what}')
    if x < low or x > high:
        raise InputRefused(f'{what} out of range')
    return x


def joint_values(decoded, channels: Sequence[str], fld: str = 'position') -> Sequence[float]:
    """
    Values of a JointState carrier, checked against the topic's channel names.

    ``decoded`` is the ``(sec, nsec, position, velocity, effort)`` tuple of
    :meth:`ceva_ros.ros.codec.JointCodec.unpack` (whose names were checked already) or a
    ``JointState`` object. Raises :class:`InputRefused` for wrong names, wrong array length or
    a non-finite value.
    """
    if not isinstance(decoded, tuple):
        msg = decoded
        if list(msg.name) != list(channels):
            raise InputRefused('wrong names' if len(msg.name) == len(channels)
                               else 'wrong length')
        values = getattr(msg, fld)
    else:
        values = decoded[_FIELD_INDEX[fld]]
    if len(values) != len(channels):
        raise InputRefused('wrong length')
    isfinite = math.isfinite
    for v in values:
        if not isfinite(v):
            raise InputRefused('non-finite value')
    return values


class Input:
    """
    One input topic of a node: last good value, its sample index, refusals and lockstep buffer.

    ``parse(decoded)`` returns the value the node uses or raises :class:`InputRefused`; for a
    JointState signal ``decoded`` is the ``(sec, nsec, position, velocity, effort)`` tuple of
    :class:`ceva_ros.ros.codec.JointCodec` (the subscription is raw: no message objects), for
    other types the message.
    ``value`` is ``default`` until a good message arrives; ``value_sample`` is the wire sample
    index of ``value`` (None for the default). ``sample`` is the latest accepted stamp.
    """

    def __init__(self, node: 'CevaNode', key: str, parse: Callable[[Any], Any], default: Any,
                 lockstep_required: bool = True):
        self.node = node
        self.topic = topics.topic(key)
        self.parse = parse
        self.default = default
        self.value = default
        self.value_sample: Optional[int] = None
        self.sample: Optional[int] = None
        self.received_ns: Optional[int] = None
        self.received_tick = 0
        self.lockstep_required = lockstep_required
        self.refused: Dict[str, int] = {}
        self.accepted = 0
        self.stale_events = 0
        self.was_fresh = False
        self.buffer: Dict[int, Any] = {}
        self.subscription = None
        self.codec = None
        if self.topic.key in SIGNAL_FIELDS:
            self.codec = JointCodec(self.topic.channels, SIGNAL_FIELDS[self.topic.key])
        if node.bus is not None:
            node.bus.subscribe(node.resolve_topic_name(self.topic.name), self._on_msg)
        else:
            self.subscription = node.create_subscription(
                self.topic.msg_type, self.topic.name, self._on_msg,
                self.topic.sub_qos(node.lockstep), raw=self.codec is not None)

    @property
    def refused_total(self) -> int:
        """Messages refused on this input, all reasons."""
        return sum(self.refused.values())

    def refuse(self, reason: str) -> None:
        """Count one refused message."""
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def _on_msg(self, msg) -> None:
        node = self.node
        codec = self.codec
        kind = type(msg)
        try:
            if kind is tuple:  # a decoded bus sample (sec, nsec, position, velocity, effort)
                ns = msg[0] * NS_PER_S + msg[1]
            elif kind is bytes:
                sec, nsec = read_stamp(msg)
                ns = sec * NS_PER_S + nsec
            else:
                ns = stamp_ns(msg.header.stamp)
            ts_ns = node.ts_ns
            k, rem = divmod(ns + ts_ns // 2, ts_ns)
            if abs(rem - ts_ns // 2) > ts_ns // 10:
                raise InputRefused('stamp off the sample grid')
            if self.sample is not None and k <= self.sample:
                raise InputRefused('out of order')
            if not node.lockstep:
                if node.ros_now_ns() - ns > node.input_timeout_ns:
                    raise InputRefused('stale')
            if codec is not None and kind is not tuple:
                msg = codec.unpack(msg) if kind is bytes else codec.from_msg(msg)
            value = self.parse(msg)
        except InputRefused as exc:
            self.refuse(str(exc))
            return
        except Exception as exc:  # a malformed message never crashes the node
            self.refuse(f'unusable ({type(exc).__name__})')
            return
        self.accepted += 1
        self.sample = k
        if node.lockstep:
            self.buffer[k] = value
            if node._pending:
                node._lockstep_try()
        else:
            self.value = value
            self.value_sample = k
            self.received_ns = node._steady_ns()
            self.received_tick = node.ticks

    def fresh(self, now_steady_ns: int) -> bool:
        """
        Real time: True unless no good message arrived for ``input_timeout_s``.

        Stale needs both: ``input_timeout_s`` of wall time since the last good message, and
        the node's own ticks since then spanning ``input_timeout_s`` (``ticks * Ts``). A stall
        of the receiving process itself (every node of it frozen for tens of ms, then one late
        tick before the queued messages are taken) is therefore not taken for a lost sender;
        a sender that stopped is still caught after ``input_timeout_s`` of ticking.
        """
        if self.received_ns is None:
            return False
        node = self.node
        timeout = node.input_timeout_ns
        if now_steady_ns - self.received_ns <= timeout:
            return True
        return (node.ticks - self.received_tick) * node.ts_ns <= timeout


class JointOutput:
    """
    A preallocated ``sensor_msgs/JointState`` publisher of one :mod:`topics` signal.

    ``position`` / ``velocity`` / ``effort`` are the message's arrays (one entry per channel,
    zeros): a node writes ``out.position[i] = x`` and calls ``out.publish(k)``.
    """

    def __init__(self, node: 'CevaNode', key: str, fields: Sequence[str] = ('position',)):
        self.node = node
        self.topic = topics.topic(key)
        self.publisher = node.add_output(key)
        self.codec = JointCodec(self.topic.channels, fields)
        self._pack = self.codec.pack
        self._direct = node.bus is None
        n = len(self.topic.channels)
        self.msg = JointState(name=list(self.topic.channels))
        for f in fields:
            setattr(self.msg, f, [0.0] * n)
        self.position = self.msg.position
        self.velocity = self.msg.velocity
        self.effort = self.msg.effort

    def publish(self, k: int) -> None:
        """
        Stamp with ``k * Ts`` and publish.

        Through DDS as the CDR bytes of :class:`ceva_ros.ros.codec.JointCodec` (an ordinary
        JointState on the wire; no message object is serialized); on the in-process bus the
        decoded tuple ``(sec, nsec, position, velocity, effort)`` (see :mod:`ceva_ros.ros.bus`).
        """
        sec, nsec = divmod(k * self.node.ts_ns, NS_PER_S)
        if self._direct:
            self.publisher.publish(self._pack(sec, nsec, self.position, self.velocity,
                                              self.effort))
        else:
            sample = (sec, nsec, tuple(self.position), tuple(self.velocity), tuple(self.effort))
            self.publisher.publish(sample, lambda: self._pack(*sample))


class CevaNode(Node):
    """
    Common node shell (see the module docstring); subclasses implement :meth:`on_tick`.

    ``bus`` (a :class:`ceva_ros.ros.bus.LocalBus`) makes every node of one process exchange
    their messages in-process instead of through DDS (for a whole graph in one process).

    ``core_specs`` are the ParamSpecs of the wrapped core, ``node_specs`` extra node-level ones;
    ``settable`` names those a running node applies (:meth:`on_parameter`), all others are
    declared read-only. ``self.params`` holds the checked values after construction.
    """

    def __init__(self, node_name: str, core_specs: Iterable[ParamSpec] = (),
                 node_specs: Iterable[ParamSpec] = (), settable: Iterable[str] = (),
                 bus=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bus = bus
        specs = list(BASE_SPECS) + list(node_specs) + list(core_specs)
        self._params = SpecParameters(self, specs, tuple(BASE_SETTABLE) + tuple(settable),
                                      self._on_param_change)
        self.params: Dict[str, Any] = self._params.values
        self.Ts: float = self.params['Ts']
        self.ts_ns: int = int(round(self.Ts * NS_PER_S))
        self.lockstep: bool = self.params['lockstep']
        self.input_timeout_ns = int(self.params['input_timeout_s'] * NS_PER_S)
        self.late_margin_ns = int(self.params['late_tick_margin_s'] * NS_PER_S)
        if self.lockstep:
            self.set_parameters([Parameter('use_sim_time', value=True)])
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self.fqn = self.get_fully_qualified_name()
        self.inputs: Dict[str, Input] = {}
        self.outputs: Dict[str, Any] = {}
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Sample bookkeeping.
        self.k: Optional[int] = None
        self.ticks = 0
        self.late_ticks = 0
        self.skipped_samples = 0
        self._last_tick_steady: Optional[int] = None
        self._period_dev_ns: List[int] = []
        self._window_ticks = 0
        self._window_start = self._steady_ns()
        self.faults: Dict[str, str] = {}
        self.fault_events = 0
        self.tick_errors = 0
        self.tick_steady_ns = 0
        self.k_origin: Optional[int] = None
        # Lockstep state.
        self._pending: deque = deque()
        self._last_done: Optional[int] = None
        self._first_step: Optional[int] = None
        self._ack_codec = TimeReferenceCodec(self.fqn)
        self._ack_pub = None
        self._timer = None
        self._started = False
        self._diag_pub = self.create_publisher(
            DiagnosticArray, topics.topic('diagnostics').name, topics.DIAGNOSTICS_QOS)
        self._diag_timer = self.create_timer(
            self.params['diagnostics_period_s'], self.publish_diagnostics, clock=self._steady)

    # --- building blocks for subclasses ---------------------------------------------------------
    def add_input(self, key: str, parse: Callable[[Any], Any], default: Any,
                  lockstep_required: bool = True) -> Input:
        """Subscribe to topic ``key`` of :mod:`topics`; returns the :class:`Input`."""
        inp = Input(self, key, parse, default, lockstep_required)
        self.inputs[key] = inp
        return inp

    def add_output(self, key: str):
        """Create the publisher of topic ``key`` of :mod:`topics` with its QoS."""
        t = topics.topic(key)
        pub = self._publisher(t.msg_type, t.name, t.pub_qos)
        self.outputs[key] = pub
        return pub

    def _publisher(self, msg_type, name, qos):
        pub = self.create_publisher(msg_type, name, qos)
        if self.bus is None:
            return pub
        from ceva_ros.ros.bus import BusPublisher
        return BusPublisher(self.bus, pub, self.resolve_topic_name(name))

    def stamp(self, msg, k: int):
        """Set ``msg.header.stamp`` to the sample time ``k * Ts``; returns ``msg``."""
        stamp_of(k, self.ts_ns, msg.header.stamp)
        return msg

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
        """Raise an active fault (reported on /diagnostics until cleared)."""
        if name not in self.faults:
            self.fault_events += 1
            self.get_logger().warning(f'fault {name}: {text}')
        self.faults[name] = text

    def clear_fault(self, name: str) -> None:
        """Clear an active fault."""
        if self.faults.pop(name, None) is not None:
            self.get_logger().info(f'fault {name} cleared')

    def start(self) -> None:
        """Start ticking (call at the end of the subclass constructor)."""
        if self._started:
            return
        self._started = True
        if self.bus is not None and self.bus.scheduled:
            # ticked by the process's one SampleScheduler (real time) or LockstepClock
            # (lockstep), which runs every node's sample and then the deliveries
            self.bus.tickers.append(self)
        elif self.lockstep:
            self._ack_pub = self._publisher(
                TimeReference, topics.topic('lockstep_ack').name, topics.LOCKSTEP_QOS)
            t = topics.topic('lockstep_step')
            if self.bus is not None:
                self.bus.subscribe(t.name, self._on_step)
            else:
                self._step_sub = self.create_subscription(
                    t.msg_type, t.name, self._on_step, topics.LOCKSTEP_QOS, raw=True)
        else:
            self._timer = self.create_timer(self.Ts, self._on_timer)

    # --- to implement ---------------------------------------------------------------------------
    def on_tick(self, k: int, t: float) -> None:
        """
        Compute and publish sample ``k`` from ``self.inputs[...].value``.

        ``k`` is the wire sample index (stamps are ``k * Ts``); ``t = (k - k_origin) * Ts`` is
        the core's time, counted from the node's first sample (lockstep: the clock's first step,
        0 by default, so the core sees exactly the offline bench's times). Sample indices on the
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
        if self.lockstep:
            return inp.sample is not None
        return inp.fresh(self.tick_steady_ns)

    def on_parameter(self, name: str, value: Any) -> None:
        """Apply an accepted run-time parameter change (override for node parameters)."""

    # --- sample clock ---------------------------------------------------------------------------
    def _steady_ns(self) -> int:
        # rclpy's STEADY_TIME clock is CLOCK_MONOTONIC: the same reading without a Time object
        return time.monotonic_ns()

    def ros_now_ns(self) -> int:
        """
        Return the node's ROS time in ns (``get_clock().now()``, without a Time object).

        Without ``use_sim_time`` (read at start-up) the ROS clock is the system clock.
        """
        if self._sim_time:
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _on_param_change(self, name: str, value: Any) -> None:
        if name == 'input_timeout_s':
            self.input_timeout_ns = int(value * NS_PER_S)
        elif name == 'late_tick_margin_s':
            self.late_margin_ns = int(value * NS_PER_S)
        self.on_parameter(name, value)

    def _account(self, k: int, steady: Optional[int] = None) -> None:
        if steady is None:
            steady = self._steady_ns()
        if self._last_tick_steady is not None:
            period = steady - self._last_tick_steady
            if not self.lockstep:
                dev = period - self.ts_ns
                if len(self._period_dev_ns) < 100_000:
                    self._period_dev_ns.append(abs(dev))
                if dev > self.late_margin_ns:
                    self.late_ticks += 1
        if self.k is not None and k > self.k + 1:
            self.skipped_samples += k - self.k - 1
        self._last_tick_steady = steady
        self.k = k
        self.ticks += 1
        self._window_ticks += 1

    def _run(self, k: int, steady: Optional[int] = None) -> None:
        self._account(k, steady)
        if self.k_origin is None:
            self.k_origin = k
        try:
            self.on_tick(k, (k - self.k_origin) * self.Ts)
        except Exception as exc:  # never crash: report and keep ticking
            self.tick_errors += 1
            self.set_fault('tick', f'{type(exc).__name__}: {exc}')

    def _on_timer(self) -> None:
        self.tick_realtime((self.ros_now_ns() + self.ts_ns // 2) // self.ts_ns)

    def tick_realtime(self, k: int, steady_ns: Optional[int] = None) -> None:
        """
        Real time: run sample ``k`` (from the node's timer, or a SampleScheduler's).

        ``steady_ns``: when the sample started (a SampleScheduler passes its own tick time, so
        that every node of the process accounts the period of the one sample clock that drives
        it); default now.
        """
        if self.k is not None and k <= self.k:
            return  # early timer: this sample is done already
        now = self._steady_ns() if steady_ns is None else steady_ns
        self.tick_steady_ns = now
        for inp in self.inputs.values():
            fresh = inp.fresh(now)
            if inp.was_fresh and not fresh:
                inp.stale_events += 1
            inp.was_fresh = fresh
        self._run(k, now)

    # --- lockstep -------------------------------------------------------------------------------
    def _on_step(self, msg) -> None:
        if type(msg) is int:  # the bus carries the step index itself
            k = msg
        else:
            if type(msg) is bytes:
                try:
                    sec, nsec = read_stamp(msg)
                except InputRefused:
                    return
                ns = sec * NS_PER_S + nsec
            else:
                ns = stamp_ns(msg.clock)
            k = (ns + self.ts_ns // 2) // self.ts_ns
        if self._last_done is not None and k <= self._last_done:
            # the clock re-sent a step we have done: our ack may have been lost
            self._ack(self._last_done)
            return
        if self._pending and k <= self._pending[-1]:
            return
        self._pending.append(k)
        self._lockstep_try()

    def step_lockstep(self, k: int) -> bool:
        """
        Lockstep on a scheduled bus: run step ``k`` now (its inputs ``k - 1`` were delivered).

        Returns False when an input of ``k - 1`` is missing (the step stays pending).
        """
        if self._last_done is not None and k <= self._last_done:
            return True
        self._pending.append(k)
        self._lockstep_try()
        return self._last_done == k

    def _lockstep_try(self) -> None:
        while self._pending:
            k = self._pending[0]
            if self._first_step is None:
                self._first_step = k
            if k != self._first_step:
                for inp in self.inputs.values():
                    if not inp.lockstep_required:
                        continue
                    if (k - 1) not in inp.buffer:
                        return  # wait for it
            for inp in self.inputs.values():
                buf = inp.buffer
                if (k - 1) in buf:
                    inp.value = buf.pop(k - 1)
                    inp.value_sample = k - 1
                    inp.was_fresh = True
                if buf and len(buf) > 2:
                    for old in [s for s in buf if s < k]:
                        del buf[old]
            self._pending.popleft()
            self._run(k)
            self._last_done = k
            if not self._pending or (k - self._first_step) % LOCKSTEP_ACK_EVERY == 0:
                self._ack(k)

    def _ack(self, k: int) -> None:
        if self._ack_pub is None:
            return  # scheduled bus: the clock ran the step itself, nothing to acknowledge
        sec, nsec = divmod(k * self.ts_ns, NS_PER_S)
        if self.bus is not None:  # the bus carries (k, source); DDS observers get the message
            self._ack_pub.publish((k, self.fqn),
                                  lambda: self._ack_codec.pack(sec, nsec, sec, nsec))
        else:
            self._ack_pub.publish(self._ack_codec.pack(sec, nsec, sec, nsec))

    def lockstep_waiting_for(self) -> List[str]:
        """Lockstep: input topics whose ``k - 1`` sample the pending step still waits for."""
        if not self._pending or self._first_step is None or self._pending[0] == self._first_step:
            return []
        k = self._pending[0]
        return [inp.topic.name for inp in self.inputs.values()
                if inp.lockstep_required and (k - 1) not in inp.buffer]

    # --- diagnostics ----------------------------------------------------------------------------
    def refused_total(self) -> int:
        """Messages refused on every input, all reasons."""
        return sum(inp.refused_total for inp in self.inputs.values())

    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the node's DiagnosticStatus (what /diagnostics carries)."""
        now = self._steady_ns()
        window = max(now - self._window_start, 1)
        rate = self._window_ticks * NS_PER_S / window
        self._window_ticks = 0
        self._window_start = now
        devs = sorted(self._period_dev_ns)
        self._period_dev_ns = []

        def pct(p):
            return devs[min(len(devs) - 1, int(p * len(devs)))] / 1e6 if devs else 0.0

        values = [
            ('mode', 'lockstep' if self.lockstep else 'realtime'),
            ('Ts_s', f'{self.Ts:g}'),
            ('sample', str(self.k)),
            ('ticks', str(self.ticks)),
            ('achieved_rate_hz', f'{rate:.1f}'),
            ('late_ticks', str(self.late_ticks)),
            ('skipped_samples', str(self.skipped_samples)),
            ('period_dev_p50_ms', f'{pct(0.5):.3f}'),
            ('period_dev_p99_ms', f'{pct(0.99):.3f}'),
            ('period_dev_max_ms', f'{(devs[-1] / 1e6 if devs else 0.0):.3f}'),
            ('inputs_refused', str(self.refused_total())),
            ('inputs_stale', str(sum(i.stale_events for i in self.inputs.values()))),
            ('faults', '; '.join(f'{k}: {v}' for k, v in sorted(self.faults.items()))),
            ('fault_events', str(self.fault_events)),
            ('tick_errors', str(self.tick_errors)),
        ]
        for inp in self.inputs.values():
            for reason, n in sorted(inp.refused.items()):
                values.append((f'refused {inp.topic.name}: {reason}', str(n)))
            if not self.lockstep:
                values.append((f'fresh {inp.topic.name}', str(inp.fresh(now)).lower()))
        if self.lockstep:
            values.append(('lockstep_waiting_for', ', '.join(self.lockstep_waiting_for())))
        values.extend(self.extra_diagnostics())
        st = DiagnosticStatus()
        st.name = self.fqn
        st.hardware_id = self.get_namespace()
        if self.faults:
            st.level = DiagnosticStatus.ERROR
            st.message = 'fault: ' + ', '.join(sorted(self.faults))
        elif self.refused_total():
            st.level = DiagnosticStatus.WARN
            st.message = f'{self.refused_total()} input(s) refused'
        else:
            st.level = DiagnosticStatus.OK
            st.message = 'ok'
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        return st

    def extra_diagnostics(self) -> List[tuple]:
        """Node-specific (key, value) pairs for /diagnostics (override)."""
        return []

    def publish_diagnostics(self) -> None:
        """Publish the DiagnosticArray on /diagnostics."""
        try:
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [self.diagnostic_status()]
            self._diag_pub.publish(arr)
        except Exception as exc:  # pragma: no cover - diagnostics never crash the node
            self.get_logger().error(f'diagnostics failed: {exc}')


def tune_gc() -> None:
    """
    Keep Python's garbage collector out of the 1 kHz loop (ros-wheels.md: 155 ms stalls).

    Everything allocated during start-up is frozen (never scanned again) and the thresholds of
    the older generations are raised, so a collection only scans the few young objects. The
    oldest generation is never collected automatically (a full collection of a large heap is a
    pause of many milliseconds); the hot paths allocate no reference cycles, so nothing
    accumulates there.
    """
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 50, 1_000_000_000)


def run_node(node_factory: Callable[..., Any], args: Optional[List[str]] = None) -> int:
    """
    Run one node until SIGINT/SIGTERM: the ``main()`` of every node executable.

    ``node_factory(context=)`` returns the node, or a list of nodes to run in one executor.

    LOCALHOST discovery unless the user set otherwise; EventsExecutor with a finite timeout (it
    otherwise ignores signals); an invalid parameter ends the process with status 2 and the
    message naming it.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    context = rclpy.Context()
    rclpy.init(args=args if args is not None else sys.argv, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    stopped = Future()

    def on_signal(signum, frame):
        # Runs in the main thread at the next Python callback (or spin return); completing the
        # future ends spin_until_future_complete at once.
        stop.append(signum)
        if not stopped.done():
            stopped.set_result(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    nodes = []
    executor = None
    try:
        try:
            made = node_factory(context=context)
        except ValueError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        tune_gc()
        # a node that drives the samples itself (SampleScheduler.spin: the whole valve in one
        # process) runs the loop; else one long spin rather than a spin_once per event (about
        # 20 % less CPU at 1 kHz), whose finite timeout keeps the EventsExecutor firing timers
        # and the loop checking context.
        driver = next((n for n in nodes if getattr(n, 'drives_executor', False)), None)
        while not stop and context.ok():
            if driver is not None:
                driver.spin(executor, lambda: bool(stop) or not context.ok())
            else:
                executor.spin_until_future_complete(stopped, timeout_sec=0.25)
        return 0
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
