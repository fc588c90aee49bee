"""The planner node in-process: services, parameters, refusals, reports, and an end-to-end run."""
from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from conftest import call_service, spin_for, spin_until
from hammer_msgs_py.adapters import BlowReport, ControllerStatus, HammerState, ReferenceTrajectory
from hammer_msgs_py.names import Services, Topics
from hammer_msgs_py.qos import EVENT_QOS, REFERENCE_QOS, SAMPLE_QOS

from hammer_control.planner.controller_watch import ControllerWatch
from hammer_control.planner.planner_node import PlannerNode, main
from hammer_control.planner.trajectories import RamTrajectory, Knot

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "config" / "pass_schedule_example.yaml"
MASS_KG = 760.0


class Probe(Node):
    """The rest of the cell, as far as the planner can tell: state in, reference and blows out."""

    def __init__(self, context):
        super().__init__("planner_probe", context=context)
        self.state_pub = self.create_publisher(JointState, Topics.STATE, SAMPLE_QOS)
        self.references: list[ReferenceTrajectory] = []
        self.blows: list[BlowReport] = []
        self.create_subscription(JointTrajectory, Topics.REFERENCE,
                                 lambda m: self.references.append(ReferenceTrajectory.from_msg(m)), REFERENCE_QOS)
        self.create_subscription(Float64MultiArray, Topics.BLOWS,
                                 lambda m: self.blows.append(BlowReport.from_msg(m)), EVENT_QOS)
        self.strike = self.create_client(Trigger, Services.STRIKE)
        self.stop = self.create_client(Trigger, Services.STOP)
        self.status_pub = self.create_publisher(Float64MultiArray, Topics.CONTROLLER_STATUS, SAMPLE_QOS)
        self.controller_armed = True  # the controller's status, sent with every state
        self.controller_estop = False

    def send_state(self, t, position, velocity):
        self.state_pub.publish(HammerState(t, position, velocity, 0.0, 0.0).to_msg())
        self.status_pub.publish(controller_status(t, position, self.controller_armed,
                                                  self.controller_estop).to_msg())


def controller_status(t, position, armed, estop=False):
    return ControllerStatus(t, position, position, 0.0, 0.0, 100.0, 200.0, -5.0, 0.0, 0.0,
                            -5.0, 2, armed, estop)


@pytest.fixture
def cell(ros_context, executor):
    def make(**overrides):
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        planner = PlannerNode(context=ros_context, parameter_overrides=params)
        probe = Probe(ros_context)
        executor.add_node(planner)
        executor.add_node(probe)
        return planner, probe
    return make


def feed(executor, planner, probe, t, position, velocity):
    """Publish one state and spin until the planner has handled it."""
    count = planner.report.counters["states"] + planner.report.counters["states_refused"]
    statuses = planner.report.counters["statuses"]
    probe.send_state(t, position, velocity)
    assert spin_until(executor, lambda: planner.report.counters["states"]
                      + planner.report.counters["states_refused"] > count, 5.0)
    assert spin_until(executor, lambda: planner.report.counters["statuses"] > statuses, 5.0)
    sent = planner.report.counters["references_published"]
    spin_until(executor, lambda: len(probe.references) >= sent, 2.0)
    blows = planner.report.counters["blows"]
    spin_until(executor, lambda: len(probe.blows) >= blows, 2.0)


def as_trajectory(ref: ReferenceTrajectory) -> RamTrajectory:
    knots = tuple(Knot(t, p, v) for t, p, v in zip(ref.times_s, ref.positions_m, ref.velocities_mps))
    return RamTrajectory(knots, ("x",) * len(knots))


def test_strike_without_state_is_refused(cell, executor):
    planner, probe = cell()
    response = call_service(executor, probe.strike, Trigger.Request())
    assert not response.success and "no state" in response.message
    assert planner.report.counters["requests_refused"] == 1


