"""Tests of the laser sensor and the open / close detectors (Table 1, Figure 11, eq 15)."""

import copy
import math

from ceva_ros.core.sensors import (DetectorConfig, EventDetector, is_command_on, LaserConfig,
                                   LaserSensor)
import numpy as np
import pytest

TS = 1e-3
X_MAX = 7.1e-3


def run_detector(det, lifts, commands):
    """Feed a detector a planted lift / command trajectory; return the outputs."""
    return [det.update(k * TS, TS, x, c) for k, (x, c) in enumerate(zip(lifts, commands))]


def pulse_commands(n, on, off):
    """Command on for samples on <= k < off."""
    return [on <= k < off for k in range(n)]


def test_laser_ideal_by_default():
    s = LaserSensor()
    for k, x in enumerate([0.0, 1.234567e-3, 7.1e-3, -1e-6]):
        assert s.update(k * TS, TS, x) == x


def test_laser_resolution_and_clip():
    s = LaserSensor(LaserConfig(resolution_m=0.5e-6, clip=True, range_max_m=7.0e-3))
    assert s.update(0.0, TS, 1.00026e-3) == pytest.approx(1.0005e-3, abs=1e-15)
    assert s.update(TS, TS, 7.2e-3) == 7.0e-3
    assert s.update(2 * TS, TS, -1e-5) == 0.0


def test_laser_noise_is_seeded_and_has_the_configured_std():
    cfg = LaserConfig(noise_std_m=2e-6, seed=7)
    a = LaserSensor(cfg)
    b = LaserSensor(cfg)
    xa = np.array([a.update(k * TS, TS, 3e-3) for k in range(4000)])
    xb = np.array([b.update(k * TS, TS, 3e-3) for k in range(4000)])
    assert np.array_equal(xa, xb)
    assert np.std(xa - 3e-3) == pytest.approx(2e-6, rel=0.05)
    assert abs(np.mean(xa - 3e-3)) < 2e-7
    c = LaserSensor(LaserConfig(noise_std_m=2e-6, seed=8))
    assert c.update(0.0, TS, 3e-3) != xa[0]


def test_laser_state_snapshot_replays():
    s = LaserSensor(LaserConfig(noise_std_m=1e-6, seed=3))
    s.update(0.0, TS, 0.0)
    snap = copy.deepcopy(s.state)
    first = [s.update(k * TS, TS, 1e-3) for k in range(1, 5)]
    s.state = snap
    assert [s.update(k * TS, TS, 1e-3) for k in range(1, 5)] == first


def ramp_lift(n, start, rise, fall_start=None, fall=None):
    """Lift 0 until start, linear to X_MAX over rise samples, back to 0 from fall_start."""
    out = []
    for k in range(n):
        x = 0.0
        if k >= start:
            x = min(1.0, (k - start) / rise) * X_MAX
        if fall_start is not None and k >= fall_start:
            x = max(0.0, 1.0 - (k - fall_start) / fall) * X_MAX
        out.append(x)
    return out


def test_open_detector_elapsed_exact_sample_count():
    # command rises at k=10; the lift ramps from k=12 and reaches 7.0 mm (7.1 - 0.1) where
    # (k - 12)/6 * 7.1 >= 7.0, i.e. k - 12 >= 5.915 -> k = 18: elapsed 8 samples.
    n = 60
    lifts = ramp_lift(n, 12, 6, 40, 6)
    outs = run_detector(EventDetector(), lifts, pulse_commands(n, 10, 35))
    events = [k for k, o in enumerate(outs) if o.event]
    assert events == [18]
    assert outs[18].elapsed_s == pytest.approx(8 * TS, abs=1e-15)
    assert outs[18].count == 1 and outs[-1].count == 1
    assert math.isnan(outs[17].elapsed_s)
    assert outs[18].contact and not outs[17].contact
    assert outs[-1].missed == 0


