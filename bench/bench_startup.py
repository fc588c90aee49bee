"""How soon each executable of the cell is ready after its process starts, and how soon a
SIGKILLed controller is back (``node_startup_s``, ``restart_after_sigkill_s``).

Every executable is started as `ros2 run` starts it (its installed entry point, with the
environment `. install/setup.sh` gives: test/installed.py), on a ROS domain of this run's
own, beside an observer node of this process that is already on the graph. Each is started
REPEATS (5) times and stopped with SIGINT after each run; the figure is the median, with
every run and the slowest beside it. Target: at most 2 s each. Beside each run, the CPU
time (user and system, all its threads) the process had used when it was ready: what its
start costs whatever the machine's load; on an idle machine its wall time comes close to
that plus the waits (the name check's window, discovery).

**Ready**, measured on the wall clock from just before the process is started:

- the observer has received a /diagnostics report from each of the executable's nodes (a
  node reports once as soon as it is built, runtime.publish_first_reports, and every
  ``diagnostics_period_s`` after): the process has passed its start-up name check, built
  its node (publishers, subscriptions and services made) and publishes; and each of those
  node names is on the observer's graph then;
- for ``controller`` and ``control_stack``, also an arm accepted: /hammer/controller/arm
  (SetBool true) answered with success, asked from the first report on (each call given
  1 s, then asked again 50 ms later),
  with plant_sim (realtime) and, for the controller, sensor_driver already running, so a
  fresh state is there. Disarmed after.

plant_sim runs with ``-p mode:=realtime``, hmi with ``-p port:=0``; everything else with
its defaults (the control path takes SCHED_FIFO where permitted, after its start-up).

**Restart after SIGKILL** (``restart_after_sigkill_s``, target 5 s): plant_sim, sensor_driver
and the controller up, the controller armed; the controller is SIGKILLed and a new one
started at once: from the SIGKILL to an arm of the new controller accepted (as above), the
median of REPEATS. Beside it, per run: whether the new one was accepted at start-up (not
refused as a duplicate of the dead one), when plant_sim reported a single valve writer
again (the dead one's publisher gone from its graph: its lease ran out), and when the
observer's graph held one controller again.

**Floors**, measured in the same run:

- ``startup_floor_empty_node_s``: an empty rclpy node (``python -c``: import rclpy, init,
  one node publishing a /diagnostics report every 50 ms, with the project's Fast DDS
  profile) from its process start to the observer receiving a report: what any Python ROS
  process costs on this machine before its own work.
- ``name_check_free_s``, ``name_check_taken_s``: the start-up name check alone
  (runtime.taken_node_names from a fresh context of this process, its participant made for
  it), for a name nobody has (REPEATS times) and for the running controller's
  (DISCOVERY_REPEATS, 20, times: ``name_check_taken_found`` says how often it was found).
- ``running_node_seen_after_s``: from a fresh participant's first node (as the check's
  probe) until the running controller is on its graph, DISCOVERY_REPEATS (20) times: what
  the check's window (``name_check_window_s``: one announcement period and a margin) must
  cover.

``discovery_announcements`` (root only: a capture on the loopback interface): with
plant_sim, sensor_driver and the controller up beside this process, the participant
announcements (DATA(p)) sent over UDP to the domain's first discovery ports for 4 s: how
many a second and how big. The LOCALHOST range sends each participant's announcements
there (its initial peers) and by shared memory to each participant it knows.

The load average at the start and the end is recorded: the machine is shared.

    python bench/bench_startup.py      # prints the figures as JSON
"""
from __future__ import annotations

import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from procs import ROOT

REPEATS = int(os.environ.get("HAMMER_BENCH_STARTUP_REPEATS", "5"))
READY_LIMIT_S = 120.0    # a start that takes longer is a failure, not a figure
STOP_LIMIT_S = 15.0
ARM_RETRY_S = 0.05
ARM_CALL_LIMIT_S = 1.0
DISCOVERY_REPEATS = 20
ANNOUNCEMENT_CAPTURE_S = 4.0
TARGET_STARTUP_S = 2.0
TARGET_RESTART_S = 5.0
CONTROLLER = "controller"

