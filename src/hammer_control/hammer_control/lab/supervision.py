"""What ``cell --realtime`` knows about its processes (plain Python, no rclpy): when the cell
is ready, and how a process that ends is restarted.

**Ready means ready.**  Each node of the cell says on /diagnostics what it has; the cell is
ready once every one has what it needs: the controller a fresh state (``state_fresh``), the
planner a state and the controller's status, the page serving with the controller's status,
the records node reporting (it rides out an unreachable database itself, and says so).  A report counts only if it came after the
process was (re)started and is at most ``STALE_REPORT_S`` old.

**Supervision.**  A process off the control path (planner, page, records) that ends is
started again after a backoff (``RESTART_BACKOFF_S`` doubling to ``RESTART_BACKOFF_MAX_S``,
back to the first after ``STABLE_RUN_S`` up), counted and reported; one that refused its
arguments (exit 2), or whose name another node already has at its first start (exit 3: a
second cell's?), is not restarted: that needs a person.  The control stack is this process
and is never restarted by it (realtime.py).

A killed node stays on the graphs of the processes that knew it until its DDS participant's
lease runs out (docs/RELIABILITY.md); a process started since cannot discover it, so its
successor's start-up check for its name passes.  Should it still find the name taken (exit 3)
after a predecessor of its own had been on the graph, that is taken for the dead one and
retried after the backoff; at a child's first start it is another node's, and not restarted.

Every child starts through :func:`child_command`: it takes the normal scheduling policy and
every CPU the cell had before it took SCHED_FIFO and its own core (a restart is forked from
the realtime process), and it ends with the cell (``PR_SET_PDEATHSIG``), so that a cell
killed outright leaves no planner or page behind holding their names.
"""
from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Sequence

from hammer_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticReport
from hammer_msgs_py.runtime import CPU_AFFINITY_ENV, RT_PRIORITY_ENV

RESTART_BACKOFF_S = 1.0
RESTART_BACKOFF_MAX_S = 30.0
STABLE_RUN_S = 60.0       # up this long: the next restart waits the first backoff again
STALE_REPORT_S = 5.0      # five diagnostics periods (seen: a planner over 3 s between two reports, load average 20)
REFUSED_ARGUMENTS = 2     # run_node's exit codes (hammer_msgs_py.runtime)
NAME_TAKEN = 3

# (values, level, message) of a node's newest report -> None once it has what it needs, else what it waits for.
Judge = Callable[[Mapping[str, str], int, str], "str | None"]


def reporting(values: Mapping[str, str], level: int, message: str) -> str | None:
    """Ready once it reports at all (plant_sim, sensor_driver)."""
    return None


def controller_waiting_for(values: Mapping[str, str], level: int, message: str) -> str | None:
    return None if values.get("state_fresh") == "yes" else "no fresh state yet"


def planner_waiting_for(values: Mapping[str, str], level: int, message: str) -> str | None:
    controller = values.get("controller", "")
    if _count(values, "states") == 0:
        return "no state yet"
    if _count(values, "statuses") == 0 or controller.startswith("no controller status"):
        return "no controller status yet"
    if "not answering" in controller:
        return controller
    return None


def hmi_waiting_for(values: Mapping[str, str], level: int, message: str) -> str | None:
    return None if message.startswith("serving") else message


def _count(values: Mapping[str, str], key: str) -> int:
    try:
        return int(values.get(key, "0"))
    except ValueError:
        return 0


@dataclass(frozen=True)
class Child:
    """A node the cell runs in a process of its own, off the control path."""

    name: str      # its node's name: its /diagnostics report's too
    module: str    # whose main() runs it
    waiting_for: Judge


CHILD_CODE = """\
import ctypes, os, signal, sys
ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: this process ends with the cell
if os.getppid() != {cell_pid}:
    sys.exit(0)  # the cell ended before the line above
os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
os.sched_setaffinity(0, {cpus!r})
from {module} import main
sys.exit(main())
"""


def child_command(child: Child, ros_args: Sequence[str], cpus: Iterable[int]) -> list[str]:
    """The command line of ``child`` (its main, with the cell's ROS arguments)."""
    code = CHILD_CODE.format(cell_pid=os.getpid(), cpus=sorted(cpus), module=child.module)
    return [sys.executable, "-c", code, *ros_args]


