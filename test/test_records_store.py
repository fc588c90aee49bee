"""The records store on SQLite and PostgreSQL: the migrations build the models' schema, the
writer commits row by row in order and rides out an unreachable database, a SIGKILLed writer
loses at most the row in flight, and the reader gives back exactly what was written."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.records_messages import AuditEntry, JobEvent, new_job_id
from records_helpers import BACKENDS, fresh_database, records_url  # noqa: F401 - records_url: a fixture

from hammer_control.records.records_schema import ALARM, Base
from hammer_control.records.records_store import (MIGRATIONS_DIR, OPEN_JOB, UNRECORDED_END, AuditWrite, BlowRow,
                                                  EventRow, JobRow, RecordsReader, RecordsUnavailable,
                                                  RecordsWriter, make_engine, migrate, redacted_url)

ROOT = Path(__file__).resolve().parents[1]
WAIT_S = 30.0


def started(stamp_s=1.7e9, **changes) -> JobEvent:
    fields = dict(job_id=new_job_id(), event="started", stamp_s=stamp_s, program="continuous",
                  parameters={"energy_j": 9000.0, "blow_count": 3, "program": "continuous"},
                  part_id="P-7", steel="C45", start_height_m=0.18, target_height_m=None)
    fields.update(changes)
    return JobEvent(**fields)


def blow(i: int, height: float = 0.17) -> BlowReport:
    # Values no decimal round trip keeps by accident: they must come back bit for bit.
    return BlowReport(i, 10.0 + i / 3.0, 9000.0, 8876.123456789 + i / 7.0, 0.8123456789, 4.987654321,
                      height - i / 1e4)


@pytest.fixture
def writer(records_url):
    w = RecordsWriter(records_url, retry_period_s=0.2)
    w.start()
    yield w
    w.close()


def test_the_migrations_build_exactly_the_models_schema_and_run_again_as_a_no_op(records_url):
    engine = make_engine(records_url, create_dir=True)
    try:
        for _ in range(2):
            with engine.begin() as conn:
                migrate(conn)
        with engine.connect() as conn:
            assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
            assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar_one() == "r0001"
    finally:
        engine.dispose()
    assert sorted(p.name for p in (MIGRATIONS_DIR / "versions").glob("*.py")) == ["r0001_first_schema.py"]


def test_a_migration_cut_short_leaves_no_half_schema(records_url):
    engine = make_engine(records_url, create_dir=True)
    try:
        with pytest.raises(RuntimeError, match="cut short"):
            with engine.begin() as conn:
                migrate(conn)
                raise RuntimeError("cut short")
        with engine.connect() as conn:
            assert inspect(conn).get_table_names() == []
    finally:
        engine.dispose()


def test_a_job_its_blows_events_and_audit_come_back_exactly(writer, records_url):
    job = started()
    rows = [JobRow(job), *(BlowRow(job.job_id, blow(i), 1.7e9 + i) for i in range(3)),
            EventRow(job.job_id, 1.7e9 + 1.5, ALARM, "controller: ram position", "WARN", "tracking error 12 mm"),
            AuditWrite(AuditEntry(1.7e9 + 2, "hmi:anna", "stop", {"why": ["test", 1.5, None]}, "accepted", ""),
                       job.job_id),
            JobRow(job.ended(1.7e9 + 3, "stopped", "stopping after a safe return"))]
    for row in rows:
        assert writer.put(row)
    assert writer.wait_idle(WAIT_S), writer.status()
    assert writer.status().written == len(rows)
    reader = RecordsReader(records_url)
    try:
        (summary,) = reader.jobs()
        assert summary["job_id"] == job.job_id and summary["outcome"] == "stopped"
        assert (summary["blow_count"], summary["started_s"], summary["ended_s"]) == (3, 1.7e9, 1.7e9 + 3)
        assert summary["final_height_m"] == blow(2).workpiece_height_m
        assert summary["delivered_energy_j"] == pytest.approx(sum(blow(i).delivered_energy_j for i in range(3)))
        full = reader.job(job.job_id)
        assert full["parameters"] == job.parameters
        assert full["reason"] == "stopping after a safe return"
        assert [(b["blow_index"], b["time_s"], b["requested_energy_j"], b["delivered_energy_j"], b["lift_height_m"],
                 b["impact_velocity_mps"], b["height_after_m"], b["temperature_c"]) for b in full["blows"]] == \
            [(b.blow_index, b.sample_time_s, b.requested_energy_j, b.delivered_energy_j, b.lift_height_m,
              b.impact_velocity_mps, b.workpiece_height_m, None) for b in map(blow, range(3))]
        assert full["events"] == [{"stamp_s": 1.7e9 + 1.5, "kind": "alarm", "source": "controller: ram position",
                                   "level": "WARN", "message": "tracking error 12 mm"}]
        (entry,) = reader.audit()
        assert entry == {"stamp_s": 1.7e9 + 2, "source": "hmi:anna", "command": "stop",
                         "arguments": {"why": ["test", 1.5, None]}, "result": "accepted", "reason": "",
                         "job_id": job.job_id}
        assert reader.job(new_job_id()) is None and reader.job("not an id") is None
    finally:
        reader.close()


def test_newest_first_limits_and_a_job_whose_start_or_end_was_missed(writer, records_url):
    first, second = started(1.7e9), started(1.7e9 + 100)
    orphan_end = started(1.7e9 + 200).ended(1.7e9 + 250, "completed", "within tolerance")
    rows = [JobRow(first), BlowRow(OPEN_JOB, blow(0), 1.7e9 + 1),  # a restarted node's blow: the open job's
            JobRow(second),  # the first never ended: closed as it starts
            JobRow(orphan_end),  # only its end was seen
            EventRow(None, 1.7e9 + 300, ALARM, "x", "ERROR", "no job open: not written"),
            *(AuditWrite(AuditEntry(1.7e9 + 300 + i, "controller", "arm", {}, "refused", "estop latched"), None)
              for i in range(5))]
    for row in rows:
        writer.put(row)
    assert writer.wait_idle(WAIT_S), writer.status()
    reader = RecordsReader(records_url)
    try:
        jobs = reader.jobs()
        assert [j["job_id"] for j in jobs] == [orphan_end.job_id, second.job_id, first.job_id]
        assert [j["job_id"] for j in reader.jobs(limit=2)] == [orphan_end.job_id, second.job_id]
        by_id = {j["job_id"]: j for j in jobs}
        assert (by_id[first.job_id]["outcome"], by_id[first.job_id]["reason"]) == ("aborted", UNRECORDED_END)
        assert by_id[first.job_id]["blow_count"] == 1
        assert by_id[second.job_id]["outcome"] == "" and by_id[second.job_id]["ended_s"] is None
        assert by_id[orphan_end.job_id]["started_s"] is None and by_id[orphan_end.job_id]["outcome"] == "completed"
        assert [a["stamp_s"] for a in reader.audit(limit=3)] == [1.7e9 + 304, 1.7e9 + 303, 1.7e9 + 302]
        for bad in (0, -1, 1.5, True, 10 ** 9):
            with pytest.raises(ValueError, match="limit"):
                reader.jobs(limit=bad)
    finally:
        reader.close()


def test_a_row_written_twice_is_rejected_and_does_not_hold_up_the_rows_behind_it(writer, records_url):
    job = started()
    twice = BlowRow(job.job_id, blow(0), 1.7e9)
    for row in (JobRow(job), twice, twice, BlowRow(job.job_id, blow(1), 1.7e9)):
        writer.put(row)
    assert writer.wait_idle(WAIT_S)
    status = writer.status()
    assert (status.written, status.rejected) == (3, 1) and "uid" in status.last_rejection.lower()
    reader = RecordsReader(records_url)
    assert reader.jobs()[0]["blow_count"] == 2
    reader.close()


def test_an_unreachable_database_is_reported_rows_are_held_up_to_the_limit_and_written_once_it_is_back(tmp_path):
    blocker = tmp_path / "state"
    blocker.write_text("a file where the database's directory should be")
    url = f"sqlite:///{blocker / 'records.db'}"
    w = RecordsWriter(url, buffer_rows=4, retry_period_s=0.1)
    w.start()
    try:
        deadline = time.monotonic() + WAIT_S
        while w.status().database_errors == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        status = w.status()
        assert not status.connected and "bad URL" not in status.reason and status.reason, status
        job = started()
        kept = [w.put(row) for row in (JobRow(job), *(BlowRow(job.job_id, blow(i), 1.7e9) for i in range(5)))]
        assert kept == [True] * 4 + [False] * 2
        assert (w.status().pending, w.status().dropped) == (4, 2)
        blocker.unlink()  # the database is back
        assert w.wait_idle(WAIT_S), w.status()
        assert w.status().written == 4 and w.status().connected
    finally:
        w.close()
    reader = RecordsReader(url)
    assert reader.jobs()[0]["blow_count"] == 3
    reader.close()


def test_a_postgresql_database_that_appears_later_gets_the_held_rows(tmp_path):
    from records_helpers import require_postgres
    server = require_postgres()
    from sqlalchemy.engine import make_url
    name = f"records_late_{os.getpid()}"
    url = make_url(server).set(database=name).render_as_string(hide_password=False)
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    w = RecordsWriter(url, retry_period_s=0.1)
    w.start()
    try:
        job = started()
        w.put(JobRow(job))
        w.put(BlowRow(job.job_id, blow(0), 1.7e9))
        deadline = time.monotonic() + WAIT_S
        while w.status().database_errors == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not w.status().connected and name in w.status().reason, w.status()
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        assert w.wait_idle(WAIT_S), w.status()
        w.close()
        reader = RecordsReader(url)
        assert reader.jobs()[0]["blow_count"] == 1
        reader.close()
    finally:
        w.close()
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from hammer_msgs_py.adapters import BlowReport
    from hammer_msgs_py.records_messages import JobEvent
    from hammer_control.records.records_store import BlowRow, JobRow, RecordsWriter
    writer = RecordsWriter(sys.argv[1])
    writer.start()
    job = JobEvent(sys.argv[2], "started", 1.7e9, "continuous", {}, "", "", 0.18, None)
    writer.put(JobRow(job))
    for i in range(100000):
        writer.put(BlowRow(job.job_id, BlowReport(i, float(i), 1.0, 1.0, 0.5, 1.0, 0.17), 1.7e9))
        if i % 2 == 0:  # every other blow: reported once committed; the next one is in flight
            writer.wait_idle(30.0)
            print(i + 1, flush=True)
        time.sleep(0.01)
""")


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sigkilled_writer_loses_at_most_the_row_in_flight(backend, tmp_path):
    with fresh_database(backend, tmp_path) as url:
        job_id = new_job_id()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            str(ROOT / "src" / p) for p in ("hammer_msgs_py", "hammer_control")))
        proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, url, job_id], env=env,
                                stdout=subprocess.PIPE, text=True)
        try:
            committed = 0
            while committed < 10:
                line = proc.stdout.readline()
                assert line, "the writer ended early"
                committed = int(line)
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            # What it printed after `committed` (the pipe's rest) was committed as well.
            for line in proc.stdout.read().split():
                committed = int(line)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdout.close()
        reader = RecordsReader(url)
        try:
            blows = reader.job(job_id)["blows"]
        finally:
            reader.close()
        # Every blow it had committed is there, in order; at most the one in flight beyond.
        assert committed <= len(blows) <= committed + 1
        assert [b["blow_index"] for b in blows] == list(range(len(blows)))


def test_the_reader_says_why_it_cannot_read(tmp_path):
    with pytest.raises(RecordsUnavailable, match="no records database at"):
        RecordsReader(f"sqlite:///{tmp_path / 'none.db'}").jobs()
    assert not (tmp_path / "none.db").exists()  # not created by reading
    with pytest.raises(RecordsUnavailable, match="not a database URL"):
        RecordsReader("no url at all").jobs()
    (tmp_path / "other.db").write_bytes(b"")
    with pytest.raises(RecordsUnavailable, match="is it a records database"):
        RecordsReader(f"sqlite:///{tmp_path / 'other.db'}").audit()
    assert redacted_url("postgresql+psycopg://anna:secret@host/db") == "postgresql+psycopg://anna:***@host/db"


def test_sqlite_runs_in_wal_mode_with_full_sync(tmp_path):
    url = f"sqlite:///{tmp_path / 'r.db'}"
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            assert conn.execute(text("PRAGMA journal_mode")).scalar_one() == "wal"
            assert conn.execute(text("PRAGMA synchronous")).scalar_one() == 2  # FULL
            assert conn.execute(text("PRAGMA foreign_keys")).scalar_one() == 1
    finally:
        engine.dispose()
