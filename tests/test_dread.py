"""The D-READ traces, proved against IfcOpenShell's own geometry.

For every element with a body in the real exports (../shared/data/ifc) and the sample models,
each traced point lies within 1e-6 m of a vertex of ``ifcopenshell.geom`` (world coordinates,
metres) and every geom vertex within 1e-6 m of a traced point: the two vertex sets are equal,
for clipped elements (DDS-CAD's IfcBooleanClippingResults, traced by fv_bim.clip) too. The
item kinds the real files lack (indexed poly-curves, profiles with voids, Breps with voids, PnIndex, mirrored
and non-uniform mappings) are built here and proved the same way.
"""

from __future__ import annotations

import functools
from collections import Counter
from pathlib import Path

import ifcopenshell
import ifcopenshell.geom
import numpy as np
import pytest
from conftest import SAMPLE_MODELS, SHARED_DATA, shared_data
from scipy.spatial import cKDTree

from fv_bim import dread
from fv_bim.dread import (
    ElementPoints,
    body_representation,
    geom_settings,
    trace_element,
    trace_model,
)
from fv_bim.model import axis_placement_matrix, open_model, placement_matrix
from fv_vision.errors import ElementError

TOLERANCE = 1e-6  # metres

# What each real export is served by (trace_model(ifc_class="IfcProduct")): a regression
# table, the same as docs/ifc.md.
EXPECTED_SOURCES = {
    "IOS_bonsai-test_geolocation-mapconversion-angle.ifc": {"tessellation": 8},
    "IOSfiles_487.ifc": {"brep": 10, "extrusion": 4, "geom": 4},
    "IOSfiles_539--rotated-studs--augmented.ifc": {"extrusion": 425},
    "IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc": {"extrusion": 12},
    "IOSfiles_602--wall--missing-subtraction--augmented.ifc": {"extrusion": 2, "geom": 3},
    "IOSfiles_TestModel_IFC4Add2.ifc": {"mapped": 9, "extrusion": 16, "tessellation": 2, "geom": 5},
    "IOSfiles_large_offset.ifc": {"mapped": 1, "extrusion": 9, "geom": 3},
    "bSI-STF_UT_One_String_One_Point_in_MGA_56__DERIVED_header-IFC4X3_ADD2.ifc": {},
    "bSI43_geographic-referencing-utm.ifc": {"tessellation": 1},
    "bSI43_wall-elemented-case.ifc": {"mapped": 1, "extrusion": 2, "geom": 3},
}


def geom_vertices(model, elements, settings=None) -> dict[int, np.ndarray]:
    """IfcOpenShell's world-coordinate vertices (K, 3) metres per element step id."""
    vertices: dict[int, np.ndarray] = {}
    if not elements:
        return vertices
    iterator = ifcopenshell.geom.iterator(
        settings or geom_settings(), model.file, 2, include=elements
    )
    assert iterator.initialize()
    while True:
        shape = iterator.get()
        vertices[shape.id] = np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)
        if not iterator.next():
            break
    return vertices


def assert_same_vertices(traced: np.ndarray, geom: np.ndarray, *, equal: bool, label: str) -> None:
    to_geom = cKDTree(geom).query(traced)[0].max()
    assert to_geom <= TOLERANCE, (
        f"{label}: a traced point is {to_geom:.3g} m from every geom vertex"
    )
    if equal:
        to_traced = cKDTree(traced).query(geom)[0].max()
        assert to_traced <= TOLERANCE, (
            f"{label}: a geom vertex is {to_traced:.3g} m from every traced point"
        )


def cross_check(model, traced: list[ElementPoints]) -> None:
    """Traced points against geom's vertices of the same elements.

    geom-sourced elements are IfcOpenShell's vertices already: nothing to prove. Elements
    traced because every opening near them is clear of them (see ``test_an_opening_clear_of
    _a_stud_leaves_it_traced``) are compared with geom's uncut body: the subtraction is a
    no-op there, but IfcOpenShell 0.9 distorts non-uniformly mapped items when it runs it.
    """
    own = [e for e in traced if e.source != "geom"]
    tracer = dread._Tracer(model)
    cleared = [e for e in own if tracer.cut_reason(model.by_guid(e.global_id)) is not None]
    plain = [e for e in own if e not in cleared]
    uncut = geom_settings()
    uncut.set("disable-opening-subtractions", True)
    for group, settings in ((plain, None), (cleared, uncut)):
        vertices = geom_vertices(model, [model.by_guid(e.global_id) for e in group], settings)
        for e in group:
            label = f"{model.path.name} {e.global_id} {e.ifc_class} ({e.source})"
            geom = vertices[model.by_guid(e.global_id).id()]
            assert_same_vertices(e.points, geom, equal=True, label=label)