def test_close_detector_elapsed_exact_sample_count():
    # falling command edge at k=35; lift falls from k=40 linearly to 0 at k=46;
    # lift <= 0.05 mm when 1 - (k-40)/6 <= 0.05/7.1 -> k - 40 >= 5.958 -> k = 46: 11 samples.
    n = 70
    lifts = ramp_lift(n, 12, 6, 40, 6)
    outs = run_detector(EventDetector(DetectorConfig(kind='close')), lifts,
                        pulse_commands(n, 10, 35))
    events = [k for k, o in enumerate(outs) if o.event]
    assert events == [46]
    assert outs[46].elapsed_s == pytest.approx(11 * TS, abs=1e-15)
    # contact was made at rest before the command (valve seated), without a measurement
    assert outs[0].contact and outs[0].count == 0


def test_debounce_edge_time_is_first_sample_of_the_run():
    # a one-sample bounce at k=15 (contact then release), then steady contact from k=18
    n = 40
    lifts = [0.0] * n
    lifts[15] = X_MAX
    for k in range(18, n):
        lifts[k] = X_MAX
    cmds = pulse_commands(n, 10, 35)
    plain = run_detector(EventDetector(), lifts, cmds)
    assert [k for k, o in enumerate(plain) if o.event] == [15]
    assert plain[15].elapsed_s == pytest.approx(5 * TS)
    deb = run_detector(EventDetector(DetectorConfig(debounce_samples=3)), lifts, cmds)
    assert [k for k, o in enumerate(deb) if o.event] == [20]
    assert deb[20].elapsed_s == pytest.approx(8 * TS)
    assert not deb[19].contact and deb[20].contact


def test_only_first_detection_counts_and_missed_is_counted():
    n = 120
    lifts = [0.0] * n
    # cycle 1: command 10..30, valve opens at 15, chatters at 20..22, closes at 35
    for k in range(15, 35):
        lifts[k] = X_MAX
    lifts[20] = lifts[21] = 3e-3
    # cycle 2: command 50..60, the valve never reaches full lift
    for k in range(52, 62):
        lifts[k] = 4e-3
    # cycle 3: command 80..100, opens at 86
    for k in range(86, 104):
        lifts[k] = X_MAX
    cmds = [(10 <= k < 30) or (50 <= k < 60) or (80 <= k < 100) for k in range(n)]
    outs = run_detector(EventDetector(), lifts, cmds)
    assert [k for k, o in enumerate(outs) if o.event] == [15, 86]
    assert outs[-1].count == 2
    assert outs[-1].missed == 1
    assert outs[86].elapsed_s == pytest.approx(6 * TS)
    assert outs[70].elapsed_s == pytest.approx(5 * TS)  # last value kept across the miss


def test_contact_before_command_edge_is_not_a_detection():
    # the valve is already fully open when the command rises (no fresh contact edge)
    n = 30
    lifts = [X_MAX] * n
    outs = run_detector(EventDetector(), lifts, pulse_commands(n, 5, 20))
    assert outs[-1].count == 0 and outs[-1].missed == 1


def test_is_command_on_half_scale():
    assert is_command_on(12.0) and not is_command_on(0.0)
    assert not is_command_on(6.0) and is_command_on(6.01)


@pytest.mark.parametrize('kwargs, name', [
    ({'kind': 'middle'}, 'kind'),
    ({'open_threshold_m': 0.0}, 'open_threshold_m'),
    ({'close_threshold_m': -1e-4}, 'close_threshold_m'),
    ({'debounce_samples': 0}, 'debounce_samples'),
    ({'max_lift_m': 0.0}, 'max_lift_m'),
    ({'open_threshold_m': 8e-3}, 'open_threshold_m'),
])
def test_detector_bad_config_names_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DetectorConfig(**kwargs)


@pytest.mark.parametrize('kwargs, name', [
    ({'resolution_m': -1e-6}, 'resolution_m'),
    ({'noise_std_m': -1.0}, 'noise_std_m'),
    ({'range_max_m': 0.0}, 'range_max_m'),
    ({'seed': -1}, 'seed'),
])
def test_laser_bad_config_names_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        LaserConfig(**kwargs)


def test_from_dict_rejects_unknown_names():
    with pytest.raises(ValueError, match='unknown'):
        DetectorConfig.from_dict({'threshold': 1e-4})
    with pytest.raises(ValueError, match='unknown'):
        LaserConfig.from_dict({'noise': 1e-6})
    assert DetectorConfig.from_dict({'kind': 'close'}).kind == 'close'
