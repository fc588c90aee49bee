"""Which rows the records' messages make (records_keeper, no ROS, no database): the open job
each blow, alarm and refusal goes on, and alarms on a level's rise only."""
from __future__ import annotations

from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.diagnostics import ERROR, OK, WARN
from hammer_msgs_py.records_messages import AuditEntry, JobEvent, new_job_id

from hammer_control.records.records_keeper import LATE_BLOW_S, RecordKeeper, StatusSeen
from hammer_control.records.records_store import OPEN_JOB, AuditWrite, BlowRow, EventRow, JobRow

OWN = "records: forging records"
BLOW = BlowReport(0, 1.0, 9000.0, 8900.0, 0.8, 4.9, 0.17)


def job() -> JobEvent:
    return JobEvent(new_job_id(), "started", 1.7e9, "single", {}, "", "", 0.18, None)


def test_before_any_job_event_rows_go_on_the_job_the_database_holds_open():
    keeper = RecordKeeper(OWN)
    assert keeper.blow(BLOW, 1.0, 0.0).job_id == OPEN_JOB
    assert keeper.audit(AuditEntry(1.0, "controller", "arm"))[0].job_id == OPEN_JOB


def test_blows_go_on_the_open_job_and_a_last_blow_after_its_end_still_on_it():
    keeper = RecordKeeper(OWN)
    started = job()
    assert keeper.job_event(started, 0.0) == [JobRow(started)]
    assert keeper.blow(BLOW, 1.0, 1.0).job_id == started.job_id
    keeper.job_event(started.ended(1.7e9 + 1, "completed", "done"), 10.0)
    assert keeper.open_job_id is None
    assert keeper.blow(BLOW, 1.0, 10.0 + 0.5 * LATE_BLOW_S).job_id == started.job_id
    assert keeper.blow(BLOW, 1.0, 10.0 + LATE_BLOW_S).job_id is None  # long after: no job's
    later = job()
    keeper.job_event(later, 11.0)
    assert keeper.blow(BLOW, 1.0, 11.0).job_id == later.job_id


def test_an_alarm_when_a_level_rises_to_warn_or_error_while_a_job_runs():
    keeper = RecordKeeper(OWN)
    assert keeper.diagnostics([StatusSeen("planner: x", WARN, "refused")], 1.0)[0].job_id == OPEN_JOB
    keeper.job_event(started := job(), 0.0)
    seen = [StatusSeen("planner: x", WARN, "still"), StatusSeen(OWN, ERROR, "database unreachable"),
            StatusSeen("controller: y", OK, "ok")]
    assert keeper.diagnostics(seen, 2.0) == []  # no rise; its own report is no alarm
    rows = keeper.diagnostics([StatusSeen("planner: x", ERROR, "aborted"),
                               StatusSeen("controller: y", WARN, "late")], 3.0)
    assert [(r.source, r.level, r.message, r.job_id) for r in rows] == [
        ("planner: x", "ERROR", "aborted", started.job_id), ("controller: y", "WARN", "late", started.job_id)]
    keeper.diagnostics([StatusSeen("controller: y", OK, "ok")], 4.0)
    assert len(keeper.diagnostics([StatusSeen("controller: y", WARN, "late again")], 5.0)) == 1
    keeper.job_event(started.ended(1.7e9, "completed", ""), 6.0)
    assert keeper.diagnostics([StatusSeen("z", ERROR, "no job open")], 7.0) == []


def test_a_refused_command_is_an_audit_row_and_a_refusal_on_the_open_job():
    keeper = RecordKeeper(OWN)
    keeper.job_event(started := job(), 0.0)
    entry = AuditEntry(5.0, "hmi:anna", "set_parameters", {"energy_j": 1e6}, "refused", "above maximum")
    audit, refusal = keeper.audit(entry)
    assert audit == AuditWrite(entry, started.job_id, audit.uid)
    assert isinstance(refusal, EventRow) and refusal.kind == "refusal" and refusal.job_id == started.job_id
    assert refusal.message == "set_parameters refused: above maximum"
    assert len(keeper.audit(AuditEntry(6.0, "hmi:anna", "stop"))) == 1  # accepted: the audit row only
    assert isinstance(keeper.blow(BLOW, 1.0, 1.0), BlowRow)
