"""Captures as a folder of 16-bit depth PNGs with an ``intrinsics.json``.

The depth frames are the folder's 16-bit single-channel PNGs. An 8-bit PNG of their size
(RGB, RGBA or grey) is the colour aligned to depth when it is the only one, as RealSense
exports and datasets keep a colour image beside the depth for a person to pick seeds on;
any other PNG is left out with one :class:`~fv_vision.errors.FvWarning` naming it. An
``ir/`` subfolder holds the left infrared frames: an 8-bit single-channel PNG of the depth
size for each depth PNG, with the same name, read in the depth frames' order.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from ..errors import CaptureError, FvWarning
from ._capture import INTRINSICS_JSON, Capture, make_intrinsics

_IR_FOLDER = "ir"


def load_png_folder(folder: Path, limit: int | None) -> Capture:
    meta = _read_intrinsics_json(folder / INTRINSICS_JSON)
    pngs = sorted((p for p in folder.iterdir() if p.suffix.lower() == ".png"), key=_natural_key)
    if not pngs:
        raise CaptureError(f"{folder}: the folder has no .png files; expected 16-bit depth PNGs.")
    images = [(png, _read_png(png)) for png in pngs]
    depth = [(png, image) for png, image in images if _is_depth(image)]
    if not depth:
        raise CaptureError(
            f"{folder}: none of its PNGs ({_kinds(images)}) is a 16-bit single-channel depth "
            "PNG; expected at least one."
        )
    first_png, first = depth[0][0], depth[0][1].shape
    for png, frame in depth:
        if frame.shape != first:
            raise CaptureError(
                f"{png}: the image is {frame.shape[1]}x{frame.shape[0]} but {first_png.name} is "
                f"{first[1]}x{first[0]}; expected depth PNGs of one size."
            )
    color = _aligned_color(folder, [(p, i) for p, i in images if not _is_depth(i)], first)
    frames = [image for _, image in depth[:limit]]
    ir = _infrared(folder / _IR_FOLDER, [png for png, _ in depth], limit, first)
    height, width = first
    declared = (meta.get("width", width), meta.get("height", height))
    if declared != (width, height):
        raise CaptureError(
            f"{folder / INTRINSICS_JSON}: the intrinsics are for {declared[0]}x{declared[1]} but "
            f"the PNGs are {width}x{height}; expected intrinsics for this image size."
        )
    coeffs = tuple(meta.get("coeffs", (0.0,) * 5))
    cam = make_intrinsics(
        folder / INTRINSICS_JSON, width=width, height=height,
        fx=meta["fx"], fy=meta["fy"], ppx=meta["ppx"], ppy=meta["ppy"],
        model=meta.get("model", "brown_conrady" if any(coeffs) else "none"), coeffs=coeffs,
    )  # fmt: skip
    return Capture(
        depth=np.stack(frames),
        depth_scale=meta["depth_scale"],
        intrinsics=cam,
        color=color,
        ir=ir,
        device=meta.get("device"),
        source=str(folder),
    )


def _is_depth(image: np.ndarray) -> bool:
    return image.dtype == np.uint16 and image.ndim == 2


def _is_color(image: np.ndarray, shape: tuple[int, int]) -> bool:
    channels = 1 if image.ndim == 2 else image.shape[2]
    return image.dtype == np.uint8 and channels in (1, 3, 4) and image.shape[:2] == shape


def _aligned_color(folder: Path, others: list, shape: tuple[int, int]) -> np.ndarray | None:
    """The one 8-bit PNG of the depth size as (H, W, 3) uint8 RGB, warning of the rest."""
    colors = [(png, image) for png, image in others if _is_color(image, shape)]
    color = None
    if len(colors) == 1:
        png, image = colors[0]
        others = [(p, i) for p, i in others if p != png]
        if image.ndim == 2:
            color = np.ascontiguousarray(np.repeat(image[:, :, None], 3, axis=2))
        else:
            color = np.ascontiguousarray(image[:, :, 2::-1])  # OpenCV reads BGR(A)
    if others:
        warnings.warn(
            f"{folder}: {_kinds(others)} left out; expected 16-bit single-channel depth PNGs "
            "and at most one 8-bit colour PNG of their size.",
            FvWarning,
            stacklevel=4,
        )
    return color


def _infrared(
    ir_folder: Path, depth: list[Path], limit: int | None, shape: tuple[int, int]
) -> np.ndarray | None:
    """The infrared PNGs named like the first ``limit`` depth PNGs, (M, H, W) uint8, in their
    order; None without an ``ir/`` folder. Its PNGs must be named like all the depth PNGs."""
    if not ir_folder.is_dir():
        return None
    names = {p.name for p in ir_folder.iterdir() if p.suffix.lower() == ".png"}
    depth_names = [png.name for png in depth]
    missing = [name for name in depth_names if name not in names]
    if missing:
        raise CaptureError(
            f"{ir_folder}: has no infrared PNG for {_listing(missing)}; expected one of the "
            "same name for every depth PNG."
        )
    extra = sorted(names - set(depth_names), key=lambda name: _natural_key(Path(name)))
    if extra:
        raise CaptureError(
            f"{ir_folder}: {_listing(extra)} match no depth PNG; expected infrared PNGs named "
            "like the depth PNGs."
        )
    frames = []
    for name in depth_names[:limit]:
        png = ir_folder / name
        image = _read_png(png)
        if image.dtype != np.uint8 or image.ndim != 2:
            raise CaptureError(
                f"{png}: the infrared image is {_kind(image)}; expected an 8-bit "
                "single-channel PNG."
            )
        if image.shape != shape:
            raise CaptureError(
                f"{png}: the infrared image is {image.shape[1]}x{image.shape[0]} but the depth "
                f"PNGs are {shape[1]}x{shape[0]}; expected infrared of the depth size, "
                "pixel-aligned with it."
            )
        frames.append(image)
    return np.stack(frames)


def _listing(names: list[str], shown: int = 5) -> str:
    """'a.png, b.png and 3 more' for messages."""
    if len(names) <= shown:
        return ", ".join(names)
    return f"{', '.join(names[:shown])} and {len(names) - shown} more"


def _kinds(images: list) -> str:
    """'a.png (8-bit, 3 channels, 32x24), b.png (...)' for messages."""
    return ", ".join(f"{png.name} ({_kind(image)})" for png, image in images)


def _kind(image: np.ndarray) -> str:
    """'8-bit, 3 channels, 32x24' for messages."""
    channels = 1 if image.ndim == 2 else image.shape[2]
    plural = "" if channels == 1 else "s"
    bits = image.dtype.itemsize * 8
    return f"{bits}-bit, {channels} channel{plural}, {image.shape[1]}x{image.shape[0]}"


def _read_intrinsics_json(path: Path) -> dict:
    if not path.is_file():
        raise CaptureError(
            f"{path.parent}: the folder has no {INTRINSICS_JSON}; expected one with fx, fy, ppx, "
            "ppy and depth_scale beside the depth PNGs."
        )
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CaptureError(f"{path}: cannot be read as JSON ({error}).") from None
    if not isinstance(meta, dict):
        raise CaptureError(f"{path}: expected a JSON object with fx, fy, ppx, ppy and depth_scale.")
    for key in ("fx", "fy", "ppx", "ppy", "depth_scale"):
        if not _is_number(meta.get(key)):
            raise CaptureError(f"{path}: {key!r} is {meta.get(key)!r}; expected a number.")
        meta[key] = float(meta[key])
    for key in ("width", "height"):
        if key in meta and not (isinstance(meta[key], int) and not isinstance(meta[key], bool)):
            raise CaptureError(f"{path}: {key!r} is {meta[key]!r}; expected an integer (pixels).")
    coeffs = meta.get("coeffs", [0.0] * 5)
    if not (isinstance(coeffs, list) and len(coeffs) == 5 and all(map(_is_number, coeffs))):
        raise CaptureError(f"{path}: 'coeffs' is {coeffs!r}; expected a list of 5 numbers.")
    for key in ("model", "device"):
        if key in meta and not isinstance(meta[key], str):
            raise CaptureError(f"{path}: {key!r} is {meta[key]!r}; expected text.")
    return meta


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)


def _natural_key(path: Path) -> list:
    # Numbers in names compare as numbers, so frame_2.png comes before frame_10.png.
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _read_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CaptureError(f"{path}: cannot be read as a PNG image; expected a 16-bit depth PNG.")
    return image
