"""Configuration of the train stage (params.yaml section ``train``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from e2eplan.fields import param
from e2eplan.model.config import NetworkConfig


class Mode(str, Enum):
    """The paper's ablation: how the network is trained (inference is the same for both)."""

    IMITATION = "imitation"
    """w/o Opt.: cross-entropy, L1 to the expert's points, safety, large cubes."""
    JOINT = "joint"
    """w/ Opt.: the cubes go through the optimisation layer; energy + ρΣT, safety (and cross-entropy)."""


class Unseen(str, Enum):
    """What the network learns from samples whose primitive the camera cannot see."""

    KEEP = "keep"
    """Train on every sample and let the network choose any primitive."""
    DROP = "drop"
    """Remove unseen (and rare) primitives from the network's choice and their samples from the losses."""


@dataclass
class Schedule:
    """Optimiser schedule of one mode."""

    epochs: int = param(30, ge=1, le=100000)
    """Passes over the train samples (or over ``samples_per_epoch`` of them)."""
    batch: int = param(64, ge=1, le=65536)
    """Global batch size (split evenly over DDP processes; must be divisible by their number)."""
    lr: float = param(2e-3, gt=0.0, le=1.0)
    """Adam learning rate (cosine-annealed to lr/20 over the epochs)."""
    samples_per_epoch: int = param(0, ge=0)
    """Train samples drawn (without replacement) per epoch; 0 = all."""


@dataclass
class LossWeights:
    """Weights of the loss terms (DESIGN §7); a term with weight 0 is still computed (DDP needs every parameter used)."""

    primitive: float = param(1.0, ge=0.0)
    """Cross-entropy on the primitive label (imitation)."""
    center: float = param(1.0, ge=0.0)
    """L1 (m) from the cube centres to the expert's constraint points (imitation)."""
    safety: float = param(5.0, ge=0.0)
    """Safety loss (m): certified clearance of every cube from the obstacles inflated by the drone radius (both modes)."""
    size: float = param(1.0, ge=0.0)
    """Large-cube term, mean (h_max − h)/(h_max − h_min) (imitation)."""
    joint_primitive: float = param(1.0, ge=0.0)
    """Cross-entropy in joint mode (keeps the shared encoder's classifier; 0 drops it as the paper's joint loss does)."""
    energy: float = param(0.05, ge=0.0)
    """Weight of the optimised trajectory's energy + ρΣT (joint)."""
    candidate_safety: float = param(5.0, ge=0.0)
    """Safety loss on the corridors of the network's ``safety_candidates`` most likely primitives (both modes; averaged over them)."""


@dataclass
class TrainConfig:
    """train: the planner network, both modes of the paper's ablation."""

    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Network sizes and output bounds."""
    imitation: Schedule = field(default_factory=Schedule)
    """Schedule of --mode imitation."""
    joint: Schedule = field(default_factory=lambda: Schedule(epochs=4, batch=32, lr=2e-4, samples_per_epoch=0))
    """Schedule of --mode joint (starts from --init, the imitation model)."""
    weights: LossWeights = field(default_factory=LossWeights)
    """Loss weights."""
    unseen: str = param("keep", choices=tuple(u.value for u in Unseen))
    """Primitives the camera cannot see: 'keep' them, or 'drop' them from the network's choice and their samples from the losses."""
    fov_margin_deg: float = param(0.0, ge=-90.0, le=90.0)
    """A primitive is seen when its end lies within hfov/2 + this margin of the camera axis (horizontally)."""
    min_primitive_count: int = param(5, ge=0)
    """With unseen='drop', primitives with fewer train trajectories than this are dropped too."""
    safety_candidates: int = param(3, ge=0, le=100)
    """k: the safety loss also on the corridors of the network's k most likely primitives, the ones the planner
    optimises at inference (teacher forcing alone trains the corridor head on the label primitive's); 0: off."""
    weight_decay: float = param(1e-4, ge=0.0)
    """AdamW weight decay."""
    grad_clip: float = param(10.0, gt=0.0)
    """Gradient norm clip."""
    seed: int = param(0, ge=0)
    """Seed of the initialisation and the sample order."""
    eval_batch: int = param(256, ge=1)
    """Batch size of validation."""
    layer_polish_steps: int = param(20, ge=0, le=100)
    """Newton polish steps of the optimisation layer before the implicit backward (joint)."""
    layer_retry_iterations: int = param(500, ge=0, le=100000)
    """L-BFGS iterations of the layer's second round for samples the polish left non-stationary (0: none; joint).
    On network-like corridors 0 / 500 / 2000 left 72 / 83 / 94 % stationary at 6 / 11 / 16 ms a sample."""

    @property
    def unseen_policy(self) -> Unseen:
        return Unseen(self.unseen)
