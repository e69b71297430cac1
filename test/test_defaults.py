"""The nodes' default parameters are the calibrated ones the offline bench uses."""

from ceva_ros.core.bench import reference_for, Scenario
from ceva_ros.core.ecu import EcuConfig
import pytest


def test_ecu_reference_times_are_the_40c_open_loop_valve():
    # Section 4.2: the 40 degC open-loop valve is the desired profile; the ECU's Delta
    # t_desired (eq 15) is what the detectors measure on it.
    ref = reference_for(Scenario())
    cfg = EcuConfig()
    assert cfg.ref_opening_time_s == pytest.approx(ref.opening_elapsed_s, abs=1e-12)
    assert cfg.ref_closing_time_s == pytest.approx(ref.closing_elapsed_s, abs=1e-12)
    # and the plant truth behind it: Table 1's 6 ms / 5 ms within 1 ms
    assert abs(ref.opening_time_s - 6e-3) <= 1e-3
    assert abs(ref.closing_time_s - 5e-3) <= 1e-3
