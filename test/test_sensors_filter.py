"""The gated constant-acceleration filter on synthetic signals, with and without impact spikes."""
import math

import numpy as np
import pytest

from hammer_sensors.filter_eval import evaluate_blow, moving_average, phase_masks, run_filter
from hammer_sensors.state_filter import (ACCEPTED, IMPACT, MANEUVER, REACQUIRED, REJECTED,
                                         RESTARTED, ChannelFilter, FilterConfig,
                                         FilterConfigError)
from hammer_sensors.synthetic_blow import TransducerNoise, synthetic_blow

from hammer_sensors.driver_core import config_from_params, default_params

# The driver's default ram filter (the contract's parameter defaults).
RAM = config_from_params(default_params()).ram_filter
DT = 0.004

# The bound this filter keeps on the synthetic blow's spike burst (docs/SENSORS.md):
# from 12 ms after the impact on, the filtered ram position stays within 15 mm of the truth
# (the transducer's own 1 ms lag included); the raw reading is hundreds of mm off on spikes.
BURST_BOUND_M = 0.015


def test_tracks_constant_acceleration_without_lag():
    t = np.arange(60) * DT
    z = 0.8 - 0.5 * 25.0 * t ** 2  # a free fall at 25 m/s^2, noise-free, 0.8 -> 0.36 m
    pos, vel, outcomes = run_filter(RAM, t, z)
    settled = slice(30, 60)
    assert np.max(np.abs(pos[settled] - z[settled])) < 2e-4
    assert np.max(np.abs(vel[settled] - (-25.0 * t[settled]))) < 0.05
    assert REJECTED not in outcomes


def test_reduces_white_noise_at_rest():
    rng = np.random.default_rng(3)
    t = np.arange(500) * DT
    z = 0.3 + rng.normal(0.0, 0.0015, len(t))
    pos, vel, _ = run_filter(RAM, t, z)
    raw_rms = np.sqrt(np.mean((z[100:] - 0.3) ** 2))
    est_rms = np.sqrt(np.mean((pos[100:] - 0.3) ** 2))
    # Tuned to follow 9 m/s strikes and impacts, the position noise drops modestly; the
    # velocity is where filtering pays: far below differentiating the reading.
    assert est_rms < 0.9 * raw_rms
    differentiated = np.diff(z) / DT
    assert np.sqrt(np.mean(vel[100:] ** 2)) < 0.5 * np.sqrt(np.mean(differentiated[100:] ** 2))


def test_clean_impact_is_followed_not_rejected():
    quiet = TransducerNoise(vibration_v=0.0, spike_probability=0.0)
    data = synthetic_blow(250.0, seed=1, noise=quiet)
    raw = (data["volts"] - data["offset_v"]) / data["gain_v_per_m"]
    pos, vel, outcomes = run_filter(RAM, data["time_s"], raw)
    assert REJECTED not in outcomes
    assert IMPACT in outcomes
    after = data["time_s"] >= data["impact_time_s"] + 0.008
    assert np.max(np.abs(pos[after] - data["truth_position_m"][after])) < 0.006
    # Two samples after the impact the velocity estimate knows the ram stopped.
    since_impact = data["time_s"] - data["impact_time_s"]
    rest = (since_impact >= 0.008) & (since_impact < 0.1)
    assert np.max(np.abs(vel[rest])) < 0.5


@pytest.mark.parametrize("seed", range(1, 11))
def test_impact_spike_burst_stays_within_bound(seed):
    """The must-show case: a recorded spike burst, the filtered ram inside the bound, the raw
    reading and a 5-sample moving average far outside it."""
    data = synthetic_blow(250.0, seed=seed)
    metrics = evaluate_blow(data, RAM, ma_window=5)
    assert metrics["spikes_injected"] >= 3
    assert metrics["after_transient_max_error_filtered_m"] <= BURST_BOUND_M
    assert metrics["burst_max_error_raw_m"] > 10 * BURST_BOUND_M
    assert metrics["burst_max_error_moving_average_m"] > 2 * BURST_BOUND_M
    assert metrics["readings_rejected"] >= metrics["spikes_injected"] // 2


