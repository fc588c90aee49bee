"""Frame -> state pipeline and health monitor: one state per good frame, each fault's
diagnostic, the state withheld while in ERROR, bad frames refused and counted."""
import math

import numpy as np
import pytest

from hammer_sensors.driver_core import DriverCore, config_from_params, default_params
from hammer_sensors.health import ERROR, OK, WARN, HealthConfig, HealthConfigError
from hammer_sensors.synthetic_blow import synthetic_blow

DT = 0.004


def ram_v(p):
    return 9.0 * p + 0.5


def servo_v(p):
    return 150.0 * p + 5.0


class Feed:
    """Feeds frames with a little deterministic noise so no channel looks frozen."""

    def __init__(self, core):
        self.core = core
        self.k = 0
        self.rng = np.random.default_rng(7)

    def frame(self, ram_m=0.3, servo_m=0.0, ram_volts=None, servo_volts=None, noise=True):
        k = self.k
        self.k += 1
        n = self.rng.normal(0.0, 0.002, 2) if noise else (0.0, 0.0)
        rv = ram_v(ram_m) + n[0] if ram_volts is None else ram_volts
        sv = servo_v(servo_m) + n[1] if servo_volts is None else servo_volts
        return self.core.process(k * DT, k * DT, k, rv, sv)

    def run(self, n, **kw):
        return [self.frame(**kw) for _ in range(n)]

    @property
    def now(self):
        return (self.k - 1) * DT


def make(**overrides):
    values = default_params()
    values.update(overrides)
    return DriverCore(config_from_params(values))


def test_one_state_per_good_frame_with_calibrated_values():
    core = make()
    feed = Feed(core)
    states = feed.run(100, ram_m=0.42, servo_m=-0.01)
    assert all(s is not None for s in states)
    last = states[-1]
    assert last.sample_time_s == pytest.approx(99 * DT)
    assert last.ram_position_m == pytest.approx(0.42, abs=0.001)
    assert last.servo_position_m == pytest.approx(-0.01, abs=1e-4)
    assert abs(last.ram_velocity_mps) < 0.1
    assert core.counters["states"] == 100 and core.counters["frames_ok"] == 100
    assert core.summary(feed.now) == (OK, "ok")


def test_waiting_before_first_frame():
    level, message = make().summary(0.0)
    assert level == WARN and "first A/D frame" in message


def test_frame_timeout_is_error_then_recovers():
    core = make()
    feed = Feed(core)
    feed.run(10)
    level, message = core.summary(feed.now + 0.25)
    assert level == ERROR and "no A/D frame for 0.250 s" in message
    # Frames resume (the sample clock jumped too: the filter restarts, no prediction across).
    feed.k += 60
    assert feed.frame() is not None
    level, message = core.summary(feed.now)
    assert level == WARN and "recovered from: no A/D frame" in message


def test_non_finite_channel_is_error_and_no_state_for_that_frame():
    core = make()
    feed = Feed(core)
    feed.run(10)
    core.refuse(feed.now, "refused_non_finite", "AdcFrame.ram_position_v=nan: must be finite",
                channel="ram", value=math.nan)
    level, message = core.summary(feed.now)
    assert level == ERROR and "ram reading is nan" in message
    assert core.counters["refused_non_finite"] == 1 and core.counters["frames_refused"] == 1
    assert feed.frame() is not None  # the next good frame is measured again
    assert core.summary(feed.now)[0] == WARN


def test_frozen_channel_stops_state():
    core = make()
    feed = Feed(core)
    feed.run(10)
    frozen_frames = int(0.5 / DT) + 2
    states = feed.run(frozen_frames, servo_volts=5.1234)
    assert states[0] is not None  # not frozen yet
    assert states[-1] is None
    level, message = core.summary(feed.now)
    assert level == ERROR and "servo channel frozen at 5.1234 V" in message
    assert core.counters["states_withheld"] >= 1
    assert feed.frame() is not None  # the channel moves again


def test_frozen_check_can_be_disabled():
    core = make(frozen_timeout_s=0.0)
    feed = Feed(core)
    states = feed.run(200, noise=False)
    assert all(s is not None for s in states)


def test_single_out_of_range_reading_warns_and_coasts():
    core = make()
    feed = Feed(core)
    feed.run(50, ram_m=0.5)
    state = feed.frame(ram_volts=9.9)  # 1.044 m: beyond the 1.02 m trusted limit
    assert state is not None and state.ram_position_m == pytest.approx(0.5, abs=0.002)
    level, message = core.summary(feed.now)
    assert level == WARN and "ram reading 9.9000 V = 1.0444 m outside calibrated range" in message
    assert core.counters["ram_out_of_range"] == 1


