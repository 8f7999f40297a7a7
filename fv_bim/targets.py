"""Robot target points: where to fasten sheathing on the side of a frame a camera sees.

Planned targets (:func:`target_points`, ``fv targets``): for each member with a face on the
chosen side (:func:`fv_bim.faces.frame_face`), the member's centre line on that face is its
face's long axis (the oriented bounding rectangle's, :func:`fv_bim.axes.long_direction`), cut
to the face (a member made of several separate solids gets one line per piece, numbered on
from the previous one); targets lie on it from ``edge`` in from one end to ``edge`` in from
the other, no more than ``spacing`` apart (evenly spaced, so both end distances hold). A
member whose centre line is shorter than twice ``edge`` gets none and is listed in
``skipped``.

As-built targets (:func:`as_built_targets`, ``fv check --targets``): each measured member's
planned targets moved across onto its **as-built** centre line (from its face rebuilt edge by
edge from the check's measured outline, see :func:`as_built_targets`), kept within its
measured ends, on the measured plane; a member not measured gets its planned targets, marked
``source="planned"`` with the reason.

Each target is a pose: ``position``, ``approach`` (the direction the tool moves in, minus
the face's outward normal) and ``axis`` (the member's centre-line direction), all in the
output frame.

Frames: targets are computed in the project frame (metres). With a ``transform``, a (4, 4)
rigid (or similarity) matrix that maps *output* coordinates to project coordinates, they are
given in the output frame, ``p_out = inverse(transform) @ p_project``, and named by
``frame``: "camera" (the camera -> project matrix ``fv register`` writes) or "robot" (a robot
base -> project calibration). Without ``toward``, a transform also chooses the side: the one
facing the output frame's origin (the camera or robot).

Example: the square sample frame, 0.3 m spacing, in project coordinates.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> model = open_model(sample_path("square_extrusion.ifc"))
    >>> frame = model.file.by_type("IfcElementAssembly")[0]
    >>> targets = target_points(model, frame, spacing=0.3)
    >>> len(targets.points), [p.index for p in targets.points[:4]]
    (14, [0, 1, 2, 3])
    >>> first = targets.points[0]
    >>> first.position.round(4).tolist(), (first.approach.round(3) + 0.0).tolist(), first.source
    ([12.0173, 5.01, 3.0445], [-0.5, 0.866, 0.0], 'planned')
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from fv_vision.errors import ElementError, FvError
from fv_vision.transforms import apply, apply_vector, check_transform, invert

from .axes import long_direction
from .faces import FacePolygon, choose_side, face_polygon, planar_faces, unite

__all__ = [
    "TargetPoint",
    "Targets",
    "target_points",
    "as_built_targets",
    "targets_json",
    "targets_csv",
    "FRAMES",
]

#: The largest distance between targets (metres) and their distance from a member's ends:
#: a nailing pattern of 150 mm, 20 mm in from the ends.
DEFAULT_SPACING, DEFAULT_EDGE = 0.15, 0.02
#: The frames targets can be given in.
FRAMES = ("project", "camera", "robot")
#: Metres a planned edge may lie off another's line and still be the same board edge, and the
#: sine of the angle between them.
ON_LINE, PARALLEL = 1e-3, math.sin(math.radians(0.5))
#: Sine of the angle within which a face edge runs along the member's long axis.
ALONG = math.sin(math.radians(5.0))
#: Metres added to ``edge`` at a measured member's ends (the as-built targets' 95 % error),
#: and how many RMS scatters of its measured corners off their lines it takes when more.
DEFAULT_GUARD, GUARD_SIGMAS = 0.003, 2.0


@dataclass(frozen=True, eq=False)
class TargetPoint:
    """One target, a pose in the output frame: ``position`` (3,) float64 metres;
    ``approach`` (3,) unit, the direction to move the tool in (minus the face's outward
    normal); ``axis`` (3,) unit, the member's centre-line direction (the way ``index`` grows).
    ``member`` the member's GlobalId and ``name`` its Name; ``face`` the index of the chosen
    plane group in :func:`fv_bim.faces.planar_faces` order (None for as-built targets);
    ``index`` 0, 1, ... along the centre line. ``source``: "measured" (on the as-built face)
    or "planned"; ``reason``: why a planned target stands in for a measured one, else None;
    ``edges``: how many of the member's long edges were measured (2, or 1 when the other one
    was placed the planned width away) and ``ends`` how many of its ends (0–2; an end not
    measured is the planned one), None for planned targets."""

    member: str
    name: str | None
    face: int | None
    index: int
    position: np.ndarray
    approach: np.ndarray
    axis: np.ndarray
    source: str = "planned"
    reason: str | None = None
    edges: int | None = None
    ends: int | None = None


@dataclass(frozen=True, eq=False)
class Targets:
    """The targets on one side of a frame.

    ``points``: member by member in the file's order, then along each member;
    ``normal``: (3,) the side's planned outward normal in the output frame;
    ``face``: the side as a :class:`fv_bim.faces.FacePolygon` (project frame; None for
    as-built targets); ``face_index``: its index in :func:`fv_bim.faces.planar_faces` order
    (None likewise); ``transform``: (4, 4) output -> project (identity for the project
    frame); ``frame``: one of :data:`FRAMES`; ``skipped``: (member GlobalId, reason) for
    members without targets; ``element``: the GlobalId, or None for as-built targets of
    several checked elements.
    """

    element: str | None
    points: tuple[TargetPoint, ...]
    normal: np.ndarray
    face: FacePolygon | None
    face_index: int | None
    transform: np.ndarray
    frame: str
    spacing: float
    edge: float
    skipped: tuple[tuple[str, str], ...]

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) float64 metres, output frame."""
        return np.array([p.position for p in self.points], dtype=float).reshape(-1, 3)


