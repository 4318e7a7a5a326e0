"""LearnedPlanner.plan: finite results on blank and NaN images, top-k selection, the spline baseline."""

import numpy as np
import pytest
from model_cases import ARCH, make_net

from e2eplan.model.planner import LearnedPlanner
from e2eplan.traj import minco

LATENCY_KEYS = {"preprocess", "network", "optimisation", "selection", "total"}


def _check_outcome(out, k_expected):
    assert out.coeffs.shape == (4, 6, 3) and out.durations.shape == (4,)
    assert out.cube_center.shape == (ARCH.n_points, 3) and out.cube_half.shape == (ARCH.n_points,)
    for a in (out.coeffs, out.durations, out.cube_center, out.cube_half):
        assert np.all(np.isfinite(a))
    assert not np.isnan(out.cost)
    assert set(out.latency_ms) == LATENCY_KEYS and all(v >= 0 for v in out.latency_ms.values())
    assert out.latency_ms["total"] >= out.latency_ms["network"]
    assert len(out.candidates) == k_expected and out.primitive in set(out.candidates.tolist())


@pytest.mark.parametrize("image", ["blank", "nan"])
def test_plan_is_finite_on_a_blank_and_a_nan_image(image):
    planner = LearnedPlanner(make_net(), top_k=3)
    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    if image == "nan":
        depth[::2] = np.nan
        depth[:, ::3] = np.inf
    out = planner.plan(depth, np.array([1.0, 0.0, 0.0]), np.zeros(3), np.array([8.0, 0.0, 0.0]))
    _check_outcome(out, 3)
    assert out.ok  # straight, 1.15 m cubes from rest: the optimiser converges
    # the trajectory starts at the origin with the given state and ends at rest at the last cube centre
    np.testing.assert_allclose(out.coeffs[0, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(out.coeffs[0, 1], [1.0, 0.0, 0.0], atol=1e-9)
    T = out.durations[-1]
    p_end = sum(out.coeffs[-1, k] * T**k for k in range(6))
    np.testing.assert_allclose(p_end, out.cube_center[-1], atol=1e-6)
    # the chosen candidate is the cheapest usable one
    assert out.cost == pytest.approx(np.min(out.candidate_cost))


def test_nan_state_is_flagged_or_finite_never_nan():
    planner = LearnedPlanner(make_net(), top_k=2)
    out = planner.plan(np.full((ARCH.height, ARCH.width), np.nan), np.array([np.nan, 0, 0]), np.zeros(3), np.array([np.inf, 0, 0]))
    _check_outcome(out, 2)


def test_spline_baseline_passes_through_the_piece_end_centres():
    planner = LearnedPlanner(make_net(), top_k=3, optimize=False)
    out = planner.plan(np.full((ARCH.height, ARCH.width), 5.0, np.float32), np.array([2.0, 0.0, 0.0]), np.zeros(3), np.array([8.0, 0, 0]))
    _check_outcome(out, 1)
    assert out.ok
    for i in range(3):  # waypoint i is the centre of cube (i+1)·λ − 1
        T = out.durations[i]
        p = sum(out.coeffs[i, k] * T**k for k in range(6))
        np.testing.assert_allclose(p, out.cube_center[(i + 1) * 5 - 1], atol=1e-8)
    e = minco.energy(out.coeffs, out.durations)
    assert out.cost == pytest.approx(e + 10.0 * out.durations.sum())


def test_wrong_image_size_is_refused():
    with pytest.raises(ValueError, match="depth must be"):
        LearnedPlanner(make_net()).plan(np.zeros((10, 10)), np.zeros(3), np.zeros(3), np.zeros(3))
