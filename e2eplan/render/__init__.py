"""Camera model, PyBullet and Open3D depth renderers, and the render-dataset stage.

Nothing heavy is imported here: ``e2eplan.config`` imports :mod:`e2eplan.render.camera` and
:mod:`e2eplan.render.config`, and PyBullet / Open3D load only when a renderer is built.

- :class:`~e2eplan.render.camera.Camera` — intrinsics, pixel rays, depth sanitising (DESIGN §2);
- :func:`~e2eplan.render.base.make_renderer` ``(kind, world, camera) -> DepthRenderer`` with
  ``render(position_world (3,), quaternion_xyzw (4,)) -> depth (H, W) float32 m`` and ``close()``;
- :mod:`e2eplan.render.dataset_io` — schema ``e2eplan/dataset`` and its reader;
- :mod:`e2eplan.render.stage` — ``main(params, worlds, experts, primitives, out, ...)``;
- :func:`~e2eplan.render.preview.save_depth_preview` — PNG of a few samples.
"""

from __future__ import annotations

_LAZY = {
    "Camera": "e2eplan.render.camera",
    "R_BODY_OPTICAL": "e2eplan.render.camera",
    "DepthRenderer": "e2eplan.render.base",
    "RendererKind": "e2eplan.render.base",
    "RENDERERS": "e2eplan.render.base",
    "make_renderer": "e2eplan.render.base",
    "DATASET_SCHEMA": "e2eplan.render.dataset_io",
    "DepthDataset": "e2eplan.render.dataset_io",
    "open_dataset": "e2eplan.render.dataset_io",
    "read_dataset": "e2eplan.render.dataset_io",
    "save_depth_preview": "e2eplan.render.preview",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'e2eplan.render' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


__all__ = sorted(_LAZY)