def target_points(
    model,
    element,
    *,
    spacing: float = DEFAULT_SPACING,
    edge: float = DEFAULT_EDGE,
    toward: np.ndarray | None = None,
    transform: np.ndarray | None = None,
    frame: str | None = None,
) -> Targets:
    """Planned targets along each member's centre line on the side of ``element`` a camera sees.

    ``model``: :class:`fv_bim.model.Model`; ``element``: an assembly, elemented wall or
    member (entity or GlobalId); ``spacing``: the largest distance between neighbouring
    targets, metres, > 0; ``edge``: distance of the first and last target from the member's
    ends, metres, >= 0; ``toward``: (3,) direction from the frame to the camera, project
    frame; ``transform``: (4, 4) rigid output -> project and ``frame`` the output frame's
    name, "camera" or "robot" (see the module docstring).
    """
    spacing, edge = _check_lengths(spacing, edge)
    matrix, frame = _output_frame(transform, frame)
    entity = model.by_guid(element) if isinstance(element, str) else element
    groups = planar_faces(model, entity)
    seen_from = matrix[:3, 3] if transform is not None and toward is None else None
    try:
        index = choose_side(groups, toward=toward, seen_from=seen_from)
    except ElementError as error:
        raise ElementError(f"{model.path.name}: {entity.GlobalId}: {error}") from None
    face = face_polygon(groups[index])
    inverse = invert(matrix)
    points, skipped = [], []
    for member in sorted(face.members, key=lambda gid: model.by_guid(gid).id()):
        lines = _centre_lines(face, member)
        found = _planned_points(
            lines, face, member, model.by_guid(member).Name, spacing, edge, inverse
        )
        if not found:
            skipped.append((member, _too_short(lines, edge)))
        points += [_numbered(point, index) for point in found]
    return Targets(
        element=entity.GlobalId,
        points=tuple(points),
        normal=_unit(apply_vector(inverse, face.normal)),
        face=face,
        face_index=index,
        transform=matrix,
        frame=frame,
        spacing=spacing,
        edge=edge,
        skipped=tuple(skipped),
    )


