"""Outlines: polygons with the shape's own corners, placed to a fraction of a pixel."""

from __future__ import annotations

import json
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fv_vision import sim
from fv_vision.camera import Intrinsics
from fv_vision.errors import FvError, FvWarning, RegionError
from fv_vision.extract import extract_frame
from fv_vision.metrics import hausdorff, match_vertices
from fv_vision.outline import FrameOutline, OutlineOptions, extract_outline, outline_polygons

SHAPE = (240, 320)


def render(shape: tuple[int, int], outer: np.ndarray, holes=()) -> np.ndarray:
    """A mask holding each pixel whose centre is inside ``outer`` and outside every hole."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)

    def inside(poly: np.ndarray) -> np.ndarray:
        result = np.zeros(shape, bool)
        for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            if y1 == y2:
                continue
            crosses = (y1 > v) != (y2 > v)
            result ^= crosses & (u < x1 + (v - y1) * (x2 - x1) / (y2 - y1))
        return result

    mask = inside(np.asarray(outer, np.float64))
    for hole in holes:
        mask &= ~inside(np.asarray(hole, np.float64))
    return mask


def corner_errors(measured: np.ndarray, true: np.ndarray) -> np.ndarray:
    i, j = match_vertices(measured, true)
    return np.linalg.norm(measured[i] - true[j], axis=1)


def rectangle(width: float, height: float, angle_deg: float, centre) -> np.ndarray:
    a = math.radians(angle_deg)
    turn = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [width / 2, height / 2]
    return half @ turn.T + np.asarray(centre, np.float64)


def shoelace(loop: np.ndarray) -> float:
    u, v = loop.T
    return 0.5 * float(np.sum(u * np.roll(v, -1) - np.roll(u, -1) * v))


@st.composite
def convex_polygons(draw):
    """Inscribed in a circle, 3 to 7 corners, no corner sharper than about 35 degrees."""
    k = draw(st.integers(3, 7))
    weights = np.array(draw(st.lists(st.floats(1.0, 2.0), min_size=k, max_size=k)))
    # The odd offset keeps shrunk examples off slopes 0 and 1, which a mask cannot place.
    start = draw(st.floats(0.0, 2 * math.pi)) + 0.3183
    radius = draw(st.floats(40.0, 100.0))
    cu, cv = draw(st.floats(155.0, 165.0)) + 0.271, draw(st.floats(115.0, 125.0)) + 0.137
    angles = start + np.cumsum(weights / weights.sum() * 2 * math.pi)
    return np.stack([cu + radius * np.cos(angles), cv + radius * np.sin(angles)], axis=1)


def interior_angles(polygon: np.ndarray) -> np.ndarray:
    before = np.roll(polygon, 1, axis=0) - polygon
    after = np.roll(polygon, -1, axis=0) - polygon
    cos = (before * after).sum(1) / np.linalg.norm(before, axis=1) / np.linalg.norm(after, axis=1)
    return np.arccos(np.clip(cos, -1.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(convex_polygons())
def test_convex_polygon_recovered_with_its_corners(polygon):
    outer, holes = outline_polygons(render(SHAPE, polygon))
    assert len(outer) == len(polygon) and holes == ()
    i, j = match_vertices(outer, polygon)
    errors = np.linalg.norm(outer[i] - polygon[j], axis=1)
    # A side along a pixel row or column can sit anywhere within half a pixel; two such
    # sides meeting at an angle phi put their corner up to 0.5 / sin(phi / 2) off. A short
    # side a degree or two off an axis has one step or none in the pixels its fit keeps
    # (those nearest the corners are rounded by the cleaning), so its slope is open too:
    # 1.2 / sin(phi / 2) was the worst of 500 random polygons.
    assert np.all(errors < 1.5 / np.sin(interior_angles(polygon)[j] / 2)), errors


def test_convex_polygons_mean_corner_error_below_0_15_px():
    rng = np.random.default_rng(2026)
    errors = []
    for _ in range(60):
        k = int(rng.integers(3, 8))
        weights = rng.uniform(1.0, 2.0, k)
        angles = rng.uniform(0, 2 * math.pi) + np.cumsum(weights / weights.sum() * 2 * math.pi)
        centre = np.array([160.0, 120.0]) + rng.uniform(-5, 5, 2)
        polygon = centre + rng.uniform(40, 100) * np.stack([np.cos(angles), np.sin(angles)], 1)
        outer, _ = outline_polygons(render(SHAPE, polygon))
        assert len(outer) == k
        errors.append(corner_errors(outer, polygon))
    errors = np.concatenate(errors)
    assert errors.mean() < 0.15 and np.percentile(errors, 95) < 0.45


@settings(max_examples=30, deadline=None)
@given(
    st.floats(10.0, 80.0),
    st.floats(80.0, 150.0),
    st.floats(60.0, 110.0),
    st.floats(-3.0, 3.0),
    st.floats(-3.0, 3.0),
)
def test_rotated_rectangle_with_hole_recovered_within_0_4_px(angle, width, height, du, dv):
    # Slopes 0, 1/2, 1 and 2 repeat every pixel or two, so they leave the edge's place within
    # a pixel open, and sides within a few degrees of them have few steps; see the next test.
    assume(min(abs(angle - a) for a in (26.565, 45.0, 63.435)) > 2.5)
    centre = (160 + du, 120 + dv)
    outer = rectangle(width, height, angle, centre)
    hole = rectangle(0.6 * width, 0.5 * height, angle, centre)
    found, holes = outline_polygons(render(SHAPE, outer, [hole]))
    assert len(found) == 4 and len(holes) == 1 and len(holes[0]) == 4
    assert corner_errors(found, outer).max() < 0.4
    assert corner_errors(holes[0], hole).max() < 0.4


@pytest.mark.parametrize("angle", [0.0, 26.565, 45.0])
@pytest.mark.parametrize("offset", [0.0, 0.25, 0.5, 0.75])
def test_edges_along_pixel_rows_and_diagonals_within_half_a_pixel(angle, offset):
    # A mask cannot tell where within a pixel such an edge lies: half a pixel either way.
    outer = rectangle(150.3, 101.7, angle, (160.0 + offset, 120.0 - offset))
    found, _ = outline_polygons(render(SHAPE, outer))
    assert len(found) == 4
    assert corner_errors(found, outer).max() <= 0.5 * math.sqrt(2)


def test_edge_offset_moves_every_side_outwards():
    mask = render(SHAPE, rectangle(150.0, 100.0, 20.0, (160, 120)))
    inner, _ = outline_polygons(mask, options=OutlineOptions(edge_offset=0.0))
    outer, _ = outline_polygons(mask, options=OutlineOptions(edge_offset=0.5))
    assert abs(shoelace(outer)) > abs(shoelace(inner))


def test_loops_are_oriented_and_start_top_left():
    outer = rectangle(200.0, 120.0, 10.0, (160, 120))
    holes = [rectangle(60.0, 60.0, 10.0, c) for c in ((110, 120), (210, 120))]
    found, found_holes = outline_polygons(render(SHAPE, outer, holes))
    # Counter-clockwise as the camera sees it (v down): negative shoelace in (u, v).
    assert shoelace(found) < 0
    assert all(shoelace(h) > 0 for h in found_holes)
    assert np.argmin(found.sum(axis=1)) == 0
    assert found_holes[0][:, 0].mean() < found_holes[1][:, 0].mean()
    assert corner_errors(found_holes[1], holes[1]).max() < 0.4


def test_outline_is_deterministic_and_does_not_touch_its_input():
    mask = render(SHAPE, rectangle(150.0, 100.0, 33.0, (160, 120)))
    before = mask.copy()
    first, _ = outline_polygons(mask, seed=(160, 120))
    second, _ = outline_polygons(mask, seed=(160, 120))
    assert np.array_equal(first, second)
    assert np.array_equal(mask, before)


def square_frame_mask(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square frame with one opening, spoilt like a depth region: dropouts inside it,
    notches on its edges and a fringe of flying pixels outside."""
    outer = rectangle(180.0, 180.0, 7.0, (160, 120))
    hole = rectangle(120.0, 120.0, 7.0, (160, 120))
    mask = render(SHAPE, outer, [hole])
    board = mask & ~render(
        SHAPE, rectangle(174.0, 174.0, 7.0, (160, 120)), [rectangle(126.0, 126.0, 7.0, (160, 120))]
    )
    inner = np.argwhere(mask & ~board)
    for v, u in inner[rng.choice(len(inner), 25, replace=False)]:
        mask[v : v + rng.integers(1, 4), u : u + rng.integers(1, 4)] = False
    edge = np.argwhere(board)
    for v, u in edge[rng.choice(len(edge), 6, replace=False)]:
        mask[v - 1 : v + 2, u - 1 : u + 2] = False
    fringe = np.argwhere(render(SHAPE, rectangle(184.0, 184.0, 7.0, (160, 120))) & ~mask)
    for v, u in fringe[rng.choice(len(fringe), 40, replace=False)]:
        mask[v, u] = True
    return mask, outer, hole


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dropouts_are_filled_and_the_opening_is_kept(seed):
    mask, outer, hole = square_frame_mask(np.random.default_rng(seed))
    found, holes = outline_polygons(mask, seed=(160, 120 - 75))
    assert len(found) == 4 and len(holes) == 1 and len(holes[0]) == 4
    assert corner_errors(found, outer).max() < 1.0
    assert corner_errors(holes[0], hole).max() < 1.0


