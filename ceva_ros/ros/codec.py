"""
Fast CDR codecs of the graph's 1 kHz messages (no rclpy message objects on the hot path).

rclpy turns every ``sensor_msgs/JointState`` into Python objects (a ``Header``, a ``Time``, a
list of ``str`` names, three ``array.array``) on each publish and take; at 1 kHz with about 20
deliveries per sample that is most of a node's tick. A signal of :mod:`ceva_ros.ros.topics`
has fixed channel names and array lengths, so its serialized form is a fixed template in which
only the stamp and the values change:

- :class:`JointCodec` packs ``(sec, nanosec, position, velocity, effort)`` into the CDR bytes of
  an ordinary ``sensor_msgs/JointState`` (``header.frame_id`` empty, ``name`` = the channels)
  that ``Publisher.publish(bytes)`` sends as is, and unpacks the bytes of a raw subscription
  (``create_subscription(..., raw=True)``) back into that tuple, refusing (as
  :class:`InputRefused`) a message whose names are not the signal's ('wrong names' / 'wrong
  length', the reasons of :func:`ceva_ros.ros.base_node.joint_values`) or whose bytes are not a
  JointState ('malformed message'). Bytes of another writer (padding bytes are not
  initialised by Fast CDR, a ``frame_id`` may be set) go through a general decoder.
- :class:`TimeReferenceCodec`: a detector's event (``sensor_msgs/TimeReference``: detection
  and command edge times, the detector as ``source``); :class:`ClockCodec`: ``/clock``
  (``rosgraph_msgs/Clock``) of a lockstep group.

Wire format (OMG XCDR1 plain CDR, little endian, as rmw_fastrtps writes it): a 4-byte
encapsulation header ``00 01 00 00``, then the fields in order, each primitive aligned to its
size relative to the end of the header; a string is a ``uint32`` length counting the
terminating NUL, the bytes and the NUL; a sequence is a ``uint32`` count then the elements (an
empty sequence has no element alignment). Padding written here is zero.
"""

import math
import struct
from typing import Iterable, List, Sequence, Tuple

#: CDR little endian encapsulation (XCDR1 plain).
CDR_HEADER = b'\x00\x01\x00\x00'
#: The representation identifier of CDR_LE (the options bytes after it may vary).
_CDR_LE = CDR_HEADER[:2]
_HDR = len(CDR_HEADER)
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_STAMP_OFFSET = _HDR
#: TimeReference with an empty frame_id up to the source length: stamp, frame_id, time_ref.
_TIME_REF = struct.Struct('<iIIBxxxiII')
#: JointState fields after the names, in wire order.
JOINT_FIELDS = ('position', 'velocity', 'effort')


class InputRefused(ValueError):
    """A message that cannot be used; ``str(exc)`` is the reason counted on /diagnostics."""


MALFORMED = 'malformed message'


_isfinite = math.isfinite

#: Index of each JointState array in a decoded ``(sec, nsec, position, velocity, effort)``.
PAYLOAD_AT = {f: 2 + i for i, f in enumerate(JOINT_FIELDS)}


def finite(x: float, what: str, low: float = -math.inf, high: float = math.inf) -> float:
    """Return ``x`` if finite and inside ``[low, high]``, else raise :class:`InputRefused`."""
    if not math.isfinite(x):
        raise InputRefused(f'non-finite {what}')
    if x < low or x > high:
        raise InputRefused(f'{what} out of range')
    return x


def joint_values(decoded, channels: Sequence[str], fld: str = 'position') -> Sequence[float]:
    """
    Values of a JointState carrier, checked against the topic's channel names.

    ``decoded`` is the ``(sec, nsec, position, velocity, effort)`` tuple of
    :meth:`ceva_ros.ros.codec.JointCodec.unpack` (whose names were checked already) or a
    ``JointState`` object. Raises :class:`InputRefused` for wrong names, wrong array length or
    a non-finite value.
    """
    if not isinstance(decoded, tuple):
        msg = decoded
        if list(msg.name) != list(channels):
            raise InputRefused('wrong names' if len(msg.name) == len(channels)
                               else 'wrong length')
        values = getattr(msg, fld)
    else:
        values = decoded[PAYLOAD_AT[fld]]
    if len(values) != len(channels):
        raise InputRefused('wrong length')
    if not all(map(_isfinite, values)):
        raise InputRefused('non-finite value')
    return values


