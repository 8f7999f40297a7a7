"""Planned faces: what a camera facing one side of a frame should see.

A frame (an ``IfcElementAssembly``, an ``IfcWallElementedCase``, or one member) is a set of
boards; each traced board (:mod:`fv_bim.dread`) has planar faces. :func:`planar_faces`
gathers the faces of the boards the element aggregates or nests (:func:`frame_members`),
and groups them by plane; :func:`face_polygon` unites one group's faces (shapely) into
the polygon with holes that a depth camera outlines on that side (``fv_vision.outline``):
an outer loop and one hole per opening between the boards. :func:`frame_face` picks the
side a camera sees.

Orientation: a face's normal points away from the centre of its member's points (boards are
convex), whatever loop order the file or the trace gave, so the two sides of a frame are two
plane groups with opposite normals.

Tolerances: two faces share a plane when their outward normals differ by at most
``angle_tol`` (default 1e-6 rad) and one's centre is at most ``offset_tol`` (1e-6 m) from the
other's plane (measured locally: far from the project origin, comparing ``d`` values would
multiply the normals' rounding by the distance). A face
whose vertices stray more than ``offset_tol`` from its own plane is not planar and is left
out. Faces closer than 2e-7 m in the plane are joined (seams, T-joints that miss by
rounding), points within 1e-7 m of the line through their neighbours are merged, and
holes smaller than 1e-8 m² (slivers) are dropped.

Example: two boards side by side make one face without a seam.

    >>> import numpy as np
    >>> board = lambda x0: np.array([[x0, 0, 0], [x0 + 1, 0, 0], [x0 + 1, 0, 1], [x0, 0, 1]])
    >>> groups = group_faces([("a", (board(0.0),)), ("b", (board(1.0),))])
    >>> [len(g.faces) for g in groups], groups[0].normal.round(6).tolist()
    ([2], [0.0, -1.0, 0.0])
    >>> poly = face_polygon(groups[0])
    >>> len(poly.outer), len(poly.holes), round(poly.area, 9)
    (4, 0, 2.0)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.geometry import newell_normal, plane_axes

from .dread import body_representation, trace_model
from .model import parts_of

__all__ = [
    "PlanarFace",
    "PlaneGroup",
    "FacePolygon",
    "planar_faces",
    "group_faces",
    "face_polygon",
    "frame_face",
    "choose_side",
    "visible_side",
    "visible_face",
    "member_face",
    "faces_by_member",
    "frame_members",
    "ANGLE_TOL",
    "OFFSET_TOL",
    "JOIN",
    "unite",
]

#: Largest angle (radians) between the normals of two faces in one plane group.
ANGLE_TOL = 1e-6
#: Largest distance (metres) of a face's centre from its group's plane, taken near the faces.
OFFSET_TOL = 1e-6
#: Faces closer than twice this (metres) in the plane are joined into one polygon.
JOIN = 1e-7
#: Holes of less area (square metres) are rounding slivers, not openings.
MIN_HOLE_AREA = 1e-8


@dataclass(frozen=True, eq=False)
class PlanarFace:
    """One planar face of one member.

    ``normal``: (3,) float64 unit outward normal, project frame; ``d``: metres, the plane is
    ``normal · p + d = 0``; ``member``: the member's GlobalId; ``loops``: as
    :class:`fv_bim.dread.TracedFace` (outer bound first, then inner bounds), each (M, 3)
    float64 metres, project frame; ``area``: square metres, holes deducted.
    """

    normal: np.ndarray
    d: float
    member: str
    loops: tuple[np.ndarray, ...]
    area: float


@dataclass(frozen=True, eq=False)
class PlaneGroup:
    """Faces that lie in one plane and face the same way.

    ``normal`` (3,) float64 unit and ``d`` (metres) as in :class:`PlanarFace` (area-weighted
    over the faces); ``area``: the sum of the faces' areas, square metres; ``centre``: (3,)
    metres, project frame, the area-weighted mean of the faces' centres, on the plane.
    """

    normal: np.ndarray
    d: float
    faces: tuple[PlanarFace, ...]
    area: float
    centre: np.ndarray

    @property
    def members(self) -> tuple[str, ...]:
        """GlobalIds of the members with a face in this plane, in first-seen order."""
        return tuple(dict.fromkeys(face.member for face in self.faces))


@dataclass(frozen=True, eq=False)
class FacePolygon:
    """The united face of a plane group: what a camera facing the plane sees.

    ``outer``: (K, 3) float64 metres, project frame, counter-clockwise seen from the side
    the normal points to, not closed (the first point is not repeated); ``holes``: one
    (M, 3) loop per opening, clockwise; ``normal``, ``d``: the plane; ``origin`` (3,) and
    ``axes`` (2, 3): the 2-D frame, ``p = origin + x * axes[0] + y * axes[1]`` with
    ``axes[0] × axes[1] = normal``; ``polygon``: the same polygon in that 2-D frame
    (shapely, metres); ``area``: square metres; ``members``: GlobalIds of the contributing
    members; ``group``: the plane group it came from.
    """

    outer: np.ndarray
    holes: tuple[np.ndarray, ...]
    normal: np.ndarray
    d: float
    origin: np.ndarray
    axes: np.ndarray
    polygon: shapely.Polygon
    area: float
    members: tuple[str, ...]
    group: PlaneGroup

    def to_plane(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) project-frame points -> (N, 2) coordinates in the face's 2-D frame."""
        return (np.asarray(points, dtype=float) - self.origin) @ self.axes.T

    def from_plane(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) coordinates in the face's 2-D frame -> (N, 3) project-frame points."""
        return self.origin + np.asarray(xy, dtype=float) @ self.axes