def test_filter_adds_no_lag_but_moving_average_does():
    data = synthetic_blow(250.0, seed=4)
    metrics = evaluate_blow(data, RAM)
    # The raw reading already lags 1 ms (transducer); the filter adds under 0.5 ms.
    assert metrics["flight_lag_filtered_s"] - metrics["flight_lag_raw_s"] < 0.0005
    assert metrics["flight_lag_moving_average_s"] > 0.006


def test_spike_at_rest_rejected_and_estimate_unmoved():
    f = ChannelFilter(RAM)
    for k in range(100):
        f.step(k * DT, 0.3)
    out = f.step(100 * DT, 0.35)  # a 50 mm spike
    assert out.outcome == REJECTED
    assert out.position_m == pytest.approx(0.3, abs=1e-4)
    assert not out.lost


def test_real_jump_reacquired_after_consistent_readings():
    f = ChannelFilter(RAM)
    for k in range(100):
        f.step(k * DT, 0.3)
    # 40 mm in one sample: beyond the gate at rest, within the speed limit's reach.
    outcomes = [f.step((100 + k) * DT, 0.34).outcome for k in range(RAM.reacquire_samples)]
    assert outcomes[0] == REJECTED
    # Followed within reacquire_samples: re-acquired, or accepted once the gate widened.
    assert outcomes[-1] in (REACQUIRED, ACCEPTED, MANEUVER)
    assert f.p == pytest.approx(0.34, abs=2e-3)
    out = f.step((100 + RAM.reacquire_samples) * DT, 0.34)
    assert out.outcome != REJECTED and out.position_m == pytest.approx(0.34, abs=2e-3)


def test_constant_offset_burst_not_reacquired():
    """The plant's fault model: bursts of consecutive samples offset by the same 2 V (222 mm
    on the ram).  Consistent among themselves, but no ram gets there in a sample."""
    f = ChannelFilter(RAM)
    for k in range(100):
        f.step(k * DT, 0.3)
    offset_m = 2.0 / 9.0
    k = 100
    for burst in (3, 8):  # the plant's default burst, and one longer than re-acquisition
        outs = [f.step((k + i) * DT, 0.3 + offset_m) for i in range(burst)]
        k += burst
        assert all(o.outcome == REJECTED for o in outs)
        after = [f.step((k + i) * DT, 0.3) for i in range(RAM.reacquire_samples)]
        k += RAM.reacquire_samples
        assert after[0].outcome == ACCEPTED if burst < RAM.confirm_after_rejects else True
        assert any(o.outcome in (ACCEPTED, REACQUIRED) for o in after)
        assert all(abs(o.position_m - 0.3) < 1e-3 for o in outs + after)
        assert not any(o.lost for o in outs + after)


def test_lost_after_max_coast_and_recovers():
    f = ChannelFilter(RAM)
    for k in range(50):
        f.step(k * DT, 0.3)
    rng = np.random.default_rng(0)
    k = 50
    lost_seen = False
    while (k - 50) * DT <= RAM.max_coast_s + 3 * DT:
        out = f.step(k * DT, 0.3 + rng.choice([-1, 1]) * rng.uniform(0.1, 0.3))
        lost_seen |= out.lost
        k += 1
    assert lost_seen and f.lost
    outs = [f.step((k + i) * DT, 0.3) for i in range(RAM.reacquire_samples)]
    assert outs[-1].outcome == REACQUIRED and not outs[-1].lost


def test_coast_when_reading_unusable_then_lost():
    f = ChannelFilter(RAM)
    for k in range(50):
        f.step(k * DT, 0.3)
    out = f.coast(50 * DT)
    assert out.position_m == pytest.approx(0.3, abs=1e-4) and not out.lost
    k = 51
    while not out.lost:
        out = f.coast(k * DT)
        k += 1
    assert (k - 50) * DT > RAM.max_coast_s


