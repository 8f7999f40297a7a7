"""The D-READ traces: the planned cartesian points of building elements, walked explicitly.

The paper (its Figure 5) reads an element's points by following the IFC entities from the
product down to each ``IfcCartesianPoint``. This module does that for the four ways real
exports describe timber and walls, and records the chain of entities for every point so a
user can see where it came from::

    product ─ IfcProductDefinitionShape ─ IfcShapeRepresentation ('Body')
      ├─ brep:         IfcFacetedBrep(WithVoids) | IfcShell/FaceBasedSurfaceModel
      │                  ─ IfcClosedShell/IfcOpenShell ─ IfcFace ─ IfcFace(Outer)Bound ─ IfcPolyLoop
      │                  ─ IfcCartesianPoint
      ├─ extrusion:    IfcExtrudedAreaSolid (Position, ExtrudedDirection, Depth)
      │                  ─ IfcRectangleProfileDef | IfcArbitraryClosedProfileDef(WithVoids)
      │                  ─ IfcPolyline | IfcIndexedPolyCurve | IfcCompositeCurve of polylines
      │                  ─ IfcCartesianPoint | IfcCartesianPointList2D
      ├─ tessellation: IfcTriangulatedFaceSet | IfcPolygonalFaceSet (─ IfcIndexedPolygonalFace)
      │                  ─ IfcCartesianPointList3D
      └─ mapped:       IfcMappedItem ─ IfcRepresentationMap (MappingOrigin, and the item's
                         MappingTarget operator, incl. non-uniform scale) ─ IfcShapeRepresentation
                         ─ any of the above
    then the product's ObjectPlacement chain (fv_bim.model.placement_matrix).

Anything else (boolean results such as DDS-CAD's clipped studs, elements that openings cut,
advanced Breps, CSG, curved profiles) is IfcOpenShell's geometry in world coordinates, with
``source == "geom"`` and a ``reason`` saying why. A clipped element is never traced as its
uncut solid: the planned face a camera should see is the clipped face. An element whose
openings (its own or its aggregate's, which IfcOpenShell subtracts from the parts) all lie
clear of its bounding box is not cut, and keeps its trace.

Example: one 38 × 89 mm stud, 2.4 m long, extruded in a millimetre model.

    >>> import tempfile, ifcopenshell, ifcopenshell.api.root, ifcopenshell.api.unit
    >>> import ifcopenshell.api.context, ifcopenshell.api.geometry
    >>> f = ifcopenshell.file(schema="IFC4")
    >>> project = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject")
    >>> units = ifcopenshell.api.unit.assign_unit(f)          # millimetres
    >>> body = ifcopenshell.api.context.add_context(f, context_type="Model",
    ...     context_identifier="Body", target_view="MODEL_VIEW",
    ...     parent=ifcopenshell.api.context.add_context(f, context_type="Model"))
    >>> stud = ifcopenshell.api.root.create_entity(f, ifc_class="IfcMember", name="stud")
    >>> profile = f.createIfcRectangleProfileDef("AREA", None, None, 38.0, 89.0)
    >>> rep = ifcopenshell.api.geometry.add_profile_representation(
    ...     f, context=body, profile=profile, depth=2.4)
    >>> ifcopenshell.api.geometry.assign_representation(f, product=stud, representation=rep)
    >>> path = tempfile.mkdtemp() + "/stud.ifc"; f.write(path)
    >>> from fv_bim.model import open_model
    >>> model = open_model(path)
    >>> points = trace_element(model, model.by_guid(stud.GlobalId))
    >>> points.source, points.points.shape, points.points[:, 2].max().round(6)
    ('extrusion', (8, 3), 2.4)
    >>> print(" > ".join(kind for _, kind in points.traces[0]))
    IfcMember > IfcProductDefinitionShape > IfcShapeRepresentation > IfcExtrudedAreaSolid >
    IfcRectangleProfileDef
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import math
import os
from collections.abc import Iterable

import ifcopenshell
import ifcopenshell.geom
import numpy as np
import shapely

from fv_vision.errors import ElementError, ModelError
from fv_vision.geometry import signed_area
from fv_vision.transforms import apply, invert

from . import attributes
from .clip import ON_PLANE, NotClippable, clip_mesh, removed_part_vertices
from .model import MAX_COORDINATE, Model, axis_placement_matrix, parts_of, placement_matrix

__all__ = [
    "points_json",
    "points_csv",
    "SOURCES",
    "TracedFace",
    "ElementPoints",
    "trace_element",
    "trace_model",
    "body_representation",
    "geom_settings",
]

#: Where an element's points come from: one of the four traces, or IfcOpenShell's geometry.
SOURCES = ("brep", "mapped", "extrusion", "tessellation", "geom")

#: Points closer than this (metres) are one vertex.
WELD = 1e-9

#: An opening's bounding box this far (metres) from an element's cannot cut it.
TOLERANCE_CLEAR = 1e-6

Chain = tuple[tuple[int, str], ...]


@dataclasses.dataclass(frozen=True)
class TracedFace:
    """One planar face of an element.

    ``loops``: the outer bound first, then one loop per inner bound (hole); each (M, 3)
    float64, metres, project frame, not closed (the last point is not the first again).
    Traced faces keep the file's orientation (extrusions: counter-clockwise seen from
    outside); IfcOpenShell's faces are its triangles.
    """

    loops: tuple[np.ndarray, ...]


@dataclasses.dataclass(frozen=True)
class ElementPoints:
    """The planned points of one element and where each came from.

    ``points``: (K, 3) float64, metres, project frame, unique vertices (closer than
    :data:`WELD` merged). ``traces[i]`` is the chain of (step id, entity type) from the
    product down to the entity that gave ``points[i]`` (for ``geom``: down to the
    representation IfcOpenShell evaluated). ``clipped`` says the geometry had booleans
    (IfcBooleanResult, openings); ``reason`` says why the source is ``geom``, else "".
    """

    global_id: str
    ifc_class: str
    name: str | None
    source: str
    points: np.ndarray
    faces: tuple[TracedFace, ...]
    traces: tuple[Chain, ...]
    clipped: bool
    reason: str = ""


def body_representation(element) -> ifcopenshell.entity_instance | None:
    """The element's first 'Body' IfcShapeRepresentation with items, or None.

    Example:
        >>> import ifcopenshell
        >>> body_representation(ifcopenshell.file(schema="IFC4").createIfcMember()) is None
        True
    """
    shape = attributes.REPRESENTATION(element) if element.is_a("IfcProduct") else None
    if shape is None:
        return None
    for representation in attributes.REPRESENTATIONS(shape):
        if attributes.REPRESENTATION_IDENTIFIER(representation) == "Body" and attributes.ITEMS(
            representation
        ):
            return representation
    return None


def trace_element(model: Model, element) -> ElementPoints:
    """The points of one element (an entity or a GlobalId), by its trace or by geom.

    Raises :class:`ElementError` for an unknown GlobalId, an element with no Body
    representation, geometry IfcOpenShell cannot build either, and a broken element (see
    :func:`trace_model`).
    """
    traced, skipped = trace_model(model, elements=[element])
    if skipped:
        global_id, reason = skipped[0]
        raise ElementError(f"{model.path.name}: element {global_id!r} {reason}.")
    return traced[0]


def trace_model(
    model: Model,
    *,
    elements: Iterable | None = None,
    ifc_class: str | None = None,
) -> tuple[list[ElementPoints], list[tuple[str, str]]]:
    """The points of many elements: ``(traced, skipped)``, skipped = [(global_id, reason)].

    ``elements`` are entities or GlobalIds (an unknown GlobalId raises
    :class:`ElementError`); ``ifc_class`` keeps instances of that class (subtypes
    included). With neither, every IfcElement except openings (IfcFeatureElementSubtraction,
    whose volume IfcOpenShell takes out of their hosts). Elements without a body are
    skipped with the reason; the order of the file (or of ``elements``) is kept. A broken
    element is refused with :class:`ElementError` naming it: a required attribute that refers
    to an entity the file does not hold, a zero extrusion direction, points that are not
    finite (or farther than :data:`fv_bim.model.MAX_COORDINATE`) after units and placements.

    Example: the paper's 0.8 m square frame, four boards of 8 corners each.

        >>> from fv_samples import sample_path
        >>> from fv_bim.model import open_model
        >>> traced, skipped = trace_model(open_model(sample_path("square_extrusion.ifc")))
        >>> [(e.name, e.source, len(e.points)) for e in traced][:2]
        [('bottom rail', 'extrusion', 8), ('top rail', 'extrusion', 8)]
        >>> skipped[0][1]
        'has no Body representation (its geometry is in its 4 parts)'
    """
    candidates = _select(model, elements, ifc_class)
    tracer = _Tracer(model)
    results: dict[int, ElementPoints] = {}
    reasons: dict[int, str] = {}
    for_geom: dict[int, tuple[str, bool]] = {}
    for element in candidates:
        try:
            outcome = tracer.element(element)
        except _Broken as broken:
            raise _refusal(model, element, broken) from None
        if outcome.points is not None:
            results[element.id()] = outcome.points
        elif outcome.geom is not None:
            for_geom[element.id()] = (outcome.geom.reason, outcome.geom.clipped)
        else:
            reasons[element.id()] = outcome.skipped
    if for_geom:
        geometry = _geom_shapes(model, [model.file.by_id(i) for i in for_geom])
        for step_id, (reason, clipped) in for_geom.items():
            element = model.file.by_id(step_id)
            shape = geometry.get(step_id)
            if isinstance(shape, str):
                reasons[step_id] = shape
                continue
            try:
                results[step_id] = _from_geom(element, shape, reason=reason, clipped=clipped)
            except _Broken as broken:
                raise _refusal(model, element, broken) from None
    traced = [results[e.id()] for e in candidates if e.id() in results]
    skipped = [(e.GlobalId, reasons[e.id()]) for e in candidates if e.id() in reasons]
    return traced, skipped


def _select(model: Model, elements, ifc_class) -> list:
    if ifc_class is not None:
        try:
            of_class = model.file.by_type(ifc_class)
        except RuntimeError:
            raise ElementError(
                f"{model.path.name}: {ifc_class!r} is not an entity of {model.schema}."
            ) from None
    if elements is None:
        if ifc_class is not None:
            return [e for e in of_class if e.is_a("IfcProduct")]
        return [
            e
            for e in model.file.by_type("IfcElement")
            if not e.is_a("IfcFeatureElementSubtraction")
        ]
    chosen = []
    for item in elements:
        entity = model.by_guid(item) if isinstance(item, str) else item
        if not isinstance(entity, ifcopenshell.entity_instance) or not entity.is_a("IfcProduct"):
            raise ElementError(f"{model.path.name}: {item!r} is not an IFC product.")
        if ifc_class is None or entity.is_a(ifc_class):
            chosen.append(entity)
    return chosen


@dataclasses.dataclass(frozen=True)
class _Geom:
    """An element (or item) the traces do not cover: IfcOpenShell builds it."""

    reason: str
    clipped: bool = False


@dataclasses.dataclass(frozen=True)
class _Outcome:
    """What the tracer made of one element: its points, a job for IfcOpenShell, or why it
    has neither (``skipped``); exactly one is set."""

    points: ElementPoints | None = None
    geom: _Geom | None = None
    skipped: str = ""


@dataclasses.dataclass(frozen=True)
class _Cut:
    """Why IfcOpenShell may change an element's solid; ``adds`` for projections, which no
    bounding-box test can rule out (openings only take away)."""

    reason: str
    adds: bool = False


class _NotTraceable(Exception):
    def __init__(self, reason: str, clipped: bool = False):
        super().__init__(reason)
        self.geom = _Geom(reason, clipped)


class _Broken(Exception):
    """The file is broken where an element's geometry is read; the message completes
    "element 'GUID' (IfcClass 'name') ...". Never cached as geom: IfcOpenShell would read
    the same broken entities."""


def _refusal(model: Model, element, broken: _Broken) -> ElementError:
    name = f" {element.Name!r}" if element.Name else ""
    return ElementError(
        f"{model.path.name}: element {element.GlobalId!r} ({element.is_a()}{name}) {broken}."
    )


@dataclasses.dataclass
class _Mesh:
    """Item geometry before placement: points (K, 3) metres, faces as index loops."""

    kind: str
    points: np.ndarray
    faces: list[list[np.ndarray]]
    traces: list[Chain]
    layout: tuple | None = None  # _layout(faces), when it is shared (prisms)
    clipped: bool = False  # cut by half-spaces (fv_bim.clip)

    def moved(self, matrix: np.ndarray) -> _Mesh:
        points = apply(matrix, self.points)
        return _Mesh(self.kind, points, self.faces, self.traces, self.layout, self.clipped)


def _step(entity) -> tuple[int, str]:
    return (entity.id(), entity.is_a())


def _merge(meshes: list[_Mesh], kind: str) -> _Mesh:
    if len(meshes) == 1:
        only = meshes[0]
        return _Mesh(kind, only.points, only.faces, only.traces, only.layout, only.clipped)
    faces, traces, offset = [], [], 0
    for mesh in meshes:
        faces.extend([[loop + offset for loop in face] for face in mesh.faces])
        traces.extend(mesh.traces)
        offset += len(mesh.points)
    clipped = any(m.clipped for m in meshes)
    return _Mesh(kind, np.concatenate([m.points for m in meshes]), faces, traces, None, clipped)


class _Tracer:
    """Walks elements of one model; caches item geometry that repeats (maps, shared solids)."""

    def __init__(self, model: Model):
        self.model = model
        self.scale = model.unit_scale
        self.items: dict[int, _Mesh | _Geom] = {}
        self.maps: dict[int, _Mesh | _Geom] = {}
        self.openings: dict[int, list[int]] | None = None
        self.projected: set[int] = set()
        self.parents: dict[int, int] = {}
        self.boxes: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}
        self.shared: dict[int, object] = {}  # profiles and placements solids share (_extrusion)

    def element(self, element) -> _Outcome:
        if self.model.repairs:
            _check_complete(self.model, element)
        body = body_representation(element)
        if body is None:
            return _Outcome(skipped=_no_body_reason(element))
        mesh = self.representation(body)
        cut = self.cut_reason(element)
        if cut is None and isinstance(mesh, _Geom):
            return _Outcome(geom=mesh)
        try:
            matrix = placement_matrix(self.model, element)
        except ElementError as error:
            return _Outcome(skipped=f"cannot be placed ({str(error).rstrip('.')})")
        if isinstance(mesh, _Mesh):
            moved = mesh.moved(matrix)
            _check_finite(moved.points)
            cut = cut and self.still_cut(element, moved.points, cut)
        if cut is not None:
            reason = cut.reason
            if any(_non_uniform(item) for item in body.Items):
                reason += (
                    "; beware: IfcOpenShell 0.9 distorts non-uniformly scaled mapped items when "
                    "it subtracts openings"
                )
            return _Outcome(geom=_Geom(reason, True))
        prefix = (_step(element), _step(attributes.REPRESENTATION(element)), _step(body))
        return _Outcome(points=_finish(element, moved, prefix))

    def cut_reason(self, element) -> _Cut | None:
        """Why IfcOpenShell may cut this element: its openings or those of an aggregate above.

        IfcOpenShell subtracts the openings of a wall from the parts it aggregates (the studs
        of an IfcWallElementedCase, a covering of a wall), so the parts may be cut too.
        """
        if self.openings is None:
            self.openings, self.projected, self.parents = _voids_and_parents(self.model)
        if element.id() in self.projected:
            return _Cut(
                "it has projections (IfcRelProjectsElement); IfcOpenShell adds them", adds=True
            )
        key = element.id()
        while key is not None:
            if key in self.openings:
                if key == element.id():
                    return _Cut("it has openings (IfcRelVoidsElement); IfcOpenShell subtracts them")
                parent = self.model.file.by_id(key)
                return _Cut(
                    f"its aggregate #{key} {parent.is_a()} has openings, which IfcOpenShell "
                    "subtracts from its parts"
                )
            key = self.parents.get(key)
        return None

    def still_cut(self, element, points: np.ndarray, cut: _Cut) -> _Cut | None:
        """``cut``, unless every opening that could cut the element is clear of it.

        An opening whose bounding box is apart from the element's (by more than the
        tolerance) cannot change it, so the trace is exact; anything else stays geom.
        """
        if cut.adds:
            return cut
        low, high = points.min(axis=0) - TOLERANCE_CLEAR, points.max(axis=0) + TOLERANCE_CLEAR
        key = element.id()
        while key is not None:
            for opening_id in self.openings.get(key, ()):
                box = self.opening_box(opening_id)
                if box is None or (np.all(box[0] < high) and np.all(box[1] > low)):
                    return cut
            key = self.parents.get(key)
        return None

    def opening_box(self, opening_id: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The world bounding box of an opening, metres, or None if it cannot be traced."""
        if opening_id not in self.boxes:
            opening = self.model.file.by_id(opening_id)
            body = body_representation(opening)
            mesh = self.representation(body) if body is not None else None
            box = None
            if isinstance(mesh, _Mesh):
                try:
                    world = mesh.moved(placement_matrix(self.model, opening)).points
                    box = (world.min(axis=0), world.max(axis=0))
                except ElementError:
                    box = None
            self.boxes[opening_id] = box
        return self.boxes[opening_id]

    def representation(self, representation) -> _Mesh | _Geom:
        meshes = [self.item(item) for item in representation.Items]
        for mesh in meshes:
            if isinstance(mesh, _Geom):
                return mesh
        kinds = {mesh.kind for mesh in meshes}
        if len(kinds) > 1:
            return _Geom(f"its Body mixes {' and '.join(sorted(kinds))} items")
        return _merge(meshes, kinds.pop())

    def item(self, item) -> _Mesh | _Geom:
        key = item.id()
        cached = self.items.get(key)
        if cached is None:
            try:
                cached = self._item(item)
            except _NotTraceable as why:
                cached = why.geom
            except ElementError as error:  # a degenerate placement inside the item
                cached = _Geom(f"its Body has a placement the traces cannot read ({error})")
            self.items[key] = cached
        return cached

    def _item(self, item) -> _Mesh:
        kind = item.is_a()
        if kind == "IfcMappedItem":
            return self.mapped(item)
        if kind in ("IfcBooleanClippingResult", "IfcBooleanResult"):
            return self.clipping(item)
        if kind == "IfcExtrudedAreaSolid":
            return _extrusion(item, self.scale, self.shared)
        trace = _ITEM_TRACES.get(kind)
        if trace is None:
            raise _NotTraceable(f"its Body is an {kind}", item.is_a("IfcBooleanResult"))
        return trace(item, self.scale)

    def mapped(self, item) -> _Mesh:
        source = item.MappingSource
        mesh = self.maps.get(source.id())
        if mesh is None:
            mesh = self.representation(source.MappedRepresentation)
            self.maps[source.id()] = mesh
        if isinstance(mesh, _Geom):
            raise _NotTraceable(f"{mesh.reason} (mapped by #{item.id()})", mesh.clipped)
        origin = axis_placement_matrix(source.MappingOrigin, self.scale)
        target = _operator_matrix(item.MappingTarget, self.scale)
        prefix = (_step(item), _step(source), _step(source.MappedRepresentation))
        moved = mesh.moved(target @ origin)
        traces = [prefix + t for t in moved.traces]
        return _Mesh("mapped", moved.points, moved.faces, traces, None, mesh.clipped)

    def clipping(self, item) -> _Mesh:
        """A traced solid minus a half-space (DIFFERENCE): the solid clipped by its plane.

        The FirstOperand is any item the tracer reads, nested clips included. A polygonal
        bounded half-space is a plain one where the part of the solid on its side projects
        wholly inside its boundary, and takes nothing where it projects wholly outside.
        Kept points keep their chains below the clip; a cut point's chain is the clip, the
        half-space and its IfcPlane (:mod:`fv_bim.clip`).
        """
        kind, second = item.is_a(), item.SecondOperand
        if item.Operator != "DIFFERENCE":
            raise _NotTraceable(f"its Body is an {kind} ({item.Operator})", True)
        first = self.item(item.FirstOperand)
        if isinstance(first, _Geom):
            raise _NotTraceable(f"{first.reason} (cut by #{item.id()} {kind})", True)
        origin, normal = _half_space(item, second, self.scale)
        head = (_step(item),)
        beyond = (first.points - origin) @ normal > ON_PLANE
        if not beyond.any() or (
            second.is_a("IfcPolygonalBoundedHalfSpace")
            and not _bounded_takes(first, second, origin, normal, self.scale)
        ):  # the clip takes nothing
            traces = [head + t for t in first.traces]
            return _Mesh(first.kind, first.points, first.faces, traces, first.layout, True)
        points, faces, chains = _shared_corners(first)
        try:
            cut = clip_mesh(
                points,
                faces,
                chains,
                origin=origin,
                normal=normal,
                cut_chain=(_step(second), _step(second.BaseSurface)),
            )
        except NotClippable as why:
            raise _NotTraceable(f"its {kind} #{item.id()} cannot be traced: {why}", True) from None
        layout = first.layout if cut.points is first.points else None
        traces = [head + t for t in cut.traces]
        return _Mesh(first.kind, cut.points, cut.faces, traces, layout, True)


