"""The installed ``cellctl`` ends quietly when its output pipe is closed (``cellctl status | head``)."""
from __future__ import annotations

import os
import subprocess

import pytest

from installed import executable_path, install_env

EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports a writer whose reader has gone


def run_into_closed_pipe(args: list[str], unbuffered: bool) -> tuple[int, str]:
    """Run cellctl with stdout a pipe whose reading end is closed before it starts, so every
    line it prints meets a closed pipe (no race with the reader); (exit code, stderr).
    ``unbuffered``: PYTHONUNBUFFERED set, where the print itself fails rather than the flush."""
    cellctl = executable_path("hammer_control", "cellctl")  # as `ros2 run` finds it
    env = install_env()
    env.pop("PYTHONUNBUFFERED", None)
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    read_fd, write_fd = os.pipe()
    os.close(read_fd)
    try:
        proc = subprocess.Popen([cellctl, *args], env=env, stdout=write_fd,
                                stderr=subprocess.PIPE, text=True)
    finally:
        os.close(write_fd)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def assert_quiet(err: str) -> None:
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert "Exception ignored" not in err, err


@pytest.mark.slow
@pytest.mark.parametrize("args, unbuffered", [
    (["status", "--timeout-s", "1"], False),  # no cell: prints its failure line after the wait
    (["status", "--timeout-s", "1"], True),
    (["strike", "--timeout-s", "1"], False),  # a Trigger service, not available
    (["arm", "--timeout-s", "1"], False),     # a SetBool service, not available
])
def test_closed_pipe_ends_quietly(args, unbuffered):
    code, err = run_into_closed_pipe(args, unbuffered)
    # 141 shows the output was written, into the closed pipe, and the end was handled.
    assert code == EXIT_BROKEN_PIPE, err
    assert_quiet(err)


@pytest.mark.slow
@pytest.mark.parametrize("unbuffered", [False, True])
def test_help_into_a_closed_pipe_ends_quietly(unbuffered):
    code, err = run_into_closed_pipe(["--help"], unbuffered)
    # argparse drops a failed write of the help itself (0); buffered, the flush fails (141).
    assert code in (0, EXIT_BROKEN_PIPE), err
    assert_quiet(err)
