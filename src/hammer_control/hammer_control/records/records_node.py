"""The records node (``records``): the cell's forging records into a database.

Subscribes ``/hammer/planner/jobs`` (JobEvent), ``/hammer/blows`` (BlowReport),
``/hammer/audit`` (AuditEntry) and ``/diagnostics``; records_keeper decides which rows they
make (the open job, alarms) and records_store's writer commits each row as it comes, on a
thread of its own.  A message the contract refuses is counted and its reason reported on
/diagnostics; it is not written.  A database that cannot be reached is reported as ERROR
on /diagnostics with the reason while the node keeps running and holds up to
``buffer_rows`` rows in memory, written once the database is back (beyond that: dropped,
and counted).  docs/RECORDS.md.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Callable, Sequence, TypeVar

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, String

from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.diagnostics import ERROR, LEVEL_NAMES, OK, WARN, DiagnosticReport, level_of
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Nodes, Topics
from hammer_msgs_py.parameters import declare
from hammer_msgs_py.params_records import RECORDS_PARAMS, records_url
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import MAX_NAME_CHARS, AuditEntry, JobEvent
from hammer_msgs_py.runtime import attach_diagnostics, destroyed_if_init_fails, run_node

from hammer_control.records.records_keeper import RecordKeeper, StatusSeen
from hammer_control.records.records_store import RecordsWriter, Row, WriterStatus, redacted_url

_COUNTERS = ("job_events", "job_events_refused", "blows", "blows_refused", "audit_entries", "audit_refused",
             "diagnostics", "diagnostics_refused", "alarms", "refusals")
WRITER_CLOSE_TIMEOUT_S = 5.0

Decoded = TypeVar("Decoded")


@destroyed_if_init_fails
class RecordsNode(Node):
    parameter_refusals: dict[str, int]  # set by declare()

    def __init__(self, *, context: Context | None = None, parameter_overrides: list[Parameter] | None = None,
                 node_name: str = Nodes.RECORDS) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.report = DiagnosticReport(name=f"{self.get_name()}: forging records")
        for counter in _COUNTERS:
            self.report.counters[counter] = 0
        self.last_refusal = ""
        self.values: dict[str, Any] = declare(self, RECORDS_PARAMS)
        self.url = records_url(self.values)
        self.keeper = RecordKeeper(self.report.name)
        self.writer = RecordsWriter(self.url, buffer_rows=int(self.values["buffer_rows"]),
                                    retry_period_s=float(self.values["retry_period_s"]))
        # Job events made first: a single-threaded executor takes ready subscriptions in that
        # order, so a busy node still takes a job's start before its first blow (the events
        # executor takes them as they came).  A last blow taken after its job's end goes on
        # that job all the same (records_keeper.LATE_BLOW_S).
        self.create_subscription(String, Topics.JOBS, self._on_job_event, topic_qos(Topics.JOBS))
        self.create_subscription(Float64MultiArray, Topics.BLOWS, self._on_blow, topic_qos(Topics.BLOWS), raw=True)
        self.create_subscription(String, Topics.AUDIT, self._on_audit, topic_qos(Topics.AUDIT))
        self.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self._on_diagnostics,
                                 topic_qos(Topics.DIAGNOSTICS))
        self.writer.start()
        self.publish_diagnostics = attach_diagnostics(self, self._reports, self.values["diagnostics_period_s"])

    # ------------------------------------------------------------------ internals
    def _stamp_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _refuse(self, counter: str, reason: str) -> None:
        self.report.count(counter)
        self.last_refusal = reason
        self.get_logger().warning(reason, throttle_duration_sec=1.0)

    def _decoded(self, decode: Callable[[], Decoded], refused: str, what: str) -> Decoded | None:
        try:
            return decode()
        except ContractError as err:
            self._refuse(refused, f"{what} refused: {err}")
            return None

    def _put(self, rows: Sequence[Row]) -> None:
        for row in rows:
            self.writer.put(row)

    def _reports(self) -> list[DiagnosticReport]:
        r = self.report
        s: WriterStatus = self.writer.status()
        r.counters["parameters_refused"] = self.parameter_refusals["refused"]
        for key in ("written", "dropped", "rejected", "pending"):
            r.counters[f"rows_{key}"] = getattr(s, key)
        r.counters["database_errors"] = s.database_errors
        r.counters["connections"] = s.connections
        held = f"{s.pending} rows in memory (up to {self.writer.buffer_rows})"
        if not s.connected:
            r.set(ERROR, f"database unreachable: {s.reason}; {held}, {s.dropped} dropped")
        elif s.dropped or s.rejected:
            r.set(WARN, f"writing; {s.dropped} rows dropped, {s.rejected} rejected (last: {s.last_rejection})")
        elif self.last_refusal:
            r.set(WARN, f"writing; last refusal: {self.last_refusal}")
        else:
            r.set(OK, f"writing ({held})")
        r.values["url"] = redacted_url(self.url)
        r.values["open_job"] = (self.keeper.open_job_id or "none") if self.keeper.seen_job_event \
            else "the one the database holds open (no job event seen yet)"
        r.values["last_refusal"] = self.last_refusal
        r.values["last_rejection"] = s.last_rejection
        return [r]

    # ------------------------------------------------------------------ messages
    def _on_job_event(self, msg: String) -> None:
        event = self._decoded(lambda: JobEvent.from_msg(msg), "job_events_refused", "job event")
        if event is None:
            return
        self.report.count("job_events")
        self._put(self.keeper.job_event(event, time.monotonic()))

    def _on_blow(self, raw: bytes) -> None:
        blow = self._decoded(lambda: BlowReport.from_bytes(raw), "blows_refused", "blow report")
        if blow is None:
            return
        self.report.count("blows")
        self._put([self.keeper.blow(blow, self._stamp_s(), time.monotonic())])

    def _on_audit(self, msg: String) -> None:
        entry = self._decoded(lambda: AuditEntry.from_msg(msg), "audit_refused", "audit entry")
        if entry is None:
            return
        self.report.count("audit_entries")
        rows = self.keeper.audit(entry)
        self.report.count("refusals", len(rows) - 1)
        self._put(rows)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        seen = []
        for status in msg.status:
            try:
                level = level_of(status)
            except (TypeError, ValueError, IndexError):
                level = -1
            if level not in LEVEL_NAMES or not status.name:
                self._refuse("diagnostics_refused",
                             f"diagnostic status refused: {status.name[:MAX_NAME_CHARS]!r} level {status.level!r}: "
                             f"expected a name and a level of {sorted(LEVEL_NAMES)}")
                continue
            seen.append(StatusSeen(status.name[:MAX_NAME_CHARS], level, status.message))
        self.report.count("diagnostics")
        rows = self.keeper.diagnostics(seen, self._stamp_s())
        self.report.count("alarms", len(rows))
        self._put(rows)

    # ------------------------------------------------------------------ shutdown
    def close(self) -> WriterStatus:
        """Write what is queued (while the database answers, within a bound), then stop."""
        return self.writer.close(WRITER_CLOSE_TIMEOUT_S)


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(lambda args: RecordsNode(), prog="records",
                    description="Forging records: each job the planner runs (/hammer/planner/jobs), its "
                                "blows (/hammer/blows), alarms (/diagnostics) and the operator's commands "
                                "(/hammer/audit) into a database (SQLite or PostgreSQL; docs/RECORDS.md).",
                    argv=argv, unique_name=Nodes.RECORDS)


if __name__ == "__main__":
    sys.exit(main())