def model_files() -> list:
    """Every real export in ../shared/data/ifc (one skipped entry, with the reason, when that
    folder is absent) and every sample model."""
    shared = sorted((SHARED_DATA / "ifc").glob("*.ifc"))
    if not shared:
        reason = f"third-party IFC exports {SHARED_DATA / 'ifc'} are not present"
        shared = [pytest.param(None, marks=pytest.mark.skip(reason=reason), id="shared-data")]
    return shared + sorted(SAMPLE_MODELS.glob("*.ifc"))


@functools.cache
def traced_products(path: Path):
    """(model, traced, skipped) of every IfcProduct: shared by the tests of one file."""
    model = open_model(path)
    return (model, *trace_model(model, ifc_class="IfcProduct"))


@pytest.mark.parametrize("path", model_files(), ids=lambda p: p.name)
def test_every_traced_point_is_an_ifcopenshell_vertex(path):
    model, traced, skipped = traced_products(path)
    cross_check(model, traced)
    clipped = [e for e in traced if e.clipped and e.source != "geom"]
    if clipped:
        # IfcOpenShell merges points within its tolerance: a DDS-CAD stud whose clip cuts a
        # 0.24 µm sliver off keeps it there, 5e-6 of its volume.
        assert_same_solids(model, clipped, rel=2e-5)
    for e in traced:
        assert e.points.dtype == np.float64 and e.points.shape[1] == 3
        assert len(e.traces) == len(e.points)
        assert e.source in dread.SOURCES
        assert (e.source == "geom") == bool(e.reason)
    counts = Counter(e.source for e in traced)
    if path.name in EXPECTED_SOURCES:
        assert dict(counts) == EXPECTED_SOURCES[path.name]
    else:  # sample models: authored for the traces, so none needs IfcOpenShell's geometry
        assert counts and "geom" not in counts


def test_the_dds_cad_frame_traces_every_member_the_clipped_ones_through_their_clips():
    model, products, skipped = traced_products(
        shared_data("ifc/IOSfiles_539--rotated-studs--augmented.ifc")
    )
    traced = [e for e in products if model.by_guid(e.global_id).is_a("IfcElement")]
    skipped = [(g, r) for g, r in skipped if model.by_guid(g).is_a("IfcElement")]
    assert len(traced) == 425 and Counter(e.ifc_class for e in traced) == {
        "IfcMember": 406,
        "IfcBeam": 19,
    }
    clipped = [e for e in traced if e.clipped]
    assert len(clipped) == 56 and {(e.source, e.reason) for e in clipped} == {("extrusion", "")}
    # 56 bodies, 88 clips: 32 of them cut what another clip left.
    clips = Counter(
        step
        for e in clipped
        for chain in e.traces
        for step, kind in chain[3:]
        if kind == "IfcBooleanClippingResult"
    )
    assert len(clips) == 88
    cut_elements = 0
    for e in clipped:
        kinds = [[kind for _, kind in chain[3:]] for chain in e.traces]
        # Most clips cut the extrusion somewhere (a noggin cut at both ends keeps none of its
        # corners); some only meet it at an end face and leave its corners as they are.
        cut = [k for k in kinds if k[-1] == "IfcPlane"]
        kept = [k for k in kinds if k[-1] != "IfcPlane"]
        cut_elements += bool(cut)
        assert all(
            k[-3:] == ["IfcBooleanClippingResult", "IfcHalfSpaceSolid", "IfcPlane"] for k in cut
        )
        assert all(
            k[0] == "IfcBooleanClippingResult"
            and k[-2:] == ["IfcExtrudedAreaSolid", "IfcRectangleProfileDef"]
            for k in kept
        )
    assert cut_elements >= 30
    assert all(reason.startswith("has no Body representation") for _, reason in skipped)
    assert {model.by_guid(g).is_a() for g, _ in skipped} == {
        "IfcElementAssembly",
        "IfcWallElementedCase",
        "IfcSlabElementedCase",
    }


def test_a_clipped_stud_is_its_clipped_solid_not_the_uncut_extrusion():
    """What the camera sees of a clipped stud is the cut face: the clipped trace, equal to
    geom's vertices, never the uncut box; its cut points lie on the clipping planes."""
    model = open_model(shared_data("ifc/IOSfiles_539--rotated-studs--augmented.ifc"))
    studs = [
        e
        for e in model.file.by_type("IfcMember")
        if body_representation(e).RepresentationType == "Clipping"
    ]
    vertices = geom_vertices(model, studs)
    changed = 0
    for stud in studs:
        points = trace_element(model, stud)
        assert points.source == "extrusion" and points.clipped
        assert_same_vertices(points.points, vertices[stud.id()], equal=True, label=stud.GlobalId)
        operand = body_representation(stud).Items[0]
        while operand.is_a("IfcBooleanClippingResult"):
            operand = operand.FirstOperand
        matrix = placement_matrix(model, stud)
        uncut = dread._Tracer(model)._item(operand).moved(matrix).points
        if cKDTree(vertices[stud.id()]).query(uncut)[0].max() > 0.001:  # the clip cuts it
            assert cKDTree(points.points).query(uncut)[0].max() > 0.001
            changed += 1
        for point, chain in zip(points.points, points.traces, strict=True):
            if chain[-1][1] == "IfcPlane":
                plane = model.file.by_id(chain[-1][0]).Position
                frame = matrix @ axis_placement_matrix(plane, model.unit_scale)
                assert abs((point - frame[:3, 3]) @ frame[:3, 2]) < 1e-12
    assert changed >= 3


