"""The plan-guided edge measurement (``fv_bim.guided``): corners by construction, and every
rule that leaves an edge unmeasured instead of guessing it."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fv_bim.faces import group_faces, visible_side
from fv_bim.guided import measure_face
from fv_bim.results import Registration
from fv_vision.camera import Intrinsics

CAM = Intrinsics(width=160, height=120, fx=150.0, fy=150.0, ppx=79.5, ppy=59.5)
DEPTH = 1.5  # metres, the frame's plane, facing the camera
IDENTITY = Registration(matrix=np.eye(4), rms=0.001, residuals={})
U, V = np.meshgrid(np.arange(160), np.arange(120))


def square(half: float, centre=(0.0, 0.0)) -> np.ndarray:
    """A square loop on the plane z = DEPTH, metres, camera frame (= project frame here)."""
    x, y = centre
    return np.array(
        [
            [x - half, y - half, DEPTH],
            [x - half, y + half, DEPTH],
            [x + half, y + half, DEPTH],
            [x + half, y - half, DEPTH],
        ]
    )


def box_mask(half_px: float, centre_px=(79.5, 59.5)) -> np.ndarray:
    return (np.abs(U - centre_px[0]) < half_px) & (np.abs(V - centre_px[1]) < half_px)


def measure(mask, loops, *, depth=None, tolerance=0.02):
    region = SimpleNamespace(mask=mask, normal=np.array([0.0, 0.0, -1.0]), d=DEPTH, rms=0.001)
    return measure_face(
        region,
        loops,
        intrinsics=CAM,
        registration=IDENTITY,
        tolerance=tolerance,
        noise_px=0.3,
        depth=depth,
    )


def flat_depth(mask, *, behind=1.0):
    """The frame's plane where the mask is, a wall ``behind`` metres further elsewhere."""
    return np.where(mask, DEPTH, DEPTH + behind)


def test_a_frame_with_an_opening_gets_every_corner_where_it_was_built():
    frame = box_mask(30) & ~box_mask(10)  # 0.6 m square, 0.2 m opening, pixel-exact
    outer, hole = square(0.3), square(0.1)[::-1]
    face = measure(frame, [outer, hole], depth=flat_depth(frame))
    assert face.matched.all() and face.coverage == 1.0 and face.reason is None
    np.testing.assert_allclose(face.measured, np.vstack([outer, hole]), atol=1e-3)


def test_corner_i_is_planned_vertex_i_even_when_the_frame_was_built_off():
    built = box_mask(20, centre_px=(85.5, 59.5))  # 6 px = 60 mm to the right at 1.5 m
    face = measure(built, [square(0.2)], depth=flat_depth(built), tolerance=0.03)
    displacement = face.measured - face.planned
    np.testing.assert_allclose(displacement, [[0.06, 0.0, 0.0]] * 4, atol=2e-3)


def test_an_edge_outside_the_image_is_out_of_view_and_its_corners_are_not_guessed():
    planned = square(0.3, centre=(0.5, 0.0))  # its right edge lies on the image's border
    mask = (U >= 79.5 + 20) & (np.abs(V - 59.5) < 30)
    face = measure(mask, [planned], depth=flat_depth(mask))
    reasons = [edge.reason for edge in face.edges]
    assert reasons.count("out of view") == 1 and reasons.count(None) == 3
    assert face.matched.tolist() == [True, True, False, False]
    assert 0.5 < face.coverage < 1.0 and face.reason == "out of view"


def test_an_edge_against_a_surface_at_the_same_depth_has_no_depth_step():
    planned = square(0.2)
    mask = box_mask(20) | ((U >= 79.5) & (np.abs(V - 59.5) < 20))  # the plane goes on right
    face = measure(mask, [planned], depth=flat_depth(mask))
    right = [e for e in face.edges if e.start == 2][0]
    assert right.reason == "no depth step" and not face.matched[2:].any()
    assert face.reason == "occluded"


def test_an_edge_hidden_by_something_nearer_is_occluded():
    planned = square(0.2)
    cover = U >= 79.5 + 12  # a board in front hides the right part of the frame
    mask = box_mask(20) & ~cover
    depth = np.where(cover, DEPTH - 0.3, flat_depth(box_mask(20)))
    face = measure(mask, [planned], depth=depth)
    right = [e for e in face.edges if e.start == 2][0]
    assert right.reason == "occluded"


