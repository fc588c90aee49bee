"""Round trips and refusals of every adapter in the interface contract."""
from __future__ import annotations

import dataclasses
import math

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hammer_msgs_py import ContractError, labelled
from hammer_msgs_py.adapters import (AdcFrame, BlowReport, ControllerStatus, HammerState,
                                     JoyInput, PlantPressures, ReferenceTrajectory,
                                     ValveCommand)
from hammer_msgs_py.timeconv import s_to_duration

LABELLED_EXAMPLES = [
    AdcFrame(12.004, 3001, 3.25, 4.75),
    ControllerStatus(1.0, 0.3, 0.29, 0.01, -0.2, 100.0, 200.0, -5.0, 0.002, 0.0019, 3.5, 2, True, False),
    BlowReport(4, 10.5, 12000.0, 11800.0, 0.55, 5.6, 0.171),
    PlantPressures(3.0, 14e6, 13.9e6, 13.5e6, 6e6, 0.004, 0.18, 2, 8.8, 29000.0),
]


@pytest.mark.parametrize("example", LABELLED_EXAMPLES, ids=lambda e: type(e).__name__)
def test_labelled_round_trip(example):
    msg = example.to_msg()
    assert msg.layout.dim[0].label.split(",") == list(type(example).labels())
    assert type(example).from_msg(msg) == example


@pytest.mark.parametrize("example", LABELLED_EXAMPLES, ids=lambda e: type(e).__name__)
def test_labelled_decoded_by_label_not_position(example):
    labels = list(type(example).labels())
    values = example.values()
    shuffled = list(reversed(range(len(labels))))
    msg = labelled.encode([labels[i] for i in shuffled], [values[i] for i in shuffled])
    assert type(example).from_msg(msg) == example


def decode_via(path, kind, msg):
    """Decode ``msg`` as a subscriber would: the message itself, or its serialized bytes (the
    per-sample topics' path, hammer_msgs_py.wire)."""
    return kind.from_msg(msg) if path == "msg" else kind.from_bytes(serialize_message(msg))


@pytest.mark.parametrize("path", ["msg", "bytes"])
@pytest.mark.parametrize("example", LABELLED_EXAMPLES, ids=lambda e: type(e).__name__)
def test_labelled_each_field_refused_when_bad(example, path):
    kind = type(example)
    for i, label in enumerate(kind.labels()):
        low, high = kind.LIMITS[label]
        bad_values = [math.nan, math.inf, -math.inf]
        if math.isfinite(low):
            bad_values.append(low - max(1.0, abs(low)))
        if math.isfinite(high):
            bad_values.append(high + max(1.0, abs(high)))
        for bad in bad_values:
            values = example.values()
            values[i] = bad
            msg = labelled.encode(kind.labels(), values)
            with pytest.raises(ContractError) as err:
                decode_via(path, kind, msg)
            assert err.value.field == f"{kind.__name__}.{label}", err.value
            assert label in str(err.value)
            if path == "bytes":  # and nothing publishes it either
                with pytest.raises(ContractError):
                    kind.pack_values(values)


@pytest.mark.parametrize("example", LABELLED_EXAMPLES, ids=lambda e: type(e).__name__)
def test_labelled_layout_faults_refused(example):
    kind = type(example)
    labels, values = list(kind.labels()), example.values()
    unknown = labelled.encode(labels[:-1] + ["bogus_label"], values)
    with pytest.raises(ContractError, match="bogus_label"):
        kind.from_msg(unknown)
    short = Float64MultiArray(data=values[:-1])
    short.layout.dim = [MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))]
    with pytest.raises(ContractError, match="data"):
        kind.from_msg(short)
    missing = labelled.encode(labels[:-1], values[:-1])
    with pytest.raises(ContractError, match="missing"):
        kind.from_msg(missing)
    unlabelled = Float64MultiArray(data=values)
    with pytest.raises(ContractError, match="layout"):
        kind.from_msg(unlabelled)
    duplicated = labelled.encode(labels[:-1] + [labels[0]], values)
    with pytest.raises(ContractError, match="duplicate"):
        kind.from_msg(duplicated)


def test_integer_fields_refuse_fractions():
    values = AdcFrame(1.0, 7, 1.0, 1.0).values()
    values[1] = 7.5
    with pytest.raises(ContractError, match="sequence"):
        AdcFrame.from_msg(labelled.encode(AdcFrame.labels(), values))


def test_to_msg_refuses_what_from_msg_would():
    with pytest.raises(ContractError, match="ram_position_v"):
        AdcFrame(1.0, 1, math.nan, 0.0).to_msg()


STATE = HammerState(2.5, 0.42, -0.8, 0.004, 0.05)


def test_hammer_state_round_trip_and_joint_order():
    msg = STATE.to_msg()
    assert list(msg.name) == ["ram", "servo"]
    assert HammerState.from_msg(msg) == STATE
    swapped = JointState(name=["servo", "ram"], position=[0.004, 0.42], velocity=[0.05, -0.8])
    swapped.header.stamp = msg.header.stamp
    assert HammerState.from_msg(swapped) == STATE


