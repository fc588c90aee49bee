"""The bag executables: --help, bad input (exit code 2, one line, no traceback), damaged
bags, info output, and SIGINT/SIGTERM mid-recording in a real subprocess."""
from __future__ import annotations

import shutil
import signal
import subprocess
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from bag_helpers import exe, metadata_counts, read_mcap, read_rosbags, sub_env, write_bag
from conftest import spin_until
from hammer_msgs_py.names import Topics
from hammer_sensors.bag import info, play, record, reindex
from hammer_sensors.bag.reader import BagReader


def one_line_error(capsys, prog: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"{prog}: error: "), err
    return err


@pytest.mark.parametrize("main", [record.main, play.main, info.main, reindex.main])
def test_help_exits_zero(main, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["prog", "--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("args,reason", [
    (["-e", "(unclosed"], "not a valid regular expression"),
    (["-x", "[bad"], "not a valid regular expression"),
    (["-b", "-5"], "non-negative"),
    (["-d", "-1"], "must be a finite number"),
    (["--compression-mode", "file"], "needs a compression format"),
    (["-s", "sqlite3", "--compression", "zstd", "--compression-mode", "storage"], "needs the mcap"),
    (["-a", "/joy"], "do not combine"),
    (["bad topic!"], "not a valid ROS 2 topic name"),
    (["--qos-profile-overrides-path", "/nonexistent.yaml"], "cannot read QoS overrides"),
])
def test_record_rejects_bad_arguments(tmp_path, capsys, args, reason):
    code = record.main(["record", "-o", str(tmp_path / "bag")] + args)
    assert code == 2
    assert reason in one_line_error(capsys, "record")
    assert not (tmp_path / "bag").exists()