def test_seed_chooses_the_component():
    left = rectangle(80.0, 80.0, 15.0, (70, 120))
    right = rectangle(120.0, 70.0, -20.0, (230, 120))  # the larger
    mask = render(SHAPE, left) | render(SHAPE, right)
    found, _ = outline_polygons(mask, seed=(70, 120))
    assert corner_errors(found, left).max() < 0.4
    near, _ = outline_polygons(mask, seed=(10, 120))  # off the mask: the nearest piece
    assert corner_errors(near, left).max() < 0.4
    largest, _ = outline_polygons(mask)
    assert corner_errors(largest, right).max() < 0.4


def test_region_error_on_a_region_that_cannot_be_outlined():
    tiny = np.zeros(SHAPE, bool)
    tiny[100:105, 100:105] = True
    with pytest.raises(RegionError, match="pixels"):
        outline_polygons(tiny)
    line = np.zeros(SHAPE, bool)
    line[120, 20:300] = True  # 280 pixels, but only a spur: cleaning leaves nothing
    with pytest.raises(RegionError, match="after cleaning"):
        outline_polygons(line)
    with pytest.raises(RegionError, match="bool"):
        outline_polygons(np.ones(SHAPE, np.uint8))
    square = render(SHAPE, rectangle(100.0, 100.0, 0.0, (160, 120)))
    with pytest.raises(RegionError, match="outside"):
        outline_polygons(square, seed=(400, 5))