@pytest.mark.parametrize("changes,reason", [
    ({"energy_j": 60e3}, "stroke and pressure allow"),
    ({"energy_j": math.nan}, "finite"),
    ({"blow_rate_per_min": 160.0}, "above maximum"),
    ({"controller_status_timeout_s": 0.0}, "below minimum"),
    ({"controller_status_timeout_s": math.inf}, "finite"),
    ({"program": "continuous", "energy_j": 30e3, "blow_rate_per_min": 100.0}, "at most"),
    ({"program": "continuous", "energy_j": 12e3, "blow_rate_per_min": 140.0}, "closed loop"),
    ({"program": "forge_to_pass", "target_height_m": 0.2}, "above the"),
    ({"program": "forge_to_pass", "target_height_m": 0.0}, "above the anvil"),
    ({"program": "forge_to_pass", "max_energy_j": 50e3}, "stroke and pressure allow"),
    ({"program": "pass_schedule", "pass_schedule_file": "/nonexistent/schedule.yaml"}, "cannot be read"),
    ({"program": "pass_schedule"}, "needs a file"),
    ({"program": "hammer_time"}, "expected one of"),
])
def test_impossible_parameters_are_refused_with_the_reason(cell, changes, reason):
    planner, _ = cell()
    params = [Parameter(k, value=v) for k, v in changes.items()]
    result = planner.set_parameters_atomically(params)
    assert not result.successful and reason in result.reason
    assert planner.parameter_refusals["refused"] >= 1
    # The node keeps running and still takes a good value.
    assert planner.set_parameters([Parameter("energy_j", value=8000.0)])[0].successful
    assert planner.values["energy_j"] == 8000.0
    assert planner._reports()[0].counters["parameters_refused"] >= 1


def test_wrong_parameter_type_is_refused(cell):
    planner, _ = cell()
    result = planner.set_parameters([Parameter("energy_j", value="strong")])[0]
    assert not result.successful and "type" in result.reason
    assert planner.values["energy_j"] == 12000.0


def test_corrupt_pass_schedule_file_is_refused(cell, tmp_path):
    bad = tmp_path / "schedule.yaml"
    bad.write_text("kind: hammer_pass_schedule\nversion: 1\nworkpiece_height_m: 0.18\npasses: [{target_height_m: .nan}]\n")
    planner, _ = cell()
    result = planner.set_parameters_atomically([Parameter("program", value="pass_schedule"),
                                                Parameter("pass_schedule_file", value=str(bad))])
    assert not result.successful and "finite" in result.reason


def test_corrupt_states_are_counted_and_ignored(cell, executor):
    planner, probe = cell()
    msg = JointState(name=["ram", "servo"], position=[float("nan"), 0.0], velocity=[0.0, 0.0])
    probe.state_pub.publish(msg)
    assert spin_until(executor, lambda: planner.report.counters["states_refused"] == 1)
    feed(executor, planner, probe, 0.004, 0.9, 0.0)
    assert planner.last_sample.ram_position_m == 0.9


def test_single_blow_publishes_the_cycle_and_one_labelled_report(cell, executor):
    """Synthetic states: the ram follows the reference, falls at 50 m/s^2, stops on the billet."""
    planner, probe = cell(energy_j=12000.0)
    t = 0.004
    feed(executor, planner, probe, t, 0.9, 0.0)
    response = call_service(executor, probe.strike, Trigger.Request())
    assert response.success, response.message
    assert spin_until(executor, lambda: len(probe.references) == 1)
    cycle = as_trajectory(probe.references[0])
    start = probe.references[0].start_time_s
    lift = max(p for p in probe.references[0].positions_m[1:3])
    strike_at = start + probe.references[0].times_s[2]  # lift, settle, then strike
    fall_start = None
    v_hit = None
    while not probe.blows and t < 6.0:
        t += 0.004
        if t < strike_at:
            y, v = cycle.sample(t - start)
        else:
            fall_start = fall_start or t
            tau = t - fall_start
            y, v = lift - 25.0 * tau * tau, -50.0 * tau
            if y <= 0.18:
                v_hit = v_hit or math.sqrt(2 * 50.0 * (lift - 0.18))
                y, v = 0.176, 0.0  # the billet stops it and keeps 4 mm of it
        feed(executor, planner, probe, t, y, v)
    assert len(probe.blows) == 1
    blow = probe.blows[0]
    assert blow.requested_energy_j == 12000.0
    assert blow.delivered_energy_j == pytest.approx(0.5 * MASS_KG * v_hit ** 2, rel=0.01)
    assert blow.workpiece_height_m == pytest.approx(0.176, abs=1e-4)
    assert blow.lift_height_m == pytest.approx(lift, abs=0.003)
    assert len(probe.references) >= 2  # the settle hold and the return after the impact
    assert probe.references[-1].positions_m[-1] > 0.5


def test_stop_before_the_strike_returns_and_ends(cell, executor):
    planner, probe = cell(energy_j=12000.0)
    feed(executor, planner, probe, 0.004, 0.9, 0.0)
    assert call_service(executor, probe.strike, Trigger.Request()).success
    assert not call_service(executor, probe.strike, Trigger.Request()).success  # one program at a time
    feed(executor, planner, probe, 0.008, 0.9, 0.0)
    response = call_service(executor, probe.stop, Trigger.Request())
    assert response.success and "safe return" in response.message
    t = 0.008
    while planner.running and t < 5.0:
        t += 0.004
        feed(executor, planner, probe, t, 0.9, 0.0)
    assert not planner.running and probe.blows == []
    assert "stopped" in planner.last_outcome
    assert call_service(executor, probe.stop, Trigger.Request()).message.startswith("idle")


