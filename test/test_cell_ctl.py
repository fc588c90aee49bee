"""cellctl drives a running cell's services from a terminal."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from hammer_control.controller_node import ControllerNode

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    str(ROOT / "src" / p) for p in ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")))


def _run_while_spinning(executor, args, timeout_s=60.0):
    proc = subprocess.Popen([sys.executable, "-m", "hammer_control.cell.ctl", *args], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    out, err = proc.communicate(timeout=10)
    return proc.returncode, out, err


def test_cellctl_calls_the_controller_services(ros_context, executor):
    executor.add_node(ControllerNode(context=ros_context))
    code, out, _ = _run_while_spinning(executor, ["disarm"])
    assert code == 0 and "disarm: ok" in out
    # Arming without fresh state is refused by the controller, and cellctl says so.
    code, out, _ = _run_while_spinning(executor, ["arm"])
    assert code == 1 and out.startswith("arm: failed") and len(out.strip()) > len("arm: failed")


def test_cellctl_without_a_cell_fails_clearly():
    result = subprocess.run([sys.executable, "-m", "hammer_control.cell.ctl", "strike", "--timeout-s", "1"],
                            env=ENV, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and "not available" in result.stdout
    assert "Traceback" not in result.stderr
