"""Handle and keyboard shaping: nothing before the operator acts or before a fresh state, the
first setpoint where the ram is, deadman, joy timeout, limits, rate limit, blow edge, bad input."""
import math

import pytest

from hammer_sensors.keyboard import KeyParser
from hammer_sensors.teleop_core import (ENGAGED, JOY_TIMEOUT, NO_DEADMAN, WAITING_FOR_KEY,
                                        WAITING_FOR_STATE, JoyMapper, JoyRefused, KeyboardMapper,
                                        TeleopConfig, TeleopConfigError, TeleopTick)

CFG = TeleopConfig(axis_index=1, axis_scale=0.4, axis_center_m=0.5, min_setpoint_m=0.05,
                   max_setpoint_m=0.95, max_rate_mps=0.5, deadman_button=4, blow_button=0,
                   joy_timeout_s=0.5, state_timeout_s=0.5)
TICK = 0.02


def joy(axis=0.0, deadman=1, blow=0):
    buttons = [0] * 6
    buttons[4], buttons[0] = deadman, blow
    return [0.0, axis, 0.0], buttons


def drive(mapper, t0, duration_s, axis=0.0, deadman=1, blow=0, ram_m=None):
    """Joy samples (and, unless ``ram_m`` is None, a measured position) and ticks every TICK;
    returns the published setpoints (None = silent)."""
    out = []
    t = t0
    while t < t0 + duration_s - 1e-9:
        if ram_m is not None:
            mapper.shaper.measured(t, ram_m)
        mapper.on_joy(t, *joy(axis, deadman, blow))
        out.append(mapper.tick(t).setpoint_m)
        t += TICK
    return out, t


def test_no_setpoint_without_deadman():
    m = JoyMapper(CFG)
    out, _ = drive(m, 0.0, 1.0, axis=1.0, deadman=0, ram_m=1.0)
    assert out == [None] * len(out)
    assert m.tick(1.0).state == NO_DEADMAN


def test_letting_go_asks_once_to_stop_where_the_ram_is():
    m = JoyMapper(CFG)
    out, t = drive(m, 0.0, 0.5, axis=1.0, ram_m=0.5)
    assert out[-1] is not None
    m.on_joy(t, *joy(1.0, deadman=0))
    ticks = [m.tick(t + k * TICK) for k in range(5)]
    assert [x.stop for x in ticks] == [True, False, False, False, False]
    assert all(x.setpoint_m is None and x.state == NO_DEADMAN for x in ticks)
    # Never engaged, nothing to stop.
    idle = JoyMapper(CFG)
    drive(idle, 0.0, 0.5, axis=1.0, deadman=0, ram_m=0.5)
    assert not idle.tick(0.5).stop


def test_deadman_without_a_fresh_state_sends_nothing_and_waits():
    m = JoyMapper(CFG)
    out, t = drive(m, 0.0, 1.0, axis=1.0)  # deadman held, no state ever
    assert out == [None] * len(out)
    assert m.tick(t).state == WAITING_FOR_STATE
    m.shaper.measured(t, 0.7)
    stale_t = t + CFG.state_timeout_s + 0.1  # that state is too old by now
    m.on_joy(stale_t, *joy(1.0))
    assert m.tick(stale_t) == TeleopTick(None, WAITING_FOR_STATE)
    m.shaper.measured(stale_t, 0.7)  # fresh: engages where the ram is
    first = m.tick(stale_t)
    assert first.state == ENGAGED and first.setpoint_m == 0.7


@pytest.mark.parametrize("measured_m, first_m", [
    (0.97, 0.97),      # above max_setpoint_m 0.95: starts there, no jump to 0.95
    (1.0001, 1.0),     # noise above the top stop: clamped into the contract's range only
    (0.02, 0.02),      # below min_setpoint_m 0.05
    (-0.0003, 0.0),
    (0.4, 0.4),
])
def test_first_setpoint_is_the_measured_position(measured_m, first_m):
    m = JoyMapper(CFG)
    m.shaper.measured(0.0, measured_m)
    m.on_joy(0.0, *joy(1.0))
    assert m.tick(0.0).setpoint_m == first_m
    k = KeyboardMapper(CFG)
    k.shaper.measured(0.0, measured_m)
    k.on_key(0.0, "down")
    assert k.tick(0.0).setpoint_m == first_m


def test_ram_above_the_range_moves_only_when_asked():
    # Velocity mode, lever centred: the setpoint stays where the ram is, above max_setpoint_m.
    cfg = TeleopConfig(axis_mode="velocity", axis_scale=0.2, max_rate_mps=1.0)
    m = JoyMapper(cfg)
    out, t = drive(m, 0.0, 1.0, axis=0.0, ram_m=0.97)
    assert out == [0.97] * len(out)
    out, t = drive(m, t, 1.0, axis=1.0)  # up: cannot go further above the range
    assert out == [0.97] * len(out)
    out, _ = drive(m, t, 0.1, axis=-1.0)  # down: at the lever's speed, 0.2 m/s
    steps = [a - b for a, b in zip(out, out[1:])]
    assert out[0] <= 0.97 and all(0.0 < s <= 0.2 * TICK + 1e-12 for s in steps)
    # Position mode: the lever gives the target inside the range; the setpoint goes there
    # rate limited from where the ram is.
    m = JoyMapper(CFG)
    out, _ = drive(m, 0.0, 1.0, axis=1.0, ram_m=0.97)  # target 0.9 m
    assert out[0] == 0.97 and out[-1] == pytest.approx(0.9)
    assert all(0.0 <= a - b <= CFG.max_rate_mps * TICK + 1e-12 for a, b in zip(out, out[1:]))


