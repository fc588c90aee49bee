"""Position/velocity estimation of one transducer channel (pure, no ROS).

A constant-acceleration Kalman filter (state: position, velocity, acceleration; white-jerk
process noise) with additions for a forging hammer, where the ram really moves at up to
9 m/s, stops within milliseconds on the workpiece, and the transducer reading is hit by
spikes and vibration bursts right then (docs/SENSORS.md, "Filter design"):

* **Physical gate.**  A reading is accepted when its innovation is within what the channel
  can physically do in one sample: along the predicted motion, ``gate_sigma`` innovation
  standard deviations plus the drive acceleration's reach; against the motion,
  additionally the travel predicted since the last accepted reading (the ram may stop dead
  on the workpiece) plus a rebound fraction; for a channel that can only stop at its
  stroke ends (``stop_zones_m``), only there.
* **Impact restart.**  An accepted reading that only a stop explains restarts the filter on
  it at rest, with the rebound as the velocity's spread.
* **Manoeuvre adaptation.**  An accepted innovation larger than ``maneuver_nis`` (normalised
  innovation squared) inflates the predicted covariance by NIS / maneuver_nis (capped).
* **Physical prediction.**  The prediction keeps within ``max_speed_mps`` and the end stops
  (``hard_stops_m``); while coasting the acceleration decays by ``coast_accel_decay``.
* **Re-acquisition.**  Rejected readings are kept; when the last ``reacquire_samples`` of
  them are mutually consistent (first and second differences within the speed and
  acceleration limits plus noise) and reachable from the last accepted state, the signal
  really moved and the filter restarts on them.  After ``confirm_after_rejects`` rejections
  in a row only re-acquisition re-enters.  No accepted reading for longer than
  ``max_coast_s`` marks the channel as lost: the estimate is then a prediction, not a
  measurement, and must not be used.

Per-sample work is a few dozen float operations on Python scalars: no NumPy, since array
overhead dominates at this size.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# Step outcomes.
INITIALISED = "initialised"
ACCEPTED = "accepted"
MANEUVER = "maneuver"
IMPACT = "impact"  # a reading only a stop explains: restarted at rest
REJECTED = "rejected"
COASTED = "coasted"  # no usable reading this sample (e.g. out of calibrated range)
REACQUIRED = "reacquired"
RESTARTED = "restarted"  # gap in the samples too long to predict across

_SQRT2 = math.sqrt(2.0)
_SQRT6 = math.sqrt(6.0)


class FilterConfigError(ValueError):
    """A filter setting is unusable; the message names the setting."""


@dataclass(frozen=True)
class FilterConfig:
    """Tuning of one channel's filter (SI units)."""

    measurement_noise_m: float  # 1-sigma noise of a good reading (incl. quantisation)
    jerk_density_m2ps5: float  # white-jerk spectral density of the process noise
    max_speed_mps: float  # fastest plausible motion of the channel
    max_accel_mps2: float  # largest plausible drive acceleration (not impact deceleration)
    gate_sigma: float = 4.0
    rebound_fraction: float = 0.15  # share of the speed a stop may reverse in one sample
    maneuver_nis: float = 16.0
    max_inflation: float = 1.0e4
    max_coast_s: float = 0.06
    reacquire_samples: int = 5
    # After this many rejections in a row one reading is not enough to re-enter: the gate
    # has widened with the prediction's uncertainty, so re-entry must be re-acquisition.
    confirm_after_rejects: int = 6
    max_gap_s: float = 0.05
    # Where the channel can stop dead: () anywhere (the ram, on a workpiece of any height),
    # else only inside these (low, high) position bands (the servo, at its stroke ends).
    stop_zones_m: tuple[tuple[float, float], ...] = ()
    # Factor on the acceleration estimate per coasted sample (1 = keep it).
    coast_accel_decay: float = 1.0
    # End stops (low, high) the prediction cannot pass, or None.
    hard_stops_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        positive = ("measurement_noise_m", "jerk_density_m2ps5", "max_speed_mps",
                    "max_accel_mps2", "gate_sigma", "maneuver_nis", "max_inflation",
                    "max_coast_s", "max_gap_s")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise FilterConfigError(f"{name}={value!r}: must be finite and > 0")
        if not (math.isfinite(self.rebound_fraction) and 0.0 <= self.rebound_fraction <= 2.0):
            raise FilterConfigError(
                f"rebound_fraction={self.rebound_fraction!r}: must be in [0, 2]")
        if not (math.isfinite(self.coast_accel_decay) and 0.0 <= self.coast_accel_decay <= 1.0):
            raise FilterConfigError(
                f"coast_accel_decay={self.coast_accel_decay!r}: must be in [0, 1]")
        if self.max_inflation < 1.0:
            raise FilterConfigError(f"max_inflation={self.max_inflation!r}: must be >= 1")
        for zone in self.stop_zones_m:
            if len(zone) != 2 or not all(math.isfinite(v) for v in zone) or zone[1] < zone[0]:
                raise FilterConfigError(f"stop_zones_m={self.stop_zones_m!r}: expected "
                                        "finite (low, high) pairs with low <= high")
        stops = self.hard_stops_m
        if stops is not None and (len(stops) != 2 or not all(math.isfinite(v) for v in stops)
                                  or not stops[1] > stops[0]):
            raise FilterConfigError(f"hard_stops_m={stops!r}: expected finite (low, high), "
                                    "low < high")
        for name, low in (("reacquire_samples", 2), ("confirm_after_rejects", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise FilterConfigError(f"{name}={value!r}: must be an integer >= {low}")


@dataclass
class FilterOutput:
    """What one step produced; ``lost`` means the estimate no longer follows a reading."""

    position_m: float
    velocity_mps: float
    outcome: str
    consecutive_rejects: int
    lost: bool


class ChannelFilter:
    """Gated constant-acceleration Kalman filter of one channel."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self._r = config.measurement_noise_m ** 2
        self.reset()

    def reset(self) -> None:
        self.initialised = False
        self.time_s = 0.0
        self.p = self.v = self.a = 0.0
        # Covariance, symmetric: [[paa, pab, pac], [pab, pbb, pbc], [pac, pbc, pcc]].
        self.paa = self.pab = self.pac = self.pbb = self.pbc = self.pcc = 0.0
        self.consecutive_rejects = 0
        self.last_accepted_s = 0.0
        self.anchor_m = 0.0  # posterior position and velocity at the last accepted reading
        self.anchor_v = 0.0
        self._rejected: list[tuple[float, float]] = []

    # -- helpers -------------------------------------------------------------------------
    def _start(self, time_s: float, z: float, v: float, velocity_var: float | None) -> None:
        """Restart on one reading.  Unknown velocity and acceleration get a spread whose
        ``gate_sigma`` bound is the physical limit, so the gate stays physical too."""
        cfg = self.config
        self.time_s, self.p, self.v, self.a = time_s, z, v, 0.0
        self.paa, self.pab, self.pac, self.pbc = self._r, 0.0, 0.0, 0.0
        if velocity_var is None:
            velocity_var = (cfg.max_speed_mps / cfg.gate_sigma) ** 2
        self.pbb = velocity_var
        self.pcc = (cfg.max_accel_mps2 / cfg.gate_sigma) ** 2
        self.initialised = True
        self.consecutive_rejects = 0
        self.last_accepted_s = time_s
        self.anchor_m, self.anchor_v = z, v
        self._rejected.clear()

    def _output(self, outcome: str) -> FilterOutput:
        return FilterOutput(self.p, self.v, outcome, self.consecutive_rejects, self.lost)

    @property
    def lost(self) -> bool:
        return (not self.initialised
                or self.time_s - self.last_accepted_s > self.config.max_coast_s)

    def _predict(self, dt: float) -> None:
        h = 0.5 * dt * dt
        p, v, a = self.p, self.v, self.a
        p = p + dt * v + h * a
        v = v + dt * a
        # The prediction stays inside what the channel can physically do.
        cfg = self.config
        if v > cfg.max_speed_mps:
            v = cfg.max_speed_mps
        elif v < -cfg.max_speed_mps:
            v = -cfg.max_speed_mps
        stops = cfg.hard_stops_m
        if stops is not None:
            if p < stops[0]:
                p, v, self.a = stops[0], max(v, 0.0), max(a, 0.0)
            elif p > stops[1]:
                p, v, self.a = stops[1], min(v, 0.0), min(a, 0.0)
        self.p, self.v = p, v
        paa, pab, pac, pbb, pbc, pcc = self.paa, self.pab, self.pac, self.pbb, self.pbc, self.pcc
        # F P, rows 0 and 1 (row 2 is unchanged).
        f00 = paa + dt * pab + h * pac
        f01 = pab + dt * pbb + h * pbc
        f02 = pac + dt * pbc + h * pcc
        f11 = pbb + dt * pbc
        f12 = pbc + dt * pcc
        # White-jerk process noise.
        q = self.config.jerk_density_m2ps5
        dt2 = dt * dt
        dt3 = dt2 * dt
        self.paa = f00 + dt * f01 + h * f02 + q * dt3 * dt2 / 20.0
        self.pab = f01 + dt * f02 + q * dt2 * dt2 / 8.0
        self.pac = f02 + q * dt3 / 6.0
        self.pbb = f11 + dt * f12 + q * dt3 / 3.0
        self.pbc = f12 + q * dt2 / 2.0
        self.pcc = pcc + q * dt

    def _update(self, y: float, inflation: float) -> None:
        if inflation != 1.0:
            self.paa *= inflation
            self.pab *= inflation
            self.pac *= inflation
            self.pbb *= inflation
            self.pbc *= inflation
            self.pcc *= inflation
        paa, pab, pac = self.paa, self.pab, self.pac
        s = paa + self._r
        ka, kb, kc = paa / s, pab / s, pac / s
        self.p += ka * y
        self.v += kb * y
        self.a += kc * y
        self.paa = paa - ka * paa
        self.pab = pab - ka * pab
        self.pac = pac - ka * pac
        self.pbb -= kb * pab
        self.pbc -= kb * pac
        self.pcc -= kc * pac
        # Away from impacts the hydraulics bound the acceleration.
        limit = self.config.max_accel_mps2
        if self.a > limit:
            self.a = limit
        elif self.a < -limit:
            self.a = -limit

    def _consistent(self) -> bool:
        """Do the last rejected readings describe a physically possible motion?"""
        cfg = self.config
        n = cfg.reacquire_samples
        pts = self._rejected[-n:]
        sigma = cfg.measurement_noise_m
        for i in range(1, n):
            dt = pts[i][0] - pts[i - 1][0]
            step_limit = cfg.max_speed_mps * dt + cfg.gate_sigma * _SQRT2 * sigma
            if abs(pts[i][1] - pts[i - 1][1]) > step_limit:
                return False
        for i in range(2, n):
            dt = 0.5 * (pts[i][0] - pts[i - 2][0])
            second = pts[i][1] - 2.0 * pts[i - 1][1] + pts[i - 2][1]
            if abs(second) > cfg.max_accel_mps2 * dt * dt + cfg.gate_sigma * _SQRT6 * sigma:
                return False
        return True

    def _try_reacquire(self, time_s: float) -> bool:
        """Restart on a least-squares line through the buffered readings if the ram could
        have got there from the last accepted state within the speed and acceleration limits
        (a constant-offset spike burst jumps further), or from anywhere once lost."""
        cfg = self.config
        pts = self._rejected
        n = len(pts)
        t_mean = sum(t for t, _ in pts) / n
        z_mean = sum(z for _, z in pts) / n
        sxx = sum((t - t_mean) ** 2 for t, _ in pts)
        slope = sum((t - t_mean) * (z - z_mean) for t, z in pts) / sxx
        if not self.lost:
            t_first = pts[0][0]
            z_first = z_mean + slope * (t_first - t_mean)
            since = t_first - self.last_accepted_s
            travel = abs(self.anchor_v) * since + 0.5 * cfg.max_accel_mps2 * since * since
            reach = (min(cfg.max_speed_mps * since, travel)
                     + cfg.gate_sigma * cfg.measurement_noise_m)
            if abs(z_first - self.anchor_m) > reach:
                return False
        self._start(time_s, z_mean + slope * (time_s - t_mean), slope, self._r / sxx)
        return True

    # -- public steps --------------------------------------------------------------------
    def step(self, time_s: float, z_m: float) -> FilterOutput:
        """Advance to ``time_s`` (strictly after the previous step) with reading ``z_m``."""
        if not self.initialised:
            self._start(time_s, z_m, 0.0, None)
            return self._output(INITIALISED)
        dt = time_s - self.time_s
        if dt > self.config.max_gap_s:
            self._start(time_s, z_m, 0.0, None)
            return self._output(RESTARTED)
        cfg = self.config
        lost_before = self.lost
        gated = not lost_before and self.consecutive_rejects < cfg.confirm_after_rejects
        if not lost_before:
            self._predict(dt)
        self.time_s = time_s
        y = z_m - self.p
        s = self.paa + self._r
        # One sample's worth of drive: while coasting, the prediction's own covariance widens
        # the gate, a wider physical term would let spike bursts in as stops.
        base = cfg.gate_sigma * math.sqrt(s) + 0.5 * cfg.max_accel_mps2 * dt * dt
        # The ram may have stopped anywhere between the last accepted position and the
        # prediction (an impact while coasting through a spike burst), and rebounded.
        stop = abs(self.p - self.anchor_m) * (1.0 + cfg.rebound_fraction)
        if cfg.stop_zones_m and not any(lo <= z_m <= hi for lo, hi in cfg.stop_zones_m):
            stop = 0.0
        if self.v >= 0.0:
            low, high = -(base + stop), base
        else:
            low, high = -base, base + stop
        if gated and low <= y <= high:
            if y > base or y < -base:
                # Only a stop explains this reading: restart on it at rest, with the
                # rebound as the velocity's uncertainty.
                rebound = cfg.rebound_fraction * abs(self.v) / cfg.gate_sigma
                self._start(time_s, z_m, 0.0, rebound * rebound + self._r / (dt * dt))
                return self._output(IMPACT)
            nis = y * y / s
            if nis > cfg.maneuver_nis:
                self._update(y, min(nis / cfg.maneuver_nis, cfg.max_inflation))
                outcome = MANEUVER
            else:
                self._update(y, 1.0)
                outcome = ACCEPTED
            self.consecutive_rejects = 0
            self.last_accepted_s = time_s
            self.anchor_m, self.anchor_v = self.p, self.v
            self._rejected.clear()
            return self._output(outcome)
        self.consecutive_rejects += 1
        self.a *= self.config.coast_accel_decay
        self._rejected.append((time_s, z_m))
        if len(self._rejected) > cfg.reacquire_samples:
            del self._rejected[0]
        if (len(self._rejected) == cfg.reacquire_samples and self._consistent()
                and self._try_reacquire(time_s)):
            return self._output(REACQUIRED)
        return self._output(REJECTED)

    def coast(self, time_s: float) -> FilterOutput:
        """Advance to ``time_s`` without a usable reading (counts as a rejection)."""
        if not self.initialised:
            self.consecutive_rejects += 1
            self.time_s = time_s
            return FilterOutput(math.nan, math.nan, COASTED, self.consecutive_rejects, True)
        dt = time_s - self.time_s
        if dt > self.config.max_gap_s:
            # Too long to predict: forget the estimate, restart on the next good reading.
            self.reset()
            return self.coast(time_s)
        if not self.lost:
            self._predict(dt)
        self.time_s = time_s
        self.consecutive_rejects += 1
        self.a *= self.config.coast_accel_decay
        self._rejected.clear()
        return self._output(COASTED)
