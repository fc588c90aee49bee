"""Ready means ready: `cell --realtime` says "ready" only once every node has what it needs;
an arm and a strike sent during start-up wait and are answered (done, or refused with the
reason after their bound); a killed planner is restarted by the cell and counted.

The supervisor's rules and the waiting arm are checked first without a cell (plain Python,
one node); then one cell for the module's last tests (its start-up is the first one's subject).
Every wait is for an outcome, with a generous limit.
"""
from __future__ import annotations

import os
import signal
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from conftest import call_service, spin_until
from installed import Processes
from hammer_control.controller.controller_node import ARM_WAIT_S, ControllerNode
from hammer_control.hmi.cell_client import CellClient
from hammer_control.lab import supervision
from hammer_control.lab.realtime import CHILDREN, CONTROL_STACK
from hammer_control.lab.runner import CELL_NODE_NAME
from hammer_control.planner.planner_node import STRIKE_WAIT_S
from hammer_msgs_py.adapters import HammerState
from hammer_msgs_py.diagnostics import DiagnosticReport, level_of, status_counters
from hammer_msgs_py.names import Nodes, Services, Topics
from hammer_msgs_py.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
from hammer_msgs_py.runtime import close_nodes, make_executor
from hammer_msgs_py.writers import UNNAMED_NODE, Writer, WriterWatch

UP_LIMIT_S = 120.0   # the cell's start-up on a loaded two-core machine, with a generous margin
JUDGES = {**CONTROL_STACK, **{c.name: c.waiting_for for c in CHILDREN}}
# The reasons a request may be refused with when its wait ran out during start-up.
NOT_READY = ("no fresh state", "no state received yet", "no controller status", "not armed",
             "not answering")