def test_the_sema_wall_clip_that_a_bounded_half_space_crosses_stays_geom():
    """602's wall is cut by two IfcPolygonalBoundedHalfSpaces and a half-space; the first
    boundary ends 1.2 mm short of the part of the wall its plane takes away, which no plain
    planar clip reproduces, so IfcOpenShell builds the wall (its openings cut it too)."""
    model = open_model(shared_data("ifc/IOSfiles_602--wall--missing-subtraction--augmented.ifc"))
    (wall,) = model.file.by_type("IfcWallStandardCase")
    mesh = dread._Tracer(model).representation(body_representation(wall))
    assert isinstance(mesh, dread._Geom) and mesh.clipped
    assert "IfcPolygonalBoundedHalfSpace #590 cuts across the solid" in mesh.reason
    points = trace_element(model, wall)
    assert (points.source, points.clipped) == ("geom", True)
    assert "has openings" in points.reason


def test_brep_chains_follow_figure_5_down_to_the_cartesian_point():
    model = open_model(SAMPLE_MODELS / "square_brep.ifc")
    traced, _ = trace_model(model, ifc_class="IfcMember")
    for e in traced:
        matrix = placement_matrix(model, model.by_guid(e.global_id))
        for point, chain in zip(e.points, e.traces, strict=True):
            assert [kind for _, kind in chain] == [
                "IfcMember",
                "IfcProductDefinitionShape",
                "IfcShapeRepresentation",
                "IfcFacetedBrep",
                "IfcClosedShell",
                "IfcFace",
                "IfcFaceOuterBound",
                "IfcPolyLoop",
                "IfcCartesianPoint",
            ]
            local = np.array(model.file.by_id(chain[-1][0]).Coordinates) * model.unit_scale
            np.testing.assert_allclose(matrix[:3, :3] @ local + matrix[:3, 3], point, atol=1e-12)


def test_wall_elemented_case_mapped_non_uniform_traces_match_geom_uncut():
    """The inch model's parts are mapped with non-uniform scale; the wall's openings cut three
    of them (so they are served by geom, with a warning), but the mapped trace itself matches
    geom's uncut geometry exactly, and the panel the openings miss is traced."""
    model = open_model(shared_data("ifc/bSI43_wall-elemented-case.ifc"))
    uncut = geom_settings()
    uncut.set("disable-opening-subtractions", True)
    parts = [
        e
        for e in model.file.by_type("IfcElement")
        if body_representation(e) is not None
        and body_representation(e).RepresentationType == "MappedRepresentation"
    ]
    assert len(parts) == 4
    vertices = geom_vertices(model, parts, uncut)
    tracer = dread._Tracer(model)
    for part in parts:
        mesh = tracer.representation(body_representation(part))
        assert mesh.kind == "mapped"
        world = mesh.moved(placement_matrix(model, part)).points
        assert_same_vertices(world, vertices[part.id()], equal=True, label=part.GlobalId)
        points = trace_element(model, part)
        if part.Name == "Panel Reverse":
            assert points.source == "mapped" and not points.clipped
        else:
            assert points.source == "geom" and "distorts non-uniformly scaled" in points.reason


