"""The planner node: /hammer/state in, ram references and blow reports out.

A thin shell over the planner core: parameters (``hammer_msgs_py.params_planner``) choose
and describe the blow program, ``/hammer/planner/strike`` starts it, every state sample
goes to the program, and what the program answers is published: a JointTrajectory on
``/hammer/reference``, one labelled report per blow on ``/hammer/blows``, and a job record
(JobEvent) on ``/hammer/planner/jobs`` when a program or job starts and when it ends.
``/hammer/planner/stop`` ends the program after a safe return; each request to either, and
each parameter set, goes on ``/hammer/audit`` with its caller (hammer_msgs_py.audit_trail).  Every reference is stamped
with the sample time of the state it answers, never with this node's clock, so the
planner's host clock does not enter the control path (docs/DEPLOYMENT.md).  The planner
yields the reference topic to any other writer (the operating handle wins): a reference
from another node ends the program at once, and a strike is refused until the topic has
been quiet of others for ``REFERENCE_YIELD_S`` (hammer_msgs_py.writers).  An impossible request is
refused with its reason (parameter result or service response) and counted on
``/diagnostics``; the node keeps running.  A strike that comes before the planner is ready
(no state yet, the controller's armed status not seen yet) waits up to ``STRIKE_WAIT_S``
without blocking the executor, then starts or is refused (hammer_msgs_py.service_wait).
"""
from __future__ import annotations

import sys
import time
from typing import Any, Protocol, Sequence, TypeVar

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from hammer_msgs_py.adapters import (BlowReport, ControllerStatus, HammerState, InterlockStatus,
                                     ManipulatorMove, ManipulatorReady, ManipulatorState,
                                     ReferenceTrajectory)
from hammer_msgs_py.audit_trail import AuditTrail
from hammer_msgs_py.clock_offset import describe_offset, offset_ms
from hammer_msgs_py.diagnostics import OK, WARN, DiagnosticReport
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Nodes, Services, Topics
from hammer_msgs_py.parameters import declare
from hammer_msgs_py.params_planner import PLANNER_PARAMS
from hammer_msgs_py.qos import topic_qos, watch_qos
from hammer_msgs_py.records_messages import JOB_STARTED, MAX_REASON_CHARS, JobEvent, new_job_id
from hammer_msgs_py.runtime import attach_diagnostics, destroyed_if_init_fails, run_node
from hammer_msgs_py.service_wait import ReadyFuture, ReadyWait
from hammer_msgs_py.writers import ForeignWriterWatch, OwnPayloads, names_text, poll_writers, Writer

from hammer_control.planner.energy_calibration import load_calibration
from hammer_control.planner import interlock
from hammer_control.planner.controller_watch import ControllerWatch
from hammer_control.planner.draw_out_plan import DrawOut
from hammer_control.planner.draw_out_job import Action, AxisPlan, DrawOutJob
from hammer_control.planner.energy_model import EnergyModelParams
from hammer_control.planner.planner_errors import RequestRefused
from hammer_control.planner.learning import EnergyLearner, LiftOffsetLearner
from hammer_control.planner.blow_sequencer import BlowProgram
from hammer_control.planner.energy_policies import (ContinuousBlows, EnergyPolicy, ForgeToPass, PassSchedule,
                                                    SingleBlow)
from hammer_control.planner.program_events import ProgramEvent, StateSample
from hammer_control.planner.settings import build_program, check_request, draw_out_spec, draw_out_values, planner_config

_COUNTERS = ("states", "states_refused", "strikes_accepted", "requests_refused", "blows",
             "references_published", "missed_blows", "strike_delays", "late_strikes", "stops",
             "publish_errors", "blow_requests", "statuses", "statuses_refused", "programs_aborted",
             "statuses_refused_clock", "foreign_references",
             "foreign_references_refused", "readiness", "readiness_refused", "manipulator_states",
             "manipulator_states_refused", "strikes_held", "cycles_stopped", "manipulator_moves",
             "jobs_started", "jobs_finished")

Decoded = TypeVar("Decoded", covariant=True)