class Watcher:
    """Every /diagnostics report as the test receives it, with its arrival time."""

    def __init__(self, node) -> None:
        self.reports: list[tuple[float, str, int, str, dict[str, str]]] = []
        node.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self._on, DIAGNOSTICS_QOS)

    def _on(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for s in msg.status:
            self.reports.append((now, s.name.split(":", 1)[0], level_of(s), s.message, status_counters(s)))

    def first_ready_s(self, name: str) -> float | None:
        """When ``name``'s report first said it has what it needs (by the cell's own judge)."""
        judge = JUDGES[name]
        return next((t for t, n, level, message, values in self.reports
                     if n == name and judge(values, level, message) is None), None)

    def cell_ready_s(self) -> float | None:
        return next((t for t, n, _, _, values in self.reports
                     if n == CELL_NODE_NAME and values.get("ready") == "yes"), None)


class Cell:
    def __init__(self, tmp_path) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        self.executor = make_executor(self.context)
        self.node = rclpy.create_node("cell_ready_test", context=self.context)
        self.executor.add_node(self.node)
        self.client = CellClient(self.node, self.executor)
        self.watcher = Watcher(self.node)
        self.processes = Processes(tmp_path)
        self.launched_s = time.monotonic()
        # port:=0: the page on a free port, whatever else runs on this machine.
        self.proc = self.processes.ros2_run("hammer_control", "cell", "--realtime", "--ros-args", "-p", "port:=0")

    def wait(self, predicate, timeout_s: float) -> bool:
        return self.client.wait(predicate, timeout_s)

    def cell_values(self) -> dict[str, str]:
        return self.client.counters(CELL_NODE_NAME)

    def log(self) -> str:
        return self.processes.logs()

    def close(self) -> None:
        try:
            self.processes.stop()
            print(self.processes.logs())
            close_nodes(self.executor, [self.node])
            self.executor.shutdown()
        finally:
            rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    c = Cell(tmp_path_factory.mktemp("cell_ready"))
    try:
        yield c
    finally:
        c.close()


def timed(call):
    start = time.monotonic()
    result = call()
    return result, time.monotonic() - start


# ---------------------------------------------------------------------- without a cell
class FakeProcess:
    """A child process for the supervisor, ended by the test."""

    pids = iter(range(1000, 2000))

    def __init__(self, command, env) -> None:
        self.command, self.pid, self.returncode = command, next(self.pids), None

    def poll(self):
        return self.returncode


def test_supervisor_restarts_with_backoff_and_gives_up_only_where_a_person_must_act():
    started: list[FakeProcess] = []

    def start(command, env):
        started.append(FakeProcess(command, env))
        return started[-1]

    planner, hmi = CHILDREN[0], CHILDREN[1]
    sup = supervision.Supervisor([planner, hmi], {}, ["--ros-args"], [0, 1], start=start)
    sup.start_all(0.0)
    assert len(started) == 2
    sup.on_report(planner.name, 0, "idle", {"states": "5", "statuses": "5", "controller": "controller not armed"}, 0.5)
    sup.on_report(hmi.name, 0, "serving http://x/", {}, 0.5)
    assert [e.text.split(":")[0] for e in sup.supervise(0.6)] == ["ready"] and sup.ready
    started[0].returncode = -9                       # the planner killed
    events = sup.supervise(1.0)
    assert "restarting it in 1 s" in events[0].text and not sup.ready
    sup.supervise(1.5)
    assert len(started) == 2                         # not before its backoff
    sup.supervise(2.1)
    assert len(started) == 3 and started[2].command == started[0].command
    assert sup.processes[0].restarts == 1
    started[2].returncode = 1                        # ends again at once: twice the backoff
    assert "restarting it in 2 s" in sup.supervise(2.2)[0].text
    started[1].returncode = 2                        # the page refused its arguments: a person must look
    events = sup.supervise(2.3)
    assert any(e.level == 2 and "not restarted" in e.text for e in events)
    report = sup.fill(DiagnosticReport(name="cell"))
    assert report.level == 2 and report.counters["planner_restarts"] == 1 and report.values["ready"] == "no"


def test_first_start_refused_for_its_name_is_not_restarted():
    started: list[FakeProcess] = []
    sup = supervision.Supervisor([CHILDREN[0]], {}, [], [0],
                                 start=lambda c, e: started.append(FakeProcess(c, e)) or started[-1])
    sup.start_all(0.0)
    started[0].returncode = supervision.NAME_TAKEN    # another planner on the graph: not ours to fight
    events = sup.supervise(0.5)
    assert events[0].level == 2 and "already on the graph" in events[0].text
    sup.supervise(100.0)
    assert len(started) == 1


def test_a_second_writer_not_yet_named_counts_and_is_named_once_it_can_be():
    own, unnamed = Writer(Nodes.CONTROLLER, "/"), Writer(UNNAMED_NODE, "_NODE_NAMESPACE_UNKNOWN_")
    watch = WriterWatch(Topics.VALVE_COMMAND, own)
    assert watch.update([own, unnamed]) is True and "a node not yet named on the graph" in watch.reason()
    assert not watch.named_now
    assert watch.update([own, own]) is None and watch.named_now   # the same conflict, now named
    assert "/controller (a second node of this one's name)" in watch.reason()
    assert watch.update([own, own]) is None and not watch.named_now


def test_arm_before_the_first_state_waits_for_it(ros_context, executor):
    controller = ControllerNode(context=ros_context, parameter_overrides=[Parameter("state_timeout_s", value=0.5)])
    executor.add_node(controller)
    probe = rclpy.create_node("arm_wait_probe", context=ros_context)
    executor.add_node(probe)
    states = probe.create_publisher(JointState, Topics.STATE, SAMPLE_QOS)
    arm = probe.create_client(SetBool, Services.ARM)
    assert spin_until(executor, arm.service_is_ready, 20.0)
    # No state at all: refused after the bound, with the reason.
    response, waited_s = timed(lambda: call_service(executor, arm, SetBool.Request(data=True), 20.0))
    assert not response.success and "no fresh state" in response.message and waited_s >= ARM_WAIT_S - 0.05
    # A state a moment after the request: the same request arms.
    future = arm.call_async(SetBool.Request(data=True))
    spin_until(executor, lambda: False, 0.3)
    assert not future.done()      # still waiting: the executor kept running meanwhile
    def publish_state() -> bool:
        states.publish(HammerState(controller.get_clock().now().nanoseconds * 1e-9, 0.9, 0.0, 0.0, 0.0).to_msg())
        return future.done()

    assert spin_until(executor, publish_state, 20.0)
    assert future.result().success, future.result().message
    assert controller.ready.waits == 2 and controller.ready.waits_timed_out == 1


# ---------------------------------------------------------------------- one cell
def test_requests_during_start_up_wait_and_ready_comes_after_every_node(cell):
    client = cell.client
    # As soon as the services exist: the controller may have no state yet, the planner
    # neither, nor the controller's armed status.
    assert cell.wait(client._arm.service_is_ready, UP_LIMIT_S), cell.log()
    (armed, arm_message), arm_s = timed(lambda: client.set_armed(True, timeout_s=30.0))
    assert armed or ("no fresh state" in arm_message and arm_s >= ARM_WAIT_S - 0.1), (arm_message, arm_s)
    (struck, strike_message), strike_s = timed(lambda: client.trigger(Services.STRIKE, timeout_s=UP_LIMIT_S))
    assert struck or (any(r in strike_message for r in NOT_READY) and strike_s >= STRIKE_WAIT_S - 0.1), \
        (strike_message, strike_s)
    print(f"arm during start-up: {armed} {arm_message!r} after {arm_s:.2f} s; "
          f"strike: {struck} {strike_message!r} after {strike_s:.2f} s")

    assert cell.wait(lambda: cell.watcher.cell_ready_s() is not None, UP_LIMIT_S), \
        (client.diagnostics.get(CELL_NODE_NAME), cell.log())
    ready_s = cell.watcher.cell_ready_s()
    firsts = {name: cell.watcher.first_ready_s(name) for name in JUDGES}
    # "ready" never before a node had what it needs (as this test saw the reports: they may
    # reach it up to a diagnostics period after the cell).
    assert all(t is not None and t <= ready_s + 1.5 for t in firsts.values()), (ready_s, firsts)
    values = next(v for t, n, _, _, v in cell.watcher.reports if n == CELL_NODE_NAME and t == ready_s)
    assert all(values[name] == "ready" for name in JUDGES), values
    assert cell.wait(lambda: "ready: every node has what it needs" in cell.log(), 10.0), cell.log()
    print(f"cell ready {ready_s - cell.launched_s:.1f} s after its launch (its own count: "
          f"{values['ready_after_s']} s); nodes ready at "
          + ", ".join(f"{n} {t - cell.launched_s:.1f} s" for n, t in firsts.items()))


def test_killed_planner_is_restarted_counted_and_strikes(cell):
    client = cell.client
    assert cell.wait(lambda: cell.cell_values().get("ready") == "yes", UP_LIMIT_S), cell.cell_values()
    pid = int(cell.cell_values()["planner_pid"])
    os.kill(pid, signal.SIGKILL)   # the planner process the cell started for this test
    killed_s = time.monotonic()
    assert cell.wait(lambda: cell.cell_values().get("planner_restarts") == "1"
                     and cell.cell_values().get("planner_pid") not in (str(pid), "none"), 60.0), cell.cell_values()
    assert cell.wait(lambda: cell.cell_values().get("ready") == "yes", UP_LIMIT_S), cell.cell_values()
    back_s = time.monotonic() - killed_s
    values = cell.cell_values()
    assert values["planner_last_exit"] == "killed by signal 9" and values["restarts"] == "1", values
    assert "planner process ended (killed by signal 9)" in cell.log()
    ok, message = client.arm(timeout_s=60.0)
    assert ok, message
    ok, message = client.strike_when_ready(timeout_s=30.0)
    assert ok and message.startswith("started"), message
    print(f"planner killed, restarted and ready again after {back_s:.1f} s; strike: {message!r}")
    assert cell.proc.poll() is None
