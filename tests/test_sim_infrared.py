"""The simulator's left infrared image: surfaces, printed tags on square plates, the optics, the
sensor's noise and the emitter's dots; and the plates in the depth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import ndimage

from fv_vision import sim
from fv_vision.errors import FvError

SMALL = sim.d455_intrinsics(212, 120)
HALF = sim.d455_intrinsics(424, 240)
FULL = sim.d455_intrinsics(848, 480)
STAKE = sim.SURFACES.index("stake")


def tagged(targets, markers, **options):
    arguments = {"frames": 1, "intrinsics": HALF, "noise": False, "wall_distance": 2.0}
    return sim.simulate_scene([], targets=targets, markers=markers, **arguments | options)


def wall_ir(distance: float, *, emitter: bool) -> np.ndarray:
    """(H, W) float64: the noiseless infrared of a bare wall at ``distance`` m, 848 x 480."""
    scene = sim.simulate_scene(
        [], frames=1, intrinsics=FULL, noise=False, wall_distance=distance, emitter=emitter
    )
    return scene.capture.ir[0].astype(np.float64)


# --- the infrared frames of a capture ---------------------------------------------------------


def test_a_capture_carries_infrared_frames_pixel_aligned_with_depth():
    scene = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=2, intrinsics=SMALL
    )
    ir = scene.capture.ir
    assert ir.dtype == np.uint8 and ir.shape == (sim.IR_FRAMES, 120, 212)
    # The frame's face, the wall through its hole: pine reads brighter than the grey wall.
    assert ir[0][scene.front_mask].mean() > ir[0][scene.surface == 1].mean() + 20
    one = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=2, intrinsics=SMALL, ir_frames=1
    )
    assert one.capture.ir.shape == (1, 120, 212)
    none = sim.simulate_scene([], frames=1, intrinsics=SMALL, ir_frames=0)
    assert none.capture.ir is None


def test_the_infrared_leaves_the_depth_of_a_seed_as_it_was():
    args = ([(sim.paper_frame("pentagon"), sim.pose_facing(1.2))],)
    options = {"targets": [[0.3, 0.2, 1.0]], "frames": 3, "intrinsics": SMALL, "seed": 4}
    without = sim.simulate_scene(*args, ir_frames=0, **options).capture.depth
    plain = sim.simulate_scene(*args, **options).capture.depth
    assert np.array_equal(without, plain)
    tag = sim.simulate_scene(*args, markers=[9], **options).capture.depth
    lit = sim.simulate_scene(*args, markers=[9], emitter=True, **options).capture.depth
    assert np.array_equal(tag, lit)


def test_the_same_seed_gives_the_same_infrared_and_another_seed_other_noise():
    args = ([(sim.paper_frame("square"), sim.pose_facing(1.0))],)
    options = {"targets": [[0.0, 0.0, 0.9]], "markers": [4], "frames": 1, "intrinsics": SMALL}
    first = sim.simulate_scene(*args, seed=3, **options).capture.ir
    again = sim.simulate_scene(*args, seed=3, **options).capture.ir
    other = sim.simulate_scene(*args, seed=4, **options).capture.ir
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)
    assert not np.array_equal(first[0], first[1])  # each frame has its own noise


def test_the_noise_is_shot_and_read_noise_of_the_signal():
    model = sim.InfraredModel()
    quiet = sim.simulate_scene([], frames=1, intrinsics=SMALL, noise=False, wall_distance=2.0)
    noisy = sim.simulate_scene(
        [], frames=1, intrinsics=SMALL, wall_distance=2.0, ir_frames=40, seed=1
    )
    level = float(quiet.capture.ir[0].mean())
    assert np.all(quiet.capture.ir == quiet.capture.ir[0, 0, 0])  # a flat wall, no noise
    ir = noisy.capture.ir.astype(np.float64)
    expected = math.sqrt(model.gain * level + model.read_noise**2)
    assert abs(ir.mean() - level) < 0.1
    assert abs(ir.std(axis=0).mean() / expected - 1) < 0.1


def test_an_infrared_model_with_a_bad_field_is_refused():
    with pytest.raises(FvError, match=r"^infrared blur is -1.0; expected a number >= 0\.$"):
        sim.InfraredModel(blur=-1.0)
    with pytest.raises(FvError, match="infrared subsamples is 0"):
        sim.InfraredModel(subsamples=0)


# --- tags on square plates --------------------------------------------------------------------


def test_a_plate_carries_its_tag_as_printed():
    # A tag 0.5 m away, 13 px a cell at 848 x 480: each cell's centre reads its printed bit.
    scene = tagged([[0.02, -0.01, 0.5]], [123], intrinsics=FULL)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    bits = cv2.aruco.generateImageMarker(dictionary, 123, sim.TAG_CELLS, borderBits=1) > 127
    top_left, top_right, _, bottom_left = scene.tag_pixels[0]
    cell_u = (top_right - top_left) / sim.TAG_CELLS
    cell_v = (bottom_left - top_left) / sim.TAG_CELLS
    ir = scene.capture.ir[0]
    for row in range(-1, sim.TAG_CELLS + 1):
        for column in range(-1, sim.TAG_CELLS + 1):
            u, v = top_left + (column + 0.5) * cell_u + (row + 0.5) * cell_v
            value = ir[int(round(v)), int(round(u))]
            inside = 0 <= row < sim.TAG_CELLS and 0 <= column < sim.TAG_CELLS
            white = bits[row, column] if inside else True  # the quiet zone round the tag
            assert (value > 150) if white else (value < 30), (row, column, value)


def test_the_tags_edges_are_anti_aliased_where_the_truth_puts_them():
    scene = tagged([[0.0, 0.0, 0.8]], [5])
    ir = scene.capture.ir[0].astype(np.float64)
    top_left, top_right = scene.tag_pixels[0, :2]
    columns = np.arange(int(top_left[0]) + 3, int(top_right[0]) - 2)
    rows = np.arange(int(top_left[1]) - 4, int(top_left[1]) + 3)
    profile = ir[rows][:, columns].mean(axis=1)  # across the top edge: white, then black
    middle = (profile[0] + profile[-1]) / 2
    k = int(np.flatnonzero(profile < middle)[0])
    crossing = rows[k - 1] + (profile[k - 1] - middle) / (profile[k - 1] - profile[k])
    assert abs(crossing - top_left[1]) < 0.05
    assert np.count_nonzero((profile > profile[-1] + 10) & (profile < profile[0] - 10)) >= 2


def test_the_truth_has_each_tags_corners_in_opencvs_order_and_its_centre():
    yaw = math.radians(30)
    scene = tagged(
        [[-0.2, 0.0, 1.0], [0.25, 0.05, 1.1]],
        [6, None],
        marker_normals=[[math.sin(yaw), 0, -math.cos(yaw)], [0, 0, -1]],
    )
    corners = scene.tag_corners[0]
    sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    np.testing.assert_allclose(sides, sim.TAG_SIZE, atol=1e-12)
    np.testing.assert_allclose(corners.mean(axis=0), scene.targets[0], atol=1e-12)
    pixels = scene.tag_pixels[0]
    np.testing.assert_allclose(pixels, HALF.project(corners))
    # Top-left, top-right, bottom-right, bottom-left: clockwise in the image, top-left first.
    assert pixels[0, 0] < pixels[1, 0] and pixels[0, 1] < pixels[3, 1]
    assert pixels[2, 0] > pixels[3, 0] and pixels[2, 1] > pixels[1, 1]
    # The centre's projection is where the projected diagonals cross.
    p, r = pixels[0], pixels[2] - pixels[0]
    q, s = pixels[1], pixels[3] - pixels[1]
    t = np.cross(q - p, s) / np.cross(r, s)
    np.testing.assert_allclose(p + t * r, scene.target_pixels[0], atol=1e-9)
    assert np.isnan(scene.tag_pixels[1]).all() and np.isnan(scene.marker_normals[1]).all()
    assert scene.markers == (6, None)
    np.testing.assert_allclose(scene.marker_normals[0], [math.sin(yaw), 0, -math.cos(yaw)])


def test_a_plate_is_in_the_depth_as_a_stake_on_its_plane():
    yaw = math.radians(30)
    normal = np.array([math.sin(yaw), 0, -math.cos(yaw)])
    centre = np.array([0.05, 0.02, 1.0])
    scene = tagged([centre], [2], marker_normals=[normal])
    plate = (scene.surface == STAKE) & (scene.owner == 0)
    v, u = np.nonzero(plate)
    points = HALF.rays(u, v) * scene.true_depth[plate][:, None]
    np.testing.assert_allclose((points - centre) @ normal, 0.0, atol=1e-9)
    # The plate is 1.5 tag sizes a side: its projected area, at the plate's distance.
    side = sim.TAG_SIZE * (sim.TAG_CELLS + 2 * sim.PLATE_MARGIN) / sim.TAG_CELLS
    area_px = side**2 * math.cos(yaw) * HALF.fx * HALF.fy / centre[2] ** 2
    assert abs(plate.sum() / area_px - 1) < 0.05
    assert scene.target_hidden == ("",)
    assert np.all(scene.capture.depth[0][plate] > 0)


def test_a_tag_behind_a_board_is_hidden_and_not_printed_on_it():
    board = sim.FrameShape(
        "board", np.array([[-0.3, -0.05], [0.3, -0.05], [0.3, 0.05], [-0.3, 0.05]])
    )
    scene = sim.simulate_scene(
        [(board, sim.pose_facing(0.8))],
        targets=[[0.0, 0.0, 1.2]],
        markers=[3],
        frames=1,
        intrinsics=HALF,
        noise=False,
    )
    assert scene.target_hidden == ("hidden behind object 0",)
    inner = ndimage.binary_erosion(scene.solid_mask(0), iterations=3)
    assert np.unique(scene.capture.ir[0][inner]).size == 1  # flat pine, no tag cells on it


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"markers": [1, 2]}, r"^markers has 2 entries; expected one per target \(1\)\.$"),
        ({"markers": [587]}, r"^markers\[0\] is 587; expected an AprilTag 36h11 id from 0 to 586"),
        ({"markers": [True]}, r"^markers\[0\] is True"),
        ({"markers": [1], "tag_size": 0.0}, r"^tag_size is 0.0; expected metres > 0\.$"),
        ({"markers": [1], "marker_normals": [0, 0, 1]}, r"expected a plate facing the camera"),
        ({"markers": [1], "marker_normals": [0, 1, 0]}, r"expected a plate standing upright"),
        ({"markers": [1], "marker_normals": [[0, 0, -1]] * 2}, r"^marker_normals have shape"),
        ({"ir_frames": -1}, r"^ir_frames is -1; expected an integer from 0 to 300\.$"),
        ({"ir_frames": 301}, r"^ir_frames is 301"),
        ({"infrared": "bright"}, r"^infrared is str; expected an InfraredModel or None\.$"),
    ],
)
def test_bad_marker_and_infrared_arguments_are_one_clear_error(kwargs, message):
    arguments = {"targets": [[0.0, 0.0, 1.0]], "intrinsics": SMALL, "frames": 1} | kwargs
    with pytest.raises(FvError, match=message):
        sim.simulate_scene([], **arguments)


# --- the emitter ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dots():
    """The emitter's dots alone on a bare wall at 1.5 m and at 3 m (on minus off)."""
    return {z: wall_ir(z, emitter=True) - wall_ir(z, emitter=False) for z in (1.5, 3.0)}


