"""
The sample clock of a process group: one strategy per way of running time.

:mod:`ceva_ros.ros.timemode` chooses once, from the group's ``lockstep`` parameter:

* :class:`RealtimeClock`: the wall clock. Sample ``k`` runs at ``k * Ts`` of the system clock
  (every process of a machine shares the grid), the ``ros2_control`` controller-manager way:
  one loop ticks every member. :meth:`RealtimeClock.spin` serves the executor between samples
  and busy-waits the last ``spin_margin_s`` before each one (on this project's VM a sleeping
  thread wakes 0.3-1.3 ms late at p99, a spinning one 12 us; docs/benchmarks.md), runs up to
  ``max_catch_up_samples`` late samples back to back and skips (and counts) beyond; with
  ``spin_margin_s`` 0 a plain ``Ts`` timer drives it. Cross-process inputs are sampled as they
  are at the tick, the way the bench's MicroAutoBox samples its inputs.
* :class:`LockstepClock`: simulated time, data-driven. Sample ``k`` runs as soon as every
  member's cross-process inputs of ``k - 1`` have arrived (the first sample needs none), so a
  group of processes runs as fast as its slowest wire allows and computes exactly what the
  offline bench computes; an outside node that publishes one stamped output per input sample
  takes part with no extra protocol. The group hosting the plant emulator publishes ``/clock``
  for ``use_sim_time`` (the latest sample, at most 100 times per second of wall time). A group
  started with ``start_sample`` -1 joins a graph that runs already, at the sample its other
  groups wait for (a process started again after a crash).

Both hold the first sample while ``start_at_s`` is -1 (a harness starting several processes on
one sample), and both make every member account the one sample clock's tick time.
"""

import time
from typing import Callable, Optional

from ceva_ros.ros import topics
from ceva_ros.ros.codec import ClockCodec
from ceva_ros.ros.timebase import NS_PER_S
from rclpy.task import Future

#: RealtimeClock.spin serves the executor at least this often, even when no sample leaves
#: time to wait in (ns).
SERVE_EVERY_NS = 10_000_000

#: LockstepClock: at most this many samples run back to back before the executor gets a turn
#: (free-running), and for at most :data:`BATCH_NS` of wall time.
BATCH = 200
#: LockstepClock: the wall time (ns) a batch of samples may take before the executor's turn
#: (its timers, parameter services and /clock wait no longer than this).
BATCH_NS = 5_000_000

#: LockstepClock: ``/clock`` carries the latest sample at most this often (ns of wall time,
#: 100 Hz): every node with ``use_sim_time`` takes each one in Python; best effort, depth 1.
CLOCK_EVERY_NS = 10_000_000


#: LockstepClock joining a running graph (``start_sample`` -1): its inputs stood still this
#: long (ns of wall time), so their histories are in.
JOIN_QUIET_NS = 500_000_000

#: A future that never completes: ``spin_until_future_complete`` spins to its timeout.
_NEVER = Future()


class SampleClock:
    """
    What both strategies share: the start (``start_at_s``), statistics, the group.

    ``k`` is the last sample run (None before the first), ``k0`` the first, ``ticks`` the
    samples run, ``skipped`` the samples missed.
    """

    data_driven = False

    def __init__(self, group):
        self.group = group
        self.host = group.host
        self.timebase = self.host.timebase
        self.ts_ns = self.timebase.ts_ns
        self.k: Optional[int] = None
        self.k0: Optional[int] = None
        self.ticks = 0
        self.skipped = 0
        self.start_at = self.host.params['start_at_s']

    @property
    def drives_executor(self) -> bool:
        """Return True when :meth:`spin` should drive the process."""
        return True

    def set_start(self, value: float) -> None:
        """Apply ``start_at_s`` (-1: hold; 0: at once; t: at wall time t)."""
        self.start_at = value

    @property
    def held(self) -> bool:
        """Return True while start_at_s (-1) holds the first sample."""
        return self.k is None and self.start_at < 0

    def next_k(self) -> int:
        """Return the sample this clock runs next."""
        raise NotImplementedError

    def start(self) -> None:
        """Arm the clock (called once the group is complete)."""

    def run(self, k: int, steady_ns: int) -> None:
        """Run sample ``k`` on the group."""
        if self.k is None:
            self.k0 = k
        elif k > self.k + 1:
            self.skipped += k - self.k - 1
            log = self.group.sample_log
            if log is not None:  # (the report marks the cycles they fall in)
                log.gap('skipped').extend(range(self.k + 1, k))
        self.k = k
        self.ticks += 1
        group = self.group
        group.run_sample(k, steady_ns)
        if group.sample_log is not None and self.done:
            group.finish_log()


