"""The serialized forms of the per-sample messages (hammer_msgs_py.wire).

Every check of the message path must hold on the bytes path too: what rclpy serializes
decodes to the same value, what we pack deserializes in rclpy (and rosbags) to the same
message, and every refusal of the adapters is a refusal from bytes, with the same field
(the per-field refusals of the labelled kinds run on both paths in test_msgs_adapters.py).
"""
from __future__ import annotations

import dataclasses
import math
import random

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from hammer_msgs_py import ContractError, labelled, wire
from hammer_msgs_py.adapters import AdcFrame, ControllerStatus, HammerState, ValveCommand

LABELLED = [
    AdcFrame(12.004, 3001, 3.25, 4.75),
    ControllerStatus(1.0, 0.3, 0.29, 0.01, -0.2, 100.0, 200.0, -5.0, 0.002, 0.0019, 3.5, 2, True, False),
]
STATE = HammerState(2.5, 0.42, -0.8, 0.004, 0.05)


def via_bytes(kind, msg):
    return kind.from_bytes(serialize_message(msg))


@pytest.mark.parametrize("example", LABELLED + [STATE, ValveCommand(-3.5)], ids=lambda e: type(e).__name__)
def test_packed_bytes_are_the_message_rclpy_would_send(example):
    raw = example.to_bytes()
    assert deserialize_message(raw, type(example.to_msg())) == example.to_msg()
    assert type(example).from_bytes(raw) == example
    assert type(example).from_bytes(serialize_message(example.to_msg())) == example


def test_random_states_round_trip_exactly():
    rng = random.Random(7)
    for _ in range(200):
        state = HammerState(rng.uniform(0, 1e5), rng.uniform(0.0, 1.0), rng.uniform(-9, 9),
                            rng.uniform(-0.015, 0.015), rng.uniform(-1, 1))
        decoded = HammerState.from_bytes(state.to_bytes())
        # The stamp carries whole nanoseconds; the values go through bit for bit.
        assert abs(decoded.sample_time_s - state.sample_time_s) <= 1e-9 * (1 + state.sample_time_s)
        assert dataclasses.replace(decoded, sample_time_s=state.sample_time_s) == state


def test_rosbags_reads_packed_bytes():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msg = store.deserialize_cdr(STATE.to_bytes(), "sensor_msgs/msg/JointState")
    assert list(msg.name) == ["ram", "servo"] and list(msg.position) == [0.42, 0.004]
    adc = store.deserialize_cdr(LABELLED[0].to_bytes(), "std_msgs/msg/Float64MultiArray")
    assert list(adc.data) == LABELLED[0].values()


def test_unchecked_pack_sends_a_faulty_frame_that_the_reader_refuses():
    # The simulator's fault injection may send what the contract refuses; readers still refuse.
    values = LABELLED[0].values()
    values[2] = math.nan
    with pytest.raises(ContractError) as err:
        AdcFrame.from_bytes(AdcFrame.pack_unchecked(values))
    assert err.value.field == "AdcFrame.ram_position_v"


@pytest.mark.parametrize("example", LABELLED, ids=lambda e: type(e).__name__)
def test_other_layouts_take_the_full_path(example):
    kind = type(example)
    labels, values = list(kind.labels()), example.values()
    reversed_msg = labelled.encode(labels[::-1], values[::-1])
    assert via_bytes(kind, reversed_msg) == example  # by label, not by position
    with pytest.raises(ContractError, match="bogus_label"):
        via_bytes(kind, labelled.encode(labels[:-1] + ["bogus_label"], values))
    with pytest.raises(ContractError, match="missing"):
        via_bytes(kind, labelled.encode(labels[:-1], values[:-1]))
    short = Float64MultiArray(data=values[:-1])
    short.layout.dim = [MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))]
    with pytest.raises(ContractError, match="data"):
        via_bytes(kind, short)
    with pytest.raises(ContractError, match="layout"):
        via_bytes(kind, Float64MultiArray(data=values))


def test_infinite_sample_time_refused_before_packing():
    # A stamp cannot carry inf, so only the packing side can meet it.
    with pytest.raises(ContractError, match="sample_time_s"):
        dataclasses.replace(STATE, sample_time_s=math.inf).to_bytes()


def test_state_in_another_valid_layout_is_accepted():
    swapped = JointState(name=["servo", "ram"], position=[0.004, 0.42], velocity=[0.05, -0.8])
    swapped.header.stamp.sec, swapped.header.stamp.nanosec = 2, 500_000_000
    assert via_bytes(HammerState, swapped) == STATE
    framed = STATE.to_msg()
    framed.header.frame_id = "hammer_base"
    assert via_bytes(HammerState, framed) == STATE
    with_effort = STATE.to_msg()
    with_effort.effort = [0.0, 0.0]
    assert via_bytes(HammerState, with_effort) == STATE


def test_valve_command_refused_from_bytes():
    for bad in (math.nan, math.inf, 1e6):
        with pytest.raises(ContractError, match="current_ma"):
            via_bytes(ValveCommand, Float64(data=bad))
        with pytest.raises(ContractError, match="current_ma"):
            ValveCommand(bad).to_bytes()


@pytest.mark.parametrize("kind", [AdcFrame, ControllerStatus, HammerState, ValveCommand],
                         ids=lambda k: k.__name__)
def test_corrupt_and_foreign_bytes_refused(kind):
    good = (LABELLED[0] if kind is AdcFrame else LABELLED[1] if kind is ControllerStatus
            else STATE if kind is HammerState else ValveCommand(1.0)).to_bytes()
    for raw in (b"", b"\x00\x01\x00\x00", good[: len(good) // 2], b"\xff" * len(good)):
        with pytest.raises(ContractError):
            kind.from_bytes(raw)


def test_layout_that_disagrees_with_rclpy_is_refused_at_build():
    msg = Float64MultiArray(data=[0.5, 1.5])
    right = wire.FixedLayout().u32(0).u32(0).u32(2).field("2d", 8)
    assert right.check(serialize_message(msg), (0.5, 1.5)).unpack(serialize_message(msg)) == (0.5, 1.5)
    wrong_alignment = wire.FixedLayout().u32(0).u32(0).u32(2).field("2d", 4)
    with pytest.raises(ValueError):
        wrong_alignment.check(serialize_message(msg), (0.5, 1.5))
    missing_field = wire.FixedLayout().u32(0).u32(0).u32(2)
    with pytest.raises(ValueError):
        missing_field.check(serialize_message(msg), ())


def test_stamp_beyond_int32_seconds_refused_not_crashed():
    with pytest.raises(ContractError, match="int32"):
        dataclasses.replace(STATE, sample_time_s=2.0 ** 31).to_bytes()
    assert HammerState.from_bytes(dataclasses.replace(STATE, sample_time_s=2.0 ** 31 - 1.0).to_bytes())


def test_value_checks_refuse_a_wrong_count_and_read_iterators_once():
    good = LABELLED[0].values()
    for wrong in (good[:-1], good + [0.0]):
        with pytest.raises(ContractError, match="expected 4 values"):
            AdcFrame.pack_values(wrong)
    bad = list(good)
    bad[2] = 50.0
    with pytest.raises(ContractError, match="ram_position_v"):
        AdcFrame._decoder.check(v for v in bad)
