import torch


def bent_corridor(B: int, seed: int = 0, *, dtype=torch.float64, half: float = 0.6, speed: float = 1.0):
    """B noisy corridors of 20 cubes along a gentle S bend from the origin, start moving along x."""
    g = torch.Generator().manual_seed(seed)
    s = torch.linspace(0.4, 8.0, 20, dtype=torch.float64)
    base = torch.stack([s, 0.5 * torch.sin(s / 3.0), torch.zeros_like(s)], -1)
    centers = base[None].repeat(B, 1, 1) + 0.1 * torch.randn(B, 20, 3, generator=g, dtype=torch.float64)
    halves = torch.full((B, 20), half, dtype=torch.float64)
    head = torch.zeros(B, 3, 3, dtype=torch.float64)
    head[:, 1, 0] = speed
    return head.to(dtype), centers.to(dtype), halves.to(dtype)
