"""Growing a plane from a seed: what the outline step and the user rely on."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
from conftest import shared_data

from fv_vision import sim
from fv_vision.camera import D435, D455, Intrinsics
from fv_vision.capture import load_capture
from fv_vision.errors import FvError, FvWarning, RegionError, SeedError
from fv_vision.filters import filter_capture
from fv_vision.plane import PlaneRegion, fit_plane, grow_plane, planarity

CAM = Intrinsics(width=320, height=240, fx=160.0, fy=160.0, ppx=161.3, ppy=118.4)
WALL, SIDE = sim.SURFACES.index("wall"), sim.SURFACES.index("side")


def pixel_rays(cam: Intrinsics) -> np.ndarray:
    """(H, W, 3) rays with z = 1."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    return cam.rays(u, v)


def plane_depth(cam: Intrinsics, normal, d: float) -> np.ndarray:
    """The exact depth image of the plane normal . p + d = 0, (H, W) float64 metres."""
    return d / -(pixel_rays(cam) @ np.asarray(normal, float))


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


def grow_quietly(*args, **kwargs) -> PlaneRegion:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        return grow_plane(*args, **kwargs)


@functools.cache
def scene(distance: float, yaw: float = 0.0, behind: float = 1.0) -> tuple:
    """A filtered simulated capture of the square frame, a wall ``behind`` metres behind it,
    and a seed on its top board."""
    wall_distance = distance + behind
    shot = sim.simulate_capture(
        sim.paper_frame("square"),
        sim.pose_facing(distance, yaw_deg=yaw),
        frames=10,
        wall_distance=wall_distance,
    )
    depth = filter_capture(shot.capture)
    top_middle = shot.truth_outer[2:4].mean(axis=0)  # outer corners 2, 3 are the top ones
    down = shot.pose[:3, :3] @ [0.0, -sim.BOARD_FACE / 2, 0.0]
    u, v = shot.capture.intrinsics.project(top_middle + down)
    return shot, depth, (int(round(u)), int(round(v)))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


# --- a plane is recovered ----------------------------------------------------------------


def test_tilted_plane_is_recovered_exactly():
    normal = unit([0.35, -0.2, -1.0])
    depth = plane_depth(CAM, normal, 1.7)
    region = grow_quietly(depth, CAM, (160, 120))
    assert angle_deg(region.normal, normal) < 1e-3  # 9 µm across a 0.5 m region
    assert region.d == pytest.approx(1.7, abs=1e-9)
    assert region.pixels == CAM.width * CAM.height
    assert region.normal[2] < 0 and region.d > 0


def test_noisy_tilted_plane_is_recovered_within_its_noise():
    normal = unit([-0.5, 0.1, -1.0])
    depth = plane_depth(CAM, normal, 1.2)
    rng = np.random.default_rng(1)
    sigma = D455.depth_rms(depth, CAM.fx)
    noisy = depth + rng.normal(0.0, 1.0, depth.shape) * sigma
    region = grow_quietly(noisy, CAM, (100, 60), noise=1.0)
    assert angle_deg(region.normal, normal) < 0.1
    assert abs(region.d - 1.2) < 0.5e-3
    # Nearly every pixel is within 3 sigma of the plane, and the RMS is the noise's.
    assert region.pixels > 0.97 * CAM.width * CAM.height
    rays = pixel_rays(CAM)
    across = sigma * np.abs(rays @ normal)  # a depth error moves a point along its ray
    assert region.rms == pytest.approx(float(np.sqrt(np.mean(across**2))), rel=0.05)


def test_a_plane_in_the_image_corner_is_fitted_from_its_own_pixels():
    # A region whose search box starts at the image's first row and column but is narrower
    # than the image: its pixels must still be read from the right places.
    cam = sim.d455_intrinsics(424, 240)
    normal = unit([0.3, 0.2, -1.0])
    depth = plane_depth(cam, normal, 1.1)
    depth[:, 150:] = np.nan
    depth[110:, :] = np.nan
    region = grow_quietly(depth, cam, (40, 30))
    assert angle_deg(region.normal, normal) < 1e-3  # 9 µm across a 0.5 m region
    assert region.d == pytest.approx(1.1, abs=1e-9)
    assert region.pixels == 110 * 150


