"""Fuzzy core: membership shapes, the rule table as transcribed, inference, compiled surface."""
import math

import numpy as np
import pytest

from hammer_control.controller.fuzzy import (CompiledSurface, FuzzyGainTuner, default_surface,
                                  exact_inference, memberships, smf, zmf)
from hammer_control.controller.fuzzy_rules import LABELS, RULES, _parse, consequent

CENTRES = np.arange(-3.0, 4.0)
# Centroid of the spline z-set on [a, a+1] within the universe: a + 7/24 (integral of
# u*zmf(u) over [0, 1] is 7/48, the area is 1/2). NB's centroid is therefore -3 + 7/24.
END_CENTROID = 3.0 - 7.0 / 24.0
SCALE = (0.1, 0.1, 1.0)
SURFACE_TOL = (0.005, 0.005, 0.08)   # stated tolerance: delta_kp, delta_ki, delta_kd


@pytest.fixture(scope="module")
def surface():
    return default_surface()


def label_centroid(label_index):
    c = label_index - 3
    return END_CENTROID * np.sign(c) if abs(c) == 3 else float(c)


def test_memberships_one_hot_at_centres_and_shapes():
    for i, c in enumerate(CENTRES):
        np.testing.assert_allclose(memberships(c), np.eye(7)[i], atol=1e-12)
    # z-shape: 1 at -3, 0.5 at the midpoint, 0 at -2; s-shape mirrors it.
    assert zmf(-3.0, -3, -2) == 1.0 and zmf(-2.5, -3, -2) == pytest.approx(0.5)
    assert zmf(-2.0, -3, -2) == 0.0 and zmf(-2.75, -3, -2) == pytest.approx(1 - 2 * 0.25 ** 2)
    assert smf(2.25, 2, 3) == pytest.approx(2 * 0.25 ** 2)
    # triangles halfway between centres
    np.testing.assert_allclose(memberships(0.5)[3:5], [0.5, 0.5])
    # outside the universe the inputs saturate
    np.testing.assert_allclose(memberships(7.0), memberships(3.0))


def test_table_transcription_matches_the_paper_cells():
    # A sample of cells read off the paper's Table 2 (e row, ec column).
    cells = {("NB", "NB"): "PB/NB/PS", ("NB", "PB"): "Z/Z/PS", ("NM", "PB"): "NS/Z/Z",
             ("Z", "Z"): "Z/Z/NS", ("PS", "NS"): "Z/Z/Z", ("PM", "NB"): "PS/Z/PB",
             ("PB", "PB"): "NB/PB/PB", ("NS", "PM"): "NS/PS/NS", ("PB", "NS"): "NM/PS/PM"}
    for (e, ec), text in cells.items():
        got = "/".join(consequent(name, e, ec) for name in ("delta_kp", "delta_ki", "delta_kd"))
        assert got == text, (e, ec)


def test_table_parser_refuses_bad_tables():
    good = ["Z/Z/Z " * 7] * 7
    _parse(good)
    with pytest.raises(ValueError, match="7 rows"):
        _parse(good[:6])
    with pytest.raises(ValueError, match="cells"):
        _parse(["Z/Z/Z " * 6] + good[1:])
    with pytest.raises(ValueError, match="unknown label"):
        _parse(["XX/Z/Z " + "Z/Z/Z " * 6] + good[1:])
    with pytest.raises(ValueError, match="three labels"):
        _parse(["Z/Z " + "Z/Z/Z " * 6] + good[1:])


def test_inference_at_set_centres_gives_the_consequent_centroid():
    # At two centres only one rule fires fully; the output is its set's centroid.
    for i, e in enumerate(CENTRES):
        for j, ec in enumerate(CENTRES):
            out = exact_inference(e, ec)
            for k in range(3):
                expected = label_centroid(RULES[k][i][j]) * SCALE[k]
                assert out[k] == pytest.approx(expected, abs=1e-5), (LABELS[i], LABELS[j], k)


def test_table_monotonicity_and_quadrant_signs():
    kp = np.array(RULES[0]) - 3
    ki = np.array(RULES[1]) - 3
    kd = np.array(RULES[2]) - 3
    # delta_kp never rises with e or ec, delta_ki never falls (rows e, columns ec).
    assert (np.diff(kp, axis=0) <= 0).all() and (np.diff(kp, axis=1) <= 0).all()
    assert (np.diff(ki, axis=0) >= 0).all() and (np.diff(ki, axis=1) >= 0).all()
    # Quadrants: e, ec both <= 0 -> raise kp, lower ki; both >= 0 -> the opposite.
    assert (kp[:4, :4] >= 0).all() and (kp[3:, 3:] <= 0).all()
    assert (ki[:4, :4] <= 0).all() and (ki[3:, 3:] >= 0).all()
    # The row e = PS leaves kd alone.
    assert (kd[4] == 0).all()


