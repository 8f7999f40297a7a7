"""Outlines on real RealSense frames, and reading their PNG folders (colour beside depth).

The frames are ``../shared/data/depth/realsense_d4xx_box_floor/{f1,f4,f7,f9}``: cardboard
boxes on a floor before a wall, one 640x480 frame each. The seeds were picked on each
folder's ``color_reference.png`` and checked on the depth; ``SURFACES`` says what they are on.
"""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest
from conftest import shared_data

from fv_vision.capture import load_capture
from fv_vision.errors import CaptureError, FvWarning
from fv_vision.filters import filter_capture
from fv_vision.outline import OutlineOptions, _lateral_noise, extract_outline
from fv_vision.plane import grow_plane

FRAMES = "depth/realsense_d4xx_box_floor"

# (frame, seed (u, v), surface, kind, most corners): a box face has 4 corners, 5 where one
# is hidden; a wall or floor a handful, more where its far edge runs along the things that
# stand on it (f7's floor reaches the chair's legs, two boxes and a tub: 14).
SURFACES = (
    ("f1", (300, 300), "Instant Pot box, front face (cut by the boxes before it)", "box", 5),
    ("f4", (290, 200), "Instant Pot box, right face (bag on top)", "box", 5),
    ("f9", (400, 270), "box with the numbered sheet, front face", "box", 5),
    ("f9", (30, 250), "tall box at the left, face (cut by the image border)", "box", 5),
    ("f1", (300, 460), "floor before the boxes (grazing)", "floor", 8),
    ("f4", (320, 420), "floor (grazing, to the image border)", "floor", 12),
    ("f7", (320, 420), "floor (grazing, to the image border)", "floor", 16),
    ("f1", (200, 100), "wall behind the boxes", "wall", 8),
    ("f7", (40, 100), "lit wall at the left", "wall", 8),
    ("f9", (200, 40), "wall behind the boxes", "wall", 8),
)
# A box face and the floor it stands on, in one frame.
PERPENDICULAR = (("f4", (290, 200), (320, 420)),)


def _frame(name: str):
    capture = load_capture(shared_data(f"{FRAMES}/{name}"))
    return capture, filter_capture(capture)


def _outline(frame: str, seed):
    capture, depth = _frame(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)  # floors and walls reach the image border
        region = grow_plane(depth, capture.intrinsics, seed)
    outline = extract_outline(region, capture.intrinsics)
    noise = _lateral_noise(
        region.mask, capture.intrinsics, region.normal, region.d, region.rms, OutlineOptions()
    )
    return region, outline, noise


@pytest.mark.parametrize(("frame", "seed", "surface", "kind", "most"), SURFACES)
def test_real_surface_outline(frame, seed, surface, kind, most):
    region, outline, noise = _outline(frame, seed)
    assert 3 <= len(outline.outer) <= most, surface
    if kind == "box":
        assert len(outline.outer) >= 4 and outline.holes == (), surface
    # Every corner lies on the region's boundary: within the lateral noise of its edges
    # (the closing radius, half the tolerance, plus the tolerance; at least 12 px) of a
    # boundary pixel of the mask.
    mask = np.pad(region.mask, 1).view(np.uint8)  # the image border is a boundary too
    rim = (mask & ~cv2.erode(mask, np.ones((3, 3), np.uint8)).astype(bool))[1:-1, 1:-1]
    v, u = np.nonzero(rim)
    for corner in (outline.outer_px, *outline.holes_px):
        gap = np.hypot(u[None, :] - corner[:, :1], v[None, :] - corner[:, 1:]).min(axis=1)
        assert gap.max() <= max(12.0, 1.5 * noise), (surface, gap.round(1).tolist())


@pytest.mark.parametrize(("frame", "box", "floor"), PERPENDICULAR)
def test_box_face_stands_perpendicular_on_the_floor(frame, box, floor):
    _, box_outline, _ = _outline(frame, box)
    floor_region, _, _ = _outline(frame, floor)
    angle = np.degrees(np.arccos(abs(float(box_outline.normal @ floor_region.normal))))
    assert abs(angle - 90.0) <= 1.0


def test_png_folder_reads_the_colour_beside_the_depth():
    folder = shared_data(f"{FRAMES}/f4")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        capture = load_capture(folder)
    assert capture.frames == 1 and capture.shape == (480, 640)
    bgr = cv2.imread(str(folder / "color_reference.png"), cv2.IMREAD_COLOR)
    assert np.array_equal(capture.color, bgr[:, :, ::-1])


def _folder(tmp_path, *images):
    folder = tmp_path / "scan"
    folder.mkdir(parents=True)
    meta = {"fx": 30.0, "fy": 30.0, "ppx": 16.0, "ppy": 12.0, "depth_scale": 0.001}
    (folder / "intrinsics.json").write_text(json.dumps(meta))
    for name, image in images:
        cv2.imwrite(str(folder / name), image)
    return folder


DEPTH = np.full((24, 32), 1500, np.uint16)
BGR = np.zeros((24, 32, 3), np.uint8)
BGR[..., 0] = 200  # blue in OpenCV's order


def test_png_folder_colour_kinds(tmp_path):
    for index, color in enumerate((BGR, np.dstack([BGR, np.full((24, 32), 255, np.uint8)]))):
        folder = _folder(
            tmp_path / str(index), ("0.png", DEPTH), ("1.png", DEPTH), ("rgb.png", color)
        )
        capture = load_capture(folder)
        assert capture.frames == 2 and capture.color.shape == (24, 32, 3)
        assert capture.color[0, 0].tolist() == [0, 0, 200]  # RGB
    gray = _folder(tmp_path / "gray", ("0.png", DEPTH), ("g.png", np.full((24, 32), 7, np.uint8)))
    assert load_capture(gray).color[0, 0].tolist() == [7, 7, 7]


def test_png_folder_leaves_other_images_out_with_one_warning(tmp_path):
    small = np.zeros((12, 16, 3), np.uint8)
    folder = _folder(tmp_path, ("0.png", DEPTH), ("rgb.png", BGR), ("thumb.png", small))
    with pytest.warns(FvWarning, match="thumb.png") as caught:
        capture = load_capture(folder)
    assert len(caught) == 1 and capture.color is not None
    two = _folder(tmp_path / "two", ("0.png", DEPTH), ("a.png", BGR), ("b.png", BGR))
    with pytest.warns(FvWarning, match="a.png.*b.png") as caught:
        capture = load_capture(two)
    assert len(caught) == 1 and capture.color is None and capture.frames == 1


def test_png_folder_without_depth_is_refused(tmp_path):
    folder = _folder(tmp_path, ("rgb.png", BGR))
    with pytest.raises(CaptureError, match="rgb.png.*16-bit single-channel depth"):
        load_capture(folder)