@pytest.mark.parametrize("field_name, value, fragment", [
    ("ram_position_m", math.nan, "ram.position"),
    ("ram_position_m", 2.0, "ram.position"),
    ("ram_velocity_mps", math.inf, "ram.velocity"),
    ("ram_velocity_mps", -50.0, "ram.velocity"),
    ("servo_position_m", 0.2, "servo.position"),
    ("servo_velocity_mps", math.nan, "servo.velocity"),
])
@pytest.mark.parametrize("path", ["msg", "bytes"])
def test_hammer_state_field_refused(field_name, value, fragment, path):
    bad = dataclasses.replace(STATE, **{field_name: value})
    msg = JointState(name=["ram", "servo"], position=[bad.ram_position_m, bad.servo_position_m],
                     velocity=[bad.ram_velocity_mps, bad.servo_velocity_mps])
    with pytest.raises(ContractError) as err:
        decode_via(path, HammerState, msg)
    assert fragment in err.value.field
    with pytest.raises(ContractError) as err:
        bad.to_bytes()
    assert fragment in err.value.field


@pytest.mark.parametrize("names, pos, vel, eff, fragment", [
    (["ram", "spindle"], [0.1, 0.0], [0.0, 0.0], [], "name"),
    (["ram"], [0.1], [0.0], [], "name"),
    (["ram", "servo"], [0.1], [0.0, 0.0], [], "position"),
    (["ram", "servo"], [0.1, 0.0], [0.0], [], "velocity"),
    (["ram", "servo"], [0.1, 0.0], [0.0, 0.0], [1.0], "effort"),
])
@pytest.mark.parametrize("path", ["msg", "bytes"])
def test_hammer_state_shape_refused(names, pos, vel, eff, fragment, path):
    msg = JointState(name=names, position=pos, velocity=vel, effort=eff)
    with pytest.raises(ContractError) as err:
        decode_via(path, HammerState, msg)
    assert fragment in err.value.field


def test_valve_command_round_trip_and_refusals():
    assert ValveCommand.from_msg(ValveCommand(-3.5).to_msg()) == ValveCommand(-3.5)
    for bad in (math.nan, math.inf, 20.5, -21.0):
        with pytest.raises(ContractError, match="current_ma"):
            ValveCommand.from_msg(Float64(data=bad))


TRAJ = ReferenceTrajectory(5.0, (0.0, 0.5, 1.0), (0.3, 0.36, 0.3), (0.0, 0.1, 0.0))


def test_reference_round_trip_with_and_without_velocities():
    assert ReferenceTrajectory.from_msg(TRAJ.to_msg()) == TRAJ
    no_v = dataclasses.replace(TRAJ, velocities_mps=None)
    assert ReferenceTrajectory.from_msg(no_v.to_msg()) == no_v
    hold = ReferenceTrajectory(0.0, (), ())
    assert ReferenceTrajectory.from_msg(hold.to_msg()) == hold


def _traj_msg(joints=("ram",), times=(0.0, 0.5), positions=((0.3,), (0.4,)), velocities=None):
    msg = JointTrajectory(joint_names=list(joints))
    for i, (t, p) in enumerate(zip(times, positions)):
        pt = JointTrajectoryPoint(positions=list(p), time_from_start=s_to_duration(t))
        if velocities is not None:
            pt.velocities = list(velocities[i])
        msg.points.append(pt)
    return msg


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(joints=("servo",)), "joint_names"),
    (dict(joints=("ram", "servo")), "joint_names"),
    (dict(times=(0.5, 0.5)), "points[1].time_from_start"),
    (dict(times=(0.5, 0.2)), "points[1].time_from_start"),
    (dict(positions=((0.3,), (1.5,))), "points[1].positions"),
    (dict(positions=((math.nan,), (0.3,))), "points[0].positions"),
    (dict(positions=((0.3, 0.1), (0.3,))), "points[0].positions"),
    (dict(velocities=((0.0,), ())), "points[1].velocities"),
    (dict(velocities=((math.inf,), (0.0,))), "points[0].velocities"),
])
def test_reference_refusals(kwargs, fragment):
    with pytest.raises(ContractError) as err:
        ReferenceTrajectory.from_msg(_traj_msg(**kwargs))
    assert fragment in err.value.field


def test_reference_window_round_trip_in_the_frame_id():
    from hammer_msgs_py.names import ReferenceWindow

    assert TRAJ.window == ReferenceWindow.TRACKING and TRAJ.to_msg().header.frame_id == ""
    blow = dataclasses.replace(TRAJ, window=ReferenceWindow.FORGING)
    msg = blow.to_msg()
    assert msg.header.frame_id == "forging"
    assert ReferenceTrajectory.from_msg(msg) == blow


@pytest.mark.parametrize("frame_id", ["Forging", "strike", "map", " forging", "forging "])
@pytest.mark.parametrize("path", ["from_msg", "to_msg"])
def test_reference_window_other_than_the_two_refused(frame_id, path):
    with pytest.raises(ContractError) as err:
        if path == "from_msg":
            msg = _traj_msg()
            msg.header.frame_id = frame_id
            ReferenceTrajectory.from_msg(msg)
        else:
            dataclasses.replace(TRAJ, window=frame_id).to_msg()
    assert err.value.field == "ReferenceTrajectory.header.frame_id"
    assert "'forging'" in err.value.reason and "''" in err.value.reason


def test_joy_round_trip_and_refusals():
    joy = JoyInput(1.0, (0.5, -1.0), (0, 1))
    assert JoyInput.from_msg(joy.to_msg()) == joy
    with pytest.raises(ContractError, match="axes"):
        JoyInput.from_msg(Joy(axes=[1.5], buttons=[]))
    with pytest.raises(ContractError, match="axes"):
        JoyInput.from_msg(Joy(axes=[math.nan], buttons=[]))
    with pytest.raises(ContractError, match="buttons"):
        JoyInput.from_msg(Joy(axes=[], buttons=[2]))
