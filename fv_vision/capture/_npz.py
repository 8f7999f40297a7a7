"""Captures as compressed numpy archives (``.npz``, DESIGN.md's capture format)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from ._capture import ACCEPTED, Capture, make_intrinsics


def load_npz(path: Path, limit: int | None) -> Capture:
    try:
        with np.load(path, allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise ValueError("not an archive")
            arrays = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, AttributeError):
        # np.load gives a bare array (no context manager: TypeError) for an .npy renamed .npz.
        raise CaptureError(
            f"{path}: cannot be read as a numpy .npz archive; expected {ACCEPTED}."
        ) from None
    depth = _npz_array(arrays, path, "depth", "uint16 (N, H, W)")
    if depth.dtype != np.uint16 or depth.ndim not in (2, 3):
        raise CaptureError(
            f"{path}: key 'depth' is {depth.dtype} {depth.shape}; expected uint16 (N, H, W)."
        )
    if depth.ndim == 2:
        depth = depth[np.newaxis]
    scalars = {
        key: _npz_scalar(arrays, path, key) for key in ("depth_scale", "fx", "fy", "ppx", "ppy")
    }
    coeffs = (0.0,) * 5
    if "coeffs" in arrays:
        coeffs = tuple(_npz_numeric(arrays, path, "coeffs", (5,), "float64 (5,)"))
    model = _npz_text(arrays, path, "model")
    if model is None:
        model = "brown_conrady" if any(coeffs) else "none"
    height, width = depth.shape[1:]
    cam = make_intrinsics(
        path, width=width, height=height, model=model, coeffs=coeffs,
        **{key: scalars[key] for key in ("fx", "fy", "ppx", "ppy")},
    )  # fmt: skip
    color = None
    if "color" in arrays:
        color = arrays["color"]
        if color.dtype != np.uint8 or color.shape != (height, width, 3):
            raise CaptureError(
                f"{path}: key 'color' is {color.dtype} {color.shape}; expected uint8 "
                f"{(height, width, 3)} aligned to depth."
            )
    ir = None
    if "ir" in arrays:
        ir = arrays["ir"]
        if ir.dtype != np.uint8 or ir.ndim not in (2, 3) or ir.shape[-2:] != (height, width):
            raise CaptureError(
                f"{path}: key 'ir' is {ir.dtype} {ir.shape}; expected uint8 (N, {height}, "
                f"{width}) or ({height}, {width}), pixel-aligned with depth."
            )
        ir = np.ascontiguousarray(ir[np.newaxis] if ir.ndim == 2 else ir)
    timestamps = None
    if "timestamps" in arrays:
        timestamps = _npz_numeric(
            arrays, path, "timestamps", (depth.shape[0],), f"float64 ({depth.shape[0]},)"
        )
    frames = slice(0, limit)
    return Capture(
        depth=np.ascontiguousarray(depth[frames]),
        depth_scale=scalars["depth_scale"],
        intrinsics=cam,
        color=color,
        ir=None if ir is None else ir[frames],
        timestamps=None if timestamps is None else timestamps[frames],
        device=_npz_text(arrays, path, "device"),
        source=str(path),
    )


def _npz_array(arrays: dict, path: Path, key: str, expected: str) -> np.ndarray:
    if key not in arrays:
        raise CaptureError(f"{path}: key {key!r} is missing; expected {expected}.")
    return arrays[key]


def _npz_numeric(arrays: dict, path: Path, key: str, shape: tuple, expected: str) -> np.ndarray:
    value = _npz_array(arrays, path, key, expected)
    if value.dtype.kind not in "fiu" or value.shape != shape or not np.all(np.isfinite(value)):
        raise CaptureError(
            f"{path}: key {key!r} is {value.dtype} {value.shape}; expected finite {expected}."
        )
    return value.astype(np.float64)


def _npz_scalar(arrays: dict, path: Path, key: str) -> float:
    return float(_npz_numeric(arrays, path, key, (), "float64 scalar"))


def _npz_text(arrays: dict, path: Path, key: str) -> str | None:
    if key not in arrays:
        return None
    value = arrays[key]
    if value.dtype.kind != "U" or value.shape != ():
        raise CaptureError(
            f"{path}: key {key!r} is {value.dtype} {value.shape}; expected a text scalar."
        )
    return str(value)


def write_npz(capture: Capture, tmp: Path) -> None:
    cam = capture.intrinsics
    arrays = {
        "depth": capture.depth,
        "depth_scale": np.float64(capture.depth_scale),
        "fx": np.float64(cam.fx),
        "fy": np.float64(cam.fy),
        "ppx": np.float64(cam.ppx),
        "ppy": np.float64(cam.ppy),
        "coeffs": np.asarray(cam.coeffs, np.float64),
        "model": np.str_(cam.model),
    }
    if capture.color is not None:
        arrays["color"] = capture.color
    if capture.ir is not None:
        arrays["ir"] = capture.ir
    if capture.timestamps is not None:
        arrays["timestamps"] = np.asarray(capture.timestamps, np.float64)
    if capture.device is not None:
        arrays["device"] = np.str_(capture.device)
    with open(tmp, "wb") as stream:
        np.savez_compressed(stream, **arrays)
