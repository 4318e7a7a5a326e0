"""Fit and evaluate the planner network, in one process or under DDP (DESIGN §7).

Order of calls: :func:`distributed_context` (reads torchrun's environment) → :class:`Trainer`
(``fit`` runs the epochs, validating after each and keeping the best state) → :func:`evaluate`
(validation metrics, the planner's way: top-1 and top-3 primitives, corridor of the top-1).

**DDP.** ``torchrun --nproc_per_node P`` starts P processes (gloo on the CPU, NCCL on GPUs).
Every process holds all samples and draws the same global permutation per epoch (seed, epoch);
each global batch of ``batch`` samples is split rank::P, the local loss is the mean over the
local rows and DDP averages the gradients, so one step equals the single-process step on the
whole global batch up to float summation order. The incomplete last batch of an epoch is dropped
in every configuration (so P does not change which samples are used). Validation shards the rows
the same way and all-reduces sums.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from e2eplan.errors import ConfigError
from e2eplan.model import losses
from e2eplan.model.network import PlannerNet
from e2eplan.train.config import Mode, Schedule, TrainConfig
from e2eplan.train.data import SampleSet


# --------------------------------------------------------------------------- distributed


@dataclass(frozen=True)
class DistContext:
    """Where this process sits in a (possibly single-process) run."""

    rank: int
    world: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def distributed_context(device: str | None = None) -> DistContext:
    """Initialise torch.distributed when torchrun started this process (WORLD_SIZE > 1); pick the device.

    ``device`` None: CUDA (this process's local rank) when available, else CPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device is None:
        dev = torch.device(f"cuda:{local}") if torch.cuda.is_available() else torch.device("cpu")
    else:
        dev = torch.device(device)
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return DistContext(rank=rank, world=world, device=dev)


def _all_reduce(values: dict[str, float], ctx: DistContext) -> dict[str, float]:
    if not ctx.distributed:
        return values
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64)
    torch.distributed.all_reduce(t)
    return dict(zip(keys, t.tolist()))


# --------------------------------------------------------------------------- losses


def head_state(batch: dict) -> torch.Tensor:
    """Start state (B, 3, 3) rows p, v, a in the planning frame: p = 0."""
    v, a = batch["velocity"], batch["acceleration"]
    return torch.stack([torch.zeros_like(v), v, a], 1)


def to_local(centers: torch.Tensor, batch: dict) -> torch.Tensor:
    """Planning-frame points (B, P, 3) → local obstacle frame: z + z_start."""
    z = batch["z_start"].to(centers.dtype)[:, None, None]
    return torch.cat([centers[..., :2], centers[..., 2:] + z], -1)


@dataclass
class LossParts:
    """Per-batch loss (scalar, with graph) and per-term sums (floats) for logging."""

    total: torch.Tensor
    sums: dict[str, float]


class Objective:
    """The training loss of one mode (DESIGN §7): weights from :class:`~e2eplan.train.config.LossWeights`."""

    def __init__(self, mode: Mode, cfg: TrainConfig, drone_radius: float, rho: float, layer=None,
                 half_bounds: tuple[float, float] | None = None) -> None:
        """half_bounds: the network's (h_min, h_max) for the large-cube term (default: cfg.network's)."""
        self.mode, self.w, self.r, self.rho = mode, cfg.weights, float(drone_radius), float(rho)
        self.h_min, self.h_max = half_bounds if half_bounds is not None else (cfg.network.h_min, cfg.network.h_max)
        self.layer = layer
        self.candidates = int(cfg.safety_candidates)
        if mode is Mode.JOINT and layer is None:
            raise ValueError("joint mode needs the optimisation layer")

    def candidate_safety(self, centers: torch.Tensor, half: torch.Tensor, batch: dict) -> torch.Tensor:
        """Safety loss (B,) averaged over the corridors of the k most likely primitives: centres
        (B, k, Nλ, 3), half (B, k, Nλ) planning frame. The planner optimises (and may fly) any of
        them, but teacher forcing trains the corridor head on the label primitive's only; this
        term makes every corridor the planner will see keep clear of the obstacles."""
        B, k = half.shape[:2]
        z = batch["z_start"].to(centers.dtype)[:, None, None, None]
        local = torch.cat([centers[..., :2], centers[..., 2:] + z], -1).reshape(B * k, -1, 3)
        obstacles = tuple(t.repeat_interleave(k, 0) for t in batch["obstacles"])
        return losses.safety_loss(local, half.reshape(B * k, -1), obstacles, self.r).view(B, k).mean(-1)

    def __call__(self, model, batch: dict) -> LossParts:
        """model: the (possibly DDP-wrapped) PlannerNet; the corridor of the label primitive (teacher forcing)."""
        label = batch["label_primitive"]
        out = model(batch["depth"], batch["velocity"], batch["acceleration"], batch["goal"], primitive=label,
                    candidates=self.candidates)
        logits, centers, half = out[:3]
        ce = losses.primitive_loss(logits, label)
        safety = losses.safety_loss(to_local(centers, batch), half, batch["obstacles"], self.r)
        B = label.shape[0]
        sums = {"ce": float(ce.detach().sum()), "safety": float(safety.detach().sum()), "samples": float(B)}
        candidate_term = torch.zeros_like(safety)
        if self.candidates:
            cand = self.candidate_safety(out[4], out[5], batch)
            sums["candidate_safety"] = float(cand.detach().sum())
            candidate_term = self.w.candidate_safety * cand
        if self.mode is Mode.IMITATION:
            center = losses.center_loss(centers, batch["label_points"])
            size = losses.size_loss(half, self.h_min, self.h_max)
            per = self.w.primitive * ce + self.w.center * center + self.w.safety * safety + self.w.size * size + candidate_term
            sums.update(center=float(center.detach().sum()), size=float(size.detach().sum()))
        else:
            from e2eplan.opt.layer import trajectory_energy

            head = head_state(batch)
            q, T, info = self.layer(head, None, centers, half)
            zeros = torch.zeros_like(centers[:, -1])
            tail = torch.stack([centers[:, -1], zeros, zeros], 1)
            energy = trajectory_energy(head.double(), tail.double(), q.double(), T.double())
            traj = losses.trajectory_loss(energy, T.double(), self.rho, info.converged).to(centers.dtype)
            per = self.w.joint_primitive * ce + self.w.energy * traj + self.w.safety * safety + candidate_term
            conv = info.converged
            sums.update(objective=float(traj.detach().sum()), energy=float(torch.where(conv, energy, torch.zeros_like(energy)).detach().sum()),
                        converged=float(conv.sum()))
        total = per.mean()
        sums["loss"] = float(total.detach()) * B
        return LossParts(total=total, sums=sums)