def _align(offset: int, n: int) -> int:
    """Return ``offset`` (bytes after the encapsulation header) rounded up to ``n``."""
    return (offset + n - 1) // n * n


class _Writer:
    """Zero-padded CDR writer (templates, DiagnosticArray; offsets relative to the header)."""

    def __init__(self):
        self.buf = bytearray(CDR_HEADER)

    @property
    def offset(self) -> int:
        return len(self.buf) - _HDR

    def align(self, n: int) -> None:
        self.buf.extend(b'\x00' * (_align(self.offset, n) - self.offset))

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf.extend(_U32.pack(v))

    def string(self, s: str) -> None:
        raw = s.encode('utf-8') + b'\x00'
        self.u32(len(raw))
        self.buf.extend(raw)

    def stamp(self, sec: int = 0, nsec: int = 0) -> None:
        self.align(4)
        self.buf.extend(_STAMP.pack(sec, nsec))

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.align(8)
            self.buf.extend(struct.pack(f'<{len(values)}d', *values))


class _Reader:
    """Bounds-checked CDR reader (general decoder); raises :class:`InputRefused`."""

    def __init__(self, data: bytes):
        self.data = data
        self.pos = _HDR
        if len(data) < _HDR or not data.startswith(_CDR_LE):  # only little-endian plain CDR
            raise InputRefused(MALFORMED)

    def align(self, n: int) -> None:
        self.pos = _HDR + _align(self.pos - _HDR, n)

    def _need(self, n: int) -> None:
        if self.pos + n > len(self.data):
            raise InputRefused(MALFORMED)

    def u32(self) -> int:
        self.align(4)
        self._need(4)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return v

    def stamp(self) -> Tuple[int, int]:
        self.align(4)
        self._need(8)
        v = _STAMP.unpack_from(self.data, self.pos)
        self.pos += 8
        return v

    def string(self) -> str:
        n = self.u32()
        if n < 1:
            raise InputRefused(MALFORMED)
        self._need(n)
        raw = self.data[self.pos:self.pos + n - 1]
        self.pos += n
        try:
            return raw.decode('utf-8')
        except UnicodeDecodeError:
            raise InputRefused(MALFORMED) from None

    def strings(self) -> List[str]:
        n = self.u32()
        if n * 5 > len(self.data) - self.pos:  # every string takes 5 bytes at least
            raise InputRefused(MALFORMED)
        return [self.string() for _ in range(n)]

    def doubles(self) -> Tuple[float, ...]:
        n = self.u32()
        if not n:
            return ()
        self.align(8)
        self._need(8 * n)
        v = struct.unpack_from(f'<{n}d', self.data, self.pos)
        self.pos += 8 * n
        return v


def read_stamp(data: bytes) -> Tuple[int, int]:
    """``header.stamp`` (sec, nanosec) of a serialized stamped message (first field)."""
    try:
        if data.startswith(_CDR_LE):
            return _STAMP.unpack_from(data, _STAMP_OFFSET)
    except (struct.error, TypeError, AttributeError):
        pass
    raise InputRefused(MALFORMED)


def decode_joint_state(data: bytes):
    """
    General decoder of a serialized ``sensor_msgs/JointState``.

    Returns ``(sec, nanosec, frame_id, names, position, velocity, effort)``; raises
    :class:`InputRefused` ('malformed message') when ``data`` is not one.
    """
    try:
        r = _Reader(data)
        sec, nsec = r.stamp()
        frame_id = r.string()
        names = r.strings()
        arrays = [r.doubles() for _ in JOINT_FIELDS]
    except (struct.error, TypeError, IndexError, OverflowError, MemoryError):
        raise InputRefused(MALFORMED) from None
    return (sec, nsec, frame_id, names) + tuple(arrays)


def names_refusal(names: Sequence[str], channels: Sequence[str]) -> str:
    """Return the refusal reason of wrong channel names (as ``joint_values``)."""
    return 'wrong names' if len(names) == len(channels) else 'wrong length'