def test_record_rejects_existing_output(tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    assert record.main(["record", "-o", str(tmp_path / "bag")]) == 2
    assert "exists already" in one_line_error(capsys, "record")


@pytest.mark.parametrize("text,reason", [
    ("{/joy: {reliability: sometimes}}", "reliability 'sometimes'"),
    ("{/joy: {depth: -1}}", "depth"),
    ("{/joy: {speed: 3}}", "unknown QoS policy"),
    ("[1, 2", "not valid YAML"),
    ("{/joy: {deadline: 5}}", "deadline must be"),
])
def test_record_rejects_bad_qos_overrides(tmp_path, capsys, text, reason):
    path = tmp_path / "qos.yaml"
    path.write_text(text)
    code = record.main(["record", "-o", str(tmp_path / "bag"), "--qos-profile-overrides-path", str(path)])
    assert code == 2
    assert reason in one_line_error(capsys, "record")


def _damage(bag: Path, how: str) -> None:
    storage_file = next(p for p in bag.iterdir() if p.name != "metadata.yaml")
    data = storage_file.read_bytes()
    if how == "missing":
        shutil.rmtree(bag)
    elif how == "no_metadata":
        (bag / "metadata.yaml").unlink()
    elif how == "metadata_garbage":
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [::\n")
    elif how == "metadata_keys":
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    elif how == "truncated":
        storage_file.write_bytes(data[: len(data) // 2])
    elif how == "empty_file":
        storage_file.write_bytes(b"")
    elif how == "storage_missing":
        storage_file.unlink()
    elif how == "not_a_dir":
        shutil.rmtree(bag)
        bag.write_text("not a bag")


DAMAGE = ["missing", "no_metadata", "metadata_garbage", "metadata_keys", "truncated",
          "empty_file", "storage_missing", "not_a_dir"]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("how", DAMAGE)
def test_damaged_bags_are_rejected_cleanly(tmp_path, capsys, storage, how):
    bag = write_bag(tmp_path / "bag", storage, n=500)
    _damage(bag, how)
    assert info.main(["info", str(bag)]) == 2
    one_line_error(capsys, "info")
    assert play.main(["play", str(bag)]) == 2
    one_line_error(capsys, "play")


def test_corrupt_chunk_is_found_by_verify_and_by_play(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", "mcap", n=2000)
    storage_file = bag / "bag_0.mcap"
    data = storage_file.read_bytes()
    storage_file.write_bytes(data[:100] + b"\xde\xad" * 500 + data[1100:])
    assert info.main(["info", "--verify", str(bag)]) == 2
    assert "damaged" in one_line_error(capsys, "info")
    assert play.main(["play", str(bag), "-r", "1000"]) == 2
    assert "damaged" in one_line_error(capsys, "play")


def test_count_mismatch_is_found_by_verify(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", "mcap", n=5)
    meta = (bag / "metadata.yaml").read_text().replace("message_count: 5", "message_count: 6")
    (bag / "metadata.yaml").write_text(meta)
    assert info.main(["info", "--verify", str(bag)]) == 2
    assert "does not hold what its metadata lists" in one_line_error(capsys, "info")


def test_unknown_message_type_is_rejected_by_play(tmp_path, capsys):
    from hammer_sensors.bag.msgtypes import definition
    from hammer_sensors.bag.storage import BagWriter
    writer = BagWriter(tmp_path / "bag")
    writer.open()
    msgdef, rihs01 = definition("std_msgs/msg/Float64")
    index = writer.add_topic("/odd", "forge_msgs/msg/Anvil", msgdef, rihs01)
    writer.write(index, 1, b"\x00\x01\x00\x00" + bytes(8))
    writer.close()
    assert play.main(["play", str(tmp_path / "bag")]) == 2
    assert "unknown message type forge_msgs/msg/Anvil" in one_line_error(capsys, "play")


@pytest.mark.parametrize("args,reason", [
    (["-r", "0"], "rate"), (["-r", "nan"], "rate"), (["--start-offset", "-1"], "start offset"),
    (["--remap", "novalue"], "OLD:=NEW"), (["--topics", "/nope"], "not in bag"),
    (["--clock", "-5"], "--clock"), (["--remap", "/nope:=/x"], "no such topic"),
])
def test_play_rejects_bad_arguments(tmp_path, capsys, args, reason):
    bag = write_bag(tmp_path / "bag")
    assert play.main(["play", str(bag)] + args) == 2
    assert reason in one_line_error(capsys, "play")


def test_info_shows_topics_counts_and_times(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", "mcap", n=10, topics=[Topics.VALVE_COMMAND, Topics.ADC],
                    compression="zstd")
    assert info.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "Storage id:        mcap" in out
    assert "Messages:          20" in out
    assert "Duration:          0.036000000s" in out
    assert f"Topic: {Topics.VALVE_COMMAND} | Type: std_msgs/msg/Float64 | Count: 10" in out
    assert "(1.000000000)" in out and "(1.036000000)" in out
    assert record.main(["record", "--info", str(bag)]) == 0
    assert capsys.readouterr().out.strip() == out.strip()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_recording_leaves_a_complete_bag(ros_context, executor, tmp_path, sig):
    bag = tmp_path / "bag"
    topics = [Topics.STATE, Topics.VALVE_COMMAND]
    proc = subprocess.Popen(
        exe("record") + ["-o", str(bag)] + topics
        + ["--ros-args", "-p", "discovery_period_s:=0.1"],
        env=sub_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        node = Node("bag_signal_publisher", context=ros_context)
        executor.add_node(node)
        from sensor_msgs.msg import JointState
        # A deep queue: a recorder process descheduled by a busy machine catches up later.
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        state = node.create_publisher(JointState, Topics.STATE, deep)
        valve = node.create_publisher(Float64, Topics.VALVE_COMMAND, deep)
        assert spin_until(executor, lambda: proc.poll() is not None or (
            state.get_subscription_count() >= 1 and valve.get_subscription_count() >= 1), 30.0)
        assert proc.poll() is None, proc.communicate()
        for k in range(300):  # still publishing when the signal arrives
            state.publish(JointState(name=["ram", "servo"], position=[0.001 * k, 0.0]))
            valve.publish(Float64(data=float(k)))
            executor.spin_once(timeout_sec=0.002)
        proc.send_signal(sig)
        for k in range(300, 320):
            valve.publish(Float64(data=float(k)))
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert (bag / "metadata.yaml").exists()
    counts = metadata_counts(bag)
    assert set(counts) == set(topics)
    assert 0 < counts[Topics.STATE] <= 300 and 0 < counts[Topics.VALVE_COMMAND] <= 320
    with BagReader(bag) as reader:
        assert reader.verify() == counts
    for decoded in (read_rosbags(bag), read_mcap(bag)):
        assert {t: sum(1 for x, _, _ in decoded if x == t) for t in topics} == counts
    values = [m["data"] for t, _, m in read_mcap(bag) if t == Topics.VALVE_COMMAND]
    assert values == [float(k) for k in range(len(values))]  # in order, none missing
    assert f"{Topics.VALVE_COMMAND}  {counts[Topics.VALVE_COMMAND]}" in err  # counts logged


def test_empty_bag_is_shown_and_played(tmp_path, capsys):
    from hammer_sensors.bag.storage import BagWriter
    writer = BagWriter(tmp_path / "empty")
    writer.open()
    writer.close()
    assert info.main(["info", str(tmp_path / "empty")]) == 0
    assert "Messages:          0" in capsys.readouterr().out
    assert play.main(["play", str(tmp_path / "empty")]) == 0


def test_default_output_name_and_selection(tmp_path, monkeypatch):
    import datetime as dt
    monkeypatch.chdir(tmp_path)
    parser = __import__("argparse").ArgumentParser()
    record.add_arguments(parser)
    config = record.make_config(parser.parse_args(["-x", "joy"]), now=dt.datetime(2026, 5, 6, 7, 8, 9),
                                defaults=("/joy", "/hammer/state"))
    assert str(config.output) == "rosbag2_2026_05_06-07_08_09"
    assert config.selection.wants("/hammer/state") and not config.selection.wants("/joy")
    assert config.options.storage == "mcap" and config.options.compression is None


def test_info_accepts_ros_arguments(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag")
    assert info.main(["info", str(bag), "--ros-args", "-r", "__node:=bag_info"]) == 0
    assert "Messages:          10" in capsys.readouterr().out
