"""The recorder node in-process: round trips, QoS, late topics, sim time, pause, split,
exceptions, and no loss at the cell's sampling rates."""
from __future__ import annotations

import pytest
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from bag_helpers import (metadata, metadata_counts, msg_class, plain, qos_of, read_mcap,
                         read_rosbags, sample_messages, type_of)
from conftest import call_trigger, spin_until
from hammer_msgs_py.contract import cell_topics
from hammer_msgs_py.names import Services, Topics
from hammer_sensors.bag.reader import BagReader
from hammer_sensors.bag.recorder_node import BagRecorder
from hammer_sensors.bag.selection import TopicSelection
from hammer_sensors.bag.storage import StorageOptions

QUIET = [rclpy.parameter.Parameter("diagnostics_period_s", value=60.0)]
ROUND_TRIP_TOPICS = [Topics.ADC, Topics.VALVE_COMMAND, Topics.STATE, Topics.JOY,
                     Topics.REFERENCE, Topics.DIAGNOSTICS, Topics.CLOCK]


class Publishers:
    def __init__(self, context, executor, topics):
        self.node = Node("bag_test_publisher", context=context)
        executor.add_node(self.node)
        self.pubs = {t: self.node.create_publisher(msg_class(type_of(t)), t, qos_of(t)) for t in topics}


def make_recorder(context, executor, path, topics=None, options=None, **kwargs):
    selection = TopicSelection(topics=tuple(topics)) if topics else None
    rec = BagRecorder(path, selection, options, context=context,
                      parameter_overrides=kwargs.pop("parameter_overrides", QUIET), **kwargs)
    executor.add_node(rec)
    return rec


def wait_matched(executor, pubs, rec, topics):
    assert spin_until(executor, lambda: set(topics) <= set(rec.recorded_topics), 10.0), rec.recorded_topics
    assert spin_until(executor, lambda: all(pubs.pubs[t].get_subscription_count() >= 1 for t in topics), 10.0)


def publish_and_wait(executor, pubs, rec, messages):
    """Publish ``{topic: msg}`` one by one, each time spinning until the recorder has it."""
    for topic, msg in messages.items():
        before = rec.counts()[topic]
        pubs.pubs[topic].publish(msg)
        assert spin_until(executor, lambda: rec.counts()[topic] == before + 1, 5.0), topic


@pytest.mark.parametrize("storage,compression", [("mcap", None), ("sqlite3", None),
                                                 ("mcap", "zstd"), ("sqlite3", "zstd")])
def test_round_trip_every_cell_type(ros_context, executor, tmp_path, storage, compression):
    bag = tmp_path / "bag"
    pubs = Publishers(ros_context, executor, ROUND_TRIP_TOPICS)
    rec = make_recorder(ros_context, executor, bag, ROUND_TRIP_TOPICS,
                        StorageOptions(storage=storage, compression=compression))
    wait_matched(executor, pubs, rec, ROUND_TRIP_TOPICS)
    sent = []
    for k in range(3):
        msgs = sample_messages(k)
        publish_and_wait(executor, pubs, rec, msgs)
        sent += [(t, plain(m)) for t, m in msgs.items()]
    rec.close()

    assert metadata_counts(bag) == {t: 3 for t in ROUND_TRIP_TOPICS}
    meta = metadata(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == storage
    decoded = read_rosbags(bag)
    assert [(t, m) for t, _, m in decoded] == sent
    stamps = [s for _, s, _ in decoded]
    assert stamps == sorted(stamps)
    with BagReader(bag) as reader:  # raw bytes are valid CDR for rclpy too
        from rclpy.serialization import deserialize_message
        raw = list(reader.messages())
        assert [(t, plain(deserialize_message(d, msg_class(ty)))) for t, ty, _, d in raw] == sent
    if storage == "mcap":
        independent = read_mcap(bag)
        assert [(t, m) for t, _, m in independent] == sent
        assert [s for _, s, _ in independent] == stamps


def test_offered_qos_written_in_metadata(ros_context, executor, tmp_path):
    topics = [Topics.REFERENCE, Topics.CLOCK, Topics.STATE]
    pubs = Publishers(ros_context, executor, topics)
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics)
    wait_matched(executor, pubs, rec, topics)
    rec.close()
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in metadata(tmp_path / "bag")["topics_with_message_count"]}
    assert qos[Topics.REFERENCE][0]["durability"] == "transient_local"
    assert qos[Topics.REFERENCE][0]["reliability"] == "reliable"
    assert qos[Topics.CLOCK][0]["reliability"] == "best_effort"
    assert qos[Topics.STATE][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
             for t in metadata(tmp_path / "bag")["topics_with_message_count"]}
    assert all(h.startswith("RIHS01_") for h in types.values())


