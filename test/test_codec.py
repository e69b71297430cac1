"""
The fast CDR codecs against rclpy's own serializer (an independent reference).

Every JointState signal of the topic map, plus alignment cases (odd name lengths, empty
velocity / effort, a non-empty frame_id from another writer), the lockstep TimeReference and
Clock, and broken buffers (refused, never an exception other than InputRefused).
"""

import math
import random
import struct

from ceva_ros.ros import topics
from ceva_ros.ros.codec import (
    ClockCodec, decode_joint_state, InputRefused, JointCodec, read_stamp, TimeReferenceCodec)
from ceva_ros.ros.topics import SIGNAL_FIELDS
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference

#: Alignment cases: odd name lengths, one / many channels, every field combination.
EXTRA_CASES = [
    (('a',), ('position',)),
    (('abc', 'de', 'fghij'), ('velocity',)),
    (('x' * 7,), ('position', 'effort')),
    (('q', 'rr', 'sss', 'tttt'), ('velocity', 'effort')),
    (('long_channel_name_13',), ('position', 'velocity')),
    ((), ('position',)),
]


def test_signal_fields_cover_every_joint_state_topic():
    joint = {t.key for t in topics.TOPICS.values() if t.msg_type is JointState}
    assert set(SIGNAL_FIELDS) == joint


def _cases():
    out = [(topics.topic(k).channels, f) for k, f in SIGNAL_FIELDS.items()]
    return out + EXTRA_CASES


def _values(rng, n):
    return [rng.choice([0.0, -0.0, 1.0, 1e-300, -2.5e7, math.pi]) * rng.random()
            for _ in range(n)]


def _reference(channels, fields, sec, nsec, arrays, frame_id=''):
    msg = JointState(name=list(channels))
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = nsec
    msg.header.frame_id = frame_id
    for f, v in zip(('position', 'velocity', 'effort'), arrays):
        setattr(msg, f, v)
    return msg


def _meaningful(ref: bytes, size: int) -> bytes:
    """Cut what rclpy's serialize_message may append (uninitialised bytes) after the message."""
    assert len(ref) >= size
    return ref[:size]


def _mask_padding(codec, data: bytes) -> bytes:
    """Zero the padding bytes of a template-layout buffer (Fast CDR leaves them unset)."""
    tmpl = codec.template
    zeroed = bytearray(data[:len(tmpl)])
    x = struct.unpack('<d', b'\x11' * 8)[0]  # no zero byte
    ones = codec.pack(-1, 0xFFFFFFFF, *[[x] * c for c in codec.counts])
    for i, (a, b) in enumerate(zip(tmpl, ones)):
        if a == 0 and b == 0:  # zero in the template whatever the values: padding or a count 0
            zeroed[i] = 0
    return bytes(zeroed)


@pytest.mark.parametrize('channels,fields', _cases())
def test_pack_equals_rclpy_serialization(channels, fields):
    rng = random.Random(len(channels) * 31 + len(fields))
    codec = JointCodec(channels, fields)
    for _ in range(20):
        sec, nsec = rng.randrange(0, 2 ** 31), rng.randrange(0, 10 ** 9)
        arrays = [_values(rng, len(channels)) if f in fields else []
                  for f in ('position', 'velocity', 'effort')]
        data = codec.pack(sec, nsec, *arrays)
        assert isinstance(data, bytes) and data[:4] == b'\x00\x01\x00\x00'
        ref = serialize_message(_reference(channels, fields, sec, nsec, arrays))
        assert _mask_padding(codec, data) == _mask_padding(codec, _meaningful(ref, len(data)))
        # rclpy reads our bytes back as the same message
        back = deserialize_message(data, JointState)
        assert list(back.name) == list(channels)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nsec)
        assert back.header.frame_id == ''
        for f, v in zip(('position', 'velocity', 'effort'), arrays):
            assert list(getattr(back, f)) == v
        # and our decoder reads both ours and rclpy's
        for buf in (data, ref):
            got = codec.unpack(buf)
            assert got == (sec, nsec) + tuple(tuple(v) for v in arrays)
        assert read_stamp(data) == (sec, nsec)


def test_unpack_foreign_writers():
    """A frame_id, other array lengths, garbage padding: the general decoder is used."""
    codec = JointCodec(topics.VALVE_STATE_CHANNELS, ('position', 'velocity', 'effort'))
    n = len(topics.VALVE_STATE_CHANNELS)
    arrays = [[1.5] * n, [], [2.0, 3.0]]
    msg = _reference(topics.VALVE_STATE_CHANNELS, (), 3, 4, arrays, frame_id='odd_frame')
    assert codec.unpack(serialize_message(msg)) == (3, 4, (1.5,) * n, (), (2.0, 3.0))
    ours = bytearray(codec.pack(3, 4, [1.0] * n, [2.0] * n, [3.0] * n))
    ours[17:20] = b'\xaa\xbb\xcc'  # padding after the empty frame_id
    assert codec.unpack(bytes(ours)) == (3, 4, (1.0,) * n, (2.0,) * n, (3.0,) * n)


