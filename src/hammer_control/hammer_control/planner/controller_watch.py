"""Is the controller ready to carry out a blow program?  (no rclpy)

The planner starts a program only when the controller's last status says it is armed and
the controller is answering, and ends a running one as soon as either stops being true.

"Answering" compares the sample times of the newest status and the newest state: both
come from the same stamps (the sensor driver's, from the plant's A/D frames), so the lag
means the same in lockstep and on the wall clock.  A lag beyond ``timeout_s`` counts only
once it has lasted ``timeout_s`` of the planner's own (monotonic) time: after the planner
itself was busy, states may be taken from their queue before the statuses that arrived
beside them, and that momentary lag is the planner's, not the controller's.

A status stamped ahead of the newest state by more than ``clock_tolerance_s`` is not
taken: taken as the newest, one from a clock ahead would keep an old "armed" standing
against every later status.  Such a lead is the planner's own for a moment (its state queue
behind its status queue after it was busy: 108 ms seen under load); once it has lasted
``timeout_s`` of planner time it is the controller's clock, counted, with its offset, and
no program runs ("clocks disagree").
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hammer_msgs_py.clock_offset import DEFAULT_CLOCK_TOLERANCE_S, StampCheck


@dataclass
class ControllerWatch:
    timeout_s: float = 0.1
    clock_tolerance_s: float = DEFAULT_CLOCK_TOLERANCE_S
    state_time_s: float | None = None  # sample time of the newest state
    status_time_s: float | None = None  # sample time of the newest controller status
    armed: bool = False
    estop_latched: bool = False
    lag_s: float = 0.0  # newest state's sample time minus the newest status's
    _lagging_since_s: float | None = None  # planner time the lag first exceeded the timeout
    _lagging_for_s: float = 0.0
    lead_s: float = 0.0  # the newest status's lead on the newest state while beyond the tolerance
    _leading_since_s: float | None = None  # planner time the lead first exceeded the tolerance
    _leading_for_s: float = 0.0
    status_lead: StampCheck = field(init=False)  # statuses refused for a lasting lead

    def __post_init__(self) -> None:
        self.status_lead = StampCheck(self.clock_tolerance_s)

    def set_clock_tolerance(self, tolerance_s: float) -> None:
        self.clock_tolerance_s = self.status_lead.tolerance_s = float(tolerance_s)

    def observe(self, sample_time_s: float, armed: bool, estop_latched: bool,
                planner_time_s: float = 0.0) -> float | None:
        """One controller status sample, and the planner's monotonic time on taking it; an
        older one than the newest seen is ignored, one leading the newest state beyond the
        clock tolerance is not taken.  Returns that lead once it has lasted ``timeout_s``
        (the controller's clock disagrees: counted), else None."""
        if self.state_time_s is not None:
            lead_s = sample_time_s - self.state_time_s
            # Only a lead is judged here: a status behind the state is the lag below.
            if lead_s > self.clock_tolerance_s:
                if self._leading_since_s is None:
                    self._leading_since_s = planner_time_s
                self.lead_s = lead_s
                self._leading_for_s = planner_time_s - self._leading_since_s
                if self._leading_for_s >= self.timeout_s:
                    self.status_lead.observe(lead_s)
                    return lead_s
                return None
        self._leading_since_s = None
        self._leading_for_s = 0.0
        if self.status_time_s is not None and sample_time_s < self.status_time_s:
            return None
        self.status_time_s = sample_time_s
        self.armed = bool(armed)
        self.estop_latched = bool(estop_latched)
        return None

    def on_state(self, state_time_s: float, planner_time_s: float) -> None:
        """The newest state's sample time, and the planner's monotonic time on taking it."""
        self.state_time_s = state_time_s
        if self.status_time_s is None:
            return
        self.lag_s = state_time_s - self.status_time_s
        if self.lag_s <= self.timeout_s:
            self._lagging_since_s = None
            self._lagging_for_s = 0.0
            return
        if self._lagging_since_s is None:
            self._lagging_since_s = planner_time_s
        self._lagging_for_s = planner_time_s - self._lagging_since_s

    def not_ready_reason(self) -> str | None:
        """Why a program may not run now (None: it may)."""
        if self._leading_since_s is not None and self._leading_for_s >= self.timeout_s:
            return (f"controller status {self.lead_s:.3f} s ahead of the state (tolerance "
                    f"{self.clock_tolerance_s:g} s): the clocks disagree")
        if self.status_time_s is None:
            return "no controller status received (is the controller running?)"
        if self._lagging_since_s is not None and self._lagging_for_s >= self.timeout_s:
            return (f"controller status {self.lag_s:.3f} s behind the state (timeout "
                    f"{self.timeout_s:.3f} s): controller not answering")
        if self.estop_latched:
            return "controller estop latched (reset, then arm)"
        if not self.armed:
            return "controller not armed (arm it first)"
        return None
