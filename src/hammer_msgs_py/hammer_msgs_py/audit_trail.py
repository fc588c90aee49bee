"""The audit trail: every command a node serves, accepted or refused, on /hammer/audit with its source.

A node that serves commands (the controller: arm, disarm, estop, reset; the planner: strike,
stop; both: parameter sets) publishes one :class:`AuditEntry` for every request it answers,
naming the node that sent it; the hmi publishes its own for every command the page's user
gives, with source ``hmi:<user>`` (:meth:`AuditTrail.record`).  docs/HMI.md, "Audit trail".

Naming the caller.  A ROS request carries no caller name, and rclpy gives neither the
callback nor ``send_response``'s header (``rmw_request_id_t``: its sequence number only) the
client's id, so the source is read off the graph (verified with rmw_fastrtps_cpp, the rmw
of the registries' ROS wheels):

- service introspection (``Service.configure_introspection``, CONTENTS): rcl publishes a
  REQUEST_RECEIVED event with the request when the service takes it and a RESPONSE_SENT
  event with the answer when it goes out, on ``<service>/_service_event``; both carry the
  client's id (``info.client_gid``) and the request's sequence number, which pair them,
  whenever the answer goes (at once, or after a wait: hammer_msgs_py.service_wait);
- that id is the gid of the client's response reader on the DDS topic ``rr/<service>Reply``
  (not of its request writer on ``rq/<service>Request``, whose gid differs in the entity
  id), and ``Node.get_subscriptions_info_by_topic(topic, no_mangle=True)`` gives each such
  reader's ``endpoint_gid`` with its node's name.

The callback looks the service's clients up as it answers (a client is on the graph while
it waits for its answer, and a name seen then is kept for when the events come, a spin
later, when a quick client such as ``cellctl`` may have gone).  A client the graph cannot
name yet (the discovery of a process that has just started lags under load: rmw then
reports ``_NODE_NAME_UNKNOWN_``) is looked up again every RETRY_PERIOD_S for
RESOLVE_WINDOW_S; after that the entry's source is UNKNOWN_SOURCE, counted as
``audit_sources_unknown`` on /diagnostics.

The rows are as trustworthy as the graph: any process on the domain can call a service, and
publish on /hammer/audit, under any node name (the registries' Fast DDS has no DDS Security).

The entry building is plain Python (loads without ROS); rclpy and the ROS message packages
are imported where :class:`AuditTrail` uses them.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Iterable, Protocol, Sequence

from hammer_msgs_py.diagnostics import DiagnosticReport
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Topics
from hammer_msgs_py.records_messages import (AUDIT_ACCEPTED, AUDIT_REFUSED, HMI_SOURCE_PREFIX,
                                             MAX_NAME_CHARS, MAX_REASON_CHARS, AuditEntry)

if TYPE_CHECKING:  # annotations only: the entry building loads without ROS
    from rclpy.node import Node
    from rclpy.service import Service
    from rclpy.timer import Timer

UNKNOWN_SOURCE = "unknown"  # the caller could not be named (docs/HMI.md, "Audit trail")
ANONYMOUS_USER = "anonymous"  # the page's user while the page has no accounts
# How long a client the graph cannot name yet is looked for again, and how often (wall time).
RESOLVE_WINDOW_S = 2.0
RETRY_PERIOD_S = 0.1
# Clients' names kept per service (a name outlives its client), and requests kept waiting for
# their answer's event (one that never comes: its callback failed).
MAX_KNOWN = 256
MAX_OPEN_REQUESTS = 64
# What rmw reports for an endpoint whose node it has not learnt yet (rmw_dds_common).
_UNNAMED_NODE = "_NODE_NAME_UNKNOWN_"
SERVICE_EVENT_SUFFIX = "/_service_event"  # rcl's introspection topic: <service>/_service_event
COUNTERS = ("audit_entries", "audit_sources_unknown", "audit_errors", "audit_events_refused")
# The parameter services that change a node's parameters (rclpy's ParameterService).
PARAMETER_SETTERS = ("set_parameters", "set_parameters_atomically")
SET_PARAMETERS_COMMAND = "set_parameters"


# ---------------------------------------------------------------------- entries (plain Python)
@dataclass(frozen=True)
class Command:
    """One command as the audit records it: its name and arguments, accepted or not, and the
    answer's text (why it was refused, or what was done)."""

    name: str
    arguments: dict[str, Any]
    accepted: bool
    reason: str = ""


