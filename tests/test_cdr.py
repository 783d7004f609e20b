"""The fast CDR path against rclpy's serialiser and rosbags' independent deserialiser."""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

from flexarm_ros.ros.cdr import (
    decode_bool,
    decode_clock,
    decode_float64,
    decode_joint_state,
    decode_string,
    encode_bool,
    encode_clock,
    encode_joint_state,
    encode_string,
)
from flexarm_ros.ros.messages import MessageError, joint_state, time_msg

STORE = get_typestore(Stores.ROS2_JAZZY)
CASES = [
    (5_000_000_001, ("pzt_sensor",), (), (), (1.5,)),
    (7, ("hub",), (0.25,), (), ()),
    (7, ("hub", "tip"), (0.25, -0.5), (1.0, 2.0), (3.0, 4.0)),
    (123_456_789_012, ("mode_1", "mode_2", "converged"), (1.7, 10.4, 1.0), (0.005, 0.03, 0.0),
     ()),
    (0, (), (), (), ()),
    (1, ("a",), (math.inf,), (math.nan,), (-0.0,)),
]


@pytest.mark.parametrize("case", CASES, ids=[f"case{i}" for i in range(len(CASES))])
def test_joint_state_round_trips_through_both_libraries(case: tuple) -> None:
    ns, names, pos, vel, eff = case
    mine = encode_joint_state(ns, names, pos, vel, eff)
    theirs = serialize_message(joint_state(ns, names, pos, vel, eff))
    # rclpy's buffer is longer, with uninitialised padding (NOTES.md): same layout,
    # so every value sits at the same offset
    assert len(theirs) >= len(mine)
    assert decode_joint_state(mine) == decode_joint_state(theirs) or math.nan in (
        *pos, *vel, *eff)
    ros = deserialize_message(mine, JointState)
    assert (ros.header.stamp.sec, ros.header.stamp.nanosec) == divmod(ns, 1_000_000_000)
    assert list(ros.name) == list(names)
    other = STORE.deserialize_cdr(mine, "sensor_msgs/msg/JointState")
    assert list(other.name) == list(names)
    for got, want in ((other.position, pos), (other.velocity, vel), (other.effort, eff)):
        assert [repr(float(v)) for v in got] == [repr(float(v)) for v in want]
    back = decode_joint_state(theirs)          # trailing padding is ignored
    assert (back.ns, back.name) == (ns, tuple(names))
    assert [repr(v) for v in back.position + back.velocity + back.effort] == [
        repr(float(v)) for v in (*pos, *vel, *eff)]


def test_scalars_match_rclpy() -> None:
    assert encode_clock(3_000_000_005) == serialize_message(
        Clock(clock=time_msg(3_000_000_005)))[:12]
    assert decode_clock(serialize_message(Clock(clock=time_msg(42)))) == 42
    for value in (True, False):
        assert encode_bool(value) == serialize_message(Bool(data=value))[:5]
        assert decode_bool(serialize_message(Bool(data=value))) is value
    assert decode_float64(serialize_message(Float64(data=-0.125))) == -0.125


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00\x01", b"\x00\x01\x00\x00" + bytes(9),
                                  encode_joint_state(1, ("hub",), (1.0,))[:-3]],
                         ids=["empty", "short", "truncated-name", "truncated-array"])
def test_malformed_bytes_raise_message_error(data: bytes) -> None:
    with pytest.raises(MessageError):
        decode_joint_state(data)


def test_decoder_layout_cache_never_confuses_messages_of_one_length() -> None:
    """Each message is decoded twice (the second time through the cached layout) and
    checked against rosbags, mixing messages of equal length with other names or other
    array lengths, so a stale layout would give wrong values."""
    messages = [
        (1, ("hub",), (0.5, 1.5), (), ()),          # same length as the next one
        (2, ("hub",), (), (2.5, 3.5), ()),
        (3, ("pzt",), (), (4.5, 5.5), ()),          # same length, other name
        (4, ("hub",), (0.5, 1.5), (), ()),
        (5, ("hub", "tip"), (6.0,), (7.0,), ()),    # wrong-length arrays must stay visible
    ]
    for ns, names, pos, vel, eff in messages * 2:
        data = encode_joint_state(ns, names, pos, vel, eff)
        got = decode_joint_state(data)
        other = STORE.deserialize_cdr(data, "sensor_msgs/msg/JointState")
        assert got.ns == ns and got.name == tuple(other.name)
        assert (list(got.position), list(got.velocity), list(got.effort)) == (
            list(other.position), list(other.velocity), list(other.effort))


