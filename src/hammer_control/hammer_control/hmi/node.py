"""``hmi``: the operator's monitoring and control page, served on localhost.

The upper computer of the cell: ram height against its reference, valve current and servo
position live; the blow log with its rate and the forge-to-pass progress; the controller's
state and every node's diagnostics; arm, estop, the planner's program, strike. It talks
to the cell only through the contract (the services, planner parameters and topics of
hammer_msgs_py, through CellClient), so it can do nothing that cellctl or the ROS CLI
cannot. Its estop button is a service call, not a safety device.
"""
from __future__ import annotations

import argparse
import collections
import concurrent.futures
import json
import os
import queue
import sys
import time
from typing import Any, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from hammer_msgs_py import ContractError, Nodes, Services, Topics
from hammer_msgs_py.adapters import ControllerStatus
from hammer_msgs_py.audit_trail import AuditTrail, Command, hmi_source
from hammer_msgs_py.diagnostics import OK, WARN, DiagnosticReport, status_counters
from hammer_msgs_py.parameters import declare, defaults
from hammer_msgs_py.params_hmi import HMI_PARAMS
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import AUDIT_ACCEPTED
from hammer_msgs_py.runtime import attach_diagnostics, close_node, init_ros, make_executor, parse_args

from hammer_control.hmi.cell_client import CellClient
from hammer_control.hmi import page_model as core
from hammer_control.hmi.server import PageRefused, page_server

# The page yields to the cell's own processes when the CPUs are short: at this niceness a
# busy planner (normal priority, nice 0) gets about three times the hmi's share. The hmi
# needs about as much CPU as the planner at rest (it takes every controller status).
HMI_NICENESS = 5
# Highest sample rate of the contract: the history buffer holds history_s at this rate.
MAX_SAMPLE_RATE_HZ = 1000.0
# How often the planner's parameters are read again (someone may set them with the CLI).
PLANNER_REFRESH_S = 2.0
# Longest a service call made for the page may wait (the page shows "no answer" then).
CALL_TIMEOUT_S = 5.0
TRIGGERS = {"estop": Services.ESTOP, "reset": Services.RESET, "strike": Services.STRIKE,
            "stop": Services.STOP}


class _PageClient(CellClient):
    """CellClient that tells the node when a blow or a diagnostics report came in."""

    def __init__(self, node: Node, executor: Executor, changed: set[str]) -> None:
        super().__init__(node, executor)
        self._changed = changed

    def _on_blow(self, msg: Float64MultiArray) -> None:
        super()._on_blow(msg)
        self._changed.add("blows")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        super()._on_diagnostics(msg)
        self._changed.add("diagnostics")