# executable: (package, its nodes, arguments, executables that must run beside it)
EXECUTABLES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "plant_sim": ("hammer_plant", ("plant_sim",), ("--ros-args", "-p", "mode:=realtime"), ()),
    "sensor_driver": ("hammer_sensors", ("sensor_driver",), (), ()),
    "controller": ("hammer_control", ("controller",), (), ("plant_sim", "sensor_driver")),
    "planner": ("hammer_control", ("planner",), (), ()),
    "manipulator_sim": ("hammer_plant", ("manipulator_sim",), (), ()),
    "handle_teleop": ("hammer_sensors", ("handle_teleop",), (), ()),
    "hmi": ("hammer_control", ("hmi",), ("--ros-args", "-p", "port:=0"), ()),
    "control_stack": ("hammer_control", ("sensor_driver", "controller"), (), ("plant_sim",)),
}
ARMS = ("controller", "control_stack")

FLOOR_NODE = "startup_floor"
FLOOR_CODE = f"""
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
rclpy.init()
node = rclpy.create_node("{FLOOR_NODE}")
pub = node.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
msg = DiagnosticArray(status=[DiagnosticStatus(name="{FLOOR_NODE}: up")])
node.create_timer(0.05, lambda: pub.publish(msg))
rclpy.spin(node)
"""


