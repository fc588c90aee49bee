"""SCHED_FIFO for every thread of a control-path process, the middleware's included.

The middleware's threads (Fast DDS's receive and event threads, made at rclpy init) carry
each state into the controller; at normal priority they waited behind a `ros2` command
starting up beside the cell, and the watchdog tripped (docs/ARCHITECTURE.md, "Realtime
scheduling").  Checked in child processes, so that pytest itself keeps its policy.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hammer_msgs_py import runtime
from test_msgs_runtime import TELL_WHEN_SPINNING


def fifo_permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        return False
    return True


# Prints one line per thread of the process: "<main|other> <policy> <priority> <name>".
REPORT = (
    "def report_threads(main_tid):\n"
    "    for tid in runtime.process_thread_ids():\n"
    "        policy = 'fifo' if os.sched_getscheduler(tid) == os.SCHED_FIFO else 'other'\n"
    "        kind = 'main' if tid == main_tid else 'other'\n"
    "        name = open(f'/proc/self/task/{tid}/comm').read().split()[0]\n"
    "        print(kind, policy, os.sched_getparam(tid).sched_priority, name, flush=True)\n")


def run_child(code: str, **environ: str) -> list[tuple[str, str, int, str]]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), **environ)
    env.pop(runtime.RT_PRIORITY_ENV, None)
    if runtime.RT_THREADS_ENV not in environ:
        env.pop(runtime.RT_THREADS_ENV, None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    rows = [line.split() for line in out.stdout.splitlines() if line.startswith(("main ", "other "))]
    assert rows, out.stderr[-2000:]
    return [(kind, policy, int(priority), name) for kind, policy, priority, name in rows]


def test_every_thread_of_the_process_is_put_under_fifo_below_the_caller():
    code = ("import os, threading\n"
            "from hammer_msgs_py import runtime\n" + REPORT +
            "ready, done = threading.Event(), threading.Event()\n"
            "def wait():\n"
            "    ready.set()\n"
            "    done.wait(60.0)\n"
            "threading.Thread(target=wait, daemon=True).start()\n"
            "ready.wait(60.0)\n"
            "assert not runtime.apply_realtime_priority_to_process(0)   # 0: nothing changes\n"
            "print('taken', runtime.apply_realtime_priority_to_process(30), flush=True)\n"
            "later = threading.Thread(target=lambda: done.wait(60.0), daemon=True)\n"
            "later.start()   # started by the caller: inherits its priority\n"
            "report_threads(threading.get_native_id())\n"
            "done.set()\n")
    rows = [row[:3] for row in run_child(code)]
    if fifo_permitted():
        assert sorted(rows) == [("main", "fifo", 30), ("other", "fifo", 29), ("other", "fifo", 30)]
    else:
        assert {policy for _, policy, _ in rows} == {"other"}


def test_only_the_main_thread_is_put_under_fifo_when_asked():
    """HAMMER_RT_THREADS=main: the main thread alone, as before issue 29."""
    code = ("import os, threading\n"
            "from hammer_msgs_py import runtime\n" + REPORT +
            "done = threading.Event()\n"
            "threading.Thread(target=lambda: done.wait(60.0), daemon=True).start()\n"
            "runtime.enter_realtime(30)\n"
            "report_threads(threading.get_native_id())\n"
            "done.set()\n")
    rows = sorted(row[:3] for row in run_child(code, **{runtime.RT_THREADS_ENV: "main"}))
    assert rows == ([("main", "fifo", 30), ("other", "other", 0)] if fifo_permitted()
                    else [("main", "other", 0), ("other", "other", 0)])


@pytest.mark.parametrize("text,expected", [("", "all"), (" all ", "all"), ("main", "main")])
def test_realtime_threads_setting(monkeypatch, text, expected):
    monkeypatch.setenv(runtime.RT_THREADS_ENV, text)
    assert runtime.realtime_threads_setting() == expected


def test_a_bad_realtime_threads_setting_refuses_to_start_a_node(monkeypatch, capsys):
    from hammer_control.controller.controller_node import main

    monkeypatch.setenv(runtime.RT_THREADS_ENV, "middleware")
    with pytest.raises(ValueError, match="expected one of all, main"):
        runtime.realtime_priority_setting()
    assert main(["--ros-args"]) == 2
    assert "HAMMER_RT_THREADS='middleware'" in capsys.readouterr().err


def test_a_control_path_node_runs_all_its_threads_under_fifo_where_permitted():
    """The controller as started by `ros2 run`: once it spins, its main thread is at
    CONTROL_PATH_RT_PRIORITY, the middleware's threads (Fast DDS's are named dds.*) just
    below, and every thread under SCHED_FIFO (the executor's, started by the main thread
    once it spins, at the main thread's priority)."""
    # The report waits for the node to start spinning (run_node sets the policy just
    # before), however long a loaded machine takes to get there: no fixed sleep to race.
    code = ("import os, sys, threading\n"
            "from hammer_msgs_py import runtime\n" + REPORT + TELL_WHEN_SPINNING +
            "def report():\n"
            "    spinning.wait(100.0)\n"
            "    report_threads(threading.main_thread().native_id)\n"
            "    os.kill(os.getpid(), 2)\n"
            "threading.Thread(target=report, daemon=True).start()\n"
            "from hammer_control.controller.controller_node import main\n"
            "sys.exit(main(['--ros-args']))\n")
    rows = run_child(code)
    main_rows = [row[:3] for row in rows if row[0] == "main"]
    middleware = {row[1:3] for row in rows if row[3].startswith("dds.")}
    assert sum(row[3].startswith("dds.") for row in rows) >= 5, rows   # there to be checked
    priority = runtime.CONTROL_PATH_RT_PRIORITY
    if fifo_permitted():
        assert main_rows == [("main", "fifo", priority)]
        assert middleware == {("fifo", priority - runtime.MIDDLEWARE_RT_PRIORITY_BELOW_MAIN)}
        assert {policy for _, policy, _, _ in rows} == {"fifo"}, rows
    else:
        assert main_rows == [("main", "other", 0)]
        assert {policy for _, policy, _, _ in rows} == {"other"}
