"""The records node in-process, on SQLite and PostgreSQL: the messages of a job become its rows,
bad messages are refused and counted while the good ones around them are all written, and an
unreachable database is an ERROR on /diagnostics while the rows wait in memory."""
from __future__ import annotations

import json

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from conftest import spin_until
from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.diagnostics import ERROR, LEVEL_NAMES, OK, WARN, status_counters
from hammer_msgs_py.names import Nodes, Topics
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import AuditEntry, JobEvent, new_job_id
from records_helpers import BACKENDS, records_url, require_postgres  # noqa: F401 - records_url: a fixture

from hammer_control.records.records_node import RecordsNode
from hammer_control.records.records_store import RecordsReader

WAIT_S = 30.0
OWN_STATUS = f"{Nodes.RECORDS}: forging records"


class Probe(Node):
    """The rest of the cell, as far as the records node can tell."""

    def __init__(self, context):
        super().__init__("records_probe", context=context)
        self.jobs = self.create_publisher(String, Topics.JOBS, topic_qos(Topics.JOBS))
        self.blows = self.create_publisher(Float64MultiArray, Topics.BLOWS, topic_qos(Topics.BLOWS))
        self.audit = self.create_publisher(String, Topics.AUDIT, topic_qos(Topics.AUDIT))
        self.diagnostics = self.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, topic_qos(Topics.DIAGNOSTICS))
        self.status: DiagnosticStatus | None = None
        self.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, self._on_diagnostics,
                                 topic_qos(Topics.DIAGNOSTICS))

    def _on_diagnostics(self, msg):
        for s in msg.status:
            if s.name == OWN_STATUS:
                self.status = s

    def connected(self) -> bool:
        return all(p.get_subscription_count() >= 1 for p in (self.jobs, self.blows, self.audit))

    def alarm(self, name: str, level: int, message: str) -> None:
        self.diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(level=bytes([level]), name=name,
                                                                          message=message)]))

    def level(self) -> str | None:
        return None if self.status is None else LEVEL_NAMES[self.status.level[0]]


