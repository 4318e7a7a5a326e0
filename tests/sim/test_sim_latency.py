"""Latency in the loop (sim.latency): a plan takes over L after its tick, planned from the state the
current reference predicts for that moment, with the image's pose of the tick; busy planners skip
ticks; 'fixed' is deterministic; at 8 m/s a planner given 200 ms brakes 1.6 m later than at 0 ms."""

from __future__ import annotations

import time

import numpy as np
import pytest

from e2eplan.errors import ConfigError
from e2eplan.geometry import World
from e2eplan.render.camera import optical_to_world
from e2eplan.sim.loop import (
    endpoints,
    fly,
    fly_settings,
    latency_steps,
    resolve_latency,
    stopping_trajectory,
)
from e2eplan.sim.planners.base import LoopPlannerBase, ReplanOutcome, Trajectory
from e2eplan.traj import minco
from tests.sim.sim_cases import params

pytest.importorskip("pybullet")
pytest.importorskip("open3d")

SPEED, BRAKE_ACC, SENSE = 8.0, 6.0, 12.0
"""The cruise speed (m/s), the scripted planner's braking deceleration (m/s²) and sensing range (m)."""


def corridor() -> World:
    """70 × 3 × 10 m, a column of radius 1 across the corridor's centre line at x = 45 (episode
    endpoints are centred on the ±x edges of a world this narrow; flown at 5 m, away from the
    ground and the ceiling, so that the clearance is the column's)."""
    return World(np.array([[45.0, 1.5, 1.0, 10.0]]), np.zeros((0, 6)), np.array([70.0, 3.0, 10.0]))


def _settings(*overrides):
    return fly_settings(params("sim.time_limit=7.0", "sim.stall_time=7.0", "record_experts.start_height=[5.0, 5.0]", *overrides))


def _seed_along_x(world, s) -> int:
    """The first episode seed crossing the corridor along +x (the start at the −x edge)."""
    for seed in range(40):
        a, b = endpoints(world, seed, s)
        if b[0] - a[0] > 0.8 * world.size[0]:
            return seed
    raise AssertionError("no seed crosses along +x")


