"""
The cable: a group's wires to the other groups in one message per sample, taken as their own.

What the consumer makes of a wire taken from the cable must be what it makes of the wire's own
message (the reference: the wire's ``JointCodec`` packing and unpacking it), and the layouts
must put on a cable exactly the wires that cross to another group.
"""

import math

from ceva_ros.core.topology import cable_name, cable_of, cable_wires, parse_groups
from ceva_ros.nodes.registry import HARDWARE, MICROAUTOBOX, PRESETS
from ceva_ros.ros import topics
from ceva_ros.ros.cable import CableIn, CableLayout
from ceva_ros.ros.codec import InputRefused, JointCodec
import pytest

TS_NS = 1_000_000
HW_WIRES = ('laser_lift', 'open_detector_state', 'close_detector_state')


def test_the_paper_layouts_put_the_crossing_wires_on_one_cable():
    bench = PRESETS['bench']
    assert cable_wires(bench, HARDWARE) == HW_WIRES
    assert cable_wires(bench, MICROAUTOBOX) == ()  # (servo/command alone: no cable)
    assert cable_of(bench, 'laser_lift') == HARDWARE
    assert cable_of(bench, 'valve_state') is None  # (stays inside the hardware process)
    assert cable_of(bench, 'servo_command') is None
    assert cable_name(HARDWARE) == '_cable/plant_emulator'
    each = PRESETS['each']
    assert cable_wires(each, ('plant_emulator',)) == ('valve_state', 'laser_lift')
    assert cable_wires(each, ('open_detector',)) == ()
    assert cable_wires(PRESETS['one'], PRESETS['one'][0]) == ()
    engine = parse_groups('engine_hardware:engine_controller')
    assert cable_wires(engine, ('engine_hardware',)) == (
        'engine_laser_lift', 'engine_open_detector_state', 'engine_close_detector_state')
    # a consumer in no group (a user's controller of its own) takes the wire's own topic
    without = parse_groups('plant_emulator,open_detector,close_detector:damping_identifier,'
                           'ecu_timing_generator')
    assert cable_wires(without, HARDWARE) == ()


@pytest.mark.parametrize('text, says', [
    ('plant_emulator:valve', "unknown block 'valve'"),
    ('plant_emulator,ecu_timing_generator:plant_emulator', "'plant_emulator' is in two"),
    ('plant_emulator::ecu_timing_generator', 'give groups of blocks'),
    ('', 'give groups of blocks'),
])
def test_a_bad_layout_is_refused_naming_what_is_wrong(text, says):
    with pytest.raises(ValueError, match=says):
        parse_groups(text)


def _payloads(k):
    sec, nsec = divmod(k * TS_NS, 1_000_000_000)
    return {
        'laser_lift': (sec, nsec, (float('nan'),), (), ()),
        'open_detector_state': (sec, nsec, (1.0, 0.0123, 7.0, 0.0, 1.0), (), ()),
        'close_detector_state': (sec, nsec, (0.0, 0.25, 3.0, 1.0, 0.0), (), ()),
    }


def _own_message(key, payload):
    codec = JointCodec(topics.topic(key).channels, topics.topic(key).layout.fields)
    return codec.unpack(codec.pack(*payload))


def _same(a, b):
    assert a[:2] == b[:2]
    for x, y in zip(a[2:], b[2:]):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            assert (math.isnan(u) and math.isnan(v)) or u == v


def test_a_wire_from_the_cable_is_what_its_own_message_gives():
    layout = CableLayout(HW_WIRES)
    k = 123_456
    sent = _payloads(k)
    data = layout.pack(k, TS_NS, [(k, sent[key]) for key in HW_WIRES])
    got = layout.split(data)
    assert [key for key, _ns, _p in got] == list(HW_WIRES)
    for key, ns, payload in got:
        assert ns == k * TS_NS
        _same(payload, _own_message(key, sent[key]))


def test_a_wire_not_published_at_the_sample_is_not_on_its_cable():
    layout = CableLayout(HW_WIRES)
    k = 50
    sent = _payloads(k)
    data = layout.pack(k, TS_NS, [(k, sent['laser_lift']), (k - 1, sent['open_detector_state']),
                                  (None, None)])
    assert [key for key, _ns, _p in layout.split(data)] == ['laser_lift']
    assert layout.pack(k, TS_NS, [(None, None)] * 3) is None  # nothing of k: no message


class _Input:
    def __init__(self, key):
        self.topic = topics.topic(key)
        self.arrived, self.refused = [], []

    def arrive(self, ns, payload):
        self.arrived.append((ns, payload))

    def refuse(self, reason):
        self.refused.append(reason)


def test_a_message_of_another_layout_is_refused_by_every_input_it_feeds():
    cable = CableIn.__new__(CableIn)  # (no DDS: its message handling only)
    cable.layout = CableLayout(HW_WIRES)
    ins = [_Input(k) for k in HW_WIRES]
    cable.inputs = {k: [i] for k, i in zip(HW_WIRES, ins)}
    other = CableLayout(('valve_state', 'laser_lift'))
    k = 9
    sec, nsec = divmod(k * TS_NS, 1_000_000_000)
    data = other.pack(k, TS_NS, [(k, (sec, nsec, (0.0,) * 10, (0.0,) * 10, (0.0,) * 10)),
                                 (k, (sec, nsec, (1e-3,), (), ()))])
    cable.on_raw(data)
    assert all(i.refused in (['wrong names'], ['wrong length']) and not i.arrived for i in ins), \
        [i.refused for i in ins]
    cable.on_raw(b'\x00\x01 not a message')
    assert all(len(i.refused) == 2 for i in ins)
    good = cable.layout.pack(k, TS_NS, [(k, p) for p in _payloads(k).values()])
    cable.on_raw(good)
    assert [len(i.arrived) for i in ins] == [1, 1, 1]
    with pytest.raises(InputRefused):
        cable.layout.split(data)


class _Node:
    def __init__(self, layout):
        self.params = {'cable_layout': layout}


def test_a_process_knows_its_place_in_the_layout_or_refuses_one_that_splits_it():
    from ceva_ros.ros.group import ProcessGroup
    hw = ProcessGroup(HARDWARE, presets=PRESETS)
    assert hw.cable_plan(_Node('bench')) == (PRESETS['bench'], HARDWARE)
    assert hw.cabled(_Node('bench'), 'laser_lift')
    assert not hw.cabled(_Node('bench'), 'valve_state')
    assert ProcessGroup(HARDWARE).cable_plan(_Node('')) == ()  # (no cables)
    # a user's node of its own, outside the layout's groups: no cable, the wires' own topics
    mine = ProcessGroup(['timing_controller'])
    plan = mine.cable_plan(_Node('plant_emulator,open_detector,close_detector:'
                                 'damping_identifier,ecu_timing_generator'))
    assert plan[1] == () and not mine.cabled(_Node(''), 'servo_command')
    with pytest.raises(ValueError, match=r'cable_layout=.bench.: it splits the nodes'):
        ProcessGroup(['plant_emulator', 'ecu_timing_generator'], presets=PRESETS).cable_plan(
            _Node('bench'))
    with pytest.raises(ValueError, match="parameter cable_layout: layout 'nope'"):
        ProcessGroup(HARDWARE).cable_plan(_Node('nope'))