def as_built_targets(
    run,
    *,
    spacing: float = DEFAULT_SPACING,
    edge: float = DEFAULT_EDGE,
    guard: float = DEFAULT_GUARD,
    transform: np.ndarray | None = None,
    frame: str | None = None,
) -> Targets:
    """Targets on each checked member's as-built face: where a robot should aim at what was
    built, not at the plan.

    ``run``: a :class:`fv_bim.results.CheckRun` (``fv check``); its elements' members (or a
    member checked on its own) each get their planned targets (as :func:`target_points`
    spaces them, ``edge`` plus ``guard`` in from the planned ends) on the as-built centre
    line: where the plan puts them along the member, where the measurement puts them across
    it and out of its face:

    1. each edge of the member's planned face gets its as-built line from the check's
       measured outline: through the measured corners at its two ends, or along the measured
       outline edges it lies on (a stud's end on a rail's inner edge, an end stud's outer edge
       on the frame's side); an edge without either keeps its planned line;
    2. where only one of the two long edges was measured, the other is put the planned width
       from it (``edges=1``); with neither, the member gets its planned targets;
    3. neighbouring lines meet in the as-built corners; the centre line is the long axis of
       that polygon cut to it, so its across position is halfway between the measured long
       edges and its ends are the measured ends;
    4. each planned target is projected onto that line: a member moved across or turned in
       its plane keeps its targets' places along it, and a member built as planned keeps its
       planned targets but for the measured edges' error across it (the measured ends' error,
       larger, stays out of them);
    5. no target stands nearer a measured end than ``edge`` plus a guard, so that the
       measurement's own error cannot take it nearer the true end than ``edge``: ``guard``
       metres, or :data:`GUARD_SIGMAS` times the RMS distance of the measured corners from
       the fitted edge lines when that is more (an outline measured badly keeps the robot
       further in). Beyond that bound the nearest planned target is pulled in to it, unless a
       kept one stands within half the planned step of it, and the others are dropped; a
       member built longer than planned gets no more targets than planned;
    6. the points lie on the measured plane (a plane through the measured corners used), the
       approach is minus its normal and the axis the centre line's direction.

    A member not measured (``Verdict`` NOT_MEASURED) or without a measured long edge gets its
    planned targets, ``source="planned"`` and the reason. ``transform`` and ``frame`` as in
    :func:`target_points` (say "camera" with ``run.registration.matrix``).
    """
    spacing, edge = _check_lengths(spacing, edge)
    if isinstance(guard, bool) or not isinstance(guard, int | float) or not guard >= 0:
        raise FvError(f"guard must be a length of 0 or more metres, got {guard!r}.")
    matrix, frame = _output_frame(transform, frame)
    inverse = invert(matrix)
    points, skipped = [], []
    normals = []
    for check in run.elements:
        outline = _Outline(check)
        normals.append(outline.normal)
        for member in check.members or (check,):
            found, why = _member_targets(member, outline, spacing, edge, guard, inverse)
            points += found
            if why is not None:
                skipped.append((member.global_id, why))
    elements = [check.global_id for check in run.elements]
    return Targets(
        element=elements[0] if len(elements) == 1 else None,
        points=tuple(points),
        normal=_unit(apply_vector(inverse, normals[0])) if normals else np.full(3, math.nan),
        face=None,
        face_index=None,
        transform=matrix,
        frame=frame,
        spacing=spacing,
        edge=edge,
        skipped=tuple(skipped),
    )


#: Closer targets than this are no fastening pattern (and would be millions of points).
MIN_SPACING = 0.001


def _check_lengths(spacing, edge) -> tuple[float, float]:
    try:
        spacing, edge = float(spacing), float(edge)
    except (TypeError, ValueError):
        raise FvError(f"spacing and edge must be numbers, got {spacing!r} and {edge!r}.") from None
    if not math.isfinite(spacing) or spacing < MIN_SPACING:
        raise FvError(
            f"spacing must be a length of at least {MIN_SPACING} m (1 mm), got {spacing:g}."
        )
    if not math.isfinite(edge) or edge < 0:
        raise FvError(f"edge must be a length of 0 or more metres, got {edge:g}.")
    return spacing, edge