def frame_members(model, element) -> list:
    """The parts of ``element`` whose bodies make its faces, in the file's order.

    Along each branch of the aggregation and nesting tree the deepest elements with a
    'Body' representation are taken; an element's own body is used only when none of its
    parts has one (a wall's envelope would hide its studs, a member is its own part).
    """

    def walk(entity, path: frozenset) -> list:
        children = [child for child in parts_of(entity) if child.id() not in path]
        below = [part for child in children for part in walk(child, path | {child.id()})]
        if below:
            return below
        return [entity] if body_representation(entity) is not None else []

    parts = {part.id(): part for part in walk(element, frozenset({element.id()}))}
    return [parts[key] for key in sorted(parts)]


def planar_faces(
    model,
    element,
    *,
    angle_tol: float = ANGLE_TOL,
    offset_tol: float = OFFSET_TOL,
) -> list[PlaneGroup]:
    """The planar faces of an element or assembly, grouped by plane, largest area first.

    ``element`` is an IFC entity (or a GlobalId) of ``model`` (:class:`fv_bim.model.Model`):
    a member, or an assembly / elemented wall whose aggregated and nested parts are
    gathered (:func:`frame_members`). A part that cannot be traced (it cannot be placed,
    IfcOpenShell builds nothing from its body) raises :class:`ElementError` naming it: the
    face of a frame without one of its boards is not the planned face. An element none of
    whose parts has planar faces raises :class:`ElementError` too.

    Example:
        >>> from fv_bim.model import open_model
        >>> from fv_samples import sample_path
        >>> model = open_model(sample_path("square_brep.ifc"))
        >>> frame = model.file.by_type("IfcElementAssembly")[0]
        >>> groups = planar_faces(model, frame)
        >>> len(groups[0].faces), round(groups[0].area, 6)
        (4, 0.253116)
    """
    element = _entity(model, element)
    faces = [(gid, loops) for gid, loops in _member_faces(model, element)]
    if not faces:
        raise ElementError(
            f"{model.path.name}: {element.is_a()} {element.GlobalId} has no members with a "
            "body; expected an element or assembly with planar faces."
        )
    groups = group_faces(faces, angle_tol=angle_tol, offset_tol=offset_tol)
    if not groups:
        raise ElementError(
            f"{model.path.name}: {element.is_a()} {element.GlobalId} has no planar faces."
        )
    return groups


def _entity(model, element):
    return model.by_guid(element) if isinstance(element, str) else element


