"""The node runtime's pieces that need no graph: sample time, CPU affinity, GC pause."""
from __future__ import annotations

import gc
import os
import subprocess
import sys

import pytest

from hammer_msgs_py import runtime
from hammer_msgs_py.errors import ContractError


def simulated_clock(now_s: float):
    """A real rclpy ROS-time clock on simulated time, as use_sim_time makes it, at ``now_s``."""
    from rclpy.clock import Clock, ClockType
    from rclpy.time import Time

    clock = Clock(clock_type=ClockType.ROS_TIME)
    clock._set_ros_time_is_active(True)
    clock.set_ros_time_override(Time(nanoseconds=int(round(now_s * 1e9)), clock_type=ClockType.ROS_TIME))
    return clock


def test_sample_time_on_simulated_time_is_the_later_of_clock_and_stamp():
    clock = simulated_clock(10.0)
    assert runtime.sample_now_s(clock, 10.036) == pytest.approx(10.036)   # clock lags: stamp
    assert runtime.sample_now_s(clock, 9.9) == pytest.approx(10.0)        # old sample: clock
    assert runtime.sample_now_s(clock) == pytest.approx(10.0)


def test_a_stamp_far_ahead_of_the_simulated_clock_is_not_the_time():
    # One wrongly stamped sample must not hold the watchdogs off until its time comes.
    clock = simulated_clock(10.0)
    assert runtime.sample_now_s(clock, 10.0 + runtime.MAX_STAMP_LEAD_S) == pytest.approx(10.5)
    assert runtime.sample_now_s(clock, 1000.0) == pytest.approx(10.0)


def test_sample_time_on_wall_time_ignores_stamps():
    # Another machine's clock ahead of ours must not move our watchdogs.
    import time

    from rclpy.clock import Clock, ClockType

    clock = Clock(clock_type=ClockType.ROS_TIME)   # not on simulated time: the system clock
    before = time.time()
    now_s = runtime.sample_now_s(clock, before + 0.1)
    assert before - 1e-3 <= now_s <= time.time() + 1e-3


def test_cpu_list_parsed_and_checked():
    cpu = min(os.sched_getaffinity(0))
    assert runtime.parse_cpu_list(f"{cpu}") == {cpu}
    assert runtime.parse_cpu_list(f"{cpu},{cpu}") == {cpu}
    with pytest.raises(ValueError, match="HAMMER_CPU_AFFINITY.*CPU numbers"):
        runtime.parse_cpu_list("one")
    with pytest.raises(ValueError, match="must be among"):
        runtime.parse_cpu_list("4095")
    with pytest.raises(ValueError, match="must be among"):
        runtime.parse_cpu_list(",")


