"""The workspace's installed executables, started as `ros2 run PACKAGE EXECUTABLE` would.

Resolved through the ament index in ``install/`` (where `ros2 run` looks), with the
environment `. install/setup.sh` gives; each child's output goes to a log file that is
printed when the test ends, so a failure shows what the nodes said.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
PACKAGES = ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")


def install_env() -> dict[str, str]:
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(str(INSTALL / n) for n in PACKAGES)
    env["PYTHONPATH"] = os.pathsep.join(
        str(p) for n in PACKAGES for p in (INSTALL / n / "lib").glob("python3*/site-packages"))
    return env


def executable_path(package: str, executable: str) -> str:
    """Where `ros2 run PACKAGE EXECUTABLE` finds it: <prefix>/lib/<package>/<executable>."""
    code = ("import os; from ament_index_python.packages import get_package_prefix;"
            f"print(os.path.join(get_package_prefix('{package}'), 'lib', '{package}', '{executable}'))")
    return subprocess.run([sys.executable, "-c", code], env=install_env(), capture_output=True,
                          text=True, check=True).stdout.strip()


class Processes:
    """Children started by :meth:`ros2_run`, all stopped (SIGINT, then SIGKILL) by :meth:`stop`."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def ros2_run(self, package: str, executable: str, *args: str, wrap=None,
                 env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start it; ``wrap(argv)`` prefixes the command (a network namespace), ``env``
        adds to the environment."""
        return self.start(executable, [executable_path(package, executable), *args], wrap, env)

    def start(self, name: str, argv, wrap=None, env: dict[str, str] | None = None) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}-{len(self.procs)}.log", "w")
        argv = list(argv) if wrap is None else wrap(list(argv))
        proc = subprocess.Popen(argv, env=dict(install_env(), **(env or {})),
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.procs.append((name, proc))
        return proc

    def dead(self) -> list[str]:
        return [name for name, proc in self.procs if proc.poll() is not None]

    def stop(self) -> None:
        import signal

        from hammer_msgs_py.runtime import stop_processes

        stop_processes([proc for _, proc in self.procs], timeout_s=15.0, sig=signal.SIGINT)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(self.log_dir.glob("*.log")))
