"""What a PNG shows: its size and where something is drawn, read back with matplotlib.

Regions are boxes ``(x0, x1, y0, y1)`` in fractions of the picture's width and height, y from
the top, so that a check names the part of the figure it looks at (a panel's plot area, the
title band, a margin) without depending on the exact pixel size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
WHOLE = (0.0, 1.0, 0.0, 1.0)


def read_png(path: Path) -> np.ndarray:
    """The picture as (H, W, 3) RGB in [0, 1]; fails unless the file is a PNG."""
    import matplotlib.image

    assert Path(path).read_bytes()[:8] == SIGNATURE, f"{path} is not a PNG"
    img = np.asarray(matplotlib.image.imread(path), dtype=float)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    return img[..., :3]


def crop(img: np.ndarray, box=WHOLE) -> np.ndarray:
    """The pixels of ``box`` (x0, x1, y0, y1 as fractions, y from the top): (h, w, 3)."""
    H, W = img.shape[:2]
    x0, x1, y0, y1 = box
    return img[int(round(y0 * H)) : int(round(y1 * H)), int(round(x0 * W)) : int(round(x1 * W))]


def ink(img: np.ndarray, box=WHOLE) -> float:
    """Share of the pixels in ``box`` that are not white (anything drawn: lines, text, fills)."""
    return float((crop(img, box).min(axis=-1) < 0.9).mean())


def dark(img: np.ndarray, box=WHOLE) -> float:
    """Share of the pixels in ``box`` that are dark grey or black (obstacles, axes, text)."""
    return float((crop(img, box).max(axis=-1) < 0.5).mean())


def colour(img: np.ndarray, box=WHOLE) -> float:
    """Share of the pixels in ``box`` that are coloured (channels differ by > 0.25: curves, colour maps)."""
    px = crop(img, box)
    return float((px.max(axis=-1) - px.min(axis=-1) > 0.25).mean())
