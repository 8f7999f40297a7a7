"""The D455 capture simulator: its geometry is exact and its noise is what the sensor says.

Every figure here is measured on a simulated capture and compared with a value computed
independently (the sensor's depth_rms formula, a projected polygon's area, a ray-plane
intersection), so a wrong ray caster or a mis-scaled noise model fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from fv_vision import sim
from fv_vision.camera import D435, sensor_for_device
from fv_vision.errors import FvError

CAM = sim.d455_intrinsics()
SMALL = sim.d455_intrinsics(212, 120)


def board(width: float, height: float) -> sim.FrameShape:
    """A solid board with no holes, centred on the origin: a flat target filling the view."""
    x, y = width / 2, height / 2
    return sim.FrameShape("board", np.array([[-x, -y], [x, -y], [x, y], [-x, y]]))


def next_to_jump(depth: np.ndarray, step: float) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour more than ``step`` metres nearer or farther."""
    depth = np.nan_to_num(depth, nan=0.0)
    near = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        big = np.abs(np.diff(depth, axis=axis)) > step
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        near |= np.pad(big, pad)
        pad[axis] = (1, 0)
        near |= np.pad(big, pad)
    return near


def edge_lengths(ring: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)


# --- the paper's frames ---------------------------------------------------------------------


def test_square_frame_has_the_papers_dimensions():
    shape = sim.paper_frame("square")
    np.testing.assert_allclose(edge_lengths(shape.outer), 0.8)
    assert len(shape.holes) == 1
    np.testing.assert_allclose(edge_lengths(shape.holes[0]), 0.8 - 2 * 0.089)
    np.testing.assert_allclose(shape.outer.mean(axis=0), 0.0, atol=1e-12)
    assert shape.board_depth == 0.038


def test_rectangle_frame_has_a_centre_stud_and_two_holes():
    shape = sim.paper_frame("rectangle")
    np.testing.assert_allclose(sorted(edge_lengths(shape.outer)), [0.8, 0.8, 1.6, 1.6])
    assert len(shape.holes) == 2
    left, right = sorted(shape.holes, key=lambda hole: hole[:, 0].mean())
    assert math.isclose(right[:, 0].min() - left[:, 0].max(), 0.089)  # the stud
    assert math.isclose(left[:, 0].min(), -0.8 + 0.089) and math.isclose(
        right[:, 0].max(), 0.8 - 0.089
    )
    np.testing.assert_allclose(np.ptp(left[:, 1]), 0.8 - 2 * 0.089)


def test_pentagon_frame_is_regular_vertex_up_and_inset_by_a_board():
    shape = sim.paper_frame("pentagon")
    np.testing.assert_allclose(edge_lengths(shape.outer), 0.525)
    top = shape.outer[np.argmax(shape.outer[:, 1])]
    assert abs(top[0]) < 1e-12
    (hole,) = shape.holes
    # Each hole edge is parallel to an outer edge, one board face (89 mm) inside it.
    outer_lines = shapely.MultiLineString(
        [[a, b] for a, b in zip(shape.outer, np.roll(shape.outer, -1, 0), strict=True)]
    )
    for a, b in zip(hole, np.roll(hole, -1, axis=0), strict=True):
        distances = [shapely.Point(p).distance(outer_lines) for p in (a, b, (a + b) / 2)]
        np.testing.assert_allclose(distances, 0.089, rtol=1e-9)


@pytest.mark.parametrize("name", sim.PAPER_FRAMES)
def test_paper_frames_are_counter_clockwise_outside_clockwise_holes(name):
    shape = sim.paper_frame(name)
    assert shapely.LinearRing(shape.outer).is_ccw
    assert all(not shapely.LinearRing(hole).is_ccw for hole in shape.holes)
    assert shape.polygon.is_valid


def test_unknown_frame_name_is_refused():
    with pytest.raises(FvError, match="'hexagon' is not one of square, rectangle, pentagon"):
        sim.paper_frame("hexagon")


def test_frame_shape_refuses_wrong_orientation_and_crossing_holes():
    outer = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    with pytest.raises(FvError, match="outer loop is clockwise"):
        sim.FrameShape("cw", outer[::-1])
    with pytest.raises(FvError, match="hole 0 is counter-clockwise"):
        sim.FrameShape("ccw hole", outer, (outer * 0.5 + 0.25,))
    with pytest.raises(FvError, match="expected holes inside the outer loop"):
        sim.FrameShape("outside", outer, ((outer + 2)[::-1],))


