"""The records database without ROS: the writer the records node feeds, and the reader the
operator's page and ``cellctl jobs`` use.

:class:`RecordsWriter` writes rows in the order they come, one transaction per row (a blow
is committed on its own, as it comes), on a thread of its own so that a slow or unreachable
database never holds up the node's callbacks.  While the database cannot be reached it
keeps up to ``buffer_rows`` rows in memory, tries again every ``retry_period_s`` and writes
them once it is back; a row beyond that is dropped and counted.  At every (re)connection it
runs the migrations (``alembic upgrade head``), so a new or older database is brought to
this schema first.

SQLite is used in WAL mode (readers never block the writer) with ``synchronous=FULL``: a
commit returns only once the WAL is on disk, so a committed blow survives a power cut as well
as a crash.  NORMAL would survive a crash of the process (SIGKILL) but may roll back the last
commits on a power cut; at a blow a second the fsync per commit costs nothing that matters.

:class:`RecordsReader` reads jobs, one job with its blows and events, and the audit trail, as
plain dicts (docs/RECORDS.md, "Reading the records").
"""
from __future__ import annotations

import argparse
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from alembic import command
from alembic.config import Config
from sqlalchemy import Connection, Engine, create_engine, event, func, insert, select, update
from sqlalchemy.engine import make_url
from sqlalchemy.exc import (ArgumentError, DataError, DBAPIError, IntegrityError, NoSuchModuleError,
                            SQLAlchemyError, StatementError)

from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.params_records import DEFAULT_BUFFER_ROWS
from hammer_msgs_py.records_messages import (JOB_ENDED, JOB_ID_HEX_DIGITS, MAX_REASON_CHARS, AuditEntry,
                                             JobEvent, default_records_url)

from hammer_control.records.records_schema import AuditRow, Blow, Job, JobEventRow

MIGRATIONS_DIR = Path(__file__).resolve().with_name("migrations")
DEFAULT_RETRY_PERIOD_S = 2.0
SQLITE_BUSY_TIMEOUT_MS = 5000  # a reader's checkpoint or a second process: wait, do not fail
CONNECT_TIMEOUT_S = 5  # PostgreSQL: an unreachable host is reported, not waited on for minutes
# A row that keeps failing on a database that otherwise answers is set aside (rejected), so
# one bad row cannot hold up every row behind it.
ROW_ATTEMPTS = 3
MAX_LIMIT = 100_000
REASON_SHOWN_CHARS = 300

# A row's job reference meaning "the job the database holds open" (the records node restarted
# mid-job and has not yet seen a job event of this life).
OPEN_JOB = "<open job>"
UNRECORDED_END = ("no end recorded (the planner or the records node stopped); closed when "
                  "the next job started")


class RecordsUnavailable(RuntimeError):
    """The records database cannot be read: its URL and the reason are in the message."""


def redacted_url(url: str) -> str:
    """``url`` with any password hidden, for logs and /diagnostics."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return "<not a database URL>"


def error_reason(err: BaseException) -> str:
    """The first line of what the driver said (not SQLAlchemy's SQL and links), bounded."""
    orig = getattr(err, "orig", None)
    text = str(orig if orig is not None else err).strip() or type(err).__name__
    return text.splitlines()[0][:REASON_SHOWN_CHARS]


def _sqlite_path(url: str) -> Path | None:
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    return Path(parsed.database)


def make_engine(url: str, *, create_dir: bool = False) -> Engine:
    """An engine for ``url``: SQLite in WAL mode with synchronous=FULL (see the module's
    docstring), foreign keys on and a busy timeout; PostgreSQL with a connect timeout."""
    path = _sqlite_path(url)
    if path is not None:
        if create_dir:
            path.parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url)

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_connection: Any, _record: Any) -> None:
            # Python's sqlite3 would not put DDL in a transaction (a migration cut short would
            # leave half a schema): it begins none itself, SQLAlchemy's "begin" below does.
            dbapi_connection.isolation_level = None
            cursor = dbapi_connection.cursor()
            for pragma in ("journal_mode=WAL", "synchronous=FULL", "foreign_keys=ON",
                           f"busy_timeout={SQLITE_BUSY_TIMEOUT_MS}"):
                cursor.execute(f"PRAGMA {pragma}")
            cursor.close()

        @event.listens_for(engine, "begin")
        def _begin(conn: Connection) -> None:
            conn.exec_driver_sql("BEGIN")

        return engine
    connect_args = {"connect_timeout": CONNECT_TIMEOUT_S} if make_url(url).get_backend_name() == "postgresql" else {}
    return create_engine(url, pool_pre_ping=True, connect_args=connect_args)


