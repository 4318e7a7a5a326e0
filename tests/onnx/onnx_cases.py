"""A small planner network with every weight random (the corridor head's zero-initialised last
layer too, so centres and half sides depend on the inputs), its inputs with bad depth pixels, and
a model file of it as ``e2eplan train`` writes one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from e2eplan.model.config import Architecture, InputNorm, NetworkConfig

ARCH = Architecture(
    network=NetworkConfig(channels=(4, 8, 8), latent=32, state_hidden=16, head_hidden=32, max_offset=1.5, h_min=0.3, h_max=1.8),
    norm=InputNorm(near=0.1, far=20.0, velocity=4.0, acceleration=8.0, horizon=8.0),
    k=6, n_points=20, height=96, width=160,
)
"""A tiny architecture with the default image size and Nλ = 4·5."""

BAD_PIXELS = (np.nan, np.inf, -np.inf, 0.0, -2.0, 1e-4, 5e3)
"""Depth values the encoder must read by its rule: no return (NaN, ±inf, ≤ 0) as far, others clipped to [near, far]."""


def fan(k: int = ARCH.k, n_points: int = ARCH.n_points, horizon: float = 8.0) -> np.ndarray:
    """(k, Nλ, 3) straight chains to distance ``horizon``, bearings in [−40°, 40°], rising slightly."""
    bearings = np.radians(np.linspace(-40, 40, k))
    s = horizon * np.arange(1, n_points + 1) / n_points
    return np.stack([np.stack([s * np.cos(b), s * np.sin(b), 0.05 * s], -1) for b in bearings])


def random_net(seed: int = 0, mask=None, arch: Architecture = ARCH, primitives=None):
    """A PlannerNet with every parameter drawn at random (eval mode)."""
    from e2eplan.model.network import PlannerNet

    torch.manual_seed(seed)
    net = PlannerNet(arch, fan(arch.k, arch.n_points) if primitives is None else primitives, mask)
    with torch.no_grad():
        for p in net.corridor_head.mlp[-1].parameters():
            p.normal_(0.0, 0.3)
    return net.eval()


def inputs(B: int, seed: int = 0, arch: Architecture = ARCH, bad: bool = True):
    """depth (B, H, W) metres with every :data:`BAD_PIXELS` value scattered in, velocity,
    acceleration, goal (B, 3), all float32 numpy."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.05, 25.0, (B, arch.height, arch.width)).astype(np.float32)
    if bad:
        for j, value in enumerate(BAD_PIXELS):
            rows = rng.integers(0, arch.height, 40)
            cols = rng.integers(0, arch.width, 40)
            depth[:, rows, cols] = value
            depth[j % B, j * 7:(j + 1) * 7] = value  # a whole band on one image
    v = rng.normal(0.0, 2.0, (B, 3)).astype(np.float32)
    a = rng.normal(0.0, 3.0, (B, 3)).astype(np.float32)
    g = rng.normal(0.0, 5.0, (B, 3)).astype(np.float32)
    return depth, v, a, g


def torch_outputs(net, depth, v, a, g, k):
    """(primitive, centres, half, logits) of the torch network, numpy."""
    with torch.no_grad():
        x = [torch.from_numpy(np.asarray(t)) for t in (depth, v, a, g)]
        idx, centers, half = net.top_k(*x, k)
        logits = net.logits(net.encode(*x))
    return idx.numpy(), centers.numpy(), half.numpy(), logits.numpy()


def write_model_file(out: Path, seed: int = 0) -> tuple[Path, object]:
    """A model file of the tiny preset's architecture (its ``common`` config, K = 6) with random
    weights, as ``e2eplan train`` writes it → (path, the network)."""
    from e2eplan.config import load_params, stage_config
    from e2eplan.model.io import write_model
    from e2eplan.train.stage import build_architecture

    p = load_params(preset="tiny")
    arch = build_architecture(p, 6, p.common.pieces * p.common.lam)
    net = random_net(seed, arch=arch, primitives=fan(6, arch.n_points, p.common.horizon))
    write_model(out, net, mode="imitation", history=[], best_epoch=0, final={},
                config={**stage_config(p, "common", "train"), "mode": "imitation"}, inputs={})
    return out, net