# A strike that comes before the planner is ready (no state yet, or the controller's armed
# status not seen yet: it lags the arm by a sample or two) waits this long (steady time),
# then is refused with the reason (hammer_msgs_py.service_wait).
STRIKE_WAIT_S = 2.0


def job_outcome(message: str, stop_requested: bool) -> str:
    """A job record's outcome from how the program or draw-out job ended: ``message`` is its
    own account (blow_sequencer, draw_out_job, this node's _end_job), ``stop_requested``
    whether the operator asked it to stop.  docs/RECORDS.md, "Jobs"."""
    if message.startswith(("aborted", "no impact detected", "move not sent")):
        return "aborted"
    if stop_requested:
        return "stopped"
    if message.startswith(("next blow refused", "blow refused")):
        return "refused"
    return "completed"


def job_program(policy: EnergyPolicy) -> tuple[str, float | None]:
    """A program's name and target height (None without one) for its job record."""
    if isinstance(policy, ForgeToPass):
        return "forge_to_pass", policy.target_height_m
    if isinstance(policy, PassSchedule):
        return "pass_schedule", policy.passes[-1].target_height_m if policy.passes else None
    if isinstance(policy, ContinuousBlows):
        return "continuous", None
    return "single", None  # the strike service's single blow, or the handle's


class _FromBytes(Protocol[Decoded]):
    """An adapter class of the contract: its kind from a raw subscription's message."""

    def from_bytes(self, raw: bytes) -> Decoded: ...