CAMERA = Intrinsics(width=320, height=240, fx=210.0, fy=210.0, ppx=161.3, ppy=118.2)


def plane_through(normal: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, float]:
    normal = normal / np.linalg.norm(normal)
    return normal, -float(normal @ point)


@settings(max_examples=20, deadline=None)
@given(st.floats(-35.0, 35.0), st.floats(-25.0, 25.0), st.floats(0.8, 1.6), st.floats(0.0, 90.0))
def test_lift_round_trips_3d_corners(yaw, pitch, distance, spin):
    # A 0.5 x 0.3 m panel with a 0.3 x 0.16 m opening on a tilted plane in front of the camera.
    y, p, s = (math.radians(a) for a in (yaw, pitch, spin))
    turn = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    tilt = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    axes = turn @ tilt
    centre = np.array([0.0, 0.0, distance])

    def on_plane(loop_2d: np.ndarray) -> np.ndarray:
        return centre + loop_2d @ axes[:, :2].T

    panel = on_plane(rectangle(0.5, 0.3, math.degrees(s) % 90, (0, 0)))
    opening = on_plane(rectangle(0.3, 0.16, math.degrees(s) % 90, (0, 0)))
    normal, d = plane_through(-axes[:, 2], centre)
    mask = render(CAMERA.shape, CAMERA.project(panel), [CAMERA.project(opening)])
    u, v = np.round(CAMERA.project((panel[0] + opening[0]) / 2)).astype(int)
    region = SimpleNamespace(
        mask=mask, normal=normal, d=d, rms=0.0, seed=(u, v), pixels=int(mask.sum())
    )
    outline = extract_outline(region, CAMERA)
    assert len(outline.outer) == 4 and len(outline.holes) == 1 and len(outline.holes[0]) == 4
    assert np.allclose(outline.outer @ normal + d, 0.0, atol=1e-12)
    # A pixel's footprint on the tilted plane at the farthest corner; a corner where two
    # fitted edges meet lands within 1.5 of them (an edge 1.5° off the pixel grid is one long
    # staircase step: hypothesis found yaw -8°, pitch 2°, spin 88.5° at 1.05 footprints).
    footprint = 1.5 * panel[:, 2].max() / CAMERA.fx / (math.cos(y) * math.cos(p))
    assert hausdorff(outline.outer, panel) < footprint
    assert hausdorff(outline.holes[0], opening) < footprint
    assert np.allclose(CAMERA.project(outline.outer), outline.outer_px, atol=1e-9)


