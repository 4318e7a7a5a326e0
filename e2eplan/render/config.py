"""Configuration of the render-dataset stage (the camera itself is ``common.camera``)."""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class RenderDatasetConfig:
    """render-dataset: one depth image and the labels per expert trajectory (DESIGN §6)."""

    renderer: str = param("pybullet", choices=("pybullet", "open3d"))
    """Depth renderer: 'pybullet' (TinyRenderer, the reference) or 'open3d' (ray casting, faster)."""
    chunk_images: int = param(128, ge=64, le=256)
    """Images per HDF5 chunk of the depth dataset (fewer when the dataset is smaller)."""
    gzip_level: int = param(4, ge=0, le=9)
    """gzip compression level of the depth images (0: stored uncompressed)."""
    shuffle: bool = True
    """Apply HDF5's byte-shuffle filter before gzip (smaller uint16 images, same content)."""
    shard_images: int = param(512, ge=1, le=1_000_000)
    """Largest number of images one worker task renders (one world's rows are split beyond it)."""
    block_images: int = param(8192, ge=1, le=10_000_000)
    """Images rendered before the parent writes them out (bounds the parent's memory: ~30 kB each)."""
    depth_noise_std: float = param(0.0, ge=0.0, le=10.0)
    """Augmentation: std (m) of Gaussian depth noise at 1 m, growing with depth² (stereo-like); 0 = off."""
    dropout: float = param(0.0, ge=0.0, le=1.0)
    """Augmentation: probability that a pixel is dropped (reported as no return = far); 0 = off."""
    seed: int = param(0, ge=0)
    """Seed of the augmentation: sample s uses the seed sequence (seed, expert row of s)."""

    @property
    def augment(self) -> bool:
        """Whether any augmentation is on."""
        return self.depth_noise_std > 0.0 or self.dropout > 0.0