def hmi_source(user: str) -> str:
    """The source of a command the page's ``user`` gave (``anonymous`` when there is none)."""
    return f"{HMI_SOURCE_PREFIX}{user or ANONYMOUS_USER}"


def source_name(node_name: str, namespace: str) -> str | None:
    """How a node is named as a source: its name, with its namespace when it is not the root
    one (``/cell/hmi``); None while rmw does not know the endpoint's node."""
    if not node_name or node_name == _UNNAMED_NODE:
        return None
    ns = namespace.rstrip("/")
    return f"{ns}/{node_name}" if ns else node_name


class Endpoint(Protocol):
    """A graph endpoint as rclpy's TopicEndpointInfo gives it (or a test's stand-in)."""

    @property
    def node_name(self) -> str: ...

    @property
    def node_namespace(self) -> str: ...

    @property
    def endpoint_gid(self) -> Sequence[int]: ...


def gid_bytes(gid: Iterable[int] | bytes) -> bytes:
    """A gid (a list of ints from the graph, a uint8 array from an event) as bytes."""
    return bytes(bytearray(gid))


def clients_by_gid(endpoints: Iterable[Endpoint]) -> dict[bytes, str | None]:
    """The source name of each client's response reader, by the reader's gid."""
    return {gid_bytes(e.endpoint_gid): source_name(e.node_name, e.node_namespace) for e in endpoints}


def reply_topic(service: str) -> str:
    """The DDS topic of ``service``'s clients' response readers (ROS's DDS names)."""
    return f"rr{service}Reply"


def command_name(service: str) -> str:
    """A service's command: the last part of its name (``/hammer/planner/strike``: strike)."""
    return service.rstrip("/").rsplit("/", 1)[-1]


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _printable(text: str, limit: int) -> str:
    return _cut("".join(c if c.isprintable() else "?" for c in text), limit) or "?"


def json_safe(value: Any, depth: int = 0) -> Any:
    """``value`` as the JSON an entry's arguments may hold: bytes and arrays as lists,
    NaN and infinity as their text, long strings cut, anything else as its text."""
    if depth > 6:
        return "..."
    if hasattr(value, "tolist"):  # numpy arrays and scalars, array.array
        value = value.tolist()
    if value is None or isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return _cut(value, MAX_REASON_CHARS)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, dict):
        return {_printable(str(k), MAX_NAME_CHARS): json_safe(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item, depth + 1) for item in value]
    return _cut(str(value), MAX_REASON_CHARS)


def audit_entry(stamp_s: float, source: str, command: Command) -> AuditEntry:
    """The entry for ``command``, one the contract accepts whatever came in: the source and
    reason kept to their bounds, arguments that cannot be recorded replaced by why."""
    result = AUDIT_ACCEPTED if command.accepted else AUDIT_REFUSED
    stamp = stamp_s if math.isfinite(stamp_s) and stamp_s >= 0.0 else 0.0
    source = _printable(source, MAX_NAME_CHARS)
    name = _printable(command.name, MAX_NAME_CHARS)
    reason = _cut(command.reason, MAX_REASON_CHARS)
    entry = AuditEntry(stamp, source, name, json_safe(command.arguments), result, reason)
    try:
        entry.to_json()
    except ContractError as err:
        entry = AuditEntry(stamp, source, name,
                           {"not_recorded": _cut(f"arguments not recordable: {err}", MAX_REASON_CHARS)},
                           result, reason)
    return entry


def message_fields(msg: Any) -> dict[str, Any]:
    """A ROS message's fields by name (a request's arguments)."""
    return {name: getattr(msg, name) for name in msg.get_fields_and_field_types()}