@pytest.mark.parametrize("text", ["", "pd_node: kp 55 -> 60", "ppf_node: gains [0.1] -> [0.2] µ"])
def test_strings_match_rclpy(text: str) -> None:
    from std_msgs.msg import String

    assert encode_string(text) == serialize_message(String(data=text))
    assert decode_string(serialize_message(String(data=text))) == text
    for broken in (b"", encode_string(text)[:-1], b"\x00\x01\x00\x00" + bytes(4)):
        with pytest.raises(MessageError):
            decode_string(broken)


@pytest.mark.parametrize("frame_id", ["a", "abc", "flexarm:pd_node:0123456789abcdef",
                                      "flexarm:ppf_node:fedcba9876543210", "µ" * 5])
def test_a_frame_id_round_trips_through_both_libraries(frame_id: str) -> None:
    """Commands carry their signature in frame_id: every frame_id length shifts the
    alignment of what follows, which rclpy and rosbags must read back the same."""
    for names, pos, vel, eff in ((("hub",), (), (), (0.375,)),
                                 (("hub", "tip"), (0.25, -0.5), (1.0,), (3.0, 4.0))):
        mine = encode_joint_state(9_000_000_007, names, pos, vel, eff, frame_id=frame_id)
        msg = joint_state(9_000_000_007, names, pos, vel, eff)
        msg.header.frame_id = frame_id
        theirs = serialize_message(msg)     # its padding bytes are uninitialised
        ros = deserialize_message(mine, JointState)
        assert (ros.header.frame_id, tuple(ros.name)) == (frame_id, names)
        other = STORE.deserialize_cdr(mine, "sensor_msgs/msg/JointState")
        assert other.header.frame_id == frame_id
        assert (list(other.position), list(other.velocity), list(other.effort)) == (
            list(pos), list(vel), list(eff))
        for _ in range(2):                      # the second time through the cached layout
            got = decode_joint_state(theirs)
            assert (got.frame_id, got.name) == (frame_id, names)
            assert (got.position, got.velocity, got.effort) == (pos, vel, eff)


def test_the_layout_cache_tells_frame_ids_of_another_length_apart() -> None:
    """Messages of one byte length whose frame_ids differ in length (so the names and
    values sit elsewhere) are decoded right, each after the other's layout was cached."""
    pairs = [("", ("hub", "tip")), ("abcd", ("hub",)), ("abcdefgh", ("hub",)), ("", ("hub",)),
             ("a", ("hub",))]
    lengths = {len(encode_joint_state(1, n, (), (), (2.5,), frame_id=f)) for f, n in pairs}
    assert len(lengths) == 2                    # 60 and 52 bytes: the cases to tell apart
    for _ in range(3):
        for frame_id, names in pairs:
            got = decode_joint_state(encode_joint_state(1, names, (), (), (2.5,),
                                                        frame_id=frame_id))
            assert (got.frame_id, got.name, got.effort) == (frame_id, names, (2.5,))


def test_two_topics_of_one_length_both_stay_on_the_one_struct_path(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The hub state and a signed torque command are both 108 bytes; a process reading
    both (the recorder) parses each field by field only the first time."""
    from flexarm_ros.ros import cdr

    state = encode_joint_state(1, ("hub", "tip"), (1.0, 2.0), (3.0, 4.0), (5.0, 6.0))
    torque = encode_joint_state(1, ("hub",), effort=(0.5,),
                                frame_id="hmac-sha256:pd_node:" + "0" * 32)
    assert len(state) == len(torque)
    slow = []
    monkeypatch.setattr(cdr, "_decode_joint_state",
                        lambda data, real=cdr._decode_joint_state: slow.append(1) or real(data))
    monkeypatch.setattr(cdr, "_LAYOUTS", {})
    for _ in range(5):
        assert decode_joint_state(state).velocity == (3.0, 4.0)
        assert decode_joint_state(torque).effort == (0.5,)
    assert len(slow) == 2
