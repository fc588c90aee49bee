"""The audit trail (hammer_msgs_py.audit_trail, docs/HMI.md "Audit trail"): every command the
controller and the planner serve, and every command of the page, on /hammer/audit with its
source.

One cell (the controller and the planner, in this process on a context of their own, spun
in a thread of their own as if they were another process) serves the module's tests; it
has no plant, so arming and striking are refused, which is what a refused row needs.  The
callers: a plain rclpy node named ``operator_console``, the installed ``cellctl`` and the
installed ``hmi`` (its page's POST /api/arm).
"""
from __future__ import annotations

import json
import math
import os
import threading
import urllib.request
from types import SimpleNamespace

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from conftest import call_service, spin_until
from hammer_control.controller.controller_node import ControllerNode
from hammer_control.planner.planner_node import PlannerNode
from hammer_msgs_py.audit_trail import (RESOLVE_WINDOW_S, UNKNOWN_SOURCE, AuditTrail, Command, SetResult,
                                        audit_entry, hmi_source, parameters_answer, source_name)
from hammer_msgs_py.diagnostics import DiagnosticReport
from hammer_msgs_py.names import Nodes, Services, Topics
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import MAX_REASON_CHARS, AuditEntry
from hammer_msgs_py.runtime import close_nodes, make_executor

CALLER = "operator_console"
WAIT_S = 30.0


@pytest.fixture(scope="module")
def cell():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    executor = make_executor(context)
    nodes = [ControllerNode(context=context), PlannerNode(context=context)]
    for node in nodes:
        executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, name="audit-test-cell", daemon=True)
    thread.start()
    try:
        yield SimpleNamespace(controller=nodes[0], planner=nodes[1])
    finally:
        stop.set()
        thread.join(timeout=10.0)
        close_nodes(executor, nodes)
        executor.shutdown()
        rclpy.try_shutdown(context=context)


class Caller:
    """A plain node named ``operator_console`` that calls the cell and reads /hammer/audit."""

    def __init__(self, context, executor) -> None:
        self.node = rclpy.create_node(CALLER, context=context)
        executor.add_node(self.node)
        self.executor = executor
        self.entries: list[AuditEntry] = []
        self.subscription = self.node.create_subscription(
            String, Topics.AUDIT, lambda msg: self.entries.append(AuditEntry.from_msg(msg)),
            topic_qos(Topics.AUDIT))

    def hear(self, writers: int) -> None:
        """Until ``writers`` audit publishers are matched (an entry sent before is lost)."""
        assert spin_until(self.executor, lambda: self.subscription.get_publisher_count() >= writers, WAIT_S)

    def call(self, srv_type, name: str, request):
        return call_service(self.executor, self.node.create_client(srv_type, name), request, WAIT_S)

    def entry(self, **fields) -> AuditEntry:
        """The first entry (from now on or before) with these field values."""
        def found():
            return next((e for e in self.entries if all(getattr(e, k) == v for k, v in fields.items())), None)
        assert spin_until(self.executor, lambda: found() is not None, WAIT_S), (fields, self.entries)
        entry = found()
        self.entries.remove(entry)
        return entry


@pytest.fixture
def caller(cell, ros_context, executor):
    operator = Caller(ros_context, executor)
    operator.hear(2)  # the controller's and the planner's
    return operator


def test_a_bare_call_names_the_calling_node(caller):
    refused = caller.call(SetBool, Services.ARM, SetBool.Request(data=True))
    assert not refused.success  # no plant: no state to arm on
    entry = caller.entry(command="arm")
    assert (entry.source, entry.arguments, entry.result, entry.reason) == (
        CALLER, {"data": True}, "refused", refused.message)
    answers = {"disarm": caller.call(SetBool, Services.ARM, SetBool.Request(data=False)),
               "estop": caller.call(Trigger, Services.ESTOP, Trigger.Request()),
               "reset": caller.call(Trigger, Services.RESET, Trigger.Request())}
    for command, answer in answers.items():
        entry = caller.entry(command=command)
        assert entry.source == CALLER
        assert (entry.result, entry.reason) == ("accepted" if answer.success else "refused", answer.message)
    assert answers["estop"].success


def test_a_refused_strike_is_recorded_with_its_reason(caller):
    answer = caller.call(Trigger, Services.STRIKE, Trigger.Request())
    assert not answer.success and answer.message.startswith("refused:")
    entry = caller.entry(command="strike")
    assert (entry.source, entry.arguments, entry.result, entry.reason) == (CALLER, {}, "refused", answer.message)