def answer_of(response: Any) -> tuple[bool, str]:
    """(accepted, reason) of a std_srvs answer (SetBool, Trigger: success, message)."""
    return bool(response.success), str(response.message)


@dataclass(frozen=True)
class SetResult:
    """One parameter's outcome, as rcl_interfaces' SetParametersResult has it."""

    successful: bool
    reason: str


def parameters_answer(names: Sequence[str], results: Sequence[SetResult]) -> tuple[bool, str]:
    """(accepted, reason) of a parameter set: accepted when every parameter was; the reason
    names each refused one with its reason (and the accepted ones, if any)."""
    refused = [f"{name}: {r.reason}" for name, r in zip(names, results) if not r.successful]
    if not refused:
        return True, ""
    accepted = [name for name, r in zip(names, results) if r.successful]
    return False, "; ".join(refused) + (f" (accepted: {', '.join(accepted)})" if accepted else "")


# ---------------------------------------------------------------------- on a node (ROS)
# What an audited service's answer is recorded as: (request, response) -> Command.
Describe = Callable[[Any, Any], Command]


@dataclass
class _Answered:
    """A request answered, waiting for its caller to be named."""

    stamp_s: float
    command: Command
    gid: bytes  # the client's
    answered_s: float  # time.monotonic() when its answer's event came


class _Watch:
    """One audited service: its clients' names as last seen, and its requests whose answer
    has not come yet (by client gid and sequence number)."""

    def __init__(self, service: str, describe: Describe) -> None:
        self.service, self.describe = service, describe
        self.clients: dict[bytes, str | None] = {}
        self.requests: dict[tuple[bytes, int], Any] = {}
        # Answers this node's callback has made whose RESPONSE_SENT event has not come yet:
        # an answer event beyond them was not made here (published by another process).
        self.answers_due = 0

    def note_clients(self, clients: dict[bytes, str | None]) -> None:
        """Remember the clients now on the graph; a name, once known, outlives its client."""
        for gid, name in clients.items():
            if name is not None or gid not in self.clients:
                self.clients.pop(gid, None)
                self.clients[gid] = name  # newest last
        for gid in list(self.clients)[:max(0, len(self.clients) - MAX_KNOWN)]:
            del self.clients[gid]


