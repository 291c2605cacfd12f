"""What a written figure must show, checked on its pixels (not on its file size)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np


def load_rgb(path: Path) -> np.ndarray:
    """The PNG's pixels as an (h, w, 3) float array in [0, 1]."""
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4), img.shape
    return np.asarray(img[..., :3], dtype=float)


def assert_png_shows(path: Path, size_px: tuple[int, int],
                     colours: Sequence[Sequence[float]] = (), min_pixels: int = 100) -> np.ndarray:
    """A PNG of ``size_px`` (width, height) that is a drawing (not one flat colour, many
    distinct colours from anti-aliased lines), with at least ``min_pixels`` pixels of each
    of ``colours`` (RGB in [0, 1]: the tracks' line colours)."""
    rgb = load_rgb(path)
    assert (rgb.shape[1], rgb.shape[0]) == size_px, rgb.shape
    assert float(np.ptp(rgb)) > 0.5  # dark ink on a light background
    assert len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
    for colour in colours:
        hits = int((np.abs(rgb - np.asarray(colour[:3])).max(axis=2) < 0.02).sum())
        assert hits >= min_pixels, (colour, hits)
    return rgb