def _member_faces(model, element) -> list[tuple[str, tuple[np.ndarray, ...]]]:
    parts = frame_members(model, element)
    traced, skipped = trace_model(model, elements=parts) if parts else ([], [])
    if skipped:
        global_id, reason = skipped[0]
        raise ElementError(
            f"{model.path.name}: {element.is_a()} {element.GlobalId} has a part, "
            f"{global_id!r}, that {reason}; expected every part with a body to be traceable."
        )
    faces = []
    for points in traced:
        centre = np.asarray(points.points, dtype=float).mean(axis=0)
        faces.extend((points.global_id, _outward(face.loops, centre)) for face in points.faces)
    return faces


def _outward(loops: Sequence[np.ndarray], centre: np.ndarray) -> tuple[np.ndarray, ...]:
    """The loops ordered so the face's normal points away from its (convex) member's centre,
    whatever order the file or the trace gave them."""
    loops = tuple(np.asarray(loop, dtype=float) for loop in loops)
    anchor = loops[0][0]
    side = float(newell_normal(loops[0] - anchor) @ (loops[0].mean(axis=0) - centre))
    return tuple(loop[::-1] for loop in loops) if side < 0 else loops


def group_faces(
    faces: Iterable[tuple[str, Sequence[np.ndarray]]],
    *,
    angle_tol: float = ANGLE_TOL,
    offset_tol: float = OFFSET_TOL,
) -> list[PlaneGroup]:
    """Group ``(member GlobalId, loops)`` faces by plane; the largest group first.

    ``loops``: outer bound then inner bounds, each (M, 3) float64 metres, project frame,
    counter-clockwise seen from outside (IFC's face orientation). Ties in area go to the
    normal with the larger x, then y, then z, so the order is reproducible.
    """
    if not angle_tol > 0 or not offset_tol > 0:
        raise FvError("group_faces: angle_tol and offset_tol must be positive.")
    planar = [
        face for face in (_planar_face(gid, loops, offset_tol) for gid, loops in faces) if face
    ]
    cos_tol = math.cos(angle_tol)
    buckets: list[list[PlanarFace]] = []
    normals: list[np.ndarray] = []
    anchors: list[np.ndarray] = []
    for face in planar:
        index = _find_group(face, normals, anchors, cos_tol, offset_tol)
        if index is None:
            buckets.append([face])
            normals.append(face.normal)
            anchors.append(face.loops[0].mean(axis=0))
        else:
            buckets[index].append(face)
    groups = [_make_group(bucket) for bucket in buckets]
    groups.sort(key=lambda g: (-round(g.area, 9), *(-np.round(g.normal, 9)), g.d))
    return groups


def _find_group(face, normals, anchors, cos_tol, offset_tol) -> int | None:
    """The first group whose plane holds ``face``, or None.

    The offset is measured from a point of the group's first face, not compared as ``d``:
    far from the project origin ``d`` carries the normal's rounding times the distance
    (1e-9 rad at 1,000 km is a millimetre), the local offset does not."""
    if not normals:
        return None
    normals = np.asarray(normals)
    cosines = normals @ face.normal
    offsets = np.einsum("ij,ij->i", normals, face.loops[0].mean(axis=0) - np.asarray(anchors))
    close = (cosines >= cos_tol) & (np.abs(offsets) <= offset_tol)
    hits = np.flatnonzero(close)
    return int(hits[0]) if hits.size else None


def _planar_face(member: str, loops: Sequence[np.ndarray], offset_tol: float) -> PlanarFace | None:
    """The face with its plane, or None when it is degenerate or not planar."""
    loops = tuple(np.asarray(loop, dtype=float) for loop in loops)
    if not loops or len(loops[0]) < 3:
        return None
    anchor = loops[0][0]
    vector = newell_normal(loops[0] - anchor)
    length = float(np.linalg.norm(vector))
    if length < 1e-15:
        return None
    normal = vector / length
    if any(np.max(np.abs((loop - anchor) @ normal)) > offset_tol for loop in loops):
        return None
    area = 0.5 * length - sum(
        0.5 * abs(float(newell_normal(loop - anchor) @ normal)) for loop in loops[1:]
    )
    d = -float(normal @ loops[0].mean(axis=0))
    return PlanarFace(normal=normal, d=d, member=member, loops=loops, area=area)