class AuditTrail:
    """The audit trail of ``node``: its publisher on /hammer/audit and the audited services.
    Counts into ``report`` (the node's /diagnostics): ``audit_entries`` published,
    ``audit_sources_unknown`` among them, ``audit_errors`` (a request the audit failed to
    describe, or an entry it could not make; the service answered all the same),
    ``audit_events_refused`` (an answer event on a ``_service_event`` topic that no answer of
    this node's made: another process published it, or its request's event never came)."""

    def __init__(self, node: Node, report: DiagnosticReport) -> None:
        # Lazy: ROS (the entry building above loads without it); the QoS module loads rclpy.
        from rclpy.clock import Clock, ClockType
        from std_msgs.msg import String
        from hammer_msgs_py.qos import topic_qos

        self._node, self._report = node, report
        for counter in COUNTERS:
            report.counters.setdefault(counter, 0)
        self._publisher = node.create_publisher(String, Topics.AUDIT, topic_qos(Topics.AUDIT))
        self._unnamed: list[tuple[_Watch, _Answered]] = []
        # Runs only while a caller waits to be named (wall time: on simulated time too).
        self._timer: Timer = node.create_timer(RETRY_PERIOD_S, self._retry,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME),
                                               autostart=False)

    def _now_s(self) -> float:
        return float(self._node.get_clock().now().nanoseconds) * 1e-9

    # ------------------------------------------------------------------ entries
    def record(self, source: str, command: Command, stamp_s: float | None = None) -> AuditEntry | None:
        """Publish the entry of ``command`` from ``source`` now (stamped with this node's
        clock unless ``stamp_s`` is given); the entry, or None if it could not be made."""
        try:
            entry = audit_entry(self._now_s() if stamp_s is None else stamp_s, source, command)
            msg = entry.to_msg()
        except ContractError as err:  # never expected: audit_entry keeps to the contract
            self._report.count("audit_errors")
            self._node.get_logger().error(f"audit entry of {command.name} not published: {err}")
            return None
        self._publisher.publish(msg)
        self._report.count("audit_entries")
        if entry.source == UNKNOWN_SOURCE:
            self._report.count("audit_sources_unknown")
        return entry

    # ------------------------------------------------------------------ audited services
    def serve(self, srv_type: Any, name: str, callback: Callable[[Any, Any], Any],
              describe: Describe | None = None) -> Service:
        """``node.create_service(srv_type, name, callback)``, audited: each answer recorded
        as ``describe(request, response)`` (default: the service's command, the request's
        fields, the std_srvs answer's success and message)."""
        service = self._node.create_service(srv_type, name, callback)
        self.watch(service, describe)
        return service

    def watch_parameters(self) -> None:
        """Audit this node's parameter sets: its set_parameters and set_parameters_atomically
        services (rclpy's), command ``set_parameters`` with the values asked for."""
        prefix = self._node.get_fully_qualified_name().rstrip("/")
        setters = {f"{prefix}/{name}" for name in PARAMETER_SETTERS}
        for service in list(self._node.services):
            if service.service_name in setters:
                self.watch(service, _describe_parameter_set)

    def watch(self, service: Service, describe: Describe | None = None) -> None:
        """Audit an existing service of this node (see :meth:`serve`).  Its callback, as it
        is now, is wrapped to look the clients up as it answers; whatever wraps it later (a
        deferred answer: hammer_msgs_py.service_wait) keeps that."""
        # Lazy: ROS (the entry building above loads without it); the QoS module loads rclpy.
        from rclpy.service_introspection import ServiceIntrospectionState
        from service_msgs.msg import ServiceEventInfo
        from hammer_msgs_py.qos import EVENT_QOS

        name = service.service_name
        watch = _Watch(name, describe or _describe_answer(command_name(name)))
        answer = service.callback

        def audited(request: Any, response: Any) -> Any:
            answered = answer(request, response)
            watch.answers_due = min(watch.answers_due + 1, MAX_OPEN_REQUESTS)
            try:
                watch.note_clients(self._clients_now(name))
            except Exception as err:  # the audit never keeps a command from its answer
                self._report.count("audit_errors")
                self._node.get_logger().error(f"audit of {name}: no graph lookup: {type(err).__name__}: {err}")
            return answered

        def refuse(why: str) -> None:
            self._report.count("audit_events_refused")
            self._node.get_logger().warning(f"audit of {name}: an introspection event refused: {why}")

        def on_event(event: Any) -> None:
            # The topic is open to any process: an event must look as rcl makes them, and an
            # answer counts only against an answer this node made, with the request its own
            # event brought.  A client's events (REQUEST_SENT, RESPONSE_RECEIVED) are not ours.
            info = event.info
            key = (gid_bytes(info.client_gid), int(info.sequence_number))
            if info.event_type not in (ServiceEventInfo.REQUEST_SENT, ServiceEventInfo.REQUEST_RECEIVED,
                                       ServiceEventInfo.RESPONSE_SENT, ServiceEventInfo.RESPONSE_RECEIVED):
                refuse(f"event type {info.event_type} is none of rcl's")
            elif info.event_type == ServiceEventInfo.REQUEST_RECEIVED:
                if len(event.request) != 1:
                    refuse(f"a request event with {len(event.request)} requests, not 1")
                    return
                watch.requests[key] = event.request[0]
                for old in list(watch.requests)[:max(0, len(watch.requests) - MAX_OPEN_REQUESTS)]:
                    del watch.requests[old]  # never answered (its callback failed)
            elif info.event_type == ServiceEventInfo.RESPONSE_SENT:
                request = watch.requests.pop(key, None)
                if len(event.response) != 1:
                    refuse(f"an answer event with {len(event.response)} answers, not 1")
                elif watch.answers_due == 0:
                    refuse("no answer of this node's is due")
                elif request is None:
                    refuse("no request event with its client and sequence number")
                else:
                    watch.answers_due -= 1
                    self._answered(watch, request, event.response[0], key[0],
                                   info.stamp.sec + info.stamp.nanosec * 1e-9)

        service.callback = audited
        # The events go to this node's own subscription below, so the contract's event profile
        # serves both ends; nothing else of the cell reads them (``ros2 service echo`` may).
        service.configure_introspection(self._node.get_clock(), EVENT_QOS,
                                        ServiceIntrospectionState.CONTENTS)
        # Every generated service type has its Event type (rclpy annotates srv_type as a TypeVar).
        event_type: Any = getattr(service.srv_type, "Event")
        self._node.create_subscription(event_type, name + SERVICE_EVENT_SUFFIX, on_event, EVENT_QOS)

    def _answered(self, watch: _Watch, request: Any, response: Any, gid: bytes, stamp_s: float) -> None:
        try:
            command = watch.describe(request, response)
        except Exception as err:  # still a row: what the answer says
            problem = f"{type(err).__name__}: {err}"
            self._report.count("audit_errors")
            self._node.get_logger().error(f"audit of {watch.service}: {problem}")
            command = Command(command_name(watch.service), {"not_recorded": problem},
                              bool(getattr(response, "success", False)), str(getattr(response, "message", "")))
        self._name(watch, _Answered(stamp_s, command, gid, time.monotonic()))

    # ------------------------------------------------------------------ naming the source
    def _clients_now(self, service: str) -> dict[bytes, str | None]:
        return clients_by_gid(self._node.get_subscriptions_info_by_topic(reply_topic(service),
                                                                          no_mangle=True))

    def _name(self, watch: _Watch, answered: _Answered) -> None:
        source = watch.clients.get(answered.gid)
        if source is None:
            watch.note_clients(self._clients_now(watch.service))
            source = watch.clients.get(answered.gid)
        if source is not None:
            self.record(source, answered.command, answered.stamp_s)
        elif time.monotonic() - answered.answered_s < RESOLVE_WINDOW_S:
            self._unnamed.append((watch, answered))
            if self._timer.is_canceled():
                self._timer.reset()
        else:
            self._node.get_logger().warning(
                f"audit: the caller of {watch.service} ({answered.command.name}) has no name on the "
                f"graph (client gid {answered.gid.hex()}): recorded as {UNKNOWN_SOURCE!r}")
            self.record(UNKNOWN_SOURCE, answered.command, answered.stamp_s)

    def _retry(self) -> None:
        waiting, self._unnamed = self._unnamed, []
        for watch, answered in waiting:
            self._name(watch, answered)
        if not self._unnamed:
            self._timer.cancel()


