"""The cell in separate processes with a person's `ros2` command line beside it.

Starts the nodes as README's "Running nodes" does, each an installed executable on its
defaults in a process of its own (plant_sim -p mode:=realtime, sensor_driver, controller,
planner), arms the controller, and for 60 s runs what someone at a terminal beside the
cell runs, one command every ~0.5 s: node and topic lists, `topic hz`, `topic echo`,
`param get`/`set`, a service call, `cellctl status`, a short bag recording.  Here the
`ros2` CLI is not installed (ROS 2 from PyPI wheels), so each command is a short-lived
rclpy process doing what that command does (``python bench_cli_load.py action NAME``):
its own participant joining and leaving discovery, a new reader on a loop topic, a call
to the controller's parameter or arm service.

Figures: ``watchdog_trips_with_cli_load`` (the controller's watchdog trips over the load,
target 0), with the commands run and failed, the controller's longest state gap and its
trip messages, beside the same figures for 30 s armed with no command line first (the
floor: what the machine's own load does); then ``watchdog_trip_after_state_stop_s``: the
driver SIGSTOPped (the state really stops) and the wall time to the trip as the controller
logged it, with the state's age it gave (within the timeout plus one watchdog tick) and
when this process saw the trip in the controller's status.  The control-path processes'
threads under SCHED_FIFO are counted, and in each phase a probe process at the loop's
priority doing nothing but sleep 2 ms at a time says how late it woke (what the machine
itself gives that priority meanwhile).

HAMMER_BENCH_CLI_S sets the load's length (60 s), HAMMER_BENCH_CLI_QUIET_S the floor's
(30 s); HAMMER_BENCH_CLI_LAYOUT=composed runs plant_sim and control_stack (driver and
controller in one process) instead, and stops the plant; HAMMER_RT_THREADS=main (passed to
the nodes, hammer_msgs_py.runtime) measures them with only their main threads under
SCHED_FIFO.  The domain is claimed in 100-199 (hammer_msgs_py.runtime.claim_free_domain,
away from the tests' 10-99) and used only if no node is on it.
"""
from __future__ import annotations

import importlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hammer_msgs_py import ContractError, Nodes, Services, Topics
from hammer_msgs_py.diagnostics import status_counters
from hammer_msgs_py.parameters import defaults
from hammer_msgs_py.params_controller import CONTROLLER_PARAMS
from hammer_msgs_py.runtime import (CONTROL_PATH_RT_PRIORITY, CPU_AFFINITY_ENV, EXECUTOR_ENV,
                                    RT_PRIORITY_ENV, StopRequest, apply_realtime_priority,
                                    claim_free_domain, make_executor, realtime_threads_setting,
                                    spin_until)

if TYPE_CHECKING:   # annotations only: rclpy is loaded by the functions that use it
    from hammer_control.hmi.cell_client import CellClient

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
PACKAGES = ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")
LOAD_S = float(os.environ.get("HAMMER_BENCH_CLI_S", "60"))
QUIET_S = float(os.environ.get("HAMMER_BENCH_CLI_QUIET_S", "30"))   # armed, no command line
LAYOUT = os.environ.get("HAMMER_BENCH_CLI_LAYOUT", "separate")
ACTION_EVERY_S = 0.5     # a person's pace at a terminal, a little brisk
MAX_ACTIONS_RUNNING = 3  # commands overlap (a `topic hz` left running), but do not pile up
ACTION_TIMEOUT_S = 30.0  # a command still running after this is killed and counted failed
DISCOVERY_SPIN_S = 0.5   # what `ros2 node list --no-daemon` spins before it answers
HZ_S, ECHO_S, RECORD_S = 2.0, 1.0, 2.0   # how long each watches (from its first message) or records
ANSWER_TIMEOUT_S = 10.0  # for a first message, a service to appear, its answer
PROBE_PERIOD_S = 0.002   # the probe's sleep (run_probe)
REPORT_WAIT_S = 20.0     # for a node's next /diagnostics report (every 1 s), on a loaded machine
SCHED_FIFO_POLICY = 1    # field 41 of /proc/PID/task/TID/stat
DOMAINS = range(100, 200)   # claimed as the tests claim theirs in 10-99: never shared
DOMAIN_LOOK_S = 3.0         # how long to look for other nodes on a claimed domain
# The nodes' log lines as the bench asks for them: severity, wall time (s), node, message.
LOG_FORMAT = "[{severity}] [{time}] [{name}]: {message}"
TRIP_LINE = re.compile(r"\[([0-9.]+)\] \[[^]]*\]: watchdog: state ([0-9.]+) s old, timeout ([0-9.]+) s")