def test_thin_boards_far_away_are_grown_whole():
    # 38 mm studs at 2.2 m are 7 px wide: normals from wide windows smear on them.
    shape = sim.FrameShape(
        "ladder",
        np.array([[0, 0], [1.2, 0], [1.2, 0.6], [0, 0.6]]) - [0.6, 0.3],
        (
            np.array([[0.038, 0.038], [0.038, 0.562], [0.581, 0.562], [0.581, 0.038]]) - [0.6, 0.3],
            np.array([[0.619, 0.038], [0.619, 0.562], [1.162, 0.562], [1.162, 0.038]]) - [0.6, 0.3],
        ),
    )
    shot = sim.simulate_capture(shape, sim.pose_facing(2.2), frames=10, wall_distance=3.2)
    depth = filter_capture(shot.capture)
    u, v = shot.capture.intrinsics.project(
        shot.pose[:3, :3] @ [-0.581, 0.0, 0.0] + shot.pose[:3, 3]
    )
    region = grow_quietly(depth, shot.capture.intrinsics, (int(round(u)), int(round(v))))
    assert iou(region.mask, shot.front_mask) > 0.85


def test_fit_plane_faces_the_camera():
    points = np.array([[0, 0, 2.0], [1, 0, 2.5], [0, 1, 2.0], [1, 1, 2.5]])
    normal, d, rms = fit_plane(points)
    assert normal[2] < 0 and d > 0 and rms < 1e-12
    assert np.allclose(points @ normal + d, 0.0)


# --- the front face of a simulated frame ----------------------------------------------------


@pytest.mark.parametrize(("distance", "yaw"), [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0), (2.0, 25.0)])
def test_region_is_the_front_face_of_a_simulated_frame(distance, yaw):
    shot, depth, seed = scene(distance, yaw, 1.0)
    region = grow_plane(depth, shot.capture.intrinsics, seed, sensor=D455)
    assert iou(region.mask, shot.front_mask) > 0.95
    assert not (region.mask & (shot.surface == WALL)).any()
    truth_normal, truth_d, _ = fit_plane(shot.truth_outer)
    assert angle_deg(region.normal, truth_normal) < 0.2
    assert abs(region.d - truth_d) < 0.5e-3 * distance**2
    assert not region.touches_border


@pytest.mark.parametrize("behind", [0.1, 1.0])
def test_no_leak_into_a_wall_behind_the_frame(behind):
    shot, depth, seed = scene(1.0, 0.0, behind)
    region = grow_plane(depth, shot.capture.intrinsics, seed)
    assert not (region.mask & (shot.surface == WALL)).any()
    # Only the sliver of side faces next to the front edge (within the depth test) joins.
    assert (region.mask & ~shot.front_mask & (shot.surface != SIDE)).sum() == 0
    assert iou(region.mask, shot.front_mask) > 0.95


def test_dropouts_do_not_stop_the_growth():
    shot, depth, seed = scene(2.0, 0.0, 1.0)
    holed = depth.copy()
    rng = np.random.default_rng(3)
    rows, cols = np.nonzero(shot.front_mask)
    for index in rng.choice(len(rows), 60, replace=False):  # 60 blobs of 3 x 3 pixels
        holed[rows[index] - 1 : rows[index] + 2, cols[index] - 1 : cols[index] + 2] = np.nan
    # ... and a 4 pixel wide band of no data across every board.
    holed[:, seed[0] + 20 : seed[0] + 24] = np.nan
    holed[seed[1] + 60 : seed[1] + 64, :] = np.nan
    region = grow_plane(holed, shot.capture.intrinsics, seed)
    assert not np.isnan(holed[region.mask]).any()
    on_face = shot.front_mask & np.isfinite(holed)
    assert iou(region.mask, on_face) > 0.93


