"""Which rows the records' messages make (no ROS): the records node decodes and counts, this
decides.

It follows the planner's job events to know the open job: each blow goes on it, and so do
an alarm (a node's /diagnostics level rising to WARN or ERROR) and a refusal (an operator
command refused, from /hammer/audit) while it runs.  Until it has seen a job event (the
records node started, or restarted, mid-job) rows go on the job the database holds open
(records_store.OPEN_JOB).  The planner sends a program's last blow and its end on two
topics, which may arrive in either order: a blow that comes while no job is open, less than
``LATE_BLOW_S`` after a job ended, is that job's.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.diagnostics import ERROR, LEVEL_NAMES, OK, WARN
from hammer_msgs_py.records_messages import AUDIT_REFUSED, JOB_STARTED, MAX_REASON_CHARS, AuditEntry, JobEvent

from hammer_control.records.records_schema import ALARM, REFUSAL
from hammer_control.records.records_store import OPEN_JOB, AuditWrite, BlowRow, EventRow, JobRow, Row

LATE_BLOW_S = 2.0  # far below the shortest time between two programs (a strike needs a request)


@dataclass(frozen=True)
class StatusSeen:
    """One entry of a /diagnostics array, as the records need it."""

    name: str
    level: int
    message: str


class RecordKeeper:
    """From the decoded messages to the rows to write; ``now_s`` arguments are a monotonic
    clock (receipt order), ``stamp_s`` ones the records node's clock (s since the epoch)."""

    def __init__(self, own_status_name: str) -> None:
        self.own_status_name = own_status_name  # the records node's own /diagnostics entry: not an alarm
        self.open_job_id: str | None = None
        self.seen_job_event = False
        self._ended_job_id: str | None = None
        self._ended_at_s = float("-inf")
        self._levels: dict[str, int] = {}

    def _open_job(self) -> str | None:
        return self.open_job_id if self.seen_job_event else OPEN_JOB

    def job_event(self, event: JobEvent, now_s: float) -> list[Row]:
        self.seen_job_event = True
        if event.event == JOB_STARTED:
            self.open_job_id = event.job_id
        elif event.job_id == self.open_job_id:
            self.open_job_id = None
            self._ended_job_id, self._ended_at_s = event.job_id, now_s
        return [JobRow(event)]

    def blow(self, blow: BlowReport, stamp_s: float, now_s: float) -> Row:
        job = self._open_job()
        if job is None and self._ended_job_id is not None and now_s - self._ended_at_s < LATE_BLOW_S:
            job = self._ended_job_id  # its last blow, come after its end
        return BlowRow(job, blow, stamp_s)

    def audit(self, entry: AuditEntry) -> list[Row]:
        job = self._open_job()
        rows: list[Row] = [AuditWrite(entry, job)]
        if entry.result == AUDIT_REFUSED and job is not None:
            rows.append(EventRow(job, entry.stamp_s, REFUSAL, entry.source, "",
                                 f"{entry.command} refused: {entry.reason}"[:MAX_REASON_CHARS]))
        return rows

    def diagnostics(self, statuses: Iterable[StatusSeen], stamp_s: float) -> list[Row]:
        """An alarm for each status whose level rose to WARN or ERROR, while a job is open."""
        rows: list[Row] = []
        job = self._open_job()
        for status in statuses:
            if status.name == self.own_status_name:
                continue
            before = self._levels.get(status.name, OK)
            self._levels[status.name] = status.level
            if status.level in (WARN, ERROR) and status.level > before and job is not None:
                rows.append(EventRow(job, stamp_s, ALARM, status.name, LEVEL_NAMES[status.level],
                                     status.message[:MAX_REASON_CHARS]))
        return rows