def test_cpu_affinity_applies_to_the_process():
    cpu = max(os.sched_getaffinity(0))
    code = ("import os; from hammer_msgs_py.runtime import apply_cpu_affinity; "
            f"print(sorted(apply_cpu_affinity('{cpu}')), sorted(os.sched_getaffinity(0)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert out.stdout.split() == [f"[{cpu}]", f"[{cpu}]"]
    assert runtime.apply_cpu_affinity("") is None


def test_bad_affinity_refuses_to_start_a_node(monkeypatch, capsys):
    from hammer_control.controller.controller_node import main

    monkeypatch.setenv(runtime.CPU_AFFINITY_ENV, "seven")
    assert main(["--ros-args"]) == 2
    assert "HAMMER_CPU_AFFINITY='seven'" in capsys.readouterr().err


def test_a_params_file_rcl_cannot_parse_is_refused_with_its_reason(tmp_path):
    # Found by the fuzzer: a truncated --params-file escaped rclpy.init as an RCLError.
    import rclpy

    bad = tmp_path / "truncated.yaml"
    bad.write_text("controller:\n  ros__parameters:\n    kp: [1, \n")
    context = rclpy.Context()
    try:
        with pytest.raises(ContractError, match="Couldn't parse params file") as refused:
            runtime.init_context(["controller", "--ros-args", "--params-file", str(bad)], context=context)
        assert refused.value.field == "--ros-args"
        assert refused.value.value == f"--ros-args --params-file {bad}"
    finally:
        rclpy.try_shutdown(context=context)


def test_a_node_given_a_params_file_rcl_cannot_parse_exits_2_with_one_line(tmp_path, capsys):
    from hammer_control.controller.controller_node import main

    bad = tmp_path / "truncated.yaml"
    bad.write_text("controller:\n  ros__parameters:\n    kp: [1, \n")
    with pytest.raises(SystemExit) as exited:
        main(["controller", "--ros-args", "--params-file", str(bad)])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("controller: error: refused arguments: --ros-args='--ros-args --params-file ")
    assert "Couldn't parse params file" in err


@pytest.mark.parametrize("text,default,expected", [
    ("", 0, 0), ("", 50, 50), (" ", 50, 50), ("0", 50, 0), ("70", 0, 70), ("99", 0, 99)])
def test_realtime_priority_setting(monkeypatch, text, default, expected):
    monkeypatch.setenv(runtime.RT_PRIORITY_ENV, text)
    assert runtime.realtime_priority_setting(default) == expected


@pytest.mark.parametrize("text", ["high", "-1", "100", "5.5"])
def test_bad_realtime_priority_refuses_to_start_a_node(monkeypatch, capsys, text):
    from hammer_control.controller.controller_node import main

    monkeypatch.setenv(runtime.RT_PRIORITY_ENV, text)
    with pytest.raises(ValueError, match="whole number 0-99"):
        runtime.realtime_priority_setting()
    assert main(["--ros-args"]) == 2
    assert f"HAMMER_RT_PRIORITY={text!r}" in capsys.readouterr().err


# For a child process's code (after ``from hammer_msgs_py import runtime``): ``spinning`` is
# set once run_node starts to spin, just after it has set the scheduling policy.
TELL_WHEN_SPINNING = ("spinning = threading.Event()\n"
                      "spin = runtime.spin_until_shutdown\n"
                      "def spin_and_tell(*args, **kwargs):\n"
                      "    spinning.set()\n"
                      "    return spin(*args, **kwargs)\n"
                      "runtime.spin_until_shutdown = spin_and_tell\n")


def test_control_path_nodes_take_sched_fifo_by_default_where_permitted(tmp_path):
    """As ros2_control's controller manager: the controller asks for SCHED_FIFO 50 unless
    $HAMMER_RT_PRIORITY says otherwise; the planner (off the control path) never does."""
    permitted = True
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        permitted = False
    # The report waits for the node to start spinning (run_node sets the policy just before),
    # however long a loaded machine takes to get there: no fixed sleep to race.
    code = ("import os, sys, threading\n"
            "from hammer_msgs_py import runtime\n" + TELL_WHEN_SPINNING +
            "def report():\n"
            "    spinning.wait(50.0)\n"
            "    main_thread = threading.main_thread().native_id  # the policy is per thread\n"
            "    print(os.sched_getscheduler(main_thread) == os.SCHED_FIFO, flush=True)\n"
            "    os.kill(os.getpid(), 2)\n"
            "threading.Thread(target=report, daemon=True).start()\n"
            "from hammer_control.{module} import main\n"
            "sys.exit(main(['--ros-args']))\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    env.pop(runtime.RT_PRIORITY_ENV, None)
    results = {}
    for module in ("controller.controller_node", "planner.planner_node"):
        out = subprocess.run([sys.executable, "-c", code.format(module=module)], env=env,
                             capture_output=True, text=True, timeout=60)
        results[module] = out.stdout.split()[-1] if out.stdout.split() else out.stderr[-500:]
    assert results == {"controller.controller_node": str(permitted), "planner.planner_node": "False"}


def test_garbage_collector_paused_inside_and_restored_after():
    assert gc.isenabled()
    with runtime.paused_garbage_collector():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(RuntimeError):
        with runtime.paused_garbage_collector():
            raise RuntimeError("the run failed")
    assert gc.isenabled()


NODE_WITH_A_LONG_CALLBACK = r"""
import sys, time
from pathlib import Path
from rclpy.node import Node
from hammer_msgs_py.runtime import run_node

marks = Path(sys.argv[1])

class Busy(Node):
    def __init__(self):
        super().__init__("busy_callback")
        self.create_timer(0.05, self.work)

    def work(self):
        marks.write_text("started")
        end = time.monotonic() + 0.5
        while time.monotonic() < end:   # Python code running when the signal lands
            pass
        marks.write_text("finished")

    def close(self):
        marks.write_text(marks.read_text() + " closed")

sys.exit(run_node(lambda args: Busy(), prog="busy", description="test node", argv=["--ros-args"]))
"""


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_signal_ends_the_node_between_callbacks_never_inside_one(tmp_path, signame):
    import signal
    import time

    marks = tmp_path / "marks"
    marks.write_text("")
    proc = subprocess.Popen([sys.executable, "-c", NODE_WITH_A_LONG_CALLBACK, str(marks)],
                            env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    try:
        deadline = time.monotonic() + 30
        while marks.read_text() != "started" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert marks.read_text() == "started"
        proc.send_signal(getattr(signal, signame))  # lands inside the callback
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    # The callback ran to its end, then the node was closed.
    assert marks.read_text() == "finished closed"


NODE_STUCK_IN_CLOSE = r"""
import sys, time
from pathlib import Path
from rclpy.node import Node
from hammer_msgs_py.runtime import run_node

marks = Path(sys.argv[1])

class Stuck(Node):
    def __init__(self):
        super().__init__("stuck_in_close")
        marks.write_text("running")

    def close(self):
        marks.write_text("closing")
        time.sleep(60)

sys.exit(run_node(lambda args: Stuck(), prog="stuck", description="test node", argv=["--ros-args"]))
"""


def test_a_second_signal_ends_a_node_stuck_on_its_way_out(tmp_path):
    import signal
    import time

    marks = tmp_path / "marks"
    marks.write_text("")
    proc = subprocess.Popen([sys.executable, "-c", NODE_STUCK_IN_CLOSE, str(marks)],
                            env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    try:
        for expected in ("running", "closing"):
            deadline = time.monotonic() + 30
            while marks.read_text() != expected and time.monotonic() < deadline:
                time.sleep(0.01)
            assert marks.read_text() == expected
            if expected == "running":
                proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == -signal.SIGINT
    finally:
        if proc.poll() is None:
            proc.kill()


def test_claimed_domains_are_never_shared_on_one_machine():
    """The test suite and the fault campaign each claim a domain; a claimed one is skipped
    (this run holds its own already), and the claim raises when the range is used up."""
    import os

    from hammer_msgs_py.runtime import claim_free_domain

    held = int(os.environ["HAMMER_TEST_DOMAIN"])
    first = claim_free_domain()
    second = claim_free_domain()
    assert len({held, first, second}) == 3
    with pytest.raises(RuntimeError, match="no free ROS domain"):
        claim_free_domain(range(first, first + 1))