def test_flying_pixels_inside_the_face_do_not_stop_the_growth():
    shot, depth, seed = scene(2.0, 0.0, 1.0)
    speckled = depth.copy()
    rng = np.random.default_rng(4)
    rows, cols = np.nonzero(shot.front_mask)
    pick = rng.choice(len(rows), len(rows) // 50, replace=False)
    speckled[rows[pick], cols[pick]] += rng.uniform(0.05, 0.5, len(pick))
    region = grow_plane(speckled, shot.capture.intrinsics, seed)
    assert iou(region.mask, shot.front_mask) > 0.93


# --- the seed ------------------------------------------------------------------------------


def test_a_seed_without_depth_snaps_to_the_nearest_pixel_with_depth():
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    depth[100:140, 100:140] = np.nan
    region = grow_quietly(depth, CAM, (97, 120))  # 3 px left of the hole's first column
    assert region.seed == (97, 120)
    region = grow_quietly(depth, CAM, (102, 120))
    assert region.seed == (99, 120)
    assert not region.mask[100:140, 100:140].any()


def test_a_seed_far_from_depth_is_an_error_naming_it():
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    depth[100:140, 100:140] = np.nan
    with pytest.raises(SeedError, match=r"seed \(120, 120\).*5 pixels"):
        grow_plane(depth, CAM, (120, 120))


@pytest.mark.parametrize("seed", [(320, 10), (-1, 10), (10, 240)])
def test_a_seed_outside_the_image_is_an_error_naming_its_size(seed):
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    with pytest.raises(SeedError, match="320x240"):
        grow_plane(depth, CAM, seed)


def test_a_seed_on_too_little_depth_is_a_region_error():
    depth = np.full(CAM.shape, np.nan)
    depth[120, 160] = 1.0
    with pytest.raises(RegionError, match=r"seed \(160, 120\)"):
        grow_plane(depth, CAM, (160, 120))


# --- border, inputs ------------------------------------------------------------------------


def test_a_region_reaching_the_border_warns():
    depth = plane_depth(CAM, unit([0.2, 0, -1.0]), 1.5)
    with pytest.warns(FvWarning, match="border"):
        region = grow_plane(depth, CAM, (160, 120))
    assert region.touches_border


def test_a_region_inside_the_image_does_not_warn():
    depth = np.full(CAM.shape, 3.0)
    depth[40:200, 60:260] = plane_depth(CAM, unit([0.2, 0.1, -1.0]), 1.5)[40:200, 60:260]
    with warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        region = grow_plane(depth, CAM, (160, 120))
    assert not region.touches_border
    assert region.pixels == 160 * 200


def test_input_is_not_modified_and_may_be_read_only():
    depth = plane_depth(CAM, unit([0.2, 0.1, -1.0]), 1.5)
    depth[50:60, 50:60] = np.nan
    before = depth.copy()
    depth.setflags(write=False)
    region = grow_quietly(depth, CAM, (160, 120))
    assert np.array_equal(depth, before, equal_nan=True)
    assert region.mask.dtype == bool and region.mask.shape == CAM.shape
    assert region.pixels == int(region.mask.sum())


def test_bad_depth_images_are_errors_naming_what_was_expected():
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    with pytest.raises(FvError, match="320x240"):
        grow_plane(depth[:, :300], CAM, (10, 10))
    with pytest.raises(FvError, match="metres > 0"):
        grow_plane(np.where(depth > 0, -depth, 0), CAM, (10, 10))
    with pytest.raises(FvError, match="float"):
        grow_plane(depth.astype(np.uint16), CAM, (10, 10))


# --- the real D435 recording ----------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def filtered_recording(path: str) -> tuple:
    capture = load_capture(path)
    return capture, filter_capture(capture)


@pytest.fixture
def corner(d435_bag):
    """The real D435 recording (conftest's ``d435_bag``: skips when absent), filtered."""
    return filtered_recording(str(d435_bag))


# Seeds picked on the depth image: the far wall on the left (about 1.8 m), the near wall on
# the right seen at a grazing angle (0.35 - 1.6 m); they meet near column 330.
LEFT_SEED, RIGHT_SEED = (150, 240), (560, 120)


def test_real_corner_walls_give_one_region_each(corner):
    capture, depth = corner
    left = grow_quietly(depth, capture.intrinsics, LEFT_SEED, sensor=D435)
    right = grow_quietly(depth, capture.intrinsics, RIGHT_SEED, sensor=D435)
    # Each region stays on its wall: they share only a sliver along the corner line (pixels
    # there lie on both planes), and neither reaches across it.
    shared = left.mask & right.mask
    columns = np.arange(capture.intrinsics.width)
    assert shared.sum() < 0.01 * min(left.pixels, right.pixels)
    assert np.ptp(columns[shared.any(axis=0)]) <= 20
    assert columns[left.mask.any(axis=0)].max() < 345
    assert columns[right.mask.any(axis=0)].min() > 300
    # Both walls are large and planar: the near wall fits within 6 mm; the far wall, in one
    # frame of a textureless wall at 1.8 m, has the D435's blotchy noise of about 25 mm.
    assert left.pixels > 90_000 and right.pixels > 80_000
    assert right.rms < 6e-3
    assert left.rms < 30e-3
    assert 80.0 < angle_deg(left.normal, right.normal) < 90.0


def test_a_near_grazing_floor_in_whole_millimetres_grows_whole():
    # 12 cm above a floor, looking 20° down: the floor runs from 0.3 m to metres away. Near,
    # the D435's law gives a twentieth of a millimetre, below the 1 mm depth unit: the
    # thresholds take the rounding into account, or the growth breaks up on its steps.
    cam = Intrinsics(width=320, height=240, fx=300.0, fy=300.0, ppx=160.0, ppy=120.0)
    tilt = np.radians(20)
    depth = plane_depth(cam, [0.0, -np.cos(tilt), -np.sin(tilt)], 0.12)
    depth[~((depth > 0) & (depth < 3.0))] = np.nan
    noisy = depth + np.random.default_rng(0).normal(0.0, 0.0008, depth.shape)
    rounded = np.round(noisy * 1000) / 1000
    region = grow_quietly(rounded, cam, (160, 230), sensor=D435)
    assert region.pixels >= 0.97 * np.isfinite(depth).sum()
    assert angle_deg(region.normal, [0.0, -np.cos(tilt), -np.sin(tilt)]) < 0.5


@pytest.mark.parametrize("seed", [(498, 240), (500, 240), (502, 240)])
def test_seeds_on_the_real_near_wall_grow_a_region_on_it(corner, seed):
    # The near wall, seen at about 80° from its normal, bends under the D435's noise: the
    # coarse region's plane turned 8° from the seed's and left the seed off its band (a
    # refusal). Still open: the region from (500, 240) is the wall above the seed's row only
    # (32,000 pixels; 110,000 from its neighbours).
    capture, depth = corner
    region = grow_quietly(depth, capture.intrinsics, seed, sensor=D435)
    u, v = seed
    assert region.pixels > 20_000
    assert region.mask[v - 5 : v + 6, u - 5 : u + 6].any()  # within the seed's snap radius
    assert angle_deg(region.normal, [-0.981, 0.023, -0.192]) < 3.0


# --- not one plane --------------------------------------------------------------------------

RIDGE_CAM = sim.d455_intrinsics(424, 240)


def ridge_depth(angle_deg: float, noise: float, seed: int = 0) -> np.ndarray:
    """Two planes ``angle_deg`` apart meeting along a vertical line 1.5 m away, with
    ``noise`` times the D455's one-frame noise (0.35 is a filtered 30-frame capture's)."""
    half = np.radians(angle_deg / 2)
    left = plane_depth(RIDGE_CAM, [-np.sin(half), 0, -np.cos(half)], 1.5)
    right = plane_depth(RIDGE_CAM, [np.sin(half), 0, -np.cos(half)], 1.5)
    depth = np.minimum(left, right)
    rng = np.random.default_rng(seed)
    return depth + rng.normal(0.0, 1.0, depth.shape) * noise * D455.depth_rms(depth, RIDGE_CAM.fx)


def region_of(depth: np.ndarray, cam: Intrinsics, mask: np.ndarray) -> PlaneRegion:
    v, u = np.nonzero(mask)
    normal, d, rms = fit_plane(cam.deproject(u, v, depth[v, u]))
    return PlaneRegion(mask, normal, d, rms, (int(u[0]), int(v[0])), int(mask.sum()), False)


def test_a_region_mixing_two_planes_10_degrees_apart_is_named():
    depth = ridge_depth(10.0, 0.35)
    mask = np.zeros(depth.shape, bool)
    mask[40:200, 152:272] = True  # 0.8 m across the crease
    problem = planarity(depth, RIDGE_CAM, region_of(depth, RIDGE_CAM, mask))
    assert problem is not None and "two planes" in problem
    assert 8 <= int(problem.split("planes ")[1].split("°")[0]) <= 12


def test_a_grown_region_over_a_shallow_crease_warns_and_strict_refuses():
    depth = ridge_depth(5.0, 0.35)
    with pytest.warns(FvWarning, match=r"not one plane: its pixels lie on two planes [4-6]° apart"):
        grow_plane(depth, RIDGE_CAM, (200, 120))
    with pytest.raises(RegionError, match=r"seed \(200, 120\).*not one plane"):
        grow_quietly(depth, RIDGE_CAM, (200, 120), strict=True)


def test_a_step_between_two_parallel_planes_is_named_in_mm():
    depth = plane_depth(RIDGE_CAM, [0, 0, -1.0], 1.0)
    depth[:, 212:] += 0.012
    rng = np.random.default_rng(2)
    depth += rng.normal(0.0, 0.35, depth.shape) * D455.depth_rms(depth, RIDGE_CAM.fx)
    with pytest.warns(FvWarning, match=r"split into two groups 1[0-4] mm apart"):
        grow_plane(depth, RIDGE_CAM, (212, 120))


@pytest.mark.parametrize(("radius", "distance"), [(0.04, 0.6), (0.15, 1.0), (0.5, 1.5)])
def test_a_cylinder_curves(radius, distance):
    # A mug, a post, a drum: the axis vertical, the nearest line ``distance`` away.
    x = pixel_rays(RIDGE_CAM)[..., 0]
    centre = distance + radius
    a, b, c = x**2 + 1, -2 * centre, centre**2 - radius**2
    disc = b * b - 4 * a * c
    depth = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 3.0)
    rng = np.random.default_rng(5)
    depth += rng.normal(0.0, 0.35, depth.shape) * D455.depth_rms(depth, RIDGE_CAM.fx)
    with pytest.warns(FvWarning, match=r"not one plane: it curves by \d+ mm over 0\.\d+ m"):
        grow_plane(depth, RIDGE_CAM, (212, 120))