def test_wrong_names_refused_with_the_input_reasons():
    codec = JointCodec(('servo_valve',), ('effort',))
    for names, reason in ((['other'], 'wrong names'), (['servo_valvf'], 'wrong names'),
                          (['servo_valve', 'x'], 'wrong length'), ([], 'wrong length')):
        data = serialize_message(JointState(name=names, effort=[1.0]))
        with pytest.raises(InputRefused, match=f'^{reason}$'):
            codec.unpack(data)
        with pytest.raises(InputRefused, match=f'^{reason}$'):
            codec.from_msg(JointState(name=names, effort=[1.0]))
    assert codec.from_msg(JointState(name=['servo_valve'], effort=[2.0])) == (
        0, 0, (), (), (2.0,))


def test_malformed_and_truncated_refused():
    rng = random.Random(7)
    for key, fields in SIGNAL_FIELDS.items():
        codec = JointCodec(topics.topic(key).channels, fields)
        data = codec.pack(1, 2, *[[0.5] * c for c in codec.counts])
        broken = [b'', b'\x00', b'\x00\x01\x00\x00', data[:4] + b'\xff' * 4, b'\x00\x00' +
                  data[2:], data[:13] + b'\xff\xff\xff\x7f' + data[17:]]
        broken += [data[:n] for n in range(0, len(data), 3)]
        broken += [bytes(rng.randrange(256) for _ in range(rng.randrange(80))) for _ in range(200)]
        for b in broken:
            try:
                codec.unpack(b)
            except InputRefused as exc:
                assert str(exc) in ('malformed message', 'wrong names', 'wrong length')
        for b in broken[:4]:
            with pytest.raises(InputRefused, match='malformed'):
                decode_joint_state(b)
        with pytest.raises(InputRefused, match='malformed'):
            read_stamp(b'\x00\x01')


def test_time_reference_and_clock():
    codec = TimeReferenceCodec('/ceva/plant_emulator')
    data = codec.pack(12, 345, 6, 78)
    msg = deserialize_message(data, TimeReference)
    assert msg.source == '/ceva/plant_emulator' and msg.header.frame_id == ''
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345)
    assert (msg.time_ref.sec, msg.time_ref.nanosec) == (6, 78)
    ref = TimeReference(source='/ceva/plant_emulator')
    ref.header.stamp.sec, ref.header.stamp.nanosec = 12, 345
    ref.time_ref.sec, ref.time_ref.nanosec = 6, 78
    assert TimeReferenceCodec.unpack(serialize_message(ref)) == (
        12, 345, 6, 78, '/ceva/plant_emulator')
    assert TimeReferenceCodec.unpack(data) == (12, 345, 6, 78, '/ceva/plant_emulator')
    with pytest.raises(InputRefused):
        TimeReferenceCodec.unpack(data[:-3])
    clk = ClockCodec.pack(9, 10)
    c = deserialize_message(clk, Clock)
    assert (c.clock.sec, c.clock.nanosec) == (9, 10)
    cref = Clock()
    cref.clock.sec, cref.clock.nanosec = 9, 10
    assert ClockCodec.unpack(serialize_message(cref)) == (9, 10)


def test_diagnostic_array_is_what_rclpy_serializes():
    """
    A DiagnosticArray packed from plain values reads back as the message rclpy would build.

    Random statuses (unicode, empty strings and lists, every level), bytes of rclpy's own
    length (Fast CDR leaves padding bytes uninitialised, so the bytes may differ there).
    """
    from ceva_ros.ros.codec import DiagnosticArrayCodec
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    rng = random.Random(7)

    def text(n):
        return ''.join(rng.choice('abcXYZ_/ 0.9\u00e9\u2699') for _ in range(rng.randint(0, n)))
    for trial in range(200):
        statuses = [(rng.randint(0, 3), text(20), text(30), text(7),
                     [(text(15), text(9)) for _ in range(rng.randint(0, 6))])
                    for _ in range(rng.randint(0, 3))]
        arr = DiagnosticArray()
        arr.header.stamp.sec = 7 * trial - 100
        arr.header.stamp.nanosec = 1_234_567 * trial
        arr.header.frame_id = text(5)
        arr.status = [DiagnosticStatus(level=bytes([lv]), name=n, message=m, hardware_id=h,
                                       values=[KeyValue(key=k, value=v) for k, v in kv])
                      for lv, n, m, h, kv in statuses]
        data = DiagnosticArrayCodec.pack(arr.header.stamp.sec, arr.header.stamp.nanosec,
                                         statuses, arr.header.frame_id)
        assert len(data) == len(serialize_message(arr))
        assert deserialize_message(data, DiagnosticArray) == arr, trial
