"""The capture as a point cloud: every filtered depth pixel as a point, with its infrared and
colour, in the camera frame or carried into the project frame.

A coordinator opens the cloud beside the model (CloudCompare, Recap, Bonsai) to see what the
camera saw where the plan says the frame is. :func:`capture_cloud` deprojects the filtered
depth (:func:`~fv_vision.filters.filter_capture`) through the capture's intrinsics (with
their distortion), optionally keeps only some pixels (a mask), and applies a rigid camera →
project transform; each point keeps its pixel, the mean of the left infrared frames there
(as LAS intensity, ×257 to fill 16 bits) and the colour there, where the capture has them.
:func:`read_outline` and :func:`region_mask` pick the measured regions: the pixels inside an
outline (``fv extract --json``) as projected into the image, outside its holes, and near its
plane. The writers are in :mod:`fv_vision.cloud_write`.

Example: a simulated frame 1.2 m in front of a D455, as a cloud in the camera frame.

    >>> from fv_vision import sim
    >>> cam = sim.d455_intrinsics(212, 120)
    >>> scene = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.2),
    ...                              frames=3, intrinsics=cam, ir_frames=2)
    >>> cloud = capture_cloud(scene.capture)
    >>> cloud.frame, cloud.points.shape[1], cloud.intensity.dtype, cloud.color.shape[1]
    ('camera', 3, dtype('uint16'), 3)
    >>> bool(np.all(cloud.points[:, 2] > 0)), len(cloud) == np.isfinite(cloud.depth).sum()
    (True, True)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .camera import Intrinsics, NoiseModel
from .capture import Capture
from .errors import CaptureError, RegionError
from .filters import filter_capture
from .outline import FrameOutline
from .transforms import apply, check_transform

__all__ = [
    "PointCloud",
    "capture_cloud",
    "read_outline",
    "region_mask",
    "IR_TO_INTENSITY",
    "MIN_BAND",
    "BAND_RMS",
]

#: 8-bit infrared to 16-bit LAS intensity: 255 becomes 65535.
IR_TO_INTENSITY = 257
#: A region keeps the pixels within ``max(MIN_BAND, BAND_RMS × the plane's fit RMS)`` metres
#: of its plane: the face itself, not what stands in front of it or shows through behind.
MIN_BAND = 0.010
BAND_RMS = 4.0


@dataclasses.dataclass(frozen=True, eq=False)
class PointCloud:
    """Points of a capture, one per depth pixel kept.

    points : (N, 3) float64, metres, in ``frame`` ("camera", or "project" after a transform).
    pixels : (N, 2) int32 (u, v) = (column, row) each point was deprojected from.
    depth : (H, W) float64, metres, NaN where no data: the filtered image the points came from.
    intensity : (N,) uint16, the mean left infrared there × :data:`IR_TO_INTENSITY`, or None
        when the capture has no infrared. ir_frames : how many infrared frames were averaged.
    color : (N, 3) uint8 RGB from the capture's colour image, or None when it has none.
    """

    points: np.ndarray
    pixels: np.ndarray
    depth: np.ndarray
    frame: str = "camera"
    intensity: np.ndarray | None = None
    ir_frames: int = 0
    color: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.points.shape[0])


def capture_cloud(
    capture: Capture,
    *,
    depth: np.ndarray | None = None,
    transform: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    sensor: NoiseModel | None = None,
) -> PointCloud:
    """The capture's filtered depth as points, with infrared intensity and colour.

    depth : (H, W) float64, metres, NaN = no data, already filtered; None filters the capture
        (:func:`~fv_vision.filters.filter_capture` with ``sensor``).
    transform : (4, 4) rigid camera → project matrix (metres); None keeps the camera frame.
    mask : (H, W) bool, the pixels to keep (e.g. :func:`region_mask`); None keeps all.
    Points are in row-major pixel order. Raises :class:`~fv_vision.errors.CaptureError` when
    no pixel kept has depth, :class:`~fv_vision.errors.FvError` for a transform that is not
    rigid.
    """
    if transform is not None:
        check_transform(transform, name="transform")
        transform = np.asarray(transform, np.float64)
    if depth is None:
        depth = filter_capture(capture, sensor=sensor)
    if depth.shape != capture.shape:
        raise CaptureError(
            f"{capture.source or 'capture'}: the depth image is {depth.shape}; expected "
            f"{capture.shape}, the capture's (H, W)."
        )
    keep = np.isfinite(depth)
    if mask is not None:
        keep &= _checked_mask(mask, capture.shape)
    flat = np.flatnonzero(keep)
    rows, cols = np.divmod(flat, capture.shape[1])
    if flat.size == 0:
        where = " in the regions" if mask is not None else ""
        raise CaptureError(
            f"{capture.source or 'capture'}: no pixel{where} has depth after filtering; "
            "expected a capture (and regions) with measured depth."
        )
    points = capture.intrinsics.deproject(cols, rows, depth[rows, cols])
    if transform is not None:
        points = apply(transform, points)
    intensity = None
    if capture.ir is not None:
        # The sum of the whole images, then one gather: quicker than gathering every frame.
        total = capture.ir.sum(axis=0, dtype=np.uint32).ravel()[flat]
        intensity = np.rint(total * (IR_TO_INTENSITY / capture.ir.shape[0])).astype(np.uint16)
    color = None if capture.color is None else capture.color.reshape(-1, 3)[flat]
    return PointCloud(
        points=points,
        pixels=np.stack([cols, rows], axis=-1).astype(np.int32),
        depth=depth,
        frame="camera" if transform is None else "project",
        intensity=intensity,
        ir_frames=0 if capture.ir is None else int(capture.ir.shape[0]),
        color=color,
    )


def _checked_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.shape != shape:
        raise RegionError(f"mask is {mask.dtype} {mask.shape}; expected bool {shape}.")
    return mask


def read_outline(path: str | os.PathLike, intrinsics: Intrinsics) -> FrameOutline:
    """An outline JSON (``fv extract --json``, DESIGN.md) as a :class:`FrameOutline` whose
    pixel loops are its corners projected through ``intrinsics``.

    Raises :class:`~fv_vision.errors.RegionError` naming the file and the field.

    Example:
        >>> read_outline("none.json", None)
        Traceback (most recent call last):
        ...
        fv_vision.errors.RegionError: none.json: no such file; expected an outline JSON (fv extract --json).
    """
    path = Path(path)
    if not path.is_file():
        raise RegionError(f"{path}: no such file; expected an outline JSON (fv extract --json).")
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise RegionError(f"{path}: cannot be read ({error.strerror}).") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise RegionError(f"{path}: is not JSON ({error}).") from None
    if not isinstance(payload, dict) or "outer" not in payload:
        raise RegionError(f'{path}: has no "outer"; expected an outline JSON (fv extract --json).')
    if payload.get("frame", "camera") != "camera" or payload.get("units", "m") != "m":
        raise RegionError(
            f"{path}: is in frame {payload.get('frame')!r}, units {payload.get('units')!r}; "
            'expected "camera" and "m", as fv extract writes.'
        )
    holes = payload.get("holes", [])
    if not isinstance(holes, list):
        raise RegionError(f'{path}: "holes" is not a list of loops of [x, y, z].')
    outer = _loop(payload["outer"], path, '"outer"')
    holes = [_loop(hole, path, f'"holes"[{i}]') for i, hole in enumerate(holes)]
    plane = payload.get("plane")
    try:
        normal = np.array(plane["normal"], np.float64).reshape(3)
        d, rms = float(plane["d"]), float(plane.get("rms", 0.0))
    except (TypeError, KeyError, ValueError):
        raise RegionError(
            f'{path}: "plane" is not {{"normal": [nx, ny, nz], "d": d, "rms": r}}.'
        ) from None
    if not (np.isfinite(normal).all() and np.isfinite(d) and np.linalg.norm(normal) > 0.5):
        raise RegionError(f'{path}: "plane" has no finite unit normal and offset d.')
    if not (math.isfinite(rms) and rms >= 0):
        raise RegionError(f'{path}: "plane" "rms" is {rms}; expected metres >= 0.')
    seed = payload.get("seed", [0, 0])
    pixels = payload.get("pixels", 0)
    return FrameOutline(
        outer=outer,
        holes=tuple(holes),
        outer_px=intrinsics.project(outer),
        holes_px=tuple(intrinsics.project(hole) for hole in holes),
        normal=normal / np.linalg.norm(normal),
        d=d,
        rms=rms,
        seed=(int(seed[0]), int(seed[1])),
        pixels=int(pixels),
    )


def _loop(value: object, path: Path, field: str) -> np.ndarray:
    try:
        loop = np.array(value, np.float64)
    except (TypeError, ValueError):
        loop = np.empty((0,))
    if loop.ndim != 2 or loop.shape[1] != 3 or len(loop) < 3 or not np.isfinite(loop).all():
        raise RegionError(
            f"{path}: {field} is not a loop of three or more [x, y, z] points (metres)."
        )
    if not (loop[:, 2] > 0).all():
        raise RegionError(
            f"{path}: {field} has corners at z <= 0, behind the camera; expected camera-frame "
            "corners in front of it."
        )
    return loop


def region_mask(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    outlines: Sequence[FrameOutline],
    *,
    band: float | None = None,
) -> np.ndarray:
    """The pixels of the measured regions: (H, W) bool.

    depth : (H, W) float64, metres, NaN = no data (the filtered image). A pixel belongs to an
    outline when its centre lies inside the outer loop as the image shows it (``outer_px``),
    outside every hole, and its deprojected point lies within ``band`` metres of the outline's
    plane (default ``max(MIN_BAND, BAND_RMS × rms)``, per outline). The union over outlines.

    Example: a square outline 1 m away, on a flat depth image at 1 m.

        >>> cam = Intrinsics(width=40, height=30, fx=40.0, fy=40.0, ppx=20.0, ppy=15.0)
        >>> square = np.array([[-0.1, -0.1, 1], [0.1, -0.1, 1], [0.1, 0.1, 1], [-0.1, 0.1, 1]])
        >>> outline = FrameOutline(square, (), cam.project(square), (), [0, 0, -1], 1.0, 0.0,
        ...                        (20, 15), 64)
        >>> int(region_mask(np.ones((30, 40)), cam, [outline]).sum())    # 9 x 9 centres
        81
    """
    if band is not None and not (math.isfinite(band) and band > 0):
        raise RegionError(f"band {band}: expected a positive distance in metres.")
    height, width = intrinsics.shape
    selected = np.zeros((height, width), bool)
    rows, cols = np.nonzero(np.isfinite(depth))
    points = intrinsics.deproject(cols, rows, depth[rows, cols])
    for outline in outlines:
        inside = np.zeros((height, width), np.uint8)
        _fill(inside, outline.outer_px, 1)
        for hole in outline.holes_px:
            _fill(inside, hole, 0)
        limit = band if band is not None else max(MIN_BAND, BAND_RMS * outline.rms)
        near = np.abs(points @ outline.normal + outline.d) <= limit
        keep = near & (inside[rows, cols] == 1)
        selected[rows[keep], cols[keep]] = True
    return selected


# Sub-pixel vertices for cv2.fillPoly: 8 fractional bits.
_SHIFT = 8
_MAX_PX = 2 ** (31 - _SHIFT - 1)


def _fill(image: np.ndarray, loop_px: np.ndarray, value: int) -> None:
    loop_px = np.asarray(loop_px, np.float64)
    if not (np.abs(loop_px) < _MAX_PX).all():
        raise RegionError(
            "an outline corner projects more than 4 million pixels off the image; expected an "
            "outline of a face this camera sees."
        )
    vertices = np.rint(loop_px * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(image, [vertices.reshape(-1, 1, 2)], value, lineType=cv2.LINE_8, shift=_SHIFT)