# (action, argument): the commands in the order they come round.
ACTIONS = (
    ("node_list", ""), ("topic_hz", Topics.STATE), ("param_get", "state_timeout_s"),
    ("topic_list", ""), ("topic_echo", Topics.STATE), ("cellctl_status", ""),
    ("param_set", "state_timeout_s"), ("service_call", Services.ARM), ("topic_hz", Topics.ADC),
    ("topic_echo", Topics.CONTROLLER_STATUS), ("record", ""), ("node_list", ""),
)

LAYOUTS = {   # layout: the nodes as (package, executable, arguments); the one to stop
    "separate": ([("hammer_plant", "plant_sim", ("--ros-args", "-p", "mode:=realtime")),
                  ("hammer_sensors", "sensor_driver", ()),
                  ("hammer_control", "controller", ()),
                  ("hammer_control", "planner", ())], "sensor_driver"),
    "composed": ([("hammer_plant", "plant_sim", ("--ros-args", "-p", "mode:=realtime")),
                  ("hammer_control", "control_stack", ()),
                  ("hammer_control", "planner", ())], "plant_sim"),
}


def _install_env(domain: int) -> dict[str, str]:
    """The environment `. install/setup.sh` gives, on ``domain``, with the nodes' defaults."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_CONSOLE_OUTPUT_FORMAT=LOG_FORMAT)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(str(INSTALL / n) for n in PACKAGES)
    env["PYTHONPATH"] = os.pathsep.join(
        str(p) for n in PACKAGES for p in (INSTALL / n / "lib").glob("python3*/site-packages"))
    for name in (RT_PRIORITY_ENV, CPU_AFFINITY_ENV, EXECUTOR_ENV):   # RT_THREADS_ENV goes through
        env.pop(name, None)
    return env


def _executable(package: str, name: str) -> str:
    """Where `ros2 run PACKAGE NAME` finds it."""
    path = INSTALL / package / "lib" / package / name
    if not path.exists():
        raise RuntimeError(f"{path} missing: run `make setup` first")
    return str(path)


# --- one command of the load, in a process of its own ------------------------------------

def _message_type(topic_name: str) -> type:
    from hammer_msgs_py.contract import topic  # lazy: ROS (the contract's adapters load messages)

    package, _, type_name = topic(topic_name).type.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), type_name)


def run_action(name: str, arg: str) -> int:
    """What the `ros2` command ``name`` does beside the cell; exit 0 if it got its answer."""
    # lazy: ROS (rclpy, its services; the QoS profiles are rclpy's), in the command's process only
    import rclpy
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import SetBool
    from hammer_msgs_py.qos import topic_qos

    rclpy.init()
    node = rclpy.create_node(f"_ros2cli_{os.getpid()}", start_parameter_services=False)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if name in ("node_list", "topic_list"):
            spin_until(executor, lambda: False, DISCOVERY_SPIN_S)
            found = (node.get_node_names_and_namespaces() if name == "node_list"
                     else node.get_topic_names_and_types())
            print("\n".join(map(str, found)))
            return 0 if found else 1
        if name in ("topic_hz", "topic_echo"):
            count = [0]

            def on_message(msg: object) -> None:
                count[0] += 1
                if name == "topic_echo":
                    print(msg)

            node.create_subscription(_message_type(arg), arg, on_message, topic_qos(arg),
                                     raw=name == "topic_hz")
            # As a person does: wait for the first message, watch a while, Ctrl-C.
            if not spin_until(executor, lambda: count[0] > 0, ANSWER_TIMEOUT_S):
                return 1
            spin_until(executor, lambda: False, HZ_S if name == "topic_hz" else ECHO_S)
            print(f"{arg}: {count[0]} messages")
            return 0
        if name in ("param_get", "param_set", "service_call"):
            client: Any
            if name == "service_call":
                client = node.create_client(SetBool, arg)
                request = SetBool.Request(data=True)   # "already armed"; after a trip, arms again
            elif name == "param_get":
                client = node.create_client(GetParameters, f"/{Nodes.CONTROLLER}/get_parameters")
                request = GetParameters.Request(names=[arg])
            else:
                client = node.create_client(SetParameters, f"/{Nodes.CONTROLLER}/set_parameters")
                value = defaults(CONTROLLER_PARAMS)[arg]   # the value it runs on: no change
                request = SetParameters.Request(parameters=[Parameter(arg, value=value).to_parameter_msg()])
            if not spin_until(executor, client.service_is_ready, ANSWER_TIMEOUT_S):
                return 1
            future = client.call_async(request)
            if not spin_until(executor, future.done, ANSWER_TIMEOUT_S):
                return 1
            print(future.result())
            return 0
        raise ValueError(f"unknown action {name!r}")
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()


def run_probe(out: Path) -> int:
    """A thread at the loop's priority doing nothing but sleep PROBE_PERIOD_S at a time, until
    SIGINT or SIGTERM; then how late it woke at worst (ms) and how often over 10 ms, as JSON
    in ``out``: what the machine itself gives the loop's priority meanwhile."""
    stop = StopRequest().install()
    permitted = apply_realtime_priority(CONTROL_PATH_RT_PRIORITY)
    worst_s, over_10ms, wakeups = 0.0, 0, 0
    due = time.monotonic() + PROBE_PERIOD_S
    while not stop.requested:
        time.sleep(max(0.0, due - time.monotonic()))
        late_s = time.monotonic() - due
        worst_s, over_10ms, wakeups = max(worst_s, late_s), over_10ms + (late_s > 0.010), wakeups + 1
        due = max(due + PROBE_PERIOD_S, time.monotonic())
    out.write_text(json.dumps({"under_sched_fifo": permitted, "wakeups": wakeups,
                               "worst_late_ms": round(1e3 * worst_s, 2), "late_over_10ms": over_10ms}))
    return 0