def test_default_selection_is_the_contract_cell_topics(ros_context, executor, tmp_path):
    rec = make_recorder(ros_context, executor, tmp_path / "bag")
    assert rec.selection.expected() == cell_topics()
    extra = Node("other", context=ros_context)
    executor.add_node(extra)
    from std_msgs.msg import Float64
    extra.create_publisher(Float64, "/not_a_cell_topic", 10)
    pubs = Publishers(ros_context, executor, [Topics.VALVE_COMMAND])
    assert spin_until(executor, lambda: Topics.VALVE_COMMAND in rec.recorded_topics, 10.0)
    executor.spin_once(timeout_sec=0.05)
    rec.discover()
    assert "/not_a_cell_topic" not in rec.recorded_topics


def test_late_topic_is_picked_up_by_the_discovery_timer(ros_context, executor, tmp_path):
    params = [rclpy.parameter.Parameter("discovery_period_s", value=0.05)] + QUIET
    rec = make_recorder(ros_context, executor, tmp_path / "bag", [Topics.STATE],
                        parameter_overrides=params)
    assert rec.recorded_topics == ()
    pubs = Publishers(ros_context, executor, [Topics.STATE])  # appears after the recorder
    wait_matched(executor, pubs, rec, [Topics.STATE])
    publish_and_wait(executor, pubs, rec, {Topics.STATE: sample_messages(1)[Topics.STATE]})
    assert rec.close().counts == {Topics.STATE: 1}


def test_sim_time_stamps_the_bag(ros_context, executor, tmp_path):
    params = [rclpy.parameter.Parameter("use_sim_time", value=True)] + QUIET
    topics = [Topics.VALVE_COMMAND]
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics, parameter_overrides=params)
    pubs = Publishers(ros_context, executor, topics)
    clock = pubs.node.create_publisher(Clock, Topics.CLOCK, qos_of(Topics.CLOCK))
    wait_matched(executor, pubs, rec, topics)
    from std_msgs.msg import Float64
    for k in (1, 2, 3):
        t_ns = 7_000_000_000 + k * 4_000_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 10**9)
        assert spin_until(executor, lambda: (clock.publish(msg), rec.get_clock().now().nanoseconds)[1] == t_ns, 5.0)
        publish_and_wait(executor, pubs, rec, {Topics.VALVE_COMMAND: Float64(data=float(k))})
    rec.close()
    stamps = [s for _, s, _ in read_rosbags(tmp_path / "bag")]
    assert stamps == [7_004_000_000, 7_008_000_000, 7_012_000_000]


def test_pause_resume_and_split_services(ros_context, executor, tmp_path):
    from std_msgs.msg import Float64
    topics = [Topics.VALVE_COMMAND]
    pubs = Publishers(ros_context, executor, topics)
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics)
    wait_matched(executor, pubs, rec, topics)
    publish_and_wait(executor, pubs, rec, {Topics.VALVE_COMMAND: Float64(data=1.0)})
    assert call_trigger(executor, pubs.node, Services.RECORDER_PAUSE).success
    assert rec.paused
    pubs.pubs[Topics.VALVE_COMMAND].publish(Float64(data=99.0))  # dropped while paused
    from hammer_msgs_py.names_bag import BagServices
    assert call_trigger(executor, pubs.node, BagServices.RECORDER_IS_PAUSED).success
    assert call_trigger(executor, pubs.node, Services.RECORDER_RESUME).success
    assert not rec.paused
    assert call_trigger(executor, pubs.node, BagServices.RECORDER_SPLIT).success
    publish_and_wait(executor, pubs, rec, {Topics.VALVE_COMMAND: Float64(data=2.0)})
    summary = rec.close()
    assert summary.counts == {Topics.VALVE_COMMAND: 2}
    assert len(summary.files) == 2
    assert [m["data"] for _, _, m in read_rosbags(tmp_path / "bag")] == [1.0, 2.0]
    assert [m["data"] for _, _, m in read_mcap(tmp_path / "bag")] == [1.0, 2.0]