def _make_group(faces: list[PlanarFace]) -> PlaneGroup:
    weights = np.array([face.area for face in faces])
    normal = (np.array([face.normal for face in faces]) * weights[:, None]).sum(axis=0)
    normal /= np.linalg.norm(normal)
    centre = np.average([face.loops[0].mean(axis=0) for face in faces], axis=0, weights=weights)
    return PlaneGroup(
        normal=normal,
        d=-float(normal @ centre),
        faces=tuple(faces),
        area=float(weights.sum()),
        centre=centre,
    )


def face_polygon(group: PlaneGroup) -> FacePolygon:
    """The union of a plane group's faces as one polygon with holes (see :class:`FacePolygon`).

    Faces are projected into the plane's 2-D frame (``axes[0]`` horizontal when the plane
    is not, ``axes[1]`` then points up), united (faces closer than 2 :data:`JOIN` are
    joined), and collinear points are merged. When the faces fall into separate pieces the
    largest is returned, with an :class:`fv_vision.errors.FvWarning` that says how much was
    left out.

    Example:
        >>> import numpy as np
        >>> ring = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
        >>> hole = np.array([[0.25, 0.25, 0], [0.25, 0.75, 0], [0.75, 0.75, 0], [0.75, 0.25, 0]])
        >>> poly = face_polygon(group_faces([("m", (ring, hole))])[0])
        >>> len(poly.holes), round(poly.area, 9)
        (1, 0.75)
    """
    origin, axes = _plane_frame(group)
    try:
        union = _flat_union(group.faces, origin, axes)
    except shapely.errors.GEOSException as error:  # GEOS refuses NaN/Inf and odd topologies
        raise ElementError(
            f"face_polygon: the faces of {', '.join(group.members)} cannot be united ({error}); "
            "expected finite planar faces."
        ) from None
    polygon = _largest_polygon(union)
    polygon = shapely.Polygon(
        polygon.exterior,
        [ring for ring in polygon.interiors if shapely.Polygon(ring).area >= MIN_HOLE_AREA],
    )
    polygon = shapely.geometry.polygon.orient(shapely.simplify(polygon, JOIN), sign=1.0)

    def lift(ring) -> np.ndarray:
        xy = np.asarray(ring.coords)[:-1]
        return origin + xy @ axes

    return FacePolygon(
        outer=lift(polygon.exterior),
        holes=tuple(lift(ring) for ring in polygon.interiors),
        normal=group.normal.copy(),
        d=group.d,
        origin=origin,
        axes=axes,
        polygon=polygon,
        area=float(polygon.area),
        members=group.members,
        group=group,
    )


def _flat_union(faces: Sequence[PlanarFace], origin: np.ndarray, axes: np.ndarray):
    """The union of faces projected into the 2-D frame (``origin``, ``axes``), metres."""
    pieces = []
    for face in faces:
        rings = [(loop - origin) @ axes.T for loop in face.loops]
        polygon = shapely.Polygon(rings[0], rings[1:])
        pieces.append(shapely.make_valid(polygon) if not polygon.is_valid else polygon)
    return unite(pieces)


def unite(polygons: Sequence[shapely.Polygon]) -> shapely.Geometry:
    """The union of 2-D polygons (metres) with seams closer than 2 :data:`JOIN` closed.

    Boards that meet along an edge, or at a T, can miss each other by rounding once
    projected into a plane; growing each polygon by JOIN before the union and shrinking the
    result after closes such seams (mitred, so corners stay sharp).

    Example:
        >>> a = shapely.box(0, 0, 1, 1)
        >>> b = shapely.box(1 + 1e-9, 0, 2, 1)
        >>> unite([a, b]).geom_type, round(unite([a, b]).area, 6)
        ('Polygon', 2.0)
    """
    grown = [shapely.buffer(polygon, JOIN, join_style="mitre") for polygon in polygons]
    return shapely.buffer(shapely.union_all(grown), -JOIN, join_style="mitre")


def _plane_frame(group: PlaneGroup) -> tuple[np.ndarray, np.ndarray]:
    """The plane's centre as origin (near the faces, for precision far from the project
    origin) and two in-plane unit axes with ``u × v = normal``."""
    return group.centre.copy(), plane_axes(group.normal)


