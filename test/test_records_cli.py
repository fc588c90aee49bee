"""The installed records node (`ros2 run hammer_control records`) writes a job into SQLite and
PostgreSQL with the migrations shipped in the package, and `cellctl jobs` / `cellctl job ID`
print it as the page's Jobs view has it (records_tables)."""
from __future__ import annotations

import pytest
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String

from conftest import spin_until
from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.names import Topics
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import JobEvent, new_job_id
from records_helpers import records_url  # noqa: F401 - a fixture

from hammer_control.hmi.cellctl import main as cellctl_main
from hammer_control.hmi.page_model import record_columns
from hammer_control.records.records_store import RecordsReader, RecordsUnavailable
from hammer_control.records.records_tables import job_text, jobs_text

pytestmark = pytest.mark.slow

WAIT_S = 120.0  # the node's start-up (rclpy, SQLAlchemy, alembic) on a busy machine


def cellctl(capsys, *args: str) -> tuple[int, str]:
    """cellctl's jobs commands read the database only: run in this process (its exit code, output)."""
    code = cellctl_main(["cellctl", *args])  # argv as sys.argv has it
    return code, capsys.readouterr().out


def recorded(reader: RecordsReader, job_id: str) -> dict | None:
    try:
        job = reader.job(job_id)
    except RecordsUnavailable:
        return None  # not created yet
    return job if job is not None and job["outcome"] else None


def test_the_installed_node_records_a_job_and_cellctl_prints_it(ros_context, executor, processes, records_url,
                                                                capsys):
    processes.ros2_run("hammer_control", "records", "--ros-args", "-p", f"url:={records_url}")
    probe = Node("records_cli_probe", context=ros_context)
    executor.add_node(probe)
    jobs = probe.create_publisher(String, Topics.JOBS, topic_qos(Topics.JOBS))
    blows = probe.create_publisher(Float64MultiArray, Topics.BLOWS, topic_qos(Topics.BLOWS))
    assert spin_until(executor, lambda: jobs.get_subscription_count() >= 1 and blows.get_subscription_count() >= 1,
                      WAIT_S), processes.logs()
    job = JobEvent(new_job_id(), "started", 1.7e9, "single", {"energy_j": 9000.0}, "P-1", "S355", 0.18, None)
    jobs.publish(job.to_msg())
    spin_until(executor, lambda: False, 1.0)  # the planner's start comes well before its blow
    blows.publish(BlowReport(0, 2.5, 9000.0, 8950.5, 0.8, 4.85, 0.1765).to_msg())
    spin_until(executor, lambda: False, 0.5)
    jobs.publish(job.ended(1.7e9 + 3, "completed", "program complete").to_msg())
    reader = RecordsReader(records_url)
    try:
        assert spin_until(executor, lambda: recorded(reader, job.job_id) is not None, WAIT_S, step_s=0.2), \
            processes.logs()
        listed, full = reader.jobs(), reader.job(job.job_id)
    finally:
        reader.close()
    assert processes.dead() == []
    assert full["blow_count"] == 1 and full["blows"][0]["delivered_energy_j"] == 8950.5
    # What the page shows: its columns (the server's record_columns) over the same records.
    assert cellctl(capsys, "jobs", "--records-url", records_url) == (0, jobs_text(listed, record_columns(listed)) + "\n")
    code, out = cellctl(capsys, "job", job.job_id, "--records-url", records_url)
    columns = record_columns([full, *full["blows"], *full["events"]])
    assert (code, out) == (0, job_text(full, columns) + "\n")
    assert "delivered energy (J)" in out and "P-1" in out
    assert "8950" in out and "program complete" in out


def test_cellctl_says_why_there_are_no_records(tmp_path, capsys):
    code, out = cellctl(capsys, "jobs", "--records-url", f"sqlite:///{tmp_path / 'none.db'}")
    assert code == 1 and "jobs: failed: no records database at" in out
    code, out = cellctl(capsys, "job", "--records-url", f"sqlite:///{tmp_path / 'none.db'}")
    assert code == 1 and "which job?" in out
    code, out = cellctl(capsys, "job", "0" * 32, "--records-url", f"sqlite:///{tmp_path / 'none.db'}")
    assert code == 1 and "no records database" in out