class JointCodec:
    """
    The CDR template of one JointState signal: fixed channel names, fixed array lengths.

    ``fields`` names the arrays carrying one value per channel (the others are empty), as
    :class:`ceva_ros.ros.base_node.JointOutput` fills them.
    """

    def __init__(self, channels: Iterable[str], fields: Iterable[str] = ('position',)):
        self.channels = tuple(channels)
        fields = tuple(fields)
        unknown = set(fields) - set(JOINT_FIELDS)
        if unknown:
            raise ValueError(f'unknown JointState field(s) {sorted(unknown)}')
        n = len(self.channels)
        self.counts = tuple(n if f in fields else 0 for f in JOINT_FIELDS)
        w = _Writer()
        w.stamp()
        w.string('')
        w.u32(n)
        for c in self.channels:
            w.string(c)
        w.align(4)
        #: Bytes from the frame_id to the end of the names (what a message of ours repeats).
        self.fixed = bytes(w.buf[_HDR + 8:])
        self.names_end = len(w.buf)
        fmt = '<'
        for cnt in self.counts:
            fmt += 'I'
            if cnt:
                off = w.offset + 4
                fmt += f'{_align(off, 8) - off}x{cnt}d'
            w.doubles([0.0] * cnt)
        self.template = bytes(w.buf)
        self.size = len(self.template)
        self._body = struct.Struct(fmt)
        assert self.names_end + self._body.size == self.size
        # pack: one Struct over the whole message (fixed parts as byte strings).
        self._head = self.template[:_HDR]
        self._mid = self.template[_HDR + 8:self.names_end]
        pack_fmt = f'<{_HDR}siI{len(self._mid)}s'
        for cnt in self.counts:
            pack_fmt += 'I'
            if cnt:
                off = struct.calcsize(pack_fmt) - _HDR
                pad = _align(off, 8) - off
                pack_fmt += f'{pad}x{cnt}d'
        self._pack = struct.Struct(pack_fmt)
        assert self._pack.size == self.size
        # index of each array in the body tuple
        idx, self._slices = 0, []
        for cnt in self.counts:
            self._slices.append((idx, idx + 1, idx + 1 + cnt))
            idx += 1 + cnt
        self.pack = self._make_pack()

    def _make_pack(self):
        """Return ``pack(sec, nanosec, position, velocity, effort) -> bytes`` for this layout."""
        s = self._pack.pack
        head, mid = self._head, self._mid
        cp, cv, ce = self.counts
        if cp and not cv and not ce:
            def pack(sec, nsec, position, velocity=(), effort=()):
                return s(head, sec, nsec, mid, cp, *position, 0, 0)
        elif ce and not cp and not cv:
            def pack(sec, nsec, position=(), velocity=(), effort=()):
                return s(head, sec, nsec, mid, 0, 0, ce, *effort)
        elif cp and cv and ce:
            def pack(sec, nsec, position, velocity, effort):
                return s(head, sec, nsec, mid, cp, *position, cv, *velocity, ce, *effort)
        else:
            def pack(sec, nsec, position=(), velocity=(), effort=()):
                args = [head, sec, nsec, mid]
                for cnt, arr in zip(self.counts, (position, velocity, effort)):
                    args.append(cnt)
                    if cnt:
                        args.extend(arr)
                return s(*args)
        pack.__doc__ = ('Serialize a JointState of this signal: stamp (sec, nanosec) and the '
                        'value arrays (one value per channel where the signal has them).')
        return pack

    def unpack(self, data: bytes):
        """
        Return ``(sec, nanosec, position, velocity, effort)`` (tuples) of a serialized message.

        Raises :class:`InputRefused` when the names are not this signal's channels ('wrong
        names' / 'wrong length') or ``data`` is not a JointState ('malformed message'). Array
        lengths are returned as received (the parser checks the one it reads).
        """
        if (data.startswith(self.fixed, _HDR + 8) and len(data) >= self.size
                and data.startswith(_CDR_LE)):
            body = self._body.unpack_from(data, self.names_end)
            (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._slices
            cp, cv, ce = self.counts
            if body[a0] == cp and body[b0] == cv and body[c0] == ce:
                sec, nsec = _STAMP.unpack_from(data, _STAMP_OFFSET)
                return sec, nsec, body[a1:a2], body[b1:b2], body[c1:c2]
        sec, nsec, _frame, names, pos, vel, eff = decode_joint_state(data)
        if tuple(names) != self.channels:
            raise InputRefused(names_refusal(names, self.channels))
        return sec, nsec, pos, vel, eff

    def from_msg(self, msg):
        """Return the :meth:`unpack` tuple of a ``JointState`` object (in-process bus)."""
        names = msg.name
        if len(names) != len(self.channels) or tuple(names) != self.channels:
            raise InputRefused(names_refusal(names, self.channels))
        st = msg.header.stamp
        return st.sec, st.nanosec, tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)


