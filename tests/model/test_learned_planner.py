"""LearnedPlanner.plan: finite results on blank and NaN images, top-k selection, the spline baseline,
input checks (state, depth units, arguments), the arrival corridor and selection through the gate."""

import numpy as np
import pytest

from e2eplan.model.planner import LearnedPlanner
from e2eplan.traj import minco
from tests.model.model_cases import ARCH, make_net

LATENCY_KEYS = {"preprocess", "network", "optimisation", "gate", "selection", "total"}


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


@pytest.mark.parametrize("bad", ["velocity", "acceleration", "goal"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_non_finite_state_is_refused_never_planned_as_at_rest(bad, value):
    planner = LearnedPlanner(make_net(), top_k=2)
    state = {"velocity": np.array([1.0, 0, 0]), "acceleration": np.zeros(3), "goal": np.array([8.0, 0, 0])}
    state[bad] = state[bad].copy()
    state[bad][1] = value
    out = planner.plan(np.full((ARCH.height, ARCH.width), 10.0, np.float32), **state)
    assert not out.ok and out.reason == "invalid_state"
    for a in (out.coeffs, out.durations, out.cube_center, out.cube_half):
        assert np.all(np.isfinite(a))
    assert set(out.latency_ms) == LATENCY_KEYS


def test_millimetre_depth_is_converted_by_its_dtype_and_refused_as_float():
    planner = LearnedPlanner(make_net(), top_k=2)
    rng = np.random.default_rng(0)
    mm = rng.integers(500, 20000, size=(ARCH.height, ARCH.width)).astype(np.uint16)
    state = (np.array([1.0, 0, 0]), np.zeros(3), np.array([8.0, 0, 0]))
    as_mm = planner.plan(mm, *state)
    as_m = planner.plan(mm.astype(np.float32) / 1000.0, *state)
    assert as_mm.primitive == as_m.primitive
    np.testing.assert_allclose(as_mm.cube_center, as_m.cube_center, atol=1e-6)
    with pytest.raises(ValueError, match="metres"):
        planner.plan(mm.astype(np.float32), *state)  # millimetres as float
    for dtype in (np.int32, bool, np.complex64):
        with pytest.raises(ValueError, match="dtype"):
            planner.plan(mm.astype(dtype), *state)
    with pytest.raises(ValueError, match=r"velocity must have shape \(3,\)"):
        planner.plan(mm, np.zeros(2), np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("kwargs", [{"top_k": 2.5}, {"top_k": 0}, {"top_k": True}, {"top_k": "3"},
                                    {"optimize": "no"}, {"optimize": 1}, {"arrival": None}, {"horizon": -1.0}])
def test_bad_arguments_are_refused(kwargs):
    with pytest.raises(ValueError):
        LearnedPlanner(make_net(), **kwargs)


class FakeGate:
    """Marks the candidates in ``safe_rows`` safe (everything else unsafe from t = 0); rows are
    numbered across the checks of one image (a fallback batch continues the numbering)."""

    def __init__(self, safe_rows, blocked_rows=()):
        self.safe_rows, self.images, self.calls, self.seen = set(safe_rows), 0, [], 0
        self.blocked_rows, self.screened = set(blocked_rows), []

    def sample_status(self, p_optical):
        """Points (m, Nλ, 3) of m corridors → BLOCKED at every point of the corridors in ``blocked_rows``."""
        from e2eplan.model.gate import BLOCKED, FREE

        self.screened.append(p_optical.shape[0])
        m = p_optical.shape[0]
        return np.where(np.isin(np.arange(m), sorted(self.blocked_rows))[:, None], BLOCKED, FREE).repeat(p_optical.shape[1], 1)

    def set_image(self, depth):
        self.images += 1
        self.seen = 0

    def check(self, coeffs, durations, R, t, t_from=0.0):
        from types import SimpleNamespace

        k = coeffs.shape[0]
        self.calls.append((coeffs.shape, R.copy(), t.copy()))
        safe = np.array([self.seen + i in self.safe_rows for i in range(k)])
        self.seen += k
        return SimpleNamespace(safe=safe, safe_until=np.where(safe, durations.sum(1), 0.0), unknown=np.zeros(k, bool))


def test_selection_takes_the_cheapest_candidate_that_passed_the_gate():
    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    state = (np.array([1.0, 0, 0]), np.zeros(3), np.array([8.0, 0, 0]))
    free = LearnedPlanner(make_net(), top_k=4).plan(depth, *state)
    assert free.ok and len(free.candidates) == 4  # the goal at the horizon: no arrival corridor
    order = np.argsort(free.candidate_cost)
    worst = int(order[-1])
    gate = FakeGate({worst})
    out = LearnedPlanner(make_net(), top_k=4, gate=gate).plan(depth, *state)
    assert out.ok and out.primitive == int(free.candidates[worst]) and gate.images == 1
    assert out.gate_safe.tolist() == [i == worst for i in range(4)]
    R, t = gate.calls[0][1:]
    np.testing.assert_allclose(R @ np.array([1.0, 0, 0]), [0, 0, 1])  # level camera: planning x is the optical axis
    np.testing.assert_allclose(t, 0.0)
    none = LearnedPlanner(make_net(), top_k=4, gate=FakeGate(set())).plan(depth, *state)
    assert not none.ok and none.reason == "gate" and none.safe_until == 0.0
    assert np.all(np.isfinite(none.coeffs)) and np.isinf(none.candidate_cost).all()


def test_a_goal_within_the_horizon_gets_an_arrival_corridor_that_ends_at_rest_on_it():
    from e2eplan.model.planner import ARRIVAL
    from e2eplan.traj import poly

    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    goal = np.array([3.0, 0.5, 0.2])
    out = LearnedPlanner(make_net(), top_k=3).plan(depth, np.array([1.5, 0, 0]), np.zeros(3), goal)
    assert ARRIVAL in out.candidates.tolist() and len(out.candidates) == 4
    assert out.ok and out.primitive == ARRIVAL  # the shortest way, nothing in view
    end = poly.evaluate(out.coeffs, out.durations, np.array([out.durations.sum()]), 0)[0]
    np.testing.assert_allclose(end, goal, atol=1e-6)
    for deriv in (1, 2):
        np.testing.assert_allclose(poly.evaluate(out.coeffs, out.durations, np.array([out.durations.sum()]), deriv)[0], 0.0, atol=1e-6)
    # the gate still decides: an unsafe arrival corridor falls back to the network's
    gated = LearnedPlanner(make_net(), top_k=3, gate=FakeGate({0, 1, 2})).plan(depth, np.array([1.5, 0, 0]), np.zeros(3), goal)
    assert gated.ok and gated.primitive != ARRIVAL
    assert ARRIVAL not in LearnedPlanner(make_net(), top_k=3, arrival=False).plan(depth, np.zeros(3), np.zeros(3), goal).candidates


def test_a_verified_arrival_corridor_wins_over_cheaper_corridors_that_pass_the_goal_by():
    """The cost J does not ask a candidate to reach the goal: a goal 2 m ahead at 4 m/s makes
    stopping on it dearer than the network's 8 m corridors, and the arrival still flies."""
    from e2eplan.model.planner import ARRIVAL

    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    goal = np.array([2.0, 0.0, 0.0])
    out = LearnedPlanner(make_net(), top_k=3).plan(depth, np.array([4.0, 0, 0]), np.zeros(3), goal)
    j = out.candidates.tolist().index(ARRIVAL)
    others = np.delete(out.candidate_cost, j)
    assert np.isfinite(out.candidate_cost[j]) and np.isfinite(others).any()
    assert out.candidate_cost[j] > np.nanmin(others)  # the arrival is not the cheapest ...
    assert out.ok and out.primitive == ARRIVAL  # ... and it wins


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


def test_the_real_gate_refuses_every_corridor_through_a_wall_and_passes_open_space():
    from types import SimpleNamespace

    from e2eplan.model.planner import blind_radius, make_gate
    from e2eplan.render.camera import Camera

    assert blind_radius(Camera(), 0.25) == pytest.approx(0.25 / np.sin(np.radians(Camera().vfov_deg) / 2))
    gate = make_gate(SimpleNamespace(camera=Camera(), drone_radius=0.25))
    assert gate.settings.self_radius == pytest.approx(1.05 * blind_radius(Camera(), 0.25))
    planner = LearnedPlanner(make_net(), top_k=3, gate=gate)
    state = (np.array([1.0, 0, 0]), np.zeros(3), np.array([8.0, 0, 0]))
    open_space = planner.plan(np.full((ARCH.height, ARCH.width), 20.0, np.float32), *state)
    assert open_space.ok and open_space.gate_safe.all()
    assert open_space.safe_until == pytest.approx(open_space.durations.sum())
    wall = planner.plan(np.full((ARCH.height, ARCH.width), 3.0, np.float32), *state)
    assert not wall.ok and wall.reason == "gate" and not wall.gate_safe.any()
    # verified up to the wall: the returned trajectory's verified part stays 0.25 m in front of it
    from e2eplan.traj import poly

    assert 0.0 < wall.safe_until < wall.durations.sum()
    p = poly.evaluate(wall.coeffs, wall.durations, np.array([wall.safe_until]), 0)[0]
    assert p[0] + 0.25 <= 3.0 + 1e-9


def test_the_fallback_batches_fly_a_lower_ranked_corridor_only_when_everything_ranked_above_failed():
    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    state = (np.array([1.0, 0, 0]), np.zeros(3), np.array([8.0, 0, 0]))
    ranked = LearnedPlanner(make_net(), top_k=5).plan(depth, *state).candidates  # the network's full ranking (K = 5)
    # batches of top_k = 2 in rank order: rows 0, 1 (the top 2), rows 2, 3, row 4; only rank 4 (row 3) is safe
    gate = FakeGate({3})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate).plan(depth, *state)
    assert out.ok and out.primitive == int(ranked[3]) and len(out.candidates) == 4  # the last batch was never solved
    assert out.candidates.tolist() == ranked[:4].tolist() and out.gate_safe.tolist() == [False, False, False, True]
    assert [c[0][0] for c in gate.calls] == [2, 2] and gate.images == 1
    assert set(out.latency_ms) == LATENCY_KEYS and out.latency_ms["total"] >= out.latency_ms["optimisation"] + out.latency_ms["gate"]
    # only the 5th flies: three batches, every primitive tried
    gate = FakeGate({4})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate).plan(depth, *state)
    assert out.ok and out.primitive == int(ranked[4]) and out.candidates.tolist() == ranked.tolist()
    assert [c[0][0] for c in gate.calls] == [2, 2, 1]
    # nothing flies: fallback_k primitives tried, then no more
    gate = FakeGate(set())
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=2, gate=gate).plan(depth, *state)
    assert not out.ok and out.reason == "gate" and out.candidates.tolist() == ranked[:4].tolist()
    # a top-k candidate that flies: no second batch
    gate = FakeGate({1})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate).plan(depth, *state)
    assert out.ok and out.primitive == int(ranked[1]) and len(out.candidates) == 2 and len(gate.calls) == 1