def switch(on: str, off: str) -> Describe:
    """A std_srvs/SetBool service recorded as two commands: ``on`` for true, ``off`` for false."""
    def describe(request: Any, response: Any) -> Command:
        accepted, reason = answer_of(response)
        return Command(on if request.data else off, {"data": bool(request.data)}, accepted, reason)
    return describe


def _describe_answer(command: str) -> Describe:
    def describe(request: Any, response: Any) -> Command:
        accepted, reason = answer_of(response)
        return Command(command, json_safe(message_fields(request)), accepted, reason)
    return describe


def _describe_parameter_set(request: Any, response: Any) -> Command:
    """A set_parameters(_atomically) request: the values asked for, and each one's outcome."""
    from rclpy.parameter import parameter_value_to_python  # lazy: ROS (see AuditTrail)

    names = [p.name for p in request.parameters]
    arguments = {p.name: json_safe(parameter_value_to_python(p.value)) for p in request.parameters}
    if hasattr(response, "results"):  # set_parameters: one result per parameter
        results = [SetResult(bool(r.successful), str(r.reason)) for r in response.results]
        accepted, reason = parameters_answer(names, results)
    else:  # set_parameters_atomically: one for all
        accepted, reason = bool(response.result.successful), str(response.result.reason)
    return Command(SET_PARAMETERS_COMMAND, arguments, accepted, reason)
