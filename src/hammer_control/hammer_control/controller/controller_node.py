"""controller: TC / PID / fuzzy-PID ram position control on the ROS graph (thin shell).

Subscribes /hammer/state and /hammer/reference; publishes exactly one valve command
per state message (lockstep depends on it) and the labelled controller status.
Services arm (SetBool), estop (Trigger, latched) and reset (Trigger); each of their requests
and each parameter set goes on /hammer/audit with its caller (hammer_msgs_py.audit_trail). A timer at the
sample period (at most 250 Hz) on the node clock (sim time in simulation) runs the state
watchdog.
The control law lives in controllers.py, the reference in reference.py, the safety
logic in safety.py, the safe states' valve command in safe_valve.py; this module only
wires them to ROS. A reference's header.frame_id picks its valve window
(ReferenceWindow: tracking or forging).
Clocks (hammer_msgs_py.clock_offset, docs/DEPLOYMENT.md): a reference starting more than
clock_tolerance_s after the newest state's stamp is refused, one starting more than that
before it is started now; state stamps further than that from this node's clock are
reported and arming is refused while they are.
One writer per actuator: while another node also publishes valve commands, the
controller is disarmed and refuses to arm, with the intruder's name in /diagnostics
(hammer_msgs_py.writers).
An arm that comes before a fresh state (the cell starting) waits up to ARM_WAIT_S for
one without blocking the executor, then arms or is refused (hammer_msgs_py.service_wait).
"""
from __future__ import annotations

import sys
import time
from dataclasses import fields
from typing import Any, Callable, Sequence, cast

from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from hammer_msgs_py.adapters import (ControllerStatus, HammerState, ReferenceTrajectory, ValveCommand,
                                     SERVO_POSITION_RANGE_M, RAM_POSITION_RANGE_M)
from hammer_msgs_py.audit_trail import AuditTrail, switch
from hammer_msgs_py.clock_offset import StampCheck, StreamClockOffset, describe_offset, offset_ms
from hammer_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticReport
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import (CONTROLLER_MODES, SAFE_VALVE_CURRENT_MA, Nodes,
                                  ReferenceWindow, Services, Topics)
from hammer_msgs_py.parameters import declare
from hammer_msgs_py.params_controller import CONTROLLER_PARAMS
from hammer_msgs_py.qos import topic_qos
from hammer_msgs_py.runtime import attach_diagnostics, destroyed_if_init_fails, run_node, sample_now_s
from hammer_msgs_py.service_wait import ReadyFuture, ReadyWait
from hammer_msgs_py.writers import WRITER_CHECK_PERIOD_S, Writer, WriterWatch, poll_writers

from hammer_control.controller.fuzzy import prebuild_default_surface
from hammer_control.controller.controllers import CascadeController, ControllerConfig
from hammer_control.controller.ram_reference import ReferenceGenerator, TrajectoryError, TrajectoryPoint
from hammer_control.controller.safe_valve import SafeValveConfig, WatchdogReverse, reverse_current_ma, safe_valve_current_ma
from hammer_control.controller.safety import ARMED, ESTOP, STALE, SafetyStateMachine

_CONFIG_FIELDS = tuple(f.name for f in fields(ControllerConfig))
_SAFE_VALVE_PARAMS = ("valve_limit_ma", "strike_edge_closed_below_m", "pilot_reverse_speed_mps")
_COUNTERS = ("states", "states_refused", "commands", "references_accepted",
             "references_accepted_forging", "references_accepted_blow", "references_refused",
             "references_refused_not_armed", "parameters_refused", "watchdog_trips", "estops",
             "arm_refused", "control_errors", "safe_reverse_commands", "watchdog_deferrals",
             "references_refused_clock", "references_started_late", "state_clock_disagreements",
             "writer_conflicts")


# The watchdog's tick: the sample period, but at most 250 ticks a second. At 1 kHz a tick
# every sample would be a second callback per sample on the control path for a check whose
# timeout is 20 ms; at 4 ms a trip is seen within 4 ms, as at 250 Hz.
WATCHDOG_MIN_PERIOD_S = 0.004
# An arm that comes before a fresh state (the cell starting) waits this long (steady time)
# for one, then is refused with the reason (hammer_msgs_py.service_wait).
ARM_WAIT_S = 2.0


def watchdog_period_s(dt_s: float) -> float:
    return max(dt_s, WATCHDOG_MIN_PERIOD_S)