def test_an_opening_clear_of_a_stud_leaves_it_traced(tmp_path):
    """A wall with a window opening aggregates two studs: the one the opening crosses is
    IfcOpenShell's cut solid, the one beside it is traced and equals geom with the cut."""
    b = Builder()
    f = b.f
    profile = f.createIfcRectangleProfileDef("AREA", None, None, 38.0, 89.0)
    studs = []
    for x in (0.0, 800.0):
        b.member(b.extrude(profile))
        stud = f.by_guid(b.members[-1])
        stud.ObjectPlacement = f.createIfcLocalPlacement(b.site, b.placement3((x, 0, 0)))
        studs.append(stud)
    wall = f.createIfcWall(ifcopenshell.guid.new(), Name="wall", ObjectPlacement=b.site)
    f.createIfcRelAggregates(ifcopenshell.guid.new(), RelatingObject=wall, RelatedObjects=studs)
    box = f.createIfcRectangleProfileDef(
        "AREA", None, f.createIfcAxis2Placement2D(b.point2(100, 0)), 400.0, 300.0
    )
    hole = f.createIfcExtrudedAreaSolid(
        box, b.placement3((0, 0, 100)), f.createIfcDirection((0.0, 0.0, 1.0)), 200.0
    )
    opening = f.createIfcOpeningElement(
        ifcopenshell.guid.new(),
        Name="window",
        ObjectPlacement=b.site,
        Representation=f.createIfcProductDefinitionShape(
            None, None, [f.createIfcShapeRepresentation(b.body, "Body", "SweptSolid", [hole])]
        ),
    )
    f.createIfcRelVoidsElement(
        ifcopenshell.guid.new(), RelatingBuildingElement=wall, RelatedOpeningElement=opening
    )
    f.write(str(tmp_path / "window.ifc"))
    model = open_model(tmp_path / "window.ifc")
    crossed, beside = trace_model(model, elements=[s.GlobalId for s in studs])[0]
    assert (crossed.source, crossed.clipped) == ("geom", True)
    assert "its aggregate" in crossed.reason and "has openings" in crossed.reason
    assert (beside.source, beside.clipped) == ("extrusion", False)
    vertices = geom_vertices(model, [model.by_guid(beside.global_id)])  # with the subtraction
    assert_same_vertices(
        beside.points, vertices[model.by_guid(beside.global_id).id()], equal=True, label="beside"
    )


def test_extrusion_faces_are_two_caps_and_one_side_per_profile_edge():
    model = open_model(
        shared_data("ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc")
    )
    traced, _ = trace_model(model)
    for e in traced:
        assert len(e.faces) == 6
        tree = cKDTree(e.points)
        for face in e.faces:
            (loop,) = face.loops
            assert tree.query(loop)[0].max() == 0.0
            centred = loop - loop.mean(axis=0)
            assert np.linalg.svd(centred, compute_uv=False)[-1] < 1e-9  # planar


def test_unknown_global_id_and_no_body_are_element_errors():
    model = open_model(
        shared_data("ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc")
    )
    with pytest.raises(ElementError, match="no element has GlobalId"):
        trace_model(model, elements=["0000000000000000000000"])
    assembly = model.file.by_type("IfcElementAssembly")[0]
    with pytest.raises(
        ElementError, match="has no Body representation .its geometry is in its 12 parts"
    ):
        trace_element(model, assembly.GlobalId)
    traced, skipped = trace_model(model, elements=[assembly, model.file.by_type("IfcMember")[0]])
    assert [e.ifc_class for e in traced] == ["IfcMember"]
    assert skipped == [
        (assembly.GlobalId, "has no Body representation (its geometry is in its 12 parts)")
    ]


def test_an_unknown_class_is_an_element_error():
    model = open_model(
        shared_data("ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc")
    )
    with pytest.raises(ElementError, match="'IfcMembr' is not an entity of IFC4"):
        trace_model(model, ifc_class="IfcMembr")


def test_default_selection_leaves_out_openings_but_a_class_brings_them_in():
    model = open_model(shared_data("ifc/IOSfiles_large_offset.ifc"))
    default, _ = trace_model(model)
    assert not any(e.ifc_class == "IfcOpeningElement" for e in default)
    openings, _ = trace_model(model, ifc_class="IfcOpeningElement")
    assert len(openings) == 5 and {e.source for e in openings} == {"extrusion"}


# --- synthetic items the real files lack ------------------------------------------------


class Builder:
    """A millimetre IFC4 model with one IfcMember per body item, placed and rotated."""

    def __init__(self):
        self.f = f = ifcopenshell.file(schema="IFC4")
        unit = f.createIfcSIUnit(None, "LENGTHUNIT", "MILLI", "METRE")
        origin = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 0.0)))
        self.context = f.createIfcGeometricRepresentationContext(
            None, "Model", 3, 1e-5, origin, None
        )
        self.body = f.createIfcGeometricRepresentationSubContext(
            "Body", "Model", None, None, None, None, self.context, None, "MODEL_VIEW", None
        )
        f.createIfcProject(
            ifcopenshell.guid.new(),
            Name="synthetic",
            UnitsInContext=f.createIfcUnitAssignment([unit]),
            RepresentationContexts=[self.context],
        )
        site = f.createIfcAxis2Placement3D(
            f.createIfcCartesianPoint((3.2e8, -1.7e8, 250.0)),
            f.createIfcDirection((0.1, 0.2, 0.97)),
            f.createIfcDirection((0.6, -0.8, 0.0)),
        )
        self.site = f.createIfcLocalPlacement(None, site)
        self.members: list[str] = []

    def point2(self, x, y):
        return self.f.createIfcCartesianPoint((float(x), float(y)))

    def placement3(self, xyz=(0.0, 0.0, 0.0), axis=None, ref=None):
        f = self.f
        return f.createIfcAxis2Placement3D(
            f.createIfcCartesianPoint(tuple(float(c) for c in xyz)),
            f.createIfcDirection(axis) if axis else None,
            f.createIfcDirection(ref) if ref else None,
        )

    def member(self, item, kind="SweptSolid"):
        f = self.f
        representation = f.createIfcShapeRepresentation(self.body, "Body", kind, [item])
        placement = f.createIfcLocalPlacement(
            self.site, self.placement3((100.0 * len(self.members), 0, 0), (0, 1, 0), (1, 0, 0))
        )
        member = f.createIfcMember(
            ifcopenshell.guid.new(),
            Name=item.is_a(),
            ObjectPlacement=placement,
            Representation=f.createIfcProductDefinitionShape(None, None, [representation]),
        )
        self.members.append(member.GlobalId)
        return representation

    def extrude(self, profile, direction=(0.0, 0.0, 1.0)):
        f = self.f
        return f.createIfcExtrudedAreaSolid(
            profile,
            self.placement3((5, 6, 7), (0, 0, 1), (0.8, 0.6, 0)),
            f.createIfcDirection(direction),
            420.0,
        )


