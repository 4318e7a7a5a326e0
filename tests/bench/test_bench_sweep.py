"""The speed sweep's objective and the latency calibration: the ρ ∝ v⁶ scaling law on MINCO itself,
each point's ρ for both planners (the learned optimiser takes it), which sweep episodes the main ones
replace, and the latency timed on test images in each row's own frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.bench.closed_loop import EpisodeTask, episode_tasks, planner_for_task
from e2eplan.bench.config import sweep_rho_at
from e2eplan.traj import minco
from tests.bench.bench_cases import bench_params

_f = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(_f, min_size=15, max_size=15), st.lists(st.floats(0.3, 2.0), min_size=4, max_size=4),
       st.floats(0.3, 3.0))
def test_flying_s_times_faster_costs_s5_the_energy(x, T, s):
    """The same path s times faster (durations /s, boundary velocity ×s, acceleration ×s²) has
    s⁵ times the jerk energy, so it is optimal for s⁶ρ: the rule ρ ∝ v⁶ of bench.sweep_rho."""
    x = np.asarray(x).reshape(5, 3)
    head = np.stack([np.zeros(3), x[0], x[1]])
    tail = np.stack([np.array([8.0, 1.0, 0.5]), x[2], np.zeros(3)])
    q = np.stack([np.array([2.0, 0.0, 0.0]) + x[3], np.array([4.0, 1.0, 0.0]), np.array([6.0, 0.0, 0.0]) + x[4]])
    T = np.asarray(T)
    scale = np.array([1.0, s, s * s])[:, None]
    e1 = minco.energy(minco.coefficients(head, tail, q, T), T)
    e2 = minco.energy(minco.coefficients(head * scale, tail * scale, q, T / s), T / s)
    assert e2 == pytest.approx(s ** 5 * e1, rel=1e-7, abs=1e-9)


def test_sweep_rho_rule_and_explicit_values():
    b = bench_params().bench
    assert sweep_rho_at(b, 8.0, 10.0, 4.0) == pytest.approx(640.0)
    assert sweep_rho_at(b, 2.0, 10.0, 4.0) == pytest.approx(10.0 / 64)
    assert sweep_rho_at(b, 4.0, 10.0, 4.0) == pytest.approx(10.0)
    b = bench_params("bench.speed_limits=[2.0,4.0,8.0]", "bench.sweep_rho=[0.5,12.0,900.0]").bench
    assert [sweep_rho_at(b, v, 10.0, 4.0) for v in (2.0, 4.0, 8.0)] == [0.5, 12.0, 900.0]
    with pytest.raises(Exception, match="sweep_rho must give one ρ per speed limit"):
        bench_params("bench.sweep_rho=[1.0]")
    with pytest.raises(Exception, match="latency_ms must give one figure per planner"):
        bench_params("bench.latency_ms=[1.0]")


def test_episode_tasks_give_each_point_its_rho_and_reuse_the_main_episodes_only_at_the_main_objective():
    lat = {"learned": 4.0, "learned-noopt": 5.0, "classical": 30.0}
    models = {"learned": "m.h5", "learned-noopt": "b.h5"}
    p = bench_params("bench.episodes_per_world=2", "bench.sweep_episodes_per_world=1", "bench.speed_limits=[2.0,4.0,8.0]")
    tasks = episode_tasks(p, "w.h5", ["a", "b"], models, lat)
    main = [t for t in tasks if not t.sweep]
    assert len(main) == 3 * 2 * 2 and {t.rho for t in main} == {10.0} and {t.speed_limit for t in main} == {4.0}
    sweep = [t for t in tasks if t.sweep]
    assert sorted({(t.speed_limit, t.rho) for t in sweep}) == [(2.0, pytest.approx(10 / 64)), (8.0, pytest.approx(640.0))]
    assert len(sweep) == 2 * 2 * 2  # 2 planners × 2 limits × 2 worlds × 1 seed: the 4 m/s point reuses the main ones
    assert all(t.latency == "fixed" and t.latency_ms == lat[t.planner] for t in tasks)
    # another ρ at the main limit: the sweep flies its own episodes there
    p = bench_params("bench.episodes_per_world=2", "bench.sweep_episodes_per_world=1", "bench.speed_limits=[4.0]",
                     "bench.sweep_rho=[20.0]")
    sweep = [t for t in episode_tasks(p, "w.h5", ["a"], models, lat) if t.sweep]
    assert {(t.planner, t.speed_limit, t.rho) for t in sweep} == {("learned", 4.0, 20.0), ("classical", 4.0, 20.0)}


def test_both_planners_fly_the_points_rho(bench_data):
    """The learned planner's optimiser and its reported objective use the task's ρ (not the model
    file's), the classical planner's settings too."""
    d = bench_data
    p = bench_params()
    pl = planner_for_task(EpisodeTask(str(d["worlds"]), "", "learned", str(d["model"]), 0, 8.0, True, p, 640.0))
    assert pl.planner.rho == 640.0 and pl.rho == 640.0 and pl.planner.limits.v_max == 8.0
    again = planner_for_task(EpisodeTask(str(d["worlds"]), "", "learned", str(d["model"]), 0, 4.0, False, p, None))
    assert again.planner.rho == p.common.rho and pl.planner.rho == 640.0  # no state shared between planners
    cl = planner_for_task(EpisodeTask(str(d["worlds"]), "", "classical", None, 0, 8.0, True, p, 640.0))
    assert cl.settings.rho == 640.0 and cl.settings.limits.v_max == 8.0


class _Timed:
    """A sim planner stand-in: records what it was given, reports latency 1, 2, 3, … ms."""

    def __init__(self) -> None:
        self.seen = []

    def plan(self, depth, state, goal):
        from types import SimpleNamespace

        from e2eplan.sim.planners.base import state_in_planning

        self.seen.append((depth.shape, state_in_planning(state, goal), state.camera_quaternion.copy()))
        return SimpleNamespace(latency_ms={"total": float(len(self.seen))})


def test_latency_on_images_times_each_row_in_its_own_planning_frame(bench_data):
    import h5py

    from e2eplan.bench.ablation import split_test_rows
    from e2eplan.bench.calibrate import WARM_CALLS, latency_on_images
    from e2eplan.render.dataset_io import read_dataset

    with h5py.File(bench_data["dataset"]) as f:
        rows = split_test_rows(f["split"][()], 3)
    data = read_dataset(bench_data["dataset"], rows=rows)
    fake = _Timed()
    ms = latency_on_images(fake, data, 7)
    np.testing.assert_array_equal(ms, np.arange(WARM_CALLS + 1, WARM_CALLS + 8))  # warm-up calls not counted
    for i, (shape, (v, a, g), q) in enumerate(fake.seen):
        s = (i - WARM_CALLS) % rows.size  # the rows, cycled
        assert shape == data.depth_m(s).shape
        np.testing.assert_allclose(v, data.velocity[s], atol=1e-5)
        np.testing.assert_allclose(a, data.acceleration[s], atol=1e-5)
        np.testing.assert_allclose(g, data.goal[s], atol=1e-5)
        np.testing.assert_allclose(q, data.quaternion[s], atol=1e-7)  # the camera pose the image was taken at