def test_parameter_sets_are_recorded_with_the_values_and_each_refusal(caller, cell):
    energy_j = float(cell.planner.values["energy_j"])
    answer = caller.call(SetParametersAtomically, f"/{Nodes.PLANNER}/set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=[
                             Parameter("energy_j", value=energy_j).to_parameter_msg()]))
    assert answer.result.successful
    entry = caller.entry(command="set_parameters", arguments={"energy_j": energy_j})
    assert (entry.source, entry.result) == (CALLER, "accepted")
    answer = caller.call(SetParameters, f"/{Nodes.CONTROLLER}/set_parameters", SetParameters.Request(
        parameters=[Parameter("state_timeout_s", value=-1.0).to_parameter_msg(),
                    Parameter("no_such_parameter", value=float("nan")).to_parameter_msg()]))
    reasons = [r.reason for r in answer.results]
    assert not any(r.successful for r in answer.results)
    entry = caller.entry(command="set_parameters", source=CALLER, result="refused")
    assert entry.arguments == {"state_timeout_s": -1.0, "no_such_parameter": "nan"}  # NaN is no JSON
    assert entry.reason == f"state_timeout_s: {reasons[0]}; no_such_parameter: {reasons[1]}"


def test_callers_at_once_are_each_named(caller):
    names = [f"console_{letter}" for letter in "abcd"]
    nodes = [rclpy.create_node(name, context=caller.node.context) for name in names]
    clients = []
    for node in nodes:
        caller.executor.add_node(node)
        clients.append(node.create_client(Trigger, Services.STOP))
    assert spin_until(caller.executor, lambda: all(c.service_is_ready() for c in clients), WAIT_S)
    futures = [c.call_async(Trigger.Request()) for c in clients]  # all in flight together
    assert spin_until(caller.executor, lambda: all(f.done() for f in futures), WAIT_S)
    for name in names:
        assert caller.entry(command="stop", source=name).result == "accepted"
    assert [e for e in caller.entries if e.command == "stop"] == []  # no fifth row, no "unknown"


def test_cellctl_arm_names_cellctl(caller, processes):
    proc = processes.ros2_run("hammer_control", "cellctl", "arm", "--timeout-s", "30")
    assert spin_until(caller.executor, lambda: proc.poll() is not None, 60.0)
    assert proc.returncode == 1  # refused: no state
    entry = caller.entry(command="arm", source="cellctl")
    assert entry.result == "refused" and entry.reason