class RealtimeClock(SampleClock):
    """The wall-clock sample clock (see the module docstring)."""

    def __init__(self, group):
        super().__init__(group)
        p = self.host.params
        self.margin_ns = int(p['spin_margin_s'] * NS_PER_S)
        self.catch_up = p['max_catch_up_samples']
        self.wait_ns = int(p['input_wait_s'] * NS_PER_S)
        self.lead_ns = int(p['lead_s'] * NS_PER_S)
        self.samples = p['samples']  # 0: run until stopped
        self._timer = None
        self._first: Optional[int] = None
        self._now_ns = time.time_ns  # the wall clock (a test may plant a fake one)

    @property
    def drives_executor(self) -> bool:
        """Return True when the spin loop drives the process (``spin_margin_s`` > 0)."""
        return self.margin_ns > 0

    def start(self) -> None:
        """Create the ``Ts`` timer (used whenever the executor spins outside :meth:`spin`)."""
        self._timer = self.host.create_timer(self.timebase.Ts, self._on_timer)

    def first_sample(self, now_ns: int) -> Optional[int]:
        """Return the first sample to run given the start setting (None while held); latched."""
        if self._first is None and self.start_at >= 0:
            if self.start_at == 0:
                self._first = now_ns // self.ts_ns + 1
            else:
                self._first = -(-int(round(self.start_at * NS_PER_S)) // self.ts_ns)
        return self._first

    def next_k(self) -> int:
        """Return the sample due next on the wall clock."""
        if self.k is not None:
            return self.k + 1
        first = self.first_sample(time.time_ns())
        return first if first is not None else time.time_ns() // self.ts_ns + 1

    def set_start(self, value: float) -> None:
        """``start_at_s`` changed: takes effect unless the clock already runs."""
        if self.k is None:
            self.start_at = value
            self._first = None

    @property
    def done(self) -> bool:
        """Return True when the ``samples`` asked for have run (never with ``samples`` 0)."""
        return bool(self.samples) and self.ticks >= self.samples

    def extend(self, samples: int) -> None:
        """Run ``samples`` more samples, then stop (the harness's runs)."""
        self.samples = self.ticks + samples

    def _on_timer(self) -> None:
        if self.done:
            return
        now = self._now_ns()
        k = self.timebase.nearest(now)
        if self.k is None:
            first = self.first_sample(now)
            if first is None or k < first:
                return
            if k - first <= self.catch_up:
                k = first
        elif k <= self.k:
            return  # early timer: this sample is done already
        self.run(k, time.monotonic_ns())

    def spin(self, executor, until: Callable[[], bool], timeout_s: Optional[float] = None) -> bool:
        """
        Run the samples from this loop until ``until()`` is true (or ``timeout_s`` of wall time).

        Between samples the executor is served (``spin_once`` with a timeout that ends
        ``spin_margin_s`` before the next sample); the rest is a busy-wait to the sample's
        start (and, with ``input_wait_s``, up to that long for the cross-process inputs of
        the previous sample). With ``lead_s``, a group with cross-process inputs runs a sample
        up to that long before its time as soon as every such input of the previous sample
        is in (the executor's wait ends with each arrival). Samples missed by up to
        ``max_catch_up_samples`` are run late, back to back; beyond that they are skipped and
        counted. The timer is off meanwhile and back on afterwards. Returns the last value of
        ``until()``.
        """
        ts = self.ts_ns
        margin = self.margin_ns
        catch_up = self.catch_up * ts
        end = None if timeout_s is None else time.monotonic_ns() + int(timeout_s * NS_PER_S)
        now_ns = self._now_ns
        if self._timer is not None:
            self._timer.cancel()
        served = time.monotonic_ns()
        group = self.group
        lead = self.lead_ns if group.dds_inputs else 0
        try:
            deadline = None
            while not until():
                if end is not None and time.monotonic_ns() > end:
                    return bool(until())
                if self.done:  # every sample asked for has run: serve the executor only
                    executor.spin_once(timeout_sec=0.01)
                    continue
                if deadline is None:
                    first = self.k + 1 if self.k is not None else self.first_sample(now_ns())
                    if first is None:  # held: serve the executor until started
                        executor.spin_once(timeout_sec=0.01)
                        served = time.monotonic_ns()
                        continue
                    deadline = first * ts
                rem = deadline - now_ns()
                if lead and rem <= lead and self.k is not None:
                    group.poll()
                    if group.ready(deadline // ts):  # every input of k - 1 is in: run k now
                        self.run(deadline // ts, time.monotonic_ns())
                        deadline += ts
                        continue
                if rem > margin:
                    wait = rem - margin if not lead or rem <= lead else rem - lead
                    executor.spin_once(timeout_sec=min(wait, 50_000_000) / NS_PER_S)
                    served = time.monotonic_ns()
                    continue
                if time.monotonic_ns() - served > SERVE_EVERY_NS:
                    # ticks that leave no time between samples must not starve the executor
                    # (diagnostics, parameters, DDS): one event now, late samples caught up
                    executor.spin_once(timeout_sec=0.0)
                    served = time.monotonic_ns()
                poll = self.group.poll
                while now_ns() < deadline:  # busy-wait, taking the arrivals as they come
                    poll()
                poll()
                k = deadline // ts
                if self.wait_ns and self.k is not None:
                    # wait (taking arrivals) for the cross-process inputs of k - 1
                    limit = deadline + self.wait_ns
                    while not self.group.ready(k) and now_ns() < limit:
                        poll()
                self.run(k, time.monotonic_ns())
                deadline += ts
                now = now_ns()
                if now >= deadline + catch_up:  # too late: skip to the next sample ahead
                    deadline = (now // ts + 1) * ts
            return True
        finally:
            if self._timer is not None:
                self._timer.reset()


class LockstepClock(SampleClock):
    """The data-driven simulated-time sample clock (see the module docstring)."""

    data_driven = True

    def __init__(self, group):
        super().__init__(group)
        p = self.host.params
        #: start_sample -1: join a running graph (:meth:`_join`); the first sample is not known
        self.joining = p['start_sample'] < 0
        self.k_next = None if self.joining else p['start_sample']
        self.limit = None
        self._samples = p['samples']
        if p['samples'] and not self.joining:
            self.limit = self.k_next + p['samples'] - 1
        self._running = False
        self._again = False
        self._driven = False
        self._timer = None
        self._clock_pub = None
        self._clock_ns = 0
        if p['publish_clock'] and 'plant_emulator' in group.members:
            t = topics.topic('clock')
            self._clock_pub = self.host.create_publisher(t.msg_type, t.name, t.pub_qos)

    @property
    def done(self) -> bool:
        """Return True when the last sample allowed by ``samples`` has run."""
        return self.limit is not None and self.k_next > self.limit

    def next_k(self) -> int:
        """Return the sample this clock runs next."""
        return self.k_next

    def start(self) -> None:
        """Arm the continuation timer and run what is ready (the first sample needs nothing)."""
        from rclpy.clock import Clock, ClockType
        self._timer = self.host.create_timer(1e-6, self._continue,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer.cancel()
        self.poke()

    def set_start(self, value: float) -> None:
        """``start_at_s`` changed: -1 holds the first sample, anything else releases it."""
        self.start_at = value
        if self._timer is not None:
            self.poke()

    def extend(self, samples: int) -> None:
        """Allow ``samples`` more samples (the harness's progress chunks) and run."""
        if self.joining:
            self._samples += samples
            return
        if self.limit is None:
            self.limit = self.k_next - 1
        self.limit += samples
        self.poke()

    def _join(self) -> bool:
        """
        ``start_sample`` -1: find the sample to start at from the running graph; True once found.

        A group started into a lockstep graph that runs already (a process restarted after a
        crash) starts at the sample its other groups wait for. They stopped on this group's
        missing output, so each input of the group (or, for a group without inputs from other
        processes, each consumer it paces on) has its newest message stamped at that sample
        or beyond: the group starts at the least of the newest stamps, once every one of them
        has a message, none came for :data:`JOIN_QUIET_NS` (the wires' histories arrive in a
        burst; the stalled graph sends nothing new) and their newest stamps lie within the
        lockstep window of each other (or ten times as long passed). Should a history still
        come in after that (a process starved on a loaded machine), the group runs on through
        it, its outputs refused by the others as older than what they have, up to the sample
        they wait for.
        """
        group = self.group
        group.poll()
        wires = group.join_wires()
        if not wires or any(i.sample is None for i in wires):
            return False
        # the wires' histories (transient_local) come in a burst: join once they stand still,
        # and all within the lockstep window of each other (as a stalled graph leaves them)
        quiet = time.monotonic_ns() - max(i.received_ns for i in wires)
        if quiet < JOIN_QUIET_NS:
            return False
        k = min(i.sample for i in wires)
        if max(i.sample for i in wires) - k > group.window + 2 and quiet < JOIN_QUIET_NS * 10:
            return False
        self.joining = False
        self.k0 = self.k_next = k
        if self._samples:
            self.limit = k + self._samples - 1
        return True

    def _continue(self) -> None:
        self._timer.cancel()
        self.poke()

    def poke(self) -> bool:
        """
        Run every sample that is ready now (re-entrant calls only ask for another pass).

        Returns True when it stopped after :data:`BATCH` samples or :data:`BATCH_NS` with more
        ready (the caller gives the executor a turn and pokes again; undriven, a re-armed timer
        does).
        """
        if self._running:
            self._again = True
            return False
        if self.held or (self.joining and not self._join()):
            return False
        more = False
        self._running = True
        group = self.group
        ran = 0
        full = False
        until = time.monotonic_ns() + BATCH_NS
        try:
            while True:
                self._again = False
                group.poll()
                while not self.done and group.ready(self.k_next):
                    k = self.k_next
                    self.k_next = k + 1
                    now = time.monotonic_ns()
                    self.run(k, now)
                    ran += 1
                    if ran >= BATCH or now >= until:
                        full = True
                        break
                if full and not self.done:
                    more = True
                    if not self._driven:
                        self._timer.reset()  # the executor's turn, then on
                    break
                if not self._again:
                    break
        finally:
            self._running = False
        if ran and self._clock_pub is not None:
            now = time.monotonic_ns()
            if now - self._clock_ns >= CLOCK_EVERY_NS or self.done:
                self._clock_ns = now
                self._clock_pub.publish(ClockCodec.pack(*self.timebase.sec_nsec(self.k)))
        return more

    def spin(self, executor, until: Callable[[], bool], timeout_s: Optional[float] = None) -> bool:
        """
        Run the samples until ``until()`` or the timeout: the process's loop in lockstep.

        A group with inputs from other processes waits in one long executor spin (20 ms at a
        time) whose arrivals run what became ready, without returning to Python per event; a
        group that nothing outside drives runs up to :data:`BATCH` samples at a time and gives the
        executor one turn in between.
        """
        end = None if timeout_s is None else time.monotonic_ns() + int(timeout_s * NS_PER_S)
        self._driven = True
        try:
            while not until():
                if end is not None and time.monotonic_ns() > end:
                    return bool(until())
                if self.poke():
                    # every event that came up meanwhile (timers, /clock, parameters), then on
                    executor.spin_until_future_complete(_NEVER, timeout_sec=0.0)
                else:
                    executor.spin_until_future_complete(_NEVER, timeout_sec=0.02)
            return True
        finally:
            self._driven = False


def spin_until(executor, condition, timeout_s: float, step_s: float = 0.01) -> bool:
    """
    Spin ``executor`` until ``condition()`` is true or ``timeout_s`` of wall time passed.

    ``condition`` is checked every ``step_s`` (the executor serves every event in between, in
    its own loop); always with a finite timeout (the EventsExecutor otherwise hangs). Returns
    the final value of ``condition()``.
    """
    end = time.monotonic_ns() + int(timeout_s * NS_PER_S)
    while not condition():
        if time.monotonic_ns() > end:
            return bool(condition())
        executor.spin_until_future_complete(_NEVER, timeout_sec=step_s)
    return True
