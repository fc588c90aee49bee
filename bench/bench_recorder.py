"""Recorder benchmarks: how many messages per second the recorder takes without loss.

The cell's full message rate is every cell topic of the contract
(``hammer_msgs_py.contract.cell_topics()``, 18 with the bar's and the manipulator's) published
at the sampling rate: 18 x 250 Hz = 4500 messages/s, and 18 x 1 kHz = 18000 messages/s.

- ``recorder_throughput_ratio``: sustained recorder throughput in the lockstep cell's
  setting (recorder and publishers in one process, one EventsExecutor), divided by the
  250 Hz cell rate.  Throughput = messages recorded / wall time while publishing bursts
  of 20 samples of every topic and spinning until all are recorded; the bag is closed and
  read back, and the figure counts only if nothing was lost.
  ``recorder_throughput_ratio_1khz`` is the same figure against the 1 kHz cell rate.
- ``recorder_lost_paced_250hz`` / ``_1khz``: messages lost when every topic is published
  at the sampling rate in real time for 3 s (in-process).
- ``recorder_cross_process_lost_250hz`` / ``_1khz``: the same with the ``record``
  executable in its own process (DDS between), stopped with SIGINT; counts from the
  closed bag's metadata, checked against a full read.
- ``recorder_reported_dropped_paced_1khz`` / ``recorder_cross_process_reported_dropped_1khz``:
  what the recorder itself counted as dropped (publisher sequence gaps), the "never
  silent" check; ``..._wall_over_schedule``: how long the 3 s schedule took, over 3 s.
- ``recorder_sigkill_lost_s_1khz``: seconds of messages lost when ``record`` is killed
  with SIGKILL at 1 kHz, after ``reindex`` (:func:`hammer_sensors.bag.crash_check.sigkill_loss`);
  ``recorder_sigkill_readable_by``: how many of info, rosbags, mcap and play read it.
- ``recorder_write_us_per_msg``: cost of the storage write alone (the per-message work
  of the subscription callback), MCAP, 100-byte messages.
- ``recorder_bench_load_avg_1min``: the machine's load average when the figures were
  taken; a separate recorder process that is starved for longer than the publishers'
  queue (the contract's sample QoS keeps 50 samples, 50 ms at 1 kHz) loses samples.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("hammer_msgs_py", "hammer_sensors"):
    if str(ROOT / "src" / _pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / "src" / _pkg))

BURST_SAMPLES = 20


def _env() -> None:
    os.environ.setdefault("ROS_DOMAIN_ID", str(90 + os.getpid() % 9))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _cell_publishers(node):
    import importlib
    from hammer_msgs_py.contract import TOPICS
    from hammer_msgs_py.qos import PROFILES
    pubs, msgs = {}, {}
    for spec in TOPICS:
        pkg, _, name = spec.type.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
        pubs[spec.name] = node.create_publisher(cls, spec.name, PROFILES[spec.qos])
        msg = cls()
        if hasattr(msg, "data") and name == "Float64MultiArray":
            msg.data = [0.1 * i for i in range(8)]
        if name == "JointState":
            msg.name, msg.position, msg.velocity = ["ram", "servo"], [0.5, 0.0], [0.0, 0.0]
        msgs[spec.name] = msg
    return pubs, msgs


class _ControlPathPriority:
    """The publishing thread under SCHED_FIFO at the control path's priority (where
    permitted), as the realtime cell's nodes run; the normal policy again afterwards so the
    other benchmarks in this process are not affected.  ``active`` says if it applied."""

    def __enter__(self):
        from hammer_msgs_py.runtime import CONTROL_PATH_RT_PRIORITY, apply_realtime_priority
        self.active = apply_realtime_priority(CONTROL_PATH_RT_PRIORITY)
        return self

    def __exit__(self, *exc):
        if self.active:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return False


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def _in_process(mode: str, rate_hz: float = 250.0, seconds: float = 3.0) -> dict:
    import rclpy
    from rclpy.node import Node
    from hammer_msgs_py.runtime import make_executor
    from hammer_sensors.bag.reader import BagReader
    from hammer_sensors.bag.recorder_node import BagRecorder

    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor(context, "events")
    try:
        source = Node("bench_source", context=context)
        pubs, msgs = _cell_publishers(source)
        rec = BagRecorder(tmp / "bag", context=context, parameter_overrides=[
            rclpy.parameter.Parameter("diagnostics_period_s", value=60.0)])
        executor.add_node(source)
        executor.add_node(rec)
        assert _spin_until(executor, lambda: len(rec.recorded_topics) == len(pubs)
                           and all(p.get_subscription_count() for p in pubs.values()), 20.0)
        items = list(pubs.items())
        published = 0
        start = time.perf_counter()
        if mode == "burst":
            for _ in range(int(rate_hz * seconds / BURST_SAMPLES)):
                for _ in range(BURST_SAMPLES):
                    for topic, pub in items:
                        pub.publish(msgs[topic])
                published += BURST_SAMPLES * len(items)
                target = published
                _spin_until(executor, lambda: sum(rec.counts().values()) >= target, 10.0)
        else:  # paced: one sample of every topic per period, in real time
            period = 1.0 / rate_hz
            n = int(rate_hz * seconds)
            with _ControlPathPriority():
                for k in range(n):
                    for topic, pub in items:
                        pub.publish(msgs[topic])
                    published += len(items)
                    # Every node's callbacks get their turn between samples, as in the cell's
                    # executor (where the publishers are callbacks too), also when running late.
                    for _ in items:
                        executor.spin_once(timeout_sec=0)
                    due = start + (k + 1) * period
                    while True:
                        left = due - time.perf_counter()
                        if left <= 0:
                            break
                        executor.spin_once(timeout_sec=min(left, 0.002))
            _spin_until(executor, lambda: sum(rec.counts().values()) >= published, 5.0)
        elapsed = time.perf_counter() - start
        reported = sum(rec.dropped().values())
        summary = rec.close()
        with BagReader(tmp / "bag") as reader:
            read = sum(reader.verify().values())
        recorded = summary.message_count
        return {"published": published, "recorded": recorded, "read": read,
                "seconds": elapsed, "rate": recorded / elapsed, "reported_dropped": reported}
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        shutil.rmtree(tmp, ignore_errors=True)


def _cross_process(rate_hz: float, seconds: float = 3.0) -> dict:
    import rclpy
    from rclpy.node import Node
    from hammer_msgs_py.runtime import make_executor
    from hammer_sensors.bag.reader import BagReader

    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_xp_"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src" / p) for p in ("hammer_msgs_py", "hammer_sensors")]
                                        + [env.get("PYTHONPATH", "")])
    proc = subprocess.Popen([sys.executable, "-m", "hammer_sensors.bag.record", "-o", str(tmp / "bag"),
                             "--ros-args", "-p", "discovery_period_s:=0.1"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor(context, "single")
    try:
        source = Node("bench_source", context=context)
        executor.add_node(source)
        pubs, msgs = _cell_publishers(source)
        assert _spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()), 30.0)
        time.sleep(0.5)
        items = list(pubs.items())
        period, n = 1.0 / rate_hz, int(rate_hz * seconds)
        with _ControlPathPriority():
            start = time.perf_counter()
            for k in range(n):
                for topic, pub in items:
                    pub.publish(msgs[topic])
                left = start + (k + 1) * period - time.perf_counter()
                if left > 0:
                    time.sleep(left)
            elapsed = time.perf_counter() - start
        time.sleep(1.0)  # let the last samples arrive
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
        with BagReader(tmp / "bag") as reader:
            counts = reader.verify()
            listed = {t.name: t.count for t in reader.info.topics}
        assert counts == listed
        import yaml
        meta = yaml.safe_load((tmp / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        reported = int((meta.get("custom_data") or {}).get("dropped_messages", 0))
        mine = {t: counts.get(t, 0) for t in pubs if t != "/diagnostics"}
        published = n * len(mine)
        return {"published": published, "recorded": sum(mine.values()), "returncode": proc.returncode,
                "reported_dropped": reported, "seconds": elapsed}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        source.destroy_node()
        rclpy.try_shutdown(context=context)
        shutil.rmtree(tmp, ignore_errors=True)


def _write_cost(n: int = 50_000) -> float:
    from hammer_sensors.bag.msgtypes import definition
    from hammer_sensors.bag.storage import BagWriter
    tmp = Path(tempfile.mkdtemp(prefix="bench_write_"))
    try:
        writer = BagWriter(tmp / "bag")
        writer.open()
        msgdef, rihs01 = definition("std_msgs/msg/Float64MultiArray")
        ids = [writer.add_topic(f"/t{i}", "std_msgs/msg/Float64MultiArray", msgdef, rihs01) for i in range(12)]
        data = bytes(100)
        start = time.perf_counter()
        for k in range(n):
            writer.write(ids[k % 12], k, data)
        elapsed = time.perf_counter() - start
        writer.close()
        return elapsed / n * 1e6
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_recorder() -> dict:
    _env()
    from hammer_msgs_py.contract import cell_topics
    topics = len(cell_topics())
    cell_250, cell_1k = topics * 250.0, topics * 1000.0
    burst = _in_process("burst", 250.0, 8.0)
    lossless = burst["recorded"] == burst["published"] == burst["read"]
    paced_250 = _in_process("paced", 250.0, 3.0)
    paced_1k = _in_process("paced", 1000.0, 3.0)
    xp_250 = _cross_process(250.0)
    xp_1k = _cross_process(1000.0)
    from hammer_sensors.bag.crash_check import sigkill_loss
    crash = sigkill_loss(3.0, 1000.0)
    return {
        "recorder_throughput_ratio": round(burst["rate"] / cell_250, 3) if lossless else 0.0,
        "recorder_throughput_ratio_1khz": round(burst["rate"] / cell_1k, 3) if lossless else 0.0,
        "recorder_throughput_msgs_per_s": round(burst["rate"], 1),
        "recorder_cell_rate_msgs_per_s": cell_250,
        "recorder_cell_rate_1khz_msgs_per_s": cell_1k,
        "recorder_lost_paced_250hz": paced_250["published"] - paced_250["recorded"],
        "recorder_lost_paced_1khz": paced_1k["published"] - paced_1k["recorded"],
        "recorder_cross_process_lost_250hz": xp_250["published"] - xp_250["recorded"],
        "recorder_cross_process_lost_1khz": xp_1k["published"] - xp_1k["recorded"],
        # What the recorder itself reported dropped (never silent: equal to the loss above
        # on topics with one publisher; /diagnostics has several and is not counted).
        "recorder_reported_dropped_paced_1khz": paced_1k["reported_dropped"],
        "recorder_cross_process_reported_dropped_1khz": xp_1k["reported_dropped"],
        # Wall time the 3 s schedule took (1.0: real time; more: the process was starved).
        "recorder_paced_1khz_wall_over_schedule": round(paced_1k["seconds"] / 3.0, 3),
        "recorder_cross_process_1khz_wall_over_schedule": round(xp_1k["seconds"] / 3.0, 3),
        # record killed with SIGKILL at 1 kHz (crash_check.sigkill_loss): what the bag lost.
        "recorder_sigkill_lost_s_1khz": crash["lost_s"] if not crash["error"] else -1.0,
        "recorder_sigkill_readable_by": len(crash["readable_by"]),
        "recorder_write_us_per_msg": round(_write_cost(), 2),
        # Other work on the machine starves a separate recorder process (the figures
        # above that involve DDS between processes depend on it).
        "recorder_bench_load_avg_1min": round(os.getloadavg()[0], 2),
    }


if __name__ == "__main__":
    import json
    print(json.dumps(bench_recorder(), indent=2))
