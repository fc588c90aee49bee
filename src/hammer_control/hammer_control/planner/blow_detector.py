"""Impact detection from the ram state samples (no rclpy).

An impact is a sudden deceleration at the bottom of a downstroke: the hydraulics and the
weight can only accelerate the ram by a few g, a workpiece stops it within a sample or
two.  The impact velocity is the last free-fall sample's speed, carried down to the
contact height with the fall's own acceleration (at 9 m/s the ram moves 36 mm between
two 4 ms samples, so the last sample alone misses a few percent of the energy).  The new
workpiece height is the ram's rest position on the workpiece after the blow.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import median

from .errors import require_range


@dataclass(frozen=True)
class DetectorSettings:
    ram_mass_kg: float = 760.0
    arm_speed_mps: float = 0.5  # a downstroke faster than this may end in a blow
    impact_decel_mps2: float = 150.0  # several times what the hydraulics can do
    rest_speed_mps: float = 0.08  # on the workpiece, the ram is at rest below this
    rest_samples: int = 4  # rest samples averaged into the workpiece height
    contact_window_s: float = 0.12  # report by then even if the ram never settles
    contact_offset_m: float = 0.0  # elastic sink of the ram into the workpiece under load

    def validate(self) -> "DetectorSettings":
        require_range("detector.ram_mass_kg", self.ram_mass_kg, 1.0, 1e5)
        require_range("detector.arm_speed_mps", self.arm_speed_mps, 0.01, 20.0)
        require_range("detector.impact_decel_mps2", self.impact_decel_mps2, 10.0, 1e5)
        require_range("detector.rest_speed_mps", self.rest_speed_mps, 1e-4, 5.0)
        require_range("detector.rest_samples", self.rest_samples, 1, 1000)
        require_range("detector.contact_window_s", self.contact_window_s, 0.004, 5.0)
        require_range("detector.contact_offset_m", self.contact_offset_m, -0.05, 0.05)
        return self


@dataclass(frozen=True)
class DetectedBlow:
    impact_time_s: float
    impact_velocity_mps: float  # downward positive
    energy_j: float  # kinetic energy at impact
    workpiece_height_m: float  # after the blow
    contact_height_m: float  # where the ram met the workpiece


class BlowDetector:
    """Feed every state sample to ``update``; it returns a DetectedBlow once per blow."""

    def __init__(self, settings: DetectorSettings = DetectorSettings()) -> None:
        self.settings = settings.validate()
        self.expected_contact_m: float | None = None  # workpiece top before the blow, if known
        self.reset()

    def reset(self) -> None:
        self._previous: tuple[float, float, float] | None = None
        self._before: tuple[float, float, float] | None = None
        self._falling = False
        self._impact: tuple[float, float, float] | None = None  # time, velocity, contact height
        self._rest: list[float] = []
        self._lowest_m = math.inf

    def update(self, time_s: float, position_m: float, velocity_mps: float) -> DetectedBlow | None:
        if not (math.isfinite(time_s) and math.isfinite(position_m) and math.isfinite(velocity_mps)):
            return None  # a corrupt sample is skipped, not trusted
        s = self.settings
        previous = self._previous
        self._previous = (time_s, position_m, velocity_mps)
        if previous is None or time_s <= previous[0]:
            return None
        if self._impact is not None:
            return self._in_contact(time_s, position_m, velocity_mps)
        decel = (velocity_mps - previous[2]) / (time_s - previous[0])
        if self._falling and previous[2] < -s.arm_speed_mps and decel > s.impact_decel_mps2:
            self._impact = self._impact_from(previous, self._before)
            self._rest = []
            self._lowest_m = position_m
            return self._in_contact(time_s, position_m, velocity_mps)
        if velocity_mps < -s.arm_speed_mps:
            self._before = previous if self._falling else None
            self._falling = True
        else:
            self._falling = False
        return None

    def _impact_from(self, last, before) -> tuple[float, float, float]:
        """Carry the last free-fall sample down to the contact height."""
        t_last, y_last, v_last = last
        speed = -v_last
        accel = 0.0
        if before is not None and last[0] > before[0]:
            accel = max((before[2] - v_last) / (last[0] - before[0]), 0.0)  # downward positive
        contact = self.expected_contact_m
        if contact is None or contact >= y_last:
            return t_last, speed, y_last
        # Never extrapolate more than one sample period's worth of travel.
        period = last[0] - before[0] if before is not None else 0.004
        gap = min(y_last - contact, 1.5 * speed * period)
        speed_hit = math.sqrt(speed ** 2 + 2.0 * accel * gap)
        return t_last + gap / max(speed, 1e-6), speed_hit, y_last - gap

    def _in_contact(self, time_s: float, position_m: float, velocity_mps: float) -> DetectedBlow | None:
        s = self.settings
        impact_time, speed, contact = self._impact
        self._lowest_m = min(self._lowest_m, position_m)
        if abs(velocity_mps) < s.rest_speed_mps:
            self._rest.append(position_m)
        leaving = velocity_mps > s.rest_speed_mps and position_m > self._lowest_m + 0.005
        timed_out = time_s - impact_time > s.contact_window_s
        if len(self._rest) >= s.rest_samples or leaving or timed_out:
            rest = median(self._rest) if self._rest else self._lowest_m
            blow = DetectedBlow(impact_time, speed, 0.5 * s.ram_mass_kg * speed ** 2,
                                rest + s.contact_offset_m, contact)
            self.reset()
            self.expected_contact_m = blow.workpiece_height_m
            return blow
        return None