def _shared_corners(mesh: _Mesh) -> tuple[np.ndarray, list[list[np.ndarray]], list[Chain]]:
    """The mesh with its coincident points made one (within :data:`WELD`), so that faces that
    meet share their corners, as a clip needs: a Brep may give each face its own
    IfcCartesianPoints. A welded point keeps the chain of its first occurrence."""
    number: dict[tuple, int] = {}  # weld key -> its point's new index
    keys = map(tuple, np.round(mesh.points / WELD).astype(np.int64).tolist())
    renumber = np.array([number.setdefault(key, len(number)) for key in keys], dtype=np.intp)
    if len(number) == len(renumber):
        return mesh.points, mesh.faces, mesh.traces
    first = np.unique(renumber, return_index=True)[1]  # new index n -> first point welded to n
    faces = [[renumber[loop] for loop in face] for face in mesh.faces]
    return mesh.points[first], faces, [mesh.traces[i] for i in first]


def _half_space(clip, solid, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The plane of a half-space as (origin (3,), unit normal (3,)), metres, in the clip's
    frame; the normal points to the side the half-space's material is on, which a DIFFERENCE
    takes away. IFC: AgreementFlag .T. means the plane's normal points away from the material.
    """
    if solid.is_a() not in ("IfcHalfSpaceSolid", "IfcPolygonalBoundedHalfSpace"):
        raise _NotTraceable(f"its {clip.is_a()} #{clip.id()} cuts with an {solid.is_a()}", True)
    surface = solid.BaseSurface
    if not surface.is_a("IfcPlane"):
        raise _NotTraceable(
            f"its {clip.is_a()} #{clip.id()} cuts with a half-space on an {surface.is_a()}", True
        )
    matrix = axis_placement_matrix(surface.Position, scale)
    normal = matrix[:3, 2]
    return matrix[:3, 3], (-normal if solid.AgreementFlag else normal)


def _bounded_takes(mesh: _Mesh, solid, origin, normal, scale: float) -> bool:
    """Whether an IfcPolygonalBoundedHalfSpace takes what its plain half-space would (True)
    or nothing (False), from the part of ``mesh`` on its side projected along its Position's
    z axis onto its PolygonalBoundary (the convex hull of that part inside the boundary, or
    clear of it); anything in between is not traced."""
    try:
        boundary, _ = _curve_points(solid.PolygonalBoundary, scale)
    except _NotTraceable as why:
        raise _NotTraceable(
            f"its IfcPolygonalBoundedHalfSpace #{solid.id()} has a PolygonalBoundary the "
            f"traces do not read ({str(why).removeprefix('its ')})",
            True,
        ) from None
    removed = removed_part_vertices(mesh.points, mesh.faces, origin=origin, normal=normal)
    local = apply(invert(axis_placement_matrix(solid.Position, scale)), removed)[:, :2]
    hull = shapely.MultiPoint(local).convex_hull
    polygon = shapely.Polygon(boundary)
    if polygon.buffer(ON_PLANE).contains(hull):
        return True
    if not polygon.buffer(-ON_PLANE).intersects(hull):
        return False
    raise _NotTraceable(
        f"its IfcPolygonalBoundedHalfSpace #{solid.id()} cuts across the solid (the solid "
        "reaches both inside and outside its PolygonalBoundary)",
        True,
    )


def _no_body_reason(element) -> str:
    parts = parts_of(element)
    if parts:
        return f"has no Body representation (its geometry is in its {len(parts)} parts)"
    return "has no Body representation"


def _voids_and_parents(model: Model) -> tuple[dict[int, list[int]], set[int], dict[int, int]]:
    """Each voided element's openings, the elements with projections, each part's aggregate.

    In a file IfcOpenShell repaired on reading, a relation that lost a required end is
    refused with :class:`ModelError`.
    """
    ifc = model.file
    if model.repairs:
        kinds = ("IfcRelVoidsElement", "IfcRelProjectsElement", "IfcRelAggregates")
        for rel in (rel for kind in kinds for rel in ifc.by_type(kind)):
            missing = _missing_attribute(model, rel)
            if missing:
                raise ModelError(
                    f"{model.path.name}: #{rel.id()} {rel.is_a()} has no {missing}, which IFC "
                    f"requires (IfcOpenShell dropped what it referred to on reading: "
                    f"{model.repairs})."
                )
    openings: dict[int, list[int]] = {}
    for rel in ifc.by_type("IfcRelVoidsElement"):
        openings.setdefault(rel.RelatingBuildingElement.id(), []).append(
            rel.RelatedOpeningElement.id()
        )
    projected = {rel.RelatingElement.id() for rel in ifc.by_type("IfcRelProjectsElement")}
    parents = {}
    for rel in ifc.by_type("IfcRelAggregates"):
        if rel.RelatingObject.is_a("IfcElement"):
            for part in rel.RelatedObjects:
                parents[part.id()] = rel.RelatingObject.id()
    return openings, projected, parents


def _check_complete(model: Model, element) -> None:
    """Refuse an element whose entities lack a required attribute (:class:`_Broken`).

    Only for files IfcOpenShell repaired on reading (``model.repairs``): a reference to an
    entity it dropped reads as None, which the traces would follow into an AttributeError.
    """
    for entity in model.file.traverse(element):
        missing = _missing_attribute(model, entity)
        if missing:
            raise _Broken(
                f"has #{entity.id()} {entity.is_a()} without its required {missing} "
                f"(the file's reference is to an entity IfcOpenShell dropped on reading: "
                f"{model.repairs})"
            )


def _missing_attribute(model: Model, entity) -> str | None:
    """The first required (not optional, not derived) attribute of ``entity`` that is unset."""
    schema = ifcopenshell.ifcopenshell_wrapper.schema_by_name(model.file.schema_identifier)
    declaration = schema.declaration_by_name(entity.is_a())
    derived = declaration.derived()
    for index, attribute in enumerate(declaration.all_attributes()):
        if not (attribute.optional() or derived[index]) and entity[index] is None:
            return attribute.name()
    return None


def _check_finite(points: np.ndarray) -> None:
    """Refuse points not finite or beyond :data:`fv_bim.model.MAX_COORDINATE` (:class:`_Broken`)."""
    if len(points) and not np.abs(points).max() <= MAX_COORDINATE:  # NaN compares False
        raise _Broken(
            "has points that are not finite or farther than "
            f"{MAX_COORDINATE:.0e} m from the project origin after its units and placements; "
            "expected coordinates of a building"
        )


def _non_uniform(item) -> bool:
    if not item.is_a("IfcMappedItem"):
        return False
    target = item.MappingTarget
    if target.is_a("IfcCartesianTransformationOperator3DnonUniform"):
        scales = {target.Scale, target.Scale2, target.Scale3} - {None}
        if len(scales) > 1:
            return True
    return any(_non_uniform(inner) for inner in item.MappingSource.MappedRepresentation.Items)


def _finish(element, mesh: _Mesh, prefix: Chain) -> ElementPoints:
    """Weld duplicate points, build faces in the project frame, prefix the chains."""
    unique, first = _weld(mesh.points)
    flat, bounds = mesh.layout or _layout(mesh.faces)
    corners = mesh.points[flat]
    faces = [TracedFace(loops=tuple([corners[a:b] for a, b in face])) for face in bounds]
    # map() rather than a generator: these run by the hundred thousand on a large model.
    traces = tuple(map(prefix.__add__, map(mesh.traces.__getitem__, first.tolist())))
    return ElementPoints(
        global_id=attributes.GLOBAL_ID(element),
        ifc_class=element.is_a(),
        name=attributes.NAME(element),
        source=mesh.kind,
        points=unique,
        faces=tuple(faces),
        traces=traces,
        clipped=mesh.clipped,
    )


def _layout(faces: list[list[np.ndarray]]) -> tuple[np.ndarray, list[list[tuple[int, int]]]]:
    """All loop indices in one array and each face's loops as (start, end) into it."""
    loops = [loop for face in faces for loop in face]
    ends = np.cumsum([len(loop) for loop in loops]).tolist()
    starts = [0, *ends[:-1]]
    bounds, at = [], 0
    for face in faces:
        bounds.append(
            list(zip(starts[at : at + len(face)], ends[at : at + len(face)], strict=True))
        )
        at += len(face)
    return np.concatenate(loops), bounds


def _weld(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique points (first occurrence order) and the index of each one's first occurrence."""
    if len(points) == 0:
        return points.reshape(0, 3), np.zeros(0, dtype=int)
    keys = np.round(points / WELD).astype(np.int64)
    count = len(points)
    if count <= 256:  # a dict beats np.unique's set-up on the usual few dozen points
        # Filled from the last point back, so each key keeps its first index.
        seen = dict(zip(map(tuple, reversed(keys.tolist())), range(count - 1, -1, -1), strict=True))
        if len(seen) == count:
            return points, np.arange(count)
        first = np.array(sorted(seen.values()), dtype=np.intp)
    else:
        keys = np.ascontiguousarray(keys)
        _, first = np.unique(keys.view(np.dtype((np.void, 24))).ravel(), return_index=True)
        first = np.sort(first)
    return points[first], first


# --- the extrusion trace ---------------------------------------------------------------


def _extrusion(solid, scale: float, shared: dict) -> _Mesh:
    """``shared``: profile loops and Position matrices by step id, for profiles and
    placements that many solids of a file use (the tracer's, per model)."""
    area, placed = attributes.SWEPT_AREA(solid), attributes.POSITION(solid)
    loops_and_chains = shared.get(area.id())
    if loops_and_chains is None:
        loops_and_chains = shared[area.id()] = _profile_loops(area, scale)
    loops, chains = loops_and_chains
    position = None
    if placed is not None:
        position = shared.get(placed.id())
        if position is None:
            position = shared[placed.id()] = axis_placement_matrix(placed, scale)
    dx, dy, dz = (*attributes.DIRECTION_RATIOS(attributes.EXTRUDED_DIRECTION(solid)), 0.0, 0.0)[:3]
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not norm > 0.0:
        raise _Broken(
            f"has #{solid.id()} IfcExtrudedAreaSolid with ExtrudedDirection "
            f"#{solid.ExtrudedDirection.id()} of zero length; expected a direction to extrude along"
        )
    length = attributes.DEPTH(solid) * scale / norm
    if dz < 0:  # keep loops counter-clockwise seen from outside
        loops = [loop[::-1] for loop in loops]
        chains = [chain[::-1] for chain in chains]
    flat = np.concatenate(loops) if len(loops) > 1 else loops[0]
    count = len(flat)
    local = np.zeros((2 * count, 3))
    local[:count, :2] = flat
    local[count:] = local[:count] + np.array((dx * length, dy * length, dz * length))
    points = local if position is None else apply(position, local)
    head = (_step(solid),)
    traces = [head + chain for loop_chains in chains for chain in loop_chains]
    faces, layout = _prism_faces(tuple(len(loop) for loop in loops))
    return _Mesh("extrusion", points, faces, traces + traces, layout)


@functools.lru_cache(maxsize=256)
def _prism_faces(lengths: tuple[int, ...]) -> tuple[list[list[np.ndarray]], tuple]:
    """Index loops of a prism over profile loops of these lengths (bottom, top, then sides),
    and their layout.

    Cached: every rectangle extrusion has the same faces. Callers never modify them.
    """
    count = sum(lengths)
    starts = np.cumsum((0, *lengths))
    rings = [np.arange(starts[i], starts[i + 1]) for i in range(len(lengths))]
    faces = [[ring[::-1] for ring in rings], [ring + count for ring in rings]]
    for ring in rings:
        following = np.roll(ring, -1)
        faces.extend(
            [[np.array([a, b, b + count, a + count])] for a, b in zip(ring, following, strict=True)]
        )
    for face in faces:
        for loop in face:
            loop.flags.writeable = False
    return faces, _layout(faces)


def _profile_loops(profile, scale: float) -> tuple[list[np.ndarray], list[list[Chain]]]:
    """Profile loops as (M, 2) metres, outer counter-clockwise, holes clockwise."""
    head = (_step(profile),)
    if profile.is_a() == "IfcRectangleProfileDef":
        half_x, half_y = profile.XDim * scale / 2, profile.YDim * scale / 2
        corners = np.array(
            ((-half_x, -half_y), (half_x, -half_y), (half_x, half_y), (-half_x, half_y))
        )
        if profile.Position is not None:
            where = axis_placement_matrix(profile.Position, scale)
            corners = corners @ where[:2, :2].T + where[:2, 3]
        return [corners], [[head] * 4]
    if profile.is_a() not in ("IfcArbitraryClosedProfileDef", "IfcArbitraryProfileDefWithVoids"):
        raise _NotTraceable(f"its profile is an {profile.is_a()}")
    curves = [profile.OuterCurve, *getattr(profile, "InnerCurves", ())]
    loops, chains = [], []
    for index, curve in enumerate(curves):
        loop, loop_chains = _curve_points(curve, scale)
        clockwise = signed_area(loop) < 0
        if clockwise != (index > 0):
            loop, loop_chains = loop[::-1], loop_chains[::-1]
        loops.append(loop)
        chains.append([head + chain for chain in loop_chains])
    return loops, chains


def _curve_points(curve, scale: float) -> tuple[np.ndarray, list[Chain]]:
    """A closed 2D polyline-like curve as (M, 2) metres without the closing point."""
    head = (_step(curve),)
    if curve.is_a("IfcPolyline"):
        points = [p.Coordinates[:2] for p in curve.Points]
        chains = [head + (_step(p),) for p in curve.Points]
    elif curve.is_a("IfcIndexedPolyCurve"):
        coords = curve.Points.CoordList
        order = _indexed_order(curve)
        points = [coords[i][:2] for i in order]
        chains = [head + (_step(curve.Points),)] * len(order)
    elif curve.is_a("IfcCompositeCurve"):
        points, chains = _composite_points(curve)
    else:
        raise _NotTraceable(f"its profile curve is an {curve.is_a()}")
    array = np.asarray(points, dtype=float) * scale
    if len(array) > 1 and np.allclose(array[0], array[-1], rtol=0, atol=WELD):
        array, chains = array[:-1], chains[:-1]
    if len(array) < 3:
        raise _NotTraceable(f"its profile curve #{curve.id()} has fewer than 3 points")
    return array, chains


def _indexed_order(curve) -> list[int]:
    if not curve.Segments:
        return list(range(len(curve.Points.CoordList)))
    order: list[int] = []
    for segment in curve.Segments:
        if segment.is_a() != "IfcLineIndex":
            raise _NotTraceable(f"its profile curve #{curve.id()} has arcs ({segment.is_a()})")
        indices = [i - 1 for i in segment.wrappedValue]
        order.extend(indices[1:] if order and order[-1] == indices[0] else indices)
    return order


def _composite_points(curve) -> tuple[list, list[Chain]]:
    head = (_step(curve),)
    points, chains = [], []
    for segment in curve.Segments:
        parent = segment.ParentCurve
        if not parent.is_a("IfcPolyline"):
            raise _NotTraceable(f"its profile curve #{curve.id()} has an {parent.is_a()} segment")
        run = list(parent.Points) if segment.SameSense else list(parent.Points)[::-1]
        if points and np.allclose(points[-1], run[0].Coordinates[:2], rtol=0, atol=0):
            run = run[1:]
        points.extend(p.Coordinates[:2] for p in run)
        chains.extend(head + (_step(segment), _step(parent), _step(p)) for p in run)
    return points, chains


# --- the Brep trace --------------------------------------------------------------------


def _brep(item, scale: float) -> _Mesh:
    if item.is_a("IfcFacetedBrep"):
        shells = [item.Outer, *getattr(item, "Voids", ())]
    elif item.is_a("IfcShellBasedSurfaceModel"):
        shells = list(item.SbsmBoundary)
    else:
        shells = list(item.FbsmFaces)
    head = (_step(item),)
    index: dict[int, int] = {}
    coordinates: list = []
    traces: list[Chain] = []
    faces: list[list[np.ndarray]] = []
    for shell in shells:
        shell_step = _step(shell)
        for face in shell.CfsFaces:
            loops = []
            for bound in _bounds_outer_first(face):
                loop = bound.Bound
                if not loop.is_a("IfcPolyLoop"):
                    raise _NotTraceable(f"its face #{face.id()} is bounded by an {loop.is_a()}")
                above = head + (shell_step, _step(face), _step(bound), _step(loop))
                ring = []
                for point in loop.Polygon:
                    position = index.get(point.id())
                    if position is None:
                        position = index[point.id()] = len(coordinates)
                        coordinates.append(point.Coordinates)
                        traces.append(above + (_step(point),))
                    ring.append(position)
                if len(ring) > 1 and ring[0] == ring[-1]:
                    ring.pop()
                loops.append(np.array(ring if bound.Orientation else ring[::-1], dtype=int))
            faces.append(loops)
    if not coordinates:
        raise _NotTraceable(f"its {item.is_a()} #{item.id()} has no faces")
    return _Mesh("brep", np.asarray(coordinates, dtype=float) * scale, faces, traces)


def _bounds_outer_first(face) -> list:
    bounds = list(face.Bounds)
    outer = [b for b in bounds if b.is_a("IfcFaceOuterBound")]
    if not outer:
        return bounds
    return outer[:1] + [b for b in bounds if b is not outer[0] and b.id() != outer[0].id()]


# --- the tessellation trace ------------------------------------------------------------


def _tessellation(item, scale: float) -> _Mesh:
    coords = np.asarray(item.Coordinates.CoordList, dtype=float) * scale
    pn_index = getattr(item, "PnIndex", None)
    lookup = np.asarray(pn_index, dtype=int) - 1 if pn_index else None
    head = (_step(item),)
    point_list = (_step(item.Coordinates),)
    raw_faces: list[list[np.ndarray]] = []
    face_steps: list[Chain] = []
    if item.is_a("IfcTriangulatedFaceSet"):
        triangles = np.asarray(item.CoordIndex, dtype=int) - 1
        raw_faces = [[t] for t in triangles]
        face_steps = [()] * len(triangles)
    else:
        for face in item.Faces:
            loops = [np.asarray(face.CoordIndex, dtype=int) - 1]
            loops += [
                np.asarray(inner, dtype=int) - 1 for inner in getattr(face, "InnerCoordIndices", ())
            ]
            raw_faces.append(loops)
            face_steps.append((_step(face),))
    if lookup is not None:
        raw_faces = [[lookup[loop] for loop in face] for face in raw_faces]
    used, first_face = [], {}
    for face_number, face in enumerate(raw_faces):
        for loop in face:
            for i in loop.tolist():
                if i not in first_face:
                    first_face[i] = face_number
                    used.append(i)
    if not used:
        raise _NotTraceable(f"its {item.is_a()} #{item.id()} has no faces")
    renumber = np.full(len(coords), -1, dtype=int)
    renumber[used] = np.arange(len(used))
    faces = [[renumber[loop] for loop in face] for face in raw_faces]
    traces = [head + face_steps[first_face[i]] + point_list for i in used]
    return _Mesh("tessellation", coords[used], faces, traces)


#: The item traces by exact entity type (mapped items, clips and extrusions, which share
#: the tracer's caches, are walked by the tracer itself).
_ITEM_TRACES = {
    "IfcFacetedBrep": _brep,
    "IfcFacetedBrepWithVoids": _brep,
    "IfcShellBasedSurfaceModel": _brep,
    "IfcFaceBasedSurfaceModel": _brep,
    "IfcTriangulatedFaceSet": _tessellation,
    "IfcTriangulatedIrregularNetwork": _tessellation,
    "IfcPolygonalFaceSet": _tessellation,
}


# --- mapped items ----------------------------------------------------------------------


def _operator_matrix(operator, scale: float) -> np.ndarray:
    """An IfcCartesianTransformationOperator3D(nonUniform) as a (4, 4) matrix, metres."""
    if not operator.is_a("IfcCartesianTransformationOperator3D"):
        raise _NotTraceable(f"its mapping target is an {operator.is_a()}")

    def ratios(direction, default):
        if direction is None:
            return np.array(default, dtype=float)
        return np.asarray(direction.DirectionRatios, dtype=float)

    z = _unit(ratios(operator.Axis3, (0, 0, 1)), operator)
    if operator.Axis1 is None and abs(z[0]) > 1 - 1e-12:
        x = np.array([0.0, 1.0, 0.0])  # IFC's FirstProjAxis when z is the default x
    else:
        x = ratios(operator.Axis1, (1, 0, 0))
    x = _unit(x - np.dot(x, z) * z, operator)
    # IFC's SecondProjAxis: projected, not crossed, so the operator may mirror; where the
    # default (0, 1, 0) projects to nothing, z × x (as IfcOpenShell does).
    y = ratios(operator.Axis2, (0, 1, 0))
    y = y - np.dot(y, z) * z - np.dot(y, x) * x
    if operator.Axis2 is None and np.linalg.norm(y) < 1e-12:
        y = np.cross(z, x)
    y = _unit(y, operator)
    s1 = operator.Scale if operator.Scale is not None else 1.0
    s2, s3 = s1, s1
    if operator.is_a("IfcCartesianTransformationOperator3DnonUniform"):
        s2 = operator.Scale2 if operator.Scale2 is not None else s1
        s3 = operator.Scale3 if operator.Scale3 is not None else s1
    matrix = np.eye(4)
    matrix[:3, :3] = np.column_stack([x * s1, y * s2, z * s3])
    matrix[:3, 3] = np.asarray(operator.LocalOrigin.Coordinates, dtype=float) * scale
    return matrix


def _unit(vector: np.ndarray, entity) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    if norm < 1e-12:
        raise _NotTraceable(f"its {entity.is_a()} #{entity.id()} has degenerate axes")
    return vector / norm


# --- IfcOpenShell's geometry -----------------------------------------------------------


def geom_settings() -> ifcopenshell.geom.settings:
    """IfcOpenShell settings for vertices in world coordinates, metres (the project frame)."""
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    return settings


def _geom_shapes(model: Model, elements: list) -> dict[int, tuple[np.ndarray, np.ndarray] | str]:
    """World-coordinate vertices (K, 3) metres and triangles (T, 3) per element step id.

    An element IfcOpenShell cannot build maps to the reason (a string).
    """
    shapes: dict[int, tuple[np.ndarray, np.ndarray] | str] = {}
    threads = max(1, min(len(elements), os.cpu_count() or 1))
    iterator = ifcopenshell.geom.iterator(geom_settings(), model.file, threads, include=elements)
    if iterator.initialize():
        while True:
            shape = iterator.get()
            verts = np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)
            triangles = np.asarray(shape.geometry.faces, dtype=int).reshape(-1, 3)
            shapes[shape.id] = (verts, triangles)
            if not iterator.next():
                break
    for element in elements:
        built = shapes.get(element.id())
        if built is None or len(built[1]) == 0:
            kinds = sorted({item.is_a() for item in body_representation(element).Items})
            shapes[element.id()] = (
                f"has a Body ({', '.join(kinds)}) from which IfcOpenShell builds no surface"
            )
    return shapes


def _from_geom(element, shape, *, reason: str, clipped: bool) -> ElementPoints:
    verts, triangles = shape
    _check_finite(verts)
    body = body_representation(element)
    chain = (_step(element), _step(element.Representation), _step(body))
    if len(body.Items) == 1:
        chain += (_step(body.Items[0]),)
    unique, _ = _weld(verts)
    return ElementPoints(
        global_id=element.GlobalId,
        ifc_class=element.is_a(),
        name=element.Name,
        source="geom",
        points=unique,
        faces=tuple(TracedFace(loops=(verts[t],)) for t in triangles),
        traces=(chain,) * len(unique),
        clipped=clipped,
        reason=reason,
    )


# --- outputs ---------------------------------------------------------------------------


def points_json(model: Model, traced: list[ElementPoints], skipped: list[tuple[str, str]]) -> dict:
    """The Points JSON of DESIGN.md: metres, project frame. ``points`` are (K, 3) arrays
    (:func:`fv_vision.output.write_json_arrays` writes them without copying to lists)."""
    return {
        "file": str(model.path),
        "schema": model.schema,
        "unit_scale": model.unit_scale,
        "elements": [
            {
                "global_id": e.global_id,
                "ifc_class": e.ifc_class,
                "name": e.name,
                "source": e.source,
                "points": e.points,
            }
            for e in traced
        ],
        "skipped": [{"global_id": g, "reason": r} for g, r in skipped],
    }


def points_csv(traced: list[ElementPoints]) -> str:
    """One row per point: global_id, ifc_class, name, source, x, y, z (metres, project frame)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["global_id", "ifc_class", "name", "source", "x", "y", "z"])
    for e in traced:
        for x, y, z in e.points.tolist():
            writer.writerow(
                [e.global_id, e.ifc_class, e.name or "", e.source, repr(x), repr(y), repr(z)]
            )
    return buffer.getvalue()