def _start_action(name: str, arg: str, env: dict[str, str], log: Path) -> subprocess.Popen:
    if name == "cellctl_status":
        argv = [_executable("hammer_control", "cellctl"), "status"]
    elif name == "record":
        argv = [_executable("hammer_sensors", "record"), "-o", str(log.with_suffix(".bag"))]
    else:
        argv = [sys.executable, __file__, "action", name, arg]
    with open(log, "w") as out:
        return subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def _recording(log: Path) -> bool:
    """The recorder said it records a topic (its log line "recording /hammer/...")."""
    return "recording /" in log.read_text(errors="replace")


class CommandLine:
    """The load: one command started every ACTION_EVERY_S, at most MAX_ACTIONS_RUNNING at once."""

    def __init__(self, env: dict[str, str], out_dir: Path) -> None:
        self.env, self.out_dir = env, out_dir
        self.running: list[tuple[str, float, subprocess.Popen, Path]] = []
        self._recording_since: dict[int, float] = {}   # pid: when its recording began (inf: ended)
        self.started = self.failed = 0
        self.failures: dict[str, int] = {}
        self._next_s = time.monotonic()

    def step(self, start_more: bool = True) -> None:
        """Reap the commands that ended, end the overdue ones, start the next when due."""
        now = time.monotonic()
        for entry in list(self.running):
            name, started, proc, log = entry
            if name == "record" and proc.poll() is None:
                if proc.pid not in self._recording_since and _recording(log):
                    self._recording_since[proc.pid] = now
                if now - self._recording_since.get(proc.pid, now) >= RECORD_S:
                    proc.send_signal(signal.SIGINT)   # the recording's end, as Ctrl-C, once
                    self._recording_since[proc.pid] = float("inf")
            if now - started > ACTION_TIMEOUT_S and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            code = proc.poll()
            if code is not None:
                self.running.remove(entry)
                if code != 0:
                    self.failed += 1
                    self.failures[name] = self.failures.get(name, 0) + 1
        if start_more and now >= self._next_s and len(self.running) < MAX_ACTIONS_RUNNING:
            name, arg = ACTIONS[self.started % len(ACTIONS)]
            log = self.out_dir / f"command_{self.started}_{name}.log"
            self.running.append((name, now, _start_action(name, arg, self.env, log), log))
            self.started += 1
            self._next_s = now + ACTION_EVERY_S

    def kill_the_rest(self) -> None:
        for _, _, proc, _ in self.running:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        self.running.clear()


