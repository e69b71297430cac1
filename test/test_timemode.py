"""
The time modes, one strategy each: what real time and lockstep decide, on planted values.

A node and an input are stand-ins with the fields the modes read; the expected numbers come
from the definitions (period deviation = start - previous start - Ts; a stamp older than
``input_timeout_s`` is stale; lockstep refuses a stamp beyond the next sample + window + 2).
"""

import time
from types import SimpleNamespace

from ceva_ros.ros.codec import InputRefused
from ceva_ros.ros.diagnostics import Histogram
from ceva_ros.ros.timemode import LOCKSTEP, mode_of, REALTIME, time_mode
import pytest

TS_NS = 1_000_000


def _node(**kw):
    base = {'ts_ns': TS_NS, 'late_margin_ns': 1_000_000, '_period_dev_ns': [],
            'period_hist': Histogram(), 'late_ticks': 0, 'ticks': 0, 'tick_steady_ns': 0,
            'ahead_ns': 10_000_000, 'input_timeout_ns': 20_000_000}
    base.update(kw)
    return SimpleNamespace(**base)


def test_modes_are_chosen_once_by_the_parameter_and_by_name():
    assert time_mode(True) is LOCKSTEP and time_mode(False) is REALTIME
    assert mode_of('lockstep') is LOCKSTEP and mode_of('realtime') is REALTIME
    with pytest.raises(ValueError, match='one of realtime, lockstep'):
        mode_of('offline')
    assert LOCKSTEP.sim_time and not REALTIME.sim_time


def test_real_time_accounts_period_deviations_and_late_ticks():
    node = _node()
    starts = [0, 1_000_000, 2_300_000, 4_400_000, 5_400_000]  # periods 1.0, 1.3, 2.1, 1.0 ms
    for s in starts:
        REALTIME.account_tick(node, s)  # (as a tick does: then its own start and count)
        node.tick_steady_ns = s
        node.ticks += 1
    assert node._period_dev_ns == [0, 300_000, 1_100_000, 0]
    assert node.late_ticks == 1  # only the 2.1 ms period exceeds Ts + 1 ms
    lock = _node()
    for s in starts:
        LOCKSTEP.account_tick(lock, s)
        lock.tick_steady_ns = s
        lock.ticks += 1
    assert lock._period_dev_ns == [] and lock.late_ticks == 0


def test_real_time_refuses_stale_and_early_stamps():
    node = _node()
    now = time.time_ns()
    REALTIME.check_stamp(node, 0, now - 5_000_000)  # 5 ms old: fine
    with pytest.raises(InputRefused, match='stale'):
        REALTIME.check_stamp(node, 0, now - 100_000_000)
    with pytest.raises(InputRefused, match='ahead of clock'):
        REALTIME.check_stamp(node, 0, now + 1_000_000_000)


def test_lockstep_refuses_only_stamps_beyond_its_window():
    group = SimpleNamespace(next_sample=lambda: 100, window=8)
    node = _node(group=group, ahead_ns=10_000_000)
    limit = 100 + 8 + 2 + 10  # next sample + window + 2 + max_stamp_ahead in samples
    LOCKSTEP.check_stamp(node, limit, 0)  # old or on time is never refused in lockstep
    LOCKSTEP.check_stamp(node, 0, 0)
    with pytest.raises(InputRefused, match='ahead of clock'):
        LOCKSTEP.check_stamp(node, limit + 1, 0)
    joining = _node(group=SimpleNamespace(next_sample=lambda: None, window=8))
    LOCKSTEP.check_stamp(joining, 10 ** 9, 0)  # joining: nothing known to be ahead of


def test_freshness_and_wire_monitors_follow_the_mode():
    inp = SimpleNamespace(value_sample=None, local=False, fresh=lambda now: now < 5)
    node = SimpleNamespace(tick_steady_ns=3)
    assert not LOCKSTEP.is_fresh(node, inp)
    inp.value_sample = 7
    assert LOCKSTEP.is_fresh(node, inp) and LOCKSTEP.freshness(inp, 99) is None
    assert REALTIME.is_fresh(node, inp) and REALTIME.freshness(inp, 9) is False
    assert LOCKSTEP.monitors_wire(inp) and not REALTIME.monitors_wire(inp)
    inp.local = True
    assert not LOCKSTEP.monitors_wire(inp)
