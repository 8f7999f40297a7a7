"""Pictures for a person: the depth image with the grown region and the outline drawn over it.

Example:

    >>> depth = np.full((40, 60), 1.0); depth[:, :5] = np.nan
    >>> image = render_overlay(depth, region_mask=depth > 0,
    ...                        polygons=[np.array([[10, 10], [50, 10], [50, 30], [10, 30.0]])])
    >>> image.shape, image.dtype.name
    ((40, 60, 3), 'uint8')
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .errors import OutputError
from .output import atomic_path

__all__ = ["colorize_depth", "render_overlay", "write_png"]

_SUBPIXEL_BITS = 4
_REGION_RGB = np.array([40, 220, 90], np.float64)
_OUTLINE_RGB = (255, 255, 255)


def colorize_depth(
    depth: np.ndarray, *, near: float | None = None, far: float | None = None
) -> np.ndarray:
    """(H, W) float64 metres, NaN = no data → (H, W, 3) uint8 RGB; no data is black.

    The colour range is the 2nd–98th percentile of the valid depth unless given.
    """
    valid = np.isfinite(depth)
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo, hi = np.percentile(depth[valid], [2, 98]) if near is None or far is None else (near, far)
    scaled = np.zeros(depth.shape, np.uint8)
    span = max(float(hi - lo), 1e-6)
    scaled[valid] = np.clip((depth[valid] - lo) / span * 255.0, 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(255 - scaled, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[~valid] = 0
    return rgb


def render_overlay(
    depth: np.ndarray,
    *,
    region_mask: np.ndarray | None = None,
    polygons: Sequence[np.ndarray] = (),
    seed: tuple[int, int] | None = None,
) -> np.ndarray:
    """The colourised depth with the region tinted and polygons drawn at sub-pixel precision.

    depth : (H, W) float64 metres, NaN = no data. region_mask : (H, W) bool.
    polygons : a sequence of (K, 2) float (u, v) pixel loops, drawn in white with their
    corners circled. Returns (H, W, 3) uint8 RGB.
    """
    image = colorize_depth(depth)
    if region_mask is not None:
        tinted = image.astype(np.float64)
        tinted[region_mask] = 0.45 * tinted[region_mask] + 0.55 * _REGION_RGB
        image = tinted.astype(np.uint8)
    _draw_loops(image, polygons, _OUTLINE_RGB, corners=True)
    if seed is not None:
        cv2.drawMarker(image, (int(seed[0]), int(seed[1])), (255, 255, 0), cv2.MARKER_CROSS, 12, 2)
    return image


def _draw_loops(
    image: np.ndarray, loops: Sequence[np.ndarray], rgb, *, corners: bool = False
) -> None:
    scale = 1 << _SUBPIXEL_BITS
    for loop in loops:
        points = np.round(np.asarray(loop, np.float64) * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [points], True, rgb, 1, cv2.LINE_AA, shift=_SUBPIXEL_BITS)
        if corners:
            for point in points[:, 0]:
                cv2.circle(
                    image,
                    tuple(int(c) for c in point),
                    3 * scale,
                    rgb,
                    1,
                    cv2.LINE_AA,
                    shift=_SUBPIXEL_BITS,
                )


def write_png(path: str | os.PathLike, image_rgb: np.ndarray, *, inputs: tuple = ()) -> Path:
    """Write an (H, W, 3) uint8 RGB image as PNG, atomically."""
    with atomic_path(path, inputs=inputs) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)):
            raise OutputError(f"{path}: the PNG could not be written.")
    return Path(path)