def test_deadman_engages_from_measured_position_and_rate_limits():
    m = JoyMapper(CFG)
    m.shaper.measured(0.0, 0.30)
    out, _ = drive(m, 0.0, 2.0, axis=1.0)  # full deflection: target 0.9 m
    assert out[0] == pytest.approx(0.30)  # bumpless start where the ram is
    steps = [b - a for a, b in zip(out, out[1:])]
    assert max(steps) <= CFG.max_rate_mps * TICK + 1e-12
    assert out[-1] == pytest.approx(0.9)


def test_limits_clip_the_setpoint():
    cfg = TeleopConfig(axis_scale=1.0, max_rate_mps=100.0)
    m = JoyMapper(cfg)
    up, t = drive(m, 0.0, 0.2, axis=1.0, ram_m=0.5)
    down, _ = drive(m, t, 0.2, axis=-1.0)
    assert max(up) == cfg.max_setpoint_m and min(down) == cfg.min_setpoint_m


def test_joy_silence_stops_and_holds_then_restarts_where_the_ram_is():
    m = JoyMapper(CFG)
    m.shaper.measured(0.0, 0.5)
    out, t = drive(m, 0.0, 0.5, axis=0.5)
    assert out[-1] is not None
    # The driver goes silent: setpoints continue only until the timeout, then nothing.
    ticks = [m.tick(t + k * TICK) for k in range(1, 40)]
    published = [x.setpoint_m for x in ticks if x.setpoint_m is not None]
    assert len(published) <= CFG.joy_timeout_s / TICK + 1
    assert ticks[-1].setpoint_m is None and ticks[-1].state == JOY_TIMEOUT
    assert sum(x.stop for x in ticks) == 1  # one "hold where the ram is" as it went silent
    # Back again: not from the last setpoint nor a default, but from a fresh measurement.
    m.on_joy(t + 1.0, *joy(1.0))
    assert m.tick(t + 1.0).state == WAITING_FOR_STATE
    m.shaper.measured(t + 1.0, 0.61)
    assert m.tick(t + 1.0).setpoint_m == 0.61


def test_repeating_stale_message_does_not_keep_publishing():
    """A driver that repeats its last message with an old receipt time is silence."""
    m = JoyMapper(CFG)
    m.shaper.measured(0.0, 0.5)
    m.on_joy(0.0, *joy(0.5))
    assert m.tick(0.1).setpoint_m is not None
    assert m.tick(0.6).setpoint_m is None


def test_blow_request_on_press_edge_only_with_deadman():
    m = JoyMapper(CFG)
    assert not m.on_joy(0.00, *joy(blow=0))
    assert m.on_joy(0.02, *joy(blow=1))  # press
    assert not m.on_joy(0.04, *joy(blow=1))  # held: no repeat
    assert not m.on_joy(0.06, *joy(blow=0))
    assert m.on_joy(0.08, *joy(blow=1))  # second press
    assert not m.on_joy(0.10, *joy(blow=0, deadman=0))
    assert not m.on_joy(0.12, *joy(blow=1, deadman=0))  # no deadman: refused
    assert m.blow_requests == 2


def test_button_held_through_silence_is_not_a_press():
    m = JoyMapper(CFG)
    m.on_joy(0.0, *joy(blow=0))
    m.on_joy(0.02, *joy(blow=1))
    assert not m.on_joy(2.0, *joy(blow=1))  # after a gap the held button must be released first
    assert not m.on_joy(2.02, *joy(blow=0))
    assert m.on_joy(2.04, *joy(blow=1))


def test_very_first_sample_with_button_down_is_not_a_press():
    m = JoyMapper(CFG)
    assert not m.on_joy(0.0, *joy(blow=1))


def test_velocity_mode_integrates_with_deadband():
    cfg = TeleopConfig(axis_mode="velocity", axis_scale=0.2, axis_deadband=0.1, max_rate_mps=1.0)
    m = JoyMapper(cfg)
    m.shaper.measured(0.0, 0.4)
    out, t = drive(m, 0.0, 1.0, axis=0.05)  # inside the deadband: holds
    assert out[-1] == pytest.approx(0.4)
    out, _ = drive(m, t, 1.0, axis=1.0)  # 0.2 m/s for 1 s
    assert out[-1] == pytest.approx(0.6, abs=0.01)


