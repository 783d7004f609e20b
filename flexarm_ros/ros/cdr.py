"""Fast CDR encoding and decoding of the contract's few message types.

The nodes exchange serialised bytes (raw subscriptions, ``publish(bytes)``), which
skips building Python message objects: it cuts the cost of one delivery from
about 21 to 8 microseconds here (benchmarks/). The layout is ROS 2's plain CDR,
little-endian, after the 4-byte encapsulation header ``00 01 00 00``; alignment
is relative to the end of that header, and an empty sequence has no padding for
its elements. tests/test_cdr.py checks every encoder against rclpy's own
serialisation and every decoder against rosbags' independent deserialiser.

Only ``sensor_msgs/JointState``, ``rosgraph_msgs/Clock``,
``std_msgs/Bool`` and ``std_msgs/Float64`` are handled; decoders raise
:class:`~flexarm_ros.ros.messages.MessageError` on bytes that do not parse.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

from flexarm_ros.ros.messages import NS_PER_S, MessageError

HEADER = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_F64 = struct.Struct("<d")


class JointStateData(NamedTuple):
    """A decoded JointState: the same field names as the message, plus ``ns``."""

    ns: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]
    frame_id: str = ""
    """The header's frame_id (a command's signature, :mod:`flexarm_ros.ros.authority`)."""


def _pad(n: int, align: int) -> int:
    return (-n) % align


@lru_cache(maxsize=256)
def _names_block(names: tuple[str, ...], frame_len: int) -> bytes:
    """The name sequence and the padding before it, after a frame_id of ``frame_len``
    bytes (its terminating NUL included), i.e. from payload offset ``12 + frame_len``
    (after the stamp, the frame_id's length and the frame_id)."""
    start = 12 + frame_len
    out = bytearray(_pad(start, 4))
    out += _U32.pack(len(names))
    for n in names:
        raw = n.encode()
        out += bytes(_pad(start + len(out), 4))
        out += _U32.pack(len(raw) + 1) + raw + b"\x00"
    return bytes(out)


@lru_cache(maxsize=256)
def _message_struct(names: tuple[str, ...], counts: tuple[int, int, int], frame_len: int
                    ) -> tuple[struct.Struct, bytes, tuple[int, int, int]]:
    """One Struct for a whole JointState of these names, array lengths and frame_id
    length (bytes, with its NUL).

    Fields: header, stamp (sec, nanosec), the frame_id's length and bytes, the names
    block, then per array its count and values, with the alignment padding as pad
    bytes. Returns the Struct, the names block, and the positions of the three counts
    among its fields (each count is followed by its values). The caches are bounded:
    the decoder builds a Struct for whatever layout arrives.
    """
    block = _names_block(names, frame_len)
    fmt = [f"<4siII{frame_len}s{len(block)}s"]
    size = 12 + frame_len + len(block)          # payload offset
    where, index = [], 6       # fields: header, sec, nanosec, frame length, frame, block
    for n in counts:
        pad = _pad(size, 4)
        fmt.append(f"{pad}xI")
        size += pad + 4
        where.append(index)
        index += 1 + n
        if n:
            pad8 = _pad(size, 8)
            fmt.append(f"{pad8}x{n}d")
            size += pad8 + 8 * n
    return struct.Struct("".join(fmt)), block, (where[0], where[1], where[2])


def encode_joint_state(ns: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = "") -> bytes:
    """CDR bytes of a stamped JointState (stamp from ``ns`` nanoseconds)."""
    frame = frame_id.encode() + b"\x00"
    st, block, _ = _message_struct(tuple(names), (len(position), len(velocity), len(effort)),
                                   len(frame))
    return st.pack(HEADER, ns // NS_PER_S, ns % NS_PER_S, len(frame), frame, block,
                   len(position), *position, len(velocity), *velocity, len(effort), *effort)


def joint_state_layout(data: bytes
                       ) -> tuple[tuple[str, ...], dict[str, tuple[int, int, int]]]:
    """Names and, per field, ``(data offset, count, offset of the count)`` in one message.

    Messages with the same names and array lengths share this layout byte for byte,
    so a bag reader can slice a whole topic at once.
    """
    msg = decode_joint_state(data)
    off = 16 + _U32.unpack_from(data, 12)[0]
    off += (-off) & 3
    off += 4
    for _ in msg.name:
        off += (-off) & 3
        off += 4 + _U32.unpack_from(data, off)[0]
    fields: dict[str, tuple[int, int, int]] = {}
    for fld in ("position", "velocity", "effort"):
        off += (-off) & 3
        count_at = off
        n = _U32.unpack_from(data, off)[0]
        off += 4
        if n:
            off += (-(off - 4)) & 7
        fields[fld] = (off, n, count_at)
        off += 8 * n
    return msg.name, fields


_Layout = tuple[struct.Struct, bytes, tuple[int, int, int], tuple[int, int, int],
                tuple[str, ...], int]
_LAYOUTS: dict[int, list[_Layout]] = {}
"""Per message length, the layouts decoded at that length (see decode_joint_state)."""
_PER_LENGTH = 4
"""Layouts kept per length: topics of one byte length share a length (the hub state
and a signed torque command are both 108 bytes), and a process that reads both would
otherwise parse one of them field by field every time."""


def decode_joint_state(data: bytes) -> JointStateData:
    """Parse JointState CDR bytes (trailing bytes, e.g. padding, are ignored).

    A topic's messages share one layout (names, array lengths and, for a command,
    the length of its signature in frame_id), so the layouts seen at each length are
    kept: a message whose frame_id length, names block and counts match one of them is
    unpacked by one Struct call; any other goes through :func:`_decode_joint_state`,
    which parses field by field.
    """
    for st, block, where, counts, names, frame_len in _LAYOUTS.get(len(data), ()):
        values = st.unpack_from(data)
        if (values[3] == frame_len and values[5] == block
                and (values[where[0]], values[where[1]], values[where[2]]) == counts):
            p, v, e = where[0] + 1, where[1] + 1, where[2] + 1
            try:
                frame_id = values[4][:-1].decode() if frame_len > 1 else ""
            except UnicodeDecodeError as exc:
                raise MessageError(f"malformed JointState ({exc})") from None
            return JointStateData(values[1] * NS_PER_S + values[2], names,
                                  values[p:p + counts[0]], values[v:v + counts[1]],
                                  values[e:e + counts[2]], frame_id)
    msg = _decode_joint_state(data)
    counts = (len(msg.position), len(msg.velocity), len(msg.effort))
    frame_len = _U32.unpack_from(data, 12)[0]
    st, block, where = _message_struct(msg.name, counts, frame_len)
    if 0 <= len(data) - st.size < 8 and len(_LAYOUTS) < 64:
        kept = _LAYOUTS.setdefault(len(data), [])
        kept.insert(0, (st, block, where, counts, msg.name, frame_len))
        del kept[_PER_LENGTH:]
    return msg


@lru_cache(maxsize=16)
def decode_received(data: bytes) -> JointStateData:
    """:func:`decode_joint_state` of a message as a subscription received it, kept for
    the last few: in one process every node that takes a topic (the hub state: the
    shaper, PD, RLS and the recorder) receives equal bytes of each sample, and decodes
    them once. The result is immutable; a malformed message raises every time."""
    return decode_joint_state(data)


def _decode_joint_state(data: bytes) -> JointStateData:
    """Parse JointState CDR bytes field by field.

    Offsets below are absolute; alignment is computed on ``offset - 4`` (the CDR
    origin is after the encapsulation header).
    """
    try:
        sec, nanosec = _TIME.unpack_from(data, 4)
        flen = _U32.unpack_from(data, 12)[0]
        if flen > 4096:
            raise MessageError(f"JointState with a frame_id of {flen} bytes")
        frame_id = data[16:15 + flen].decode() if flen > 1 else ""
        off = 16 + flen                                    # past frame_id
        off += (-off) & 3
        count = _U32.unpack_from(data, off)[0]
        off += 4
        if count > 10000:
            raise MessageError(f"JointState with {count} names")
        names = []
        for _ in range(count):
            off += (-off) & 3
            slen = _U32.unpack_from(data, off)[0]
            names.append(data[off + 4:off + 3 + slen].decode())
            off += 4 + slen
        arrays = []
        for _ in range(3):
            off += (-off) & 3
            n = _U32.unpack_from(data, off)[0]
            off += 4
            if n:
                if n > 10000:
                    raise MessageError(f"JointState array of {n} values")
                off += (-(off - 4)) & 7
                arrays.append(struct.unpack_from(f"<{n}d", data, off))
                off += 8 * n
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise MessageError(f"malformed JointState ({exc})") from None
    if off > len(data):
        raise MessageError("malformed JointState (truncated)")
    return JointStateData(sec * NS_PER_S + nanosec, tuple(names), *arrays, frame_id)


def encode_clock(ns: int) -> bytes:
    """CDR bytes of rosgraph_msgs/Clock."""
    return HEADER + _TIME.pack(ns // NS_PER_S, ns % NS_PER_S)


def decode_clock(data: bytes) -> int:
    """Nanoseconds of a rosgraph_msgs/Clock."""
    try:
        sec, nanosec = _TIME.unpack_from(data, 4)
    except struct.error as exc:
        raise MessageError(f"malformed Clock ({exc})") from None
    return sec * NS_PER_S + nanosec


def encode_bool(value: bool) -> bytes:
    """CDR bytes of std_msgs/Bool."""
    return HEADER + (b"\x01" if value else b"\x00")


def decode_bool(data: bytes) -> bool:
    """Value of a std_msgs/Bool."""
    if len(data) < 5:
        raise MessageError("malformed Bool")
    return data[4] != 0


def encode_string(text: str) -> bytes:
    """CDR bytes of std_msgs/String (UTF-8, with its terminating NUL)."""
    raw = text.encode() + b"\0"
    return HEADER + struct.pack("<I", len(raw)) + raw


def decode_string(data: bytes) -> str:
    """Text of a std_msgs/String."""
    try:
        (n,) = struct.unpack_from("<I", data, 4)
        raw = data[8:8 + n]
        if len(raw) != n or n == 0:
            raise MessageError("malformed String")
        return raw[:-1].decode(errors="replace")
    except struct.error as exc:
        raise MessageError(f"malformed String ({exc})") from None


def decode_float64(data: bytes) -> float:
    """Value of a std_msgs/Float64."""
    try:
        return _F64.unpack_from(data, 4)[0]
    except struct.error as exc:
        raise MessageError(f"malformed Float64 ({exc})") from None


def cdr_stamp_ns(data: bytes) -> int:
    """The leading Time of a CDR message (little-endian): sec int32, nanosec uint32."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec
