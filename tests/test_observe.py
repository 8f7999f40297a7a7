"""``fv_vision.observe.depth_at``: the depth of the surface at a sub-pixel, on known planes.

Each image is rendered from planes ``n · p = d`` in the camera frame, so the true depth at any
sub-pixel is ``d / (n · ray(u, v))``; the answer must match it to a physical tolerance: 1 µm
on a noise-free image (rounding only), 1 mm on one with the noise of a filtered D455 image.
"""

from __future__ import annotations

import numpy as np
import pytest

from fv_vision.camera import D455
from fv_vision.errors import FvError, SeedError
from fv_vision.observe import depth_at
from fv_vision.sim import d455_intrinsics

CAM = d455_intrinsics()  # 848 x 480
#: A wall 1.5 m away along its normal, turned 30° about the camera's y axis and tilted 10°
#: about its x axis.
TILTED = (np.array([-np.sin(np.radians(30)), -np.sin(np.radians(10)), 1.0]), 1.5)
#: Rounding only: far below any depth camera's noise.
EXACT = 1e-6
#: A filtered D455 image at 1.7 m has about 2 mm of noise per pixel (a third of one frame's);
#: the fit over the window averages it down to a few tenths of a millimetre.
NOISY = 0.001


def plane_depth(plane, u, v) -> np.ndarray:
    """The exact depth of the plane ``(n, d)`` (n · p = d) at pixels (u, v), metres."""
    normal, d = plane
    unit = normal / np.linalg.norm(normal)
    return d / (CAM.rays(np.asarray(u, np.float64), np.asarray(v, np.float64)) @ unit)


def render(*planes, where=None) -> np.ndarray:
    """(H, W) float64 metres: the first plane, the second where ``where`` (a mask) holds."""
    v, u = np.mgrid[0 : CAM.height, 0 : CAM.width]
    depth = plane_depth(planes[0], u, v)
    if where is not None:
        depth = np.where(where(u, v), plane_depth(planes[1], u, v), depth)
    return depth


@pytest.mark.parametrize("pixel", [(424.0, 240.0), (100.3, 80.6), (700.75, 400.25), (0.0, 479.0)])
def test_a_tilted_plane_gives_its_exact_depth_at_a_subpixel(pixel):
    depth = render(TILTED)
    assert np.ptp(depth) > 0.5  # really tilted: half a metre across the image
    assert depth_at(depth, *pixel, CAM) == pytest.approx(plane_depth(TILTED, *pixel), abs=EXACT)


def test_a_nan_hole_at_the_pixel_takes_the_plane_around_it():
    depth = render(TILTED)
    depth[239:242, 299:302] = np.nan  # no data at the pixel and around it
    depth[200, 300] = 0.0  # and a zero, no data too, elsewhere in the window
    assert depth_at(depth, 300.2, 240.4, CAM) == pytest.approx(
        plane_depth(TILTED, 300.2, 240.4), abs=EXACT
    )


def test_a_noisy_plane_gives_its_depth_to_a_millimetre():
    rng = np.random.default_rng(7)
    depth = render(TILTED)
    depth += rng.normal(0.0, 1.0, depth.shape) * D455.depth_rms(depth, CAM.fx) / 3.0
    for u, v in [(424.0, 240.0), (100.3, 80.6), (700.75, 400.25)]:
        assert abs(depth_at(depth, u, v, CAM) - plane_depth(TILTED, u, v)) < NOISY


#: A board 0.7 m in front of the tilted wall, turned the other way, its right edge between
#: columns 402 and 403.
BOARD = (np.array([np.sin(np.radians(20)), 0.0, 1.0]), 0.9)


def board_left_of_403(u, v):
    return u <= 402


@pytest.mark.parametrize(
    "pixel, surface",
    [((403.0, 240.0), TILTED), ((403.3, 120.8), TILTED), ((402.0, 240.0), BOARD)],
)
def test_a_depth_edge_next_to_the_pixel_takes_the_pixels_own_surface(pixel, surface):
    depth = render(TILTED, BOARD, where=board_left_of_403)
    assert plane_depth(TILTED, *pixel) - plane_depth(BOARD, *pixel) > 0.5  # a real edge
    assert depth_at(depth, *pixel, CAM) == pytest.approx(plane_depth(surface, *pixel), abs=EXACT)


def test_a_flying_pixel_at_the_pixel_does_not_move_it():
    depth = render(TILTED)
    depth[240, 424] += 0.3  # halfway to a surface behind
    assert depth_at(depth, 424.0, 240.0, CAM) == pytest.approx(
        plane_depth(TILTED, 424.0, 240.0), abs=EXACT
    )


def test_a_pixel_outside_the_image_or_without_depth_around_it_is_refused():
    depth = render(TILTED)
    with pytest.raises(SeedError, match=r"pixel \(848\.5, 3\) is outside the 848x480"):
        depth_at(depth, 848.5, 3.0, CAM)
    depth[:, :40] = np.nan
    with pytest.raises(SeedError, match=r"pixel \(10, 60\) has depth at only 0 pixels"):
        depth_at(depth, 10.0, 60.0, CAM)


def test_arguments_of_the_wrong_kind_are_refused_by_name():
    depth = render(TILTED)
    with pytest.raises(FvError, match="depth_at: depth is uint16"):
        depth_at(depth.astype(np.uint16), 1.0, 1.0, CAM)
    with pytest.raises(FvError, match="expected the Intrinsics of that image"):
        depth_at(depth[:100], 1.0, 1.0, CAM)
    with pytest.raises(FvError, match="depth_at: radius is 0"):
        depth_at(depth, 1.0, 1.0, CAM, radius=0)


def test_the_depth_image_is_not_changed():
    depth = render(TILTED)
    depth[240, 424] = np.nan
    before = depth.copy()
    depth_at(depth, 424.0, 240.0, CAM)
    np.testing.assert_array_equal(depth, before)
