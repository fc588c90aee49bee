"""Operating-handle shaping: handle or keys -> a safe ram position setpoint (no ROS).

* :class:`SetpointShaper` limits the setpoint to ``[min_setpoint_m, max_setpoint_m]`` and its
  rate to ``max_rate_mps``, and starts each engagement where the ram is (bumpless).
* :class:`JoyMapper` maps one handle axis to the target (``position`` mode: the axis is the
  lever position; ``velocity`` mode: the axis is the setpoint's speed), needs the deadman
  button held, stops when ``/joy`` goes silent for ``joy_timeout_s`` (so a driver that
  repeats its last message forever cannot keep the ram moving), and turns a press of the
  blow button into exactly one blow request.
* :class:`KeyboardMapper` does the same for arrow keys and the space bar.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

POSITION_MODE = "position"
VELOCITY_MODE = "velocity"


class TeleopConfigError(ValueError):
    """A teleop setting is unusable; the message names it."""


class JoyRefused(ValueError):
    """A /joy sample the mapping cannot use; ``counter`` says which kind."""

    def __init__(self, counter: str, reason: str) -> None:
        self.counter = counter
        super().__init__(reason)


@dataclass(frozen=True)
class TeleopConfig:
    axis_index: int = 1
    axis_mode: str = POSITION_MODE
    axis_scale: float = 0.4  # m per unit deflection (position) or m/s per unit (velocity)
    axis_center_m: float = 0.5  # setpoint with the lever centred (position mode)
    axis_deadband: float = 0.05  # |axis| below this is zero (velocity mode)
    min_setpoint_m: float = 0.05
    max_setpoint_m: float = 0.95
    max_rate_mps: float = 0.5
    deadman_button: int = 4
    blow_button: int = 0
    joy_timeout_s: float = 0.5
    key_step_m: float = 0.02
    initial_setpoint_m: float = 0.5  # start point when no measured state is known
    state_timeout_s: float = 0.5  # a measured position older than this is not used

    def __post_init__(self) -> None:
        for name in ("axis_scale", "axis_center_m", "axis_deadband", "min_setpoint_m",
                     "max_setpoint_m", "max_rate_mps", "joy_timeout_s", "key_step_m",
                     "initial_setpoint_m", "state_timeout_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise TeleopConfigError(f"{name}={value!r}: must be a finite number")
        for name in ("axis_index", "deadman_button", "blow_button"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise TeleopConfigError(f"{name}={value!r}: must be an index >= 0")
        if self.deadman_button == self.blow_button:
            raise TeleopConfigError(
                f"blow_button={self.blow_button}: must differ from deadman_button")
        if self.axis_mode not in (POSITION_MODE, VELOCITY_MODE):
            raise TeleopConfigError(
                f"axis_mode={self.axis_mode!r}: expected {POSITION_MODE!r} or {VELOCITY_MODE!r}")
        if self.axis_scale == 0.0:
            raise TeleopConfigError("axis_scale=0: must not be zero (negative inverts the axis)")
        if not 0.0 <= self.axis_deadband < 1.0:
            raise TeleopConfigError(f"axis_deadband={self.axis_deadband!r}: must be in [0, 1)")
        if not self.max_setpoint_m > self.min_setpoint_m:
            raise TeleopConfigError(
                f"max_setpoint_m={self.max_setpoint_m!r}: must be above min_setpoint_m="
                f"{self.min_setpoint_m!r}")
        for name in ("max_rate_mps", "joy_timeout_s", "key_step_m", "state_timeout_s"):
            if getattr(self, name) <= 0.0:
                raise TeleopConfigError(f"{name}={getattr(self, name)!r}: must be > 0")

    def clip(self, position_m: float) -> float:
        return min(self.max_setpoint_m, max(self.min_setpoint_m, position_m))


class SetpointShaper:
    """Clip and rate-limit a target into the published setpoint."""

    def __init__(self, config: TeleopConfig) -> None:
        self.config = config
        self.setpoint_m: float | None = None  # last shaped setpoint (kept while disengaged)
        self._last_time_s: float | None = None
        self._measured_m: float | None = None
        self._measured_time_s = -math.inf

    def measured(self, now_s: float, position_m: float) -> None:
        """The ram's measured position (from /hammer/state), for a bumpless start."""
        if math.isfinite(position_m):
            self._measured_m, self._measured_time_s = position_m, now_s

    def start_point(self, now_s: float) -> float:
        cfg = self.config
        if self._measured_m is not None and now_s - self._measured_time_s <= cfg.state_timeout_s:
            return cfg.clip(self._measured_m)
        if self.setpoint_m is not None:
            return self.setpoint_m
        return cfg.clip(cfg.initial_setpoint_m)

    def engage(self, now_s: float) -> float:
        self.setpoint_m = self.start_point(now_s)
        self._last_time_s = now_s
        return self.setpoint_m

    def disengage(self) -> None:
        self._last_time_s = None

    @property
    def engaged(self) -> bool:
        return self._last_time_s is not None

    def step(self, now_s: float, target_m: float) -> float:
        """Move toward ``target_m`` by at most ``max_rate_mps`` since the last step."""
        if not self.engaged:
            self.engage(now_s)
        dt = max(0.0, now_s - self._last_time_s)
        self._last_time_s = now_s
        limit = self.config.max_rate_mps * dt
        target = self.config.clip(target_m)
        delta = target - self.setpoint_m
        if delta > limit:
            delta = limit
        elif delta < -limit:
            delta = -limit
        self.setpoint_m += delta
        return self.setpoint_m