def test_extract_outline_checks_the_region():
    mask = render(CAMERA.shape, rectangle(100.0, 80.0, 10.0, (160, 120)))
    good = dict(
        mask=mask, normal=np.array([0.0, 0.0, -1.0]), d=1.0, rms=0.001, seed=(160, 120), pixels=8000
    )
    with pytest.raises(RegionError, match="intrinsics"):
        extract_outline(SimpleNamespace(**good | {"mask": mask[:100]}), CAMERA)
    with pytest.raises(RegionError, match="length"):
        extract_outline(SimpleNamespace(**good | {"normal": np.array([0.0, 0.0, -2.0])}), CAMERA)
    with pytest.raises(RegionError, match="in front of the camera"):
        extract_outline(SimpleNamespace(**good | {"d": -1.0}), CAMERA)


def test_to_json_is_the_design_outline_json():
    mask = render(
        CAMERA.shape,
        rectangle(160.0, 120.0, 5.0, (160, 120)),
        [rectangle(60.0, 40.0, 5.0, (160, 120))],
    )
    region = SimpleNamespace(
        mask=mask,
        normal=np.array([0.0, 0.0, -1.0]),
        d=1.25,
        rms=0.0012,
        seed=(np.int64(90), 120),
        pixels=12345,
    )
    outline = extract_outline(region, CAMERA)
    assert isinstance(outline, FrameOutline)
    data = json.loads(json.dumps(outline.to_json()))
    assert set(data) == {"frame", "units", "seed", "outer", "holes", "plane", "pixels"}
    assert set(data["plane"]) == {"normal", "d", "rms"}
    assert (data["frame"], data["units"], data["seed"], data["pixels"]) == (
        "camera",
        "m",
        [90, 120],
        12345,
    )
    assert data["plane"] == {"normal": [0.0, 0.0, -1.0], "d": 1.25, "rms": 0.0012}
    assert np.allclose(data["outer"], outline.outer) and len(data["outer"]) == 4
    assert len(data["holes"]) == 1 and np.allclose(data["holes"][0], outline.holes[0])
    assert all(abs(z - 1.25) < 1e-12 for _, _, z in data["outer"])


