"""
A gap is not a measurement: after lost or skipped samples the controller's cycle does not count.

Planted: a controller settled by the offline bench gets a closing measurement of 1.98 s (what
a 2 s freeze of its process looks like to it). Right after a jump of 2,000 samples (the frozen
process's clock catching up) or a lost input, the measurement is discarded: K and the
advances stay. The same measurement without a gap moves them (the test's control).
"""

import copy

from ceva_ros.core.bench import Bench, Scenario
from ceva_ros.core.steps import GAP_HOLD_SAMPLES, LOST
import pytest


@pytest.fixture(scope='module')
def settled():
    """Return a bench whose controller settled at K > 0 (cold valve, sensorless)."""
    b = Bench(Scenario(oil_temp_c=-3.0, cycles=8, controller='paper-sensorless'))
    b._advance(6 * b.cycle_samples)
    st = b.steps['timing_controller'].core.state
    while not any(p.off_sample is not None and p.off_sample < b.k and not p.close_measured
                  for p in st.pulses):  # right after a closing edge, before its event
        b._advance(1)
    return b


def _planted(bench, jump, lose=None):
    """Give the settled controller one closing measurement of 1.98 s; return (before, after)."""
    step = copy.deepcopy(bench.steps['timing_controller'])
    view = dict(bench._cur)
    before = step.last
    d = view['close_detector_state']
    k = bench.k + jump
    inputs = dict(view)
    if lose is not None:
        step.step(k - 1, (k - 1) * bench.Ts, bench.Ts, dict(view, **{lose: LOST}), {})
    inputs['close_detector_state'] = d._replace(event=True, elapsed_s=1.98, count=d.count + 1)
    after = step.step(k, k * bench.Ts, bench.Ts, inputs, {})
    return step, before, after


def test_a_measurement_after_skipped_samples_moves_nothing(settled):
    """K and the advances stay after a 2,000-sample jump."""
    _, before, after = _planted(settled, jump=2000)
    assert before.k > 0
    assert (after.k, after.k_open, after.k_close) == (before.k, before.k_open, before.k_close)


def test_a_measurement_right_after_a_lost_input_moves_nothing(settled):
    step, before, after = _planted(settled, jump=1, lose='b_hat')
    assert after.k_close == before.k_close
    assert step._gap_until is not None and step._gap_until >= settled.k + GAP_HOLD_SAMPLES - 1


def test_the_same_measurement_without_a_gap_is_used(settled):
    step, before, after = _planted(settled, jump=0)
    assert step._gap_until is None
    # the controller took it: its closing event error is the planted elapsed time's
    assert step.core.state.event_error_close_s > 1.9
    assert after.event_error_close_s > 1.9 and before.event_error_close_s < 0.1


@pytest.mark.parametrize('jump, lose', [(2000, None), (1, 'b_hat')])
def test_after_a_gap_the_planted_measurement_is_not_taken(settled, jump, lose):
    step, before, after = _planted(settled, jump=jump, lose=lose)
    assert step.core.state.event_error_close_s == before.event_error_close_s < 0.1


@pytest.mark.parametrize('rpm', [600.0, 1000.0, 2000.0])
def test_the_hold_is_one_engine_cycle_at_the_schedule_s_speed(rpm):
    """After a jump the hold lasts 120 / rpm s: 200 samples at 600 rpm, 60 at 2000."""
    b = Bench(Scenario(oil_temp_c=40.0, rpm=rpm, cycles=3, controller='paper-sensorless'))
    b._advance(b.cycle_samples)
    step = b.steps['timing_controller']
    k = b.k + 2000
    step.step(k, k * b.Ts, b.Ts, dict(b._cur), {})
    assert step._gap_until == k + round(120.0 / rpm / b.Ts)