class HmiNode(Node):
    def __init__(self) -> None:
        super().__init__(Nodes.HMI)
        self.values = declare(self, HMI_PARAMS, on_change=self._on_parameters)
        self.report = DiagnosticReport(Nodes.HMI)
        self.batcher = core.SampleBatcher()
        self.history: collections.deque = collections.deque(
            maxlen=int(self.values["history_s"] * MAX_SAMPLE_RATE_HZ))
        self.commands: queue.SimpleQueue = queue.SimpleQueue()
        self.changed: set[str] = set()
        self.planner: dict[str, Any] = {}
        self._planner_read_s = -float("inf")
        self.client: CellClient | None = None
        # An engineer's changes of the controller's parameters (the planner's go through
        # CellClient.set_planner), as `ros2 param set` would make them.
        self._controller_parameters = self.create_client(
            SetParametersAtomically, f"/{Nodes.CONTROLLER}/set_parameters_atomically")
        # The page's commands with their user on /hammer/audit (hammer_msgs_py.audit_trail); the
        # server's hook queues them for the ROS thread (run_commands publishes them).
        self.audit = AuditTrail(self, self.report)
        self._audit_entries: queue.SimpleQueue = queue.SimpleQueue()
        # PageRefused: no account on an address beyond loopback, or TLS half given.
        self.server = page_server(self.values, self.submit, self._blow_log_csv, audit=self.audit_command)
        self.create_subscription(Float64MultiArray, Topics.CONTROLLER_STATUS, self._on_status,
                                 topic_qos(Topics.CONTROLLER_STATUS), raw=True)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.values["push_period_s"], self._push, clock=wall)
        attach_diagnostics(self, self._reports, self.values["diagnostics_period_s"])

    def _on_parameters(self, accepted: dict[str, Any]) -> None:
        self.values.update(accepted)  # status_timeout_s, the one a running node takes
        return None

    def attach(self, executor: Executor) -> None:
        """The contract's client, spun by ``executor`` (it waits for service answers)."""
        self.client = _PageClient(self, executor, self.changed)

    @property
    def _attached_client(self) -> CellClient:
        """The contract's client, for the work that starts only once :meth:`attach` ran."""
        assert self.client is not None, "HmiNode.attach() first"
        return self.client

    # ------------------------------------------------------------------ from the cell
    def _on_status(self, raw: bytes) -> None:
        try:
            status = ControllerStatus.from_bytes(raw)
        except ContractError as err:
            self.report.count("statuses_refused")
            self.get_logger().warning(f"controller status refused: {err}", throttle_duration_sec=5.0)
            return
        self.report.count("statuses")
        self.batcher.add(status, time.monotonic())
        self.history.append((status.sample_time_s, status.measured_m, status.reference_m,
                             status.output_ma, status.servo_measured_m))

    def _safety(self) -> str | None:
        status = self.client.diagnostics.get(Nodes.CONTROLLER) if self.client else None
        return None if status is None else status_counters(status).get("safety")

    def _push(self) -> None:
        if self.client is None:
            return
        if self.server.client_count == 0:  # nobody to draw them: no JSON (a page that
            self.batcher.take()            # connects gets the history in its snapshot)
            return
        tick = core.tick_message(self.batcher, time.monotonic(), self.values["status_timeout_s"],
                                 self._safety(), core.now_wall_s())
        self.server.broadcast(json.dumps(tick))
        if "diagnostics" in self.changed:
            self.changed.discard("diagnostics")
            self.server.broadcast(self._diagnostics_text())
        if "blows" in self.changed:
            self.changed.discard("blows")
            self.server.broadcast(self._blows_text())
        self.report.count("pushes")

    def _diagnostics_text(self) -> str:
        return json.dumps({"type": "diagnostics", "nodes": core.diagnostics_rows(self._attached_client.diagnostics)})

    def _blows_text(self) -> str:
        return json.dumps(core.blows_message(self._attached_client.blows, self.planner))

    def _planner_text(self) -> str:
        return json.dumps({"type": "planner", "values": self.planner})

    def _blow_log_csv(self) -> str:
        return core.blow_log_csv(list(self.client.blows) if self.client else [])

    # ------------------------------------------------------------------ from the page
    def submit(self, command: str, payload: dict) -> concurrent.futures.Future:
        """From the web thread: run ``command`` in the ROS thread; the future has its answer."""
        future: concurrent.futures.Future = concurrent.futures.Future()
        self.commands.put((command, payload, future))
        return future

    def audit_command(self, user: str, command: str, arguments: dict, result: str, reason: str) -> None:
        """The server's audit hook (server.CommandAudit), from the web thread: what ``user``
        of the page did, stamped now, published by the ROS thread as from ``hmi:<user>``."""
        entry = Command(command, dict(arguments), result == AUDIT_ACCEPTED, reason)
        self._audit_entries.put((hmi_source(user), entry, self.get_clock().now().nanoseconds * 1e-9))

    def run_commands(self) -> None:
        """In the ROS thread, between executor spins: the page's commands, in order; then the
        audit entries the server handed over."""
        while True:
            try:
                command, payload, future = self.commands.get_nowait()
            except queue.Empty:
                break
            try:
                result = self._run(command, payload)
            except Exception as err:  # the page gets the reason; the node goes on
                result = (False, f"{command}: {type(err).__name__}: {err}")
            if command != "snapshot":
                self.report.count("commands")
                if not result[0]:
                    self.report.count("commands_refused")
                self.get_logger().info(f"page: {command} {payload or ''} -> "
                                       f"{'ok' if result[0] else 'failed'}: {result[1]}")
            future.set_result(result)
        while True:
            try:
                source, entry, stamp_s = self._audit_entries.get_nowait()
            except queue.Empty:
                break
            self.audit.record(source, entry, stamp_s)
        if time.monotonic() - self._planner_read_s > PLANNER_REFRESH_S:
            self._refresh_planner()

    def _run(self, command: str, payload: dict) -> tuple[bool, str] | list[str]:
        """A command's (ok, message); the snapshot's JSON texts for ``snapshot``."""
        client = self._attached_client
        if command == "snapshot":
            return self._snapshot()
        if command in ("arm", "disarm"):
            return client.set_armed(command == "arm", CALL_TIMEOUT_S)
        if command in TRIGGERS:
            return client.trigger(TRIGGERS[command], CALL_TIMEOUT_S)
        if command == "planner":
            try:
                request = core.planner_request(payload)
            except ValueError as err:
                return False, str(err)
            if not request:
                return False, "nothing to set: every field is blank"
            ok, reason = client.set_planner(CALL_TIMEOUT_S, **request)
            self._refresh_planner()
            if ok:
                return True, "set " + ", ".join(f"{k}={v}" for k, v in request.items())
            # rclpy's type refusal does not name the field: say which text was not a number.
            texts = [f"{k}={v!r} is not a number" for k, v in request.items()
                     if isinstance(v, str) and not isinstance(core.PLANNER_SPECS[k].default, str)]
            return False, f"refused: {reason}" + (f" ({'; '.join(texts)})" if texts else "")
        if command == "parameters":  # the engineer's form: one parameter of the controller or planner
            try:
                node_name, values = core.parameter_request(payload)
            except ValueError as err:
                return False, str(err)
            if node_name == Nodes.PLANNER:
                ok, reason = client.set_planner(CALL_TIMEOUT_S, **values)
                self._refresh_planner()
            else:
                ok, reason = self._set_controller(values)
            setting = ", ".join(f"{k}={v!r}" for k, v in values.items())
            return (True, f"{node_name}: set {setting}") if ok else (False, f"{node_name}: refused: {reason}")
        return False, f"unknown command {command!r}"

    def _set_controller(self, values: dict[str, Any]) -> tuple[bool, str]:
        """Set controller parameters together, through its own parameter service."""
        service, cell = self._controller_parameters, self._attached_client
        if not cell.wait(service.service_is_ready, CALL_TIMEOUT_S):
            return False, "the controller's parameter service is not available"
        future = service.call_async(SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
        if not cell.wait(future.done, CALL_TIMEOUT_S):
            return False, "no answer from the controller's parameter service"
        result = future.result().result
        return result.successful, result.reason

    def _refresh_planner(self) -> None:
        self._planner_read_s = time.monotonic()
        values = self._attached_client.planner_parameters(core.PLANNER_READ, timeout_s=0.5)
        if values and values != self.planner:
            self.planner = values
            self.server.broadcast(self._planner_text())
            self.server.broadcast(self._blows_text())  # the progress bar reads the target

    def _snapshot(self) -> list[str]:
        """What a page that just connected needs: config, planner, diagnostics, blows and
        the plots' history."""
        config = core.config_message(self.values["history_s"], self.values["status_timeout_s"])
        newest = self.history[-1][0] if self.history else 0.0
        rows = [r for r in self.history if r[0] >= newest - self.values["history_s"]]
        history = {"type": "history", "samples": {
            name: [round(r[i], 7) for r in rows] for i, name in enumerate(core.SampleBatcher.SERIES)}}
        return [json.dumps(config), self._planner_text(), self._diagnostics_text(),
                self._blows_text(), json.dumps(history)]

    # ------------------------------------------------------------------ diagnostics
    def _reports(self) -> list[DiagnosticReport]:
        r = self.report
        r.values["url"] = self.server.url if self.server.port is not None else ""
        r.values["pages_connected"] = str(self.server.client_count)
        r.counters["pages_dropped"] = self.server.dropped_clients
        r.counters["requests_refused"] = self.server.requests_refused
        r.counters.update(self.server.counters)  # log-ins, sessions and roles refusing
        r.values["access"] = self.server.access()
        if self.client is not None:
            r.counters["blows"] = len(self.client.blows)
            r.counters["blows_refused"] = self.client.blows_refused
        age = self.batcher.status_age_s(time.monotonic())
        if age is None or age > self.values["status_timeout_s"]:
            r.set(WARN, "no controller status" if age is None else f"no controller status for {age:.1f} s")
        else:
            r.set(OK, f"serving {r.values['url']}, {self.server.client_count} page(s) connected")
        return [r]


def _add_arguments(_parser: argparse.ArgumentParser) -> None:
    pass  # everything is a ROS parameter


def main(argv: Sequence[str] | None = None) -> int:
    hmi = defaults(HMI_PARAMS)
    description = (f"The operator's monitoring and control page, on http://{hmi['bind_address']}:"
                   f"{hmi['port']}/ by default (parameters: "
                   + ", ".join(f"{p.name} [{p.unit or '-'}] {p.default}" for p in HMI_PARAMS)
                   + "; docs/HMI.md). Its ESTOP button is not a safety device.")
    _args, argv = parse_args("hmi", description, argv, _add_arguments)
    os.nice(HMI_NICENESS)
    stop = init_ros(argv)
    node = None
    try:
        try:
            node = HmiNode()
        except ContractError as err:
            print(f"hmi: refused parameter: {err}", file=sys.stderr)
            return 2
        except PageRefused as err:
            print(f"hmi: {err}", file=sys.stderr)
            return 2
        executor = make_executor()
        executor.add_node(node)
        node.attach(executor)
        try:
            url = node.server.start()
        except OSError as err:
            print(f"hmi: cannot serve the page on {node.values['bind_address']}:"
                  f"{node.values['port']}: {err.strerror or err} (another program on that port? "
                  "set another with --ros-args -p port:=N)", file=sys.stderr)
            return 1
        node.get_logger().info(f"operator page: {url} ({node.server.access()})")
        while rclpy.ok() and not stop.requested:
            executor.spin_once(timeout_sec=0.01)
            node.run_commands()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.server.stop()
            close_node(node)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