class TimeReferenceCodec:
    """``sensor_msgs/TimeReference`` with a fixed ``source`` (a detector's event)."""

    def __init__(self, source: str = ''):
        self.source = source
        w = _Writer()
        w.stamp()
        w.string('')
        w.stamp()
        self._ref_offset = len(w.buf) - 8
        w.string(source)
        self.template = bytes(w.buf)
        self._buf = bytearray(self.template)

    def pack(self, sec: int, nsec: int, ref_sec: int, ref_nsec: int) -> bytes:
        """Serialize header.stamp = (sec, nsec), time_ref = (ref_sec, ref_nsec)."""
        buf = self._buf
        _STAMP.pack_into(buf, _STAMP_OFFSET, sec, nsec)
        _STAMP.pack_into(buf, self._ref_offset, ref_sec, ref_nsec)
        return bytes(buf)

    @staticmethod
    def unpack(data: bytes) -> Tuple[int, int, int, int, str]:
        """Return ``(sec, nsec, ref_sec, ref_nsec, source)``; :class:`InputRefused` if broken."""
        try:
            if data[:4] == CDR_HEADER and _U32.unpack_from(data, 12)[0] == 1:
                # empty frame_id (every writer of ours): fixed offsets
                sec, nsec, _, _, ref_sec, ref_nsec, n = _TIME_REF.unpack_from(data, _HDR)
                end = _HDR + _TIME_REF.size + n
                if n >= 1 and len(data) >= end and data[end - 1] == 0:
                    return sec, nsec, ref_sec, ref_nsec, data[end - n:end - 1].decode('utf-8')
            r = _Reader(data)
            sec, nsec = r.stamp()
            r.string()
            ref_sec, ref_nsec = r.stamp()
            source = r.string()
        except (struct.error, TypeError, IndexError, OverflowError, UnicodeDecodeError):
            raise InputRefused(MALFORMED) from None
        return sec, nsec, ref_sec, ref_nsec, source


class ClockCodec:
    """``rosgraph_msgs/Clock`` (``/clock`` in lockstep): just a ``builtin_interfaces/Time``."""

    _S = struct.Struct(f'<{_HDR}siI')

    @classmethod
    def pack(cls, sec: int, nsec: int) -> bytes:
        """Serialize clock = (sec, nsec)."""
        return cls._S.pack(CDR_HEADER, sec, nsec)

    unpack = staticmethod(read_stamp)


class DiagnosticArrayCodec:
    """
    ``diagnostic_msgs/DiagnosticArray`` from plain values (``/diagnostics`` of a node).

    Building a ``DiagnosticArray`` of rclpy message objects (a ``KeyValue`` per value, about
    40 per node) and converting it on publish took a bench node about 1-2.5 ms of its 1 kHz
    loop, once a second; these bytes take a tenth of that. ``pack`` gives what
    ``rclpy.serialization.serialize_message`` gives for the same message, but for the padding
    bytes, which Fast CDR leaves uninitialised and these are zero (``test/test_codec.py``).
    """

    @staticmethod
    def pack(sec: int, nsec: int,
             statuses: Iterable[Tuple[int, str, str, str, Sequence[Tuple[str, str]]]],
             frame_id: str = '') -> bytes:
        """
        Serialize a DiagnosticArray stamped ``(sec, nsec)``.

        ``statuses``: ``(level, name, message, hardware_id, values)`` per DiagnosticStatus,
        ``values`` the ``(key, value)`` pairs of its KeyValues.
        """
        w = _Writer()
        w.stamp(sec, nsec)
        w.string(frame_id)
        statuses = list(statuses)
        w.u32(len(statuses))
        for level, name, message, hardware_id, values in statuses:
            w.buf.append(level & 0xFF)
            w.string(name)
            w.string(message)
            w.string(hardware_id)
            w.u32(len(values))
            for key, value in values:
                w.string(key)
                w.string(value)
        return bytes(w.buf)
