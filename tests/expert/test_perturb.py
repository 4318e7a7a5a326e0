"""Perturbed starts: drawn within the limits and the cones, labelled by a verified expert step,
recorded on train worlds only, the same rows for any worker count."""

import dataclasses
import json
import math

import h5py
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from e2eplan.config import load_params
from e2eplan.expert import stage
from e2eplan.expert.io import SPLIT_CODES, read_experts
from e2eplan.expert.perturb import PERTURBED_STEP, draw_start, perturb_seed, within_limits, wrap_angle
from e2eplan.frames import heading_of
from e2eplan.opt.config import Limits
from e2eplan.world.io import read_worlds



def _with_perturbed(params, n):
    return dataclasses.replace(params, record_experts=dataclasses.replace(params.record_experts, perturbed_per_state=n))


def _angle(a, b):
    return abs(wrap_angle(a - b))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), gx=st.floats(-10, 10), gy=st.floats(-10, 10), gz=st.floats(-2, 2),
       v_max=st.floats(0.5, 10.0), a_max=st.floats(1.0, 12.0), tilt=st.floats(20.0, 80.0))
def test_drawn_start_is_within_every_limit_and_cone(seed, gx, gy, gz, v_max, a_max, tilt):
    cfg = load_params(overrides=["record_experts.perturb_yaw_deg=25", "record_experts.perturb_climb_deg=15"]).record_experts
    limits = Limits(v_max=v_max, a_max=a_max, thrust_min=2.0, thrust_max=18.0, tilt_max_deg=tilt)
    p = np.array([3.0, 4.0, 2.0])
    goal = p + np.array([gx, gy, gz])
    head, yaw = draw_start(np.random.default_rng(seed), p, goal, limits, cfg)
    v, a = head[1], head[2]
    assert np.array_equal(head[0], p)
    assert np.linalg.norm(v) <= v_max + 1e-12 and np.linalg.norm(a) <= a_max + 1e-12
    assert within_limits(v, a, limits)
    f = a + np.array([0.0, 0.0, 9.81])
    assert 2.0 <= np.linalg.norm(f) <= 18.0
    assert math.degrees(math.acos(f[2] / np.linalg.norm(f))) <= tilt + 1e-9
    speed_h = math.hypot(v[0], v[1])
    if speed_h > 1e-6 and math.hypot(gx, gy) > 1e-6:
        assert math.degrees(_angle(math.atan2(v[1], v[0]), math.atan2(gy, gx))) <= cfg.perturb_heading_deg + 1e-6
    if np.linalg.norm(v) > 1e-6:
        assert math.degrees(math.asin(abs(v[2]) / np.linalg.norm(v))) <= cfg.perturb_climb_deg + 1e-6
    assert -math.pi < yaw <= math.pi
    assert math.degrees(_angle(yaw, heading_of(v, goal - p))) <= cfg.perturb_yaw_deg + 1e-6


def test_draws_spread_over_the_ranges_and_are_seeded():
    cfg = load_params().record_experts
    limits = Limits()
    p, goal = np.zeros(3) + [0, 0, 2], np.array([8.0, 0.0, 2.0])
    draws = [draw_start(np.random.default_rng(perturb_seed(0, 1, 2, s, 0)), p, goal, limits, cfg) for s in range(300)]
    speed = np.array([np.linalg.norm(h[1]) for h, _ in draws])
    bearing = np.degrees([math.atan2(h[1, 1], h[1, 0]) for h, _ in draws])
    acc = np.array([np.linalg.norm(h[2]) for h, _ in draws])
    assert speed.max() > 0.9 * limits.v_max and speed.min() < 0.1 * limits.v_max
    assert bearing.max() > 70 and bearing.min() < -70 and np.all(np.abs(bearing) <= 90 + 1e-9)
    assert acc.max() > 0.7 * limits.a_max  # not collapsed onto the zero fallback
    again = draw_start(np.random.default_rng(perturb_seed(0, 1, 2, 7, 0)), p, goal, limits, cfg)
    assert np.array_equal(again[0], draws[7][0]) and again[1] == draws[7][1]
    other = draw_start(np.random.default_rng(perturb_seed(0, 1, 2, 7, 1)), p, goal, limits, cfg)
    assert not np.array_equal(other[0], draws[7][0])