@pytest.mark.parametrize("axes, buttons, counter", [
    ([0.0], [0] * 6, "refused_axes_count"),
    ([0.0, 0.0], [0, 0], "refused_buttons_count"),
    ([0.0, 1.5], [0] * 6, "refused_axis_range"),
    ([0.0, math.nan], [0] * 6, "refused_axis_range"),
    ([0.0, -math.inf], [0] * 6, "refused_axis_range"),
    ([0.0, 0.0], [2, 0, 0, 0, 1, 0], "refused_button_value"),
])
def test_bad_joy_refused_and_state_unchanged(axes, buttons, counter):
    m = JoyMapper(CFG)
    m.on_joy(0.0, *joy(0.0))
    with pytest.raises(JoyRefused) as err:
        m.on_joy(0.02, axes, buttons)
    assert err.value.counter == counter
    # A refused sample is not a sign of life: the timeout still runs from the last good one.
    assert m.tick(0.6).setpoint_m is None


@pytest.mark.parametrize("kw", [
    dict(axis_index=-1), dict(axis_scale=0.0), dict(max_rate_mps=0.0),
    dict(min_setpoint_m=0.9, max_setpoint_m=0.1), dict(axis_mode="turbo"),
    dict(joy_timeout_s=math.nan), dict(deadman_button=0, blow_button=0),
    dict(axis_deadband=1.0), dict(axis_index=True), dict(max_setpoint_m=1.2),
    dict(min_setpoint_m=-0.1), dict(axis_center_m=1.5), dict(state_timeout_s=0.0),
])
def test_bad_config_refused(kw):
    with pytest.raises(TeleopConfigError):
        TeleopConfig(**kw)


def test_keyboard_sends_nothing_before_a_key_even_with_a_fresh_state():
    k = KeyboardMapper(CFG)
    for i in range(50):
        k.shaper.measured(i * TICK, 1.0)  # resting at the top stop
        assert k.tick(i * TICK) == TeleopTick(None, WAITING_FOR_KEY)
    assert k.on_key(1.0, "space") and k.tick(1.0).setpoint_m is None  # a blow does not engage


def test_keyboard_key_without_a_fresh_state_is_dropped():
    k = KeyboardMapper(CFG)
    k.on_key(0.0, "up")
    assert k.tick(0.0).state == WAITING_FOR_STATE and k.target_m is None
    k.shaper.measured(0.1, 0.6)  # the state comes: still nothing until the next key
    assert k.tick(0.1) == TeleopTick(None, WAITING_FOR_KEY)
    k.on_key(0.2, "up")
    assert k.tick(0.2).setpoint_m == 0.6 and k.target_m == pytest.approx(0.62)


def test_keyboard_mapper_steps_and_rate_limits():
    cfg = TeleopConfig(key_step_m=0.05, max_rate_mps=0.5)
    k = KeyboardMapper(cfg)
    k.shaper.measured(0.0, 0.4)
    k.on_key(0.0, "up")
    assert k.tick(0.0).setpoint_m == 0.4  # engaged where the ram is
    k.on_key(0.0, "up")
    assert k.target_m == pytest.approx(0.5)
    assert k.tick(0.1).setpoint_m == pytest.approx(0.45)  # 0.5 m/s for 0.1 s
    assert k.tick(0.3).setpoint_m == pytest.approx(0.5)
    k.on_key(0.3, "down")
    assert k.tick(1.0).setpoint_m == pytest.approx(0.45)  # engaged: no fresh state needed
    assert k.on_key(1.0, "space") and k.blow_requests == 1
    for _ in range(100):
        k.on_key(1.0, "up")
    assert k.target_m == cfg.max_setpoint_m


@pytest.mark.parametrize("measured_m, key, target_m", [
    (0.97, "up", 0.97),    # above the range: up does not pull it down to 0.95
    (0.97, "down", 0.95),  # down steps from where it is, clipped to the range
    (1.0001, "down", 0.98),  # from the clamped 1.0, one 2 cm step
    (0.02, "down", 0.02),
    (0.02, "up", 0.04),
])
def test_keyboard_outside_the_range_moves_only_the_way_the_key_says(measured_m, key, target_m):
    k = KeyboardMapper(CFG)
    k.shaper.measured(0.0, measured_m)
    k.on_key(0.0, key)
    assert k.target_m == pytest.approx(target_m)
    first = k.tick(0.0).setpoint_m
    later = k.tick(1.0).setpoint_m
    assert first == min(1.0, measured_m) and later == pytest.approx(target_m)


def test_non_finite_measurement_is_not_a_state():
    k = KeyboardMapper(CFG)
    k.shaper.measured(0.0, math.nan)
    k.shaper.measured(0.0, math.inf)
    k.on_key(0.0, "up")
    assert k.tick(0.0).state == WAITING_FOR_STATE


def test_key_parser_handles_arrows_split_reads_and_junk():
    p = KeyParser()
    assert p.feed(b"\x1b[A\x1b[B ") == ["up", "down", "space"]
    assert p.feed(b"\x1b") == []
    assert p.feed(b"[") == []
    assert p.feed(b"Axq") == ["up", "q"]
    assert p.feed(b"\x1bOB") == ["down"]  # application cursor mode
    assert p.feed(b"\x1b[Z\x03") == ["q"]  # unknown sequence dropped, ^C quits
