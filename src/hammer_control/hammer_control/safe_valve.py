"""The valve command of the safe states: close the strike edge at full speed (no ROS).

Disarmed, estopped or stale, the controller used to send the safe current (-5 mA) at
once. The servo cylinder integrates the valve flow, so -5 mA brings the pilot back at
only about 0.18 m/s: from a fully open strike edge (+28 mm) that is about 0.15 s, most
of the whole fall of a blow from the top (0.19 s). The rule here:

- while the measured pilot (servo) position is above `strike_edge_closed_below_m`
  (default: the main valve's overlap, 1.5 mm: above it the strike edge may be open),
  command full reverse current (-valve_limit_ma): the pilot returns at 0.71 m/s;
- otherwise the safe current (SAFE_VALVE_CURRENT_MA), which takes the pilot on to its
  return end and the ram to the top stop.

Why the threshold is at the top of the closed band rather than lower: once the pilot is
inside the band the slave spool (lagging the pilot by at most 5-6 mm at full speed) closes
the strike edge within a few milliseconds at either current, and the upper chamber then
cavitates, so the ram brakes at the same rate whatever the current: the lowest point of an
estopped strike is the same to 0.01 mm with the threshold at +1.5, 0, -1.5 or -4.2 mm
(docs/CONTROL.md). A threshold at or below zero would let sensor noise around a centred,
closed spool (every disarmed start) pick between -20 and -5 mA sample by sample.

A watchdog trip has no fresh servo position, so `WatchdogReverse` commands full reverse
for the time the last known position (extrapolated over the state's age while it was
opening) needs to reach the threshold at the full-current pilot speed, then the safe
current once.

`strike_stop` runs the measurement behind these numbers: a full-energy strike from the
top in the plain loop (plant core, sensor driver core, controller core), stopped by an
estop (or disarm) or by a watchdog trip at a chosen ram height.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable, Optional

from hammer_msgs_py.names import (SAFE_VALVE_CURRENT_MA, SERVO_STROKE_M, VALVE_CURRENT_MAX_MA,
                                  ReferenceWindow)

# Pilot speed at full reverse current (20 mA) in the plant model: servo valve 100 L/min at
# 35 bar per edge (k_q), pilot supply 14 MPa on the 45 mm-rod annulus, 65 mm piston, 300 N
# load, 2000 N s/m seal friction: v = (k_q / A3) s with s^2 + (B k_q / A3^2) s - p3 = 0,
# p3 = (A4 p_in + F_l) / A3 = 7.38 MPa (docs/PLANT.md, servo cylinder). Checked against the
# simulated plant in test/test_control_estop.py.
PILOT_REVERSE_SPEED_MPS = 0.708
STRIKE_EDGE_CLOSED_BELOW_M = 0.0015   # the main valve's overlap (plant main_valve.overlap_m)


@dataclass(frozen=True)
class SafeValveConfig:
    valve_limit_ma: float = VALVE_CURRENT_MAX_MA   # full reverse = -valve_limit_ma
    safe_current_ma: float = SAFE_VALVE_CURRENT_MA
    strike_edge_closed_below_m: float = STRIKE_EDGE_CLOSED_BELOW_M
    pilot_reverse_speed_mps: float = PILOT_REVERSE_SPEED_MPS  # at VALVE_CURRENT_MAX_MA

    def validate(self) -> "SafeValveConfig":
        """Raise ValueError naming the first bad field."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{f.name}={v!r} must be a finite number")
        if not 0.0 < self.valve_limit_ma <= VALVE_CURRENT_MAX_MA:
            raise ValueError(f"valve_limit_ma={self.valve_limit_ma} outside (0, {VALVE_CURRENT_MAX_MA}]")
        if not self.safe_current_ma < 0.0:
            raise ValueError(f"safe_current_ma={self.safe_current_ma} must be negative (return side)")
        if not abs(self.strike_edge_closed_below_m) <= SERVO_STROKE_M:
            raise ValueError(f"strike_edge_closed_below_m={self.strike_edge_closed_below_m} "
                             f"outside the servo stroke +-{SERVO_STROKE_M} m")
        if not self.pilot_reverse_speed_mps > 0.0:
            raise ValueError(f"pilot_reverse_speed_mps={self.pilot_reverse_speed_mps} must be > 0")
        return self


def reverse_current_ma(config: SafeValveConfig) -> float:
    """Full reverse: the valve clamp, and never weaker than the safe current itself."""
    return min(-config.valve_limit_ma, config.safe_current_ma)


def safe_valve_current_ma(servo_position_m: float, config: SafeValveConfig) -> float:
    """The safe states' command for a measured servo position (NaN counts as open)."""
    if servo_position_m <= config.strike_edge_closed_below_m:
        return config.safe_current_ma
    return reverse_current_ma(config)