def build_synthetic(path: Path) -> list[str]:
    b = Builder()
    f = b.f
    # IfcIndexedPolyCurve without and with segments, an inset L-profile with a hole
    outline = [(0, 0), (300, 0), (300, 89), (89, 89), (89, 200), (0, 200)]
    plist = f.createIfcCartesianPointList2D([tuple(map(float, p)) for p in outline])
    b.member(
        b.extrude(
            f.createIfcArbitraryClosedProfileDef(
                "AREA", None, f.createIfcIndexedPolyCurve(plist, None, False)
            )
        )
    )
    segments = [f.createIfcLineIndex((1, 2, 3)), f.createIfcLineIndex((3, 4, 5, 6, 1))]
    curve = f.createIfcIndexedPolyCurve(plist, segments, False)
    hole = f.createIfcPolyline(
        [b.point2(*p) for p in [(20, 20), (20, 60), (60, 60), (60, 20), (20, 20)]]
    )
    b.member(
        b.extrude(
            f.createIfcArbitraryProfileDefWithVoids("AREA", None, curve, [hole]), (0.3, 0.0, 0.95)
        )
    )
    # a composite curve of polylines, one of them reversed; and a downward extrusion
    first = f.createIfcPolyline([b.point2(0, 0), b.point2(200, 0), b.point2(200, 50)])
    second = f.createIfcPolyline([b.point2(0, 0), b.point2(0, 50), b.point2(200, 50)])
    composite = f.createIfcCompositeCurve(
        [
            f.createIfcCompositeCurveSegment("CONTINUOUS", True, first),
            f.createIfcCompositeCurveSegment("CONTINUOUS", False, second),
        ],
        False,
    )
    b.member(
        b.extrude(f.createIfcArbitraryClosedProfileDef("AREA", None, composite), (0.0, 0.0, -1.0))
    )
    # a rectangle profile with its own position
    rect = f.createIfcRectangleProfileDef(
        "AREA",
        None,
        f.createIfcAxis2Placement2D(b.point2(10, 20), f.createIfcDirection((0.6, 0.8))),
        38.0,
        89.0,
    )
    b.member(b.extrude(rect))

    # a faceted Brep with a void (a box in a box)
    def shell(lo, hi, flip=False):
        corners = [(x, y, z) for z in (lo, hi) for y in (lo, hi) for x in (lo, hi)]
        pts = [f.createIfcCartesianPoint(tuple(map(float, c))) for c in corners]
        quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
        faces = [
            f.createIfcFace(
                [f.createIfcFaceOuterBound(f.createIfcPolyLoop([pts[i] for i in q]), not flip)]
            )
            for q in quads
        ]
        return f.createIfcClosedShell(faces)

    b.member(f.createIfcFacetedBrep(shell(0, 100)), "Brep")
    b.member(f.createIfcFacetedBrepWithVoids(shell(0, 100), [shell(30, 60, flip=True)]), "Brep")
    # tessellations: a triangulated tetrahedron with PnIndex, a polygonal face set with a void
    coords = f.createIfcCartesianPointList3D(
        [(9.0, 9.0, 9.0), (0.0, 0.0, 0.0), (100.0, 0.0, 0.0), (0.0, 100.0, 0.0), (0.0, 0.0, 100.0)]
    )
    b.member(
        f.createIfcTriangulatedFaceSet(
            coords, None, True, [(1, 3, 2), (1, 2, 4), (1, 4, 3), (2, 3, 4)], [2, 3, 4, 5]
        ),
        "Tessellation",
    )
    square = [
        (0, 0, 0),
        (100, 0, 0),
        (100, 100, 0),
        (0, 100, 0),
        (30, 30, 0),
        (60, 30, 0),
        (60, 60, 0),
        (30, 60, 0),
    ]
    prism = square + [(x, y, 50) for x, y, _ in square]
    coords = f.createIfcCartesianPointList3D([tuple(map(float, p)) for p in prism])
    faces = [
        f.createIfcIndexedPolygonalFaceWithVoids((1, 4, 3, 2), [(5, 6, 7, 8)]),
        f.createIfcIndexedPolygonalFaceWithVoids((9, 10, 11, 12), [(13, 16, 15, 14)]),
    ]
    ring = [(1, 2), (2, 3), (3, 4), (4, 1)]
    faces += [f.createIfcIndexedPolygonalFace((a, b_, b_ + 8, a + 8)) for a, b_ in ring]
    faces += [f.createIfcIndexedPolygonalFace((a + 4, a + 12, b_ + 12, b_ + 4)) for a, b_ in ring]
    b.member(f.createIfcPolygonalFaceSet(coords, True, faces, None), "Tessellation")
    # mapped items: origin moved, target rotated, mirrored (Axis2 flipped) and non-uniform
    source = f.createIfcShapeRepresentation(b.body, "Body", "SweptSolid", [b.extrude(rect)])
    mapping = f.createIfcRepresentationMap(b.placement3((15, -4, 2)), source)
    operators = [
        f.createIfcCartesianTransformationOperator3D(
            f.createIfcDirection((0.0, 1.0, 0.0)),
            None,
            f.createIfcCartesianPoint((50.0, 60.0, 70.0)),
            1.5,
            None,
        ),
        f.createIfcCartesianTransformationOperator3D(
            None,
            f.createIfcDirection((0.0, -1.0, 0.0)),
            f.createIfcCartesianPoint((0.0, 0.0, 0.0)),
            None,
            None,
        ),
        f.createIfcCartesianTransformationOperator3DnonUniform(
            f.createIfcDirection((0.0, 0.0, 1.0)),
            None,
            f.createIfcCartesianPoint((1.0, 2.0, 3.0)),
            0.25,
            f.createIfcDirection((1.0, 0.0, 0.0)),
            2.0,
            3.0,
        ),
    ]
    for operator in operators:
        b.member(f.createIfcMappedItem(mapping, operator), "MappedRepresentation")
    f.write(str(path))
    return b.members


