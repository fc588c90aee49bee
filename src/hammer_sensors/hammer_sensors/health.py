"""Sensor health: what is wrong with the A/D stream, how bad, and why (pure, no ROS).

Faults and their levels (the table in docs/SENSORS.md is this list):

=====================  =====  =============================================================
fault                  level  condition
=====================  =====  =============================================================
no frames              ERROR  no valid A/D frame for longer than ``frame_timeout_s``
non-finite reading     ERROR  the last frame carried NaN/inf on a channel (frame refused)
frozen channel         ERROR  a channel read bit-identical volts for ``frozen_timeout_s``
out of range           WARN   a reading outside the calibrated range (sample not used)
out of range, held     ERROR  ... for at least ``out_of_range_error_s``
lost track             ERROR  the channel's filter accepted no reading for ``max_coast_s``
refused frame          WARN   wrong labels / channel count / value, time not increasing
frames lost            WARN   the frame sequence number jumped
waiting                WARN   no frame received yet
=====================  =====  =============================================================

A WARN event (and an ERROR that has cleared) stays visible as WARN for ``warn_hold_s``,
so a diagnostics reader polling at 1 Hz still sees it.  Levels use the
diagnostic_msgs numbering (OK 0, WARN 1, ERROR 2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

OK, WARN, ERROR = 0, 1, 2


class HealthConfigError(ValueError):
    """A health setting is unusable; the message names it."""


@dataclass(frozen=True)
class HealthConfig:
    frame_timeout_s: float = 0.1
    frozen_timeout_s: float = 0.5  # 0 disables the frozen-channel check
    out_of_range_error_s: float = 0.02
    warn_hold_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("frame_timeout_s", "out_of_range_error_s", "warn_hold_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise HealthConfigError(f"{name}={value!r}: must be finite and > 0")
        if not math.isfinite(self.frozen_timeout_s) or self.frozen_timeout_s < 0.0:
            raise HealthConfigError(
                f"frozen_timeout_s={self.frozen_timeout_s!r}: must be finite and >= 0 (0 disables)")


@dataclass
class _Channel:
    name: str
    last_volts: float = math.nan
    same_since_s: float = math.nan
    last_time_s: float = math.nan
    out_of_range_since_s: float | None = None
    bad_volts: float = math.nan
    bad_position_m: float = math.nan
    trusted_range_m: tuple[float, float] = (-math.inf, math.inf)
    non_finite: bool = False
    non_finite_value: float = math.nan
    lost: bool = False
    lost_for_s: float = 0.0


@dataclass
class HealthMonitor:
    config: HealthConfig
    channels: tuple[str, ...]
    counters: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._ch = {name: _Channel(name) for name in self.channels}
        self.last_frame_s: float | None = None  # receipt time of the last valid frame
        self.last_sequence: int | None = None
        self._event_reason = ""
        self._event_time_s = -math.inf
        self._in_error = False
        self._error_reason = ""
        self._last_error_s = -math.inf

    # -- counters and transient events -----------------------------------------------------
    def count(self, name: str, by: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + by

    def event(self, now_s: float, reason: str) -> None:
        """A transient problem worth a WARN for ``warn_hold_s``."""
        self._event_reason, self._event_time_s = reason, now_s

    # -- inputs ------------------------------------------------------------------------------
    def frame_refused(self, now_s: float, counter: str, reason: str,
                      channel: str | None = None, value: float = math.nan) -> None:
        """A frame that cannot be used; a non-finite channel is an ERROR until a good frame."""
        self.count("frames_refused")
        self.count(counter)
        if channel in self._ch and not math.isfinite(value):
            ch = self._ch[channel]
            ch.non_finite, ch.non_finite_value = True, value
        self.event(now_s, f"refused frame: {reason}")

    def frame_accepted(self, now_s: float, sequence: int) -> None:
        self.count("frames_ok")
        if self.last_sequence is not None and sequence != self.last_sequence + 1:
            missing = sequence - self.last_sequence - 1
            self.count("frames_lost", max(missing, 0))
            self.event(now_s, f"frames lost: sequence {self.last_sequence} -> {sequence}")
        self.last_sequence = sequence
        self.last_frame_s = now_s
        for ch in self._ch.values():
            ch.non_finite = False

    def channel_reading(self, channel: str, sample_time_s: float, volts: float,
                        position_m: float, in_range: bool,
                        trusted_range_m: tuple[float, float]) -> None:
        ch = self._ch[channel]
        if volts != ch.last_volts:
            ch.last_volts, ch.same_since_s = volts, sample_time_s
        ch.last_time_s = sample_time_s
        if in_range:
            ch.out_of_range_since_s = None
        else:
            self.count(f"{channel}_out_of_range")
            if ch.out_of_range_since_s is None:
                ch.out_of_range_since_s = sample_time_s
            ch.bad_volts, ch.bad_position_m, ch.trusted_range_m = volts, position_m, trusted_range_m

    def channel_tracking(self, channel: str, lost: bool, lost_for_s: float) -> None:
        ch = self._ch[channel]
        if lost and not ch.lost:
            self.count(f"{channel}_lost_track")
        ch.lost, ch.lost_for_s = lost, lost_for_s

    # -- evaluation ------------------------------------------------------------------------
    def _frozen_for_s(self, ch: _Channel) -> float:
        return ch.last_time_s - ch.same_since_s if ch.same_since_s == ch.same_since_s else 0.0

    def _out_of_range_for_s(self, ch: _Channel) -> float | None:
        if ch.out_of_range_since_s is None:
            return None
        return ch.last_time_s - ch.out_of_range_since_s

    def channel_errors(self) -> bool:
        """True if any channel condition is an ERROR (cheap; called every frame)."""
        cfg = self.config
        for ch in self._ch.values():
            if ch.non_finite or ch.lost:
                return True
            if cfg.frozen_timeout_s > 0.0 and self._frozen_for_s(ch) >= cfg.frozen_timeout_s:
                return True
            oor = self._out_of_range_for_s(ch)
            if oor is not None and oor >= cfg.out_of_range_error_s:
                return True
        return False

    def frame_has_error(self, now_s: float) -> bool:
        """Per-frame check: is any channel in ERROR?  Remembers the reason for the WARN
        that follows recovery, formatting it only when the error starts."""
        if self.channel_errors():
            if not self._in_error:
                self._in_error = True
                self.count("errors")
                self.conditions(now_s)
            self._last_error_s = now_s
            return True
        self._in_error = False
        return False

    def timed_out(self, now_s: float) -> bool:
        return (self.last_frame_s is not None
                and now_s - self.last_frame_s > self.config.frame_timeout_s)

    def conditions(self, now_s: float) -> list[tuple[int, str]]:
        """Every current condition as (level, reason), worst first."""
        cfg = self.config
        found: list[tuple[int, str]] = []
        if self.last_frame_s is None:
            found.append((WARN, "waiting for the first A/D frame"))
        elif self.timed_out(now_s):
            found.append((ERROR, f"no A/D frame for {now_s - self.last_frame_s:.3f} s "
                                 f"(timeout {cfg.frame_timeout_s:g} s)"))
        for ch in self._ch.values():
            if ch.non_finite:
                found.append((ERROR, f"{ch.name} reading is {ch.non_finite_value!r} (not finite)"))
            frozen = self._frozen_for_s(ch)
            if cfg.frozen_timeout_s > 0.0 and frozen >= cfg.frozen_timeout_s:
                found.append((ERROR, f"{ch.name} channel frozen at {ch.last_volts:.4f} V "
                                     f"for {frozen:.3f} s (limit {cfg.frozen_timeout_s:g} s)"))
            oor = self._out_of_range_for_s(ch)
            if oor is not None:
                low, high = ch.trusted_range_m
                level = ERROR if oor >= cfg.out_of_range_error_s else WARN
                found.append((level, f"{ch.name} reading {ch.bad_volts:.4f} V = "
                                     f"{ch.bad_position_m:.4f} m outside calibrated range "
                                     f"[{low:.4f}, {high:.4f}] m for {oor:.3f} s"))
            if ch.lost:
                found.append((ERROR, f"{ch.name} filter lost track: no reading accepted "
                                     f"for {ch.lost_for_s:.3f} s"))
        errors = [reason for level, reason in found if level == ERROR]
        if errors:
            self._error_reason, self._last_error_s = "; ".join(errors), now_s
        elif self._error_reason and now_s - self._last_error_s <= cfg.warn_hold_s:
            found.append((WARN, f"recovered from: {self._error_reason}"))
        if now_s - self._event_time_s <= cfg.warn_hold_s:
            found.append((WARN, self._event_reason))
        found.sort(key=lambda item: -item[0])
        return found

    def summary(self, now_s: float) -> tuple[int, str]:
        """(level, message): the worst level and the reasons at that level."""
        found = self.conditions(now_s)
        if not found:
            return OK, "ok"
        worst = found[0][0]
        return worst, "; ".join(reason for level, reason in found if level == worst)