@pytest.mark.parametrize(("distance", "yaw"), [(1.0, 0.0), (3.0, 0.0), (2.0, 25.0)])
def test_simulated_frames_are_one_plane(distance, yaw):
    shot, depth, seed = scene(distance, yaw, 1.0)
    region = grow_quietly(depth, shot.capture.intrinsics, seed)
    assert planarity(depth, shot.capture.intrinsics, region) is None


BOX_FLOOR_SEEDS = {
    "f1": {"box face": (520, 260), "small box": (300, 300), "floor": (300, 440)},
    "f4": {"box": (260, 200), "floor": (400, 420), "drawer": (580, 120)},
    "f7": {"floor": (400, 440), "wall": (120, 120)},
    "f9": {"box face": (420, 280), "floor": (400, 450), "board": (80, 200)},
}


def box_floor_frame(name: str) -> tuple[np.ndarray, Intrinsics]:
    """One real D4xx frame of a box on a floor (640 x 480, D435-like optics), filtered."""
    import json

    import cv2

    from fv_vision.capture import Capture

    folder = shared_data(f"depth/realsense_d4xx_box_floor/{name}")
    raw = cv2.imread(str(folder / "000000.png"), cv2.IMREAD_UNCHANGED)
    meta = json.loads((folder / "intrinsics.json").read_text())
    cam = Intrinsics(**{key: meta[key] for key in ("width", "height", "fx", "fy", "ppx", "ppy")})
    return filter_capture(Capture(raw[None], meta["depth_scale"], cam)), cam


