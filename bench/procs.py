"""Ending the benchmark's child processes, whatever state they are in."""
from __future__ import annotations

import subprocess


def stop_all(procs: list[subprocess.Popen], timeout_s: float = 15.0) -> None:
    """SIGTERM every process still running, wait up to ``timeout_s`` each, then SIGKILL."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