# --------------------------------------------------------------------------- training


@dataclass
class EpochRecord:
    """One epoch of the history (no wall-clock time: it goes into the artifact)."""

    epoch: int
    lr: float
    train: dict[str, float]
    val: dict[str, float]


def _batches(n: int, schedule: Schedule, seed: int, epoch: int, ctx: DistContext) -> list[np.ndarray]:
    """This rank's rows of every global batch of the epoch (same permutation on every rank)."""
    perm = np.random.default_rng((seed, epoch)).permutation(n)
    if schedule.samples_per_epoch:
        perm = perm[: schedule.samples_per_epoch]
    B = min(schedule.batch, len(perm))
    B -= B % ctx.world
    if B < ctx.world:
        raise ConfigError(f"train: {len(perm)} train samples cannot fill a batch over {ctx.world} processes")
    return [perm[s : s + B][ctx.rank :: ctx.world] for s in range(0, len(perm) - B + 1, B)]


class Trainer:
    """Adam(W) with a cosine schedule over one mode's epochs; validation after every epoch."""

    def __init__(self, net: PlannerNet, mode: Mode, cfg: TrainConfig, objective: Objective, ctx: DistContext) -> None:
        self.net, self.mode, self.cfg, self.objective, self.ctx = net, mode, cfg, objective, ctx
        self.schedule: Schedule = cfg.imitation if mode is Mode.IMITATION else cfg.joint
        if self.schedule.batch % ctx.world:
            raise ConfigError(f"train.{mode.value}.batch = {self.schedule.batch} must be divisible by the {ctx.world} DDP processes")
        self.model = net
        if ctx.distributed:
            from torch.nn.parallel import DistributedDataParallel

            self.model = DistributedDataParallel(net, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None)
        self.opt = torch.optim.AdamW(net.parameters(), lr=self.schedule.lr, weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.CosineAnnealingLR(self.opt, T_max=self.schedule.epochs, eta_min=self.schedule.lr / 20)

    def train_epoch(self, data: SampleSet, epoch: int, on_step: Callable[[int, int, float, float], None] | None = None) -> tuple[dict[str, float], float]:
        """One epoch → (mean of each loss term over the epoch's samples, samples/s of this process group)."""
        self.net.train()
        batches = _batches(len(data), self.schedule, self.cfg.seed, epoch, self.ctx)
        totals: dict[str, float] = {}
        t0 = time.perf_counter()
        done = 0
        for i, rows in enumerate(batches):
            batch = data.batch(rows, self.ctx.device)
            parts = self.objective(self.model, batch)
            self.opt.zero_grad(set_to_none=True)
            parts.total.backward()
            torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.grad_clip)
            self.opt.step()
            for k, v in parts.sums.items():
                totals[k] = totals.get(k, 0.0) + v
            done += len(rows) * self.ctx.world
            if on_step is not None:
                on_step(i + 1, len(batches), parts.sums["loss"] / max(parts.sums["samples"], 1), done / (time.perf_counter() - t0))
        rate = done / max(time.perf_counter() - t0, 1e-9)
        self.sched.step()
        totals = _all_reduce(totals, self.ctx)
        n = max(totals.pop("samples", 0.0), 1.0)
        conv = totals.pop("converged", None)
        out = {k: v / n for k, v in totals.items()}
        if conv is not None:
            out["energy"] = totals["energy"] / max(conv, 1.0)
            out["converged"] = conv / n
        return out, rate