def _clamp(value: float, bounds: tuple[float, float]) -> float:
    low, high = bounds
    return min(max(value, low), high)


@destroyed_if_init_fails
class ControllerNode(Node):
    """The controller node. ``state_topic`` false: it takes its states from ``take_state``
    (the composed control stack's sensor driver, in-process) instead of /hammer/state.
    ``command_sink``, when set, drives the valve: it gets every command's current (mA)
    before anything is published (the control stack's I/O link); the command topic is then
    the controller's report of what it commanded, still its one writer.  After
    :meth:`tick_watchdog_from_owner` the owner calls :meth:`watchdog_tick` every watchdog
    period instead of the timer (the I/O link's loop, which blocks on the link for at most
    that long)."""

    parameter_refusals: dict[str, int]   # set by hammer_msgs_py.parameters.declare

    def __init__(self, *, context: Context | None = None,
                 parameter_overrides: list[Parameter] | None = None,
                 node_name: str = Nodes.CONTROLLER, state_topic: bool = True,
                 command_sink: Callable[[float], None] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.command_sink = command_sink
        self.report = DiagnosticReport(name=f"{self.get_name()}: ram position controller")
        for counter in _COUNTERS:
            self.report.counters[counter] = 0
        self.last_refusal = ""
        values = declare(self, CONTROLLER_PARAMS, on_change=self._on_parameters)
        config = ControllerConfig(**{k: values[k] for k in _CONFIG_FIELDS})
        try:
            self.core = CascadeController(config)
        except ValueError as err:
            raise ContractError("controller", str(config), str(err)) from None
        self.safety = SafetyStateMachine(values["state_timeout_s"])
        self.state_clock = StreamClockOffset(values["clock_tolerance_s"])
        self.reference_start = StampCheck(values["clock_tolerance_s"])
        self._safe_values = {k: values[k] for k in _SAFE_VALVE_PARAMS}
        self.safe_valve = self._safe_valve_config(self._safe_values)
        self.watchdog_reverse = WatchdogReverse()
        self.reference = ReferenceGenerator()
        self.last_state: HammerState | None = None
        self._last_state_arrival_s: float | None = None
        self.max_state_gap_s = 0.0
        self._last_tick_s: float | None = None    # wall time of the last watchdog tick
        self._grace_until_s = -1.0  # ... and until when a pause of its own is forgiven
        self.max_tick_gap_s = 0.0
        self.last_command_ma = SAFE_VALVE_CURRENT_MA
        self._mode_index = {m: i for i, m in enumerate(CONTROLLER_MODES)}

        self._command_pub = self.create_publisher(Float64, Topics.VALVE_COMMAND,
                                                  topic_qos(Topics.VALVE_COMMAND))
        self._status_pub = self.create_publisher(Float64MultiArray, Topics.CONTROLLER_STATUS,
                                                 topic_qos(Topics.CONTROLLER_STATUS))
        # Serialized in and out on the per-sample topics (hammer_msgs_py.wire).
        if state_topic:
            self.create_subscription(JointState, Topics.STATE, self._on_state, topic_qos(Topics.STATE),
                                     raw=True)
        # Serialized too: a long trajectory is read several times faster without rclpy's
        # deserializer (hammer_msgs_py.wire_trajectory), and the loop waits meanwhile.
        self.create_subscription(JointTrajectory, Topics.REFERENCE, self._on_reference,
                                 topic_qos(Topics.REFERENCE), raw=True)
        # Every request, with its caller, on /hammer/audit (hammer_msgs_py.audit_trail).
        self.audit = AuditTrail(self, self.report)
        arm = self.audit.serve(SetBool, Services.ARM, self._on_arm, switch("arm", "disarm"))
        self.ready = ReadyWait(self)
        self.ready.answer_when_ready(arm, self._arm_waits_for)
        self.audit.serve(Trigger, Services.ESTOP, self._on_estop)
        self.audit.serve(Trigger, Services.RESET, self._on_reset)
        self.audit.watch_parameters()
        self.watchdog_period_s = watchdog_period_s(config.dt_s)
        self._watchdog_timer: Timer | None = self.create_timer(self.watchdog_period_s, self._on_watchdog_timer)
        self.writers = WriterWatch(Topics.VALVE_COMMAND, Writer(self.get_name(), self.get_namespace()))
        self.create_timer(WRITER_CHECK_PERIOD_S, self._check_writers,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.publish_diagnostics = attach_diagnostics(self, self._reports,
                                                      values["diagnostics_period_s"])

    # ------------------------------------------------------------------ helpers
    def _now_s(self, stamp_s: float | None = None) -> float:
        return sample_now_s(self.get_clock(), stamp_s)

    @staticmethod
    def _safe_valve_config(values: dict[str, float]) -> SafeValveConfig:
        try:
            return SafeValveConfig(values["valve_limit_ma"], SAFE_VALVE_CURRENT_MA,
                                   values["strike_edge_closed_below_m"],
                                   values["pilot_reverse_speed_mps"]).validate()
        except ValueError as err:
            raise ContractError("safe valve", str(values), str(err)) from None

    def _safe_command_ma(self, servo_position_m: float) -> float:
        """The safe states' command (safe_valve.py): full reverse while the strike edge may
        be open, else the safe current."""
        return self._counted_safe(safe_valve_current_ma(servo_position_m, self.safe_valve))

    def _counted_safe(self, current_ma: float) -> float:
        if current_ma == reverse_current_ma(self.safe_valve):
            self.report.count("safe_reverse_commands")
        return current_ma

    def _refuse(self, counter: str, reason: str) -> None:
        self.report.count(counter)
        self.last_refusal = reason
        self.get_logger().warning(reason, throttle_duration_sec=1.0)

    def _reports(self) -> list[DiagnosticReport]:
        r = self.report
        r.counters["parameters_refused"] = self.parameter_refusals["refused"]
        r.counters["watchdog_trips"] = self.safety.watchdog_trips
        r.counters["estops"] = self.safety.estops
        mode = self.safety.mode
        level = OK if mode == ARMED else ERROR if mode in (ESTOP, STALE) else WARN
        message = self.safety.reason
        if self.writers.conflict:
            level, message = ERROR, self.writers.reason()
        if self.last_refusal and level == OK:
            level, message = WARN, f"{message}; last refusal: {self.last_refusal}"
        r.set(level, message)
        r.values["safety"] = mode
        r.values["mode"] = self.core.mode
        # The valve window of the last control step; none in a safe state.
        if mode == ARMED:
            r.values["window"] = ReferenceWindow.NAMES[self.core.window]
            r.values["servo_limit_m"] = f"{self.core.servo_limit_m(self.core.window):.4f}"
        else:
            r.values["window"] = "none"
            r.values["servo_limit_m"] = "none"
        r.values["last_refusal"] = self.last_refusal
        # What the cell's start-up waits for (lab/realtime.py): a state within the timeout.
        r.values["state_fresh"] = "yes" if self.safety.state_is_fresh(self._now_s()) else "no"
        r.counters["arm_waits"] = self.ready.waits
        r.counters["arm_waits_timed_out"] = self.ready.waits_timed_out
        r.counters["state_clock_disagreements"] = self.state_clock.windows_beyond
        disagreement = self.state_clock.disagreement_s
        if disagreement is not None:
            r.set(max(level, WARN), f"{message}; {self._state_clock_problem(disagreement)}")
        r.values["clock_tolerance_s"] = f"{self.reference_start.tolerance_s:g}"
        r.values.update(self.state_clock.values("state_stamp"))
        r.values["reference_start_offset_ms"] = offset_ms(self.reference_start.last_offset_s)
        r.values["reference_start_offset_beyond_ms"] = offset_ms(self.reference_start.last_beyond_s)
        r.values["valve_writers"] = ", ".join(w.full_name for w in self.writers.writers) or "none"
        r.values["second_writers"] = ", ".join(w.full_name for w in self.writers.intruders) or "none"
        # Wall time between two state messages arriving, while armed, since the last arm:
        # how far the control loop was from its sample period (a realtime figure).
        r.values["max_state_gap_ms"] = f"{1e3 * self.max_state_gap_s:.2f}"
        # ... and between two watchdog ticks: the controller's own longest pause.
        r.values["max_tick_gap_ms"] = f"{1e3 * self.max_tick_gap_s:.2f}"
        return [r]

    # ------------------------------------------------------------------ parameters
    def _on_parameters(self, accepted: dict[str, Any]) -> str | None:
        changes = {k: v for k, v in accepted.items() if k in _CONFIG_FIELDS}
        safe = {k: v for k, v in accepted.items() if k in _SAFE_VALVE_PARAMS}
        safe_config = None
        if safe:
            try:
                safe_config = self._safe_valve_config(dict(self._safe_values, **safe))
            except ContractError as err:
                return str(err)
        if changes:
            try:
                self.core.reconfigure(**changes)
            except ValueError as err:
                return str(err)
        if safe_config is not None:       # only once everything else was accepted
            self._safe_values.update(safe)
            self.safe_valve = safe_config
        if "state_timeout_s" in accepted:
            self.safety.state_timeout_s = float(accepted["state_timeout_s"])
        if "clock_tolerance_s" in accepted:
            self.state_clock.tolerance_s = self.reference_start.tolerance_s = \
                float(accepted["clock_tolerance_s"])
        return None

    def _state_clock_problem(self, offset_s: float) -> str:
        return (f"state stamps {describe_offset(offset_s)} this node's clock (tolerance "
                f"{self.state_clock.tolerance_s:g} s): the hosts' clocks disagree")

    # ------------------------------------------------------------------ the sample
    def _on_state(self, raw: bytes) -> None:
        try:
            state = HammerState.from_bytes(raw)
        except ContractError as err:
            # Answer anyway (lockstep waits for one command per state): a sample we cannot
            # trust must not drive the valve. Armed, the safe current (the law resumes at
            # the next good sample); in a safe state, the safe rule on the last trusted
            # servo position, so a bad sample does not interrupt closing the strike edge.
            self._refuse("states_refused", f"state refused: {err}")
            if self.safety.armed or self.last_state is None:
                current = SAFE_VALVE_CURRENT_MA
            else:
                current = self._safe_command_ma(self.last_state.servo_position_m)
            self._publish(current, None)
            return
        self.take_state(state)

    def take_state(self, state: HammerState) -> None:
        """One checked state: one valve command and one status (the sample)."""
        now = self._now_s(state.sample_time_s)
        self.report.count("states")
        # On simulated time a stamp up to MAX_STAMP_LEAD_S ahead is the time (offset 0).
        self.state_clock.observe(state.sample_time_s - now, now)
        # The gap from a state that came while armed: one long enough to trip the watchdog
        # is counted too (the trip has left ARMED by the time the late state arrives).
        arrived_s = time.monotonic()
        if self._last_state_arrival_s is not None:
            self.max_state_gap_s = max(self.max_state_gap_s, arrived_s - self._last_state_arrival_s)
        self._last_state_arrival_s = arrived_s if self.safety.armed else None
        self.safety.on_state(now)
        self.watchdog_reverse.cancel()      # fresh servo position: the rule below decides
        self.last_state = state
        if self.safety.armed:
            t = state.sample_time_s
            try:
                ref_m, ref_vel = self.reference.sample(t)
                window = self.reference.window_at(t)
                lead = self.reference.feedforward_velocity(t, window,
                                                           self.core.config.blow_feedforward_lead_s)
                current = self.core.step(ref_m, ref_vel, state.ram_position_m,
                                         state.servo_position_m, window, lead)
                self.reference.advance(t)
            except (TrajectoryError, ValueError) as err:   # never expected; fail safe
                self.safety.arm(False, now)
                self._refuse("control_errors", f"control step failed, disarmed: {err}")
                current = self._safe_command_ma(state.servo_position_m)
        else:
            current = self._safe_command_ma(state.servo_position_m)
        self._publish(current, state)

    def _publish(self, current_ma: float, state: HammerState | None) -> None:
        try:
            command = ValveCommand(current_ma).to_bytes()
        except ContractError as err:  # never expected (the law clamps its output): fail safe
            self.safety.arm(False, self._now_s())
            self._refuse("control_errors", f"command {current_ma!r} mA refused, disarmed: {err}")
            current_ma = SAFE_VALVE_CURRENT_MA
            command = ValveCommand(current_ma).to_bytes()
        self.last_command_ma = current_ma
        if self.command_sink is not None:
            self.command_sink(current_ma)   # the valve first: the topic is the report
        self._command_pub.publish(command)
        self.report.count("commands")
        out = self.core.out
        armed = self.safety.armed
        if state is None:
            t, ram, servo = 0.0, 0.0, 0.0
            if self.last_state is not None:
                t, ram, servo = (self.last_state.sample_time_s, self.last_state.ram_position_m,
                                 self.last_state.servo_position_m)
        else:
            t, ram, servo = state.sample_time_s, state.ram_position_m, state.servo_position_m
        ref = ram + out.error_m if armed else ram
        values = (t, _clamp(ref, RAM_POSITION_RANGE_M), ram,
                  out.error_m if armed else 0.0, out.error_rate_mps if armed else 0.0,
                  out.kp, out.ki, out.kd,
                  _clamp(out.servo_setpoint_m, SERVO_POSITION_RANGE_M), servo, current_ma,
                  self._mode_index[self.core.mode], 1.0 if armed else 0.0,
                  1.0 if self.safety.mode == ESTOP else 0.0)
        self._status_pub.publish(ControllerStatus.pack_unchecked(values))

    def _in_pause_grace(self) -> bool:
        """True while the sensor chain is given one state timeout to catch up after a pause
        of the controller's own: a tick more than the timeout after the previous one on the
        wall clock means the controller itself was not running (the host took its CPU, or
        its thread was blocked). The states of that time, and the samples that produce them,
        wait in queues behind this tick, so their age says nothing about the sensor chain.
        A real loss is then seen at most one timeout later. On simulated time the ticks
        follow /clock, and every tick judges."""
        tick_s = time.monotonic()
        last_s, self._last_tick_s = self._last_tick_s, tick_s
        # A node's clock is a ROSClock; rclpy annotates get_clock() as the base Clock.
        if last_s is None or cast(ROSClock, self.get_clock()).ros_time_is_active:
            return False
        gap_s = tick_s - last_s
        self.max_tick_gap_s = max(self.max_tick_gap_s, gap_s)
        if gap_s > self.safety.state_timeout_s:
            self._grace_until_s = tick_s + self.safety.state_timeout_s
            self.report.count("watchdog_deferrals")
        return tick_s < self._grace_until_s

    def tick_watchdog_from_owner(self) -> None:
        """The watchdog's timer gone: the owner calls :meth:`watchdog_tick` every period."""
        if self._watchdog_timer is not None:
            self.destroy_timer(self._watchdog_timer)
            self._watchdog_timer = None

    def watchdog_tick(self) -> None:
        """The state watchdog's check (its timer's callback)."""
        self._on_watchdog_timer()

    def _on_watchdog_timer(self) -> None:
        now = self._now_s()
        if self._in_pause_grace():
            return
        current: float | None
        if self.safety.check(now):
            self._refuse("watchdog_trips", self.safety.reason)
            self.reference.clear()
            # No state is arriving, so no state callback will answer and there is no fresh
            # servo position: from the trip (within one sample) full reverse for as long as
            # the last known pilot position needs to close at full-current speed, then the
            # safe current once (safe_valve.WatchdogReverse). Commands without a state are
            # sent only while states are missing, so lockstep never sees an extra one.
            last = self.last_state
            last_state_time_s = self.safety.last_state_time_s
            # A trip needs ARMED, and arming a fresh state: both were set by that state.
            assert last is not None and last_state_time_s is not None
            current = self.watchdog_reverse.start(
                now, last.servo_position_m, last.servo_velocity_mps,
                now - last_state_time_s, self.safe_valve)
            self._publish_blind(current)
            self.publish_diagnostics()
        elif self.watchdog_reverse.active:
            current = self.watchdog_reverse.command(now)
            if current is not None:
                self._publish_blind(current)

    def _check_writers(self) -> None:
        change = self.writers.update(poll_writers(self, Topics.VALVE_COMMAND))
        if change is None:
            if self.writers.named_now:  # the conflict's report could not name it yet
                self.safety.reason = f"disarmed: {self.writers.reason()}"
                self.get_logger().error(self.safety.reason)
                self.publish_diagnostics()
            return
        if change:
            self.report.counters["writer_conflicts"] = self.writers.conflicts
            if self.safety.armed:
                self.safety.arm(False, self._now_s())
                self.reference.clear()
            self.safety.reason = f"disarmed: {self.writers.reason()}"
            self.get_logger().error(self.safety.reason)
        else:
            self.get_logger().warning(f"{self.writers.reason()}: re-arm to resume")
            self.safety.reason = "second writer gone: re-arm to resume"
        self.publish_diagnostics()

    def _publish_blind(self, current_ma: float) -> None:
        self._publish(self._counted_safe(current_ma), None)

    # ------------------------------------------------------------------ reference
    def _on_reference(self, raw: bytes) -> None:
        try:
            traj = ReferenceTrajectory.from_bytes(raw)
        except ContractError as err:
            self._refuse("references_refused", f"reference refused: {err}")
            return
        if not self.safety.armed:
            self._refuse("references_refused_not_armed",
                         f"reference refused: controller {self.safety.mode}, not armed")
            return
        velocities = traj.velocities_mps
        points = [TrajectoryPoint(t, p, None if velocities is None else velocities[i])
                  for i, (t, p) in enumerate(zip(traj.times_s, traj.positions_m))]
        last = self.last_state
        assert last is not None     # armed: arming needed a fresh state
        now = last.sample_time_s
        # Its start against the time it will be sampled at: the newest state's stamp (a
        # start of 0 means now).  Ahead beyond the tolerance: refused, since the publisher's
        # clock disagrees and waiting would hide it; behind: started now, as any late one.
        if traj.start_time_s != 0.0:
            offset_s = traj.start_time_s - now
            verdict = self.reference_start.observe(offset_s)
            if verdict > 0:
                self._refuse("references_refused_clock",
                             f"reference refused: starts {describe_offset(offset_s)} the "
                             f"newest state (tolerance {self.reference_start.tolerance_s:g} s): "
                             "its publisher's clock disagrees with the sensor driver's")
                return
            if verdict < 0:
                self.report.count("references_started_late")
                self.get_logger().warning(
                    f"reference starts {describe_offset(offset_s)} the newest state (tolerance "
                    f"{self.reference_start.tolerance_s:g} s): started now", throttle_duration_sec=1.0)
        try:
            self.reference.set_trajectory(traj.start_time_s, points, now_s=now,
                                          measured_m=last.ram_position_m,
                                          window=traj.window)
        except TrajectoryError as err:
            self._refuse("references_refused", f"reference refused: {err}")
            return
        self.report.count("references_accepted")
        if traj.window == ReferenceWindow.FORGING:
            self.report.count("references_accepted_forging")
        elif traj.window == ReferenceWindow.BLOW:
            self.report.count("references_accepted_blow")

    # ------------------------------------------------------------------ services
    def _hold_here(self) -> None:
        state = self.last_state
        assert state is not None    # called on arming, which needs a fresh state
        self.core.reset()   # fresh law at zero error: spool centred = hold
        self.reference.clear()
        self.reference.hold(state.ram_position_m, state.sample_time_s)

    def _arm_waits_for(self, request: SetBool.Request) -> ReadyFuture | None:
        """An arm before a fresh state waits for one (at most ARM_WAIT_S); any other
        request is answered at once."""
        if not request.data or self.safety.armed or self.safety.mode == ESTOP:
            return None
        return self.ready.until(lambda: self.safety.state_is_fresh(self._now_s()), ARM_WAIT_S)

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data and self.safety.armed:
            ok, message = True, "already armed"     # idempotent: no reset of the law
        elif request.data and self.state_clock.disagreement_s is not None:
            ok, message = False, self._state_clock_problem(self.state_clock.disagreement_s)
            self._refuse("arm_refused", f"arm refused: {message}")
        elif request.data and self.writers.conflict:
            ok, message = False, self.writers.reason()
            self._refuse("arm_refused", f"arm refused: {message}")
        elif request.data:
            ok, message = self.safety.arm(True, self._now_s())
            if ok:
                self._hold_here()
                self.max_state_gap_s = self.max_tick_gap_s = 0.0
            else:
                self._refuse("arm_refused", f"arm refused: {message}")
        else:
            ok, message = self.safety.arm(False, self._now_s())
            self.reference.clear()
        response.success, response.message = ok, message
        self.publish_diagnostics()
        return response

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.safety.estop()
        self.reference.clear()
        self.get_logger().error("estop latched")
        self.publish_diagnostics()
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self.safety.reset(self._now_s())
        if ok and not self.safety.armed:
            self.core.reset()
            self.reference.clear()
        response.success, response.message = ok, message
        self.publish_diagnostics()
        return response


def main(argv: Sequence[str] | None = None) -> int:
    prebuild_default_surface()  # while the name check waits on discovery
    return run_node(lambda args: ControllerNode(), prog="controller",
                    description="Ram position controller (TC, PID, fuzzy-PID) of the forging "
                                "hammer: /hammer/state + /hammer/reference -> valve command.",
                    argv=argv, control_path=lambda node: True, unique_name=Nodes.CONTROLLER)


if __name__ == "__main__":
    sys.exit(main())