def blind_reverse_time_s(last_servo_m: float, last_servo_velocity_mps: float,
                         state_age_s: float, config: SafeValveConfig) -> float:
    """How long full reverse must run, without fresh state, to bring the pilot from where
    it may be now to the threshold. While the state was missing the plant held the last
    command, so a pilot that was opening may have gone on: extrapolate at its last speed
    (not when it was closing: that would shorten the reverse)."""
    x = last_servo_m
    if not math.isfinite(x):
        x = SERVO_STROKE_M                       # unknown: assume fully open
    v = last_servo_velocity_mps
    if math.isfinite(v) and v > 0.0 and state_age_s > 0.0:
        x += v * state_age_s
    x = min(x, SERVO_STROKE_M)
    # The pilot speed scales with the current (flow ~ servo-valve opening ~ current).
    speed = config.pilot_reverse_speed_mps * -reverse_current_ma(config) / VALVE_CURRENT_MAX_MA
    return max(0.0, x - config.strike_edge_closed_below_m) / speed


class WatchdogReverse:
    """After a watchdog trip: full reverse for the blind closing time, then the safe
    current once. Driven by the watchdog timer; cancelled when fresh state arrives (the
    state callback then answers with `safe_valve_current_ma` on the fresh position)."""

    def __init__(self) -> None:
        self.until_s: Optional[float] = None
        self._config: Optional[SafeValveConfig] = None

    @property
    def active(self) -> bool:
        return self.until_s is not None

    def start(self, now_s: float, last_servo_m: float, last_servo_velocity_mps: float,
              state_age_s: float, config: SafeValveConfig) -> float:
        """The trip: returns the command to send now."""
        duration = blind_reverse_time_s(last_servo_m, last_servo_velocity_mps, state_age_s, config)
        self._config = config
        if duration <= 0.0:
            self.until_s = None
            return config.safe_current_ma
        self.until_s = now_s + duration
        return reverse_current_ma(config)

    def command(self, now_s: float) -> Optional[float]:
        """A timer tick: full reverse until the closing time is over, then the safe current
        once; None when there is nothing (more) to send."""
        if self.until_s is None:
            return None
        if now_s < self.until_s - 1e-9:
            return reverse_current_ma(self._config)
        self.until_s = None
        return self._config.safe_current_ma

    def cancel(self) -> None:
        self.until_s = None


# --------------------------------------------------------------------------------------
# The measurement: a full-energy strike from the top, stopped on the way down.

SAMPLE_PERIOD_S = 0.004
STRIKE_START_HEIGHT_M = 0.985    # at rest just below the top stop
WORKPIECE_HEIGHT_M = 0.18
STRIKE_DEPTH_M = 0.03            # the blow's reference runs to 30 mm below the workpiece top
STATE_TIMEOUT_S = 0.02           # the controller's default watchdog timeout

StopKind = str   # "estop" (also a disarm: the same command), "watchdog"


@dataclass(frozen=True)
class StrikeStop:
    """One strike: where and how fast it was stopped, and where the ram got to."""

    stop_kind: Optional[StopKind]
    stop_sample: Optional[int]        # the first sample answered by the safe state (estop)
                                      # or the last state delivered (watchdog)
    stop_height_m: Optional[float]    # true ram height at that sample
    stop_speed_mps: float             # downward ram speed then
    lowest_height_m: float            # lowest true height over the samples
    touched_workpiece: bool           # any contact (with the anvil when no workpiece)
    impact_energy_j: float            # kinetic energy at the first counted blow, else 0
    impact_speed_mps: float           # downward speed at that blow, else 0
    max_servo_position_m: float       # the pilot's (true) furthest opening to strike
    heights_m: tuple                  # true ram height at every sample, from sample 0
    servo_positions_m: tuple          # true pilot position at every sample

    @property
    def stopping_distance_m(self) -> Optional[float]:
        if self.stop_height_m is None:
            return None
        return self.stop_height_m - self.lowest_height_m


