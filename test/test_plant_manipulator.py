"""The manipulator's kinematics: limits respected along every move, bad moves refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hammer_plant.manipulator import Manipulator, ManipulatorLimits, MoveRefused


def _sampled(m: Manipulator, t0: float, t1: float, dt: float = 1e-3):
    times = np.arange(t0, t1, dt)
    states = [m.state(t) for t in times]
    x = np.array([s.travel_m for s in states])
    r = np.array([s.rotation_rad for s in states])
    return times, x, r, states


@pytest.mark.parametrize("points", [
    [(1.2, 0.3, 0.0)],
    [(1.1, 0.1, math.pi / 2), (2.8, 0.6, 0.0)],
    [(0.1, 0.001, 0.0)],
])
def test_moves_stay_within_speed_and_acceleration_and_arrive_on_time(points):
    lim = ManipulatorLimits()
    m = Manipulator(lim, travel_m=0.0)
    m.command(0.0, points)
    end = points[-1][0]
    dt = 1e-3
    t, x, r, states = _sampled(m, 0.0, end + 0.2, dt)
    # Finite differences of the sampled positions, not the model's own speed output.
    vx, vr = np.diff(x) / dt, np.diff(r) / dt
    assert np.max(np.abs(vx)) <= lim.travel.max_speed * 1.001
    assert np.max(np.abs(vr)) <= lim.rotation.max_speed * 1.001
    ax, ar = np.diff(vx) / dt, np.diff(vr) / dt
    assert np.max(np.abs(ax)) <= lim.travel.max_acceleration * 1.02
    assert np.max(np.abs(ar)) <= lim.rotation.max_acceleration * 1.02
    for tp, xp, rp in points:
        s = m.state(tp)
        assert s.travel_m == pytest.approx(xp, abs=1e-9) and s.rotation_rad == pytest.approx(rp, abs=1e-9)
    assert states[-1].ready
    assert not any(s.ready for s in states[5:int(points[0][0] / dt) - 5])  # moving: not ready


@pytest.mark.parametrize("points, reason", [
    ([(0.5, 0.3, 0.0)], "needs"),                       # faster than the limits allow
    ([(1.0, 5.0, 0.0)], "outside"),                     # beyond the stroke
    ([(1.0, math.nan, 0.0)], "not finite"),
    ([(math.inf, 0.1, 0.0)], "not finite"),
    ([(1.0, 0.1, 0.0), (1.0, 0.2, 0.0)], "not after"),  # non-monotonic time
    ([(0.0, 0.0, 0.0)], "not after"),
])
def test_bad_moves_are_refused_with_the_reason_and_nothing_moves(points, reason):
    m = Manipulator(travel_m=0.1)
    with pytest.raises(MoveRefused, match=reason):
        m.command(0.0, points)
    assert m.moves_refused == 1
    s = m.state(5.0)
    assert s.travel_m == 0.1 and s.ready


def test_a_new_move_is_refused_while_one_is_under_way():
    m = Manipulator()
    m.command(0.0, [(1.2, 0.3, 0.0)])
    with pytest.raises(MoveRefused, match="under way"):
        m.command(0.5, [(1.0, 0.0, 0.0)])
    m.command(1.3, [(1.2, 0.0, 0.0)])  # at rest again: taken


def test_nothing_moves_without_a_command_and_drift_is_an_unasked_move():
    m = Manipulator(travel_m=0.2)
    assert m.state(100.0).travel_m == 0.2 and m.state(100.0).ready
    m.inject_drift(1.0, 0.05)
    s = m.state(2.0)
    assert s.travel_m == pytest.approx(0.25) and not s.still


def test_the_tongs_comply_vertically_with_a_small_force():
    m = Manipulator()
    m.set_lift(0.01)
    assert m.state(0.0).lift_m == 0.01
    assert m.compliance_force_n() < 0.01 * 3e6  # far below the die's yield force