# --- poses and intrinsics -------------------------------------------------------------------


def test_pose_facing_puts_the_frame_on_the_axis_facing_the_camera():
    pose = sim.pose_facing(1.5, offset=(0.1, -0.2))
    np.testing.assert_allclose(pose[:3, 3], [0.1, -0.2, 1.5])
    np.testing.assert_allclose(pose[:3, :3], np.diag([1.0, -1.0, -1.0]))


def test_positive_yaw_turns_the_right_edge_away_and_pitch_the_top_edge_closer():
    right_edge = sim.pose_facing(1.0, yaw_deg=30) @ [0.4, 0, 0, 1]
    top_edge = sim.pose_facing(1.0, pitch_deg=30) @ [0, 0.4, 0, 1]
    assert math.isclose(right_edge[2], 1.0 + 0.4 * math.sin(math.radians(30)))
    assert math.isclose(top_edge[2], 1.0 - 0.4 * math.sin(math.radians(30)))


@given(
    yaw=st.floats(-89, 89),
    pitch=st.floats(-89, 89),
    distance=st.floats(0.1, 20),
)
def test_pose_facing_is_always_a_rigid_transform(yaw, pitch, distance):
    pose = sim.pose_facing(distance, yaw_deg=yaw, pitch_deg=pitch)
    rotation = pose[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(rotation), 1.0)
    assert rotation[2, 2] < 0  # the front face (local +z) still faces the camera


def test_d455_intrinsics_are_like_a_real_unit():
    assert CAM.shape == (480, 848)
    assert math.isclose(CAM.fx, 428.0) and CAM.fx == CAM.fy
    off_centre = (CAM.ppx - (CAM.width - 1) / 2, CAM.ppy - (CAM.height - 1) / 2)
    assert 0.5 < math.hypot(*off_centre) < 5.0
    assert math.isclose(sim.d455_intrinsics(424, 240).fx, 214.0)


# --- the stereo noise -----------------------------------------------------------------------


@pytest.mark.parametrize("distance", [1.0, 2.0])
def test_depth_rms_on_a_flat_target_is_the_sensors(distance):
    target = board(4.0 * distance, 2.5 * distance)  # fills the whole view
    scene = sim.simulate_capture(
        target, sim.pose_facing(distance), frames=8, wall_distance=None, seed=1
    )
    depth = scene.capture.depth.astype(np.float64) * scene.capture.depth_scale
    error = (depth - scene.true_depth)[depth > 0]
    expected = sim.D455.depth_rms(distance, CAM.fx)
    assert math.isclose(np.sqrt(np.mean(error**2)), expected, rel_tol=0.15)
    assert abs(np.mean(error)) < 0.1 * expected  # noise, not a bias


def test_depth_rms_follows_the_sensor_baseline():
    target = board(3.0, 2.0)
    scene = sim.simulate_capture(
        target, sim.pose_facing(1.0), frames=4, sensor=D435, wall_distance=None
    )
    depth = scene.capture.depth.astype(np.float64) * 0.001
    error = (depth - scene.true_depth)[depth > 0]
    assert math.isclose(np.sqrt(np.mean(error**2)), D435.depth_rms(1.0, CAM.fx), rel_tol=0.15)


def _mean_error_rms(**options) -> tuple[float, float]:
    target = board(2.0, 1.2)
    scene = sim.simulate_capture(
        target,
        sim.pose_facing(1.0),
        frames=30,
        intrinsics=sim.d455_intrinsics(424, 240),
        wall_distance=None,
        **options,
    )
    depth = scene.capture.depth.astype(np.float64) * 0.001
    depth[depth == 0] = np.nan
    mean = np.nanmean(depth, axis=0)
    single = np.sqrt(np.nanmean((depth[0] - scene.true_depth) ** 2))
    return float(np.sqrt(np.nanmean((mean - scene.true_depth) ** 2))), float(single)


def test_temporal_mean_keeps_a_static_error():
    averaged, single = _mean_error_rms()
    # With 35 % of the variance static: sqrt(0.35 + 0.65 / 30) = 0.61 of one frame's RMS.
    assert 0.45 * single < averaged < 0.75 * single
    averaged_white, single_white = _mean_error_rms(static_fraction=0.0)
    assert averaged_white < 0.3 * single_white  # what pure temporal noise would give (0.18)