# --- the cell and the measurement ---------------------------------------------------------

def _fifo_threads(pid: int) -> tuple[int, int]:
    """(threads under SCHED_FIFO, threads) of process ``pid``."""
    fifo = total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = task.joinpath("stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue   # gone meanwhile
        total += 1
        fifo += int(fields[38]) == SCHED_FIFO_POLICY   # field 41, counted from field 3
    return fifo, total


def _stop_group(procs: list[subprocess.Popen], timeout_s: float = 15.0) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGCONT)
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _watch(client: CellClient, seconds: float, out_dir: Path, load: CommandLine | None = None) -> dict:
    """Spin for ``seconds``, ``load`` running beside (its last commands are let end), and
    sum up the controller's reports of that time: its watchdog trips and deferrals, its
    longest state and tick gaps (each report gives those since the last arm, and the
    command line re-arms after a trip: the longest of all reports), armed at the end; and
    the plant's late ticks, and the probe's (run_probe) meanwhile."""
    first, plant_first = _report(client, Nodes.CONTROLLER), _report(client, Nodes.PLANT_SIM)
    probe_out = out_dir / f"probe_{time.monotonic_ns()}.json"
    probe = subprocess.Popen([sys.executable, __file__, "probe", str(probe_out)], stdin=subprocess.DEVNULL)
    gaps = {"max_state_gap_ms": 0.0, "max_tick_gap_ms": 0.0}

    def take(counters: dict[str, str]) -> None:
        for key in gaps:
            gaps[key] = max(gaps[key], float(counters.get(key, "nan")))

    seen = client.diagnostics.get(Nodes.CONTROLLER)
    started = time.monotonic()
    while True:
        elapsed = time.monotonic() - started
        if elapsed >= seconds and (load is None or not load.running or elapsed >= seconds + ACTION_TIMEOUT_S):
            break
        if load is not None:
            load.step(start_more=elapsed < seconds)
        client.executor.spin_once(timeout_sec=0.05)
        status = client.diagnostics.get(Nodes.CONTROLLER)
        if status is not None and status is not seen:
            seen = status
            take(status_counters(status))
    if load is not None:
        load.kill_the_rest()
    probe.send_signal(signal.SIGINT)
    probe.wait(timeout=30.0)
    last = _report(client, Nodes.CONTROLLER)
    take(last)
    plant_last = _report(client, Nodes.PLANT_SIM)
    return {
        # The plant's own late ticks meanwhile: the loop's source itself held up.
        "plant_realtime_overruns": (int(plant_last["realtime_overruns"])
                                    - int(plant_first["realtime_overruns"])),
        "watchdog_trips": int(last["watchdog_trips"]) - int(first["watchdog_trips"]),
        "armed_at_end": last.get("safety") == "armed", **gaps,
        "watchdog_deferrals": int(last["watchdog_deferrals"]) - int(first["watchdog_deferrals"]),
        "probe_at_loop_priority": json.loads(probe_out.read_text())}


