"""The records database's tables (SQLAlchemy 2.x declarative): jobs, their blows, their events
(alarms and refusals on the way) and the audit trail of operator commands.

The migrations (``records/migrations``) create these tables; a test checks that the
migrated database and these models agree.  Times named ``*_s`` are seconds since the epoch
on the clock of the node that stamped them, except ``blows.time_s``: the blow's sample time
as ``/hammer/blows`` reports it.  docs/RECORDS.md, "Schema".
"""
from __future__ import annotations

from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Integer, MetaData, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from hammer_msgs_py.records_messages import JOB_ID_HEX_DIGITS, MAX_LABEL_CHARS, MAX_NAME_CHARS

# Constraint and index names fixed here, so the migrations name them the same on every database.
NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_name)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}
UID_CHARS = 32  # every row but a job's carries a uuid4 hex: a row written twice is refused
OUTCOME_CHARS = 16
LEVEL_CHARS = 8

# Job events' kinds.
ALARM = "alarm"  # a node's /diagnostics level rose to WARN or ERROR while the job ran
REFUSAL = "refusal"  # an operator command refused while the job ran (its audit entry)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Job(Base):
    """One program or draw-out job the planner ran (its JobEvents)."""

    __tablename__ = "jobs"

    job_id: Mapped[str] = mapped_column(String(JOB_ID_HEX_DIGITS), primary_key=True)
    program: Mapped[str] = mapped_column(String(MAX_NAME_CHARS))
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)  # the planner's, as they stood at the start
    part_id: Mapped[str] = mapped_column(String(MAX_LABEL_CHARS), index=True)
    steel: Mapped[str] = mapped_column(String(MAX_LABEL_CHARS))
    start_height_m: Mapped[float] = mapped_column(Float)
    target_height_m: Mapped[float | None] = mapped_column(Float)
    started_s: Mapped[float | None] = mapped_column(Float, index=True)  # None: its start was not recorded
    ended_s: Mapped[float | None] = mapped_column(Float)  # None while the job is open
    outcome: Mapped[str] = mapped_column(String(OUTCOME_CHARS))  # "" while open
    reason: Mapped[str] = mapped_column(Text)


class Blow(Base):
    """One blow of ``/hammer/blows``, on the job that was open when it came."""

    __tablename__ = "blows"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    uid: Mapped[str] = mapped_column(String(UID_CHARS), unique=True)
    job_id: Mapped[str | None] = mapped_column(ForeignKey("jobs.job_id"), index=True)  # None: no job open
    blow_index: Mapped[int] = mapped_column(Integer)  # the planner's index within its program
    time_s: Mapped[float] = mapped_column(Float)  # sample time of the blow (/hammer/blows)
    recorded_s: Mapped[float] = mapped_column(Float)  # the records node's clock when it came
    requested_energy_j: Mapped[float] = mapped_column(Float)
    delivered_energy_j: Mapped[float] = mapped_column(Float)
    lift_height_m: Mapped[float] = mapped_column(Float)
    impact_velocity_mps: Mapped[float] = mapped_column(Float)
    height_after_m: Mapped[float] = mapped_column(Float)  # the workpiece's, after the blow
    temperature_c: Mapped[float | None] = mapped_column(Float)  # None: the cell measures none yet


class JobEventRow(Base):
    """An alarm or a refusal on the way of a job."""

    __tablename__ = "job_events"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    uid: Mapped[str] = mapped_column(String(UID_CHARS), unique=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.job_id"), index=True)
    stamp_s: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(16))  # ALARM or REFUSAL
    source: Mapped[str] = mapped_column(String(MAX_NAME_CHARS))  # the node (its diagnostics name) or command source
    level: Mapped[str] = mapped_column(String(LEVEL_CHARS))  # WARN / ERROR for an alarm, "" for a refusal
    message: Mapped[str] = mapped_column(Text)


class AuditRow(Base):
    """One operator command and what became of it (an AuditEntry of ``/hammer/audit``)."""

    __tablename__ = "audit"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    uid: Mapped[str] = mapped_column(String(UID_CHARS), unique=True)
    stamp_s: Mapped[float] = mapped_column(Float, index=True)
    source: Mapped[str] = mapped_column(String(MAX_NAME_CHARS))
    command: Mapped[str] = mapped_column(String(MAX_NAME_CHARS))
    arguments: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[str] = mapped_column(String(OUTCOME_CHARS))
    reason: Mapped[str] = mapped_column(Text)
    # The job open when it came, if any (no foreign key: an audit row is never refused).
    job_id: Mapped[str | None] = mapped_column(String(JOB_ID_HEX_DIGITS), index=True)
