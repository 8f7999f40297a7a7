"""extract_frame: the chain's options reach the plane growth."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fv_vision import sim
from fv_vision.camera import D455
from fv_vision.capture import Capture
from fv_vision.errors import FvWarning, RegionError
from fv_vision.extract import extract_frame

CAM = sim.d455_intrinsics(424, 240)


def ridge_capture(angle_deg: float, frames: int = 10) -> Capture:
    """Frames of two planes ``angle_deg`` apart meeting along a vertical line 1.5 m away."""
    u, v = np.meshgrid(np.arange(CAM.width, dtype=float), np.arange(CAM.height, dtype=float))
    rays = CAM.rays(u, v)
    half = np.radians(angle_deg / 2)
    depth = np.minimum(
        1.5 / -(rays @ [-np.sin(half), 0, -np.cos(half)]),
        1.5 / -(rays @ [np.sin(half), 0, -np.cos(half)]),
    )
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1.0, (frames, *depth.shape)) * D455.depth_rms(depth, CAM.fx)
    return Capture(np.round(1000 * (depth + noise)).astype(np.uint16), 0.001, CAM)


def test_a_region_over_a_crease_warns_and_strict_refuses():
    capture = ridge_capture(5.0)
    with pytest.warns(FvWarning, match="not one plane: its pixels lie on two planes"):
        extract_frame(capture, (200, 120))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        with pytest.raises(RegionError, match=r"seed \(200, 120\).*not one plane"):
            extract_frame(capture, (200, 120), strict=True)
