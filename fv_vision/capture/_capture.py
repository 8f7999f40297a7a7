"""The :class:`Capture` record, and the checks every capture source shares."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import CaptureError, OutputError

RECORDING_SUFFIXES = (".bag", ".db3")
SAVE_SUFFIXES = (".npz", ".db3")
INTRINSICS_JSON = "intrinsics.json"
ACCEPTED = ".npz, .bag, .db3, or a folder of 16-bit depth PNGs with intrinsics.json"


@dataclasses.dataclass(frozen=True, eq=False)
class Capture:
    """N depth frames of one stationary view, with what is needed to turn them into metres.

    depth : (N, H, W) uint16, raw depth units, 0 = no data.
    depth_scale : metres per depth unit (0.001 for D4xx).
    intrinsics : the depth stream's :class:`~fv_vision.camera.Intrinsics` (size W x H).
    color : optional (H, W, 3) uint8 RGB, aligned to depth.
    ir : optional (M, H, W) uint8, the left infrared image, pixel-aligned with depth (D4xx),
        taken with the emitter off where the capture could (stake markers are found in it);
        M frames, not necessarily as many as the depth frames.
    timestamps : optional (N,) float64, milliseconds.
    device : the camera's name when known (``"Intel RealSense D435"``), which sets the noise model.
    source : where it came from (a path), for messages.
    """

    depth: np.ndarray
    depth_scale: float
    intrinsics: Intrinsics
    color: np.ndarray | None = None
    ir: np.ndarray | None = None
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
            raise CaptureError(
                f"{name}: depth_scale is {self.depth_scale}; expected metres per unit > 0."
            )
        if depth.shape[1:] != self.intrinsics.shape:
            raise CaptureError(
                f"{name}: depth images are {depth.shape[2]}x{depth.shape[1]} but the intrinsics "
                f"are for {self.intrinsics.width}x{self.intrinsics.height}."
            )
        cam = self.intrinsics
        # A principal point off the image means intrinsics of another resolution (a 1280x720
        # calibration on 640x480 frames): every deprojected point would be wrong.
        if not (0.0 <= cam.ppx <= cam.width and 0.0 <= cam.ppy <= cam.height):
            raise CaptureError(
                f"{name}: the principal point ({cam.ppx}, {cam.ppy}) lies outside the "
                f"{cam.width}x{cam.height} images; expected intrinsics for this image size."
            )
        if self.color is not None and (
            self.color.dtype != np.uint8 or self.color.shape != (*depth.shape[1:], 3)
        ):
            raise CaptureError(
                f"{name}: color is {self.color.dtype} {self.color.shape}; expected uint8 "
                f"{(*depth.shape[1:], 3)} aligned to depth."
            )
        if self.ir is not None and (
            not isinstance(self.ir, np.ndarray)
            or self.ir.dtype != np.uint8
            or self.ir.ndim != 3
            or self.ir.shape[0] == 0
            or self.ir.shape[1:] != depth.shape[1:]
        ):
            raise CaptureError(
                f"{name}: ir is {getattr(self.ir, 'dtype', type(self.ir).__name__)} "
                f"{getattr(self.ir, 'shape', '?')}; expected uint8 (M, {depth.shape[1]}, "
                f"{depth.shape[2]}), pixel-aligned with depth."
            )
        if self.timestamps is not None and np.shape(self.timestamps) != (depth.shape[0],):
            raise CaptureError(
                f"{name}: timestamps have shape {np.shape(self.timestamps)}; expected "
                f"({depth.shape[0]},), one per depth frame."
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


def positive_int(value: object, name: str) -> int:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
        raise CaptureError(f"{name} is {value!r}; expected a positive integer.")
    return int(value)


def suffix_text(path: Path) -> str:
    return repr(path.suffix) if path.suffix else "a name without suffix"


def check_save_path(path: str | os.PathLike) -> Path:
    out = Path(path)
    if out.suffix.lower() not in SAVE_SUFFIXES:
        raise OutputError(
            f"{out}: cannot save a capture as {suffix_text(out)}; expected .npz or .db3."
        )
    return out


def check_has_depth(capture: Capture) -> None:
    if not capture.depth.any():
        raise CaptureError(
            f"{capture.source or 'capture'}: every depth value is 0 (no data in any frame); "
            "expected a capture with measured depth."
        )


def make_intrinsics(name: object, **fields) -> Intrinsics:
    try:
        return Intrinsics(**fields)
    except CaptureError as error:
        raise CaptureError(f"{name}: {error}") from None