@destroyed_if_init_fails
class PlannerNode(Node):
    parameter_refusals: dict[str, int]  # set by declare()

    def __init__(self, *, context: Context | None = None, parameter_overrides: list[Parameter] | None = None,
                 node_name: str = Nodes.PLANNER) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.report = DiagnosticReport(name=f"{self.get_name()}: blow-energy planner")
        for counter in _COUNTERS:
            self.report.counters[counter] = 0
        self.last_refusal = ""
        self.last_outcome = ""
        self.values: dict[str, Any] = declare(self, PLANNER_PARAMS, on_change=self._on_parameters)
        model = EnergyModelParams()
        if self.values["calibration_file"]:
            try:
                model = load_calibration(self.values["calibration_file"], model)
            except RequestRefused as refusal:
                raise ContractError("calibration_file", refusal.value, refusal.reason) from None
        self.model = model
        self.config = planner_config(self.values, model)
        self.energy_learner = EnergyLearner(gain=self.config.energy_learning_gain)
        self.lift_learner = LiftOffsetLearner(gain=self.config.lift_offset_gain)
        self.program: BlowProgram | None = None
        self.last_sample: StateSample | None = None
        self.last_blow: BlowReport | None = None
        self.controller = ControllerWatch(float(self.values["controller_status_timeout_s"]),
                                          float(self.values["clock_tolerance_s"]))

        self._reference_pub = self.create_publisher(JointTrajectory, Topics.REFERENCE,
                                                    topic_qos(Topics.REFERENCE))
        self._blow_pub = self.create_publisher(Float64MultiArray, Topics.BLOWS, topic_qos(Topics.BLOWS))
        self.create_subscription(JointState, Topics.STATE, self._on_state, topic_qos(Topics.STATE), raw=True)
        self.create_subscription(Float64MultiArray, Topics.CONTROLLER_STATUS, self._on_controller_status,
                                 topic_qos(Topics.CONTROLLER_STATUS), raw=True)
        self.create_subscription(Empty, Topics.BLOW_REQUEST, self._on_blow_request,
                                 topic_qos(Topics.BLOW_REQUEST))
        self._own_references = OwnPayloads()
        self.other_writers = ForeignWriterWatch()
        self.other_writer_names = "none"
        # Other writers' references as they come from now on (watch_qos: volatile, so a
        # reference another node sent long ago does not count as one sent now).
        self.create_subscription(JointTrajectory, Topics.REFERENCE, self._on_reference,
                                 watch_qos(Topics.REFERENCE), raw=True)
        # The interlock with the manipulator (draw_out): docs/INTERFACES.md, "Interlock".
        self.permit = interlock.PermitWatch(float(self.values["permit_timeout_s"]))
        self.job: DrawOutJob | None = None
        self.job_result: dict[str, Any] = {}
        self._interlock_pub = self.create_publisher(Float64MultiArray, Topics.INTERLOCK,
                                                    topic_qos(Topics.INTERLOCK))
        self._held_pub = self.create_publisher(String, Topics.STRIKES_HELD, topic_qos(Topics.STRIKES_HELD))
        # Job records (docs/RECORDS.md): a JobEvent when a program or job starts and when it ends.
        self._jobs_pub = self.create_publisher(String, Topics.JOBS, topic_qos(Topics.JOBS))
        self.open_job: JobEvent | None = None  # the started event of the program or job under way
        self._job_stop_requested = False
        self._move_pub = self.create_publisher(JointTrajectory, Topics.MANIPULATOR_COMMAND,
                                               topic_qos(Topics.MANIPULATOR_COMMAND))
        self.create_subscription(Float64MultiArray, Topics.MANIPULATOR_READY, self._on_readiness,
                                 topic_qos(Topics.MANIPULATOR_READY), raw=True)
        self.create_subscription(JointState, Topics.MANIPULATOR_STATE, self._on_manipulator,
                                 topic_qos(Topics.MANIPULATOR_STATE), raw=True)
        self._last_phase: str | None = None
        self._interlock_sent_s = -1e9
        # Every request, with its caller, on /hammer/audit (hammer_msgs_py.audit_trail).
        self.audit = AuditTrail(self, self.report)
        strike = self.audit.serve(Trigger, Services.STRIKE, self._on_strike)
        self.ready = ReadyWait(self)
        self.ready.answer_when_ready(strike, self._strike_waits_for)
        self.audit.serve(Trigger, Services.STOP, self._on_stop)
        self.audit.watch_parameters()
        self.publish_diagnostics = attach_diagnostics(self, self._reports, self.values["diagnostics_period_s"])

    # ------------------------------------------------------------------ internals
    @property
    def running(self) -> bool:
        return self.program is not None

    def _refuse(self, counter: str, reason: str) -> str:
        self.report.count(counter)
        self.last_refusal = reason
        self.get_logger().warning(reason, throttle_duration_sec=1.0)
        return reason

    def _refuse_request(self, reason: str | RequestRefused) -> str:
        """A refused program, job or strike request: counted, worded "refused: <reason>"."""
        return self._refuse("requests_refused", f"refused: {reason}")

    def _job_started(self, program: str, start_height_m: float, target_height_m: float | None) -> None:
        """Open a job record: its id, the program and the parameters as they stand now."""
        v = self.values
        self._job_stop_requested = False
        self.open_job = JobEvent(new_job_id(), JOB_STARTED, self._clock_s(), program, dict(v), v["part_id"],
                                 v["steel"], start_height_m, target_height_m)
        self._publish_job(self.open_job)

    def _job_ended(self, message: str) -> None:
        """Close the open job record (if any) with its outcome and ``message`` as the reason."""
        job, self.open_job = self.open_job, None
        if job is not None:
            outcome = job_outcome(message, self._job_stop_requested)
            self._publish_job(job.ended(self._clock_s(), outcome, message[:MAX_REASON_CHARS]))

    def _publish_job(self, event: JobEvent) -> None:
        try:
            msg = event.to_msg()
        except ContractError as err:
            self._refuse("publish_errors", f"job event not published: {err}")
            return
        self._jobs_pub.publish(msg)

    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reports(self) -> list[DiagnosticReport]:
        r = self.report
        r.counters["parameters_refused"] = self.parameter_refusals["refused"]
        level, message = OK, "idle"
        if self.program is not None:  # running
            message = f"running {self.values['program']} ({self.program.phase})"
        if self.last_refusal:
            level, message = WARN, f"{message}; last refusal: {self.last_refusal}"
        r.set(level, message)
        r.values["program"] = self.values["program"]
        r.values["last_refusal"] = self.last_refusal
        r.values["last_outcome"] = self.last_outcome
        r.values["controller"] = self.controller.not_ready_reason() or "armed"
        r.counters["strike_waits"] = self.ready.waits
        r.counters["strike_waits_timed_out"] = self.ready.waits_timed_out
        r.values["other_reference_writers"] = self.other_writer_names
        r.values["energy_ratio"] = f"{self.energy_learner.ratio:.4f}"
        r.values["permit"] = self.permit.refusal(self.last_sample.time_s) or "fresh" if self.last_sample else "no state"
        if self.job is not None:
            r.values["draw_out"] = (f"pass {self.job.job.pass_index}, blow {self.job.job.blows}, "
                                    f"{self.job.state}")
        r.values["lift_offset_m"] = f"{self.lift_learner.offset_m:.4f}"
        r.values["clock_tolerance_s"] = f"{self.controller.clock_tolerance_s:g}"
        r.values["status_lead_offset_beyond_ms"] = offset_ms(self.controller.status_lead.last_beyond_s)
        if self.last_blow is not None:
            b = self.last_blow
            r.values["last_energy_error_pct"] = (
                f"{100.0 * (b.delivered_energy_j - b.requested_energy_j) / b.requested_energy_j:.2f}")
        return [r]

    # ------------------------------------------------------------------ parameters
    def _on_parameters(self, accepted: dict[str, Any]) -> str | None:
        merged = {**self.values, **accepted}
        try:
            config = planner_config(merged, self.model)
            check_request(merged, config)
        except RequestRefused as refusal:
            return self._refuse("requests_refused", str(refusal))
        self.values = merged
        self.config = config
        self.energy_learner.gain = config.energy_learning_gain
        self.lift_learner.gain = config.lift_offset_gain
        self.controller.timeout_s = float(merged["controller_status_timeout_s"])
        self.permit.timeout_s = float(merged["permit_timeout_s"])
        self.controller.set_clock_tolerance(merged["clock_tolerance_s"])
        return None

    # ------------------------------------------------------------------ state
    def _decoded(self, kind: _FromBytes[Decoded], raw: bytes, refused: str, what: str) -> Decoded | None:
        """``raw`` (a raw subscription's message) as ``kind``, or None once refused: counted
        under ``refused`` with the reason ("<what> refused: ...")."""
        try:
            return kind.from_bytes(raw)
        except ContractError as err:
            self._refuse(refused, f"{what} refused: {err}")
            return None

    def _on_state(self, raw: bytes) -> None:
        state = self._decoded(HammerState, raw, "states_refused", "state")
        if state is None:
            return
        self.report.count("states")
        sample = StateSample(state.sample_time_s, state.ram_position_m, state.ram_velocity_mps)
        self.last_sample = sample
        self.controller.on_state(sample.time_s, time.monotonic())
        if self.job is not None:
            self._job_sample(sample, self.job)
            return
        if self.program is None:
            return
        reason = self.controller.not_ready_reason()
        if reason is not None:
            self._refuse("programs_aborted", f"program aborted: {reason}")
            self._handle(self.program.abort(reason))
            return
        self._handle(self.program.update(sample))

    def _on_controller_status(self, raw: bytes) -> None:
        status = self._decoded(ControllerStatus, raw, "statuses_refused", "controller status")
        if status is None:
            return
        self.report.count("statuses")
        lead_s = self.controller.observe(status.sample_time_s, status.armed, status.estop_latched,
                                         time.monotonic())
        if lead_s is not None:
            self._refuse("statuses_refused_clock",
                         f"controller status refused: stamped {describe_offset(lead_s)} the newest "
                         f"state (tolerance {self.controller.clock_tolerance_s:g} s): its clock "
                         "disagrees with the sensor driver's")

    def _handle(self, event: ProgramEvent) -> None:
        if event.trajectory is not None:
            times, positions, velocities = event.trajectory.trajectory.arrays()
            try:
                # Every program move takes the full valve window; fast returns also the
                # valve characteristic's feedforward (docs/CONTROL.md).
                msg = ReferenceTrajectory(event.trajectory.start_time_s, times, positions, velocities,
                                          window=event.trajectory.window).to_msg()
            except ContractError as err:
                self._refuse("publish_errors", f"reference not published: {err}")
            else:
                self._reference_pub.publish(self._own_references.sent(serialize_message(msg)))
                self.report.count("references_published")
        if event.blow is not None:
            b = event.blow
            report = BlowReport(b.blow_index, b.time_s, b.requested_energy_j, b.delivered_energy_j,
                                b.lift_height_m, b.impact_velocity_mps, b.workpiece_height_m)
            try:
                self._blow_pub.publish(report.to_msg())
            except ContractError as err:
                self._refuse("publish_errors", f"blow report not published: {err}")
            self.last_blow = report
            self.report.count("blows")
            # The next program starts on the workpiece as this one leaves it.
            self.values["workpiece_height_m"] = b.workpiece_height_m
        if event.finished:
            program = self.program
            assert program is not None  # a finished event is the running program's
            if self.job is not None:
                self.program = None
                blow = program.blows[-1] if program.blows else None
                now = self.last_sample.time_s if self.last_sample is not None else 0.0
                self._job_action(self.job.cycle_ended(
                    now, blow.workpiece_height_m if blow is not None else None,
                    blow.delivered_energy_j if blow is not None else 0.0))
                return
            self.report.counters["missed_blows"] += program.missed_blows
            self.report.counters["strike_delays"] += program.strike_delays
            self.report.counters["late_strikes"] += program.late_strikes
            self.last_outcome = program.message
            self.get_logger().info(f"program ended: {program.message}")
            self.program = None
            self._job_ended(program.message)
            self.publish_diagnostics()

    # ------------------------------------------------------------------ draw_out and the interlock
    def _on_readiness(self, raw: bytes) -> None:
        r = self._decoded(ManipulatorReady, raw, "readiness_refused", "manipulator readiness")
        if r is None:
            return
        self.report.count("readiness")
        self.permit.observe(r)

    def _on_manipulator(self, raw: bytes) -> None:
        m = self._decoded(ManipulatorState, raw, "manipulator_states_refused", "manipulator state")
        if m is None:
            return
        self.report.count("manipulator_states")
        if self.job is not None:
            self.job.on_pose(m.travel_m, m.rotation_rad)

    def _phase(self) -> str:
        if self.program is None:
            return interlock.CLEAR
        if self.program.phase == "returning":
            return interlock.RETURNING
        if self.program.on_workpiece:
            return interlock.ON_WORKPIECE
        return interlock.STRIKING

    def _publish_interlock(self, now_s: float, force: bool = False) -> None:
        phase = self._phase()
        if not force and phase == self._last_phase and now_s - self._interlock_sent_s < self.values["interlock_period_s"]:
            return
        due = self.job.time_to_strike_s(now_s) if (self.job is not None and phase == interlock.CLEAR) else -1.0
        try:
            msg = InterlockStatus(max(now_s, 0.0), interlock.phase_code(phase), interlock.may_move(phase),
                                  min(due, 3600.0), self.report.counters["strikes_held"],
                                  self.permit.permitted(now_s)).to_msg()
        except ContractError as err:
            self._refuse("publish_errors", f"interlock not published: {err}")
            return
        self._interlock_pub.publish(msg)
        self._last_phase, self._interlock_sent_s = phase, now_s

    def _job_sample(self, sample: StateSample, job: DrawOutJob) -> None:
        reason = self.controller.not_ready_reason()
        if reason is not None:
            self._refuse("programs_aborted", f"draw out aborted: {reason}")
            if self.program is not None:
                self._handle(self.program.abort(reason))
            self._end_job(f"aborted: {reason}")
            return
        if self.program is None:
            self._job_action(job.idle(sample.time_s))
        else:
            self._job_action(job.during_cycle(sample.time_s, self.program.strike_started(sample.time_s)))
            if self.program is not None:
                self._handle(self.program.update(sample))
        self._publish_interlock(sample.time_s)

    def _job_action(self, action: Action) -> None:
        job = self.job
        if job is None:
            return
        now = self.last_sample.time_s if self.last_sample is not None else 0.0
        if action.held:
            self.report.count("strikes_held")
            self.last_refusal = f"strike held: {action.held}"
            self.get_logger().warning(self.last_refusal, throttle_duration_sec=1.0)
            self._held_pub.publish(String(data=action.held))
        if action.move is not None:
            m = action.move
            # The manipulator hears "clear, may move" before the move itself.
            self._publish_interlock(now, force=True)
            try:
                self._move_pub.publish(ManipulatorMove(((m.duration_s, m.travel_m, m.rotation_rad),)).to_msg())
                self.report.count("manipulator_moves")
            except ContractError as err:
                self._end_job(f"move not sent: {err}")
                return
        if action.stop_cycle and self.program is not None and self.last_sample is not None:
            self.report.count("cycles_stopped")
            self._handle(self.program.stop(self.last_sample))
        if action.strike is not None:
            bite = action.strike
            program = BlowProgram(self.config, SingleBlow(bite.energy_j), bite.workpiece_height_m,
                                  self.energy_learner, self.lift_learner)
            ok, message = self._start(program, from_job=True)  # the job's blow, with its permit
            if not ok:
                self._end_job(f"blow refused: {message}")
                return
        if action.finished:
            self._end_job(action.message)
            return
        self._publish_interlock(now, force=action.strike is not None or action.move is not None)

    def _end_job(self, message: str) -> None:
        job = self.job
        self.job = None
        self.report.count("jobs_finished")
        if job is not None:
            self.job_result = {"outcome": message, "blows": job.job.blows, "passes": len(job.job.pass_profiles),
                               "strikes_held": job.held.count, "cycles_stopped": job.stopped_cycles,
                               "pass_profiles": job.job.pass_profiles}
        self.last_outcome = f"draw out: {message}"
        self.get_logger().info(self.last_outcome)
        self._job_ended(message)
        now = self.last_sample.time_s if self.last_sample is not None else 0.0
        self._publish_interlock(now, force=True)
        self.publish_diagnostics()

    def _not_ready_reason(self) -> str | None:
        """Why no program or job may start now (no state yet, the controller not armed and
        answering), or None."""
        if self.last_sample is None:
            return "no state received yet"
        return self.controller.not_ready_reason()

    def _start_job(self, values: dict[str, Any]) -> tuple[bool, str]:
        if self.running or self.job is not None:
            return False, self._refuse_request("a program is running; stop it first")
        reason = self._not_ready_reason()
        if reason is not None:
            return False, self._refuse_request(reason)
        assert self.last_sample is not None  # ready: a state has been received
        try:
            spec = draw_out_spec(values)
        except RequestRefused as refusal:
            return False, self._refuse_request(refusal)
        v = values
        draw = DrawOut(spec, self.config.max_energy_j, self.config.min_energy_j)
        self.job = DrawOutJob(draw, self.permit,
                              AxisPlan(v["manipulator_travel_speed_mps"], v["manipulator_travel_accel_mps2"]),
                              AxisPlan(v["manipulator_rotation_speed_radps"], v["manipulator_rotation_accel_radps2"]),
                              settle_s=float(v["settle_s"]))
        self.job_result = {}
        self.report.count("jobs_started")
        self._job_started("draw_out", spec.start_a_m, spec.target_a_m)
        self._job_action(self.job.start(self.last_sample.time_s))
        return True, "started draw_out"

    def _on_reference(self, raw: bytes) -> None:
        """Another node's reference: the planner yields (the handle wins over a program)."""
        if self._own_references.is_own(raw):
            return
        # Refused: the controller refuses it too, so it takes the ram from no one.
        if self._decoded(ReferenceTrajectory, raw, "foreign_references_refused",
                         "another node's reference") is None:
            return
        self.other_writers.foreign(time.monotonic())
        self.report.count("foreign_references")
        me = Writer(self.get_name(), self.get_namespace())
        self.other_writer_names = names_text(
            [w for w in poll_writers(self, Topics.REFERENCE) if w != me])
        if self.program is not None:
            reason = (f"another node ({self.other_writer_names}) sent a reference on "
                      f"{Topics.REFERENCE}: it has the ram (the handle wins over a program)")
            self._refuse("programs_aborted", f"program aborted: {reason}")
            self._handle(self.program.abort(reason))

    # ------------------------------------------------------------------ requests
    def _start(self, program: BlowProgram, from_job: bool = False) -> tuple[bool, str]:
        if self.job is not None and not from_job:
            # A blow asked for by another way (the handle's button) would come without the
            # manipulator's permit: the job's own blows only.
            return False, self._refuse_request("a draw-out job is running; stop it first")
        if self.running:
            return False, self._refuse_request("a program is running; stop it first")
        busy_s = self.other_writers.busy_for_s(time.monotonic())
        if busy_s > 0.0:
            return False, self._refuse_request(
                f"another node ({self.other_writer_names}) is sending "
                f"references on {Topics.REFERENCE} (the handle wins); try again in {busy_s:.1f} s")
        reason = self._not_ready_reason()
        if reason is not None:
            return False, self._refuse_request(reason)
        assert self.last_sample is not None  # ready: a state has been received
        try:
            event = program.start(self.last_sample)
        except RequestRefused as refusal:
            return False, self._refuse_request(refusal)
        self.program = program
        self.report.count("strikes_accepted")
        if not from_job:  # a draw-out job's blows belong to the job's record
            name, target_m = job_program(program.policy)
            self._job_started(name, program.workpiece_height_m, target_m)
        self._handle(event)
        return True, f"started {self.values['program']}"

    def _may_become_ready(self) -> bool:
        """Not ready for a program for a reason that passes by itself (no state or no
        controller status yet, the controller not seen armed yet): not an estop."""
        return self._not_ready_reason() is not None and not self.controller.estop_latched

    def _strike_waits_for(self, request: Trigger.Request) -> ReadyFuture | None:
        """A strike before the planner is ready waits (at most STRIKE_WAIT_S); the callback
        then starts it or refuses it with the reason."""
        if not self._may_become_ready():
            return None
        return self.ready.until(lambda: not self._may_become_ready(), STRIKE_WAIT_S)

    def _on_strike(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            job = draw_out_values(self.values)
        except RequestRefused as refusal:
            response.success = False
            response.message = self._refuse_request(refusal)
            return response
        if job is not None:
            response.success, response.message = self._start_job(job)
            self.publish_diagnostics()
            return response
        try:
            program = build_program(self.values, self.config, self.energy_learner, self.lift_learner)
        except RequestRefused as refusal:
            response.success = False
            response.message = self._refuse_request(refusal)
            return response
        response.success, response.message = self._start(program)
        self.publish_diagnostics()
        return response

    def _on_blow_request(self, msg: Empty) -> None:
        """One blow at ``energy_j`` (the operating handle's strike button)."""
        self.report.count("blow_requests")
        program = BlowProgram(self.config, SingleBlow(float(self.values["energy_j"])),
                              float(self.values["workpiece_height_m"]), self.energy_learner, self.lift_learner)
        self._start(program)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.report.count("stops")
        self._job_stop_requested = True  # the open job's record ends "stopped"
        if self.job is not None:
            program = self.program
            self._end_job("stopped")
            if program is not None and self.last_sample is not None:
                self._handle(program.stop(self.last_sample))
            response.success, response.message = True, "draw out stopped after a safe return"
            return response
        if self.program is None:  # not running
            response.success, response.message = True, "idle: nothing to stop"
            return response
        if self.last_sample is not None:
            self._handle(self.program.stop(self.last_sample))
        response.success, response.message = True, "stopping after a safe return"
        return response


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(lambda args: PlannerNode(), prog="planner",
                    description="Blow-energy planner of the forging hammer: blow programs "
                                "(single, continuous, forge to pass, pass schedule, draw out with the "
                                "manipulator) -> ram "
                                "references on /hammer/reference, one report per blow on /hammer/blows.",
                    argv=argv, unique_name=Nodes.PLANNER)


if __name__ == "__main__":
    sys.exit(main())