def _output_frame(transform, frame: str | None) -> tuple[np.ndarray, str]:
    """The (4, 4) output -> project matrix and the output frame's name."""
    if transform is None:
        if frame not in (None, "project"):
            raise FvError(
                f'frame "{frame}" needs the transform that maps it to the project frame; '
                "without one the targets are in the project frame."
            )
        return np.eye(4), "project"
    if frame not in ("camera", "robot"):
        raise FvError(
            f"frame is {frame!r}; with a transform, say which frame it maps to the project: "
            '"camera" or "robot".'
        )
    matrix = np.array(transform, np.float64)
    check_transform(matrix, name="transform", similarity=True)
    return matrix, frame


def _centre_lines(face: FacePolygon, member: str) -> list[shapely.LineString]:
    """The member's centre lines on the face, one per separate piece of its face (a member
    may hold several solids), in the face's 2-D frame, each pointing +x (or +y)."""
    rings = [
        shapely.Polygon(face.to_plane(f.loops[0]), [face.to_plane(h) for h in f.loops[1:]])
        for f in face.group.faces
        if f.member == member
    ]
    return _piece_lines(unite([shapely.make_valid(r) for r in rings]))


def _piece_lines(shape) -> list[shapely.LineString]:
    lines = (_long_axis(piece) for piece in _pieces(shape))
    return [line for line in lines if line is not None]


def _long_axis(shape: shapely.Polygon) -> shapely.LineString | None:
    """The long axis of the shape's oriented bounding rectangle, cut to the shape."""
    centre, direction, reach, _ = long_direction(shape)
    axis = shapely.LineString([centre - reach * direction, centre + reach * direction])
    cut = shape.intersection(axis)
    segments = [g for g in getattr(cut, "geoms", [cut]) if isinstance(g, shapely.LineString)]
    segments = [g for g in segments if g.length > 0]
    if not segments:
        return None
    start, end = np.asarray(max(segments, key=lambda g: g.length).coords)[[0, -1]]
    if (end - start) @ direction < 0:
        start, end = end, start
    return shapely.LineString([start, end])


def _along(line: shapely.LineString, spacing: float, edge: float) -> np.ndarray:
    """(N, 2) points from ``edge`` after the start to ``edge`` before the end, <= spacing apart."""
    usable = line.length - 2 * edge
    if usable < -1e-12:
        return np.empty((0, 2))
    count = max(1, math.ceil(usable / spacing - 1e-9) + 1) if usable > 1e-12 else 1
    distances = edge + np.linspace(0.0, max(usable, 0.0), count)
    start, end = np.asarray(line.coords)
    unit = (end - start) / line.length
    return start + distances[:, None] * unit


def _planned_points(lines, face, member, name, spacing, edge, inverse, *, reason=None):
    """Planned targets (not yet numbered across pieces) on ``lines`` of ``face``."""
    approach = _unit(apply_vector(inverse, -np.asarray(face.normal)))
    found = []
    for line in lines:
        xy = _along(line, spacing, edge)
        if not len(xy):
            continue
        start, end = np.asarray(line.coords)
        axis = _unit(apply_vector(inverse, (end - start) @ face.axes))
        for position in face.from_plane(xy):
            found.append(
                TargetPoint(member, name, None, 0, apply(inverse, position), approach, axis)
            )
    return [
        TargetPoint(p.member, p.name, None, k, p.position, p.approach, p.axis, reason=reason)
        for k, p in enumerate(found)
    ]


def _numbered(point: TargetPoint, face: int) -> TargetPoint:
    return TargetPoint(
        point.member,
        point.name,
        face,
        point.index,
        point.position,
        point.approach,
        point.axis,
        point.source,
        point.reason,
        point.edges,
        point.ends,
    )


def _too_short(lines, edge: float) -> str:
    longest = max((line.length for line in lines), default=0.0)
    return f"its centre line ({longest:.3f} m) is shorter than twice the edge distance ({edge:g} m)"


def _unit(vector: np.ndarray) -> np.ndarray:
    return np.asarray(vector, np.float64) / np.linalg.norm(vector)


# --- as-built targets ----------------------------------------------------------------------