class Cruiser(LoopPlannerBase):
    """Cruises at SPEED along the start → goal line; once the image shows a return at flight height
    within SENSE ahead of the camera (a sensor of that range), brakes from the given state at
    BRAKE_ACC and keeps that stop. Records what each call was given."""

    name = "cruiser"

    def __init__(self, camera, heading) -> None:
        self.camera, self.heading = camera, np.asarray(heading, dtype=np.float64)
        self.stop: Trajectory | None = None
        self.calls: list = []
        self.sleep = 0.0

    def reset(self, world_size):
        self.stop, self.calls = None, []

    def ahead(self, depth, state) -> float:
        """Along-track distance (m) from the camera to the nearest return of the image's centre
        column at the flight height (± 0.5 m: not the ground, which a pitched camera sees)."""
        W = depth.shape[1]
        rays = self.camera.pixel_rays_optical()[:, W // 2] * depth[:, W // 2, None]  # (H, 3) optical
        hits = state.camera_position + rays @ optical_to_world(state.camera_quaternion).T
        near = (depth[:, W // 2] < self.camera.far) & (np.abs(hits[:, 2] - state.position[2]) < 0.5)
        return float(((hits[near] - state.camera_position) @ self.heading).min()) if near.any() else np.inf

    def plan(self, depth, state, goal):
        if self.sleep:
            time.sleep(self.sleep)
        self.calls.append(state)
        if self.stop is None and self.ahead(depth, state) < SENSE:
            self.stop = stopping_trajectory(state.head, state.time, BRAKE_ACC)
        if self.stop is not None:
            return ReplanOutcome(self.stop, True, objective=1.0, latency_ms={"total": 0.1})
        T = 1.0
        v_along = float(state.velocity @ self.heading)
        tail = np.zeros((3, 3))
        tail[0] = state.position + 0.5 * (v_along + SPEED) * T * self.heading
        tail[1] = SPEED * self.heading
        c = minco.coefficients(state.head, tail, np.zeros((0, 3)), np.array([T]))
        return ReplanOutcome(Trajectory(c, np.array([T]), state.time), True, objective=1.0, latency_ms={"total": 0.1})


def _cruise(latency_ms: float, **kw):
    world, s = corridor(), _settings()
    seed = _seed_along_x(world, s)
    start, goal = endpoints(world, seed, s)
    d = (goal - start) * np.array([1.0, 1.0, 0.0])
    pl = Cruiser(s.camera, d / np.linalg.norm(d))
    r = fly(world, pl, seed, s, latency="fixed", latency_ms=latency_ms, **kw)
    return r, pl


@pytest.fixture(scope="module")
def cruises():
    return {ms: _cruise(ms) for ms in (0.0, 200.0)}


def test_a_200_ms_planner_brakes_later_and_closer_to_the_obstacle_at_8_m_s(cruises):
    (r0, p0), (r2, p2) = cruises[0.0], cruises[200.0]
    for r in (r0, r2):
        assert np.linalg.norm(r.velocity, axis=1).max() > 0.95 * SPEED  # it does fly at 8 m/s
    # the same detection (the same image poses, one tick later), but the 200 ms plan starts 1.6 m on
    x0, x2 = (p.stop.at(p.stop.t0)[0] for p in (p0, p2))
    assert x2 - x0 == pytest.approx(SPEED * 0.2, abs=0.15)
    # so it stops that much closer to the column: measurably worse
    assert not r0.collided and r0.min_clearance > 0.5
    assert r0.min_clearance - r2.min_clearance > 1.2 or r2.collided


def test_fixed_latency_predicts_the_takeover_state_from_the_reference_with_the_ticks_image_pose(cruises):
    r, pl = cruises[200.0]
    dt = 1.0 / 240.0
    assert np.allclose(r.plan_latency_used_ms, 200.0) and r.latency == "fixed" and r.latency_ms == 200.0
    done = np.isfinite(r.plan_takeover)  # the last call's result may still be pending at the time limit
    assert done[:-1].all() and (done[-1] or r.plan_action[-1] == "pending")
    assert np.allclose(r.plan_state_time, r.plan_time + 0.2) and np.allclose(r.plan_takeover[done], r.plan_state_time[done])
    assert np.allclose(np.diff(r.plan_time), 0.2)  # 200 ms = the replan period: no tick skipped
    # each call was given the state the reference then flown predicts at its takeover...
    ref = np.array([np.interp(st.time, r.time, r.reference[:, i]) for st in pl.calls for i in range(3)]).reshape(-1, 3)
    pos = np.array([st.position for st in pl.calls])
    assert np.abs(ref - pos)[r.plan_state_time < r.time[-1] - 0.05].max() < 0.04  # log interpolation at 8 m/s
    # ... while the image was taken at the tick: at the body's pose then, 0.2 s of flight behind
    cam = np.array([st.camera_position for st in pl.calls])
    at_tick = np.array([np.interp(t, r.time, r.position[:, i]) for t in r.plan_time for i in range(3)]).reshape(-1, 3)
    assert np.abs(cam - at_tick)[r.plan_time < r.time[-1] - 0.05].max() < 0.02
    lag = (pos - cam) @ pl.heading
    fast = np.array([st.velocity @ pl.heading for st in pl.calls]) > 0.9 * SPEED
    assert fast.sum() >= 5 and np.all(lag[fast] > 0.2 * 0.9 * SPEED) and np.all(lag[fast] < 0.2 * SPEED + 0.1)
    assert np.allclose([st.time for st in pl.calls], r.plan_state_time)
    r0, p0 = cruises[0.0]
    assert np.allclose(r0.plan_latency_used_ms, 0.0) and np.allclose(r0.plan_takeover, r0.plan_time)
    assert np.abs(np.array([(st.position - st.camera_position) @ p0.heading for st in p0.calls])).max() < 0.05


def test_a_planner_slower_than_the_replan_period_skips_ticks():
    r, pl = _cruise(310.0)
    n = latency_steps(310.0, 240.0)
    assert n == 75
    assert np.allclose(np.diff(r.plan_time), 0.4)  # ticks every 0.2 s, one in two skipped while busy
    assert np.allclose(r.plan_takeover - r.plan_time, n / 240.0) | np.isnan(r.plan_takeover[-1])
    assert set(r.plan_action[:-1]) == {"new"} and r.plan_action[-1] in ("new", "pending")


def test_fixed_latency_is_deterministic(cruises):
    r, _ = _cruise(200.0)
    a = cruises[200.0][0]
    for name in ("time", "position", "velocity", "quaternion", "reference", "plan_time", "plan_takeover",
                 "plan_state_time", "plan_coeffs", "plan_durations"):
        assert np.array_equal(getattr(a, name), getattr(r, name), equal_nan=True), name


def test_measured_latency_uses_the_wall_clock_and_predicts_with_the_previous_call():
    world, s = corridor(), _settings("sim.time_limit=2.0")
    seed = _seed_along_x(world, s)
    start, goal = endpoints(world, seed, s)
    pl = Cruiser(s.camera, (goal - start) / np.linalg.norm(goal - start))
    pl.sleep = 0.03
    r = fly(world, pl, seed, s, latency="measured", latency_ms=120.0)
    used = r.plan_latency_used_ms
    assert r.latency == "measured" and np.all(used >= 30.0) and np.all(used < 190.0)
    assert np.allclose(used * 240.0 / 1e3, np.round(used * 240.0 / 1e3))  # whole physics steps
    pred = np.concatenate([[120.0], used[:-1]]) / 1e3
    assert np.allclose(r.plan_state_time, r.plan_time + np.ceil(pred * 240.0 - 1e-9) / 240.0)
    done = np.isfinite(r.plan_takeover)
    assert np.allclose((r.plan_takeover - r.plan_time)[done], used[done] / 1e3)


def test_latency_settings_are_checked():
    sim = params().sim
    assert resolve_latency(sim) == (resolve_latency(sim)[0], sim.latency_ms)
    assert resolve_latency(sim, "fixed", 12.5)[1] == 12.5
    with pytest.raises(ValueError, match="latency must be one of none, fixed, measured"):
        resolve_latency(sim, "sometimes")
    for bad in (-1.0, float("nan"), 2e4):
        with pytest.raises(ValueError, match="latency_ms"):
            resolve_latency(sim, "fixed", bad)
    with pytest.raises(ConfigError, match="sim.latency: must be one of"):
        params("sim.latency=sometimes")
    with pytest.raises(ConfigError, match="sim.latency_ms"):
        params("sim.latency_ms=-5")
