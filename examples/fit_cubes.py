"""Fit cubes by gradient descent through the optimisation layer to lower a trajectory's cost.

    python examples/fit_cubes.py [--steps 40]

A zig-zag chain of 20 cubes (N = 4 pieces, λ = 5) from a moving start; the cube centres are the
parameters. Each step optimises the MINCO trajectory inside the cubes (CubeTrajectoryLayer) and
back-propagates energy + ρΣT to the centres through the implicit gradient of the optimum; Adam
then moves the cubes. The energy falls as the corridor straightens. The end state is the last
cube's centre at rest, so the corridor's end moves too.
"""

from __future__ import annotations

import argparse

import torch

from e2eplan.opt.layer import CubeTrajectoryLayer, trajectory_energy


def zigzag(dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """head (1, 3, 3), centres (1, 20, 3), half sides (1, 20) of a zig-zag corridor."""
    s = torch.linspace(0.4, 8.0, 20, dtype=dtype)
    centers = torch.stack([s, 1.2 * torch.sign(torch.sin(s * 1.1)) * torch.sin(s * 1.1).abs() ** 0.5, 0.3 * torch.cos(s)], -1)
    head = torch.zeros(1, 3, 3, dtype=dtype)
    head[0, 1, 0] = 1.5
    return head, centers[None], torch.full((1, 20), 0.4, dtype=dtype)


def main(steps: int = 40, lr: float = 0.05, quiet: bool = False) -> list[float]:
    """Run the fit; returns the energy ∫‖jerk‖² dt after each step."""
    head, centers0, half = zigzag()
    centers = centers0.clone().requires_grad_(True)
    layer = CubeTrajectoryLayer()
    opt = torch.optim.Adam([centers], lr=lr)
    energies: list[float] = []
    for step in range(steps):
        q, T, info = layer(head, None, centers, half)
        zeros = torch.zeros_like(centers[:, -1])
        tail = torch.stack([centers[:, -1], zeros, zeros], 1)
        energy = trajectory_energy(head, tail, q, T)
        loss = (energy + layer.rho * T.sum(-1)).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        energies.append(float(energy.detach().sum()))
        if not quiet:
            print(f"step {step:3d}  energy {energies[-1]:9.3f}  cost {float(loss.detach()):9.3f}  "
                  f"duration {float(T.sum()):5.2f} s  converged {bool(info.converged.all())}")
    if not quiet:
        print(f"energy {energies[0]:.3f} -> {energies[-1]:.3f} ({energies[-1] / energies[0]:.0%} of the start)")
    return energies


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--lr", type=float, default=0.05)
    a = ap.parse_args()
    main(a.steps, a.lr)
