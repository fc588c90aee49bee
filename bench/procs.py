"""Ending the benchmark's child processes, whatever state they are in."""
from __future__ import annotations

import subprocess

from hammer_msgs_py.runtime import stop_processes


def stop_all(procs: list[subprocess.Popen], timeout_s: float = 15.0) -> None:
    """SIGTERM every process still running, wait up to ``timeout_s`` each, then SIGKILL."""
    stop_processes(procs, timeout_s)
