"""
A frozen MicroAutoBox process (SIGSTOP for 2 s, then SIGCONT) is safe and measures nothing.

Real time, the paper's sensorless controller at 40 degC (K = 0 on a quiet machine: the valve is
the reference valve), in the ``bench`` layout (the MicroAutoBox process is stopped) and in the
``each`` layout (the timing controller's own process is stopped). The process is stopped while
the valve is open and continued 2 s later:

* the plant de-energises its servo valve when ``servo/command`` is lost, so the valve is
  seated within ``input_timeout_s`` + 20 ms + its closing stroke of the plant's own samples,
  and stays seated while the process is stopped;
* the frozen cycle is a gap, not a measurement: K moves by at most one step (what a real
  cycle's late command can do) through the two engine cycles after SIGCONT, and no event
  error of the controller's status comes near the freeze's 2 s (at most 50 ms: a loaded
  machine delays real-time commands by a few samples);
* the loop runs on after SIGCONT: the valve opens again, and no clash is taken for a second
  writer (a 2 s freeze is shorter than the 3 s lease of ``config/fastdds.xml``).
"""

import signal
import time

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
from ceva_ros.ros import topics
from ceva_ros.ros.codec import JointCodec
from ceva_ros.ros.timesource import spin_until
import pytest

TS = 1e-3
TIMEOUT_S = 0.02
CLOSING_S = 0.008
OPEN_M, SEATED_M = 6.5e-3, 0.05e-3
_VALVE = JointCodec(topics.VALVE_STATE_CHANNELS, ('position', 'velocity', 'effort'))
_STATUS = JointCodec(topics.topic('controller_status').channels, ('position',))


def _lift(g, k):
    raw = g.collector.raw['valve_state'].get(k)
    return None if raw is None else _VALVE.unpack(raw)[2][0]


def _status(g, k):
    raw = g.collector.raw['controller_status'].get(k)
    return None if raw is None else _STATUS.unpack(raw)[2]


def _now_k():
    return time.time_ns() // 1_000_000


def _opened_since(g, start, timeout):
    def opened():
        return any(k >= start and (_lift(g, k) or 0.0) > OPEN_M
                   for k in list(g.collector.raw['valve_state'])[-200:])
    return spin_until(g.executor, opened, timeout)


@pytest.mark.parametrize('layout', ['bench', 'each'])
def test_a_frozen_microautobox_is_safe_and_measures_nothing(layout):
    sc = Scenario(oil_temp_c=40.0, rpm=600.0, cycles=1, controller='paper-sensorless')
    params = {'samples': 0, 'spin_margin_s': 0.0}
    channels = list(topics.topic('controller_status').channels)
    i_k, i_open, i_close = (channels.index(c) for c in
                            ('K', 'event_error_open_s', 'event_error_close_s'))
    ns = f'/freeze_{layout}'
    with Graph(sc, 'realtime', layout, namespace=ns, params={'*': params},
               watch=('valve_state', 'controller_status')) as g:
        g.release_groups()
        assert _opened_since(g, _now_k(), 20.0), 'the valve never opened'
        # two cycles measured first (K settles at 0 at 40 degC)
        spin_until(g.executor, lambda: False, 0.5)
        assert _opened_since(g, _now_k(), 5.0)
        spin_until(g.executor, lambda: False, 0.005)  # inside the pulse
        proc = g.processes.process(','.join(g.group_of('timing_controller')))
        k_stop = _now_k()
        proc.send_signal(signal.SIGSTOP)
        try:
            spin_until(g.executor, lambda: False, 2.0)
        finally:
            proc.send_signal(signal.SIGCONT)
        k_cont = _now_k()
        assert _opened_since(g, k_cont, 10.0), 'the loop did not run on after SIGCONT'
        spin_until(g.executor, lambda: False, 2.0)  # some cycles after the freeze
        # the plant's samples: its own record (the group's sample log, by sample), and what
        # the harness saw live (a loaded machine may stall the observer, not the plant)
        g.logs.update()
        own = {k: v[0][0] for k, v in g.data().get('valve_state', {}).items() if v[0]}
        seen = {k: _lift(g, k) for k in g.collector.raw['valve_state']}
        assert own, 'no record of the plant'
        lifts = {**seen, **own}
        ticks = [k for k in range(k_stop + 1, k_cont) if lifts.get(k) is not None]
        budget = int((TIMEOUT_S + 0.02 + CLOSING_S) / TS)
        diag = [(w.get('ticks'), w.get('skipped_samples')) for w in
                g.collector.diag.get(f'{ns}/plant_emulator', [])]
        assert len(ticks) > budget + 500, \
            f'the plant did not run on during the freeze: {len(ticks)} samples seen; {diag}'
        assert max(lifts[k] for k in ticks[budget:]) < SEATED_M, \
            'the valve did not stay seated while the MicroAutoBox was stopped'
        stored = g.collector.raw['controller_status']
        before = [s for s in (_status(g, k) for k in sorted(stored) if k < k_stop)
                  if s is not None][-1:]
        after = [(k, s) for k, s in ((k, _status(g, k)) for k in sorted(stored) if k > k_stop)
                 if s is not None]
        assert before and after, 'no controller status before or after the freeze'
        k_before = before[0][i_k]
        # the frozen cycle is no measurement: through the two engine cycles after SIGCONT,
        # when it would be taken, K moves by at most the one step a real cycle's late command
        # can cause in real time (the frozen cycle read as 2 s off moved it 0 -> 2 -> 3); the
        # event errors below say exactly that nothing near 2 s was measured
        cycle = int(round(120.0 / sc.rpm / TS))
        first = [s[i_k] for k, s in after if k <= k_cont + 2 * cycle]
        assert first and all(abs(x - k_before) <= 1.0 for x in first), \
            f'K moved on the frozen cycle: {k_before} before, {sorted(set(first))} after'
        for k, s in after:  # a frozen cycle measured would read as an event about 2 s off
            for i in (i_open, i_close):
                assert not abs(s[i]) > 0.05, f'a frozen cycle measured: {s[i]} s at +{k - k_stop}'
        for n in g.bench_nodes:
            for w in g.collector.diag.get(f'{ns}/{n}', []):
                assert 'second_publisher' not in w.get('faults', '')