@pytest.fixture(scope="module")
def paper_extractions():
    from fv_vision.filters import filter_capture
    from fv_vision.plane import grow_plane

    results = {}
    for name in sim.PAPER_FRAMES:
        scene = sim.simulate_capture(sim.paper_frame(name), sim.pose_facing(1.0), frames=5, seed=3)
        camera = scene.capture.intrinsics
        u, v = camera.project((scene.truth_outer[0] + scene.truth_holes[0][0]) / 2)
        with warnings.catch_warnings():
            warnings.simplefilter("error", FvWarning)
            region = grow_plane(
                filter_capture(scene.capture), camera, (int(round(u)), int(round(v)))
            )
        results[name] = (scene, extract_outline(region, camera))
    return results


@pytest.mark.parametrize(
    "name, corners, holes", [("square", 4, [4]), ("rectangle", 4, [4, 4]), ("pentagon", 5, [5])]
)
def test_paper_frames_from_the_simulator(paper_extractions, name, corners, holes):
    scene, outline = paper_extractions[name]
    assert len(outline.outer) == corners
    assert [len(h) for h in outline.holes] == holes
    measured = np.vstack([outline.outer, *outline.holes])
    truth = np.vstack([scene.truth_outer, *scene.truth_holes])
    # The paper reached 2.8-7.9 cm here; the D455's noise at 1 m is about 2 mm.
    assert hausdorff(measured, truth) < 0.005


def test_real_d435_wall_outline_loops_are_simple_and_cover_the_region(d435_bag):
    # A real recording: a room corner, no ground truth, walls cluttered at their edges.
    import shapely

    from fv_vision.camera import D435
    from fv_vision.capture import load_capture
    from fv_vision.filters import filter_capture
    from fv_vision.plane import grow_plane

    capture = load_capture(d435_bag)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        region = grow_plane(filter_capture(capture), capture.intrinsics, (500, 240), sensor=D435)
    outline = extract_outline(region, capture.intrinsics)
    loops = [outline.outer_px, *outline.holes_px]
    assert all(shapely.LinearRing(loop).is_simple for loop in loops)
    polygon = shapely.Polygon(outline.outer_px, list(outline.holes_px))
    assert polygon.area == pytest.approx(region.pixels, rel=0.03)
    assert np.allclose(outline.outer @ outline.normal + outline.d, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    "option",
    [{"epsilon": 0.0}, {"smooth": -1}, {"smooth": 1.5}, {"edge_offset": 2.0}, {"min_turn_deg": 95}],
)
def test_bad_options_are_refused_naming_the_option(option):
    (name,) = option
    with pytest.raises(FvError, match=f"^{name}="):
        OutlineOptions(**option)
    mask = render(SHAPE, rectangle(100.0, 80.0, 10.0, (160, 120)))
    with pytest.raises(FvError, match="^options is dict; expected OutlineOptions"):
        outline_polygons(mask, options=option)


def test_a_side_bent_by_a_side_face_sliver_keeps_the_pentagons_corners():
    # Turned 25° at 2 m, the inner side face of one board shows as a sliver that bent one
    # side of the opening enough for a sixth coarse corner (simulator seed 4).
    shape = sim.paper_frame("pentagon")
    shot = sim.simulate_capture(shape, sim.pose_facing(2.0, yaw_deg=25), seed=4, wall_distance=3.0)
    outline = extract_frame(shot.capture, sim.board_seed(shot)).outline
    assert len(outline.outer) == 5 and [len(h) for h in outline.holes] == [5]
    truth = np.vstack([shot.truth_outer, *shot.truth_holes])
    assert hausdorff(np.vstack([outline.outer, *outline.holes]), truth) < 0.012
