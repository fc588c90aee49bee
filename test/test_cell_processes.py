"""The loop closes across processes: plant_sim, sensor_driver and controller each in their own
process over DDS (realtime mode), armed and commanded from this test's node."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from conftest import spin_until
from hammer_msgs_py import Services, Topics
from hammer_msgs_py.adapters import HammerState, ReferenceTrajectory
from hammer_msgs_py.qos import REFERENCE_QOS, SAMPLE_QOS

ROOT = Path(__file__).resolve().parents[1]
SRC_PATH = os.pathsep.join(str(ROOT / "src" / p) for p in
                           ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control"))
NODES = (
    ("hammer_plant.plant_node", ["-p", "mode:=realtime", "-p", "initial_ram_height_m:=0.6",
                                 "-p", "initial_servo_position_m:=0.0",
                                 "-p", "initial_workpiece_height_m:=0.0"]),
    ("hammer_sensors.driver_node", []),
    # A loaded 2-core test machine has scheduling gaps of tens of ms; the watchdog default
    # (a few samples) is for the real cell.
    ("hammer_control.controller_node", ["-p", "mode:=pid", "-p", "state_timeout_s:=0.25"]),
)
TARGET_M = 0.45


@pytest.fixture
def node_processes(tmp_path):
    env = dict(os.environ, PYTHONPATH=SRC_PATH + os.pathsep + os.environ.get("PYTHONPATH", ""))
    procs = []
    try:
        for module, args in NODES:
            log = open(tmp_path / f"{module}.log", "w")
            procs.append(subprocess.Popen([sys.executable, "-m", module, "--ros-args", *args],
                                          env=env, stdout=log, stderr=subprocess.STDOUT))
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in tmp_path.glob("*.log"):
            print(f.name, f.read_text()[-2000:])


@pytest.mark.slow
def test_loop_closes_across_processes(ros_context, executor, node_processes):
    node = rclpy.create_node("cross_process_test", context=ros_context)
    executor.add_node(node)
    truth: list[HammerState] = []
    node.create_subscription(JointState, Topics.PLANT_TRUTH,
                             lambda m: truth.append(HammerState.from_msg(m)), SAMPLE_QOS)
    ref_pub = node.create_publisher(JointTrajectory, Topics.REFERENCE, REFERENCE_QOS)
    arm = node.create_client(SetBool, Services.ARM)
    assert spin_until(executor, arm.service_is_ready, 60.0), "controller process did not come up"
    assert spin_until(executor, lambda: len(truth) > 50, 60.0), "no truth from plant_sim process"
    # Armed only with fresh state: the driver must be publishing by now.
    deadline = time.monotonic() + 30.0
    armed = False
    while not armed and time.monotonic() < deadline:
        future = arm.call_async(SetBool.Request(data=True))
        assert spin_until(executor, future.done, 10.0)
        armed = future.result().success
        if not armed:
            spin_until(executor, lambda: False, 0.5)
    assert armed, future.result().message
    ref_pub.publish(ReferenceTrajectory(0.0, (0.5, 2.0), (TARGET_M, TARGET_M)).to_msg())
    start = len(truth)

    def settled() -> bool:
        recent = truth[-100:]
        return len(truth) > start + 100 and all(abs(s.ram_position_m - TARGET_M) < 0.01 for s in recent)

    # The ram travels 0.15 m at the controller's limited spool opening, then holds.
    assert spin_until(executor, settled, 30.0), (truth[start].ram_position_m, truth[-1].ram_position_m)
    for p in node_processes:
        assert p.poll() is None, "a node process died"
