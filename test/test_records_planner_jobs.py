"""The planner's job events on /hammer/planner/jobs: a started event when a program starts (its
id, program, parameters as they stood, part and steel, start and target heights) and an ended
one with the outcome when it ends; a refused strike starts no job."""
from __future__ import annotations

import pytest
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from conftest import call_service, spin_until
from hammer_msgs_py.names import Topics
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.records_messages import JobEvent
from test_planner_node import cell, feed  # noqa: F401 - cell: the planner node's fixture

from hammer_control.planner.planner_node import job_outcome

WAIT_S = 10.0


class JobListener(Node):
    def __init__(self, context):
        super().__init__("job_listener", context=context)
        self.events: list[JobEvent] = []
        self.create_subscription(String, Topics.JOBS, lambda m: self.events.append(JobEvent.from_msg(m)),
                                 topic_qos(Topics.JOBS))


@pytest.fixture
def jobs(ros_context, executor):
    listener = JobListener(ros_context)
    executor.add_node(listener)
    return listener


def connected(executor, planner) -> None:
    assert spin_until(executor, lambda: planner._jobs_pub.get_subscription_count() >= 1, WAIT_S)


def test_a_stopped_program_starts_and_ends_its_job_with_what_the_operator_set(cell, executor, jobs):
    planner, probe = cell(program="forge_to_pass", target_height_m=0.15, part_id="P-0042", steel="42CrMo4")
    connected(executor, planner)
    feed(executor, planner, probe, 0.004, 0.9, 0.0)
    assert call_service(executor, probe.strike, Trigger.Request()).success
    assert spin_until(executor, lambda: len(jobs.events) == 1, WAIT_S)
    start = jobs.events[0]
    assert (start.event, start.program, start.part_id, start.steel, start.start_height_m, start.target_height_m) == \
        ("started", "forge_to_pass", "P-0042", "42CrMo4", 0.18, 0.15)
    assert start.parameters == planner.values and start.outcome == ""
    feed(executor, planner, probe, 0.008, 0.9, 0.0)
    assert call_service(executor, probe.stop, Trigger.Request()).success
    t = 0.008
    while planner.running and t < 5.0:
        t += 0.004
        feed(executor, planner, probe, t, 0.9, 0.0)
    assert spin_until(executor, lambda: len(jobs.events) == 2, WAIT_S)
    end = jobs.events[1]
    assert (end.event, end.job_id, end.outcome, end.reason) == ("ended", start.job_id, "stopped",
                                                                 "stopped before the strike")
    assert end.stamp_s >= start.stamp_s and end.parameters == start.parameters


def test_a_program_the_controller_ends_is_an_aborted_job_and_a_refused_strike_no_job(cell, executor, jobs):
    planner, probe = cell()
    connected(executor, planner)
    assert not call_service(executor, probe.strike, Trigger.Request()).success  # no state yet
    feed(executor, planner, probe, 0.004, 1.0, 0.0)
    assert call_service(executor, probe.strike, Trigger.Request()).success
    feed(executor, planner, probe, 0.008, 1.0, 0.0)
    probe.controller_armed, probe.controller_estop = False, True
    feed(executor, planner, probe, 0.012, 1.0, 0.0)
    feed(executor, planner, probe, 0.016, 1.0, 0.0)
    assert spin_until(executor, lambda: len(jobs.events) == 2, WAIT_S)
    start, end = jobs.events
    assert (start.program, start.target_height_m, end.outcome) == ("single", None, "aborted")
    assert "estop" in end.reason and end.job_id == start.job_id


@pytest.mark.parametrize("message, stop, outcome", [
    ("within tolerance (+0.25 mm)", False, "completed"),
    ("program complete", True, "stopped"),  # a strike under way landed, then it stopped
    ("aborted: controller disarmed", True, "aborted"),
    ("no impact detected; program ended after a safe return", False, "aborted"),
    ("next blow refused: energy_j=...: above the 30000 J", False, "refused"),
    ("blow refused: refused: a program is running", False, "refused"),
    ("move not sent: ...", False, "aborted"),
    ("stopped", True, "stopped"),
])
def test_the_outcome_of_each_way_a_job_ends(message, stop, outcome):
    assert job_outcome(message, stop) == outcome