def child_env() -> dict[str, str]:
    """The cell's environment without the realtime settings meant for its own process."""
    return {k: v for k, v in os.environ.items() if k not in (RT_PRIORITY_ENV, CPU_AFFINITY_ENV)}


def exit_text(code: int) -> str:
    return f"killed by signal {-code}" if code < 0 else f"exit {code}"


@dataclass
class ChildProcess:
    """One child's process and its history: when it started, whether it reported since, how
    often it was restarted, and what happens next."""

    child: Child
    proc: subprocess.Popen[bytes] | None = None
    started_s: float = 0.0
    reported: bool = False          # the running process has reported on /diagnostics
    starts: int = 0
    restarts: int = 0
    backoff_s: float = RESTART_BACKOFF_S
    restart_at_s: float | None = None
    given_up: str | None = None     # why it is not restarted
    ghost: bool = False             # its predecessor may still hold its name on the graph
    last_exit: str = ""

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid


@dataclass
class Event:
    """What the supervisor did or saw, for the cell's log: level and text."""

    level: int
    text: str


@dataclass
class Supervisor:
    """Readiness and restarts of the cell's processes (module doc); ``start(command, env)``
    starts a process (subprocess.Popen in the cell, a stand-in in tests)."""

    children: Sequence[Child]
    in_process: Mapping[str, Judge]      # the control path's nodes in the cell's own process
    ros_args: Sequence[str]
    cpus: Iterable[int]
    start: Callable[[list[str], dict[str, str]], subprocess.Popen[bytes]] = (
        lambda command, env: subprocess.Popen(command, env=env))
    processes: list[ChildProcess] = field(init=False)
    statuses: dict[str, tuple[float, int, str, dict[str, str]]] = field(default_factory=dict)
    ready: bool = False
    ready_after_s: float | None = None
    waiting: dict[str, str] = field(default_factory=dict)   # what each node still waits for
    started_s: float = 0.0
    stopped: str | None = None    # the control stack's end, when it ended

    def __post_init__(self) -> None:
        self.processes = [ChildProcess(c) for c in self.children]
        self.cpus = sorted(self.cpus)

    # ------------------------------------------------------------------ processes
    def start_all(self, now_s: float) -> None:
        self.started_s = now_s
        for p in self.processes:
            self._start(p, now_s)

    def _start(self, p: ChildProcess, now_s: float) -> None:
        p.proc = self.start(child_command(p.child, self.ros_args, self.cpus), child_env())
        p.started_s, p.reported, p.restart_at_s = now_s, False, None
        p.starts += 1

    def on_report(self, name: str, level: int, message: str, values: dict[str, str], now_s: float) -> None:
        """A node's report on /diagnostics (by its report's name: the node's)."""
        self.statuses[name] = (now_s, level, message, values)
        for p in self.processes:
            if p.child.name == name and p.proc is not None:
                p.reported = True

    def supervise(self, now_s: float) -> list[Event]:
        """Look at every process (ended? due to start again?) and at readiness; what changed."""
        events: list[Event] = []
        for p in self.processes:
            if p.proc is not None and p.proc.poll() is not None:
                events.append(self._ended(p, now_s))
            if p.proc is None and p.restart_at_s is not None and now_s >= p.restart_at_s:
                p.restarts += 1
                self._start(p, now_s)
                events.append(Event(WARN, f"{p.child.name} restarted (restart {p.restarts}, process {p.pid})"))
        events.extend(self._judge(now_s))
        return events

    def _ended(self, p: ChildProcess, now_s: float) -> Event:
        assert p.proc is not None
        code = int(p.proc.returncode)
        had_reported, ran_s = p.reported, now_s - p.started_s
        p.proc, p.last_exit = None, exit_text(code)
        name = p.child.name
        if code == REFUSED_ARGUMENTS:
            p.given_up = f"refused its arguments ({p.last_exit}): not restarted; see its log"
        elif code == NAME_TAKEN and not p.ghost:
            p.given_up = (f"a node named {name} is already on the graph ({p.last_exit}: another cell's?): "
                          "not restarted; stop that one, then restart the cell")
        if p.given_up is not None:
            return Event(ERROR, f"{name} process ended: {p.given_up}")
        # Once one of its processes was on the graph, a successor may find the name still held
        # (until a killed one's lease runs out): from then on exit 3 is that, retried.
        p.ghost = p.ghost or had_reported
        if ran_s >= STABLE_RUN_S:
            p.backoff_s = RESTART_BACKOFF_S
        p.restart_at_s = now_s + p.backoff_s
        event = Event(WARN, f"{name} process ended ({p.last_exit}) after {ran_s:.1f} s; the control loop "
                            f"keeps running; restarting it in {p.backoff_s:g} s")
        p.backoff_s = min(2.0 * p.backoff_s, RESTART_BACKOFF_MAX_S)
        return event

    # ------------------------------------------------------------------ readiness
    def waiting_for(self, name: str, judge: Judge, since_s: float, now_s: float) -> str | None:
        status = self.statuses.get(name)
        if status is None or status[0] < since_s:
            return "not reporting yet"
        arrived_s, level, message, values = status
        if now_s - arrived_s > STALE_REPORT_S:
            return f"not reporting for {now_s - arrived_s:.0f} s"
        return judge(values, level, message)

    def _judge(self, now_s: float) -> list[Event]:
        waiting = {}
        for name, judge in self.in_process.items():
            reason = self.waiting_for(name, judge, self.started_s, now_s)
            if reason is not None:
                waiting[name] = reason
        for p in self.processes:
            if p.given_up is not None:
                waiting[p.child.name] = p.given_up
            elif p.proc is None:
                waiting[p.child.name] = f"not running ({p.last_exit}), restarting"
            else:
                reason = self.waiting_for(p.child.name, p.child.waiting_for, p.started_s, now_s)
                if reason is not None:
                    waiting[p.child.name] = reason
        self.waiting = waiting
        if not waiting and not self.ready:
            self.ready = True
            first = self.ready_after_s is None
            if first:
                self.ready_after_s = now_s - self.started_s
            names = ", ".join([*self.in_process, *(p.child.name for p in self.processes)])
            text = f"every node has what it needs ({names})"
            return [Event(OK, f"ready: {text}, {self.ready_after_s:.1f} s after start-up" if first
                          else f"ready again: {text}")]
        if waiting and self.ready:
            self.ready = False
            return [Event(WARN, f"not ready: {self.waiting_text()}")]
        return []

    def waiting_text(self) -> str:
        return "; ".join(f"{name}: {reason}" for name, reason in self.waiting.items())

    # ------------------------------------------------------------------ report
    def fill(self, report: DiagnosticReport) -> DiagnosticReport:
        """The cell's own /diagnostics report."""
        given_up = [p for p in self.processes if p.given_up is not None]
        if self.stopped is not None:
            report.set(ERROR, self.stopped)
        elif given_up:
            report.set(ERROR, "; ".join(f"{p.child.name}: {p.given_up}" for p in given_up))
        elif self.ready:
            report.set(OK, "ready")
        elif self.ready_after_s is None:
            report.set(WARN, f"starting: waiting for {self.waiting_text() or 'the first reports'}")
        else:
            report.set(WARN, f"not ready: {self.waiting_text()}")
        report.values["ready"] = "yes" if self.ready else "no"
        report.values["ready_after_s"] = "none" if self.ready_after_s is None else f"{self.ready_after_s:.1f}"
        for name in self.in_process:
            report.values[name] = self.waiting.get(name, "ready")
        for p in self.processes:
            name = p.child.name
            report.values[name] = self.waiting.get(name, "ready")
            report.values[f"{name}_pid"] = "none" if p.pid is None else str(p.pid)
            report.values[f"{name}_last_exit"] = p.last_exit or "none"
            report.counters[f"{name}_restarts"] = p.restarts
        report.counters["restarts"] = sum(p.restarts for p in self.processes)
        return report

    def stop_all(self) -> list[subprocess.Popen[bytes]]:
        """The running processes (to stop), none to be restarted any more."""
        for p in self.processes:
            p.restart_at_s = None
        return [p.proc for p in self.processes if p.proc is not None]