def test_noise_is_correlated_between_neighbouring_pixels():
    target = board(3.0, 2.0)
    scene = sim.simulate_capture(target, sim.pose_facing(1.0), frames=2, wall_distance=None)
    error = scene.capture.depth[0].astype(np.float64) * 0.001 - scene.true_depth
    error[scene.capture.depth[0] == 0] = np.nan
    a, b = error[:, :-1].ravel(), error[:, 1:].ravel()
    keep = np.isfinite(a) & np.isfinite(b)
    correlation = np.corrcoef(a[keep], b[keep])[0, 1]
    assert 0.5 < correlation < 0.95  # block matching shares errors; not a constant offset


def test_disparity_is_quantised_to_a_32nd_of_a_pixel():
    target = board(8.0, 5.0)
    pose = sim.pose_facing(4.0, yaw_deg=30)  # 3 to 5 m across the view
    scene = sim.simulate_capture(target, pose, frames=1, wall_distance=None, disparity_rms=0.0)
    depth = scene.capture.depth[0]
    focal_baseline = CAM.fx * sim.D455.baseline
    levels = np.unique(depth[depth > 0]) * 0.001
    steps = np.round(focal_baseline / levels * 32)
    np.testing.assert_allclose(focal_baseline / (steps / 32), levels, atol=0.0005)
    # Far away one disparity step is a depth step of z² / (32 fx b): 12 mm at 4 m.
    quantum = levels[:-1] ** 2 / (32 * focal_baseline)
    assert np.all(np.diff(levels) > 0.9 * quantum - 0.001)
    assert len(levels) > 50


# --- geometry ----------------------------------------------------------------------------------


def test_noise_free_render_is_the_geometric_depth():
    pose = sim.pose_facing(1.3, yaw_deg=25, pitch_deg=-10, offset=(0.05, 0.02))
    scene = sim.simulate_capture(sim.paper_frame("pentagon"), pose, frames=2, noise=False)
    depth = scene.capture.depth
    assert np.array_equal(depth[0], depth[1])
    v, u = np.nonzero(scene.front_mask)
    rays = CAM.rays(u.astype(float), v.astype(float))
    normal, centre = pose[:3, 2], pose[:3, 3]
    expected = (normal @ centre) / (rays @ normal)  # ray-plane intersection, z of a z=1 ray
    # Within one 1 mm depth unit: a value on a rounding tie may go either way on another CPU.
    np.testing.assert_allclose(depth[0][v, u], np.round(expected * 1000), rtol=0, atol=1)
    wall = scene.surface == sim.SURFACES.index("wall")
    assert np.all(depth[0][wall] == 2500)
    assert np.count_nonzero(depth[0]) == depth[0].size  # no dropout, no shadow


def test_front_mask_area_is_the_projected_polygon():
    shape = sim.paper_frame("square")
    scene = sim.simulate_capture(shape, sim.pose_facing(1.0), frames=1, noise=False)
    area_px = shape.area * CAM.fx * CAM.fy  # fronto-parallel at 1 m
    width_px = 0.8 * CAM.fx
    assert abs(np.count_nonzero(scene.front_mask) - area_px) < width_px


def _projected_face(scene: sim.SimCapture, camera) -> shapely.Geometry:
    rings = [camera.project(ring) for ring in (scene.truth_outer, *scene.truth_holes)]
    face = shapely.Polygon(rings[0], rings[1:]).buffer(0)
    image = shapely.box(-0.5, -0.5, camera.width - 0.5, camera.height - 0.5)
    return face.intersection(image)


@settings(max_examples=25, deadline=None)
@given(
    name=st.sampled_from(sim.PAPER_FRAMES),
    distance=st.floats(1.2, 4.0),
    yaw=st.floats(-50, 50),
    pitch=st.floats(-40, 40),
    dx=st.floats(-0.3, 0.3),
    dy=st.floats(-0.2, 0.2),
)
def test_front_mask_covers_the_projected_polygon_in_any_pose(name, distance, yaw, pitch, dx, dy):
    pose = sim.pose_facing(distance, yaw_deg=yaw, pitch_deg=pitch, offset=(dx, dy))
    scene = sim.simulate_capture(
        sim.paper_frame(name), pose, frames=1, intrinsics=SMALL, noise=False, wall_distance=6.0
    )
    face = _projected_face(scene, SMALL)
    # Sampling at pixel centres misjudges at most half a pixel across each boundary edge.
    tolerance = 0.5 * face.boundary.length + 2 * len(scene.truth_outer)
    assert abs(np.count_nonzero(scene.front_mask) - face.area) <= tolerance


