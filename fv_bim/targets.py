"""Robot target points: where to fasten sheathing on the side of a frame a camera sees.

For each member with a face on the chosen side (:func:`fv_bim.faces.frame_face`), the
member's centre line on that face is its face's long axis (the oriented bounding
rectangle's), cut to the face (a member made of several separate solids gets one line per
piece, numbered on from the previous one); targets lie on it from ``edge`` in from one end to
``edge`` in from the other, no more than ``spacing`` apart (evenly spaced, so both end
distances hold). A member whose centre line is shorter than twice ``edge`` gets none and is
listed in ``skipped``.

Frames: targets are computed in the project frame (metres). With a ``transform``, a (4, 4)
rigid (or similarity) matrix that maps *output* coordinates to project coordinates (what ``fv register``
writes: camera -> project; or robot base -> project), they are given in the output frame:
``p_out = inverse(transform) @ p_project``. Without ``toward``, a transform also chooses the
side: the one facing the output frame's origin (the camera or robot).

Example: the square sample frame, 0.3 m spacing, in project coordinates.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> model = open_model(sample_path("square_extrusion.ifc"))
    >>> frame = model.file.by_type("IfcElementAssembly")[0]
    >>> targets = target_points(model, frame, spacing=0.3)
    >>> len(targets.points), [p.index for p in targets.points[:4]]
    (14, [0, 1, 2, 3])
    >>> targets.points[0].position.round(4).tolist()
    [12.0173, 5.01, 3.0445]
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

from .faces import FacePolygon, choose_side, face_polygon, planar_faces, unite

__all__ = ["TargetPoint", "Targets", "target_points", "targets_json", "targets_csv"]

#: The largest distance between targets (metres) and their distance from a member's ends:
#: a nailing pattern of 150 mm, 20 mm in from the ends.
DEFAULT_SPACING, DEFAULT_EDGE = 0.15, 0.02


@dataclass(frozen=True, eq=False)
class TargetPoint:
    """One target: ``position`` (3,) float64 metres in the output frame; ``member`` the
    member's GlobalId and ``name`` its Name; ``face`` the index of the chosen plane group in
    :func:`fv_bim.faces.planar_faces` order; ``index`` 0, 1, ... along the centre line."""

    member: str
    name: str | None
    face: int
    index: int
    position: np.ndarray


@dataclass(frozen=True, eq=False)
class Targets:
    """The targets on one side of a frame.

    ``points``: member by member in the file's order, then along each member;
    ``normal``: (3,) the side's outward normal in the output frame (the approach direction
    is ``-normal``);
    ``face``: the side as a :class:`fv_bim.faces.FacePolygon` (project frame);
    ``face_index``: its index in :func:`fv_bim.faces.planar_faces` order; ``transform``:
    (4, 4) output -> project (identity for the project frame); ``frame``: "project" or
    "transform"; ``skipped``: (member GlobalId, reason) for members without targets.
    """

    element: str
    points: tuple[TargetPoint, ...]
    normal: np.ndarray
    face: FacePolygon
    face_index: int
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
) -> Targets:
    """Targets along each member's centre line on the side of ``element`` a camera sees.

    ``model``: :class:`fv_bim.model.Model`; ``element``: an assembly, elemented wall or
    member (entity or GlobalId); ``spacing``: the largest distance between neighbouring
    targets, metres, > 0; ``edge``: distance of the first and last target from the member's
    ends, metres, >= 0; ``toward``: (3,) direction from the frame to the camera, project
    frame; ``transform``: (4, 4) rigid output -> project (see the module docstring).
    """
    spacing, edge = _check_lengths(spacing, edge)
    matrix = np.eye(4) if transform is None else np.array(transform, np.float64)
    check_transform(matrix, name="transform", similarity=True)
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
        xy = [_along(line, spacing, edge) for line in lines]
        if not sum(len(part) for part in xy):
            longest = max((line.length for line in lines), default=0.0)
            skipped.append(
                (
                    member,
                    f"its centre line ({longest:.3f} m) is shorter than twice the edge "
                    f"distance ({edge:g} m)",
                )
            )
            continue
        name = model.by_guid(member).Name
        for k, position in enumerate(face.from_plane(np.vstack(xy))):
            out = apply(inverse, position)
            points.append(TargetPoint(member, name, index, k, out))
    return Targets(
        element=entity.GlobalId,
        points=tuple(points),
        normal=apply_vector(inverse, face.normal),
        face=face,
        face_index=index,
        transform=matrix,
        frame="project" if transform is None else "transform",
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


def _centre_lines(face: FacePolygon, member: str) -> list[shapely.LineString]:
    """The member's centre lines on the face, one per separate piece of its face (a member
    may hold several solids), in the face's 2-D frame, each pointing +x (or +y)."""
    rings = [
        shapely.Polygon(face.to_plane(f.loops[0]), [face.to_plane(h) for h in f.loops[1:]])
        for f in face.group.faces
        if f.member == member
    ]
    shape = unite([shapely.make_valid(r) for r in rings])
    pieces = [g for g in getattr(shape, "geoms", [shape]) if isinstance(g, shapely.Polygon)]
    pieces.sort(key=lambda g: (round(g.centroid.x, 6), round(g.centroid.y, 6)))
    lines = (_long_axis(piece) for piece in pieces if not piece.is_empty)
    return [line for line in lines if line is not None]


def _long_axis(shape: shapely.Polygon) -> shapely.LineString | None:
    """The long axis of the shape's oriented bounding rectangle, cut to the shape."""
    corners = np.asarray(shapely.oriented_envelope(shape).exterior.coords)[:4]
    sides = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(sides, axis=1)
    long = int(np.argmax(lengths))
    direction = sides[long] / lengths[long]
    if direction[0] < -1e-9 or (abs(direction[0]) <= 1e-9 and direction[1] < 0):
        direction = -direction
    centre = corners.mean(axis=0)
    reach = lengths[long]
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


def targets_json(targets: Targets, *, file: str | None = None) -> dict:
    """The targets as the ``fv targets --json`` payload (metres, output frame)."""
    return {
        "file": file,
        "element": targets.element,
        "frame": targets.frame,
        "units": "m",
        "spacing": targets.spacing,
        "edge": targets.edge,
        "transform": targets.transform.tolist(),
        "face": {"index": targets.face_index, "normal": targets.normal.tolist()},
        "points": [
            {
                "member": p.member,
                "name": p.name,
                "face": p.face,
                "index": p.index,
                "xyz": p.position.tolist(),
            }
            for p in targets.points
        ],
        "skipped": [{"global_id": g, "reason": r} for g, r in targets.skipped],
    }


#: The columns of :func:`targets_csv`: one row per target, metres, output frame.
TARGETS_CSV_COLUMNS = ("element", "member", "name", "face", "index", "x", "y", "z")


def targets_csv(targets: Sequence[Targets]) -> str:
    """The targets of one or more frames as CSV text (``fv targets --csv``): a row per target,
    coordinates in metres in the output frame, written to round-trip (``repr`` of floats)."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(TARGETS_CSV_COLUMNS)
    for frame in targets:
        for p in frame.points:
            writer.writerow(
                [frame.element, p.member, p.name or "", p.face, p.index]
                + [repr(float(c)) for c in p.position]
            )
    return text.getvalue()