def alembic_config() -> Config:
    """The migrations shipped in this package (records/migrations), without an alembic.ini."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    return config


# Alembic's migration context is process-wide: two writers of one process migrate in turn.
_MIGRATING = threading.Lock()


def migrate(connection: Connection) -> None:
    """``alembic upgrade head`` on ``connection``: creates or updates the schema."""
    config = alembic_config()
    config.attributes["connection"] = connection
    with _MIGRATING:
        command.upgrade(config, "head")


def _new_uid() -> str:
    return uuid.uuid4().hex


def _text(value: str) -> str:
    # PostgreSQL refuses NUL in text; the contract lets a reason carry any character.
    return value.replace("\x00", "\N{REPLACEMENT CHARACTER}")


# ------------------------------------------------------------------ rows
@dataclass(frozen=True)
class JobRow:
    """A job started or ended (its JobEvent)."""

    event: JobEvent


@dataclass(frozen=True)
class BlowRow:
    job_id: str | None  # or OPEN_JOB
    blow: BlowReport
    recorded_s: float
    uid: str = field(default_factory=_new_uid)


@dataclass(frozen=True)
class EventRow:
    """An alarm or a refusal on the job that is open (none open: not written)."""

    job_id: str | None  # or OPEN_JOB
    stamp_s: float
    kind: str
    source: str
    level: str
    message: str
    uid: str = field(default_factory=_new_uid)


@dataclass(frozen=True)
class AuditWrite:
    entry: AuditEntry
    job_id: str | None  # or OPEN_JOB
    uid: str = field(default_factory=_new_uid)


Row = JobRow | BlowRow | EventRow | AuditWrite


def _row_job(row: Row) -> str | None:
    return row.event.job_id if isinstance(row, JobRow) else row.job_id


def _open_job(conn: Connection) -> str | None:
    found = conn.execute(select(Job.job_id).where(Job.ended_s.is_(None))
                         .order_by(Job.started_s.desc().nulls_last()).limit(1)).first()
    return None if found is None else str(found[0])


def _job_values(e: JobEvent) -> dict[str, Any]:
    ended = e.event == JOB_ENDED
    return {"job_id": e.job_id, "program": e.program, "parameters": dict(e.parameters), "part_id": e.part_id,
            "steel": e.steel, "start_height_m": e.start_height_m, "target_height_m": e.target_height_m,
            # An end whose start was never recorded: the start time is not known.
            "started_s": None if ended else e.stamp_s, "ended_s": e.stamp_s if ended else None,
            "outcome": e.outcome, "reason": _text(e.reason)}


def write_row(conn: Connection, row: Row) -> bool:
    """Write one row in ``conn``'s transaction; False when there was nothing to write it on
    (an event with no job open)."""
    job_id = _row_job(row)
    if job_id == OPEN_JOB:
        job_id = _open_job(conn)
    if isinstance(row, JobRow):
        e = row.event
        known = conn.execute(select(Job.job_id).where(Job.job_id == e.job_id)).first() is not None
        if e.event == JOB_ENDED:
            if known:
                conn.execute(update(Job).where(Job.job_id == e.job_id).values(
                    ended_s=e.stamp_s, outcome=e.outcome, reason=_text(e.reason)))
            else:
                conn.execute(insert(Job).values(**_job_values(e)))
            return True
        # One planner runs one job at a time: a job still open when another starts ended
        # without its end being recorded.
        conn.execute(update(Job).where(Job.ended_s.is_(None), Job.job_id != e.job_id).values(
            ended_s=e.stamp_s, outcome="aborted", reason=UNRECORDED_END))
        if not known:
            conn.execute(insert(Job).values(**_job_values(e)))
        return True
    if isinstance(row, BlowRow):
        b = row.blow
        conn.execute(insert(Blow).values(
            uid=row.uid, job_id=job_id, blow_index=b.blow_index, time_s=b.sample_time_s, recorded_s=row.recorded_s,
            requested_energy_j=b.requested_energy_j, delivered_energy_j=b.delivered_energy_j,
            lift_height_m=b.lift_height_m, impact_velocity_mps=b.impact_velocity_mps,
            height_after_m=b.workpiece_height_m, temperature_c=None))
        return True
    if isinstance(row, EventRow):
        if job_id is None:
            return False
        conn.execute(insert(JobEventRow).values(
            uid=row.uid, job_id=job_id, stamp_s=row.stamp_s, kind=row.kind, source=_text(row.source),
            level=row.level, message=_text(row.message[:MAX_REASON_CHARS])))
        return True
    a = row.entry
    conn.execute(insert(AuditRow).values(
        uid=row.uid, stamp_s=a.stamp_s, source=a.source, command=a.command, arguments=dict(a.arguments),
        result=a.result, reason=_text(a.reason), job_id=job_id))
    return True


# ------------------------------------------------------------------ the writer
@dataclass(frozen=True)
class WriterStatus:
    """What the writer can say about itself (a snapshot)."""

    connected: bool
    reason: str  # why not connected, or ""
    pending: int  # rows in memory, not yet committed
    written: int
    dropped: int  # not kept: the buffer was full (or the writer closed before the database came back)
    rejected: int  # refused by the database (a row written twice, a constraint), or failing again and again
    last_rejection: str
    database_errors: int
    connections: int


class RecordsWriter:
    """Rows into the records database, in order, one committed transaction each (see the
    module's docstring for what it does while the database cannot be reached)."""

    def __init__(self, url: str, buffer_rows: int = DEFAULT_BUFFER_ROWS,
                 retry_period_s: float = DEFAULT_RETRY_PERIOD_S) -> None:
        if buffer_rows < 1:
            raise ValueError(f"buffer_rows={buffer_rows}: must be >= 1")
        self.url = url
        self.buffer_rows = buffer_rows
        self.retry_period_s = retry_period_s
        self._rows: deque[Row] = deque()
        self._lock = threading.Condition()
        self._closing = False
        self._engine: Engine | None = None
        self._reason = "not connected yet"
        self._written = self._dropped = self._rejected = self._errors = self._connections = 0
        self._last_rejection = ""
        self._attempts = 0  # failures of the row at the head since the last connection
        self._dropped_jobs: set[str] = set()  # jobs whose start was dropped: their rows follow it
        self._thread = threading.Thread(target=self._run, name="records-writer", daemon=True)

    def start(self) -> None:
        self._thread.start()

    # -- the node's side
    def put(self, row: Row) -> bool:
        """Queue ``row``; False when it was dropped (the buffer is full)."""
        with self._lock:
            job_id = _row_job(row)
            if job_id in self._dropped_jobs:
                if isinstance(row, EventRow):  # nothing to put it on
                    self._dropped += 1
                    return False
                if isinstance(row, BlowRow):
                    row = BlowRow(None, row.blow, row.recorded_s, row.uid)  # the blow without its job
                elif isinstance(row, AuditWrite):
                    row = AuditWrite(row.entry, None, row.uid)
            if len(self._rows) >= self.buffer_rows:
                self._dropped += 1
                if isinstance(row, JobRow) and row.event.event != JOB_ENDED:
                    self._dropped_jobs.add(row.event.job_id)
                return False
            self._rows.append(row)
            self._lock.notify_all()
            return True

    def status(self) -> WriterStatus:
        with self._lock:
            return WriterStatus(self._engine is not None, "" if self._engine is not None else self._reason,
                                len(self._rows), self._written, self._dropped, self._rejected,
                                self._last_rejection, self._errors, self._connections)

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until every queued row is committed (or set aside); whether it happened."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._rows or self._engine is None:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return False
                self._lock.wait(min(left, 0.05))
            return True

    def close(self, timeout_s: float = 5.0) -> WriterStatus:
        """Write what is queued while the database answers (within ``timeout_s``), then stop;
        rows still queued then are counted as dropped."""
        with self._lock:
            self._closing = True
            self._lock.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        with self._lock:
            self._dropped += len(self._rows)
            self._rows.clear()
            engine, self._engine = self._engine, None
            self._reason = "closed"
        if engine is not None:
            engine.dispose()
        return self.status()

    # -- the writer's thread
    def _connect(self) -> None:
        try:
            engine = make_engine(self.url, create_dir=True)
        except (ArgumentError, NoSuchModuleError, ImportError, ValueError) as err:
            self._down(f"bad URL {redacted_url(self.url)}: {error_reason(err)}")
            return
        except OSError as err:  # the SQLite file's directory cannot be made
            self._down(f"{redacted_url(self.url)}: {error_reason(err)}")
            return
        try:
            with engine.begin() as conn:
                migrate(conn)
        except Exception as err:  # noqa: BLE001 - any failure to reach or migrate: report, retry
            engine.dispose()
            self._down(error_reason(err))
            return
        with self._lock:
            self._engine = engine
            self._reason = ""
            self._connections += 1
            self._lock.notify_all()

    def _down(self, reason: str) -> None:
        with self._lock:
            self._reason = reason
            self._errors += 1
            engine, self._engine = self._engine, None
        if engine is not None:
            engine.dispose()

    def _reject(self, row: Row, reason: str) -> None:
        with self._lock:
            if self._rows and self._rows[0] is row:
                self._rows.popleft()
            self._rejected += 1
            self._last_rejection = reason
            self._attempts = 0
            self._lock.notify_all()

    def _run(self) -> None:
        next_try = 0.0
        while True:
            with self._lock:
                if self._engine is None:
                    # Not connected: try again when due (sooner only to stop).
                    while not self._closing and time.monotonic() < next_try:
                        self._lock.wait(next_try - time.monotonic())
                    if self._closing:
                        return
                else:
                    while not self._rows and not self._closing:
                        self._lock.wait()
                    if not self._rows:  # closing with nothing left
                        return
                engine = self._engine
                row = self._rows[0] if self._rows else None
            if engine is None:
                self._connect()
                next_try = time.monotonic() + self.retry_period_s
                continue
            assert row is not None  # connected and woken with rows queued
            self._write(engine, row)
            with self._lock:
                if self._engine is None:
                    next_try = time.monotonic() + self.retry_period_s

    def _write(self, engine: Engine, row: Row) -> None:
        try:
            with engine.begin() as conn:
                write_row(conn, row)
        except (IntegrityError, DataError) as err:
            self._reject(row, error_reason(err))
            return
        except DBAPIError as err:  # the connection or the server: keep the row, try again
            with self._lock:
                self._attempts += 1
                attempts = self._attempts
            if attempts >= ROW_ATTEMPTS:
                self._reject(row, f"failed {attempts} times: {error_reason(err)}")
            self._down(error_reason(err))
            return
        except (StatementError, SQLAlchemyError, ValueError, TypeError) as err:
            self._reject(row, error_reason(err))
            return
        with self._lock:
            if self._rows and self._rows[0] is row:
                self._rows.popleft()
            self._written += 1
            self._attempts = 0
            self._lock.notify_all()


# ------------------------------------------------------------------ the reader
def _check_limit(limit: int) -> int:
    if isinstance(limit, bool) or not isinstance(limit, int) or not 1 <= limit <= MAX_LIMIT:
        raise ValueError(f"limit={limit!r}: expected a whole number in [1, {MAX_LIMIT}]")
    return limit


BLOW_FIELDS = ("blow_index", "time_s", "recorded_s", "requested_energy_j", "delivered_energy_j",
               "lift_height_m", "impact_velocity_mps", "height_after_m", "temperature_c")
EVENT_FIELDS = ("stamp_s", "kind", "source", "level", "message")
AUDIT_FIELDS = ("stamp_s", "source", "command", "arguments", "result", "reason", "job_id")
JOB_FIELDS = ("job_id", "program", "part_id", "steel", "start_height_m", "target_height_m", "started_s",
              "ended_s", "outcome", "reason")


class RecordsReader:
    """Read the records (docs/RECORDS.md, "Reading the records").  Every method raises
    :class:`RecordsUnavailable` with the reason when the database cannot be read; nothing
    here writes, and a SQLite file that does not exist is not created."""

    def __init__(self, url: str | None = None) -> None:
        self.url = url or default_records_url()
        self._engine: Engine | None = None

    def _connection(self) -> Connection:
        if self._engine is None:
            try:
                path = _sqlite_path(self.url)
            except ArgumentError as err:
                raise RecordsUnavailable(f"{self.url!r} is not a database URL: {error_reason(err)}") from None
            if path is not None and not path.exists():
                raise RecordsUnavailable(f"no records database at {path} (the records node creates it)")
            try:
                self._engine = make_engine(self.url)
            except (NoSuchModuleError, ImportError, ValueError) as err:
                raise RecordsUnavailable(f"{redacted_url(self.url)}: {error_reason(err)}") from None
        try:
            return self._engine.connect()
        except SQLAlchemyError as err:
            raise RecordsUnavailable(f"{redacted_url(self.url)}: {error_reason(err)}") from None

    def _summaries(self, conn: Connection, where: Any, limit: int) -> list[dict[str, Any]]:
        jobs, blows = Job.__table__, Blow.__table__
        counts = (select(blows.c.job_id, func.count(blows.c.id).label("blow_count"),
                         func.coalesce(func.sum(blows.c.delivered_energy_j), 0.0).label("delivered_energy_j"),
                         func.max(blows.c.id).label("last_blow"))
                  .group_by(blows.c.job_id).subquery())
        last = blows.alias("last")
        query = (select(*(jobs.c[name] for name in JOB_FIELDS), counts.c.blow_count, counts.c.delivered_energy_j,
                        last.c.height_after_m.label("final_height_m"))
                 .outerjoin(counts, counts.c.job_id == jobs.c.job_id)
                 .outerjoin(last, last.c.id == counts.c.last_blow)
                 .order_by(func.coalesce(jobs.c.started_s, jobs.c.ended_s).desc(), jobs.c.job_id)
                 .limit(limit))
        if where is not None:
            query = query.where(where)
        out = []
        for r in conn.execute(query).mappings():
            row = dict(r)
            row["blow_count"] = int(row["blow_count"] or 0)
            row["delivered_energy_j"] = float(row["delivered_energy_j"] or 0.0)
            out.append(row)
        return out

    def _read(self, what: str, read: Any) -> Any:
        with self._connection() as conn:
            try:
                return read(conn)
            except SQLAlchemyError as err:
                raise RecordsUnavailable(f"{redacted_url(self.url)}: cannot read {what}: {error_reason(err)} "
                                         "(is it a records database? the records node migrates it)") from None

    def jobs(self, limit: int = 50) -> list[dict[str, Any]]:
        """The newest ``limit`` jobs, newest first: each job's fields (JOB_FIELDS) and
        ``blow_count``, ``delivered_energy_j`` (their sum) and ``final_height_m`` (after the
        last blow; None without blows)."""
        limit = _check_limit(limit)
        result: list[dict[str, Any]] = self._read("jobs", lambda conn: self._summaries(conn, None, limit))
        return result

    def job(self, job_id: str) -> dict[str, Any] | None:
        """One job as :meth:`jobs` gives it, with its ``parameters``, ``blows`` (in order,
        BLOW_FIELDS each) and ``events`` (EVENT_FIELDS each); None if there is no such job."""
        if not isinstance(job_id, str) or len(job_id) != JOB_ID_HEX_DIGITS:
            return None
        jobs, blows, events = Job.__table__, Blow.__table__, JobEventRow.__table__

        def read(conn: Connection) -> dict[str, Any] | None:
            found = self._summaries(conn, jobs.c.job_id == job_id, 1)
            if not found:
                return None
            job = found[0]
            job["parameters"] = conn.execute(select(jobs.c.parameters).where(jobs.c.job_id == job_id)).scalar_one()
            job["blows"] = [dict(r) for r in conn.execute(
                select(*(blows.c[n] for n in BLOW_FIELDS)).where(blows.c.job_id == job_id)
                .order_by(blows.c.id)).mappings()]
            job["events"] = [dict(r) for r in conn.execute(
                select(*(events.c[n] for n in EVENT_FIELDS)).where(events.c.job_id == job_id)
                .order_by(events.c.id)).mappings()]
            return job

        result: dict[str, Any] | None = self._read("the job", read)
        return result

    def audit(self, limit: int = 200) -> list[dict[str, Any]]:
        """The newest ``limit`` audit entries, newest first (AUDIT_FIELDS each)."""
        limit = _check_limit(limit)
        audit = AuditRow.__table__

        def read(conn: Connection) -> list[dict[str, Any]]:
            return [dict(r) for r in conn.execute(
                select(*(audit.c[n] for n in AUDIT_FIELDS)).order_by(audit.c.id.desc()).limit(limit)).mappings()]

        result: list[dict[str, Any]] = self._read("the audit trail", read)
        return result

    def close(self) -> None:
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hammer_control.records.records_store",
                                     description="Bring a records database to this schema (alembic upgrade head).")
    parser.add_argument("action", choices=("migrate",))
    parser.add_argument("url", nargs="?", default=None,
                        help="database URL (default: $HAMMER_RECORDS_URL, else the SQLite file under the XDG state directory)")
    args = parser.parse_args(argv)
    url = args.url or default_records_url()
    engine = make_engine(url, create_dir=True)
    try:
        with engine.begin() as conn:
            migrate(conn)
    except SQLAlchemyError as err:
        print(f"records: {redacted_url(url)}: {error_reason(err)}")
        return 1
    finally:
        engine.dispose()
    print(f"records: {redacted_url(url)} is at the newest schema")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