@pytest.mark.parametrize(
    "name, pose",
    [
        ("square", sim.pose_facing(1.0)),
        ("pentagon", sim.pose_facing(1.2, yaw_deg=30)),
        ("rectangle", sim.pose_facing(1.8, yaw_deg=-20, pitch_deg=15)),
    ],
)
def test_truth_vertices_project_onto_the_front_face_corners(name, pose):
    shape = sim.paper_frame(name)
    scene = sim.simulate_capture(shape, pose, frames=1, noise=False)
    face = shape.polygon
    step = 4.0 / CAM.fx * pose[2, 3]  # about 4 px in the frame's plane
    for ring, truth in zip(shape.rings, (scene.truth_outer, *scene.truth_holes), strict=True):
        homogeneous = np.column_stack([ring, np.zeros(len(ring)), np.ones(len(ring))])
        np.testing.assert_allclose(truth, (homogeneous @ pose.T)[:, :3])
        for index, vertex in enumerate(ring):
            bisector = (ring[index - 1] - vertex) / np.linalg.norm(ring[index - 1] - vertex)
            following = ring[(index + 1) % len(ring)]
            bisector = bisector + (following - vertex) / np.linalg.norm(following - vertex)
            bisector /= np.linalg.norm(bisector)
            if not face.contains(shapely.Point(vertex + step * bisector)):
                bisector = -bisector
            for sign, expected in ((1, True), (-1, False)):
                local = vertex + sign * step * bisector
                point = pose @ [local[0], local[1], 0.0, 1.0]
                u, v = np.round(CAM.project(point[:3])).astype(int)
                assert scene.front_mask[v, u] == expected, (name, index, sign)


def test_a_turned_frame_shows_its_side_faces():
    shape = sim.paper_frame("square")
    side = sim.SURFACES.index("side")
    facing = sim.simulate_capture(shape, sim.pose_facing(1.5), frames=1, noise=False)
    pose = sim.pose_facing(1.5, yaw_deg=40)
    turned = sim.simulate_capture(shape, pose, frames=1, noise=False)
    assert np.count_nonzero(turned.surface == side) > 2 * np.count_nonzero(facing.surface == side)
    v, u = np.nonzero(turned.surface == side)
    depth = turned.capture.depth[0][v, u] * 0.001
    assert np.all(depth > 0)
    camera_points = CAM.deproject(u.astype(float), v.astype(float), depth)
    local = (camera_points - pose[:3, 3]) @ pose[:3, :3]
    assert np.all((local[:, 2] > -0.038 - 0.002) & (local[:, 2] < 0.002))
    boundary = shape.polygon.boundary
    distances = shapely.distance(boundary, shapely.points(local[:, :2]))
    assert np.all(distances < 0.004)  # on a board's side: within a depth quantum of an edge


# --- stereo artefacts --------------------------------------------------------------------------


def test_occlusion_shadow_is_the_band_left_of_the_frame():
    scene = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=1, noise=False, shadows=True
    )
    row = scene.capture.depth[0][round(CAM.ppy)]
    left = int(np.ceil(CAM.ppx - 0.4 * CAM.fx))  # first pixel on the frame
    right = int(np.floor(CAM.ppx + 0.4 * CAM.fx))
    width = CAM.fx * sim.D455.baseline * (1 / 1.0 - 1 / 2.5)  # disparity step frame -> wall
    zeros = np.flatnonzero(row[:left] == 0)
    assert zeros.size > 0 and zeros.max() == left - 1
    assert abs(zeros.size - width) <= 1.5
    assert np.all(row[right + 1 : right + 40] == 2500)  # nothing right of the frame


def test_realistic_capture_has_the_shadow_in_every_frame():
    scene = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.0), frames=5)
    v = round(CAM.ppy)
    left = int(np.ceil(CAM.ppx - 0.4 * CAM.fx))
    band = scene.capture.depth[:, v - 50 : v + 50, left - 20 : left - 3]
    assert np.all(band == 0)


