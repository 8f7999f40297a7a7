"""Depth captures: what the camera recorded, from any source, as one :class:`Capture`.

(Skeleton: the loaders and writers are being written; the dataclass is the contract.)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .camera import Intrinsics
from .errors import CaptureError

__all__ = ["Capture"]


@dataclasses.dataclass(frozen=True, eq=False)
class Capture:
    """N depth frames of one stationary view, with what is needed to turn them into metres.

    depth : (N, H, W) uint16, raw depth units, 0 = no data.
    depth_scale : metres per depth unit (0.001 for D4xx).
    intrinsics : the depth stream's :class:`~fv_vision.camera.Intrinsics` (size W x H).
    color : optional (H, W, 3) uint8 RGB, aligned to depth.
    timestamps : optional (N,) float64, milliseconds.
    device : the camera's name when known (``"Intel RealSense D435"``), which sets the noise model.
    source : where it came from (a path), for messages.
    """

    depth: np.ndarray
    depth_scale: float
    intrinsics: Intrinsics
    color: np.ndarray | None = None
    timestamps: np.ndarray | None = None
    device: str | None = None
    source: str = ""

    def __post_init__(self) -> None:
        name = self.source or "capture"
        depth = self.depth
        if not isinstance(depth, np.ndarray) or depth.dtype != np.uint16 or depth.ndim != 3:
            got = getattr(depth, "dtype", type(depth).__name__)
            shape = getattr(depth, "shape", "?")
            raise CaptureError(f"{name}: depth is {got} {shape}; expected uint16 (N, H, W).")
        if depth.shape[0] == 0:
            raise CaptureError(f"{name}: the capture has no depth frames.")
        if not (np.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise CaptureError(f"{name}: depth_scale is {self.depth_scale}; expected metres per unit > 0.")
        if depth.shape[1:] != self.intrinsics.shape:
            raise CaptureError(
                f"{name}: depth images are {depth.shape[2]}x{depth.shape[1]} but the intrinsics are "
                f"for {self.intrinsics.width}x{self.intrinsics.height}."
            )
        if self.color is not None and (
            self.color.dtype != np.uint8 or self.color.shape != (*depth.shape[1:], 3)
        ):
            raise CaptureError(
                f"{name}: color is {self.color.dtype} {self.color.shape}; expected uint8 "
                f"{(*depth.shape[1:], 3)} aligned to depth."
            )

    @property
    def frames(self) -> int:
        return int(self.depth.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return self.intrinsics.shape

    def depth_m(self, index: int = 0) -> np.ndarray:
        """Frame ``index`` in metres: (H, W) float64, NaN where no data."""
        frame = self.depth[index].astype(np.float64) * self.depth_scale
        frame[self.depth[index] == 0] = np.nan
        return frame
