"""
The time mode of a process group: real time or lockstep, one strategy object, chosen once.

Everything that differs between the wall-clock bench and the simulated-time bench lives here,
so the node shell, its inputs and the process group ask their mode instead of branching on
``lockstep``:

- sample clock: :class:`~ceva_ros.ros.timesource.RealtimeClock` on the wall clock's grid |
  :class:`~ceva_ros.ros.timesource.LockstepClock`, a sample once its inputs arrived;
- the nodes' ROS time: the system clock | ``use_sim_time`` (``/clock``);
- subscribers' durability: volatile (live data) | transient_local (nothing lost to discovery);
- period accounting: period deviations and late ticks | none;
- freshness: a good message within ``input_timeout_s`` (wall time and ticks), a lost input
  raises its fault | a value is current once its producer delivered one;
- an arrival: its one-hop latency (taken - stamp) and the arrival time | nothing more;
- stamp check: ahead of the wall clock, or older than the timeout ('stale') | ahead of the
  group's next sample by more than the lockstep window;
- wire monitors: only on wires with injected faults (late samples are counted instead) |
  every cross-process wire (exact there);
- diagnostics: the period statistics, the inputs' freshness | the next sample and what it
  waits for, the stall fault, ``second_lockstep_graph`` (a second ``/clock``).

(real time | lockstep)
"""

import time
from typing import Optional

from ceva_ros.ros import topics
from ceva_ros.ros.codec import InputRefused
from ceva_ros.ros.timesource import LockstepClock, RealtimeClock

NS_PER_S = 1_000_000_000


class TimeMode:
    """What the two modes share; see the module docstring for what each does."""

    name = ''
    lockstep = False
    #: the nodes' ROS time is simulated time (``use_sim_time``)
    sim_time = False

    def make_clock(self, group):
        """Return the group's sample clock."""
        raise NotImplementedError

    def sub_qos(self, topic):
        """Return the QoS of a subscriber of ``topic`` (:class:`ceva_ros.ros.topics.Topic`)."""
        return topic.sub_qos(self.lockstep)

    def monitors_wire(self, inp) -> bool:
        """Return True when input ``inp`` gets a wire monitor without injected faults."""
        return False

    #: account_tick and watch_inputs do something (False: the node skips both calls)
    per_tick = True

    def account_tick(self, node, steady_ns: int) -> None:
        """Account the period of ``node``'s tick that starts at ``steady_ns``."""

    def watch_inputs(self, node, steady_ns: int) -> None:
        """After the inputs were taken at a tick: raise or clear their lost faults."""

    def is_fresh(self, node, inp) -> bool:
        """Return True when ``inp.value`` is current at ``node``'s tick."""
        raise NotImplementedError

    def on_arrival(self, inp, stamp_ns: int) -> None:
        """Take note that a message stamped ``stamp_ns`` arrived on ``inp`` through DDS."""

    def on_accepted(self, inp) -> None:
        """Take note that a message of ``inp`` was accepted (freshness bookkeeping)."""

    def check_stamp(self, node, k: int, ns: int) -> None:
        """Refuse (:class:`InputRefused`) a message of sample ``k`` stamped ``ns`` that is off."""

    def check_graph(self, node) -> None:
        """Faults of this mode about the graph around ``node`` (every diagnostics period)."""

    def snapshot(self, node):
        """Return ``(next sample text, what it waits for)`` for diagnostics, or (None, ())."""
        return None, ()

    def freshness(self, inp, now_steady_ns: int) -> Optional[bool]:
        """Return whether ``inp`` is fresh now, for diagnostics (None: not a concern)."""
        return None