def test_flying_pixels_sit_between_frame_and_wall_at_edges_only():
    shape = sim.paper_frame("square")
    scene = sim.simulate_capture(shape, sim.pose_facing(1.0), frames=10)
    depth = scene.capture.depth * 0.001
    between = (depth > 1.1) & (depth < 2.4)
    assert np.count_nonzero(between) > 100
    jump = next_to_jump(scene.true_depth, 0.5)
    assert np.all(jump[np.any(between, axis=0)])
    calm = sim.simulate_capture(shape, sim.pose_facing(1.0), frames=10, flying=0.0)
    calm_depth = calm.capture.depth * 0.001
    assert not np.any((calm_depth > 1.1) & (calm_depth < 2.4))


def test_dropouts_happen_at_the_given_rate_and_more_at_edges():
    target = board(4.0, 2.5)
    scene = sim.simulate_capture(
        target, sim.pose_facing(1.0), frames=5, wall_distance=None, dropout=0.05
    )
    assert math.isclose(np.mean(scene.capture.depth == 0), 0.05, abs_tol=0.005)
    frame = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.0), frames=5)
    zero = frame.capture.depth == 0
    on_frame_edge = next_to_jump(frame.true_depth, 0.5) & (frame.true_depth < 1.1)  # never shadowed
    assert zero[:, on_frame_edge].mean() > 0.1
    interior = ndimage.binary_erosion(frame.front_mask, iterations=3)
    assert zero[:, interior].mean() < 0.01


def test_nothing_is_measured_closer_than_min_z_or_beyond_max_z():
    near = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(0.3), frames=2)
    assert not np.any(near.capture.depth[:, near.front_mask])
    far = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=2, wall_distance=12.0, flying=0.0
    )
    wall = far.surface == sim.SURFACES.index("wall")
    assert not np.any(far.capture.depth[:, wall])
    ideal = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(0.3), frames=1, noise=False
    )
    assert np.all(ideal.capture.depth[0][ideal.front_mask] == 300)


def test_no_wall_means_no_depth_around_the_frame():
    scene = sim.simulate_capture(
        sim.paper_frame("pentagon"),
        sim.pose_facing(1.0),
        frames=2,
        wall_distance=None,
        intrinsics=SMALL,
    )
    assert not np.any(scene.capture.depth[:, scene.surface == 0])
    assert np.count_nonzero(scene.capture.depth[0][scene.front_mask]) > 0.9 * scene.front_mask.sum()


# --- the result as a capture ------------------------------------------------------------------


def test_simulation_is_deterministic_for_a_seed():
    args = (sim.paper_frame("rectangle"), sim.pose_facing(2.0, yaw_deg=10))
    first = sim.simulate_capture(*args, frames=3, intrinsics=SMALL, seed=3).capture.depth
    again = sim.simulate_capture(*args, frames=3, intrinsics=SMALL, seed=3).capture.depth
    other = sim.simulate_capture(*args, frames=3, intrinsics=SMALL, seed=4).capture.depth
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)


def test_result_is_a_d455_capture_with_its_truth():
    scene = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=4, intrinsics=SMALL
    )
    capture = scene.capture
    assert capture.depth.dtype == np.uint16 and capture.depth.shape == (4, 120, 212)
    assert capture.depth_scale == 0.001 and capture.intrinsics == SMALL
    assert sensor_for_device(capture.device) is sim.D455
    np.testing.assert_allclose(np.diff(capture.timestamps), 1000 / 30)
    assert capture.color.shape == (120, 212, 3)
    assert len(np.unique(capture.color[scene.front_mask], axis=0)) == 1
    assert scene.truth_outer.shape == (4, 3) and len(scene.truth_holes) == 1
    assert scene.front_mask.dtype == bool and scene.front_mask.shape == (120, 212)
    np.testing.assert_array_equal(scene.pose, sim.pose_facing(1.0))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            {"pose": np.eye(3)},
            r"^pose \(local -> camera\): is not a 4x4 matrix of finite numbers \(shape \(3, 3\)\)\.$",
        ),
        (
            {"pose": np.diag([2.0, 1.0, 1.0, 1.0])},
            r"^pose \(local -> camera\): the 3x3 part is not a rotation; expected a rigid",
        ),
        ({"frames": 0}, "frames is 0"),
        ({"wall_distance": -1.0}, "wall_distance is -1.0"),
        ({"shadow": True}, "unknown model option 'shadow'"),
        ({"flying": 1.5}, "flying is 1.5"),
        ({"min_z": 3.0, "max_z": 2.0}, "max_z is 2.0"),
        # Hostile sizes are refused before anything is allocated (else a MemoryError).
        ({"frames": 10**9}, r"^frames is 1000000000; expected at most 300\.$"),
        (
            {"intrinsics": sim.d455_intrinsics(100_000, 100_000)},
            r"^intrinsics are for 100000 x 100000 pixels; expected at most 4096 pixels a side\.$",
        ),
        (
            {"intrinsics": sim.d455_intrinsics(4096, 4096), "frames": 300},
            r"^frames is 300 of 4096 x 4096 pixels; expected at most 307,200,000 depth values",
        ),
    ],
)
def test_bad_arguments_are_one_clear_error(kwargs, message):
    arguments = {"pose": sim.pose_facing(1.0), "intrinsics": SMALL, "frames": 1} | kwargs
    with pytest.raises(FvError, match=message):
        sim.simulate_capture(sim.paper_frame("square"), **arguments)