class _Outline:
    """A checked element's face: its 2-D frame and, for each planned outline edge whose two
    ends were measured, the planned and as-built ends (the segments board edges lie on)."""

    def __init__(self, check):
        self.origin = np.asarray(check.face_origin, np.float64)
        self.axes = np.asarray(check.face_axes, np.float64)
        self.normal = np.cross(self.axes[0], self.axes[1])
        self.planned, self.measured = _paired(check)
        planned_edges, measured_edges = [], []
        for loop in check.planned_loops:
            ends = np.column_stack([np.arange(len(loop)), np.roll(np.arange(len(loop)), -1)])
            seen = [self.as_built(loop[a]) for a in range(len(loop))]
            for a, b in ends:
                if seen[a] is not None and seen[b] is not None:
                    planned_edges.append(self.flat(loop[[a, b]]))
                    measured_edges.append(np.vstack([seen[a], seen[b]]))
        self.planned_edges = np.array(planned_edges).reshape(-1, 2, 2)
        self.measured_edges = np.array(measured_edges).reshape(-1, 2, 3)

    def flat(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) project points -> (N, 2) in the face's 2-D frame."""
        return (np.asarray(points, np.float64) - self.origin) @ self.axes.T

    def from_plane(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) coordinates in the face's 2-D frame -> (N, 3) project points."""
        return self.origin + np.asarray(xy, np.float64) @ self.axes

    def as_built(self, point: np.ndarray) -> np.ndarray | None:
        """The as-built (3,) of a planned vertex (within :data:`ON_LINE`), None if unmeasured."""
        if not len(self.planned):
            return None
        distances = np.linalg.norm(self.planned - point, axis=1)
        nearest = int(np.argmin(distances))
        return self.measured[nearest] if distances[nearest] <= ON_LINE else None

    def along(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(K, 3) as-built ends of the measured outline edges on the line of planned 2-D
        segment a-b that reach it (touching counts)."""
        if not len(self.planned_edges):
            return np.zeros((0, 3))
        direction = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-direction[1], direction[0]])
        p, q = self.planned_edges[:, 0], self.planned_edges[:, 1]
        off = np.abs(np.stack([(p - a) @ normal, (q - a) @ normal], axis=1)).max(axis=1)
        lengths = np.linalg.norm(q - p, axis=1)
        turn = np.abs(np.cross(q - p, direction)) / np.maximum(lengths, 1e-12)
        s0, s1 = (p - a) @ direction, (q - a) @ direction
        reach = np.maximum(s0, s1) >= -ON_LINE
        reach &= np.minimum(s0, s1) <= np.linalg.norm(b - a) + ON_LINE
        keep = (off <= ON_LINE) & (turn <= PARALLEL) & reach & (lengths > ON_LINE)
        return self.measured_edges[keep].reshape(-1, 3)


def _paired(check) -> tuple[np.ndarray, np.ndarray]:
    planned = np.asarray(check.planned, np.float64).reshape(-1, 3)
    measured = np.asarray(check.measured, np.float64).reshape(-1, 3)
    keep = np.all(np.isfinite(measured), axis=1)
    return planned[keep], measured[keep]


def _member_targets(member, outline: _Outline, spacing, edge, guard, inverse):
    """(targets, why skipped or None) of one member check on its element's ``outline``."""
    own_face = not (
        np.allclose(member.face_origin, outline.origin)
        and np.allclose(member.face_axes, outline.axes)
    )  # a member measured (or not) on its own face, off the frame's plane
    source = _Outline(member) if member.measured_loops or own_face else outline
    rings = [shapely.Polygon(source.flat(loop)) for loop in member.planned_loops if len(loop) >= 3]
    planned_face = unite([shapely.make_valid(ring) for ring in rings])
    lines = _piece_lines(planned_face)
    if not member.deviation.measured:
        reason = f"not measured ({member.deviation.reason or 'too little seen'})"
    else:
        pieces = _pieces(planned_face)
        built = [_as_built_face(source, piece) for piece in pieces]
        reason = next((b for b in built if isinstance(b, str)), None)
        if reason is None:
            planned = [_long_axis(piece) for piece in pieces]
            found = _measured_points(member, source, planned, built, spacing, edge, guard, inverse)
            return found, None if found else _too_short([b.centre for b in built], edge + guard)
    found = _planned_points(
        lines, source, member.global_id, member.name, spacing, edge, inverse, reason=reason
    )
    return found, None if found else _too_short(lines, edge)


def _pieces(shape) -> list[shapely.Polygon]:
    """The separate pieces of a member's face, in :func:`_piece_lines` order."""
    pieces = [g for g in getattr(shape, "geoms", [shape]) if isinstance(g, shapely.Polygon)]
    pieces = [g for g in pieces if not g.is_empty]
    return sorted(pieces, key=lambda g: (round(g.centroid.x, 6), round(g.centroid.y, 6)))


@dataclass
class _EdgeLine:
    """One edge of a member's planned face (2-D, face frame) and what was measured of it:
    ``points`` (K, 3) as-built points on its line, or None; ``across`` set when its line is
    put the planned width across from the measured line ``beside``."""

    start: np.ndarray
    direction: np.ndarray
    points: np.ndarray | None
    long: bool
    beside: _EdgeLine | None = None
    across: np.ndarray | None = None

    @property
    def measured(self) -> bool:
        return self.points is not None


@dataclass(frozen=True)
class _BuiltPiece:
    """A piece of a member's as-built face: its centre line (2-D, face frame), the measured
    points its edges were fitted to (K, 3), how many long edges and ends were measured, and
    how far the measured points lie off their fitted lines (RMS, metres)."""

    centre: shapely.LineString
    points: np.ndarray
    edges: int
    ends: int
    scatter: float


def _as_built_face(source: _Outline, piece: shapely.Polygon) -> _BuiltPiece | str:
    """One piece of the member's as-built face, or a sentence saying why there is none."""
    outer = np.asarray(piece.exterior.coords)[:-1]
    _, long_dir, _, width = long_direction(piece)
    lines = []
    for k in range(len(outer)):
        a, b = outer[k], outer[(k + 1) % len(outer)]
        if np.linalg.norm(b - a) <= ON_LINE:
            continue
        direction = (b - a) / np.linalg.norm(b - a)
        is_long = abs(float(np.cross(direction, long_dir))) <= ALONG
        lines.append(_EdgeLine(a, direction, _edge_points(source, a, b), is_long))
    long = [line for line in lines if line.long]
    sides = _sides(long, long_dir)
    seen = {side for line, side in zip(long, sides, strict=True) if line.measured}
    if not seen:
        return "neither long edge of its face was measured"
    if len(seen) == 1:  # the other side the planned width across from the measured one
        (side,) = seen
        beside = next(
            line for line, s in zip(long, sides, strict=True) if s == side and line.measured
        )
        across = -side * width * np.array([-long_dir[1], long_dir[0]])
        for line, s in zip(long, sides, strict=True):
            if s != side and not line.measured:
                line.beside, line.across = beside, across
    fitted = [_fit_line(source, line) for line in lines]
    polygon = _polygon_of_lines([(point, direction) for point, direction, _ in fitted])
    centre = None if polygon is None else _long_axis(polygon)
    if centre is None:
        return "its measured edges do not close into a face"
    start, end = np.asarray(centre.coords)
    if (end - start) @ long_dir < 0:  # the planned way: a stud's tilt must not turn it round
        centre = shapely.LineString([end, start])
    points = np.vstack([line.points for line in lines if line.measured])
    ends = sum(1 for line in lines if not line.long and line.measured)
    scatter = max(rms for _, _, rms in fitted)
    return _BuiltPiece(centre, points, 2 if len(seen) == 2 else 1, min(ends, 2), scatter)


def _edge_points(source: _Outline, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """(K, 3) as-built points on planned 2-D edge a-b's line, or None when it was not
    measured: its measured end corners, and the measured outline edges along it."""
    ends = [source.as_built(source.origin + p @ source.axes) for p in (a, b)]
    points = [e for e in ends if e is not None] if all(e is not None for e in ends) else []
    along = source.along(a, b)
    stack = np.vstack([np.reshape(points, (-1, 3)), along])
    if len(stack) < 2 or np.ptp(source.flat(stack) @ ((b - a) / np.linalg.norm(b - a))) < ON_LINE:
        return None
    return stack


def _sides(long: list[_EdgeLine], long_dir: np.ndarray) -> list[int]:
    """Which side (+1 or -1 across the long axis) each long edge lies on."""
    across = np.array([-long_dir[1], long_dir[0]])
    offsets = [float(line.start @ across) for line in long]
    middle = (max(offsets) + min(offsets)) / 2 if offsets else 0.0
    return [1 if offset > middle else -1 for offset in offsets]


def _polygon_of_lines(lines) -> shapely.Polygon | None:
    """The polygon whose edges lie on ``lines`` ((point (2,), unit direction (2,)) in the
    face's 2-D frame, in order round the face): each corner where neighbouring lines meet."""
    corners = []
    for k in range(len(lines)):
        (p, u), (q, v) = lines[k - 1], lines[k]
        det = float(np.cross(u, v))
        if abs(det) <= PARALLEL:  # one board edge in two pieces: keep the second's start
            corners.append(q)
            continue
        corners.append(p + float(np.cross(q - p, v)) / det * u)
    polygon = shapely.make_valid(shapely.Polygon(np.array(corners)))
    pieces = [g for g in getattr(polygon, "geoms", [polygon]) if isinstance(g, shapely.Polygon)]
    return max(pieces, key=lambda g: g.area) if pieces else None


def _fit_line(source: _Outline, line: _EdgeLine) -> tuple[np.ndarray, np.ndarray, float]:
    """(point (2,), unit direction (2,), RMS of the points off it, metres) of an edge's
    as-built line in the face's 2-D frame; its planned line when it was not measured."""
    if line.beside is not None:
        point, direction, rms = _fit_line(source, line.beside)
        return point + line.across, direction, rms
    if not line.measured:
        return line.start, line.direction, 0.0
    flat = source.flat(line.points)
    centre = flat.mean(axis=0)
    _, _, vt = np.linalg.svd(flat - centre)
    direction = vt[0] if vt[0] @ line.direction >= 0 else -vt[0]
    off = (flat - centre) @ np.array([-direction[1], direction[0]])
    return centre, direction, float(np.sqrt(np.mean(off**2)))


def _measured_points(member, source: _Outline, planned, built, spacing, edge, guard, inverse):
    """The as-built targets of a member: each piece's planned pattern (``edge`` plus ``guard``
    in from the planned ends) moved onto its as-built centre line and kept within its measured
    ends (:func:`_kept_along`), on the measured plane, numbered on across the pieces."""
    found = []
    for line, piece in zip(planned, built, strict=True):
        if line is None:
            continue
        margin = edge + max(guard, GUARD_SIGMAS * piece.scatter)
        xy = _kept_along(line, piece.centre, spacing, edge + guard, margin)
        if not len(xy):
            continue
        height, slope = _measured_plane(source, piece.points)
        start, end = np.asarray(piece.centre.coords)
        tangent = (end - start) / np.linalg.norm(end - start)
        normal = _unit(source.normal - slope @ source.axes)
        axis = tangent @ source.axes + float(slope @ tangent) * source.normal
        approach = _unit(apply_vector(inverse, -normal))
        axis = _unit(apply_vector(inverse, axis))
        positions = source.from_plane(xy) + np.outer(height(xy), source.normal)
        for position in positions:
            found.append(
                TargetPoint(
                    member.global_id,
                    member.name,
                    None,
                    len(found),
                    apply(inverse, position),
                    approach,
                    axis,
                    source="measured",
                    edges=piece.edges,
                    ends=piece.ends,
                )
            )
    return found


def _kept_along(
    planned: shapely.LineString, centre: shapely.LineString, spacing, edge, margin
) -> np.ndarray:
    """(N, 2) targets of one piece in the face's 2-D frame: where the plan puts them along
    the member, where the measurement puts them across it.

    The planned pattern (:func:`_along` on the ``planned`` centre line, ``edge`` in from its
    ends) is projected onto the as-built ``centre`` line, so a member moved across or turned
    keeps its targets' places along it, and one built as planned keeps its planned targets
    but for the measured line's across error. The measured ends bound them, ``margin`` in:
    beyond a bound the nearest planned target is pulled in to it (unless a kept one stands
    within half the pattern's step of it already) and the others are dropped, so neighbours
    stay no more than the planned step apart. A member built longer than planned gets no
    more targets: the planned pattern covers what the plan (and the sheathing cut to it)
    covers.
    """
    pattern = _along(planned, spacing, edge)
    start, end = np.asarray(centre.coords)
    length = float(np.linalg.norm(end - start))
    low, high = margin, length - margin
    if not len(pattern) or high < low - 1e-12:
        return np.empty((0, 2))
    high = max(low, high)
    tangent = (end - start) / length
    at = np.sort((pattern - start) @ tangent)
    gap = (at[1] - at[0]) / 2 if len(at) > 1 else 0.0
    kept = at[(at >= low) & (at <= high)].tolist()
    if np.any(at < low) and (not kept or kept[0] - low >= gap):
        kept.insert(0, low)
    if np.any(at > high) and (not kept or high - kept[-1] >= gap):
        kept.append(high)
    return start + np.asarray(kept)[:, None] * tangent


def _measured_plane(source: _Outline, corners: np.ndarray):
    """The measured plane as a height over the face (a function of (N, 2) face coordinates
    -> (N,) metres along the normal) and its slope (2,): a plane fitted to ``corners``, or
    their mean height when they lie on a line."""
    flat = source.flat(corners)
    heights = (corners - source.origin) @ source.normal
    design = np.column_stack([np.ones(len(flat)), flat])
    if len(flat) >= 3 and np.linalg.matrix_rank(design - design.mean(axis=0), tol=1e-3) >= 2:
        coefficients = np.linalg.lstsq(design, heights, rcond=None)[0]
    else:
        coefficients = np.array([heights.mean(), 0.0, 0.0])
    return (lambda xy: coefficients[0] + np.asarray(xy) @ coefficients[1:]), coefficients[1:]


# --- output ----------------------------------------------------------------------------------


def targets_json(targets: Targets, *, file: str | None = None) -> dict:
    """The targets as the ``fv targets --json`` / ``fv check --targets`` payload (metres,
    every vector in the output frame)."""
    return {
        "file": file,
        "element": targets.element,
        "frame": targets.frame,
        "units": "m",
        "spacing": targets.spacing,
        "edge": targets.edge,
        "transform": targets.transform.tolist(),
        "face": {"index": targets.face_index, "normal": targets.normal.tolist()},
        "points": [_point_json(p) for p in targets.points],
        "skipped": [{"global_id": g, "reason": r} for g, r in targets.skipped],
    }


def _point_json(point: TargetPoint) -> dict:
    payload = {
        "member": point.member,
        "name": point.name,
        "face": point.face,
        "index": point.index,
        "xyz": point.position.tolist(),
        "approach": point.approach.tolist(),
        "axis": point.axis.tolist(),
        "source": "measured" if point.source == "measured" else "planned",
    }
    if point.reason is not None:
        payload["reason"] = point.reason
    if point.edges is not None:
        payload["edges"] = point.edges
        payload["ends"] = point.ends
    return payload


#: The columns of :func:`targets_csv`, one row per target: the position (metres), the
#: approach and the axis (unit vectors), all in the output frame, and "measured" or "planned".
TARGETS_CSV_COLUMNS = (
    "element",
    "member",
    "name",
    "face",
    "index",
    "x",
    "y",
    "z",
    "approach_x",
    "approach_y",
    "approach_z",
    "axis_x",
    "axis_y",
    "axis_z",
    "source",
)


def targets_csv(targets: Sequence[Targets]) -> str:
    """The targets of one or more frames as CSV text (``fv targets --csv``): a row per target,
    :data:`TARGETS_CSV_COLUMNS`, the position in metres and the approach and axis unit vectors
    in the output frame, written to round-trip (``repr`` of floats); ``face`` is empty for
    as-built targets."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(TARGETS_CSV_COLUMNS)
    for frame in targets:
        for p in frame.points:
            vectors = (p.position, p.approach, p.axis)
            writer.writerow(
                [frame.element, p.member, p.name or "", p.face, p.index]
                + [repr(float(c)) for vector in vectors for c in vector]
                + ["measured" if p.source == "measured" else "planned"]
            )
    return text.getvalue()
