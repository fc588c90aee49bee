"""jobs, blows, job_events and audit

Revision ID: r0001
Revises:
Create Date: 2026-12-20
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "r0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "jobs",
        sa.Column("job_id", sa.String(32), nullable=False),
        sa.Column("program", sa.String(128), nullable=False),
        sa.Column("parameters", sa.JSON(), nullable=False),
        sa.Column("part_id", sa.String(64), nullable=False),
        sa.Column("steel", sa.String(64), nullable=False),
        sa.Column("start_height_m", sa.Float(), nullable=False),
        sa.Column("target_height_m", sa.Float(), nullable=True),
        sa.Column("started_s", sa.Float(), nullable=True),
        sa.Column("ended_s", sa.Float(), nullable=True),
        sa.Column("outcome", sa.String(16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("job_id", name="pk_jobs"),
    )
    op.create_index("ix_jobs_part_id", "jobs", ["part_id"])
    op.create_index("ix_jobs_started_s", "jobs", ["started_s"])
    op.create_table(
        "blows",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("uid", sa.String(32), nullable=False),
        sa.Column("job_id", sa.String(32), nullable=True),
        sa.Column("blow_index", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Float(), nullable=False),
        sa.Column("recorded_s", sa.Float(), nullable=False),
        sa.Column("requested_energy_j", sa.Float(), nullable=False),
        sa.Column("delivered_energy_j", sa.Float(), nullable=False),
        sa.Column("lift_height_m", sa.Float(), nullable=False),
        sa.Column("impact_velocity_mps", sa.Float(), nullable=False),
        sa.Column("height_after_m", sa.Float(), nullable=False),
        sa.Column("temperature_c", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.job_id"], name="fk_blows_job_id_jobs"),
        sa.PrimaryKeyConstraint("id", name="pk_blows"),
        sa.UniqueConstraint("uid", name="uq_blows_uid"),
    )
    op.create_index("ix_blows_job_id", "blows", ["job_id"])
    op.create_table(
        "job_events",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("uid", sa.String(32), nullable=False),
        sa.Column("job_id", sa.String(32), nullable=False),
        sa.Column("stamp_s", sa.Float(), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("source", sa.String(128), nullable=False),
        sa.Column("level", sa.String(8), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.job_id"], name="fk_job_events_job_id_jobs"),
        sa.PrimaryKeyConstraint("id", name="pk_job_events"),
        sa.UniqueConstraint("uid", name="uq_job_events_uid"),
    )
    op.create_index("ix_job_events_job_id", "job_events", ["job_id"])
    op.create_table(
        "audit",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("uid", sa.String(32), nullable=False),
        sa.Column("stamp_s", sa.Float(), nullable=False),
        sa.Column("source", sa.String(128), nullable=False),
        sa.Column("command", sa.String(128), nullable=False),
        sa.Column("arguments", sa.JSON(), nullable=False),
        sa.Column("result", sa.String(16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("job_id", sa.String(32), nullable=True),
        sa.PrimaryKeyConstraint("id", name="pk_audit"),
        sa.UniqueConstraint("uid", name="uq_audit_uid"),
    )
    op.create_index("ix_audit_stamp_s", "audit", ["stamp_s"])
    op.create_index("ix_audit_job_id", "audit", ["job_id"])


def downgrade() -> None:
    for index, table in (("ix_audit_job_id", "audit"), ("ix_audit_stamp_s", "audit"),
                         ("ix_job_events_job_id", "job_events"), ("ix_blows_job_id", "blows"),
                         ("ix_jobs_started_s", "jobs"), ("ix_jobs_part_id", "jobs")):
        op.drop_index(index, table_name=table)
    for table in ("audit", "job_events", "blows", "jobs"):
        op.drop_table(table)
