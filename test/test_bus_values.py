"""
In-process wires by value: what a publisher hands its in-process consumers is what they decode.

A node of a process group gives its in-process consumers the value the topic's canonical
decoder (``ceva_ros.ros.signals.CANONICAL``) would make of the message it publishes, so that
they skip decoding. These tests encode each message through the topic's own codec, as DDS
carries it, decode it with the canonical decoder, and compare with the value handed over; a
message the decoder refuses must hand over None (the consumer then decodes and refuses it).
"""

import math

from ceva_ros.core.ecu import EcuConfig, EcuTimingGenerator
from ceva_ros.core.sensors import DetectorOutput
from ceva_ros.ros import topics
from ceva_ros.ros.codec import InputRefused, JointCodec
from ceva_ros.ros.signals import (
    CANONICAL, detector_bus_value, detector_state_values, ecu_bus_value, ecu_desired_values,
    ecu_wire, parse_detector_state, parse_ecu_desired)
import pytest


def _through_dds(key, values):
    """Encode ``values`` (the topic's channels in order) to CDR and decode them again."""
    t = topics.topic(key)
    arrays = {f: [0.0] * len(t.channels) for f in ('position', 'velocity', 'effort')}
    for name, v in zip(t.channels, values):
        ch = t.layout.channel(name)
        arrays[ch.field][ch.index] = v
    codec = JointCodec(t.channels, t.layout.fields)
    fields = [tuple(arrays[f]) if f in t.layout.fields else () for f in
              ('position', 'velocity', 'effort')]
    return codec.unpack(codec.pack(12, 345, *fields))


def _same(a, b):
    assert type(a) is type(b)
    for x, y in zip(a, b):
        assert type(x) is type(y), (a, b)
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), (a, b)


DETECTOR_OUTPUTS = [
    DetectorOutput(False, False, math.nan, 0, 0),
    DetectorOutput(True, False, math.nan, 0, 3),
    DetectorOutput(True, True, 0.00412, 1, 0),
    DetectorOutput(False, False, 0.00412, 7, 2),
    DetectorOutput(True, True, 0.0, 2, 0),
    DetectorOutput(True, False, 0.002, 0, 1),
    DetectorOutput(True, True, 10.0, 2, 0),
]


@pytest.mark.parametrize('out', DETECTOR_OUTPUTS)
def test_detector_state_by_value_is_what_the_message_decodes_to(out):
    decoded = parse_detector_state(_through_dds('open_detector_state',
                                                detector_state_values(out)))
    _same(detector_bus_value(out), decoded)


@pytest.mark.parametrize('out', [DetectorOutput(True, True, 10.5, 1, 0),
                                 DetectorOutput(True, True, -1e-3, 1, 0)])
def test_a_detector_state_the_decoder_refuses_is_not_handed_over(out):
    assert detector_bus_value(out) is None
    with pytest.raises(InputRefused):
        parse_detector_state(_through_dds('close_detector_state', detector_state_values(out)))


@pytest.mark.parametrize('origin', [0, 1, 4321])
def test_ecu_schedule_by_value_is_what_the_message_decodes_to(origin):
    ecu = EcuTimingGenerator(EcuConfig(rpm=1000.0))
    compared = 0
    for k in range(400):  # three cycles at 1000 rpm, preview on and off
        out = ecu.update(k * 1e-3, 1e-3)
        wire = ecu_wire(out, origin)
        value = ecu_bus_value(*wire)
        if value is None:  # (a sample index before the wire frame's 0)
            with pytest.raises(InputRefused):
                parse_ecu_desired(_through_dds('ecu_desired', ecu_desired_values(wire)))
            continue
        _same(value, parse_ecu_desired(_through_dds('ecu_desired', ecu_desired_values(wire))))
        compared += 1
    assert compared >= 390


def test_an_ecu_schedule_the_decoder_refuses_is_not_handed_over():
    wire = (True, 3, 0, -1, 10, 12, 20, 1000.0)
    assert ecu_bus_value(*wire) is None
    assert ecu_bus_value(True, 3, 0, 1, 10, 12, 20, 0.0) is None
    with pytest.raises(InputRefused):
        parse_ecu_desired(_through_dds('ecu_desired', ecu_desired_values(wire)))


def test_every_in_process_wire_is_handed_over_by_value():
    from ceva_ros.core.wiring import WIRES
    consumed = {k for k, w in WIRES.items() if w.consumers}
    assert consumed <= set(CANONICAL)