class StartupBench:
    """The observer (a CellClient on this process's node) and the processes it starts."""

    def __init__(self, domain: int, log_dir: Path) -> None:
        import rclpy

        sys.path.insert(0, str(ROOT / "test"))
        import installed
        from hammer_control.hmi.cell_client import CellClient
        from hammer_msgs_py import runtime

        self.domain, self.log_dir = domain, log_dir
        self.env = installed.install_env()
        self.env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        for name in ("HAMMER_RT_PRIORITY", "HAMMER_CPU_AFFINITY"):   # each node's own default
            self.env.pop(name, None)
        # As from a shell: the child sets the profile itself (its installed copy), unless
        # the user had chosen one.
        if self.env.get(runtime.FASTDDS_PROFILE_ENV) == str(runtime.FASTDDS_PROFILE):
            self.env.pop(runtime.FASTDDS_PROFILE_ENV)
        self.paths = {exe: installed.executable_path(package, exe)
                      for exe, (package, *_rest) in EXECUTABLES.items()}
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.executor = runtime.make_executor(self.context)
        self.node = rclpy.create_node("bench_startup_observer", context=self.context)
        self.executor.add_node(self.node)
        self.client = CellClient(self.node, self.executor)
        self.procs: list[subprocess.Popen] = []
        self.runs = 0
        self.last_cpu_s = math.nan   # the CPU time of the process wait_ready saw ready last

    # -- processes -----------------------------------------------------------------------
    def start(self, exe: str) -> subprocess.Popen:
        _package, _nodes, args, _needs = EXECUTABLES[exe]
        return self._popen(exe, [self.paths[exe], *args], self.env)

    def start_floor(self) -> subprocess.Popen:
        from hammer_msgs_py import runtime

        env = dict(self.env, **{runtime.FASTDDS_PROFILE_ENV: str(runtime.FASTDDS_PROFILE)})
        return self._popen(FLOOR_NODE, [sys.executable, "-c", FLOOR_CODE], env)

    def _popen(self, name: str, argv: list[str], env: dict[str, str]) -> subprocess.Popen:
        self.runs += 1
        with open(self.log_dir / f"{self.runs:03d}-{name}.log", "w") as log:
            proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        proc.log_path = log.name  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def log_tail(self, proc: subprocess.Popen) -> str:
        return Path(proc.log_path).read_text()[-1500:]  # type: ignore[attr-defined]

    def stop(self, proc: subprocess.Popen, nodes: tuple[str, ...]) -> None:
        """SIGINT, then SIGKILL after STOP_LIMIT_S; until its nodes are off the graph."""
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_LIMIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        self.client.wait(lambda: not any(self.count_on_graph(n) for n in nodes), 30.0)

    def close(self) -> None:
        import rclpy

        from hammer_msgs_py.runtime import close_nodes, stop_processes

        try:
            stop_processes(self.procs, timeout_s=STOP_LIMIT_S, sig=signal.SIGINT)
            close_nodes(self.executor, [self.node])
            self.executor.shutdown()
        finally:
            rclpy.try_shutdown(context=self.context)

    # -- what the observer sees ----------------------------------------------------------
    def count_on_graph(self, node_name: str) -> int:
        return self.node.get_node_names_and_namespaces().count((node_name, "/"))

    def wait_ready(self, exe: str, proc: subprocess.Popen, t0: float, nodes: tuple[str, ...] | None = None,
                   arm: bool | None = None) -> float:
        """Seconds from ``t0`` until ``proc`` is ready (the module's docstring); RuntimeError
        if it exits or is not ready within READY_LIMIT_S."""
        nodes = EXECUTABLES[exe][1] if nodes is None else nodes
        arm = exe in ARMS if arm is None else arm
        reported = lambda: all(n in self.client.diagnostics and self.count_on_graph(n) for n in nodes)
        self.client.wait(lambda: proc.poll() is not None or reported(), READY_LIMIT_S)
        if proc.poll() is not None:
            raise RuntimeError(f"{exe} exited with {proc.returncode} while starting:\n{self.log_tail(proc)}")
        if not reported():
            raise RuntimeError(f"{exe} not reporting {READY_LIMIT_S:.0f} s after its start:\n{self.log_tail(proc)}")
        if arm:
            # Each call bounded: a request that reached only a dead controller's service (on
            # the graph until its lease runs out) is never answered.
            deadline = t0 + READY_LIMIT_S
            ok, message = self.client.set_armed(True, timeout_s=ARM_CALL_LIMIT_S)
            while not ok and time.monotonic() < deadline:
                self.client.wait(lambda: False, ARM_RETRY_S)
                ok, message = self.client.set_armed(True, timeout_s=ARM_CALL_LIMIT_S)
            if not ok:
                raise RuntimeError(f"{exe}: arm refused: {message}")
        ready_s = time.monotonic() - t0
        self.last_cpu_s = process_cpu_s(proc.pid)
        if arm:
            self.client.disarm()
        return ready_s

    def forget(self, nodes: tuple[str, ...]) -> None:
        """Forget the reports so far: the next one of each node is a new one."""
        for n in nodes:
            self.client.diagnostics.pop(n, None)

    # -- the measurements ----------------------------------------------------------------
    def startup(self, exe: str) -> tuple[list[float], list[float]]:
        """The ready times of REPEATS starts, and the CPU time each process had used by then."""
        nodes, needs = EXECUTABLES[exe][1], EXECUTABLES[exe][3]
        beside = [(need, self.start(need)) for need in needs]
        try:
            for need, proc in beside:
                self.wait_ready(need, proc, time.monotonic(), arm=False)
            runs, cpu = [], []
            for _ in range(REPEATS):
                self.forget(nodes)
                t0 = time.monotonic()
                proc = self.start(exe)
                try:
                    runs.append(round(self.wait_ready(exe, proc, t0), 3))
                    cpu.append(round(self.last_cpu_s, 3))
                finally:
                    self.stop(proc, nodes)
            return runs, cpu
        finally:
            for need, proc in reversed(beside):
                self.stop(proc, EXECUTABLES[need][1])

    def floor(self) -> tuple[list[float], list[float]]:
        runs, cpu = [], []
        for _ in range(REPEATS):
            self.forget((FLOOR_NODE,))
            t0 = time.monotonic()
            proc = self.start_floor()
            try:
                runs.append(round(self.wait_ready(FLOOR_NODE, proc, t0, (FLOOR_NODE,), arm=False), 3))
                cpu.append(round(self.last_cpu_s, 3))
            finally:
                self.stop(proc, (FLOOR_NODE,))
        return runs, cpu

    def name_check(self, name: str, repeats: int = REPEATS) -> tuple[list[float], list[list[str]]]:
        import rclpy

        from hammer_msgs_py.runtime import taken_node_names

        runs, answers = [], []
        for _ in range(repeats):
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=self.domain)
            try:
                t0 = time.monotonic()
                answers.append(taken_node_names([name], context=context))
                runs.append(round(time.monotonic() - t0, 3))
            finally:
                rclpy.try_shutdown(context=context)
        return runs, answers

    def discovery(self, name: str, repeats: int) -> list[float]:
        """Seconds from a fresh participant's first node made (as the name check's probe)
        until the running node ``name`` is on its graph, ``repeats`` times."""
        import rclpy

        runs = []
        for _ in range(repeats):
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=self.domain)
            try:
                probe = rclpy.create_node("bench_startup_probe", context=context, start_parameter_services=False)
                t0 = time.monotonic()
                while (name, "/") not in probe.get_node_names_and_namespaces() and time.monotonic() - t0 < 10.0:
                    time.sleep(0.002)
                runs.append(round(time.monotonic() - t0, 3))
                probe.destroy_node()
            finally:
                rclpy.try_shutdown(context=context)
        return runs

    def restarts(self) -> dict:
        """The restart runs, with the name check's time for a taken name while it is up."""
        from hammer_msgs_py import Nodes, Topics

        beside = [(need, self.start(need)) for need in ("plant_sim", "sensor_driver")]
        controller = None
        try:
            for need, proc in beside:
                self.wait_ready(need, proc, time.monotonic(), arm=False)
            self.forget((CONTROLLER,))
            controller = self.start(CONTROLLER)
            self.wait_ready(CONTROLLER, controller, time.monotonic())
            check_runs, check_answers = self.name_check(CONTROLLER, DISCOVERY_REPEATS)
            seen_runs = self.discovery(CONTROLLER, DISCOVERY_REPEATS)
            participants = len(self.node.get_publishers_info_by_topic("ros_discovery_info", no_mangle=True))
            sizes = announcement_datagrams(self.domain, ANNOUNCEMENT_CAPTURE_S)
            announcements = None if sizes is None else {
                "participants": participants, "captured_s": ANNOUNCEMENT_CAPTURE_S,
                "datagrams_per_s": round(len(sizes) / ANNOUNCEMENT_CAPTURE_S, 1),
                "bytes_median": statistics.median(sizes) if sizes else None,
                "bytes_max": max(sizes) if sizes else None}
            conflicts_before = int(self.client.fresh_counters(Nodes.PLANT_SIM).get("writer_conflicts", "0"))
            runs, cpu, accepted, graph_clear, plant_one_writer = [], [], [], [], []
            valve_writers = lambda: {bytes(i.endpoint_gid)
                                     for i in self.node.get_publishers_info_by_topic(Topics.VALVE_COMMAND)}
            for _ in range(REPEATS):
                ok, message = self.client.arm(timeout_s=READY_LIMIT_S)
                if not ok:
                    raise RuntimeError(f"arm refused before the SIGKILL: {message}")
                self.forget((CONTROLLER,))
                dead, gone_at = valve_writers(), []

                def watch() -> None:   # on every turn of the observer: when the dead publisher left
                    if not gone_at and not dead & valve_writers():
                        gone_at.append(time.monotonic())

                watcher = self.node.create_timer(0.01, watch)
                t0 = time.monotonic()
                controller.send_signal(signal.SIGKILL)
                controller.wait()
                controller = self.start(CONTROLLER)
                runs.append(round(self.wait_ready(CONTROLLER, controller, t0), 3))
                cpu.append(round(self.last_cpu_s, 3))
                accepted.append(controller.poll() is None)
                self.client.wait(lambda: bool(gone_at), 30.0)
                self.node.destroy_timer(watcher)
                graph_clear.append(round(gone_at[0] - t0, 3) if gone_at else None)
                # plant_sim's next report names the one writer left (its graph is cleared by
                # the same lease).
                writers = self.client.fresh_counters(Nodes.PLANT_SIM).get("valve_writers")
                plant_one_writer.append(writers == f"/{CONTROLLER}")
            conflicts = int(self.client.fresh_counters(Nodes.PLANT_SIM).get("writer_conflicts", "0")) - conflicts_before
            return {"runs_s": runs, "cpu_runs_s": cpu, "accepted_at_start_up": accepted,
                    "dead_one_gone_after_s": graph_clear,
                    "plant_one_valve_writer_after": plant_one_writer,
                    "plant_writer_conflicts_meanwhile": conflicts,
                    "name_check_taken_runs_s": check_runs, "name_check_taken_answers": check_answers,
                    "running_node_seen_runs_s": seen_runs, "announcements_on_loopback": announcements}
        finally:
            if controller is not None:
                self.stop(controller, (CONTROLLER,))
            for need, proc in reversed(beside):
                self.stop(proc, EXECUTABLES[need][1])