def _report(client: CellClient, node_name: str) -> dict[str, str]:
    """The counters of ``node_name``'s next report; RuntimeError if none comes in REPORT_WAIT_S."""
    counters = client.fresh_counters(node_name, REPORT_WAIT_S)
    if not counters:
        raise RuntimeError(f"no /diagnostics report from {node_name} within {REPORT_WAIT_S} s")
    return counters


def _rearm(client: CellClient) -> None:
    client.disarm()
    ok, message = client.arm(timeout_s=30.0)
    if not ok:
        raise RuntimeError(f"arm refused: {message}")


def _empty_domain(tries: int = 10) -> int:
    """A domain claimed in DOMAINS with no node on it: other benchmarks pick theirs in the same
    range without claiming (bench/procs.py), and a second controller there would answer for
    ours."""
    import rclpy  # lazy: ROS

    for _ in range(tries):
        domain = claim_free_domain(DOMAINS)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            probe = rclpy.create_node("bench_cli_load_probe", context=context)
            time.sleep(DOMAIN_LOOK_S)   # discovery runs on the middleware's threads
            others = [name for name in probe.get_node_names() if name != probe.get_name()]
            probe.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if not others:
            return domain
    raise RuntimeError(f"no domain without nodes in {DOMAINS.start}-{DOMAINS.stop - 1} after {tries} tries")