def test_example_pass_schedule_end_to_end_with_the_plant_core(cell, executor):
    """The node in the loop: plant core + controller core step in lockstep with /hammer/state."""
    from hammer_control.lab.planner_closed_loop import ClosedLoop

    planner, probe = cell(program="pass_schedule", pass_schedule_file=str(EXAMPLE))
    loop = ClosedLoop(ram_height_m=0.9, workpiece_height_m=0.18)
    applied = 0

    def step_and_feed():
        nonlocal applied
        truth = loop.plant.truth
        feed(executor, planner, probe, truth.time_s + 1e-9, truth.ram_height_m, truth.ram_velocity_mps)
        while applied < len(probe.references):
            ref = probe.references[applied]
            as_cycle = as_trajectory(ref)
            from hammer_control.planner.program_events import TimedTrajectory
            loop.apply(TimedTrajectory(ref.start_time_s, as_cycle, ref.window))  # the window it was sent with
            applied += 1
        loop.step()

    step_and_feed()
    response = call_service(executor, probe.strike, Trigger.Request())
    assert response.success, response.message
    while (planner.running or applied < len(probe.references)) and loop.plant.truth.time_s < 80.0:
        step_and_feed()
    assert not planner.running
    assert loop.plant.truth.workpiece_height_m == pytest.approx(0.150, abs=1e-3)
    assert len(probe.blows) >= 3
    assert [b.blow_index for b in probe.blows] == list(range(len(probe.blows)))
    assert probe.blows[-1].workpiece_height_m == pytest.approx(0.150, abs=1e-3)


def test_help_exits_cleanly(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["planner", "--help"])
    assert exit_info.value.code == 0
    assert "Blow-energy planner" in capsys.readouterr().out


def test_bad_start_parameter_ends_the_process_with_a_reason(capsys):
    code = main(["planner", "--ros-args", "-p", "energy_j:=-5.0"])
    assert code == 2
    assert "energy_j" in capsys.readouterr().err


def test_calibration_file_is_loaded_and_a_corrupt_one_refused(ros_context, tmp_path):
    from hammer_msgs_py.errors import ContractError
    from hammer_control.planner.energy_calibration import CalibrationResult, save_calibration
    from hammer_control.planner.energy_model import EnergyModelParams

    good = tmp_path / "calibration.yaml"
    params = EnergyModelParams(mechanical_efficiency=0.9)
    save_calibration(good, CalibrationResult(params, ("mechanical_efficiency",), 0.5, 0.8, 4))
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter("calibration_file", value=str(good))])
    assert node.model.mechanical_efficiency == 0.9
    node.destroy_node()
    bad = tmp_path / "bad.yaml"
    bad.write_text("{{{ not yaml")
    with pytest.raises(ContractError, match="not valid YAML"):
        PlannerNode(context=ros_context, parameter_overrides=[Parameter("calibration_file", value=str(bad))])


def test_refusals_are_counted_on_diagnostics(cell, executor):
    from diagnostic_msgs.msg import DiagnosticArray
    from hammer_msgs_py.diagnostics import status_counters
    from hammer_msgs_py.qos import DIAGNOSTICS_QOS

    planner, probe = cell()
    received = []
    probe.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, received.append, DIAGNOSTICS_QOS)
    assert not planner.set_parameters([Parameter("energy_j", value=60e3)])[0].successful
    assert not call_service(executor, probe.strike, Trigger.Request()).success  # no state yet
    planner.publish_diagnostics()
    # The node's first report (sent as it was built) may come first: the one after the
    # refusals names the latest of them.
    def after_refusals():
        return [s for m in received for s in m.status
                if s.name.startswith("planner") and "no state" in status_counters(s).get("last_refusal", "")]

    assert spin_until(executor, lambda: after_refusals())
    status = after_refusals()[0]
    values = status_counters(status)
    assert int(values["requests_refused"]) == 2 and int(values["parameters_refused"]) == 1
    assert "no state" in values["last_refusal"]
    assert status.level == bytes([1])  # WARN while a refusal is the latest news