SPDP_WRITER = bytes.fromhex("000100c2")   # RTPS entity id of the participant announcements' writer


def announcement_datagrams(domain: int, seconds: float) -> list[int] | None:
    """The sizes (bytes, UDP payload) of the participant announcements sent over the
    loopback interface to the domain's first four discovery ports (where the LOCALHOST
    range sends them, beside shared memory to the participants known) for ``seconds``;
    None without the right to capture (root, CAP_NET_RAW)."""
    import socket

    base = 7400 + 250 * domain + 10            # discovery unicast port of participant 0
    try:
        sniffer = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
    except (PermissionError, OSError):
        return None
    sizes = []
    with sniffer:
        sniffer.bind(("lo", 0))
        sniffer.settimeout(0.05)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                frame, address = sniffer.recvfrom(65535)
            except socket.timeout:
                continue
            if address[2] == socket.PACKET_OUTGOING or len(frame) < 42:   # each datagram once
                continue
            ip = frame[14:]                                                # past the Ethernet header
            if ip[0] >> 4 != 4 or ip[9] != 17:                             # IPv4, UDP
                continue
            udp = ip[4 * (ip[0] & 0x0F):]
            port = int.from_bytes(udp[2:4], "big")
            payload = udp[8:]
            if base <= port < base + 8 and payload[:4] == b"RTPS" and SPDP_WRITER in payload:
                sizes.append(len(payload))
    return sizes


