"""Stake markers: AprilTag 36h11 tags found in the infrared with sub-pixel centres, and the 3D
point each marks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fv_vision import sim
from fv_vision.camera import D455, Intrinsics
from fv_vision.errors import FvError, StakeError
from fv_vision.filters import filter_capture
from fv_vision.markers import find_markers, marker_point

# 424 x 240 (fx = 214 px): a 15 cm tag has 4.5 px a cell at 0.9 m and 3.6 px at 1.1 m, the
# sizes the method is made for (3.5 px a cell is a 15 cm tag at 2.3 m on a D455 at 848 x 480).
CAM = sim.d455_intrinsics(424, 240)
# The centre error the method is held to at >= 3.5 px a cell, px RMS.
CENTRE_RMS = 0.3


def shot(targets, markers, **options):
    arguments = {"frames": 1, "intrinsics": CAM, "wall_distance": 2.5} | options
    return sim.simulate_scene([], targets=targets, markers=markers, **arguments)


def centre_errors(scene, found) -> np.ndarray:
    """(K,) px: each found marker's centre against the truth of the target with its id."""
    truth = {marker: k for k, marker in enumerate(scene.markers)}
    return np.array(
        [np.hypot(*(m.centre - scene.target_pixels[truth[m.id]])) for m in found], np.float64
    )


FOUR = [[-0.3, -0.17, 0.9], [0.3, -0.17, 1.0], [-0.3, 0.2, 1.1], [0.3, 0.19, 0.95]]


@pytest.mark.parametrize("noise", [False, True], ids=["noiseless", "noisy"])
def test_tags_are_found_with_their_ids_and_centres_within_a_fraction_of_a_pixel(noise):
    scene = shot(FOUR, [3, 141, 0, 586], noise=noise, seed=5)
    found = find_markers(scene.capture.ir[0])
    assert [m.id for m in found] == [0, 3, 141, 586]
    errors = centre_errors(scene, found)
    assert math.sqrt(np.mean(errors**2)) < CENTRE_RMS / 3
    assert errors.max() < CENTRE_RMS / 2
    for marker in found:
        k = scene.markers.index(marker.id)
        np.testing.assert_allclose(marker.corners, scene.tag_pixels[k], atol=CENTRE_RMS / 2)
        assert marker.corners.shape == (4, 2) and marker.corners.dtype == np.float64
        assert 0 < marker.sigma < CENTRE_RMS


def test_the_centre_is_where_the_diagonals_cross_not_the_mean_of_the_corners():
    # Turned 50 degrees, the tag's far half is smaller: the corners' mean is off its centre.
    yaw = math.radians(50)
    scene = shot([[0.0, 0.0, 0.9]], [17], marker_normals=[math.sin(yaw), 0, -math.cos(yaw)])
    (marker,) = find_markers(scene.capture.ir[0])
    truth = scene.target_pixels[0]
    assert np.hypot(*(marker.corners.mean(axis=0) - truth)) > 0.5
    assert np.hypot(*(marker.centre - truth)) < 0.1


def test_a_tilted_plate_is_found_with_its_centre():
    # A surveyor's plate turned 30 degrees about its vertical, and one tipped back 30 degrees.
    turn, tip = math.radians(30), math.radians(30)
    normals = [[math.sin(turn), 0, -math.cos(turn)], [0, -math.sin(tip), -math.cos(tip)]]
    scene = shot([[-0.2, 0.0, 1.0], [0.2, 0.0, 1.0]], [8, 9], marker_normals=normals, seed=2)
    found = find_markers(scene.capture.ir[0])
    assert [m.id for m in found] == [8, 9]
    assert centre_errors(scene, found).max() < CENTRE_RMS / 2


def test_the_corners_follow_the_pixel_convention_of_the_project():
    # Tag 5 printed 6 px a cell, its black square's top-left pixel at column 30, row 20 and
    # blurred: the square's edges are the pixel boundaries, at -0.5 px from those pixels'
    # centres, since the centre of the top-left pixel is (0, 0).
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    tag = cv2.aruco.generateImageMarker(dictionary, 5, 48, borderBits=1)
    image = np.full((120, 160), 230, np.uint8)
    image[20:68, 30:78] = np.where(tag > 127, 230, 20)
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    (marker,) = find_markers(image)
    expected = np.array([[29.5, 19.5], [77.5, 19.5], [77.5, 67.5], [29.5, 67.5]])
    np.testing.assert_allclose(marker.corners, expected, atol=0.02)
    np.testing.assert_allclose(marker.centre, [53.5, 43.5], atol=0.02)