class RealTime(TimeMode):
    """The wall-clock 1 kHz bench (see the module docstring)."""

    name = 'realtime'

    def make_clock(self, group):
        return RealtimeClock(group)

    def account_tick(self, node, steady_ns: int) -> None:
        if node.ticks == 0:
            return
        last = node.tick_steady_ns
        dev = steady_ns - last - node.ts_ns
        if len(node._period_dev_ns) < 100_000:
            node._period_dev_ns.append(abs(dev))
        node.period_hist.add(abs(dev))
        if dev > node.late_margin_ns:
            node.late_ticks += 1

    def watch_inputs(self, node, steady_ns: int) -> None:
        faults = node.faults
        for inp in node.inputs.values():
            fresh = inp.fresh(steady_ns)
            if fresh != inp.was_fresh:
                if fresh:
                    faults.clear(inp.fault)
                elif inp.received_ns is not None:  # it arrived once: lost now
                    inp.stale_events += 1
                    faults.set(inp.fault, inp.lost_text())
            elif not fresh and inp.fault not in faults.active and \
                    inp.never_arrived(steady_ns):  # cleared as above when it arrives
                inp.stale_events += 1
                faults.set(inp.fault, inp.lost_text(never=True))
            inp.was_fresh = fresh

    def is_fresh(self, node, inp) -> bool:
        return inp.fresh(node.tick_steady_ns)

    def freshness(self, inp, now_steady_ns: int) -> Optional[bool]:
        return inp.fresh(now_steady_ns)

    def on_arrival(self, inp, stamp_ns: int) -> None:
        lat = time.time_ns() - stamp_ns  # one-hop latency: taken - stamp
        inp.latency_hist.add(lat)
        if len(inp.latency_ns) < 20_000:
            inp.latency_ns.append(lat)

    def on_accepted(self, inp) -> None:
        node = inp.node
        inp.received_ns = time.monotonic_ns()
        inp.received_tick = node.ticks

    def check_stamp(self, node, k: int, ns: int) -> None:
        now = time.time_ns()
        if ns - now > node.ahead_ns:
            raise InputRefused('ahead of clock')
        if now - ns > node.input_timeout_ns:
            raise InputRefused('stale')


class Lockstep(TimeMode):
    """The data-driven simulated-time bench (see the module docstring)."""

    name = 'lockstep'
    lockstep = True
    sim_time = True
    #: freshness is the sample itself: nothing to note per accepted message (on_accepted)
    tracks_accepted = False
    #: nothing to account per tick (account_tick, watch_inputs)
    per_tick = False

    def make_clock(self, group):
        return LockstepClock(group)

    def monitors_wire(self, inp) -> bool:
        return not inp.local

    def is_fresh(self, node, inp) -> bool:
        return inp.value_sample is not None

    def check_stamp(self, node, k: int, ns: int) -> None:
        group = node.group
        nxt = group.next_sample()  # None while the group joins a running graph
        if nxt is not None and k > nxt + group.window + 2 + node.ahead_ns // node.ts_ns:
            raise InputRefused('ahead of clock')

    def check_graph(self, node) -> None:
        clocks = node.count_publishers(topics.topic('clock').name)
        if clocks > 1:
            node.set_fault('second_lockstep_graph', f'{clocks} publishers of /clock: '
                           'another lockstep graph in this ROS domain')
        else:
            node.clear_fault('second_lockstep_graph')
        node.check_stall()

    def snapshot(self, node):
        nxt = node.group.next_sample()
        return ('joining' if nxt is None else str(nxt)), tuple(node.group.waiting_for())


REALTIME = RealTime()
LOCKSTEP = Lockstep()


def time_mode(lockstep: bool) -> TimeMode:
    """Return the time mode of the ``lockstep`` parameter."""
    return LOCKSTEP if lockstep else REALTIME


def mode_of(name: Optional[str]) -> TimeMode:
    """Return the time mode named ``realtime`` or ``lockstep`` (ValueError otherwise)."""
    for m in (REALTIME, LOCKSTEP):
        if m.name == name:
            return m
    raise ValueError(f'time mode {name!r} not allowed: one of realtime, lockstep')