def test_gap_restarts_instead_of_predicting():
    f = ChannelFilter(RAM)
    f.step(0.0, 0.3)
    f.step(DT, 0.3)
    out = f.step(DT + 2 * RAM.max_gap_s, 0.5)
    assert out.outcome == RESTARTED and out.position_m == 0.5


def test_moving_average_is_causal_mean():
    assert list(moving_average([1.0, 2.0, 3.0, 4.0], 2)) == [1.0, 1.5, 2.5, 3.5]


def test_phase_masks_cover_the_burst():
    data = synthetic_blow(250.0, seed=1)
    masks = phase_masks(data)
    assert masks["burst"].sum() > 20 and masks["flight"].sum() > 10


@pytest.mark.parametrize("kw", [
    dict(measurement_noise_m=0.0), dict(measurement_noise_m=math.nan),
    dict(jerk_density_m2ps5=-1.0), dict(max_speed_mps=math.inf), dict(gate_sigma=0.0),
    dict(rebound_fraction=-0.1), dict(max_inflation=0.5), dict(reacquire_samples=1),
    dict(reacquire_samples=2.5), dict(max_coast_s=0.0),
    dict(coast_accel_decay=1.5), dict(hard_stops_m=(0.1, 0.0)), dict(stop_zones_m=((0.2, 0.1),)),
])
def test_bad_config_refused(kw):
    args = dict(measurement_noise_m=0.001, jerk_density_m2ps5=1e4, max_speed_mps=12.0,
                max_accel_mps2=150.0)
    args.update(kw)
    with pytest.raises(FilterConfigError):
        FilterConfig(**args)


SERVO = config_from_params(default_params()).servo_filter


def _servo_moving(f, until_k, speed_mps=0.7, start_m=-0.03):
    for k in range(until_k):
        f.step(k * DT, start_m + speed_mps * k * DT)
    return start_m + speed_mps * (until_k - 1) * DT


def test_servo_spike_against_motion_mid_stroke_is_not_a_stop():
    """The servo can only stop dead at its stroke ends: a reading behind it mid-stroke is a
    spike (the ram, on a workpiece of any height, would take it as a stop)."""
    f = ChannelFilter(SERVO)
    last = _servo_moving(f, 10)  # -30 mm -> about -4.8 mm at 0.7 m/s
    out = f.step(10 * DT, last - 0.004)  # 4 mm behind the predicted 2.8 mm step
    assert out.outcome == REJECTED
    assert out.position_m == pytest.approx(last + 0.7 * DT, abs=3e-4)


def test_servo_stop_at_stroke_end_is_followed():
    f = ChannelFilter(SERVO)
    k = 0
    while -0.03 + 0.7 * k * DT < 0.03:
        f.step(k * DT, -0.03 + 0.7 * k * DT)
        k += 1
    outs = [f.step((k + i) * DT, 0.03) for i in range(3)]
    assert outs[-1].position_m == pytest.approx(0.03, abs=2e-4)
    assert abs(outs[-1].velocity_mps) < 0.1


def test_prediction_never_passes_the_end_stops_nor_the_speed_limit():
    f = ChannelFilter(SERVO)
    _servo_moving(f, 20, speed_mps=0.7)  # reaches the +30 mm end at k ~ 21
    k = 20
    for _ in range(10):  # no usable readings: the prediction coasts into the end stop
        out = f.coast(k * DT)
        k += 1
    high = SERVO.hard_stops_m[1]
    assert out.position_m <= high
    assert abs(out.velocity_mps) <= SERVO.max_speed_mps


def test_coast_decays_the_servo_acceleration():
    assert SERVO.coast_accel_decay == 0.5 and RAM.coast_accel_decay == 1.0
    f = ChannelFilter(SERVO)
    _servo_moving(f, 20)
    f.a = 200.0
    f.coast(20 * DT)
    assert f.a == pytest.approx(100.0)