def process_cpu_s(pid: int) -> float:
    """User and system CPU time process ``pid`` has used so far (s; Linux /proc), nan if gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _summary(runs: list[float], cpu: list[float] | None = None) -> dict:
    summary = {"median_s": round(statistics.median(runs), 3), "max_s": max(runs), "runs_s": runs}
    if cpu is not None:
        summary.update(cpu_median_s=round(statistics.median(cpu), 3), cpu_runs_s=cpu)
    return summary


def bench_startup() -> dict:
    from hammer_msgs_py.runtime import NAME_CHECK_WAIT_S, claim_free_domain, name_check_window_s

    load_before = [round(x, 2) for x in os.getloadavg()]
    domain = claim_free_domain(range(100, 200))   # the benchmarks' domains, away from the tests'
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        bench = StartupBench(domain, Path(tmp))
        try:
            floor, floor_cpu = bench.floor()
            free_runs, free_answers = bench.name_check("bench_startup_nobody")
            if any(free_answers):
                raise RuntimeError(f"the name check found a node nobody runs: {free_answers}")
            startup = {}
            for exe in EXECUTABLES:
                print(f"[bench] startup: {exe} x{REPEATS}", flush=True)
                startup[exe] = _summary(*bench.startup(exe))
            print(f"[bench] startup: controller SIGKILLed and restarted x{REPEATS}", flush=True)
            restart = bench.restarts()
        finally:
            bench.close()
    # A miss is a figure, not a failure: the run-time writer check still catches such a node.
    found = sum(answer == [f"/{CONTROLLER}"] for answer in restart.pop("name_check_taken_answers"))
    restart.update(_summary(restart["runs_s"]))
    medians = {exe: s["median_s"] for exe, s in startup.items()}
    return {
        "node_startup_s": medians,
        "node_startup": startup,
        "node_startup_target_s": TARGET_STARTUP_S,
        "node_startup_target_met": all(m <= TARGET_STARTUP_S for m in medians.values()),
        "restart_after_sigkill_s": restart["median_s"],
        "restart_after_sigkill": restart,
        "restart_after_sigkill_target_s": TARGET_RESTART_S,
        "restart_after_sigkill_target_met": (restart["median_s"] <= TARGET_RESTART_S
                                             and all(restart["accepted_at_start_up"])),
        "startup_floor_empty_node_s": round(statistics.median(floor), 3),
        "startup_floor_empty_node": _summary(floor, floor_cpu),
        "name_check_free_s": round(statistics.median(free_runs), 3),
        "name_check_free_runs_s": free_runs,
        "name_check_taken_s": round(statistics.median(restart["name_check_taken_runs_s"]), 3),
        "name_check_taken_found": f"{found} of {len(restart['name_check_taken_runs_s'])}",
        "name_check_window_s": round(name_check_window_s(), 3),
        "discovery_announcements": restart.pop("announcements_on_loopback"),
        "running_node_seen_after_s": {"median_s": round(statistics.median(restart["running_node_seen_runs_s"]), 3),
                                      "max_s": max(restart["running_node_seen_runs_s"]),
                                      "repeats": DISCOVERY_REPEATS},
        "name_check_bound_s": NAME_CHECK_WAIT_S,
        "startup_load_average": {"before": load_before, "after": [round(x, 2) for x in os.getloadavg()]},
    }


if __name__ == "__main__":
    print(json.dumps(bench_startup(), indent=2))