def _largest_polygon(geometry) -> shapely.Polygon:
    polygons = [g for g in getattr(geometry, "geoms", [geometry]) if isinstance(g, shapely.Polygon)]
    polygons = [p for p in polygons if not p.is_empty]
    if not polygons:
        raise ElementError("face_polygon: the plane group's faces have no area.")
    largest = max(polygons, key=lambda p: p.area)
    if len(polygons) > 1:
        warnings.warn(
            f"the faces in this plane form {len(polygons)} separate pieces; the largest "
            f"({largest.area:.4f} m² of {sum(p.area for p in polygons):.4f} m²) is used.",
            FvWarning,
            stacklevel=3,
        )
    return largest


def choose_side(
    groups: Sequence[PlaneGroup],
    *,
    toward: np.ndarray | None = None,
    seen_from: np.ndarray | None = None,
) -> int:
    """The index in ``groups`` (largest first) of the side a camera sees.

    ``toward``: (3,) direction from the frame to the camera, project frame (any length): the
    first (largest) group whose outward normal points that way is chosen. ``seen_from``: (3,)
    the camera's position, metres, project frame: the side that camera actually sees
    (:func:`visible_side`). With neither, group 0.

    Example:
        >>> import numpy as np
        >>> ring = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=float)
        >>> groups = group_faces([("m", (ring,)), ("m", (ring[::-1],))])
        >>> [choose_side(groups, toward=np.array(t)) for t in ([0, -1, 0], [0, 1, 0])]
        [1, 0]
    """
    if toward is not None and seen_from is not None:
        raise FvError("choose_side: give toward or seen_from, not both.")
    if toward is None and seen_from is None:
        return 0
    given = toward if toward is not None else seen_from
    vector = np.asarray(given, dtype=float).reshape(-1)
    label = "toward" if toward is not None else "seen_from"
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise FvError(f"{label} must be 3 finite numbers, got {given!r}.")
    if toward is not None and not vector.any():
        raise FvError(f"toward must be a non-zero direction, got {given!r}.")
    if seen_from is not None:
        return visible_side(groups, seen_from=vector)
    for index, group in enumerate(groups):
        if group.normal @ vector > 1e-9 * np.linalg.norm(vector):
            return index
    raise ElementError(f"no face points {label} {vector.tolist()}.")


def visible_side(groups: Sequence[PlaneGroup], *, seen_from: np.ndarray) -> int:
    """The index in ``groups`` of the side a camera at ``seen_from`` actually sees.

    :func:`choose_side` takes the largest group facing the camera; but a sheathed wall's
    largest face can lie behind its other sheet (both face the camera, one hides the other).
    Here each facing group's polygon loses what the parallel facing groups nearer the camera
    cover (projected along its normal), and the group with the most left wins; ties go to
    the larger group. ``seen_from``: (3,) metres, project frame.

    Example: two parallel sheets, the larger one behind the smaller one.

        >>> import numpy as np
        >>> sheet = lambda y, size: np.array([[0, y, 0], [size, y, 0], [size, y, size],
        ...                                   [0, y, size]], dtype=float)
        >>> back, front = sheet(0.1, 2.0), sheet(0.0, 1.9)  # the camera is at y = -3
        >>> groups = group_faces([("back", (back,)), ("front", (front,))])
        >>> [g.members for g in groups], visible_side(groups, seen_from=np.array([1, -3.0, 1]))
        ([('back',), ('front',)], 1)
    """
    eye = np.asarray(seen_from, dtype=float).reshape(3)
    facing = []
    for index, group in enumerate(groups):
        direction = eye - group.centre
        if group.normal @ direction > 1e-9 * np.linalg.norm(direction):
            facing.append(index)
    if not facing:
        raise ElementError(f"no face points seen_from {eye.tolist()}.")
    largest = groups[facing[0]].area
    candidates = [i for i in facing if groups[i].area >= VISIBLE_SHARE * largest]
    best, best_area = candidates[0], -1.0
    for index in candidates:
        area = _uncovered_area(groups[index], [groups[j] for j in facing if j != index], eye)
        if area > best_area * (1.0 + 1e-9):
            best, best_area = index, area
    return best


#: Facing groups smaller than this share of the largest are not candidates for the seen side.
VISIBLE_SHARE = 0.25