# --- scenes of several solids and round targets ----------------------------------------------

WALL, FRONT, STAKE = (sim.SURFACES.index(name) for name in ("wall", "front", "stake"))


def test_stake_is_a_new_surface_after_the_old_ones():
    assert sim.SURFACES == ("none", "wall", "front", "side", "back", "stake")


def test_one_solid_scene_renders_the_plane_the_pinhole_model_predicts():
    # A board turned 20 degrees: its depth changes across the view, so a wrong ray, pose or
    # intrinsic shows. Expected: the pinhole ray (u - ppx) / fx, (v - ppy) / fy, 1 meeting the
    # board's plane (normal n through the pose's origin c) at z = n.c / n.ray.
    shape, pose = board(1.0, 0.6), sim.pose_facing(1.8, yaw_deg=20)
    scene = sim.simulate_scene(
        [(shape, pose)], frames=2, intrinsics=SMALL, noise=False, wall_distance=None
    )
    normal, origin = pose[:3, 2], pose[:3, 3]
    for u, v in [(85, 48), (106, 60), (125, 70)]:
        ray = np.array([(u - SMALL.ppx) / SMALL.fx, (v - SMALL.ppy) / SMALL.fy, 1.0])
        z = (normal @ origin) / (normal @ ray)
        assert scene.surface[v, u] == FRONT and scene.owner[v, u] == 0
        assert scene.true_depth[v, u] == pytest.approx(z, abs=1e-9)
        # Reported depth is the geometric depth rounded to the 1 mm depth unit.
        assert np.all(np.abs(scene.capture.depth[:, v, u] * 0.001 - z) <= 0.0005 + 1e-9)
    assert np.all(scene.owner[scene.surface == 0] == -1)


def test_two_solids_render_as_the_union_of_each_alone_where_they_do_not_overlap():
    left = (board(0.3, 0.5), sim.pose_facing(1.2, offset=(-0.25, 0.0)))
    right = (sim.paper_frame("square"), sim.pose_facing(1.6, yaw_deg=30, offset=(0.35, 0.05)))
    options = {"frames": 1, "intrinsics": SMALL, "noise": False}
    alone = [sim.simulate_scene([solid], **options) for solid in (left, right)]
    both = sim.simulate_scene([left, right], **options)
    only = [(a.owner == 0) & (b.owner < 0) for a, b in (alone, alone[::-1])]
    assert all(mask.sum() > 100 for mask in only)
    for index, (mask, single) in enumerate(zip(only, alone, strict=True)):
        # To a micrometre: BLAS may round a ray's last bit differently in a larger batch.
        np.testing.assert_allclose(
            both.true_depth[mask], single.true_depth[mask], rtol=0, atol=1e-6
        )
        np.testing.assert_array_equal(both.surface[mask], single.surface[mask])
        assert np.all(both.owner[mask] == index)
    neither = (alone[0].owner < 0) & (alone[1].owner < 0)
    assert np.all(both.surface[neither] == WALL) and np.all(both.owner[neither] == -1)
    overlap = (alone[0].owner == 0) & (alone[1].owner == 0)
    nearer = alone[0].true_depth < alone[1].true_depth
    np.testing.assert_array_equal(both.owner[overlap], np.where(nearer[overlap], 0, 1))