def test_synthetic_items_of_every_trace_match_geom(tmp_path):
    members = build_synthetic(tmp_path / "synthetic.ifc")
    model = open_model(tmp_path / "synthetic.ifc")
    traced, skipped = trace_model(model, elements=members)
    assert not skipped
    sources = ["extrusion"] * 4 + ["brep"] * 2 + ["tessellation"] * 2 + ["mapped"] * 3
    assert [e.source for e in traced] == sources
    assert all(not e.clipped for e in traced)
    with_voids = traced.pop(
        5
    )  # IfcOpenShell 0.9 fails on IfcFacetedBrepWithVoids: no geom to prove
    cross_check(model, traced)
    assert len(traced[1].points) == 2 * (6 + 4)  # the L-profile's 6 corners and its hole's 4
    assert len(traced[5].points) == 4  # PnIndex leaves the unused first coordinate out
    assert [len(face.loops) for face in traced[6].faces[:2]] == [2, 2]  # faces with voids
    assert len(with_voids.points) == 16 and len(with_voids.faces) == 12
    shift = with_voids.points[0] - traced[4].points[0]  # the same box, one member further on
    np.testing.assert_allclose(with_voids.points[:8] - shift, traced[4].points, rtol=0, atol=1e-9)
    inner = with_voids.faces[6].loops[0]
    outer_normal = np.cross(*(with_voids.faces[0].loops[0][1:3] - with_voids.faces[0].loops[0][0]))
    inner_normal = np.cross(*(inner[1:3] - inner[0]))
    assert np.dot(outer_normal, inner_normal) < 0  # Orientation .F. reverses the void's loops