def test_the_fallback_skips_the_corridors_the_image_blocks_and_keeps_the_ranking_of_the_rest():
    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    state = (np.array([1.0, 0, 0]), np.zeros(3), np.array([8.0, 0, 0]))
    ranked = LearnedPlanner(make_net(), top_k=5).plan(depth, *state).candidates
    # fallback ranks 3, 4, 5 screened as rows 0, 1, 2: ranks 3 and 4 blocked, so rank 5 is solved next (as gate row 2)
    gate = FakeGate({2}, blocked_rows={0, 1})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate, screen_fallback=True).plan(depth, *state)
    assert gate.screened == [3]
    assert out.ok and out.primitive == int(ranked[4]) and out.candidates.tolist() == [*ranked[:2], ranked[4]]
    assert [c[0][0] for c in gate.calls] == [2, 1]
    # every fallback corridor blocked: nothing more is solved
    gate = FakeGate(set(), blocked_rows={0, 1, 2})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate, screen_fallback=True).plan(depth, *state)
    assert not out.ok and len(gate.calls) == 1 and out.candidates.tolist() == ranked[:2].tolist()
    # a top-k corridor that flies: nothing screened, nothing more solved
    gate = FakeGate({1}, blocked_rows={0})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate, screen_fallback=True).plan(depth, *state)
    assert out.ok and gate.screened == [] and len(gate.calls) == 1
    # the default (screen_fallback=False) solves them anyway
    gate = FakeGate({2}, blocked_rows={0, 1, 2})
    out = LearnedPlanner(make_net(), top_k=2, fallback_k=3, gate=gate).plan(depth, *state)
    assert out.ok and out.primitive == int(ranked[2]) and gate.screened == []
    with pytest.raises(ValueError, match="fallback_k"):
        LearnedPlanner(make_net(), fallback_k=-1)