def strike_stop(stop_height_m: Optional[float] = None, *, stop_sample: Optional[int] = None,
                kind: StopKind = "estop",
                safe_command: Optional[Callable[[float], float]] = None,
                workpiece_height_m: float = WORKPIECE_HEIGHT_M,
                start_height_m: float = STRIKE_START_HEIGHT_M,
                safe_config: SafeValveConfig = SafeValveConfig(),
                controller_config=None, window: str = ReferenceWindow.FORGING, seed: int = 0,
                max_time_s: float = 1.0) -> StrikeStop:
    """A full-energy strike from rest near the top, stopped at the first sample whose true
    ram height is at or below `stop_height_m` (or at `stop_sample`); None: not stopped.

    The strike is the blow planner's strike phase: a forging-window reference that runs far
    ahead of the ram, to 30 mm below the workpiece top (the anvil without one), so the law
    saturates and the servo setpoint sits at the forging limit (`window` TRACKING: the
    same move clamped to the tracking limit, for comparison). The controller sees the
    sensor driver's state from the plant's A/D volts, as on the cell.
    kind "estop": from the stop sample on every command is `safe_command(measured servo)`
    (default: `safe_valve_current_ma`; pass `lambda x: SAFE_VALVE_CURRENT_MA` for the old
    rule). kind "watchdog": the states stop after the stop sample; the plant holds the last
    command until the watchdog (a timer at the sample period) trips, then
    `WatchdogReverse` (or, with `safe_command`, that command from the trip on).
    The run ends at the first blow, or once the stopped ram moves up again.
    """
    from hammer_plant.model import HammerPlant
    from hammer_plant.params import PlantParams
    from hammer_sensors.driver_core import DriverCore, config_from_params, default_params

    from .controllers import CascadeController, ControllerConfig
    from .reference import ReferenceGenerator, TrajectoryPoint
    from .safety import SafetyStateMachine

    if kind not in ("estop", "watchdog"):
        raise ValueError(f"kind {kind!r} not one of ('estop', 'watchdog')")
    safe_config.validate()
    dt = SAMPLE_PERIOD_S
    plant = HammerPlant(PlantParams(), seed=seed)
    plant.reset(ram_height_m=start_height_m, workpiece_height_m=workpiece_height_m)
    driver = DriverCore(config_from_params(default_params()))
    controller = CascadeController(controller_config or ControllerConfig())
    reference = ReferenceGenerator()
    reference.hold(start_height_m, 0.0)
    target_m = max(workpiece_height_m - STRIKE_DEPTH_M, 0.0)
    reference.set_trajectory(0.0, [TrajectoryPoint(dt, target_m)], now_s=0.0,
                             window=window)
    safety = SafetyStateMachine(STATE_TIMEOUT_S)
    watchdog = WatchdogReverse()
    rule = safe_command or (lambda servo_m: safe_valve_current_ma(servo_m, safe_config))

    state = None
    stopped_at = None
    stop_h, stop_v = None, 0.0
    heights, servo_positions = [], []
    lowest = start_height_m
    max_servo = plant.truth.servo_position_m
    current = 0.0
    moved_down = False
    for k in range(int(round(max_time_s / dt))):
        truth = plant.truth
        t = k * dt
        heights.append(truth.ram_height_m)
        servo_positions.append(truth.servo_position_m)
        if stopped_at is None and ((stop_sample is not None and k >= stop_sample) or (
                stop_height_m is not None and truth.ram_height_m <= stop_height_m)):
            stopped_at = k
            stop_h, stop_v = truth.ram_height_m, -truth.ram_velocity_mps
        ram_v, servo_v = plant.sensor_volts()
        estimate = driver.process(t, t, k + 1, ram_v, servo_v)
        delivered = kind != "watchdog" or stopped_at is None or k == stopped_at
        if estimate is not None and delivered:
            state = estimate
            safety.on_state(t)
        if stopped_at is not None and kind == "estop":
            current = rule(state.servo_position_m)
        elif stopped_at is not None and k > stopped_at:            # watchdog, blind
            if safety.check(t):
                if safe_command is not None:
                    current = safe_command(state.servo_position_m)
                else:
                    current = watchdog.start(t, state.servo_position_m, state.servo_velocity_mps,
                                             t - safety.last_state_time_s, safe_config)
            elif watchdog.active:
                current = watchdog.command(t)
            # else: the plant holds the last command (no state, no trip yet)
        else:
            if safety.mode != "armed":
                safety.arm(True, t)
            ref_m, ref_vel = reference.sample(t)
            current = controller.step(ref_m, ref_vel, state.ram_position_m, state.servo_position_m,
                                      reference.window_at(t))
            reference.advance(t)
        plant.step(current, dt)
        after = plant.truth
        lowest = min(lowest, after.ram_height_m)
        max_servo = max(max_servo, after.servo_position_m)
        moved_down = moved_down or after.ram_velocity_mps < -0.05
        if after.blow_count > 0:
            break
        if stopped_at is not None and moved_down and after.ram_velocity_mps > 0.05:
            break                                            # stopped and on its way up
    after = plant.truth
    blow = after.blow_count > 0
    touched = blow or plant.ledger.contact_work_on_ram_j != 0.0 or lowest <= workpiece_height_m
    energy = after.last_blow_energy_j if blow else 0.0
    impact_speed = after.last_impact_velocity_mps if blow else 0.0
    return StrikeStop(kind if stopped_at is not None else None, stopped_at, stop_h, stop_v, lowest,
                      touched, energy, impact_speed, max_servo, tuple(heights),
                      tuple(servo_positions))


def limit_stop(kind: StopKind = "estop", **kwargs) -> tuple[StrikeStop, StrikeStop]:
    """(the lowest stop that keeps the ram off the workpiece, the first one that does not),
    scanning the stop sample by sample down the unstopped strike."""
    free = strike_stop(None, **kwargs)
    last_safe = None
    for k in range(len(free.heights_m)):
        run = strike_stop(stop_sample=k, kind=kind, **kwargs)
        if run.touched_workpiece:
            return last_safe, run
        last_safe = run
    raise RuntimeError("no stop sample lets the ram touch: the strike never reached the workpiece")