def start(ros_context, executor, url: str, **params):
    values = {"url": url, "retry_period_s": 0.1, "diagnostics_period_s": 0.1, **params}
    node = RecordsNode(context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
    probe = Probe(ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    assert spin_until(executor, probe.connected, WAIT_S)
    return node, probe


def settled(executor, node, counter: str, count: int) -> None:
    """Spin until the node has taken ``count`` messages of ``counter`` and written every row."""
    assert spin_until(executor, lambda: node.report.counters[counter] >= count, WAIT_S), node.report.counters
    assert spin_until(executor, lambda: node.writer.status().pending == 0 and node.writer.status().connected,
                      WAIT_S), node.writer.status()


def started(**changes) -> JobEvent:
    fields = dict(job_id=new_job_id(), event="started", stamp_s=1.7e9, program="forge_to_pass",
                  parameters={"target_height_m": 0.15}, part_id="P-42", steel="42CrMo4", start_height_m=0.18,
                  target_height_m=0.15)
    fields.update(changes)
    return JobEvent(**fields)


def blow(i: int) -> BlowReport:
    return BlowReport(i, 3.0 + i / 3.0, 9000.0, 8888.8 + i / 7.0, 0.81, 4.9, 0.175 - i / 1e3)


def test_a_jobs_messages_become_its_rows(ros_context, executor, records_url):
    node, probe = start(ros_context, executor, records_url)
    job = started()
    probe.jobs.publish(job.to_msg())
    settled(executor, node, "job_events", 1)
    for i in range(3):
        probe.blows.publish(blow(i).to_msg())
    probe.alarm("controller: ram position", WARN, "tracking error 9 mm")
    probe.alarm(OWN_STATUS, ERROR, "its own report: no alarm")
    probe.audit.publish(AuditEntry(1.7e9 + 1, "hmi:anna", "set_parameters", {"energy_j": 1e6}, "refused",
                                   "energy_j above maximum").to_msg())
    settled(executor, node, "blows", 3)
    settled(executor, node, "audit_entries", 1)
    settled(executor, node, "alarms", 1)
    probe.jobs.publish(job.ended(1.7e9 + 2, "completed", "within tolerance (+0.30 mm)").to_msg())
    settled(executor, node, "job_events", 2)
    reader = RecordsReader(records_url)
    try:
        full = reader.job(job.job_id)
        assert (full["outcome"], full["reason"], full["part_id"], full["steel"], full["target_height_m"]) == \
            ("completed", "within tolerance (+0.30 mm)", "P-42", "42CrMo4", 0.15)
        assert [(b["blow_index"], b["time_s"], b["delivered_energy_j"], b["height_after_m"]) for b in full["blows"]] \
            == [(b.blow_index, b.sample_time_s, b.delivered_energy_j, b.workpiece_height_m) for b in map(blow, range(3))]
        assert [(e["kind"], e["source"], e["level"]) for e in full["events"]] == [
            ("alarm", "controller: ram position", "WARN"), ("refusal", "hmi:anna", "")]
        assert reader.audit()[0]["job_id"] == job.job_id
    finally:
        reader.close()
    # The job's start and end, three blows, the alarm, the audit entry and its refusal.
    assert spin_until(executor, lambda: probe.level() == "OK"
                      and status_counters(probe.status)["rows_written"] == "8", WAIT_S), probe.status
    counters = status_counters(probe.status)
    assert (counters["rows_dropped"], counters["alarms"], counters["refusals"]) == ("0", "1", "1")


def _malformed_blow() -> Float64MultiArray:
    msg = Float64MultiArray(data=[1.0, 2.0])
    msg.layout.dim = [MultiArrayDimension(label="blow_index,sample_time_s", size=2, stride=2)]
    return msg


def test_bad_messages_are_refused_and_counted_and_the_good_ones_around_them_all_written(
        ros_context, executor, records_url):
    node, probe = start(ros_context, executor, records_url)
    job = started()
    good = json.loads(job.to_json())
    for text_ in ("not json", json.dumps({**good, "extra": 1}), json.dumps({**good, "stamp_s": "NaN"}),
                  job.to_json().replace('"P-42"', '"P\\n42"')):
        probe.jobs.publish(String(data=text_))
    probe.jobs.publish(job.to_msg())
    settled(executor, node, "job_events", 1)  # as the planner sends it: well before the first blow
    probe.blows.publish(_malformed_blow())
    probe.blows.publish(blow(0).to_msg())
    probe.audit.publish(String(data='{"stamp_s": 1}'))
    probe.audit.publish(AuditEntry(1.7e9, "controller", "arm").to_msg())
    probe.alarm("", WARN, "no name")
    probe.diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(level=bytes([9]), name="x")]))
    for counter, count in (("job_events_refused", 4), ("blows_refused", 1), ("audit_refused", 1),
                           ("diagnostics_refused", 2)):
        settled(executor, node, counter, count)
    settled(executor, node, "job_events", 1)
    settled(executor, node, "blows", 1)
    settled(executor, node, "audit_entries", 1)
    reader = RecordsReader(records_url)
    try:
        assert [j["job_id"] for j in reader.jobs()] == [job.job_id]
        assert reader.jobs()[0]["blow_count"] == 1 and len(reader.audit()) == 1
    finally:
        reader.close()
    assert spin_until(executor, lambda: probe.level() == "WARN"
                      and "last refusal" in probe.status.message, WAIT_S), probe.status
    assert node.writer.status().rejected == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_unreachable_database_is_an_error_with_the_reason_and_the_rows_wait_for_it(
        ros_context, executor, tmp_path, backend):
    if backend == "sqlite":
        blocker = tmp_path / "state"
        blocker.write_text("a file where the database's directory should be")
        url = f"sqlite:///{blocker / 'records.db'}"

        def bring_back():
            blocker.unlink()
    else:
        server = require_postgres()
        name = f"records_node_late_{new_job_id()[:8]}"
        url = make_url(server).set(database=name).render_as_string(hide_password=False)
        admin = create_engine(server, isolation_level="AUTOCOMMIT")

        def bring_back():
            with admin.connect() as conn:
                conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        node, probe = start(ros_context, executor, url, buffer_rows=3)
        assert spin_until(executor, lambda: probe.level() == "ERROR", WAIT_S), probe.status
        assert "database unreachable" in probe.status.message
        job = started()
        probe.jobs.publish(job.to_msg())
        for i in range(4):
            probe.blows.publish(blow(i).to_msg())
        assert spin_until(executor, lambda: node.report.counters["blows"] == 4, WAIT_S)
        assert spin_until(executor, lambda: "3 rows in memory (up to 3), 2 dropped" in probe.status.message,
                          WAIT_S), probe.status.message
        bring_back()
        assert spin_until(executor, lambda: node.writer.status().connected and node.writer.status().pending == 0,
                          WAIT_S), node.writer.status()
        # Written; the drops stay counted, and said.
        assert spin_until(executor, lambda: probe.level() == "WARN" and "2 rows dropped" in probe.status.message,
                          WAIT_S), probe.status
        reader = RecordsReader(url)
        try:
            assert reader.jobs()[0]["blow_count"] == 2
        finally:
            reader.close()
        executor.remove_node(node)
        node.close()
        node.destroy_node()
    finally:
        if backend == "postgresql":
            with admin.connect() as conn:
                conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            admin.dispose()