def test_a_ragged_edge_is_not_fitted():
    rng = np.random.default_rng(3)
    mask = box_mask(20)
    # The left edge wanders over 12 px, every three rows (runs the cleaning keeps).
    jitter = np.repeat(rng.integers(0, 13, size=40), 3)
    left = U < (79.5 - 20 + jitter[:, None])
    mask &= ~left
    face = measure(mask, [square(0.2)], depth=flat_depth(mask))
    assert [e.reason for e in face.edges if e.start == 0] == ["ragged"]


def test_near_duplicate_planned_vertices_are_one_vertex():
    planned = square(0.2)
    doubled = np.insert(planned, 2, planned[1] + [0.001, 0.0, 0.0], axis=0)  # 1 mm apart
    face = measure(box_mask(20), [doubled], depth=flat_depth(box_mask(20)))
    assert len(face.planned) == 4 and face.matched.all()


@pytest.mark.parametrize("camera_y", [-3.0, 3.0])
def test_the_seen_side_is_the_one_not_hidden_behind_another_sheet(camera_y):
    def sheet(y, size):
        return np.array([[0, y, 0], [size, y, 0], [size, y, size], [0, y, size]], float)

    faces = [
        ("front sheet", (sheet(0.0, 1.9),)),
        ("back sheet", (sheet(0.1, 2.0),)),
        ("front sheet", (sheet(0.0, 1.9)[::-1],)),
        ("back sheet", (sheet(0.1, 2.0)[::-1],)),
    ]
    groups = group_faces(faces)
    chosen = groups[visible_side(groups, seen_from=np.array([1.0, camera_y, 1.0]))]
    assert chosen.members == (("front sheet",) if camera_y < 0 else ("back sheet",))


def _rotated_box(half, centre, degrees: float) -> np.ndarray:
    """A rectangle (half sizes (2,)) on z = DEPTH turned ``degrees`` in its plane, metres,
    camera frame."""
    turn = np.radians(degrees)
    axes = np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
    corners = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], float) * half @ axes + centre
    return np.column_stack([corners, np.full(4, DEPTH)])


def _frame_with_a_deep_hole(outer, hole, board_depth: float) -> np.ndarray:
    """Depth (H, W) metres of the plane z = DEPTH inside ``outer`` less ``hole``, ray-cast at
    the pixel centres: through the hole the rays meet the boards' side faces (square to the
    plane, ``board_depth`` deep) or a wall 1 m behind."""
    rays = np.stack([(U - CAM.ppx) / CAM.fx, (V - CAM.ppy) / CAM.fy], axis=-1)
    front = rays * DEPTH

    def inside(loop, xy):
        ring = loop[:, :2]
        edges = np.roll(ring, -1, axis=0) - ring
        cross = edges[:, 0] * (xy[..., None, 1] - ring[:, 1]) - edges[:, 1] * (
            xy[..., None, 0] - ring[:, 0]
        )
        return np.all(cross > 0, axis=-1) | np.all(cross < 0, axis=-1)

    depth = np.full(U.shape, DEPTH + 1.0)
    depth[inside(outer, front) & ~inside(hole, front)] = DEPTH
    ring = hole[:, :2]
    middle = ring.mean(axis=0)
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        normal = np.array([b[1] - a[1], a[0] - b[0]])
        normal *= np.sign(normal @ (middle - a))  # into the hole
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (normal @ a) / (rays @ normal)
        point = rays * z[..., None]
        along = (point - a) @ (b - a) / ((b - a) @ (b - a))
        hit = (z > DEPTH) & (z < DEPTH + board_depth) & (along >= 0) & (along <= 1)
        hit &= inside(hole, front)
        depth[hit] = np.minimum(depth[hit], z[hit])
    return depth


def test_a_side_face_seen_through_an_opening_does_not_move_the_edge_onto_it():
    # A hole far right of the camera's axis: its right edge is an 89 mm deep board whose side
    # faces the camera over ~3 px; the growth takes the side face's first 20 mm.
    outer = _rotated_box((0.55, 0.55), (0.2, 0.0), 0.0)
    hole = _rotated_box((0.12, 0.4), (0.45, 0.0), 3.0)[::-1]
    depth = _frame_with_a_deep_hole(outer, hole, 0.089)
    mask = np.abs(depth - DEPTH) < 0.02
    face = measure(mask, [outer, hole], depth=depth)
    assert face.matched.all()
    error = face.measured_loops[1] - hole
    # The right edge's corners (x ≈ 0.57 m, whose side face is seen): across it (x) within a
    # fifth of a pixel (2 mm at 1.5 m); crept onto the side face, the region reaches ~7 mm out.
    right = hole[:, 0] > 0.45
    np.testing.assert_allclose(error[right, 0], 0.0, atol=0.002)
