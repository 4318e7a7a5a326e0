"""Shapes and bounds of every head; input normalisation; top-k corridors."""

import numpy as np
import pytest
import torch

from e2eplan.model.encoder import inverse_depth
from e2eplan.model.heads import MASKED_LOGIT
from tests.model.model_cases import ARCH, make_net, random_inputs, straight_primitives


def test_inverse_depth_maps_no_return_and_bad_pixels_to_far():
    d = torch.tensor([[0.05, 0.1, 1.0, 20.0, 50.0, float("nan"), float("inf"), -1.0, 0.0]])
    x = inverse_depth(d, 0.1, 20.0)
    np.testing.assert_allclose(x[0].numpy(), [1.0, 1.0, 0.1, 0.005, 0.005, 0.005, 0.005, 0.005, 0.005], rtol=1e-6)


def test_heads_have_the_documented_shapes_and_bounds():
    net = make_net()
    # push the corridor head far from its zero init so the bounds are exercised
    with torch.no_grad():
        net.corridor_head.mlp[-1].weight.normal_(0.0, 50.0)
        net.corridor_head.mlp[-1].bias.normal_(0.0, 50.0)
    depth, v, a, g = random_inputs(7)
    logits, centers, half = net(depth, v, a, g)
    assert logits.shape == (7, ARCH.k) and centers.shape == (7, ARCH.n_points, 3) and half.shape == (7, ARCH.n_points)
    prims = net.primitives[logits.argmax(-1)]
    off = (centers - prims).abs()
    assert float(off.max()) <= ARCH.network.max_offset + 1e-5 and float(off.max()) > 0.5 * ARCH.network.max_offset
    assert float(half.min()) >= ARCH.network.h_min - 1e-6 and float(half.max()) <= ARCH.network.h_max + 1e-6
    assert float(half.max() - half.min()) > 0.5  # not stuck at one value
    assert torch.isfinite(logits).all()


def test_zero_initialised_corridor_starts_at_the_primitive():
    net = make_net()
    depth, v, a, g = random_inputs(3)
    label = torch.tensor([0, 2, 4])
    _, centers, half = net(depth, v, a, g, primitive=label)
    torch.testing.assert_close(centers, net.primitives[label])
    torch.testing.assert_close(half, torch.full_like(half, 0.5 * (ARCH.network.h_min + ARCH.network.h_max)))


def test_masked_primitives_are_never_chosen_and_top_k_is_limited_to_the_kept_ones():
    mask = np.array([True, False, True, False, False])
    net = make_net(mask=mask)
    depth, v, a, g = random_inputs(16, seed=3)
    logits, _, _ = net(depth, v, a, g)
    assert torch.all(logits[:, ~torch.as_tensor(mask)] == MASKED_LOGIT)
    prim, centers, half = net.top_k(depth, v, a, g, 3)
    assert prim.shape == (16, 2) and centers.shape == (16, 2, ARCH.n_points, 3) and half.shape == (16, 2, ARCH.n_points)
    assert set(prim.flatten().tolist()) <= {0, 2}


def test_top_k_rows_equal_the_single_corridor_of_each_primitive():
    net = make_net(seed=1)
    with torch.no_grad():
        net.corridor_head.mlp[-1].weight.normal_(0.0, 0.1)
    depth, v, a, g = random_inputs(4, seed=5)
    prim, centers, half = net.top_k(depth, v, a, g, 3)
    lat = net.encode(depth, v, a, g)
    for j in range(3):
        c, h = net.corridor(lat, prim[:, j])
        torch.testing.assert_close(centers[:, j], c)
        torch.testing.assert_close(half[:, j], h)
    order = net.logits(lat).argsort(-1, descending=True)[:, :3]
    assert torch.equal(order, prim)


def test_wrong_library_shape_or_empty_mask_is_refused():
    from e2eplan.model.network import PlannerNet

    with pytest.raises(ValueError, match="primitives must be"):
        PlannerNet(ARCH, straight_primitives(k=4))
    with pytest.raises(ValueError, match="primitive_mask"):
        PlannerNet(ARCH, straight_primitives(), np.zeros(ARCH.k, bool))
