"""
Wire <-> core conversions of the graph's signals (the encodings of :mod:`ceva_ros.ros.topics`).

Each ``parse_*`` takes a received message, decoded by :class:`ceva_ros.ros.codec.JointCodec`
into ``(sec, nsec, position, velocity, effort)`` (names checked already), and returns the
value a node's core uses, or raises :class:`ceva_ros.ros.codec.InputRefused` (NaN,
infinite, out of range, wrong array length). Sample indices on the wire are wire indices
(stamp frame); the receiving node converts them to its core's frame.
"""

import math
from typing import NamedTuple

from ceva_ros.core.sensors import DetectorOutput
from ceva_ros.ros.codec import finite, InputRefused, joint_values
from ceva_ros.ros.topics import (
    B_HAT_CHANNELS, DETECTOR_STATE_CHANNELS, ECU_DESIRED_CHANNELS, VALVE_STATE_CHANNELS)

#: Servo valve command range (V), Table 1 / section 4.2.
COMMAND_MAX_V = 12.0
#: Plausible lift range of a message (m): a valve lift outside it is a broken message.
LIFT_RANGE_M = (-0.01, 0.05)
#: Plausible damping range (N s/m).
B_HAT_RANGE = (0.0, 1e5)
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__``.
_new = tuple.__new__


def parse_command(msg) -> float:
    """``servo/command``: the command voltage (V), 0..12."""
    v = joint_values(msg, ('servo_valve',), 'effort')[0]
    return finite(v, 'servo command', 0.0, COMMAND_MAX_V)


def parse_valve_lift(msg) -> float:
    """``valve/state``: the true lift (m)."""
    vals = joint_values(msg, VALVE_STATE_CHANNELS, 'position')
    return finite(vals[0], 'lift', *LIFT_RANGE_M)


def parse_laser_lift(msg) -> float:
    """``laser/lift``: the measured lift (m)."""
    return finite(joint_values(msg, ('valve',), 'position')[0], 'lift', *LIFT_RANGE_M)


def parse_b_hat(msg) -> float:
    """``identifier/b_hat``: the identified damping b_hat (N s/m, eqs 6-12)."""
    vals = joint_values(msg, B_HAT_CHANNELS, 'position')
    return finite(vals[0], 'b_hat', *B_HAT_RANGE)


def _count(x: float, what: str) -> int:
    if x < 0 or x != math.floor(x) or x > 2 ** 53:
        raise InputRefused(f'{what} not a count')
    return int(x)


def parse_detector_state(msg):
    """``<kind>_detector/state``: a :class:`ceva_ros.core.sensors.DetectorOutput`."""
    contact, elapsed, count, missed, event = joint_values(msg, DETECTOR_STATE_CHANNELS)
    count = _count(count, 'count')
    missed = _count(missed, 'missed')
    finite(elapsed, 'elapsed_s', 0.0, 10.0)
    if contact not in (0.0, 1.0) or event not in (0.0, 1.0):
        raise InputRefused('flag not 0/1')
    return DetectorOutput(contact=contact == 1.0, event=event == 1.0,
                          elapsed_s=elapsed if count > 0 else math.nan, count=count,
                          missed=missed)


class EcuDesired(NamedTuple):
    """``ecu/desired`` decoded: the channels by name, wire sample indices as ints."""

    preview_on: bool
    preview_samples: int
    cycle_index: int
    open_command_sample: int
    close_command_sample: int
    desired_open_sample: int
    desired_close_sample: int
    rpm: float


def parse_ecu_desired(msg) -> EcuDesired:
    """
    ``ecu/desired``: the values by channel name, wire sample indices as ints.

    Returns an :class:`EcuDesired` (``preview_on`` is v_desired(k + L) of eq (13) above half
    scale); the controller node rebuilds an ``EcuOutput`` in its core's frame.
    """
    v, lead, cycle, ocmd, ccmd, oev, cev, rpm = joint_values(msg, ECU_DESIRED_CHANNELS)
    finite(v, 'v_desired_preview', 0.0, COMMAND_MAX_V)
    ints = [_count(x, name) for x, name in (
        (lead, 'preview_samples'), (cycle, 'cycle_index'), (ocmd, 'open_command_sample'),
        (ccmd, 'close_command_sample'), (oev, 'desired_open_sample'),
        (cev, 'desired_close_sample'))]
    finite(rpm, 'rpm', 1e-6, 1e6)
    return EcuDesired(v > 0.5 * COMMAND_MAX_V, *ints, rpm)


def bus_value(x: float, low: float, high: float):
    """Return ``x`` for in-process inputs when the canonical decoder accepts it, else None."""
    return x if low <= x <= high else None  # (NaN: None; the decoder then refuses it)


def detector_state_values(out: DetectorOutput) -> tuple:
    """
    Return the channels of ``<kind>_detector/state`` for ``out``, in the topic's order.

    ``elapsed_s`` goes on the wire as 0 before the first measurement (nan is not a valid
    message); :func:`parse_detector_state` reads it back as nan.
    """
    return (1.0 if out.contact else 0.0, out.elapsed_s if out.count > 0 else 0.0,
            float(out.count), float(out.missed), 1.0 if out.event else 0.0)


