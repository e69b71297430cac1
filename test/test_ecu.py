"""Tests of the ECU timing generator (desired command v of eq 13, desired events of sec 4.2)."""

from ceva_ros.core.ecu import EcuConfig, EcuTimingGenerator
import pytest

TS = 1e-3

# Table 1's desired opening / closing times (the package default is the detector-measured
# 40 degC valve, 7 / 6 ms)
PAPER_REF = {'ref_opening_time_s': 6e-3, 'ref_closing_time_s': 5e-3}


def run(ecu, n, rpm=None):
    """Step the ECU over samples 0..n-1."""
    return [ecu.update(k * TS, TS, rpm if not callable(rpm) else rpm(k)) for k in range(n)]


def preview_edges(outs):
    """Rising and falling edges of the previewed command, as preview sample indices."""
    rises, falls = [], []
    prev = False
    for o in outs:
        if o.preview_on and not prev:
            rises.append(o.preview_sample)
        if prev and not o.preview_on:
            falls.append(o.preview_sample)
        prev = o.preview_on
    return rises, falls


def test_1000_rpm_default_schedule_hand_computed():
    # 1000 rpm: cycle 120 ms = 120 samples; start 20 ms; open at 0 deg, close at 240 deg = 40 ms.
    outs = run(EcuTimingGenerator(), 400)
    rises, falls = preview_edges(outs)
    assert rises == [20, 140, 260, 380]
    assert falls == [60, 180, 300]
    o = outs[150 - 16]
    assert o.preview_sample == 150 and o.cycle_index == 1
    assert (o.desired_open_cmd_sample, o.desired_close_cmd_sample) == (140, 180)
    # package default: the 40 degC valve as the detectors measure it, 7 ms / 6 ms
    assert (o.desired_open_event_sample, o.desired_close_event_sample) == (147, 186)
    assert o.rpm == 1000.0 and o.sample == 134
    # before the first cycle: command off, schedule of cycle 0
    assert not outs[0].preview_on and outs[0].cycle_index == 0
    assert outs[0].desired_open_cmd_sample == 20


def test_preview_is_the_desired_command_l_samples_ahead():
    cfg = EcuConfig(**PAPER_REF, lead_samples=20)
    outs = run(EcuTimingGenerator(cfg), 300)
    on = {o.preview_sample: o.preview_on for o in outs}
    for o in outs:
        assert o.preview_sample == o.sample + 20
    # the desired command at sample j is known at sample j - 20 (causality of the preview)
    for j in range(20, 300):
        want = any(s <= j < s + 40 for s in (20, 140, 260))
        assert on[j] == want


@pytest.mark.parametrize('rpm, open_deg, close_deg, rises, falls', [
    # 600 rpm: cycle 200 ms; 90 deg = 25 ms, 300 deg = 83.33 ms -> 83
    (600.0, 90.0, 300.0, [45, 245], [103, 303]),
    # 1100 rpm: cycle 109.0909 ms; 240 deg = 36.36 -> 36; cycle 1 starts 129.09 -> 129,
    # close 165.45 -> 165; cycle 2 starts 238.18 -> 238, close 274.55 -> 275
    (1100.0, 0.0, 240.0, [20, 129, 238], [56, 165, 275]),
    # 1500 rpm: cycle 80 ms; 3 deg = 0.333 ms -> 0; 363 deg = 40.33 ms -> 40
    (1500.0, 3.0, 363.0, [20, 100, 180, 260], [60, 140, 220]),
])
def test_other_speeds_hand_computed(rpm, open_deg, close_deg, rises, falls):
    cfg = EcuConfig(**PAPER_REF, rpm=rpm, open_deg=open_deg, close_deg=close_deg)
    outs = run(EcuTimingGenerator(cfg), 300)
    got_r, got_f = preview_edges(outs)
    assert got_r[:len(rises)] == rises
    assert got_f[:len(falls)] == falls


def test_half_sample_rounds_up():
    # 1000 rpm, 3 deg = 0.5 ms after the 20 ms start -> 20.5 -> 21
    outs = run(EcuTimingGenerator(EcuConfig(**PAPER_REF, open_deg=3.0)), 60)
    assert preview_edges(outs)[0] == [21]


def test_reference_times_give_desired_events():
    cfg = EcuConfig(ref_opening_time_s=7.4e-3, ref_closing_time_s=4.5e-3)
    o = run(EcuTimingGenerator(cfg), 10)[-1]
    # 7.4 -> 7, 4.5 -> 5 (half up)
    assert o.desired_open_event_sample == 20 + 7
    assert o.desired_close_event_sample == 60 + 5


def test_rpm_change_takes_effect_at_the_next_cycle():
    # 1000 rpm until sample 50 then 500 rpm: cycle 0 (20..140) keeps 120 samples; cycle 1 starts
    # at 140 with 240 samples: close at 140 + 80 = 220, cycle 2 at 380.
    outs = run(EcuTimingGenerator(), 400, rpm=lambda k: 1000.0 if k < 50 else 500.0)
    rises, falls = preview_edges(outs)
    assert rises == [20, 140, 380]
    assert falls == [60, 220]
    assert outs[140 - 16].rpm == 500.0 and outs[139 - 16].rpm == 1000.0


def test_start_offset_and_determinism():
    a = run(EcuTimingGenerator(EcuConfig(**PAPER_REF, start_offset_s=0.05)), 300)
    b = run(EcuTimingGenerator(EcuConfig(**PAPER_REF, start_offset_s=0.05)), 300)
    assert a == b
    assert preview_edges(a)[0][0] == 50


@pytest.mark.parametrize('kwargs, name', [
    ({'rpm': 0.0}, 'rpm'),
    ({'rpm': -100.0}, 'rpm'),
    ({'open_deg': 720.0}, 'open_deg'),
    ({'open_deg': -1.0}, 'open_deg'),
    ({'close_deg': 720.0}, 'close_deg'),
    ({'open_deg': 240.0, 'close_deg': 240.0}, 'close_deg'),
    ({'open_deg': 300.0, 'close_deg': 200.0}, 'close_deg'),
    ({'lead_samples': 12}, 'lead_samples'),
    ({'lead_samples': 0}, 'lead_samples'),
    ({'rpm': 200000.0}, 'rpm'),
    ({'sample_time_s': 0.0}, 'sample_time_s'),
])
def test_bad_config_names_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        EcuConfig(**kwargs)


def test_bad_runtime_inputs():
    ecu = EcuTimingGenerator()
    with pytest.raises(ValueError, match='rpm'):
        ecu.update(0.0, TS, 0.0)
    with pytest.raises(ValueError, match='period'):
        ecu.update(0.0, 2e-3)
    with pytest.raises(ValueError, match='unknown'):
        EcuConfig.from_dict({'rmp': 1000.0})