@dataclass
class JoyTick:
    """What one tick of the handle mapping produced."""

    setpoint_m: float | None  # None: publish nothing (disengaged or silent)
    state: str  # "engaged", "no_deadman", "joy_timeout", "waiting"


class JoyMapper:
    """Handle axis + deadman + blow button -> setpoint and blow requests."""

    def __init__(self, config: TeleopConfig) -> None:
        self.config = config
        self.shaper = SetpointShaper(config)
        self._axis = 0.0
        self._deadman = False
        self._blow_pressed: bool | None = None  # None: unknown, no edge possible
        self._last_joy_s: float | None = None
        self._target_m: float | None = None
        self._last_tick_s: float | None = None
        self.blow_requests = 0

    def _fresh(self, now_s: float) -> bool:
        return (self._last_joy_s is not None
                and now_s - self._last_joy_s <= self.config.joy_timeout_s)

    def on_joy(self, now_s: float, axes: Sequence[float], buttons: Sequence[int]) -> bool:
        """Take one /joy sample; True if it requests a blow.  Raises JoyRefused."""
        cfg = self.config
        if len(axes) <= cfg.axis_index:
            raise JoyRefused("refused_axes_count",
                             f"joy has {len(axes)} axes; axis_index {cfg.axis_index} needs more")
        needed = max(cfg.deadman_button, cfg.blow_button)
        if len(buttons) <= needed:
            raise JoyRefused("refused_buttons_count",
                             f"joy has {len(buttons)} buttons; button index {needed} needs more")
        axis = axes[cfg.axis_index]
        if not (isinstance(axis, (int, float)) and math.isfinite(axis) and -1.0 <= axis <= 1.0):
            raise JoyRefused("refused_axis_range",
                             f"axes[{cfg.axis_index}]={axis!r}: must be finite, in [-1, 1]")
        for index in (cfg.deadman_button, cfg.blow_button):
            if buttons[index] not in (0, 1):
                raise JoyRefused("refused_button_value",
                                 f"buttons[{index}]={buttons[index]!r}: must be 0 or 1")
        if not self._fresh(now_s):
            # Back from silence: a button held through the gap is not a new press.
            self._blow_pressed = None
        self._last_joy_s = now_s
        self._axis = float(axis)
        self._deadman = buttons[cfg.deadman_button] == 1
        pressed = buttons[cfg.blow_button] == 1
        request = pressed and self._blow_pressed is False and self._deadman
        self._blow_pressed = pressed
        if request:
            self.blow_requests += 1
        return request

    def tick(self, now_s: float) -> JoyTick:
        """Called at the publish rate: the setpoint to publish now, or None."""
        cfg = self.config
        dt = 0.0 if self._last_tick_s is None else max(0.0, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        if self._last_joy_s is None:
            return self._disengaged("waiting")
        if not self._fresh(now_s):
            self._blow_pressed = None
            return self._disengaged("joy_timeout")
        if not self._deadman:
            return self._disengaged("no_deadman")
        shaper = self.shaper
        if not shaper.engaged:
            self._target_m = shaper.engage(now_s)
            dt = 0.0
        if cfg.axis_mode == POSITION_MODE:
            self._target_m = cfg.clip(cfg.axis_center_m + cfg.axis_scale * self._axis)
        else:
            axis = self._axis if abs(self._axis) >= cfg.axis_deadband else 0.0
            self._target_m = cfg.clip(self._target_m + cfg.axis_scale * axis * dt)
        return JoyTick(shaper.step(now_s, self._target_m), "engaged")

    def _disengaged(self, state: str) -> JoyTick:
        self.shaper.disengage()
        return JoyTick(None, state)


class KeyboardMapper:
    """Arrow keys nudge the target, space requests a blow; always engaged while running."""

    def __init__(self, config: TeleopConfig) -> None:
        self.config = config
        self.shaper = SetpointShaper(config)
        self._target_m: float | None = None
        self.blow_requests = 0

    def _ensure_engaged(self, now_s: float) -> None:
        if not self.shaper.engaged:
            self._target_m = self.shaper.engage(now_s)

    def on_key(self, now_s: float, key: str) -> bool:
        """Apply one key ("up", "down", "space"); True if it requests a blow."""
        self._ensure_engaged(now_s)
        if key == "up":
            self._target_m = self.config.clip(self._target_m + self.config.key_step_m)
        elif key == "down":
            self._target_m = self.config.clip(self._target_m - self.config.key_step_m)
        elif key == "space":
            self.blow_requests += 1
            return True
        return False

    @property
    def target_m(self) -> float | None:
        return self._target_m

    def tick(self, now_s: float) -> float:
        self._ensure_engaged(now_s)
        return self.shaper.step(now_s, self._target_m)