def test_split_by_size_keeps_every_message(ros_context, executor, tmp_path):
    from std_msgs.msg import Float64MultiArray
    topics = [Topics.ADC]
    pubs = Publishers(ros_context, executor, topics)
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics,
                        StorageOptions(max_bytes=2000))
    wait_matched(executor, pubs, rec, topics)
    for k in range(40):
        publish_and_wait(executor, pubs, rec, {Topics.ADC: Float64MultiArray(data=[float(k)] * 8)})
    summary = rec.close()
    assert len(summary.files) == 3  # 40 x (96 B + 31 B record header) in 2000 B files
    assert [m["data"][0] for _, _, m in read_mcap(tmp_path / "bag")] == [float(k) for k in range(40)]
    with BagReader(tmp_path / "bag") as reader:
        assert reader.verify() == {Topics.ADC: 40}
    assert sum(f["message_count"] for f in metadata(tmp_path / "bag")["files"]) == 40


def test_exception_in_the_node_leaves_a_readable_bag(ros_context, executor, tmp_path):
    from std_msgs.msg import Float64
    topics = [Topics.VALVE_COMMAND]
    pubs = Publishers(ros_context, executor, topics)
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics)
    wait_matched(executor, pubs, rec, topics)
    for k in range(5):
        publish_and_wait(executor, pubs, rec, {Topics.VALVE_COMMAND: Float64(data=float(k))})

    def failing(*args):
        raise OSError("disk full")
    rec._writer._write = failing  # the storage fails under the recorder
    pubs.pubs[Topics.VALVE_COMMAND].publish(Float64(data=5.0))
    with pytest.raises(OSError, match="disk full"):
        spin_until(executor, lambda: False, 5.0)
    assert rec.report.counters["write_errors"] == 1
    summary = rec.close()  # what every shell does on the way out
    assert summary.counts == {Topics.VALVE_COMMAND: 5}
    assert metadata_counts(tmp_path / "bag") == {Topics.VALVE_COMMAND: 5}
    assert [m["data"] for _, _, m in read_mcap(tmp_path / "bag")] == [0.0, 1.0, 2.0, 3.0, 4.0]
    with BagReader(tmp_path / "bag") as reader:
        assert reader.verify() == {Topics.VALVE_COMMAND: 5}


def test_close_is_idempotent_and_called_on_context_shutdown(tmp_path):
    context = rclpy.Context()
    import os
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    rec = BagRecorder(tmp_path / "bag", TopicSelection(topics=("/x",)), context=context,
                      parameter_overrides=QUIET)
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    rclpy.try_shutdown(context=context)  # what SIGINT/SIGTERM do in an executable
    assert (tmp_path / "bag" / "metadata.yaml").exists()
    assert rec.close().counts == {}
    rec.destroy_node()


def _cell_message(topic: str, k: int):
    from std_msgs.msg import Empty, Float64MultiArray
    samples = sample_messages(k)
    if topic in samples:
        return samples[topic]
    cls = msg_class(type_of(topic))
    if cls is Float64MultiArray:
        return Float64MultiArray(data=[float(k), 1.0, 2.0])
    if cls is Empty:
        return Empty()
    msg = cls()
    return msg