@pytest.mark.parametrize("armed,estop,reason", [
    (False, False, "not armed"),
    (False, True, "estop latched"),
])
def test_strike_is_refused_unless_the_controller_reports_armed(cell, executor, armed, estop, reason):
    planner, probe = cell()
    probe.controller_armed, probe.controller_estop = armed, estop
    feed(executor, planner, probe, 0.004, 1.0, 0.0)
    response = call_service(executor, probe.strike, Trigger.Request())
    assert not response.success and reason in response.message
    assert planner.report.counters["requests_refused"] == 1 and probe.references == []
    # The handle's blow button is refused the same way.
    probe.create_publisher(Empty, Topics.BLOW_REQUEST, EVENT_QOS).publish(Empty())
    assert spin_until(executor, lambda: planner.report.counters["blow_requests"] == 1)
    assert planner.report.counters["requests_refused"] == 2 and not planner.running
    # Armed again: the same request starts.
    probe.controller_armed, probe.controller_estop = True, False
    feed(executor, planner, probe, 0.008, 1.0, 0.0)
    assert call_service(executor, probe.strike, Trigger.Request()).success


def test_strike_is_refused_when_the_controller_status_is_stale(cell, executor):
    planner, probe = cell(controller_status_timeout_s=0.05)
    feed(executor, planner, probe, 0.004, 1.0, 0.0)
    # States go on, the controller's status stops (a dead controller).  A lag counts once it
    # has lasted the timeout on the planner's own clock (not a stall of the planner's).
    k = 1
    deadline = time.monotonic() + 10.0
    while "not answering" not in (planner.controller.not_ready_reason() or "") and time.monotonic() < deadline:
        k += 1
        probe.state_pub.publish(HammerState(0.004 * k, 1.0, 0.0, 0.0, 0.0).to_msg())
        spin_for(executor, 0.01)
    assert 0.004 * k > 0.05
    response = call_service(executor, probe.strike, Trigger.Request())
    assert not response.success and "not answering" in response.message


def test_a_lag_the_planner_caused_itself_is_not_a_dead_controller():
    """After the planner was busy, queued states may come before the statuses beside them."""
    watch = ControllerWatch(timeout_s=0.1)
    watch.observe(1.0, True, False)
    watch.on_state(1.3, planner_time_s=50.0)  # the planner took the newest state first
    assert watch.not_ready_reason() is None
    watch.observe(1.296, True, False)
    watch.on_state(1.304, planner_time_s=50.001)
    assert watch.not_ready_reason() is None
    # A controller that stays silent is one.
    watch.on_state(1.5, planner_time_s=50.05)
    watch.on_state(1.6, planner_time_s=50.16)
    assert "not answering" in watch.not_ready_reason()


def test_program_ends_with_the_reason_when_the_controller_disarms(cell, executor):
    planner, probe = cell()
    feed(executor, planner, probe, 0.004, 1.0, 0.0)
    assert call_service(executor, probe.strike, Trigger.Request()).success
    feed(executor, planner, probe, 0.008, 1.0, 0.0)
    assert planner.running
    probe.controller_armed, probe.controller_estop = False, True
    feed(executor, planner, probe, 0.012, 1.0, 0.0)
    feed(executor, planner, probe, 0.016, 1.0, 0.0)
    assert not planner.running
    assert "aborted" in planner.last_outcome and "estop" in planner.last_outcome
    report = planner._reports()[0]
    assert report.counters["programs_aborted"] == 1 and "estop" in report.values["last_refusal"]


def test_references_from_a_measurement_above_the_top_stop_stay_in_the_contract(cell, executor):
    """The measured height at the top stop lies above 1.0 m by the noise; the reference may not."""
    planner, probe = cell()
    feed(executor, planner, probe, 0.004, 1.0 + 1.2e-4, 0.0)
    response = call_service(executor, probe.strike, Trigger.Request())
    assert response.success, response.message
    assert spin_until(executor, lambda: len(probe.references) == 1)
    assert planner.report.counters["publish_errors"] == 0
    assert probe.references[0].positions_m[0] == 1.0


def test_a_corrupt_controller_status_is_refused_counted_and_ignored(cell, executor):
    planner, probe = cell()
    feed(executor, planner, probe, 0.004, 1.0, 0.0)
    bad = controller_status(0.008, 1.0, True).to_msg()
    bad.data[0] = float("nan")  # sample_time_s
    probe.status_pub.publish(bad)
    assert spin_until(executor, lambda: planner.report.counters["statuses_refused"] == 1)
    assert "controller status refused" in planner.last_refusal
    assert planner.controller.status_time_s == pytest.approx(0.004)  # the good one stands
    assert call_service(executor, probe.strike, Trigger.Request()).success