def build_clips(path: Path) -> list[str]:
    """Members whose bodies are clips of extrusions, in the member's own (rotated) frame:

    0. an L-profile with a hole, cut straight across its height: the cap is an L with a hole;
    1. the same L cut along its length by x + y = 250, taking the corner away: each L-shaped
       face falls into two pieces and the cut leaves two cap loops;
    2. a clip of a clip, AgreementFlag .T. then .F.: a board with a sloped top and a mitre;
    3. a board cut by a plane through two of its edges (points on the plane kept as they are);
    4. a polygonal-bounded half-space whose boundary holds all it takes (a plain cut);
    5. a polygonal-bounded half-space whose boundary misses the board (no cut at all);
    6. a hollow section cut at 45° through its void's top edge: the void's section touches
       the outer one, and must stay a hole of the cap;
    7. a faceted Brep cube whose faces each have their own IfcCartesianPoints, cut across;
    8. a polygonal-bounded half-space on the board's end face, its boundary half over it
       (it takes nothing).
    """
    b = Builder()
    f = b.f
    outline = [(0, 0), (300, 0), (300, 89), (89, 89), (89, 200), (0, 200)]
    l_curve = f.createIfcPolyline([b.point2(*p) for p in [*outline, outline[0]]])
    hole = f.createIfcPolyline(
        [b.point2(*p) for p in [(20, 20), (20, 60), (60, 60), (60, 20), (20, 20)]]
    )
    l_profile = f.createIfcArbitraryProfileDefWithVoids("AREA", None, l_curve, [hole])
    board = f.createIfcRectangleProfileDef("AREA", None, None, 38.0, 89.0)

    def solid(profile, depth=420.0):
        return f.createIfcExtrudedAreaSolid(
            profile, b.placement3(), f.createIfcDirection((0.0, 0.0, 1.0)), depth
        )

    def plane(xyz, axis, ref=None):
        return f.createIfcPlane(b.placement3(xyz, axis, ref))

    def cut(operand, space):
        return f.createIfcBooleanClippingResult("DIFFERENCE", operand, space)

    across = f.createIfcHalfSpaceSolid(plane((0, 0, 250), (0.05, 0.02, 1.0)), False)
    b.member(cut(solid(l_profile), across), "Clipping")
    corner = f.createIfcHalfSpaceSolid(plane((125, 125, 0), (1, 1, 0), (0, 0, 1)), True)
    b.member(cut(solid(l_profile), corner), "Clipping")
    slope = f.createIfcHalfSpaceSolid(plane((0, 0, 380), (0.3, 0.0, 1.0)), False)
    mitre = f.createIfcHalfSpaceSolid(plane((0, 0, 20), (0.0, 0.6, -1.0)), True)
    b.member(cut(cut(solid(board), slope), mitre), "Clipping")
    through_edges = f.createIfcHalfSpaceSolid(plane((19, 0, 420), (420, 0, -38)), False)
    b.member(cut(solid(board), through_edges), "Clipping")
    box = [(-100, -100), (100, -100), (100, 100), (-100, 100), (-100, -100)]
    clear = [(300, 300), (400, 300), (400, 400), (300, 400), (300, 300)]
    for boundary in (box, clear):
        bounded = f.createIfcPolygonalBoundedHalfSpace(
            plane((0, 0, 300), (0, 0.4, 1)),
            False,
            b.placement3(),
            f.createIfcPolyline([b.point2(*p) for p in boundary]),
        )
        b.member(cut(solid(board), bounded), "Clipping")

    def polyline(corners):
        return f.createIfcPolyline([b.point2(*c) for c in [*corners, corners[0]]])

    tube = f.createIfcArbitraryProfileDefWithVoids(
        "AREA",
        None,
        polyline([(0, 0), (100, 0), (100, 100), (0, 100)]),
        [polyline([(20, 20), (20, 80), (80, 80), (80, 20)])],
    )
    void_edge = f.createIfcHalfSpaceSolid(plane((20, 50, 200), (1, 0, 1)), True)
    b.member(cut(solid(tube, 200.0), void_edge), "Clipping")
    cube = [(x, y, z) for z in (0, 100) for y in (0, 100) for x in (0, 100)]
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = [  # each face its own points, as many Brep exporters write them
        f.createIfcFace(
            [
                f.createIfcFaceOuterBound(
                    f.createIfcPolyLoop(
                        [f.createIfcCartesianPoint(tuple(map(float, cube[i]))) for i in q]
                    ),
                    True,
                )
            ]
        )
        for q in quads
    ]
    brep = f.createIfcFacetedBrep(f.createIfcClosedShell(faces))
    across_cube = f.createIfcHalfSpaceSolid(plane((0, 0, 50), (0.2, 0.1, 1.0)), False)
    b.member(cut(brep, across_cube), "Clipping")
    end_face = f.createIfcPolygonalBoundedHalfSpace(
        plane((0, 0, 420), (0, 0, 1)),
        False,
        b.placement3(),
        polyline([(-1, -20), (40, -20), (40, 20), (-1, 20)]),
    )
    b.member(cut(solid(board), end_face), "Clipping")
    f.write(str(path))
    return b.members


def _volume_of_faces(faces, origin) -> float:
    """The volume a closed set of planar faces (loops of (K, 3) corners) bounds; ``origin``
    a point near them (the model is 360 km out: from the world origin the sum cancels)."""
    total = 0.0
    for face in faces:
        moved = [loop - origin for loop in face]
        area = sum(0.5 * np.cross(loop, np.roll(loop, -1, axis=0)).sum(axis=0) for loop in moved)
        total += float(moved[0][0] @ area) / 3.0
    return total


