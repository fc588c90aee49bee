"""A job of the lockstep cell (plant_sim, sensor_driver, controller, planner) recorded at once
into SQLite and PostgreSQL by two records nodes: each database holds the job, with what the
operator set, and exactly the blows /hammer/blows carried, bit for bit."""
from __future__ import annotations

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from conftest import call_service, spin_until
from hammer_msgs_py.adapters import BlowReport
from hammer_msgs_py.names import Services, Topics
from hammer_msgs_py.qos import topic_qos
from records_helpers import BACKENDS, fresh_database

from hammer_control.lab.blows import START_HEIGHT_M, request
from hammer_control.lab.experiments import ControllerSetup
from hammer_control.lab.runner import CellOperator, build_graph
from hammer_control.records.records_node import RecordsNode
from hammer_control.records.records_store import RecordsReader

pytestmark = pytest.mark.slow

BLOW_COUNT = 3
WORKPIECE_M = 0.18
WAIT_S = 60.0


class BlowListener(Node):
    def __init__(self, context):
        super().__init__("records_cell_blows", context=context)
        self.blows: list[BlowReport] = []
        self.create_subscription(Float64MultiArray, Topics.BLOWS, lambda m: self.blows.append(BlowReport.from_msg(m)),
                                 topic_qos(Topics.BLOWS))


def test_a_jobs_blows_in_either_database_are_those_on_the_blows_topic(ros_context, executor, tmp_path):
    energy, rate = request()
    with fresh_database("sqlite", tmp_path) as sqlite_url, fresh_database("postgresql", tmp_path) as pg_url:
        urls = dict(zip(BACKENDS, (sqlite_url, pg_url)))
        nodes = build_graph(ros_context, ControllerSetup("fuzzy_pid", "fuzzy_pid"),
                            initial_ram_height_m=START_HEIGHT_M, workpiece_height_m=WORKPIECE_M,
                            planner_overrides={"program": "continuous", "energy_j": energy, "blow_rate_per_min": rate,
                                               "blow_count": BLOW_COUNT, "part_id": "P-0042", "steel": "42CrMo4"})
        planner = next(n for n in nodes if n.get_name() == "planner")
        recorders = [RecordsNode(context=ros_context, node_name=f"records_{backend}",
                                 parameter_overrides=[Parameter("url", value=url)]) for backend, url in urls.items()]
        operator = CellOperator(context=ros_context)
        listener = BlowListener(ros_context)
        for node in (*nodes, *recorders, operator, listener):
            executor.add_node(node)
        strike = operator.create_client(Trigger, Services.STRIKE)
        assert spin_until(executor, lambda: planner._jobs_pub.get_subscription_count() >= 2
                          and planner._blow_pub.get_subscription_count() >= 3
                          and all(r.writer.status().connected for r in recorders), WAIT_S), \
            (planner._jobs_pub.get_subscription_count(), planner._blow_pub.get_subscription_count(),
             [r.writer.status() for r in recorders])
        assert spin_until(executor, lambda: operator.last_sample_time_s >= 0.0, WAIT_S)
        assert call_service(executor, operator.arm_client, SetBool.Request(data=True), WAIT_S).success
        # The planner sees the armed controller a sample later.
        assert spin_until(executor, lambda: call_service(executor, strike, Trigger.Request(), WAIT_S).success, WAIT_S)
        assert spin_until(executor, lambda: len(listener.blows) >= BLOW_COUNT and not planner.running, WAIT_S)
        for recorder in recorders:
            assert spin_until(executor, lambda: recorder.report.counters["job_events"] == 2
                              and recorder.writer.status().pending == 0, WAIT_S), recorder.writer.status()
        on_topic = [(b.blow_index, b.sample_time_s, b.requested_energy_j, b.delivered_energy_j, b.lift_height_m,
                     b.impact_velocity_mps, b.workpiece_height_m) for b in listener.blows]
        assert len(on_topic) == BLOW_COUNT
        for backend, url in urls.items():
            reader = RecordsReader(url)
            try:
                (job,) = reader.jobs()
                full = reader.job(job["job_id"])
            finally:
                reader.close()
            in_database = [(b["blow_index"], b["time_s"], b["requested_energy_j"], b["delivered_energy_j"],
                            b["lift_height_m"], b["impact_velocity_mps"], b["height_after_m"]) for b in full["blows"]]
            assert in_database == on_topic, backend
            assert (full["program"], full["part_id"], full["steel"], full["start_height_m"], full["target_height_m"],
                    full["outcome"]) == ("continuous", "P-0042", "42CrMo4", WORKPIECE_M, None, "completed"), backend
            assert full["parameters"]["energy_j"] == energy and full["parameters"]["blow_count"] == BLOW_COUNT
            assert full["final_height_m"] == listener.blows[-1].workpiece_height_m