def test_the_page_names_its_user_and_the_controller_names_the_hmi(caller, processes, tmp_path):
    # No accounts (a fresh configuration directory): the open page on loopback, user "anonymous".
    env = {"XDG_CONFIG_HOME": str(tmp_path / "config"), "XDG_STATE_HOME": str(tmp_path / "state")}
    processes.ros2_run("hammer_control", "hmi", "--ros-args", "-p", "port:=0", env=env)
    url: dict[str, str] = {}
    diagnostics = caller.node.create_subscription(
        DiagnosticArray, Topics.DIAGNOSTICS,
        lambda msg: url.update({kv.key: kv.value for s in msg.status if s.name == Nodes.HMI
                                for kv in s.values if kv.key == "url" and kv.value}),
        topic_qos(Topics.DIAGNOSTICS))
    assert spin_until(caller.executor, lambda: "url" in url, 60.0), "the hmi reported no url"
    caller.node.destroy_subscription(diagnostics)
    caller.hear(3)  # and the hmi's
    request = urllib.request.Request(url["url"] + "api/arm", data=b"{}", method="POST",
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as response:
        answer = json.loads(response.read())
    assert answer["ok"] is False  # no state to arm on
    entry = caller.entry(command="arm", source=hmi_source("anonymous"))
    assert (entry.result, entry.reason) == ("refused", answer["message"])
    entry = caller.entry(command="arm", source=Nodes.HMI)  # the controller's row of the same call
    assert (entry.result, entry.reason) == ("refused", answer["message"])


def audited_probe(caller, name: str, message: str):
    """A node ``name`` of the caller's executor serving an audited Trigger ``/<name>/poke``
    that answers success with ``message``: the node, its report and its trail."""
    server = rclpy.create_node(name, context=caller.node.context)
    caller.executor.add_node(server)
    report = DiagnosticReport(name)
    trail = AuditTrail(server, report)

    def answer(request, response):
        response.success, response.message = True, message
        return response

    trail.serve(Trigger, f"/{name}/poke", answer)
    return server, report, trail


def test_a_caller_the_graph_cannot_name_is_recorded_as_unknown_and_counted(caller, monkeypatch):
    server, report, trail = audited_probe(caller, "audit_probe", "done")
    monkeypatch.setattr(server, "get_subscriptions_info_by_topic", lambda *args, **kwargs: [])
    # The probe's publisher matched with the caller's subscription (the only one on the domain):
    # a count of the caller's publishers might still include the hmi of the test before.
    assert spin_until(caller.executor, lambda: trail._publisher.get_subscription_count() >= 1, WAIT_S)
    assert caller.call(Trigger, "/audit_probe/poke", Trigger.Request()).success
    entry = caller.entry(command="poke")  # after RESOLVE_WINDOW_S of looking
    assert (entry.source, entry.result, entry.reason) == (UNKNOWN_SOURCE, "accepted", "done")
    assert report.counters["audit_sources_unknown"] == 1 and report.counters["audit_entries"] == 1
    assert RESOLVE_WINDOW_S < WAIT_S


def test_a_forged_answer_event_is_refused_counted_and_leaves_no_row(caller):
    """Any process can publish on a service's _service_event topic: an answer event that no
    answer of the server's made is refused and counted, and no audit row comes of it; the
    server's own answers are still recorded after it."""
    from service_msgs.msg import ServiceEventInfo

    server, report, trail = audited_probe(caller, "audit_forgery_probe", "poked")
    name = "/audit_forgery_probe/poke"
    forger = caller.node.create_publisher(Trigger.Event, name + "/_service_event", 10)
    assert spin_until(caller.executor, lambda: forger.get_subscription_count() >= 1, WAIT_S)
    assert spin_until(caller.executor, lambda: trail._publisher.get_subscription_count() >= 1, WAIT_S)
    for event_type in (ServiceEventInfo.REQUEST_RECEIVED, ServiceEventInfo.RESPONSE_SENT):
        event = Trigger.Event()
        event.info.event_type, event.info.sequence_number = event_type, 7
        event.info.client_gid = list(range(16))
        (event.request if event_type == ServiceEventInfo.REQUEST_RECEIVED else event.response).append(
            Trigger.Request() if event_type == ServiceEventInfo.REQUEST_RECEIVED
            else Trigger.Response(success=True, message="forged"))
        forger.publish(event)
    assert spin_until(caller.executor, lambda: report.counters["audit_events_refused"] >= 1, WAIT_S)
    assert caller.call(Trigger, name, Trigger.Request()).success
    entry = caller.entry(command="poke")
    assert (entry.source, entry.reason) == (CALLER, "poked")
    assert not [e for e in caller.entries if e.reason == "forged"]
    assert report.counters["audit_entries"] == 1 and report.counters["audit_events_refused"] == 1
    caller.executor.remove_node(server)
    server.destroy_node()


# ---------------------------------------------------------------------- plain Python
def test_an_entry_keeps_to_the_contract_whatever_it_is_given():
    entry = audit_entry(-1.0, "hmi:\nmallory", Command("set\tparameters", {
        "gain": math.inf, "blob": b"\x00\x01", "nested": {"x": [math.nan]}}, False, "x" * 5000))
    assert AuditEntry.from_json(entry.to_json()) == entry
    assert entry.stamp_s == 0.0 and entry.source == "hmi:?mallory" and entry.command == "set?parameters"
    assert entry.arguments == {"gain": "inf", "blob": [0, 1], "nested": {"x": ["nan"]}}
    assert len(entry.reason) == MAX_REASON_CHARS and entry.result == "refused"
    huge = audit_entry(1.0, CALLER, Command("planner", {f"k{i}": "v" * 900 for i in range(40)}, True))
    assert list(huge.arguments) == ["not_recorded"] and huge.result == "accepted"


def test_sources_and_parameter_answers_are_worded_for_a_reader():
    assert source_name("hmi", "/") == "hmi" and source_name("hmi", "/cell") == "/cell/hmi"
    assert source_name("_NODE_NAME_UNKNOWN_", "_NODE_NAMESPACE_UNKNOWN_") is None
    assert hmi_source("") == "hmi:anonymous" and hmi_source("alice") == "hmi:alice"
    assert parameters_answer(["a", "b"], [SetResult(True, ""), SetResult(True, "")]) == (True, "")
    assert parameters_answer(["a", "b"], [SetResult(True, ""), SetResult(False, "too big")]) == (
        False, "b: too big (accepted: a)")