def test_a_near_solid_shadows_the_solid_behind_it():
    near = (board(0.1, 0.4), sim.pose_facing(1.0))
    far = (board(1.0, 0.8), sim.pose_facing(1.8))
    scene = sim.simulate_scene([near, far], frames=3, intrinsics=SMALL, wall_distance=None)
    shadow_on_far = scene.shadow & (scene.owner == 1)
    # The right imager, a baseline to the right, cannot see the band left of the near board.
    assert shadow_on_far.sum() > 20
    cols = np.nonzero(shadow_on_far)[1]
    near_cols = np.nonzero(scene.owner == 0)[1]
    assert cols.max() <= near_cols.min()
    assert not np.any(scene.capture.depth[:, shadow_on_far])


def test_flying_pixels_appear_at_the_edges_between_two_solids():
    near = (board(0.2, 0.4), sim.pose_facing(1.0))
    far = (board(1.0, 0.8), sim.pose_facing(1.6))
    scene = sim.simulate_scene(
        [near, far], frames=4, intrinsics=SMALL, wall_distance=None, noise=False, flying=1.0
    )
    depth = scene.capture.depth.astype(float) / 1000
    between = (depth > 1.05) & (depth < 1.55)
    assert between.any()
    edge = next_to_jump(scene.true_depth, 0.02)
    assert np.all(edge[np.any(between, axis=0)])


def test_targets_are_discs_at_their_depth_facing_the_camera():
    centre = np.array([0.1, -0.05, 1.2])
    scene = sim.simulate_scene([], targets=[centre], frames=1, noise=False, wall_distance=2.0)
    disc = scene.surface == STAKE
    area_px = math.pi * sim.STAKE_RADIUS**2 * CAM.fx * CAM.fy / centre[2] ** 2
    assert abs(disc.sum() - area_px) < 2 * math.pi * sim.STAKE_RADIUS * CAM.fx / centre[2]
    np.testing.assert_allclose(scene.true_depth[disc], 1.2, rtol=0, atol=1e-12)
    assert np.all(scene.capture.depth[0][disc] == 1200)
    assert np.all(scene.owner[disc] == 0)
    np.testing.assert_allclose(scene.target_pixels[0], CAM.project(centre))
    v, u = np.nonzero(disc)
    np.testing.assert_allclose([u.mean(), v.mean()], scene.target_pixels[0], atol=0.3)
    assert scene.target_hidden == ("",) and scene.target_visible.tolist() == [True]


def test_targets_hidden_outside_behind_or_in_shadow_say_why():
    targets = [
        [0.0, 0.0, 2.0],
        [5.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [0.3, 0.3, 1.5],
        [-0.09, 0.0, 1.5],
    ]
    scene = sim.simulate_scene(
        [(board(0.1, 0.3), sim.pose_facing(1.0))],
        targets=targets,
        frames=1,
        intrinsics=SMALL,
        wall_distance=3.0,
    )
    hidden = scene.target_hidden
    assert hidden[0] == "hidden behind object 0"
    assert hidden[1].startswith("outside the image at (")
    assert hidden[2] == "behind the camera"
    assert hidden[3] == ""
    assert hidden[4] == "in the stereo shadow of an object beside it"
    assert np.isnan(scene.target_pixels[2]).all()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"targets": [[0, 0]]}, "targets have shape"),
        ({"targets": [[0, 0, np.nan]]}, "targets have shape"),
        ({"target_radius": 0.0}, "target_radius is 0.0"),
        ({"frames": 301}, r"^frames is 301; expected at most 300\.$"),
        ({"solids": [(sim.paper_frame("square"),)]}, r"solids\[0\] has 1 items"),
        (
            {"solids": [(sim.paper_frame("square"), np.eye(4))] * 2 + [(board(1, 1), np.eye(3))]},
            r"solids\[2\] pose \(local -> camera\): is not a 4x4",
        ),
    ],
)
def test_bad_scene_arguments_are_one_clear_error(kwargs, message):
    arguments = {"solids": [], "intrinsics": SMALL, "frames": 1} | kwargs
    with pytest.raises(FvError, match=message):
        sim.simulate_scene(**arguments)
