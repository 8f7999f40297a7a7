"""Planned faces: the sample frames and a real DDS-CAD stud frame seen from one side."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from conftest import SAMPLE_MODELS, shared_data
from hypothesis import given, settings
from hypothesis import strategies as st

from fv_bim.faces import choose_side, face_polygon, frame_face, group_faces, planar_faces
from fv_bim.model import open_model
from fv_samples import make_samples
from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.sim import paper_frame

FRONT = np.array([0.5, -math.sqrt(3) / 2, 0.0])  # the samples' camera side, project frame
TO_FRAME = np.linalg.inv(make_samples.frame_to_project())
DDS_CAD = "ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc"


def _sample(stem: str):
    model = open_model(SAMPLE_MODELS / f"{stem}.ifc")
    return model, model.by_guid(make_samples.guid_for(stem, "assembly"))


def _xz(points: np.ndarray) -> np.ndarray:
    """Project-frame points -> the sample frame's face coordinates (x across, z up)."""
    local = points @ TO_FRAME[:3, :3].T + TO_FRAME[:3, 3]
    np.testing.assert_allclose(local[:, 1], 0.0, atol=1e-9)  # on the camera-side face
    return local[:, [0, 2]]


def _sorted_corners(loop: np.ndarray) -> list:
    return sorted(map(tuple, np.round(_xz(loop), 6).tolist()))


@pytest.mark.parametrize("body", ["brep", "extrusion", "extrusion_ifc2x3"])
def test_square_gives_four_corners_and_one_hole_inset_by_the_board(body):
    model, frame = _sample(f"square_{body}")
    face = frame_face(model, frame, toward=FRONT)
    assert _sorted_corners(face.outer) == [(0, 0), (0, 0.8), (0.8, 0), (0.8, 0.8)]
    (hole,) = face.holes
    assert _sorted_corners(hole) == [(0.089, 0.089), (0.089, 0.711), (0.711, 0.089), (0.711, 0.711)]
    assert face.normal @ FRONT == pytest.approx(1.0)
    assert face.area == pytest.approx(0.8**2 - 0.622**2, abs=1e-9)


@pytest.mark.parametrize("body", ["brep", "extrusion"])
def test_rectangle_gives_two_openings_beside_the_centre_stud(body):
    model, frame = _sample(f"rectangle_{body}")
    face = frame_face(model, frame, toward=FRONT)
    assert len(face.outer) == 4 and len(face.holes) == 2
    spans = sorted(tuple(np.round(np.sort(_xz(h)[:, 0])[[0, -1]], 6).tolist()) for h in face.holes)
    assert spans == [(0.089, 0.7555), (0.8445, 1.511)]


@pytest.mark.parametrize("body", ["brep", "extrusion"])
def test_pentagon_gives_five_corners_and_a_parallel_inset_hole(body):
    model, frame = _sample(f"pentagon_{body}")
    face = frame_face(model, frame, toward=FRONT)
    assert len(face.outer) == 5
    (hole,) = face.holes
    assert len(hole) == 5
    outer = shapely.Polygon(_xz(face.outer))
    inner = shapely.Polygon(_xz(hole))
    assert outer.exterior.length == pytest.approx(5 * 0.525, abs=1e-6)
    assert outer.buffer(-0.089, join_style="mitre").symmetric_difference(inner).area < 1e-7


@pytest.mark.parametrize("name", ["square", "rectangle", "pentagon"])
def test_sample_faces_match_the_simulated_paper_frames(name):
    model, frame = _sample(f"{name}_extrusion")
    face = frame_face(model, frame, toward=FRONT)
    planned = shapely.Polygon(_xz(face.outer), [_xz(h) for h in face.holes])
    shape = paper_frame(name)
    centre = np.asarray(shapely.Polygon(shape.outer).centroid.coords[0])
    shift = np.asarray(shapely.Polygon(_xz(face.outer)).centroid.coords[0]) - centre
    simulated = shapely.affinity.translate(shape.polygon, *shift)
    assert planned.symmetric_difference(simulated).area < 1e-7


def test_stud_wall_in_millimetres_gives_three_openings_in_metres():
    model, wall = _sample("stud_wall_mm")
    face = frame_face(model, wall, toward=FRONT)
    assert _sorted_corners(face.outer) == [(0, 0), (0, 2.4), (1.2, 0), (1.2, 2.4)]
    widths = sorted(round(float(np.ptp(_xz(h)[:, 0])), 6) for h in face.holes)
    assert widths == [0.343, 0.343, 0.362]


def test_dds_cad_stud_frame_face_has_its_openings_between_the_studs():
    model = open_model(shared_data(DDS_CAD))
    (assembly,) = model.file.by_type("IfcElementAssembly")
    groups = planar_faces(model, assembly)
    assert len(groups[0].members) == 12
    face = frame_face(model, assembly, toward=np.array([0.0, -1.0, 0.0]))
    assert len(face.outer) == 4
    assert len(face.holes) == 8  # nine studs between one bottom and two top plates
    width = 2.6425 - -1.4032
    assert face.area + sum(shapely.Polygon(face.to_plane(h)).area for h in face.holes) == (
        pytest.approx(width * 2.555, rel=1e-4)
    )
    assert face.normal == pytest.approx([0.0, -1.0, 0.0])
    assert float(face.outer[0] @ face.normal + face.d) == pytest.approx(0.0, abs=1e-9)


