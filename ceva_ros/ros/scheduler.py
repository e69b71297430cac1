"""
One 1 kHz timer for every node of a real-time graph in one process (with the in-process bus).

Six nodes with six 1 kHz rclpy timers in one process cost the executor six timer dispatches
per sample, and the sample's messages reach each node at whatever moment its own timer fires.
With a :class:`SampleScheduler` (the ``ros2_control`` controller-manager pattern: one update
loop calls every controller of the process), one timer of period ``Ts`` on the node clock runs
every registered node's tick for the same sample ``k = round(now / Ts)`` and then delivers the
messages they published, so every node's tick ``k`` uses the inputs of sample ``k - 1``: the
one-sample delay per wire of the paper's bench and of the lockstep mode, in real time.

A node built with a :class:`ceva_ros.ros.bus.LocalBus` whose ``scheduled`` flag is set registers
with the bus instead of creating its own timer (:meth:`ceva_ros.ros.base_node.CevaNode.start`);
everything else of the node (parameters, inputs, validation, staleness, diagnostics, DDS
publishing for observers) is unchanged. Per-node achieved rate and period deviation on
``/diagnostics`` are then those of the shared timer.
"""

import time
from typing import Callable, Optional

from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.ros.base_node import NS_PER_S
from ceva_ros.ros.params import SpecParameters
from rclpy.node import Node

#: SampleScheduler.spin serves the executor at least this often, even when no sample leaves
#: time to wait in (ns).
SERVE_EVERY_NS = 10_000_000

SCHEDULER_SPECS = (
    ParamSpec('spin_margin_s', 3e-4, 's', 'SampleScheduler.spin: wait for a sample by spinning '
              'the executor until this long before it, then busy-wait (0: sleep only)',
              low=0.0, high=1e-3),
    ParamSpec('max_catch_up_samples', 5, '1', 'SampleScheduler.spin: run up to this many '
              'samples late, back to back, before skipping them (0: skip every missed sample)',
              low=0, high=100),
)


class SampleScheduler(Node):
    """
    The one timer of a scheduled bus graph (see the module docstring).

    ``bus``: the graph's :class:`ceva_ros.ros.bus.LocalBus` (``scheduled=True``); ``Ts``: the
    sample time in s. :meth:`tick` runs one sample and may be called directly (tests).
    ``ticks`` counts the samples run, ``skipped`` the samples the timer missed.

    Two ways to drive it: its ``Ts`` timer, whenever the executor spins (default), or
    :meth:`spin`, a loop that serves the executor between samples and busy-waits the last
    ``spin_margin_s`` before each one. On this project's VM a thread that sleeps to a deadline
    wakes up to 0.3-1.3 ms late at p99 while one that spins is on time to 12 us
    (docs/benchmarks.md), so :meth:`spin` trades part of a core for a period deviation p99
    below 0.5 ms.
    """

    def __init__(self, bus, Ts: float = 1e-3, node_name: str = 'sample_scheduler', **kwargs):
        super().__init__(node_name, **kwargs)
        if not getattr(bus, 'scheduled', False):
            raise ValueError('parameter bus: a LocalBus(scheduled=True) is required')
        self.bus = bus
        self.Ts = Ts
        self.ts_ns = int(round(Ts * NS_PER_S))
        self.k = None
        self.ticks = 0
        self.skipped = 0
        self.params = SpecParameters(self, SCHEDULER_SPECS).values
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._timer = self.create_timer(Ts, self._on_timer)

    @property
    def drives_executor(self) -> bool:
        """Return True when :meth:`spin` should drive the process (``spin_margin_s`` > 0)."""
        return self.params['spin_margin_s'] > 0.0

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()

    def spin(self, executor, until: Callable[[], bool], timeout_s: Optional[float] = None) -> bool:
        """
        Run the samples from this loop until ``until()`` is true (or ``timeout_s`` of wall time).

        Between samples the executor is served (``spin_once`` with a timeout that ends
        ``spin_margin_s`` before the next sample); the rest is a busy-wait to the sample's
        start. Samples missed by up to ``max_catch_up_samples`` (a long tick, a short stall)
        are run late, back to back, so the sample sequence stays whole (and each node's
        inputs stay within ``input_timeout_s``); beyond that they are skipped and counted, as
        the timer does. The timer is off meanwhile and back on afterwards. Returns the last
        value of ``until()``.
        """
        ts = self.ts_ns
        margin = int(self.params['spin_margin_s'] * NS_PER_S)
        catch_up = self.params['max_catch_up_samples'] * ts
        end = None if timeout_s is None else time.monotonic_ns() + int(timeout_s * NS_PER_S)
        self._timer.cancel()
        served = time.monotonic_ns()
        try:
            deadline = (self._now_ns() // ts + 1) * ts
            while not until():
                if end is not None and time.monotonic_ns() > end:
                    return bool(until())
                rem = deadline - self._now_ns()
                if rem > margin:
                    executor.spin_once(timeout_sec=(rem - margin) / NS_PER_S)
                    served = time.monotonic_ns()
                    continue
                if time.monotonic_ns() - served > SERVE_EVERY_NS:
                    # ticks that leave no time between samples must not starve the executor
                    # (diagnostics, parameters, DDS): one event now, late samples caught up
                    executor.spin_once(timeout_sec=0.0)
                    served = time.monotonic_ns()
                while self._now_ns() < deadline:
                    pass
                self.tick(deadline // ts)
                deadline += ts
                now = self._now_ns()
                if now >= deadline + catch_up:  # too late: skip to the next sample ahead
                    deadline = (now // ts + 1) * ts
            return True
        finally:
            self._timer.reset()

    def _on_timer(self) -> None:
        # the sample grid of the node clock, as CevaNode's own timer computes it
        k = (self._now_ns() + self.ts_ns // 2) // self.ts_ns
        if self.k is not None and k <= self.k:
            return  # early timer: this sample is done already
        self.tick(k)

    def tick(self, k: int) -> None:
        """
        Run sample ``k``: every registered node's tick, then the messages they published.

        Every node accounts the sample's start time, so the rate and period deviation each
        reports on ``/diagnostics`` are those of this one sample clock.
        """
        if self.k is not None and k <= self.k:
            return
        if self.k is not None:
            self.skipped += max(0, k - self.k - 1)
        self.k = k
        self.ticks += 1
        bus = self.bus
        started = time.monotonic_ns()  # CevaNode's steady clock
        bus.hold()
        try:
            for node in bus.tickers:
                node.tick_realtime(k, started)
        finally:
            bus.release()