def test_surface_inherits_the_table_properties(surface):
    t = surface.table
    # Monotone up to the interpolation tolerance (centroid blending between sets).
    assert np.diff(t[:, :, 0], axis=0).max() <= SURFACE_TOL[0]
    assert np.diff(t[:, :, 0], axis=1).max() <= SURFACE_TOL[0]
    assert np.diff(t[:, :, 1], axis=0).min() >= -SURFACE_TOL[1]
    assert np.diff(t[:, :, 1], axis=1).min() >= -SURFACE_TOL[1]
    # At e = PS centre every ec fires only rules whose kd consequent is Z.
    ec = np.linspace(-3, 3, 41)
    np.testing.assert_allclose(exact_inference(np.ones_like(ec), ec)[:, 2], 0.0, atol=1e-9)
    # Output ranges: the end-set centroids bound everything.
    assert np.abs(t[:, :, :2]).max() <= 0.1 * END_CENTROID + 1e-5
    assert np.abs(t[:, :, 2]).max() <= END_CENTROID + 1e-5


def test_compiled_surface_matches_exact_inference_at_random_points(surface):
    rng = np.random.default_rng(20200912)
    pts = rng.uniform(-3.0, 3.0, size=(1500, 2))
    # Also the worst places for bilinear interpolation: cell midpoints near the edges.
    mid = (surface.axis[:-1] + surface.axis[1:]) / 2
    edge = mid[np.abs(mid) > 2.7]
    ee, cc = np.meshgrid(edge, rng.uniform(-3, 3, 20))
    pts = np.vstack([pts, np.column_stack([ee.ravel(), cc.ravel()]),
                     np.column_stack([cc.ravel(), ee.ravel()])])
    exact = exact_inference(pts[:, 0], pts[:, 1])
    approx = np.array([surface.evaluate(a, b) for a, b in pts])
    err = np.abs(exact - approx).max(axis=0)
    for k in range(3):
        assert err[k] <= SURFACE_TOL[k], (k, err)


def test_exact_inference_quadrature_is_converged():
    # The reference centroid on 1201 points vs an analytic value at a blended point:
    # at (e, ec) = (-3, -2.5) rules (NB,NB) and (NB,NM) fire with 0.5 each; both say
    # kp = PB, so the output is the centroid of the s-set clipped at 0.5: on u in [0, 1]
    # area = 1/12 + 1/4 = 1/3, moment = 1/32 + 3/16 = 7/32, centroid u = 21/32.
    assert exact_inference(-3.0, -2.5)[0] == pytest.approx(0.1 * (2.0 + 21.0 / 32.0), abs=1e-5)


def test_surface_saturates_outside_the_universe_and_rejects_bad_axis(surface):
    assert surface.evaluate(10.0, -10.0) == surface.evaluate(3.0, -3.0)
    assert surface.evaluate(-1e9, 1e9) == surface.evaluate(-3.0, 3.0)
    with pytest.raises(ValueError):
        CompiledSurface(axis=(np.array([-3.0, 0.0, 2.0]), 1.0))
    with pytest.raises(ValueError):
        CompiledSurface(axis=(np.array([-3.0, 1.0, 0.0, 3.0]), 1.0))


def test_tuner_quantises_and_scales(surface):
    tuner = FuzzyGainTuner(100.0, 10.0, 100.0, 200.0, 1.0, surface=surface)
    # e = 0.01 m -> 1 (PS), ec = -0.1 m/s -> -1 (NS): cell PS/NS = Z/Z/Z
    np.testing.assert_allclose(tuner.increments(0.01, -0.1), (0.0, 0.0, 0.0), atol=1e-9)
    # e = -0.03 m -> NB, ec = 0 -> Z: PM/NM/NB -> +0.2*100, -0.2*200, -END*1
    np.testing.assert_allclose(tuner.increments(-0.03, 0.0),
                               (20.0, -40.0, -END_CENTROID), atol=1e-3)
    for bad in (math.nan, math.inf, -1.0):
        with pytest.raises(ValueError):
            FuzzyGainTuner(bad, 10.0, 1.0, 1.0, 1.0, surface=surface)


def test_exact_inference_on_two_threads_at_once_gives_each_its_own_answer():
    """The centroid keeps its work arrays between calls: one per thread, so two callers at
    once (a campaign's threads) never see each other's aggregates."""
    import threading

    rng = np.random.default_rng(7)
    inputs = [rng.uniform(-3.5, 3.5, (2, 400)) for _ in range(2)]
    alone = [exact_inference(e, ec) for e, ec in inputs]
    together: list = [None, None]

    def run(k: int) -> None:
        for _ in range(20):
            together[k] = exact_inference(*inputs[k])
            if not np.array_equal(together[k], alone[k]):
                return

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert all(np.array_equal(together[k], alone[k]) for k in range(2))
    assert not np.array_equal(alone[0], alone[1])
