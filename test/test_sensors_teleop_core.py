"""Handle and keyboard shaping: deadman, joy timeout, limits, rate limit, blow edge, bad input."""
import math

import pytest

from hammer_sensors.keyboard import KeyParser
from hammer_sensors.teleop_core import (JoyMapper, JoyRefused, KeyboardMapper, TeleopConfig,
                                        TeleopConfigError)

CFG = TeleopConfig(axis_index=1, axis_scale=0.4, axis_center_m=0.5, min_setpoint_m=0.05,
                   max_setpoint_m=0.95, max_rate_mps=0.5, deadman_button=4, blow_button=0,
                   joy_timeout_s=0.5, initial_setpoint_m=0.5)
TICK = 0.02


def joy(axis=0.0, deadman=1, blow=0):
    buttons = [0] * 6
    buttons[4], buttons[0] = deadman, blow
    return [0.0, axis, 0.0], buttons


def drive(mapper, t0, duration_s, axis=0.0, deadman=1, blow=0):
    """Joy samples and ticks every TICK; returns the published setpoints (None = silent)."""
    out = []
    t = t0
    while t < t0 + duration_s - 1e-9:
        mapper.on_joy(t, *joy(axis, deadman, blow))
        out.append(mapper.tick(t).setpoint_m)
        t += TICK
    return out, t


def test_no_setpoint_without_deadman():
    m = JoyMapper(CFG)
    out, _ = drive(m, 0.0, 1.0, axis=1.0, deadman=0)
    assert out == [None] * len(out)
    assert m.tick(1.0).state == "no_deadman"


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
    up, t = drive(m, 0.0, 0.2, axis=1.0)
    down, _ = drive(m, t, 0.2, axis=-1.0)
    assert max(up) == cfg.max_setpoint_m and min(down) == cfg.min_setpoint_m


def test_joy_silence_stops_and_holds_then_restarts_bumpless():
    m = JoyMapper(CFG)
    out, t = drive(m, 0.0, 0.5, axis=0.5)
    assert out[-1] is not None
    held = out[-1]
    # The driver goes silent: setpoints continue only until the timeout, then nothing.
    ticks = [m.tick(t + k * TICK) for k in range(1, 40)]
    published = [x.setpoint_m for x in ticks if x.setpoint_m is not None]
    assert len(published) <= CFG.joy_timeout_s / TICK + 1
    assert ticks[-1].setpoint_m is None and ticks[-1].state == "joy_timeout"
    # Back again: starts from the last setpoint (no measured state), not a jump.
    resumed = m
    resumed.on_joy(t + 1.0, *joy(1.0))
    first = resumed.tick(t + 1.0).setpoint_m
    assert first == pytest.approx(held, abs=CFG.max_rate_mps * 0.5 + 1e-9)


def test_repeating_stale_message_does_not_keep_publishing():
    """A driver that repeats its last message with an old receipt time is silence."""
    m = JoyMapper(CFG)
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
    dict(axis_deadband=1.0), dict(axis_index=True),
])
def test_bad_config_refused(kw):
    with pytest.raises(TeleopConfigError):
        TeleopConfig(**kw)


def test_keyboard_mapper_steps_and_rate_limits():
    cfg = TeleopConfig(key_step_m=0.05, max_rate_mps=0.5, initial_setpoint_m=0.4)
    k = KeyboardMapper(cfg)
    assert k.tick(0.0) == pytest.approx(0.4)
    k.on_key(0.0, "up")
    k.on_key(0.0, "up")
    assert k.target_m == pytest.approx(0.5)
    assert k.tick(0.1) == pytest.approx(0.45)  # 0.5 m/s for 0.1 s
    assert k.tick(0.3) == pytest.approx(0.5)
    k.on_key(0.3, "down")
    assert k.tick(1.0) == pytest.approx(0.45)
    assert k.on_key(1.0, "space") and k.blow_requests == 1
    for _ in range(100):
        k.on_key(1.0, "up")
    assert k.target_m == cfg.max_setpoint_m


def test_key_parser_handles_arrows_split_reads_and_junk():
    p = KeyParser()
    assert p.feed(b"\x1b[A\x1b[B ") == ["up", "down", "space"]
    assert p.feed(b"\x1b") == []
    assert p.feed(b"[") == []
    assert p.feed(b"Axq") == ["up", "q"]
    assert p.feed(b"\x1bOB") == ["down"]  # application cursor mode
    assert p.feed(b"\x1b[Z\x03") == ["q"]  # unknown sequence dropped, ^C quits
