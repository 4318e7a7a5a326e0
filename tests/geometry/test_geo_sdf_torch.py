import numpy as np
import pytest
import torch

from e2eplan.geometry import (
    GeometryError,
    World,
    pad_worlds,
    signed_distance_reference,
    signed_distance_torch,
    signed_distance_torch_batched,
)
from e2eplan.geometry.testing import random_world, uniform_points


def _tensors(world, dtype=torch.float64):
    return (torch.as_tensor(world.columns, dtype=dtype), torch.as_tensor(world.rings, dtype=dtype),
            torch.as_tensor(world.size, dtype=dtype))


@pytest.mark.parametrize("bounds", [True, False])
def test_torch_equals_numpy_float64(small_world, bounds):
    p = uniform_points(np.random.default_rng(0), small_world, 4000, margin=0.5)
    d = signed_distance_torch(*_tensors(small_world), torch.as_tensor(p), bounds=bounds)
    assert d.dtype == torch.float64
    np.testing.assert_allclose(d.numpy(), signed_distance_reference(small_world, p, bounds=bounds),
                               rtol=0, atol=1e-11)


def test_torch_gradient_matches_finite_differences(small_world):
    rng = np.random.default_rng(1)
    p = torch.tensor(uniform_points(rng, small_world, 300, margin=0.2), requires_grad=True)
    cols, rings, size = _tensors(small_world)
    d = signed_distance_torch(cols, rings, size, p)
    (g,) = torch.autograd.grad(d.sum(), p)
    eps = 1e-6
    with torch.no_grad():
        fd = torch.stack([(signed_distance_torch(cols, rings, size, p + eps * e)
                           - signed_distance_torch(cols, rings, size, p - eps * e)) / (2 * eps)
                          for e in torch.eye(3, dtype=torch.float64)], dim=-1)
    err = (fd - g).norm(dim=-1)
    assert (err < 1e-5).double().mean() > 0.98  # a few points sit on kinks


def test_torch_gradcheck_obstacle_parameters():
    cols = torch.tensor([[2.0, 2.0, 0.5, 3.0]], dtype=torch.float64, requires_grad=True)
    rings = torch.tensor([[5.0, 5.0, 2.0, 0.3, 1.0, 0.1]], dtype=torch.float64,
                         requires_grad=True)
    size = torch.tensor([10.0, 10.0, 6.0], dtype=torch.float64)
    p = torch.tensor([[3.1, 2.2, 1.3], [2.1, 2.9, 4.0], [5.5, 4.1, 2.4], [4.9, 5.2, 2.6]],
                     dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda c, r, q: signed_distance_torch(c, r, size, q, bounds=False), (cols, rings, p))


def test_no_nan_gradient_on_axis_and_centre():
    cols = torch.tensor([[2.0, 2.0, 0.5, 3.0]], dtype=torch.float64)
    rings = torch.tensor([[5.0, 5.0, 2.0, 0.0, 1.0, 0.1]], dtype=torch.float64)
    size = torch.tensor([10.0, 10.0, 6.0], dtype=torch.float64)
    # column axis, ring centre, a point on the ring's tube-centre circle
    p = torch.tensor([[2.0, 2.0, 1.5], [5.0, 5.0, 2.0], [5.0, 5.0, 3.0]], dtype=torch.float64,
                     requires_grad=True)
    for bounds in (True, False):
        d = signed_distance_torch(cols, rings, size, p, bounds=bounds)
        (g,) = torch.autograd.grad(d.sum(), p)
        assert torch.isfinite(g).all() and torch.isfinite(d).all()
    np.testing.assert_allclose(d.detach().numpy(), [-0.5, 0.9, -0.1], atol=1e-9)


def test_float32_follows_points():
    w = random_world(4, 5, 5, size=(10.0, 10.0, 4.0))
    p = torch.rand(7, 3) * 10
    d = signed_distance_torch(w.columns, w.rings, w.size, p)
    assert d.dtype == torch.float32 and d.shape == (7,)


def test_batched_equals_each_world_and_ignores_padding():
    worlds = [random_world(s, n, m, size=(10.0, 8.0, 4.0))
              for s, n, m in [(0, 6, 2), (1, 0, 5), (2, 3, 0)]]
    worlds.append(World(np.zeros((0, 4)), np.zeros((0, 6)), [10.0, 8.0, 3.0]))
    cols, cm, rings, rm, size = pad_worlds(worlds, dtype=torch.float64)
    assert cols.shape == (4, 6, 4) and rm.shape == (4, 5) and not cm[1].any()
    rng = np.random.default_rng(5)
    p = np.stack([uniform_points(rng, w, 200) for w in worlds])
    pt = torch.tensor(p, requires_grad=True)
    d = signed_distance_torch_batched(cols, cm, rings, rm, size, pt)
    for i, w in enumerate(worlds):
        np.testing.assert_allclose(d[i].detach().numpy(), signed_distance_reference(w, p[i]),
                                   atol=1e-11)
    (g,) = torch.autograd.grad(d.sum(), pt)
    assert torch.isfinite(g).all()
    d_free = signed_distance_torch_batched(cols, cm, rings, rm, size, pt, bounds=False)
    assert torch.isposinf(d_free[3]).all()  # an empty world without bounds


def test_batched_bad_shapes_raise():
    cols, cm, rings, rm, size = pad_worlds([random_world(0, 2, 2, size=(5.0, 5.0, 3.0))])
    with pytest.raises(GeometryError):
        signed_distance_torch_batched(cols, cm, rings, rm, size, torch.zeros(2, 4, 3))
    with pytest.raises(GeometryError):
        signed_distance_torch(cols[0], rings[0], size[0], torch.zeros(4, 2))


def test_torch_gradient_equals_numpy_gradient(small_world):
    from e2eplan.geometry import signed_distance_and_grad

    p = uniform_points(np.random.default_rng(3), small_world, 2000, margin=0.2)
    pt = torch.tensor(p, requires_grad=True)
    d = signed_distance_torch(*_tensors(small_world), pt)
    (g,) = torch.autograd.grad(d.sum(), pt)
    _, g_np = signed_distance_and_grad(small_world, p)
    agree = np.linalg.norm(g.numpy() - g_np, axis=1) < 1e-9
    assert agree.mean() > 0.99  # ties between obstacles may pick either subgradient


def test_one_ops_type_serves_numpy_torch_and_the_distances():
    """e2eplan.ops holds the package's one Ops: an array's library picks it (numpy for
    anything but a tensor), and the distances' torch Ops is that one with a square root that
    stays finite under autograd at 0 and a clamp relu (every other function shared)."""
    import dataclasses

    from e2eplan.ops import NUMPY_OPS, Ops, ops_of, torch_ops
    from e2eplan.geometry.sdf_torch import TORCH_OPS

    assert ops_of(np.zeros(3)) is NUMPY_OPS and ops_of(0.5) is NUMPY_OPS
    assert ops_of(torch.zeros(3)) is torch_ops() and isinstance(TORCH_OPS, Ops)
    differ = [f.name for f in dataclasses.fields(Ops)
              if getattr(TORCH_OPS, f.name) is not getattr(torch_ops(), f.name)]
    assert differ == ["sqrt", "relu"]
    x = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(TORCH_OPS.sqrt(x).sum(), x)
    assert torch.isfinite(g).all()
    (g,) = torch.autograd.grad(torch_ops().sqrt(x + 1e-3).sum(), x)
    assert torch.allclose(g, torch.full_like(g, 0.5 / 1e-3 ** 0.5))