@pytest.mark.parametrize("rate_hz,seconds", [(250.0, 2.0), (1000.0, 1.0)])
def test_no_loss_at_the_cell_rate_all_topics(ros_context, executor, tmp_path, rate_hz, seconds):
    """Every cell topic published every sample, sim time advanced sample by sample."""
    topics = list(cell_topics())
    data_topics = [t for t in topics if t != Topics.CLOCK]
    params = [rclpy.parameter.Parameter("use_sim_time", value=True)] + QUIET
    rec = make_recorder(ros_context, executor, tmp_path / "bag", None, parameter_overrides=params)
    pubs = Publishers(ros_context, executor, topics)
    wait_matched(executor, pubs, rec, topics)
    # /clock has two readers in the recorder: its time source and its recording.
    assert spin_until(executor, lambda: pubs.pubs[Topics.CLOCK].get_subscription_count() >= 2, 10.0)
    period_ns = int(round(1e9 / rate_hz))
    n = int(rate_hz * seconds)
    t0 = 1_000_000_000
    messages = [{t: _cell_message(t, k % 7) for t in data_topics} for k in range(7)]
    clock = Clock()
    for k in range(n):
        t_ns = t0 + k * period_ns
        clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 10**9)
        pubs.pubs[Topics.CLOCK].publish(clock)
        assert spin_until(executor, lambda: rec.get_clock().now().nanoseconds == t_ns
                          and rec.counts()[Topics.CLOCK] == k + 1, 5.0), k
        for topic, msg in messages[k % 7].items():
            pubs.pubs[topic].publish(msg)
        assert spin_until(executor, lambda: all(c == k + 1 for c in rec.counts().values()), 5.0), \
            (k, rec.counts())
    summary = rec.close()
    assert summary.counts == {t: n for t in topics}
    assert metadata_counts(tmp_path / "bag") == {t: n for t in topics}
    expected_stamps = [t0 + k * period_ns for k in range(n)]
    for reader in (read_rosbags, read_mcap):
        decoded = reader(tmp_path / "bag")
        assert len(decoded) == n * len(topics)
        for topic in data_topics:
            assert [s for t, s, _ in decoded if t == topic] == expected_stamps, topic
    meta = metadata(tmp_path / "bag")
    assert meta["starting_time"]["nanoseconds_since_epoch"] == t0
    assert meta["duration"]["nanoseconds"] == (n - 1) * period_ns


def test_unknown_type_and_ambiguous_topics_are_counted_in_diagnostics(ros_context, executor, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from hammer_msgs_py.diagnostics import WARN, status_counters
    rec = make_recorder(ros_context, executor, tmp_path / "bag", ["/odd"],
                        parameter_overrides=[rclpy.parameter.Parameter("diagnostics_period_s", value=0.05)])
    rec._subscribe("/odd", "forge_msgs/msg/Anvil")  # a type no one here knows
    assert "/odd" not in rec.recorded_topics
    got = []
    listener = Node("diag_listener", context=ros_context)
    executor.add_node(listener)
    listener.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, got.append, 10)
    assert spin_until(executor, lambda: any(s.name.startswith("recorder") for m in got for s in m.status), 5.0)
    status = next(s for m in got for s in m.status if s.name.startswith("recorder"))
    assert status.level == bytes([WARN])
    assert status_counters(status)["unknown_types"] == "1"
    assert rec.close().counts == {}


def test_bad_parameter_refused_at_start(tmp_path, capsys):
    from hammer_sensors.bag import record
    code = record.main(["record", "-o", str(tmp_path / "bag"), "/x",
                        "--ros-args", "-p", "discovery_period_s:=-1.0"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("record: error: discovery_period_s=-1.0: below minimum")
    assert not (tmp_path / "bag").exists()


def test_late_best_effort_publisher_is_reported(ros_context, executor, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    topics = [Topics.VALVE_COMMAND]
    pubs = Publishers(ros_context, executor, topics)
    rec = make_recorder(ros_context, executor, tmp_path / "bag", topics)
    wait_matched(executor, pubs, rec, topics)
    rec.discover()
    assert rec.report.counters["qos_mismatches"] == 0
    late = Node("late_best_effort", context=ros_context)
    executor.add_node(late)
    late.create_publisher(Float64, Topics.VALVE_COMMAND,
                          QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))

    def reported():
        rec.discover()
        return rec.report.counters["qos_mismatches"] == 1
    assert spin_until(executor, reported, 5.0)
    rec.discover()
    assert rec.report.counters["qos_mismatches"] == 1  # once per topic