def test_the_two_sides_are_separate_groups_and_toward_picks_one():
    model, frame = _sample("square_brep")
    groups = planar_faces(model, frame)
    assert groups[0].area == pytest.approx(groups[1].area)
    assert groups[0].normal @ groups[1].normal == pytest.approx(-1.0)
    back = frame_face(model, frame, toward=-FRONT)
    assert back.normal @ FRONT == pytest.approx(-1.0)
    camera_behind = make_samples.frame_to_project() @ [0.4, 2.0, 0.4, 1.0]
    seen = frame_face(model, frame, seen_from=camera_behind[:3])
    assert seen.normal @ FRONT == pytest.approx(-1.0)


def test_groups_are_sorted_by_area():
    model, frame = _sample("rectangle_extrusion")
    areas = [round(g.area, 9) for g in planar_faces(model, frame)]
    assert areas == sorted(areas, reverse=True)


def test_a_member_alone_gives_its_own_face():
    model = open_model(SAMPLE_MODELS / "square_brep.ifc")
    rail = model.by_guid(make_samples.guid_for("square_brep", "member/bottom rail"))
    face = frame_face(model, rail, toward=FRONT)
    assert face.holes == () and face.area == pytest.approx(0.8 * 0.089)


def test_an_element_without_a_body_is_refused():
    model = open_model(SAMPLE_MODELS / "square_brep.ifc")
    with pytest.raises(ElementError, match="square_brep.ifc"):
        planar_faces(model, make_samples.guid_for("square_brep", "stake/S1"))
    with pytest.raises(ElementError, match="no element has GlobalId"):
        planar_faces(model, "0000000000000000000000")


def _square_ring(y: float) -> np.ndarray:
    return np.array([[0, y, 0], [1, y, 0], [1, y, 1], [0, y, 1]], dtype=float)


def test_offset_tolerance_decides_what_is_coplanar():
    near = group_faces([("a", (_square_ring(0.0),)), ("b", (_square_ring(5e-7),))])
    far = group_faces([("a", (_square_ring(0.0),)), ("b", (_square_ring(5e-6),))])
    assert [len(g.faces) for g in near] == [2]
    assert [len(g.faces) for g in far] == [1, 1]


def test_loop_order_gives_the_side_and_non_planar_faces_are_left_out():
    bent = _square_ring(0.0)
    bent[2, 1] = 0.01
    groups = group_faces(
        [("a", (_square_ring(0.0),)), ("a", (_square_ring(0.0)[::-1],)), ("a", (bent,))]
    )
    assert sorted(tuple(np.round(g.normal, 6)) for g in groups) == [(0, -1, 0), (0, 1, 0)]


def test_a_face_with_a_hole_and_touching_faces_unite_into_one_polygon():
    left = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=float)
    right = left + [1 + 1e-12, 0, 0]  # rounding-level seam
    face = face_polygon(group_faces([("a", (left,)), ("b", (right,))])[0])
    assert len(face.outer) == 4 and face.area == pytest.approx(2.0)
    np.testing.assert_allclose(np.cross(*face.axes), face.normal, atol=1e-12)
    np.testing.assert_allclose(face.from_plane(face.to_plane(face.outer)), face.outer, atol=1e-12)


def test_choose_side_refuses_a_bad_direction():
    groups = group_faces([("a", (_square_ring(0.0),))])
    with pytest.raises(FvError, match="toward"):
        choose_side(groups, toward=np.zeros(3))
    with pytest.raises(ElementError, match="no face"):
        choose_side(groups, toward=np.array([0.0, 1.0, 0.0]))


def test_separate_pieces_give_the_largest_with_a_warning():
    small = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=float)
    large = small * [2, 1, 2] + [3, 0, 0]
    with pytest.warns(FvWarning, match="2 separate pieces"):
        face = face_polygon(group_faces([("a", (small,)), ("b", (large,))])[0])
    assert face.area == pytest.approx(4.0)


def _board_faces() -> list:
    """The square frame's front faces as four boards in the XZ plane (normal -y)."""

    def board(x0, z0, x1, z1):
        return np.array([[x0, 0, z0], [x1, 0, z0], [x1, 0, z1], [x0, 0, z1]], dtype=float)

    return [
        ("bottom", (board(0, 0, 0.8, 0.089),)),
        ("top", (board(0, 0.711, 0.8, 0.8),)),
        ("left", (board(0, 0.089, 0.089, 0.711),)),
        ("right", (board(0.711, 0.089, 0.8, 0.711),)),
    ]


@settings(max_examples=25, deadline=None)
@given(
    axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1),
    angle=st.floats(-math.pi, math.pi),
    offset=st.tuples(*[st.floats(-2e6, 2e6)] * 3),
)
def test_a_moved_frame_keeps_its_face(axis, angle, offset):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    moved = [
        (m, tuple(loop @ rotation.T + offset for loop in loops)) for m, loops in _board_faces()
    ]
    face = face_polygon(group_faces(moved)[0])
    assert len(face.outer) == 4 and len(face.holes) == 1 and len(face.holes[0]) == 4
    assert face.area == pytest.approx(0.8**2 - 0.622**2, abs=1e-6)
    np.testing.assert_allclose(face.normal, rotation @ [0, -1, 0], atol=1e-9)


def test_a_union_geos_refuses_is_an_element_error_naming_the_members(monkeypatch):
    """GEOS raises for topologies it cannot handle (the fuzz run met them far out); the user
    gets the members in one sentence, not a GEOSException."""

    def refuse(polygons):
        raise shapely.errors.GEOSException("TopologyException: side location conflict")

    monkeypatch.setattr("fv_bim.faces.unite", refuse)
    ring = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    group = group_faces([("m1", (ring,)), ("m2", (ring + [1, 0, 0],))])[0]
    with pytest.raises(ElementError, match="faces of m1, m2 cannot be united"):
        face_polygon(group)