def test_a_colour_image_is_converted_and_ids_limit_what_is_kept():
    scene = shot(FOUR[:2], [21, 22])
    rgb = np.repeat(scene.capture.ir[0][..., None], 3, axis=2)
    assert [m.id for m in find_markers(rgb)] == [21, 22]
    assert [m.id for m in find_markers(rgb, ids=[22, 400])] == [22]
    assert find_markers(rgb, ids=[]) == ()


def test_a_tag_too_small_or_cut_by_the_border_is_not_found():
    # At 4 m a 15 cm tag has 1 px a cell here; the other is half out of the image.
    scene = shot([[0.0, 0.0, 4.0], [1.0, 0.0, 1.0]], [1, 2], wall_distance=5.0)
    assert find_markers(scene.capture.ir[0]) == ()
    assert find_markers(np.zeros((50, 60), np.uint8)) == ()


def test_the_same_id_twice_is_refused_naming_the_id_and_both_places():
    scene = shot(FOUR[:2], [7, 7])
    with pytest.raises(StakeError, match=r"^marker 7 is in the image twice, at pixels \(\d"):
        find_markers(scene.capture.ir[0])
    assert [m.id for m in find_markers(scene.capture.ir[0], ids=[8])] == []


@pytest.mark.parametrize(
    "image, message",
    [
        (np.zeros((10, 10), np.float32), "image is float32"),
        (np.zeros((10, 10, 4), np.uint8), r"image is uint8 \(10, 10, 4\)"),
        ([[0, 1]], "image is list"),
    ],
)
def test_an_image_of_the_wrong_kind_is_one_clear_error(image, message):
    with pytest.raises(FvError, match=message):
        find_markers(image)


def test_ids_that_are_not_integers_are_refused():
    with pytest.raises(FvError, match="ids are"):
        find_markers(np.zeros((10, 10), np.uint8), ids=["7"])


# --- the 3D point -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stakes():
    """A realistic 10-frame capture of three tags (one turned 30 degrees), filtered."""
    turn = math.radians(30)
    normals = [[0, 0, -1], [math.sin(turn), 0, -math.cos(turn)], [0, 0, -1]]
    scene = shot(
        [[-0.25, -0.1, 0.9], [0.05, 0.1, 1.0], [0.3, -0.1, 1.1]],
        [11, 12, 13],
        marker_normals=normals,
        frames=10,
        seed=3,
        wall_distance=2.0,
    )
    return scene, filter_capture(scene.capture), find_markers(scene.capture.ir[0])


def test_the_point_is_the_tags_centre_within_a_few_millimetres(stakes):
    scene, depth, found = stakes
    assert [m.id for m in found] == [11, 12, 13]
    for k, marker in enumerate(found):
        point, sigma = marker_point(depth, scene.capture.intrinsics, marker, sensor=D455)
        error = np.linalg.norm(point - scene.targets[k])
        assert error < 0.003, (marker.id, error)
        # The sigma is along the ray: depth noise averaged over the tag, a millimetre or less.
        assert 0 < sigma < 0.002


@pytest.mark.parametrize("shape", ["step", "fold"])
def test_a_tag_on_depth_that_is_no_plane_is_refused(stakes, shape):
    scene, depth, found = stakes
    marker = found[0]
    # The tag's right half 5 cm further than its left (across a step), or both halves turned
    # 45 degrees away from its middle (over a fold).
    across = np.arange(depth.shape[1]) - marker.centre[0]
    extra = 0.05 * (across >= 0) if shape == "step" else 0.004 * np.abs(across)
    with pytest.raises(StakeError, match=r"^marker 11: the depth over the tag fits no plane"):
        marker_point(depth + extra, scene.capture.intrinsics, marker)


def test_a_tag_without_depth_is_refused(stakes):
    scene, depth, found = stakes
    with pytest.raises(StakeError, match=r"^marker 11: only 0 pixels inside the tag"):
        marker_point(np.full(depth.shape, np.nan), scene.capture.intrinsics, found[0])


def test_marker_point_refuses_arguments_of_the_wrong_kind(stakes):
    scene, depth, found = stakes
    other = Intrinsics(width=10, height=10, fx=10.0, fy=10.0, ppx=5.0, ppy=5.0)
    with pytest.raises(FvError, match="expected the Intrinsics of that image"):
        marker_point(depth, other, found[0])
    with pytest.raises(FvError, match="depth is uint16"):
        marker_point(np.zeros(depth.shape, np.uint16), scene.capture.intrinsics, found[0])
    with pytest.raises(FvError, match="marker is tuple"):
        marker_point(depth, scene.capture.intrinsics, (1, 2))