def test_the_emitter_throws_dots_a_few_pixels_apart(dots):
    near = dots[1.5]
    peaks = (near == ndimage.maximum_filter(near, 3)) & (near > 5)
    pitch_px = sim.InfraredModel().dot_pitch * FULL.fx
    assert abs(peaks.sum() / (FULL.width * FULL.height / pitch_px**2) - 1) < 0.1
    assert near.min() >= 0 and near.max() > 50


def test_the_dots_are_fixed_in_the_projector_and_land_on_surfaces_by_depth(dots):
    # The projector sits half the baseline right of the left imager: a wall twice as far
    # shows the same pattern shifted by the parallax, and each dot a quarter as bright.
    (du, dv), _ = cv2.phaseCorrelate(dots[1.5].astype(np.float32), dots[3.0].astype(np.float32))
    parallax = sim.D455.baseline / 2 * FULL.fx * (1 / 1.5 - 1 / 3.0)
    assert abs(abs(du) - parallax) < 0.2 and abs(dv) < 0.2
    assert abs(dots[1.5].sum() / dots[3.0].sum() - 4.0) < 0.2
    other_seed = sim.simulate_scene(
        [], frames=1, intrinsics=FULL, noise=False, wall_distance=1.5, emitter=True, seed=9
    )
    assert np.array_equal(other_seed.capture.ir[0], wall_ir(1.5, emitter=True))