def detector_bus_value(out: DetectorOutput):
    """
    Return what :func:`parse_detector_state` makes of the message a detector writes for ``out``.

    The message carries ``elapsed_s`` 0 before the first measurement, which the decoder reads
    back as nan; a value the decoder would refuse gives None (in-process inputs then decode
    the message and refuse it as a DDS input would).
    """
    count, missed = out.count, out.missed
    if count > 0:
        elapsed = out.elapsed_s
        if not 0.0 <= elapsed <= 10.0:
            return None
    else:
        elapsed = math.nan
    if type(count) is not int or type(missed) is not int or count < 0 or missed < 0:
        return None
    return _new(DetectorOutput, (bool(out.contact), bool(out.event), elapsed, count, missed))


def ecu_wire(out, origin: int) -> tuple:
    """
    Return the ``ecu/desired`` schedule of an ``EcuOutput`` on the wire frame, by field.

    ``origin``: the wire sample of the core's sample 0 (the node's first tick); the tuple is
    the fields of :class:`EcuDesired` before conversion (:func:`ecu_desired_values` gives the
    channels, :func:`ecu_bus_value` what in-process inputs take).
    """
    w = origin
    return (out.preview_on, out.preview_sample - out.sample, out.cycle_index,
            out.desired_open_cmd_sample + w, out.desired_close_cmd_sample + w,
            out.desired_open_event_sample + w, out.desired_close_event_sample + w, out.rpm)


def ecu_desired_values(wire: tuple) -> tuple:
    """Return the channels of ``ecu/desired`` for a schedule of :func:`ecu_wire`, in order."""
    return (COMMAND_MAX_V if wire[0] else 0.0, *map(float, wire[1:]))


def ecu_bus_value(preview_on: bool, preview_samples: int, cycle_index: int,
                  open_command_sample: int, close_command_sample: int,
                  desired_open_sample: int, desired_close_sample: int, rpm: float):
    """
    Return what :func:`parse_ecu_desired` makes of the ``ecu/desired`` message of these values.

    The arguments are the schedule on the wire frame, as the ECU node writes them; None when
    the decoder would refuse the message (a negative sample index, an rpm out of range).
    """
    ints = (preview_samples, cycle_index, open_command_sample, close_command_sample,
            desired_open_sample, desired_close_sample)
    for x in ints:
        if x < 0:
            return None
    if not 1e-6 <= rpm <= 1e6:
        return None
    return _new(EcuDesired, (bool(preview_on), *map(int, ints), float(rpm)))


def parse_engine_command(msg) -> tuple:
    """``engine/servo/command``: every valve's command (V, 0..12), in joint order."""
    values = msg[4] if isinstance(msg, tuple) else tuple(msg.effort)
    for v in values:
        finite(v, 'servo command', 0.0, COMMAND_MAX_V)
    return tuple(values)


def parse_engine_lift(msg) -> tuple:
    """``engine/laser/lift``: every valve's measured lift (m; NaN: a lost laser sample)."""
    values = msg[2] if isinstance(msg, tuple) else tuple(msg.position)
    low, high = LIFT_RANGE_M
    for v in values:
        if not (low <= v <= high or math.isnan(v)):
            raise InputRefused('lift out of range' if math.isfinite(v) else 'non-finite lift')
    return tuple(values)


def parse_engine_detectors(msg) -> tuple:
    """``engine/<kind>_detector/state``: every valve's :class:`DetectorOutput`, in order."""
    if isinstance(msg, tuple):
        pos, vel, eff = msg[2], msg[3], msg[4]
    else:
        pos, vel, eff = tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)
    n = len(pos) // 2
    out = []
    for i in range(n):
        contact, elapsed = pos[i], vel[i]
        count = _count(eff[i], 'count')
        missed = _count(pos[n + i], 'missed')
        finite(elapsed, 'elapsed_s', 0.0, 10.0)
        if contact not in (0.0, 1.0):
            raise InputRefused('flag not 0/1')
        out.append(_new(DetectorOutput, (contact == 1.0, False,
                                         elapsed if count > 0 else math.nan, count, missed)))
    return tuple(out)


def engine_detector_arrays(outs) -> tuple:
    """Return ``(position, velocity, effort)`` of an engine detector message for ``outs``."""
    n = len(outs)
    pos = [0.0] * (2 * n)
    vel = [0.0] * (2 * n)
    eff = [0.0] * (2 * n)
    for i, d in enumerate(outs):
        pos[i] = 1.0 if d.contact else 0.0
        vel[i] = d.elapsed_s if d.count > 0 else 0.0
        eff[i] = float(d.count)
        pos[n + i] = float(d.missed)
    return pos, vel, eff


#: The decoder of each signal whose value a publisher can hand to in-process inputs directly
#: (:mod:`ceva_ros.ros.bus`): ``parse(encode(x)) == x`` for the value ``x`` it publishes.
CANONICAL = {
    'servo_command': parse_command,
    'valve_state': parse_valve_lift,
    'laser_lift': parse_laser_lift,
    'b_hat': parse_b_hat,
    'open_detector_state': parse_detector_state,
    'close_detector_state': parse_detector_state,
    'ecu_desired': parse_ecu_desired,
    'engine_servo_command': parse_engine_command,
    'engine_laser_lift': parse_engine_lift,
    'engine_open_detector_state': parse_engine_detectors,
    'engine_close_detector_state': parse_engine_detectors,
}
