"""A serialized JointTrajectory read without rclpy (hammer_msgs_py.wire_trajectory) reads
what rclpy's deserializer reads, and a reference decoded either way is the same reference
or the same refusal."""
from __future__ import annotations

import math
import random

import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hammer_msgs_py.adapters import ReferenceTrajectory
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import REFERENCE_JOINTS
from hammer_msgs_py.wire_trajectory import unpack_joint_trajectory


def _random_message(rng: random.Random) -> JointTrajectory:
    """Every shape the reader must align right: strings of 0-8 bytes (UTF-8 of two byte
    widths), 0-3 joints, 0-5 points with 0-2 values in each of their four arrays."""
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randrange(2 ** 31), rng.randrange(10 ** 9)
    msg.header.frame_id = "".join(rng.choice("ab_é") for _ in range(rng.randrange(9)))
    msg.joint_names = ["".join(rng.choice("xyz") for _ in range(rng.randrange(7))) for _ in range(rng.randrange(4))]
    points = []
    for _ in range(rng.randrange(6)):
        arrays = [[rng.uniform(-1.0, 1.0) for _ in range(rng.randrange(3))] for _ in range(4)]
        points.append(JointTrajectoryPoint(
            positions=arrays[0], velocities=arrays[1], accelerations=arrays[2], effort=arrays[3],
            time_from_start=Duration(sec=rng.randrange(-5, 100), nanosec=rng.randrange(10 ** 9))))
    msg.points = points
    return msg


def _fields(msg) -> tuple:
    """Every field, from rclpy's message or from the reader's parts (the same names)."""
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, tuple(msg.joint_names),
            tuple((tuple(p.positions), tuple(p.velocities), tuple(p.accelerations), tuple(p.effort),
                   p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points))


def test_it_reads_every_shape_as_rclpy_serialized_it():
    rng = random.Random(1)
    for _ in range(1500):
        msg = _random_message(rng)
        parts = unpack_joint_trajectory(serialize_message(msg))
        assert parts is not None
        assert _fields(parts) == _fields(msg)


def test_a_damaged_buffer_is_read_as_rclpy_reads_it_or_left_to_rclpy():
    rng = random.Random(2)
    read = left = 0
    for _ in range(3000):
        raw = bytearray(serialize_message(_random_message(rng)))
        damage = rng.randrange(3)
        if damage == 0:
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        elif damage == 1:
            del raw[rng.randrange(len(raw)):]
        else:   # a small length where one may be: counts and string sizes
            at = rng.randrange(max(1, len(raw) - 4))
            raw[at:at + 4] = rng.randrange(40).to_bytes(4, "little")
        parts = unpack_joint_trajectory(bytes(raw))
        if parts is None:
            left += 1
            continue
        read += 1
        assert _fields(parts) == _fields(deserialize_message(bytes(raw), JointTrajectory))
    assert read > 500 and left > 500, (read, left)   # both branches exercised


@pytest.mark.parametrize("raw", [b"", b"\x00\x01", b"\x00\x00\x00\x00" + bytes(24),   # big endian
                                 b"\x00\x01\x00\x00" + bytes(8) + b"\x05\x00\x00\x00ab",   # string cut
                                 # a count of 2**32-1 points in a buffer of a few bytes
                                 b"\x00\x01\x00\x00" + bytes(8) + b"\x01\x00\x00\x00\x00\x00\x00\x00"
                                 + bytes(4) + b"\xff\xff\xff\xff"])
def test_what_it_cannot_read_is_left_to_rclpy(raw):
    assert unpack_joint_trajectory(raw) is None


def _reference_msg(times, positions, velocities=None, joints=REFERENCE_JOINTS, frame_id="") -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(joints)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500_000_000
    msg.header.frame_id = frame_id
    for i, (t, p) in enumerate(zip(times, positions)):
        point = JointTrajectoryPoint(positions=list(p), time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9))))
        if velocities is not None and velocities[i] is not None:
            point.velocities = [velocities[i]]
        msg.points.append(point)
    return msg


def _decoded(decode):
    try:
        return decode()
    except ContractError as err:
        return f"refused: {err}"


@pytest.mark.parametrize("msg", [
    _reference_msg([0.1, 0.2, 0.3], [[0.5], [0.6], [0.7]], [0.0, 1.0, 0.0], frame_id="blow"),
    _reference_msg([], []),                                      # hold where you are
    _reference_msg([0.1, 0.2], [[0.5], [0.6]], joints=("lift",)),  # another joint
    _reference_msg([0.2, 0.1], [[0.5], [0.6]]),                  # times not increasing
    _reference_msg([0.1, 0.2], [[0.5], [math.nan]]),             # NaN position
    _reference_msg([0.1, 0.2], [[0.5], [0.6, 0.7]]),             # two positions in a point
    _reference_msg([0.1, 0.2], [[0.5], [0.6]], [1.0, None]),     # velocities on one point only
    _reference_msg([0.1], [[0.5]], [math.inf]),                  # infinite velocity
    _reference_msg([0.1], [[0.5]], frame_id="sideways"),         # unknown valve window
])
def test_a_reference_read_either_way_is_the_same_reference_or_refusal(msg):
    raw = serialize_message(msg)
    assert unpack_joint_trajectory(raw) is not None   # the fast path is the one compared
    assert _decoded(lambda: ReferenceTrajectory.from_bytes(raw)) == \
        _decoded(lambda: ReferenceTrajectory.from_msg(deserialize_message(raw, JointTrajectory)))


def test_a_valid_reference_read_without_rclpy_carries_its_values():
    raw = serialize_message(_reference_msg([0.1, 0.2, 0.3], [[0.5], [0.6], [0.7]], [0.0, 1.0, 0.0], frame_id="blow"))
    traj = ReferenceTrajectory.from_bytes(raw)
    assert traj.start_time_s == 12.5 and traj.window == "blow"
    assert traj.times_s == pytest.approx((0.1, 0.2, 0.3), abs=1e-9)
    assert traj.positions_m == (0.5, 0.6, 0.7) and traj.velocities_mps == (0.0, 1.0, 0.0)


def _move_msg(points, joints=("travel", "rotation"), velocities=None) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(joints)
    for t, x, r in points:
        point = JointTrajectoryPoint(positions=[x, r], time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9))))
        if velocities is not None:
            point.velocities = list(velocities)
        msg.points.append(point)
    return msg


@pytest.mark.parametrize("msg", [
    _move_msg([(1.5, 0.2, 0.0), (3.0, 0.4, math.pi / 2)]),
    _move_msg([(1.5, 0.2, 0.0)], joints=("rotation", "travel")),   # any order
    _move_msg([]),                                                # stop where it is
    _move_msg([(1.5, 0.2, 0.0)], joints=("travel", "lift")),      # a joint it does not have
    _move_msg([(1.5, 0.2, 0.0), (1.0, 0.3, 0.0)]),                # times not increasing
    _move_msg([(1.5, 0.2, 0.0)], velocities=[0.1]),               # one velocity for two joints
])
def test_a_manipulator_move_read_either_way_is_the_same_move_or_refusal(msg):
    from hammer_msgs_py.adapters import ManipulatorMove

    raw = serialize_message(msg)
    assert unpack_joint_trajectory(raw) is not None
    assert _decoded(lambda: ManipulatorMove.from_bytes(raw)) == \
        _decoded(lambda: ManipulatorMove.from_msg(deserialize_message(raw, JointTrajectory)))
