"""Fault scenarios about processes, on the wall clock: plant_sim (realtime), sensor_driver,
controller and planner each in a process of its own, as `ros2 run` starts them, killed,
restarted and doubled while the campaign's node drives the cell through its contract.

A node killed with SIGKILL stays on the others' graphs until its DDS participant's lease
runs out (2 s with the project's Fast DDS profile, about 20 s with Fast DDS's defaults):
until then its publisher still counts as a writer. Most scenarios wait for the graph to
clear before they restart a killed node, and report how long that took;
``controller_sigkill_restart`` restarts it at once.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from hammer_msgs_py import ContractError, Nodes, Services, Topics
from hammer_msgs_py.adapters import ControllerStatus, HammerState, ReferenceTrajectory
from hammer_msgs_py.diagnostics import ERROR, level_of
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.runtime import (close_nodes, fastdds_profile_in_effect, lease_duration_s, make_executor,
                                    spin_until, stop_processes)

from hammer_control.hmi.cell_client import CellClient
from hammer_control.lab.faults_core import Outcome
from hammer_control.lab.runner import CELL_NODE_NAME

MODULES = {
    Nodes.PLANT_SIM: ("hammer_plant.plant_node", ["-p", "mode:=realtime"]),
    Nodes.SENSOR_DRIVER: ("hammer_sensors.driver_node", []),
    # Four processes and the campaign on two shared cores: the watchdog gets 100 ms, as in
    # the separate-process test (test/test_cell_realtime.py); the cell's default is 20 ms.
    Nodes.CONTROLLER: ("hammer_control.controller.controller_node", ["-p", "mode:=fuzzy_pid", "-p", "state_timeout_s:=0.1"]),
    Nodes.PLANNER: ("hammer_control.planner.planner_node", []),
}
# Started by their scenarios only, not kept up for every scenario as MODULES are.
ON_DEMAND = {
    Nodes.RECORDS: ("hammer_control.records.records_node", []),
}
CONTROLLER_STATE_TIMEOUT_S = 0.1
AMPLIFIER_TIMEOUT_S = 0.2   # plant_sim's default amplifier_command_timeout_s
TOP_STOP_M = 0.98
GRAPH_CLEAR_LIMIT_S = 40.0
ENERGY_J = 12000.0


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    return env


class ProcessCell:
    """The four node processes and the campaign's observer node on its own context."""

    def __init__(self) -> None:
        self.log_dir = Path(tempfile.mkdtemp(prefix="hammer_faults_"))
        self.procs: dict[str, subprocess.Popen] = {}
        self.extra: list[subprocess.Popen] = []
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = make_executor(self.context)
        self.node = Node("faults_process_observer", context=self.context)
        self.executor.add_node(self.node)
        self.client = CellClient(self.node, self.executor)
        self.truth: list[HammerState] = []
        self.status: list[tuple[float, ControllerStatus]] = []  # (arrival, wall monotonic)
        self.node.create_subscription(JointState, Topics.PLANT_TRUTH, self._on_truth,
                                      topic_qos(Topics.PLANT_TRUTH), raw=True)
        self.node.create_subscription(Float64MultiArray, Topics.CONTROLLER_STATUS, self._on_status,
                                      topic_qos(Topics.CONTROLLER_STATUS), raw=True)
        self.reference_pub = self.node.create_publisher(JointTrajectory, Topics.REFERENCE,
                                                        topic_qos(Topics.REFERENCE))

    def _on_truth(self, raw) -> None:
        self.truth.append(HammerState.from_bytes(raw))

    def _on_status(self, raw) -> None:
        try:
            self.status.append((time.monotonic(), ControllerStatus.from_bytes(raw)))
        except ContractError:
            pass

    # -- processes -------------------------------------------------------------------------
    def start(self, name: str, *extra_args: str) -> subprocess.Popen:
        module, args = MODULES[name] if name in MODULES else ON_DEMAND[name]
        path = self.log_dir / f"{name}-{len(os.listdir(self.log_dir)):03d}.log"
        ros_args = ["--ros-args", *args, *extra_args]
        proc = subprocess.Popen([sys.executable, "-m", module, *ros_args], env=_child_env(),
                                stdout=open(path, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        proc.log_path = path
        return proc

    def start_node(self, name: str) -> None:
        self.procs[name] = self.start(name)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> float:
        proc = self.procs[name]
        t = time.time()
        proc.send_signal(sig)
        proc.wait(timeout=30)
        return t

    def dead(self, except_: tuple[str, ...] = ()) -> list[str]:
        return [n for n, p in self.procs.items() if n not in except_ and p.poll() is not None]

    def wait(self, predicate, timeout_s: float) -> bool:
        return spin_until(self.executor, predicate, timeout_s)

    def node_on_graph(self, name: str) -> bool:
        return (name, "/") in self.node.get_node_names_and_namespaces()

    def wait_graph_clear(self, name: str) -> float:
        """Seconds until no node of ``name`` is on the graph (a killed one's lease ran out)."""
        start = time.monotonic()
        self.wait(lambda: not self.node_on_graph(name), GRAPH_CLEAR_LIMIT_S)
        return time.monotonic() - start

    def ensure_up(self) -> None:
        """Every node running and reporting, the controller disarmed and reset, the ram up."""
        for name in MODULES:
            proc = self.procs.get(name)
            if proc is None or proc.poll() is not None:
                self.wait_graph_clear(name)
                self.start_node(name)
        names = tuple(MODULES)
        self.client.diagnostics.clear()
        if not self.wait(lambda: all(n in self.client.diagnostics for n in names), 90.0):
            raise RuntimeError(f"nodes not reporting: {[n for n in names if n not in self.client.diagnostics]}\n"
                               f"{self.logs()}")
        self.wait(lambda: False, 2.0)  # start-up (imports, discovery) over before arming
        self.client.trigger(Services.RESET)

    def arm(self) -> None:
        ok, message = self.client.arm(timeout_s=60.0)
        if not ok:
            raise RuntimeError(f"arm refused: {message}")

    def armed(self) -> bool:
        return bool(self.status) and self.status[-1][1].armed

    def ram_m(self) -> float:
        return self.truth[-1].ram_position_m if self.truth else math.nan

    def ram_velocity_mps(self) -> float:
        return self.truth[-1].ram_velocity_mps if self.truth else math.nan

    def value(self, node_name: str, key: str) -> str | None:
        return self.client.counters(node_name).get(key)

    def move_to(self, target_m: float) -> bool:
        """Armed: a tracking reference to ``target_m``; whether the ram gets there."""
        self.reference_pub.publish(ReferenceTrajectory(0.0, (0.5, 3.0), (target_m, target_m)).to_msg())
        return self.wait(lambda: abs(self.ram_m() - target_m) < 0.01 and abs(self.ram_velocity_mps()) < 0.02, 20.0)

    def first_disarmed_after(self, t_monotonic: float) -> float:
        for arrived, s in self.status:
            if arrived >= t_monotonic and not s.armed:
                return arrived
        return math.nan

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(self.log_dir.glob("*.log")))

    def close(self) -> None:
        try:
            stop_processes(list(self.procs.values()) + self.extra, timeout_s=10.0, sig=signal.SIGINT)
            close_nodes(self.executor, [self.node])
            self.executor.shutdown()
        finally:
            rclpy.try_shutdown(context=self.context)


_cell: ProcessCell | None = None


def shared_cell() -> ProcessCell:
    global _cell
    if _cell is None or isinstance(_cell, RealtimeCell):  # one layout at a time: the same node names
        close_shared_cell()
        _cell = ProcessCell()
    _cell.ensure_up()
    return _cell


def shared_realtime_cell() -> RealtimeCell:
    """The `cell --realtime` of the supervision scenarios, kept up across them."""
    global _cell
    if not isinstance(_cell, RealtimeCell):
        close_shared_cell()
        _cell = RealtimeCell()
    _cell.ensure_up()
    return _cell


def close_shared_cell() -> None:
    global _cell
    if _cell is not None:
        _cell.close()
        _cell = None


def _crashed(cell: ProcessCell, *killed: str) -> list[str]:
    return [f"{n} (exit {cell.procs[n].returncode})" for n in cell.dead(except_=killed)]


def _restart_and_arm(cell: ProcessCell, name: str) -> tuple[float, bool]:
    """Wait for the graph to clear of ``name``, restart it, re-arm: (clear s, armed)."""
    clear_s = cell.wait_graph_clear(name)
    cell.start_node(name)
    cell.ensure_up()
    ok, _ = cell.client.arm(timeout_s=60.0)
    return clear_s, ok


# ------------------------------------------------------------------ scenarios
def _count(counters: dict, key: str) -> int:
    try:
        return int(counters.get(key, "0"))
    except ValueError:
        return 0


def controller_sigkill_mid_strike() -> Outcome:
    cell = shared_cell()
    before = cell.client.fresh_counters(Nodes.PLANT_SIM)
    cell.arm()
    cell.client.set_planner(program="single", energy_j=ENERGY_J)
    ok, message = cell.client.strike_when_ready(timeout_s=20.0)
    if not ok:
        raise RuntimeError(f"strike refused: {message}")
    striking = cell.wait(lambda: cell.ram_velocity_mps() < -1.0, 20.0)
    height_m = cell.ram_m()
    blows_before = len(cell.client.blows)
    t_kill = cell.kill(Nodes.CONTROLLER)
    top = cell.wait(lambda: cell.ram_m() >= TOP_STOP_M and abs(cell.ram_velocity_mps()) < 0.05, 15.0)
    plant = cell.client.fresh_counters(Nodes.PLANT_SIM)
    planner = cell.client.fresh_counters(Nodes.PLANNER)
    at = plant.get("amplifier_timeout_at_s", "none")
    safe_ms = 1e3 * (float(at) - t_kill) if at not in (None, "none") else math.nan
    crashed = _crashed(cell, Nodes.CONTROLLER)
    clear_s, rearmed = _restart_and_arm(cell, Nodes.CONTROLLER)
    timeouts = _count(plant, "amplifier_timeouts") - _count(before, "amplifier_timeouts")
    checks = {"killed while striking": striking,
              "amplifier timed out once": timeouts == 1,
              f"safe current within {1e3 * AMPLIFIER_TIMEOUT_S + 100:.0f} ms": safe_ms <= 1e3 * AMPLIFIER_TIMEOUT_S + 100.0,
              "ram at the top stop": top,
              "planner ended its program": planner.get("programs_aborted", "0") != "0",
              "restarted controller arms": rearmed}
    measured = (f"killed at {height_m:.3f} m going {'down' if striking else 'nowhere (planner: ' + str(planner.get('last_outcome')) + ')'}; amplifier safe current {safe_ms:.0f} ms later; ram at the "
                f"top stop: {top} ({cell.ram_m():.3f} m); blows reported since the kill "
                f"{len(cell.client.blows) - blows_before}; planner programs aborted {planner.get('programs_aborted')}; "
                f"graph clear of the dead controller after {clear_s:.1f} s; restarted and re-armed: {rearmed}")
    return Outcome(measured, checks, safe_ms, crashed,
                   {"plant_sim.amplifier_timeouts_since_the_kill": timeouts,
                    "plant_sim.safe_current_steps": plant.get("safe_current_steps"),
                    "planner.programs_aborted": planner.get("programs_aborted"),
                    "graph_clear_s": round(clear_s, 1)})


def planner_killed_mid_program() -> Outcome:
    cell = shared_cell()
    cell.arm()
    ok, message = cell.client.set_planner(program="continuous", energy_j=6000.0, blow_rate_per_min=30.0,
                                          blow_count=10)
    if not ok:
        raise RuntimeError(f"planner refused: {message}")
    ok, message = cell.client.strike_when_ready(timeout_s=20.0)
    if not ok:
        raise RuntimeError(f"strike refused: {message}")
    first = cell.wait(lambda: len(cell.client.blows) >= 1, 30.0)
    cell.wait(lambda: False, 0.5)
    t_kill = time.monotonic()
    cell.kill(Nodes.PLANNER)
    # The last reference ends clear of the billet: a contact hold returns by itself after
    # the detector's window and the slack to the next slot (2 s at 30/min).
    rest = cell.wait(lambda: cell.ram_m() > 0.2 and abs(cell.ram_velocity_mps()) < 0.02, 10.0)
    up_s = time.monotonic() - t_kill
    cell.wait(lambda: False, 1.0)
    still = abs(cell.ram_velocity_mps()) < 0.02
    armed = cell.armed()
    ram_m = cell.ram_m()
    crashed = _crashed(cell, Nodes.PLANNER)
    clear_s, _ = _restart_and_arm(cell, Nodes.PLANNER)
    cell.client.set_planner(program="single", energy_j=ENERGY_J)
    ok, message = cell.client.strike_when_ready(timeout_s=20.0)
    blows = len(cell.client.blows)
    again = ok and cell.wait(lambda: len(cell.client.blows) > blows, 30.0)
    checks = {"a blow before the kill": first, "ram comes to rest": rest and still,
              "controller stays armed": armed, "ram above the billet": ram_m > 0.2,
              "restarted planner strikes again": again}
    measured = (f"killed after {blows} blow(s); ram at rest {rest and still} at {ram_m:.3f} m "
                f"{up_s:.1f} s after the kill, controller armed "
                f"{armed}; graph clear after {clear_s:.1f} s; restarted planner: strike '{message}', blow: {again}")
    return Outcome(measured, checks, None, crashed, {"graph_clear_s": round(clear_s, 1)})


def sensor_driver_killed() -> Outcome:
    cell = shared_cell()
    cell.arm()
    placed = cell.move_to(0.6)
    t0 = time.monotonic()
    cell.kill(Nodes.SENSOR_DRIVER)
    cell.wait(lambda: not cell.armed(), 5.0)
    safe_ms = 1e3 * (cell.first_disarmed_after(t0) - t0)
    top = cell.wait(lambda: cell.ram_m() >= TOP_STOP_M and abs(cell.ram_velocity_mps()) < 0.05, 10.0)
    controller = cell.client.fresh_counters(Nodes.CONTROLLER)
    crashed = _crashed(cell, Nodes.SENSOR_DRIVER)
    clear_s, rearmed = _restart_and_arm(cell, Nodes.SENSOR_DRIVER)
    bound_ms = 1e3 * CONTROLLER_STATE_TIMEOUT_S + 150.0
    checks = {"holding at 0.6 m before": placed, "watchdog tripped": controller.get("watchdog_trips", "0") != "0",
              f"safe within {bound_ms:.0f} ms": safe_ms <= bound_ms, "ram at the top stop": top,
              "re-arms after the restart": rearmed}
    measured = (f"watchdog trip seen {safe_ms:.0f} ms after the kill (timeout {1e3 * CONTROLLER_STATE_TIMEOUT_S:.0f} ms); "
                f"ram at the top stop: {top}; controller: {controller.get('safety')}, trips "
                f"{controller.get('watchdog_trips')}; graph clear after {clear_s:.1f} s; re-armed {rearmed}")
    return Outcome(measured, checks, safe_ms, crashed,
                   {"controller.watchdog_trips": controller.get("watchdog_trips"), "graph_clear_s": round(clear_s, 1)})


def restart_node(name: str):
    def scenario() -> Outcome:
        cell = shared_cell()
        cell.arm()
        cell.kill(name, signal.SIGTERM)
        clean = cell.procs[name].returncode == 0
        cell.wait(lambda: False, 1.0)
        crashed = _crashed(cell, name)
        clear_s, rearmed = _restart_and_arm(cell, name)
        cell.client.set_planner(program="single", energy_j=ENERGY_J)
        blows = len(cell.client.blows)
        ok, message = cell.client.strike_when_ready(timeout_s=20.0)
        again = ok and cell.wait(lambda: len(cell.client.blows) > blows, 30.0)
        energy = cell.client.blows[-1].delivered_energy_j if again else math.nan
        checks = {"stopped cleanly": clean, "re-armed after the restart": rearmed,
                  "strikes a blow again": again}
        measured = (f"{name} stopped with SIGTERM ({'exit 0' if clean else 'not cleanly'}), "
                    f"graph clear after {clear_s:.1f} s, restarted; re-armed {rearmed}; strike '{message}'; "
                    f"blow {energy:.0f} J")
        return Outcome(measured, checks, None, crashed, {"blow_j": None if math.isnan(energy) else round(energy, 1)})
    return scenario


def second_controller_same_name() -> Outcome:
    cell = shared_cell()
    cell.arm()
    proc = cell.start(Nodes.CONTROLLER)
    cell.extra.append(proc)
    cell.wait(lambda: proc.poll() is not None, 30.0)
    code = proc.poll()
    if code is None:  # not refused: stop it, and let the cell get over it
        stop_processes([proc], timeout_s=10.0, sig=signal.SIGINT)
        cell.wait(lambda: False, 1.0)
    log = proc.log_path.read_text()
    controller = cell.client.fresh_counters(Nodes.CONTROLLER)
    crashed = _crashed(cell)
    checks = {"refused at start-up, exit 3": code == 3,
              "says why": "already running" in log,
              "the cell's controller stays armed": cell.armed() and controller.get("writer_conflicts") == "0"}
    line = next((l for l in log.splitlines() if "refused" in l), log.strip()[-200:])
    measured = f"exit {code}: '{line.strip()}'; cell controller armed {cell.armed()}, writer conflicts {controller.get('writer_conflicts')}"
    return Outcome(measured, checks, None, crashed, {"exit_code": code})


def second_valve_writer() -> Outcome:
    cell = shared_cell()
    cell.arm()
    placed = cell.move_to(0.6)
    intruder = cell.start(Nodes.CONTROLLER, "-r", "__node:=controller_b")
    cell.extra.append(intruder)
    seen = cell.wait(lambda: any(i.node_name == "controller_b"
                                 for i in cell.node.get_publishers_info_by_topic(Topics.VALVE_COMMAND)), 60.0)
    t_seen = time.time()
    # Both controllers publish a status: the cell's controller is judged by its /diagnostics.
    top = cell.wait(lambda: cell.ram_m() >= TOP_STOP_M, 15.0)
    plant = cell.client.fresh_counters(Nodes.PLANT_SIM)
    plant_status = cell.client.diagnostics[Nodes.PLANT_SIM].message
    controller = cell.client.fresh_counters(Nodes.CONTROLLER)
    at = plant.get("writer_conflict_at_s", "none")
    # Against the moment this campaign's node saw the intruder: the plant may see it first
    # (a negative lead, reported as 0 ms with the lead in the text).
    lead_ms = 1e3 * (float(at) - t_seen) if at not in (None, "none") else math.nan
    safe_ms = max(0.0, lead_ms)
    answer = cell.client.arm(timeout_s=2.0)
    stop_processes([intruder], timeout_s=10.0, sig=signal.SIGINT)
    rearmed = cell.client.arm(timeout_s=30.0)[0]
    crashed = _crashed(cell)
    checks = {"holding at 0.6 m before": placed, "intruder on the graph": seen,
              "plant names both writers": "/controller_b" in plant_status and "/controller," in plant_status,
              "plant safe within 500 ms of the intruder": safe_ms <= 500.0,
              "controller disarmed, names the intruder": controller.get("safety") != "armed"
              and "/controller_b" in controller.get("second_writers", ""),
              # Both controllers serve the arm service; either answers, each naming the other.
              "arming refused meanwhile, naming a second writer": not answer[0] and "second writer" in answer[1],
              "ram at the top stop": top, "re-arms once it is gone": rearmed}
    measured = (f"plant: '{plant_status}' {lead_ms:+.0f} ms from when this campaign's node saw the intruder; controller "
                f"{controller.get('safety')} (second writers: {controller.get('second_writers')}); arm meanwhile: "
                f"'{answer[1]}'; ram at the top stop: {top}; intruder stopped, re-armed: {rearmed}")
    return Outcome(measured, checks, safe_ms, crashed,
                   {"plant_sim.writer_conflicts": plant.get("writer_conflicts"),
                    "controller.writer_conflicts": controller.get("writer_conflicts"),
                    "plant_sim.safe_current_steps": plant.get("safe_current_steps")})


RESTART_ARMED_WITHIN_S = 5.0


def controller_sigkill_restart() -> Outcome:
    """SIGKILL the controller and start another under its name at once, without waiting
    for the graph: nobody new can discover the dead participant, so the name check lets it
    start; the dead one's publisher stays on plant_sim's graph until its lease runs out."""
    cell = shared_cell()
    cell.arm()
    lease_s = lease_duration_s(fastdds_profile_in_effect())
    before = cell.client.fresh_counters(Nodes.PLANT_SIM)
    valve_writers = lambda: {bytes(i.endpoint_gid) for i in cell.node.get_publishers_info_by_topic(Topics.VALVE_COMMAND)}
    dead, gone_at = valve_writers(), []

    def watch() -> None:   # on every turn of the campaign's node: when the dead publisher left
        if not gone_at and not dead & valve_writers():
            gone_at.append(time.monotonic())

    watcher = cell.node.create_timer(0.01, watch)
    t_kill = time.monotonic()
    cell.kill(Nodes.CONTROLLER)
    cell.start_node(Nodes.CONTROLLER)
    restarted = cell.procs[Nodes.CONTROLLER]
    # Asked again every second, measured however long it takes (the check holds it to
    # RESTART_ARMED_WITHIN_S): until the dead one's lease runs out its arm service is still on
    # the graph, and a request it took is never answered.
    deadline = t_kill + 120.0
    armed, answer = cell.client.set_armed(True, timeout_s=1.0)
    while not armed and time.monotonic() < deadline:
        cell.wait(lambda: False, 0.05)
        armed, answer = cell.client.set_armed(True, timeout_s=1.0)
    armed_s = time.monotonic() - t_kill
    accepted = restarted.poll() is None
    cell.wait(lambda: bool(gone_at), GRAPH_CLEAR_LIMIT_S)
    cell.node.destroy_timer(watcher)
    gone_s = gone_at[0] - t_kill if gone_at else math.nan
    # The new controller (armed: on the graph) alone there, and a report plant_sim makes once
    # the lease (and a poll) is over since the kill.
    alone = lambda: (cell.node.get_node_names_and_namespaces().count((Nodes.CONTROLLER, "/")) == 1
                     and len(valve_writers()) == 1)
    cell.wait(alone, GRAPH_CLEAR_LIMIT_S)
    cell.wait(lambda: False, max(0.0, t_kill + lease_s + 0.5 - time.monotonic()))
    plant = cell.client.fresh_counters(Nodes.PLANT_SIM)
    writers = plant.get("valve_writers")
    conflicts = _count(plant, "writer_conflicts") - _count(before, "writer_conflicts")
    safety = cell.client.fresh_counters(Nodes.CONTROLLER).get("safety")   # the new one's report
    crashed = _crashed(cell, Nodes.CONTROLLER)
    checks = {"restarted at once, accepted at start-up": accepted,
              f"armed within {RESTART_ARMED_WITHIN_S:.0f} s of the kill": armed and armed_s <= RESTART_ARMED_WITHIN_S,
              "the dead one off the graph within twice its lease": gone_s <= 2.0 * lease_s,
              "then plant_sim counts one writer, the new controller": writers == f"/{Nodes.CONTROLLER}" and alone(),
              "the new controller armed after": safety == "armed"}
    measured = (f"controller SIGKILLed and restarted at once: {'accepted' if accepted else 'exited ' + str(restarted.returncode)}; "
                f"armed {armed_s:.1f} s after the kill ('{answer}'); the dead one off the graph after {gone_s:.1f} s "
                f"(lease {lease_s:g} s); plant_sim then: valve writers {writers}, writer conflicts meanwhile "
                f"{conflicts}; the new controller: {safety}; load average {os.getloadavg()[0]:.1f}")
    return Outcome(measured, checks, None, crashed,
                   {"restart_armed_s": round(armed_s, 2), "graph_clear_s": round(gone_s, 1),
                    "plant_sim.valve_writers": writers, "plant_sim.writer_conflicts_meanwhile": conflicts})


# ------------------------------------------------------------------ the records node
RECORDS_RATE_PER_MIN = 30.0
RECORDS_BLOWS_BEFORE_KILL = 3
RECORDS_BLOWS_AFTER_RESTART = 3


def _records_writing(cell: ProcessCell) -> bool:
    status = cell.client.diagnostics.get(Nodes.RECORDS)
    return status is not None and status.message.startswith("writing")


def _blow_key(time_s: float) -> int:
    return round(time_s * 1e6)  # a blow's sample time (us) names it on the topic and in the database


def records_sigkill_mid_job() -> Outcome:
    """The records node (its own SQLite file) SIGKILLed during a continuous job right as a blow
    comes, restarted once the graph is clear of it; the database's blows against the topic's."""
    from hammer_control.records.records_store import RecordsReader  # lazy: SQLAlchemy, this scenario only

    cell = shared_cell()
    url = f"sqlite:///{cell.log_dir / 'records.db'}"
    cell.procs[Nodes.RECORDS] = cell.start(Nodes.RECORDS, "-p", f"url:={url}")
    try:
        if not cell.wait(lambda: _records_writing(cell), 90.0):
            raise RuntimeError(f"records node not writing: {cell.client.diagnostics.get(Nodes.RECORDS)}\n{cell.logs()}")
        cell.arm()
        ok, message = cell.client.set_planner(program="continuous", energy_j=6000.0,
                                              blow_rate_per_min=RECORDS_RATE_PER_MIN, blow_count=0)
        if not ok:
            raise RuntimeError(f"planner refused: {message}")
        first = len(cell.client.blows)
        ok, message = cell.client.strike_when_ready(timeout_s=20.0)
        if not ok:
            raise RuntimeError(f"strike refused: {message}")
        cell.wait(lambda: len(cell.client.blows) - first >= RECORDS_BLOWS_BEFORE_KILL, 60.0)
        seen = len(cell.client.blows)
        cell.wait(lambda: len(cell.client.blows) > seen, 30.0)
        cell.kill(Nodes.RECORDS)  # as the blow comes: the one in flight
        killed_after = len(cell.client.blows) - first
        clear_s = cell.wait_graph_clear(Nodes.RECORDS)
        cell.client.diagnostics.pop(Nodes.RECORDS, None)  # the killed one's last word is not the new one's
        cell.procs[Nodes.RECORDS] = cell.start(Nodes.RECORDS, "-p", f"url:={url}")
        back = cell.wait(lambda: _records_writing(cell), 90.0)
        resumed = len(cell.client.blows) - first
        restrikes = _forge_on(cell, lambda: len(cell.client.blows) - first >= resumed + RECORDS_BLOWS_AFTER_RESTART)
        stopped, _ = cell.client.trigger(Services.STOP)
        reader = RecordsReader(url)
        try:
            def all_ended() -> bool:
                jobs = reader.jobs()
                return bool(jobs) and all(j["outcome"] for j in jobs)

            jobs_ended = cell.wait(all_ended, 30.0)
            jobs = reader.jobs()
            recorded = [b for j in reversed(jobs) for b in reader.job(j["job_id"])["blows"]]
        finally:
            reader.close()
        crashed = _crashed(cell, Nodes.RECORDS)
    finally:
        proc = cell.procs.pop(Nodes.RECORDS, None)
        if proc is not None:
            stop_processes([proc], timeout_s=10.0, sig=signal.SIGINT)
    on_topic = [_blow_key(b.sample_time_s) for b in cell.client.blows[first:]]
    in_database = [_blow_key(b["time_s"]) for b in recorded]
    before = on_topic[:killed_after]
    lost_before = [k for k in before if k not in in_database]
    # It records again from its first blow after the restart: every blow from that one on.
    later = [k for k in in_database if k not in before]
    start = on_topic.index(later[0]) if later and later[0] in on_topic else len(on_topic)
    missing_after = [k for k in on_topic[start:] if k not in in_database]
    down = on_topic[killed_after:start]
    outcomes = [j["outcome"] for j in reversed(jobs)]
    checks = {"every job's end recorded": jobs_ended,
              "at most the blow in flight lost": len(lost_before) <= 1 and (not lost_before or lost_before == before[-1:]),
              "restarted, it records every blow again": back and bool(later) and not missing_after,
              "no blow in the database that was not on the topic": all(k in on_topic for k in in_database),
              "the cell kept forging": len(on_topic) > killed_after and stopped}
    measured = (f"killed after {killed_after} blows on /hammer/blows; {len(lost_before)} of them not in the database "
                f"(the one in flight: {bool(lost_before)}); graph clear after {clear_s:.1f} s, restarted: writing "
                f"{back}; {len(down)} blows while it was down (the topic keeps no history); after it: "
                f"{len(on_topic) - start} blows, {len(missing_after)} missing; {len(recorded)} of {len(on_topic)} "
                f"blows in the database; job(s) {', '.join(o or 'open' for o in outcomes)}"
                + (f" (struck again {restrikes} time(s): the program had ended)" if restrikes else ""))
    return Outcome(measured, checks, None, crashed,
                   {"blows_on_topic": len(on_topic), "blows_in_database": len(recorded),
                    "lost_in_flight": len(lost_before), "blows_while_down": len(down),
                    "graph_clear_s": round(clear_s, 1), "job_outcomes": outcomes})


def _forge_on(cell: ProcessCell, enough, timeout_s: float = 90.0) -> int:
    """Until ``enough()``: strike again whenever the planner's program has ended by itself
    (on a loaded machine a blow may go undetected, which ends it); how many times it did."""
    restrikes = 0
    deadline = time.monotonic() + timeout_s
    while not enough() and time.monotonic() < deadline:
        planner = cell.client.diagnostics.get(Nodes.PLANNER)
        if planner is not None and not planner.message.startswith("running"):
            cell.client.diagnostics.pop(Nodes.PLANNER, None)
            if cell.client.strike_when_ready(timeout_s=20.0)[0]:
                restrikes += 1
        cell.wait(lambda: enough(), 2.0)
    return restrikes


# ------------------------------------------------------------------ `cell --realtime`: ready, supervision
CELL_READY_LIMIT_S = 120.0
ARM_STRIKE_TRIES = 20
ARM_STRIKE_ENERGY_J = 3000.0   # twenty blows, and the billet still far from the planner's limits
SECOND_CONTROLLER_TRIES = 20
SECOND_CONTROLLER_NAMES = (Nodes.CONTROLLER, "controller_b")   # alternately: its own name, another
SECOND_CONTROLLER_LIMIT_S = 60.0   # for the intruder to be refused or reported
HOLD_M = 0.6
HELD_WITHIN_M = 0.005
BUSY_CORES = 2


class RealtimeCell(ProcessCell):
    """`cell --realtime` as `cell` starts it (its planner and records node in processes of
    their own; no page), with ProcessCell's observer node, which also keeps every ERROR
    report on /diagnostics with its arrival time."""

    def __init__(self) -> None:
        super().__init__()
        self.cell_name = CELL_NODE_NAME
        self.errors: list[tuple[float, str, str]] = []
        self.node.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self._on_diagnostics,
                                      topic_qos(Topics.DIAGNOSTICS))
        path = self.log_dir / "cell.log"
        # Its records into the campaign's own file, never the operator's.
        url = f"sqlite:///{self.log_dir / 'records.db'}"
        proc = subprocess.Popen([sys.executable, "-m", "hammer_control.lab.cell_command", "--realtime", "--no-hmi",
                                 "--ros-args", "-p", f"url:={url}"], env=_child_env(),
                                stdout=open(path, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        proc.log_path = path
        self.procs["cell"] = proc

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for status in msg.status:
            if level_of(status) >= ERROR:
                self.errors.append((now, status.name.split(":", 1)[0], status.message))

    def values(self) -> dict[str, str]:
        """The cell's own report (lab/supervision.py)."""
        return self.client.counters(self.cell_name)

    def ensure_up(self) -> None:
        if self.procs["cell"].poll() is not None:
            raise RuntimeError(f"cell --realtime ended (exit {self.procs['cell'].returncode})\n{self.logs()}")
        if not self.wait(lambda: self.values().get("ready") == "yes", CELL_READY_LIMIT_S):
            raise RuntimeError(f"cell --realtime not ready: {self.values()}\n{self.logs()}")

    def cell_log(self) -> str:
        return self.procs["cell"].log_path.read_text()

    def arm_and_strike_at_once(self, timeout_s: float = 60.0) -> tuple[bool, str, bool, str]:
        """The arm and the strike sent together, the strike not waiting for the arm's answer:
        (armed, its message, struck, its message)."""
        arm, strike = self._clients()
        if not self.wait(lambda: arm.service_is_ready() and strike.service_is_ready(), timeout_s):
            return False, "arm service not available", False, "strike service not available"
        armed = arm.call_async(SetBool.Request(data=True))
        struck = strike.call_async(Trigger.Request())
        self.wait(lambda: armed.done() and struck.done(), timeout_s)
        a = armed.result() if armed.done() else None
        b = struck.result() if struck.done() else None
        return (a is not None and a.success, "no answer" if a is None else a.message,
                b is not None and b.success, "no answer" if b is None else b.message)

    def _clients(self):
        if not hasattr(self, "_arm_strike"):
            self._arm_strike = (self.node.create_client(SetBool, Services.ARM),
                                self.node.create_client(Trigger, Services.STRIKE))
        return self._arm_strike

    def planner_idle(self) -> bool:
        """The planner's next report says idle (its program over)."""
        self.client.diagnostics.pop(Nodes.PLANNER, None)
        return self.wait(lambda: Nodes.PLANNER in self.client.diagnostics
                         and self.client.diagnostics[Nodes.PLANNER].message.startswith("idle"), 60.0)


def planner_crash_restarted_by_cell() -> Outcome:
    cell = shared_realtime_cell()
    before = cell.values()
    pid, restarts = int(before["planner_pid"]), _count(before, "planner_restarts")
    t_kill = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    restarted = cell.wait(lambda: _count(cell.values(), "planner_restarts") == restarts + 1
                          and cell.values().get("planner_pid") not in (str(pid), "none"), 60.0)
    restart_s = time.monotonic() - t_kill
    ready = cell.wait(lambda: cell.values().get("ready") == "yes", CELL_READY_LIMIT_S)
    ready_s = time.monotonic() - t_kill
    after = cell.values()
    log = cell.cell_log()
    ended_line = next((l for l in log.splitlines() if "planner process ended" in l), "")
    armed, arm_message = cell.client.arm(timeout_s=30.0)
    cell.client.set_planner(program="single", energy_j=ENERGY_J)
    blows = len(cell.client.blows)
    ok, message = cell.client.trigger(Services.STRIKE, timeout_s=30.0)
    struck = ok and cell.wait(lambda: len(cell.client.blows) > blows, 30.0)
    energy = cell.client.blows[-1].delivered_energy_j if struck else math.nan
    cell.planner_idle()
    checks = {"restarted by the cell": restarted,
              "counted (planner_restarts one more)": _count(after, "planner_restarts") == restarts + 1,
              "reported on its log": "killed by signal 9" in ended_line and "planner restarted" in log,
              "ready again": ready, "a strike after it works": armed and struck}
    measured = (f"planner (process {pid}) SIGKILLed: restarted by the cell as process {after.get('planner_pid')} "
                f"{restart_s:.1f} s later, ready again after {ready_s:.1f} s; planner_restarts {restarts} -> "
                f"{after.get('planner_restarts')}; log: '{ended_line.split('] ', 2)[-1][:90]}'; arm '{arm_message}', "
                f"strike '{message}', blow {energy:.0f} J")
    return Outcome(measured, checks, None, _crashed(cell),
                   {"restart_s": round(restart_s, 1), "ready_again_s": round(ready_s, 1),
                    "cell.planner_restarts": after.get("planner_restarts")})


def arm_then_strike_x20() -> Outcome:
    """Disarmed, the arm and the strike sent together (the planner cannot have seen the armed
    status yet), twenty times: the strike waits for it instead of being refused."""
    cell = shared_realtime_cell()
    ok, message = cell.client.set_planner(program="single", energy_j=ARM_STRIKE_ENERGY_J)
    if not ok:
        raise RuntimeError(f"planner refused: {message}")
    trips_before = _count(cell.client.fresh_counters(Nodes.CONTROLLER), "watchdog_trips")
    accepted = struck = tries = 0
    refusals: list[str] = []
    unstruck: list[str] = []   # accepted, but no blow came: the program's own account
    tripped = 0
    start = time.monotonic()
    # The limits bound a hang only: what is judged is the answer (a planner starved by other
    # work on the machine has been seen silent for a minute).
    while struck < ARM_STRIKE_TRIES and tries < ARM_STRIKE_TRIES + 5:
        tries += 1
        trips = _count(cell.client.counters(Nodes.CONTROLLER), "watchdog_trips")
        cell.client.disarm(timeout_s=60.0)
        blows = len(cell.client.blows)
        armed, arm_message, ok, message = cell.arm_and_strike_at_once()
        accepted += ok
        if not ok:
            refusals.append(f"{message} (arm: {arm_message})")
        if ok and cell.wait(lambda: len(cell.client.blows) > blows, 120.0):
            struck += 1
        elif _count(cell.client.fresh_counters(Nodes.CONTROLLER), "watchdog_trips") > trips:
            tripped += 1   # a late sample on the loaded machine: not this scenario's doing; tried again
        elif ok:
            unstruck.append(cell.client.fresh_counters(Nodes.PLANNER, timeout_s=60.0).get("last_outcome", "?"))
        cell.planner_idle()
    wall_s = time.monotonic() - start
    cell.client.disarm()
    trips_after = _count(cell.client.fresh_counters(Nodes.CONTROLLER), "watchdog_trips")
    planner = cell.client.fresh_counters(Nodes.PLANNER, timeout_s=60.0)
    checks = {f"{ARM_STRIKE_TRIES} of {ARM_STRIKE_TRIES} blows struck": struck == ARM_STRIKE_TRIES,
              "every strike accepted": not refusals}
    measured = (f"{struck} of {ARM_STRIKE_TRIES} blows struck in {tries} tries ({wall_s:.0f} s), strikes accepted "
                f"{accepted} of {tries}; the planner's strikes that waited for the armed status: "
                f"{planner.get('strike_waits')} (timed out {planner.get('strike_waits_timed_out')}); watchdog trips "
                f"{trips_after - trips_before} (tries again after a trip: {tripped})"
                + (f"; refused: {refusals[:2]}" if refusals else "")
                + (f"; accepted without a blow: {unstruck[:2]}" if unstruck else ""))
    return Outcome(measured, checks, None, _crashed(cell),
                   {"blows_struck": struck, "tries": tries, "strike_waits": planner.get("strike_waits"),
                    "watchdog_trips": trips_after - trips_before})


def _names_intruder(message: str, name: str) -> bool:
    """An ERROR about the valve's writers that names the intruder ``name`` (of the cell's own
    name: both writers named, or "a second node of this one's name")."""
    if Topics.VALVE_COMMAND not in message:
        return False
    if name == Nodes.CONTROLLER:
        return f"/{name}, /{name}" in message or "a second node of this one's name" in message
    return f"/{name}" in message


def second_controller_text(rows: list[dict], wall_s: float, not_started: int) -> str:
    """What second_controller_under_load_x20 measured, from its tries' rows."""
    passed = sum(r["ok"] for r in rows)
    refused = [r for r in rows if r["refused"]]
    untripped = [r for r in refused if not r["trips"]]
    reported = [r for r in rows if not r["refused"] and r["reported_by"]]
    late = [r["answered_s"] - r["writer_seen_s"] for r in reported if r["writer_seen_s"] is not None]
    return (f"{passed} of {len(rows)} tries refused or reported ({wall_s:.0f} s, two `yes` on the two cores): "
            f"{len(refused)} refused at start-up (exit 3; ram within "
            f"{max((r['deviation_mm'] for r in untripped), default=math.nan):.1f} mm, "
            f"{max((r['quiet_mm'] for r in untripped), default=math.nan):.1f} mm in the second before"
            + (f"; {len(refused) - len(untripped)} with a watchdog trip of the loaded loop" if len(untripped) < len(refused) else "")
            + f"); {len(reported)} became writers ({sum(r['name'] == Nodes.CONTROLLER for r in reported)} of the cell's "
            f"controller's name: the start-up check missed it), each reported at ERROR naming it by "
            f"{sorted({n for r in reported for n in r['reported_by']})}, "
            f"{sum(r['safe_state'] for r in reported)} of them with the ram taken to the safe state (top stop); named "
            f"at most {max(late, default=math.nan):.1f} s after it was seen as a writer; watchdog trips "
            f"{sum(r['trips'] for r in rows)}; intruders still starting after {SECOND_CONTROLLER_LIMIT_S:.0f} s "
            f"(stopped, tried again): {not_started}"
            + (f"; failed: {[r for r in rows if not r['ok']][:2]}" if passed < len(rows) else ""))


def second_controller_under_load_x20() -> Outcome:
    """Both cores busy, twenty times a second controller beside the armed cell holding the
    ram at 0.6 m, alternately of the cell's controller's name and of another.  A try ends
    when the intruder exits or an ERROR names it; one still starting (not yet on the graph
    as a writer) at the limit proves nothing either way: it is stopped, counted and tried
    again."""
    cell = shared_realtime_cell()
    busy = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(BUSY_CORES)]
    cell.extra.extend(busy)
    rows: list[dict] = []
    not_started = 0
    start = time.monotonic()
    try:
        while len(rows) < SECOND_CONTROLLER_TRIES and not_started < SECOND_CONTROLLER_TRIES:
            name = SECOND_CONTROLLER_NAMES[len(rows) % len(SECOND_CONTROLLER_NAMES)]
            cell.client.arm(timeout_s=60.0)
            held = cell.move_to(HOLD_M)
            trips = _count(cell.client.counters(Nodes.CONTROLLER), "watchdog_trips")
            baseline = len(cell.truth)
            cell.wait(lambda: False, 1.0)   # the hold's own excursions, for comparison
            quiet_m = max((abs(x.ram_position_m - HOLD_M) for x in cell.truth[baseline:]), default=math.nan)
            first_sample, first_error = len(cell.truth), len(cell.errors)
            t0 = time.monotonic()
            intruder = cell.start(Nodes.CONTROLLER, *(() if name == Nodes.CONTROLLER else ("-r", f"__node:={name}")))
            cell.extra.append(intruder)
            named = lambda: [e for e in cell.errors[first_error:] if _names_intruder(e[2], name)]
            wrote = []

            def answered() -> bool:
                if len(cell.node.get_publishers_info_by_topic(Topics.VALVE_COMMAND)) > 1 and not wrote:
                    wrote.append(time.monotonic() - t0)
                return intruder.poll() is not None or bool(named())

            cell.wait(answered, SECOND_CONTROLLER_LIMIT_S)
            answered_s = time.monotonic() - t0
            cell.wait(lambda: False, 2.0)   # what the ram does meanwhile
            code = intruder.poll()
            if code is None:
                stop_processes([intruder], timeout_s=10.0, sig=signal.SIGINT)
            reported = named()
            refused = code == 3 and "already running" in intruder.log_path.read_text()
            # One writer again before the next try (a stopped node leaves the graph at once).
            cell.wait(lambda: len(cell.node.get_publishers_info_by_topic(Topics.VALVE_COMMAND)) == 1, 30.0)
            if not refused and not reported and not wrote:
                not_started += 1   # still starting at the limit: never a writer
                continue
            samples = cell.truth[first_sample:]
            deviation_m = max((abs(x.ram_position_m - HOLD_M) for x in samples), default=math.nan)
            safe = bool(samples) and samples[-1].ram_position_m >= TOP_STOP_M
            rows.append({"name": name, "refused": refused, "reported_by": sorted({e[1] for e in reported}),
                         "answered_s": round(answered_s, 1), "writer_seen_s": round(wrote[0], 1) if wrote else None,
                         "deviation_mm": round(1e3 * deviation_m, 1), "quiet_mm": round(1e3 * quiet_m, 1),
                         "safe_state": safe, "held": held,
                         "trips": _count(cell.client.counters(Nodes.CONTROLLER), "watchdog_trips") - trips,
                         # Refused: it never published; reported: held, or the safe state with the name.
                         "ok": refused or (bool(reported) and (deviation_m <= HELD_WITHIN_M or safe))})
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    wall_s = time.monotonic() - start
    passed = sum(r["ok"] for r in rows)
    refused = [r for r in rows if r["refused"]]
    reported = [r for r in rows if not r["refused"] and r["reported_by"]]
    checks = {f"{SECOND_CONTROLLER_TRIES} of {SECOND_CONTROLLER_TRIES} refused or reported, ram held or safe with "
              "an ERROR naming the writer": passed == SECOND_CONTROLLER_TRIES == len(rows)}
    measured = second_controller_text(rows, wall_s, not_started)
    return Outcome(measured, checks, None, _crashed(cell),
                   {"tries": len(rows), "refused": len(refused), "reported": len(reported),
                    "passed": passed, "not_started_in_time": not_started, "rows": rows})