def _uncovered_area(group: PlaneGroup, others: Sequence[PlaneGroup], eye: np.ndarray) -> float:
    """The area of ``group`` not covered by the parallel ``others`` nearer ``eye``."""
    origin, axes = _plane_frame(group)
    distance = float(group.normal @ eye + group.d)

    own = _flat_union(group.faces, origin, axes)
    nearer = [
        face
        for other in others
        if other.normal @ group.normal > math.cos(math.radians(5.0))
        and float(other.normal @ eye + other.d) < distance - 1e-3
        for face in other.faces
    ]
    if not nearer:
        return float(own.area)
    return float(own.difference(_flat_union(nearer, origin, axes)).area)


def visible_face(
    model, element, *, seen_from: np.ndarray, groups: Sequence[PlaneGroup] | None = None
) -> FacePolygon:
    """The face of ``element`` a camera at ``seen_from`` (metres, project frame) sees
    (:func:`visible_side`), as a :class:`FacePolygon`; ``groups`` are its
    :func:`planar_faces` when the caller has them."""
    groups = planar_faces(model, element) if groups is None else groups
    try:
        index = visible_side(groups, seen_from=seen_from)
    except ElementError as error:
        element = _entity(model, element)
        raise ElementError(f"{model.path.name}: {element.GlobalId}: {error}") from None
    return face_polygon(groups[index])


def faces_by_member(model, element) -> tuple[list[PlaneGroup], dict[str, list[PlaneGroup]]]:
    """:func:`planar_faces` of ``element`` and of each of its members, from one trace:
    (the element's plane groups, member GlobalId → that member's plane groups)."""
    element = _entity(model, element)
    faces = _member_faces(model, element)
    if not faces:
        raise ElementError(
            f"{model.path.name}: {element.is_a()} {element.GlobalId} has no members with a "
            "body; expected an element or assembly with planar faces."
        )
    groups = group_faces(faces)
    if not groups:
        raise ElementError(
            f"{model.path.name}: {element.is_a()} {element.GlobalId} has no planar faces."
        )
    members: dict[str, list] = {}
    for global_id, loops in faces:
        members.setdefault(global_id, []).append((global_id, loops))
    return groups, {global_id: group_faces(own) for global_id, own in members.items()}


def member_face(groups: Sequence[PlaneGroup], normal: np.ndarray) -> FacePolygon | None:
    """A member's own face parallel to a frame's seen side of outward ``normal``: of the
    member's plane ``groups``, the one whose normal is closest to it; None when no face of it
    looks that way. What :mod:`fv_bim.simulate` draws of a member, and where
    :mod:`fv_bim.check` measures a member that is not in its frame's plane."""
    if not groups:
        return None
    best = max(groups, key=lambda group: float(group.normal @ normal))
    if best.normal @ normal <= 0:
        return None
    return face_polygon(best)


def frame_face(
    model,
    element,
    *,
    toward: np.ndarray | None = None,
    seen_from: np.ndarray | None = None,
    angle_tol: float = ANGLE_TOL,
    offset_tol: float = OFFSET_TOL,
) -> FacePolygon:
    """The face of ``element`` a camera sees, as a :class:`FacePolygon`.

    ``toward``: (3,) direction from the frame to the camera, project frame (need not be
    unit), or ``seen_from``: (3,) the camera's position, metres, project frame; the
    largest plane group whose outward normal points to the camera is chosen
    (:func:`choose_side`). With neither, the largest plane group: one of the frame's two
    main sides (see :func:`group_faces` for ties).

    Example:
        >>> import numpy as np
        >>> from fv_bim.model import open_model
        >>> from fv_samples import sample_path
        >>> model = open_model(sample_path("square_extrusion.ifc"))
        >>> frame = model.file.by_type("IfcElementAssembly")[0]
        >>> face = frame_face(model, frame, toward=np.array([0.5, -0.866, 0.0]))
        >>> len(face.outer), len(face.holes), round(face.area, 6)
        (4, 1, 0.253116)
    """
    groups = planar_faces(model, element, angle_tol=angle_tol, offset_tol=offset_tol)
    try:
        index = choose_side(groups, toward=toward, seen_from=seen_from)
    except ElementError as error:
        element = _entity(model, element)
        raise ElementError(f"{model.path.name}: {element.GlobalId}: {error}") from None
    return face_polygon(groups[index])