def assert_same_solids(model, traced: list[ElementPoints], *, rel: float = 1e-9) -> None:
    """Each traced element's faces bound a closed solid (every edge walked once each way)
    of IfcOpenShell's volume: equal vertex sets can still hide a wrong face."""
    elements = [model.by_guid(e.global_id) for e in traced]
    iterator = ifcopenshell.geom.iterator(geom_settings(), model.file, 2, include=elements)
    assert iterator.initialize()
    volumes, origins = {}, {e.global_id: e.points[0] for e in traced}
    while True:
        shape = iterator.get()
        verts = np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)
        triangles = verts[np.asarray(shape.geometry.faces).reshape(-1, 3)] - origins[shape.guid]
        volumes[shape.guid] = float(
            np.einsum("ij,ij->i", triangles[:, 0], np.cross(triangles[:, 1], triangles[:, 2])).sum()
            / 6.0
        )
        if not iterator.next():
            break
    for e in traced:
        label = f"{model.path.name} {e.global_id} {e.name}"
        faces = [face.loops for face in e.faces]
        volume = _volume_of_faces(faces, e.points[0])
        assert volume == pytest.approx(volumes[e.global_id], rel=rel, abs=1e-15), label
        edges = Counter()
        index = {tuple(p): i for i, p in enumerate(np.round(e.points, 9).tolist())}
        for face in faces:
            for loop in face:
                ids = [index[tuple(p)] for p in np.round(loop, 9).tolist()]
                edges.update(zip(ids, ids[1:] + ids[:1], strict=True))
        assert all(edges[(b, a)] == n for (a, b), n in edges.items()), label


def test_synthetic_clips_match_geom_points_and_volumes(tmp_path):
    members = build_clips(tmp_path / "clips.ifc")
    model = open_model(tmp_path / "clips.ifc")
    traced, skipped = trace_model(model, elements=members)
    assert not skipped and all(e.clipped for e in traced)
    assert [e.source for e in traced] == ["extrusion"] * 7 + ["brep", "extrusion"]
    cross_check(model, traced)
    assert_same_solids(model, traced)
    l_across, l_corner, mitred, edged, bounded, missed, tube, cube, end_face = traced
    # The void's section stays a hole of the cap where it touches the outer section.
    assert [len(face.loops) for face in tube.faces].count(2) == 2
    assert len(cube.points) == 8  # 4 kept corners and 4 cut ones, its faces sharing them
    assert not any(chain[-1][1] == "IfcPlane" for chain in end_face.traces)
    # The L's bottom and the cut's cap keep the hole; 6 sides of the L, 4 of the hole.
    assert [len(face.loops) for face in l_across.faces].count(2) == 2
    assert len(l_across.faces) == 12 and len(l_across.points) == 20
    # Two tips of the L: caps of 4 and 3 corners, each cap in two pieces, 5 sides, 2 cuts.
    assert len(l_corner.points) == 14 and len(l_corner.faces) == 11
    assert len(mitred.points) == 6  # the mitre and the slope meet on the board's far face
    assert len(edged.points) == 6  # a wedge: its cut runs through two of the box's edges
    assert sum(chain[-1][1] == "IfcPlane" for chain in edged.traces) == 0  # no new points
    board = 0.038 * 0.089 * 0.42
    assert _volume_of_faces([f.loops for f in missed.faces], missed.points[0]) == pytest.approx(
        board, rel=1e-9
    )
    assert not any(chain[-1][1] == "IfcPlane" for chain in missed.traces)
    assert sum(chain[-1][1] == "IfcPlane" for chain in bounded.traces) == 4


def test_a_cut_through_a_face_of_zero_area_is_left_to_ifcopenshell_quietly():
    """A tessellation's degenerate triangle (corners on one line) has no normal to pair its
    cut by: the clip is refused with the reason, and no numpy warning reaches the user."""
    import warnings

    from fv_bim.clip import NotClippable, clip_mesh

    corners = np.array([(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    corners = np.vstack([corners, [(1.0, 0.0, 0.5)]])  # on the edge from corner 1 to corner 5
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 4, 6, 2), (2, 6, 7, 3), (1, 3, 7, 5)]
    faces = [[np.array(q)] for q in quads] + [[np.array((0, 1, 8, 5, 4))], [np.array((1, 5, 8))]]
    traces = [(("corner", i),) for i in range(len(corners))]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(NotClippable, match="zero area"):
            clip_mesh(
                corners,
                faces,
                traces,
                origin=np.array([0.0, 0.0, 0.3]),
                normal=np.array([0.0, 0.0, 1.0]),
                cut_chain=(("plane", 0),),
            )