def test_sustained_out_of_range_is_error_and_stops_state():
    core = make()
    feed = Feed(core)
    feed.run(50, ram_m=0.5)
    states = feed.run(8, ram_volts=9.9)
    assert states[0] is not None and states[-1] is None
    level, message = core.summary(feed.now)
    assert level == ERROR and "outside calibrated range" in message


def test_garbage_readings_lose_track_and_stop_state():
    core = make()
    feed = Feed(core)
    feed.run(50, ram_m=0.5)
    rng = np.random.default_rng(1)
    states = [feed.frame(ram_m=0.5 + rng.choice([-1, 1]) * rng.uniform(0.1, 0.4))
              for _ in range(25)]
    assert states[0] is not None
    assert states[-1] is None
    level, message = core.summary(feed.now)
    assert level == ERROR and "ram filter lost track" in message
    assert core.counters["ram_outliers_rejected"] >= 10
    assert core.counters["ram_lost_track"] == 1
    # Good readings again: re-acquired after a few samples, states resume.
    states = feed.run(10, ram_m=0.5)
    assert states[-1] is not None and states[-1].ram_position_m == pytest.approx(0.5, abs=0.003)


def test_time_not_increasing_refused_and_counted():
    core = make()
    assert core.process(0.0, 1.0, 0, ram_v(0.3), servo_v(0.0)) is not None
    assert core.process(0.0, 1.0, 1, ram_v(0.3), servo_v(0.0)) is None
    assert core.process(0.0, 0.5, 2, ram_v(0.3), servo_v(0.0)) is None
    assert core.counters["refused_time_order"] == 2
    level, message = core.summary(0.0)
    assert level == WARN and "not after the previous" in message


def test_sequence_gap_counted_as_frames_lost():
    core = make()
    core.process(0.0, 0.000, 0, ram_v(0.3), servo_v(0.0))
    core.process(0.0, 0.004, 1, ram_v(0.3), servo_v(0.0))
    assert core.process(0.0, 0.016, 4, ram_v(0.3), servo_v(0.0)) is not None
    assert core.counters["frames_lost"] == 2
    level, message = core.summary(0.0)
    assert level == WARN and "sequence 1 -> 4" in message


def test_warn_expires_after_hold():
    core = make(warn_hold_s=0.1)
    feed = Feed(core)
    feed.run(5)
    core.refuse(feed.now, "refused_labels", "unknown label")
    assert core.summary(feed.now)[0] == WARN
    feed.run(40)
    assert core.summary(feed.now)[0] == OK


def test_spike_burst_through_pipeline_one_state_per_frame():
    data = synthetic_blow(250.0, seed=3)
    core = make(frozen_timeout_s=0.0)
    states = [core.process(t, t, k, v, servo_v(0.0) + 0.001 * (k % 2))
              for k, (t, v) in enumerate(zip(data["time_s"], data["volts"]))]
    assert all(s is not None for s in states)
    est = np.array([s.ram_position_m for s in states])
    after = data["time_s"] >= data["impact_time_s"] + 0.012
    assert np.max(np.abs(est[after] - data["truth_position_m"][after])) <= 0.015
    assert core.counters["ram_outliers_rejected"] > 0


@pytest.mark.parametrize("overrides, words", [
    ({"ram.max_m": -0.5}, "max_m"),
    ({"ram.linearisation_in_m": [0.0, 0.5, 1.0]}, "lengths must match"),
    ({"servo.linearisation_out_m": [0.0, -0.1]}, "strictly increasing"),
    ({"ram.gain_v_per_m": 0.0}, "must not be zero"),
])
def test_bad_parameter_combinations_refused(overrides, words):
    values = default_params()
    values.update(overrides)
    with pytest.raises(ValueError, match=words):
        config_from_params(values)


def test_health_config_validated():
    with pytest.raises(HealthConfigError):
        HealthConfig(frame_timeout_s=0.0)
    with pytest.raises(HealthConfigError):
        HealthConfig(frozen_timeout_s=math.nan)


def test_default_calibration_matches_plant_transducers():
    params = pytest.importorskip("hammer_plant.params")
    tr = params.PlantParams().transducers
    values = default_params()
    assert values["ram.gain_v_per_m"] == tr.ram_gain_v_per_m
    assert values["ram.offset_v"] == tr.ram_offset_v
    assert values["servo.gain_v_per_m"] == tr.servo_gain_v_per_m
    assert values["servo.offset_v"] == tr.servo_offset_v