@pytest.fixture(scope="module")
def perturbed_experts(tmp_path_factory, worlds_file, fast_params):
    params = _with_perturbed(fast_params, 2)
    path = tmp_path_factory.mktemp("perturbed") / "experts.h5"
    stage.main(params, worlds_file, path, workers=1, quiet=True)
    return params, path


def test_perturbed_rows_only_on_train_worlds_with_their_yaw_and_counts(perturbed_experts, worlds_file):
    params, path = perturbed_experts
    table, _ = read_experts(path)
    worlds = read_worlds(worlds_file)
    pert = table.step == PERTURBED_STEP
    assert pert.sum() > 0
    assert np.all(table.split[pert] == SPLIT_CODES["train"])
    assert {worlds[w].split for w in table.world[pert]} == {"train"}
    assert np.all(table.step[~pert] >= 0)
    with h5py.File(path, "r") as f:
        s = dict(f["summary"].attrs)
    p = json.loads(s["perturbed"])
    failures = json.loads(s["failures"])
    assert p["recorded"] == int(pert.sum()) and s["recorded"] == len(table)
    assert p["attempted"] == p["recorded"] + sum(p["failures"].values())
    assert s["attempted"] == s["recorded"] + sum(failures.values())
    # two draws per recorded train step
    train_steps = np.sum((table.split == SPLIT_CODES["train"]) & ~pert)
    assert p["attempted"] == 2 * train_steps
    cfg = params.record_experts
    for m in np.flatnonzero(pert):
        v, a = table.start_state[m, 1], table.start_state[m, 2]
        assert within_limits(v, a, params.common.limits)
        # a perturbed row starts at a recorded position of its own episode
        mine = (table.episode == table.episode[m]) & ~pert
        assert np.min(np.linalg.norm(table.start_state[mine, 0] - table.start_state[m, 0], axis=1)) == 0.0
        # the stored yaw is the drawn one, near the heading rule's, and the trajectory starts from the drawn state
        if math.hypot(v[0], v[1]) >= 0.3:  # the heading rule follows the velocity
            assert math.degrees(_angle(table.start_yaw[m], math.atan2(v[1], v[0]))) <= cfg.perturb_yaw_deg + 1e-9
        from e2eplan.traj import poly

        for k in range(3):
            assert np.allclose(poly.evaluate(table.coeffs[m], table.durations[m], np.array(0.0), k), table.start_state[m, k], atol=1e-6)


@pytest.mark.slow  # a worker-count replay (two spawned workers)
def test_perturbed_rows_do_not_depend_on_the_worker_count(perturbed_experts, worlds_file, tmp_path):
    params, path = perturbed_experts
    out = tmp_path / "experts-2.h5"
    stage.main(params, worlds_file, out, workers=2, quiet=True)
    with h5py.File(path, "r") as a, h5py.File(out, "r") as b:
        assert a.attrs["content_sha256"] == b.attrs["content_sha256"]


def test_perturbed_per_state_zero_records_the_episodes_alone(perturbed_experts, worlds_file, tmp_path):
    params, path = perturbed_experts
    out = tmp_path / "experts-0.h5"
    stage.main(_with_perturbed(params, 0), worlds_file, out, quiet=True)
    plain, _ = read_experts(out)
    table, _ = read_experts(path)
    assert np.all(plain.step >= 0)
    keep = table.step >= 0
    assert np.array_equal(plain.coeffs, table.coeffs[keep]) and np.array_equal(plain.episode, table.episode[keep])


def test_a_perturbed_rows_planning_frame_is_its_drawn_yaw(perturbed_experts):
    """render-dataset puts the camera at the start with the flatness attitude of the drawn
    acceleration and yaw; the train stage reads the planning yaw back from that attitude."""
    from e2eplan.render.stage import sample_labels
    from e2eplan.train.data import planning_yaw

    _, path = perturbed_experts
    table, _ = read_experts(path)
    rows = np.flatnonzero(table.step == PERTURBED_STEP)
    data = sample_labels(table.take(rows), np.zeros(len(rows), np.int64))
    back = planning_yaw(data["quaternion"])
    assert np.all(np.abs(np.angle(np.exp(1j * (back - table.start_yaw[rows])))) < 1e-9)
    assert np.allclose(data["position"], table.start_state[rows, 0])