def _load_average() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def bench_cli_load() -> dict:
    # lazy: ROS (rclpy and messages; the client, the controller's module, the adapters and
    # the QoS profiles load them too), in the benchmark's run only
    import rclpy
    from std_msgs.msg import Float64MultiArray
    from hammer_control.controller.controller_node import watchdog_period_s
    from hammer_control.hmi.cell_client import CellClient
    from hammer_msgs_py.adapters import ControllerStatus
    from hammer_msgs_py.qos import topic_qos

    rt_threads = realtime_threads_setting()   # a bad value refused before anything starts
    if LAYOUT not in LAYOUTS:
        raise ValueError(f"HAMMER_BENCH_CLI_LAYOUT={LAYOUT!r}: expected one of {sorted(LAYOUTS)}")
    nodes, stopped_name = LAYOUTS[LAYOUT]
    controller_defaults = defaults(CONTROLLER_PARAMS)
    timeout_s = float(controller_defaults["state_timeout_s"])
    tick_s = watchdog_period_s(float(controller_defaults["dt_s"]))
    domain = _empty_domain()
    env = _install_env(domain)
    load_before = _load_average()
    with tempfile.TemporaryDirectory(prefix="bench_cli_load_") as tmp:
        out_dir = Path(tmp)
        procs: dict[str, subprocess.Popen] = {}
        logs: dict[str, Path] = {}
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        executor = make_executor(context)
        node = rclpy.create_node("bench_cli_load", context=context)
        executor.add_node(node)
        disarmed_at: list[float] = []

        def on_status(msg: Float64MultiArray) -> None:
            try:
                armed = ControllerStatus.from_msg(msg).armed
            except ContractError:
                return
            if not armed and not disarmed_at:
                disarmed_at.append(time.monotonic())

        node.create_subscription(Float64MultiArray, Topics.CONTROLLER_STATUS, on_status,
                                 topic_qos(Topics.CONTROLLER_STATUS))
        client = CellClient(node, executor)
        try:
            for package, name, args in nodes:
                logs[name] = out_dir / f"{name}.log"
                with open(logs[name], "w") as log:
                    procs[name] = subprocess.Popen([_executable(package, name), *args], env=env,
                                                   stdout=log, stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL, start_new_session=True)
            if not client.wait(lambda: {Nodes.CONTROLLER, Nodes.PLANNER} <= set(client.diagnostics), 90.0):
                said = "; ".join(f"{name} (exit {procs[name].poll()}): {path.read_text()[-300:]!r}"
                                 for name, path in logs.items())
                raise RuntimeError(f"the nodes did not report: {sorted(client.diagnostics)}; {said}")
            ok, message = client.arm(timeout_s=60.0)
            if not ok:
                raise RuntimeError(f"arm refused: {message}")
            client.wait(lambda: False, 2.0)   # the arm settles; the stacks' start-up is over
            fifo = {name: _fifo_threads(proc.pid) for name, proc in procs.items()}
            # The floor: the same layout armed with no command line beside it.
            quiet = _watch(client, QUIET_S, out_dir)
            _rearm(client)    # the controller's longest-gap figures start again at an arm
            load = CommandLine(env, out_dir)
            loaded = _watch(client, LOAD_S, out_dir, load)
            # The state really stops: the driver (or the plant) frozen where it stands.
            _rearm(client)
            client.wait(lambda: False, 2.0)
            disarmed_at.clear()
            stopped_at, stopped_wall_s = time.monotonic(), time.time()
            os.killpg(procs[stopped_name].pid, signal.SIGSTOP)
            seen = client.wait(lambda: bool(disarmed_at), 10.0)
            os.killpg(procs[stopped_name].pid, signal.SIGCONT)
            client.wait(lambda: False, 0.5)
        finally:
            executor.remove_node(node)
            node.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown(context=context)
            _stop_group(list(reversed(procs.values())))
        controller_log = logs["controller" if "controller" in logs else "control_stack"].read_text()
    trips = [(float(at), float(age), float(limit)) for at, age, limit in TRIP_LINE.findall(controller_log)]
    # The stop's trip as the controller logged it (its wall clock, this machine's).
    stop_trip = next((t for t in trips if t[0] >= stopped_wall_s), None)
    return {"cli_load": {
        "layout": LAYOUT, "rt_threads": rt_threads, "load_s": LOAD_S, "action_every_s": ACTION_EVERY_S,
        "max_actions_running": MAX_ACTIONS_RUNNING,
        "watchdog_trips_with_cli_load": loaded.pop("watchdog_trips"), "with_cli_load": loaded,
        "cli_commands": load.started, "cli_commands_failed": load.failed,
        "cli_failures": load.failures,
        "quiet_s": QUIET_S, "watchdog_trips_without_cli_load": quiet.pop("watchdog_trips"),
        "without_cli_load": quiet,
        "watchdog_trip_messages": [f"state {age:.4f} s old, timeout {limit:.4f} s"
                                   for _, age, limit in trips],
        "state_stopped": stopped_name,
        "watchdog_trip_after_state_stop_s": (None if stop_trip is None
                                             else round(stop_trip[0] - stopped_wall_s, 4)),
        "watchdog_trip_state_age_s": None if stop_trip is None else stop_trip[1],
        "watchdog_trip_seen_here_after_s": round(disarmed_at[0] - stopped_at, 4) if seen else None,
        "state_timeout_s": timeout_s, "watchdog_period_s": tick_s,
        # Within the timeout of the last state, as the watchdog looks once a tick; the stop
        # falls after that state, so the trip is at most as long after the stop.
        "watchdog_trip_within_timeout": stop_trip is not None and stop_trip[1] <= timeout_s + tick_s,
        "threads_under_sched_fifo": {name: f"{f}/{n}" for name, (f, n) in fifo.items()},
        "load_average_before": load_before, "load_average_after": _load_average(),
    }}


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "action":
        sys.exit(run_action(sys.argv[2], sys.argv[3] if len(sys.argv) > 3 else ""))
    if len(sys.argv) == 3 and sys.argv[1] == "probe":
        sys.exit(run_probe(Path(sys.argv[2])))
    print(json.dumps(bench_cli_load(), indent=2))