@pytest.mark.parametrize("frame", sorted(BOX_FLOOR_SEEDS))
def test_real_planar_surfaces_are_one_plane(frame):
    depth, cam = box_floor_frame(frame)
    for surface, seed in BOX_FLOOR_SEEDS[frame].items():
        region = grow_quietly(depth, cam, seed, sensor=D435)
        assert planarity(depth, cam, region, sensor=D435) is None, surface


def test_real_corner_walls_are_one_plane_each(corner):
    capture, depth = corner
    for seed in (LEFT_SEED, RIGHT_SEED):
        region = grow_quietly(depth, capture.intrinsics, seed, sensor=D435)
        assert planarity(depth, capture.intrinsics, region, sensor=D435) is None


# --- a seed on an edge ----------------------------------------------------------------------


def test_a_seed_on_a_thin_strip_beside_a_shadow_moves_to_the_surface_and_says_so():
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    depth[:, 150:154] = np.nan  # the occlusion shadow beside a board 1 m before a wall
    depth[:, 154:156] = 1.8  # a 2 px strip of flying pixels between the shadow and the wall
    depth[:, 156:] = 2.5
    with pytest.warns(
        FvWarning, match=r"seed 155,120 is on a depth edge; grown from 1(5[89]|6[0-9]),120"
    ):
        region = grow_plane(depth, CAM, (155, 120))
    assert region.requested_seed == (155, 120) and region.seed_moved
    assert region.mask[:, 160:].all() and not region.mask[:, :156].any()
    # Seeds a few pixels apart on the strip and the wall's edge grow the same wall (a seed in
    # the shadow itself goes to the nearest depth, which may be the board's).
    for u in (154, 156, 158):
        assert iou(grow_quietly(depth, CAM, (u, 120)).mask, region.mask) > 0.95


def test_a_seed_on_its_surface_does_not_move():
    depth = plane_depth(CAM, [0, 0, -1.0], 1.5)
    region = grow_quietly(depth, CAM, (160, 120))
    assert region.seed == region.requested_seed == (160, 120) and not region.seed_moved
