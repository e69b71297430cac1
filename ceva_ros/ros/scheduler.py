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

from ceva_ros.ros.base_node import NS_PER_S
from rclpy.node import Node


class SampleScheduler(Node):
    """
    The one timer of a scheduled bus graph (see the module docstring).

    ``bus``: the graph's :class:`ceva_ros.ros.bus.LocalBus` (``scheduled=True``); ``Ts``: the
    sample time in s. :meth:`tick` runs one sample and may be called directly (tests).
    ``ticks`` counts the samples run, ``skipped`` the samples the timer missed.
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
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._timer = self.create_timer(Ts, self._on_timer)

    def _on_timer(self) -> None:
        # the sample grid of the node clock, as CevaNode's own timer computes it
        now = self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()
        k = (now + self.ts_ns // 2) // self.ts_ns
        if self.k is not None and k <= self.k:
            return  # early timer: this sample is done already
        self.tick(k)

    def tick(self, k: int) -> None:
        """Run sample ``k``: every registered node's tick, then the messages they published."""
        if self.k is not None:
            self.skipped += max(0, k - self.k - 1)
        self.k = k
        self.ticks += 1
        bus = self.bus
        bus.hold()
        try:
            for node in bus.tickers:
                node.tick_realtime(k)
        finally:
            bus.release()
