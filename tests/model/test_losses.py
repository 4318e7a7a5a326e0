"""The loss terms: exact cube distances against the numpy geometry, the safety certificate, gradients."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.geometry import World
from e2eplan.geometry.boxes import box_distance_columns, boxes_intersect
from e2eplan.geometry.sdf_torch import pad_worlds
from e2eplan.model import losses


def _world(seed: int, n_cols: int = 6, n_rings: int = 3) -> World:
    rng = np.random.default_rng(seed)
    cols = np.column_stack([rng.uniform(-6, 6, n_cols), rng.uniform(-6, 6, n_cols), rng.uniform(0.2, 1.0, n_cols), rng.uniform(1.0, 6.0, n_cols)])
    rings = np.column_stack([rng.uniform(-6, 6, n_rings), rng.uniform(-6, 6, n_rings), rng.uniform(1.5, 4.0, n_rings),
                             rng.uniform(-np.pi, np.pi, n_rings), rng.uniform(0.8, 1.5, n_rings), rng.uniform(0.05, 0.2, n_rings)])
    return World(columns=cols, rings=rings, size=np.array([50.0, 50.0, 6.0]))


def _cubes(seed: int, P: int = 40):
    rng = np.random.default_rng(seed + 100)
    c = np.column_stack([rng.uniform(-7, 7, P), rng.uniform(-7, 7, P), rng.uniform(0.3, 5.7, P)])
    return c, rng.uniform(0.05, 1.5, P)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_cube_column_distance_is_the_exact_box_distance_where_positive(seed):
    w = _world(seed)
    c, h = _cubes(seed)
    obst = pad_worlds([w], dtype=torch.float64)
    d = losses.cube_column_distance(torch.as_tensor(c)[None], torch.as_tensor(h)[None], obst[0], obst[1])[0].numpy()
    ref = box_distance_columns(w.columns, c, np.repeat(h[:, None], 3, 1)).min(1)
    pos = ref > 1e-9
    np.testing.assert_allclose(d[pos], ref[pos], rtol=1e-9, atol=1e-9)
    assert np.all(d[~pos] <= 1e-9)  # touching or overlapping → a non-positive penetration value


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 0.5))
def test_zero_safety_loss_certifies_the_cube_safe(seed, radius):
    w = _world(seed, n_cols=10, n_rings=6)
    c, h = _cubes(seed, P=60)
    obst = pad_worlds([w], dtype=torch.float64)
    bound = losses.cube_clearance_bound(torch.as_tensor(c)[None], torch.as_tensor(h)[None], obst)[0].numpy()
    hit = boxes_intersect(w, c, h, inflate=radius)
    certified = bound > radius
    assert not np.any(certified & hit)  # a certified cube never meets an inflated obstacle
    assert np.mean(certified) > 0.2 * np.mean(~hit)  # and the bound is not vacuous


def test_safety_loss_is_zero_far_from_obstacles_and_positive_inside_one():
    w = World(columns=np.array([[0.0, 0.0, 0.5, 5.0]]), rings=np.zeros((0, 6)), size=np.array([50.0, 50.0, 6.0]))
    obst = pad_worlds([w, w], dtype=torch.float64)
    c = torch.tensor([[[5.0, 0.0, 3.0]], [[0.3, 0.0, 3.0]]], dtype=torch.float64)
    h = torch.tensor([[1.0], [0.5]], dtype=torch.float64)
    loss = losses.safety_loss(c, h, obst, 0.25)
    assert float(loss[0]) == 0.0
    # cube [−0.2, 0.8] around x = 0.3 overlaps the column: distance ≤ 0, loss = r − d ≥ r
    assert float(loss[1]) >= 0.25


def test_clearance_bound_gradients_match_finite_differences():
    w = _world(3, n_cols=5, n_rings=4)
    obst = pad_worlds([w], dtype=torch.float64)
    rng = np.random.default_rng(7)
    c = torch.tensor(rng.uniform([-4, -4, 1.0], [4, 4, 5.0], (1, 12, 3)), dtype=torch.float64, requires_grad=True)
    h = torch.tensor(rng.uniform(0.2, 1.0, (1, 12)), dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda c, h: losses.cube_clearance_bound(c, h, obst), (c, h), eps=1e-6, atol=1e-5)


def test_octants_cover_the_cube():
    rng = np.random.default_rng(0)
    c = torch.tensor([[1.0, -2.0, 3.0]], dtype=torch.float64)
    h = torch.tensor([0.7], dtype=torch.float64)
    o = losses.octant_centers(c, h)[0]  # (8, 3)
    p = c + h * torch.as_tensor(rng.uniform(-1, 1, (2000, 3)))
    nearest = torch.cdist(p, o).min(1).values
    assert float(nearest.max()) <= losses.OCTANT_RADIUS * 0.7 + 1e-9


def test_imitation_terms_have_a_numpy_reference():
    rng = np.random.default_rng(1)
    c, pts = rng.normal(size=(3, 20, 3)), rng.normal(size=(3, 20, 3))
    np.testing.assert_allclose(losses.center_loss(torch.as_tensor(c), torch.as_tensor(pts)).numpy(), np.abs(c - pts).mean((1, 2)))
    h = rng.uniform(0.2, 2.0, (3, 20))
    np.testing.assert_allclose(losses.size_loss(torch.as_tensor(h), 0.2, 2.0).numpy(), ((2.0 - h) / 1.8).mean(1))
    logits, label = rng.normal(size=(3, 5)), np.array([0, 3, 4])
    ref = -(logits[np.arange(3), label] - np.log(np.exp(logits).sum(1)))
    np.testing.assert_allclose(losses.primitive_loss(torch.as_tensor(logits), torch.as_tensor(label)).numpy(), ref)


def test_trajectory_loss_masks_samples_that_did_not_converge():
    energy = torch.tensor([2.0, float("nan"), 3.0], requires_grad=True)
    T = torch.ones(3, 4, requires_grad=True)
    out = losses.trajectory_loss(energy, T, 10.0, torch.tensor([True, False, True]))
    np.testing.assert_allclose(out.detach().numpy(), [42.0, 0.0, 43.0])
    out.sum().backward()
    assert torch.isfinite(energy.grad).all() and float(energy.grad[1]) == 0.0 and float(T.grad[1].abs().sum()) == 0.0