# --------------------------------------------------------------------------- evaluation


def _select(batch: dict, keep: torch.Tensor) -> dict:
    """The rows ``keep`` (B,) bool of a batch dict."""
    return {k: (tuple(t[keep] for t in v) if isinstance(v, tuple) else v[keep]) for k, v in batch.items()}


@torch.no_grad()
def evaluate(net: PlannerNet, data: SampleSet, objective: Objective, ctx: DistContext, *, batch: int = 256,
             drone_radius: float, limits, rho: float, pieces: int, options, exact: bool = True) -> dict[str, float]:
    """Validation metrics over ``data`` (this rank's share, all-reduced).

    ``loss`` is the mode's training loss (label-primitive corridor; in joint mode the trajectory
    term comes from the fast solver, without polish) over the samples whose label primitive the
    network may choose. The rest is measured the planner's way, on
    the corridor of the top-1 primitive: ``top1`` / ``top3`` accuracy of the primitive, ``center_error``
    mean distance (m) from the cube centres to the expert's points, ``safe`` share of samples
    whose Nλ cubes are all safe (exact box test against the obstacles inflated by the drone
    radius), ``certified`` share with a zero safety loss, ``half`` mean half side (m), ``opt_ok``
    share whose trajectory optimisation (``plan_in_cubes_batch``) converged and is feasible,
    ``energy`` and ``objective`` (energy + ρΣT) means over those.
    """
    from e2eplan.geometry.boxes import boxes_intersect
    from e2eplan.opt import plan_in_cubes_batch

    net.eval()
    rows = np.arange(len(data))[ctx.rank :: ctx.world]
    s: dict[str, float] = {k: 0.0 for k in ("loss", "loss_samples", "top1", "top3", "center_error", "safe", "certified", "half", "opt_ok", "energy", "objective", "samples")}
    for i in range(0, len(rows), batch):
        idx = rows[i : i + batch]
        b = data.batch(idx, ctx.device)
        label = b["label_primitive"]
        latent = net.encode(b["depth"], b["velocity"], b["acceleration"], b["goal"])
        logits = net.logits(latent)
        top = logits.topk(min(3, logits.shape[1]), -1).indices
        pred = top[:, 0]
        centers, half = net.corridor(latent, pred)
        head = head_state(b)
        # the mode's loss on the label corridor, over the samples whose label the network may choose
        kept = net.primitive_mask[label]
        s["loss_samples"] += float(kept.sum())
        if objective.mode is Mode.IMITATION:
            if bool(kept.any()):
                s["loss"] += float(objective(net, _select(b, kept)).total) * float(kept.sum())
        else:
            lc, lh = net.corridor(latent, label)
            res = plan_in_cubes_batch(head.double().cpu().numpy(), None, lc.double().cpu().numpy(), lh.double().cpu().numpy(), limits, rho=rho, options=options, pieces=pieces)
            traj = np.where(res.converged, res.energy + rho * res.T.sum(-1), 0.0)
            safety_l = losses.safety_loss(to_local(lc, b), lh, b["obstacles"], drone_radius)
            ce = losses.primitive_loss(logits, label)
            per = objective.w.joint_primitive * ce.cpu().numpy() + objective.w.energy * traj + objective.w.safety * safety_l.cpu().numpy()
            s["loss"] += float(per[kept.cpu().numpy()].sum())
        s["top1"] += float((pred == label).sum())
        s["top3"] += float((top == label[:, None]).any(-1).sum())
        s["center_error"] += float(torch.linalg.vector_norm(centers - b["label_points"], dim=-1).mean(-1).sum())
        local_c = to_local(centers, b)
        bound = losses.cube_clearance_bound(local_c, half, b["obstacles"])
        s["certified"] += float((bound > drone_radius).all(-1).sum())
        s["half"] += float(half.mean(-1).sum())
        c_np, h_np = local_c.double().cpu().numpy(), half.double().cpu().numpy()
        if exact:
            s["safe"] += float(sum(not boxes_intersect(data.local_worlds[j], c_np[n], h_np[n], inflate=drone_radius).any() for n, j in enumerate(idx)))
        res = plan_in_cubes_batch(head.double().cpu().numpy(), None, centers.double().cpu().numpy(), h_np, limits, rho=rho, options=options, pieces=pieces)
        ok = res.ok
        s["opt_ok"] += float(ok.sum())
        s["energy"] += float(res.energy[ok].sum())
        s["objective"] += float((res.energy + rho * res.T.sum(-1))[ok].sum())
        s["samples"] += len(idx)
    s = _all_reduce(s, ctx)
    n = max(s.pop("samples"), 1.0)
    n_ok = max(s["opt_ok"], 1.0)
    loss = s.pop("loss") / max(s.pop("loss_samples"), 1.0)
    out = {k: v / n for k, v in s.items() if k not in ("energy", "objective")}
    out["loss"] = loss
    out["energy"] = s["energy"] / n_ok
    out["objective"] = s["objective"] / n_ok
    out["samples"] = n
    if not exact:
        out.pop("safe")
    return out
