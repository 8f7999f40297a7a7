"""Find the planned face a measured outline shows, and pair their vertices.

The camera sees one side of a frame. Its planned counterpart is the element's face that
looks towards the registered camera (:func:`fv_bim.faces.frame_face`). A measured outline,
brought into the project frame, is matched to a planned face by plane direction, plane
offset and the overlap of the two polygons in the face's plane; its vertices are then
paired with the planned ones by an assignment (the Hungarian method, minimising the summed
distance), never by nearest-neighbour guesses that could pair two measured corners with one
planned corner.

Example: a measured square 5 mm to the right of its plan pairs corner to corner.

    >>> planned = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1.0]])
    >>> measured = planned[[2, 3, 0, 1]] + [0.005, 0, 0]
    >>> pairs = pair_vertices(measured, planned)
    >>> pairs.planned.tolist() == planned.tolist(), np.round(pairs.measured - pairs.planned, 6)[0].tolist()
    (True, [0.005, 0.0, 0.0])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.ops import polylabel

from fv_vision.camera import Intrinsics
from fv_vision.errors import ElementError
from fv_vision.metrics import match_vertices

from .faces import FacePolygon, frame_face
from .model import Model
from .results import Registration

__all__ = [
    "Pairs",
    "FaceMatch",
    "seen_face",
    "guided_seed",
    "face_match",
    "pair_vertices",
    "match_gate",
    "merge_close",
    "member_vertices",
    "MemberVertices",
]

#: Largest angle between measured and planned face normals for the two to be one face.
MAX_ANGLE_DEG = 20.0
#: Largest distance of the measured plane from the planned one (metres, at the face centre).
MAX_OFFSET = 0.15
#: A measured and a planned vertex farther apart than this many tolerances (plus
#: :data:`GATE_SIGMAS` of noise) are not one vertex: five tolerances still pair a board
#: built far off (it FAILs), while a pair metres apart (a corner of another face, an export's
#: stray vertex) is refused.
GATE_TOLERANCES = 5.0
GATE_SIGMAS = 6.0
#: Pixels a guided seed keeps from the image border: plane growing first fits the 5 x 5
#: window around the seed (``fv_vision.plane``), which must lie inside the image.
SEED_MARGIN = 2


@dataclasses.dataclass(frozen=True, eq=False)
class Pairs:
    """Matched vertices: ``measured[i]`` pairs with ``planned[i]``; (M, 3) metres, project frame.

    ``planned_index`` gives each pair's row in the planned vertex list it came from.
    """

    measured: np.ndarray
    planned: np.ndarray
    planned_index: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class FaceMatch:
    """How well a measured outline fits a planned face.

    angle_deg : between the normals. offset : metres, distance of the planned face's centre
    from the measured plane. overlap : intersection over union of the two polygons in the
    face's plane, 0–1.
    """

    angle_deg: float
    offset: float
    overlap: float

    @property
    def plausible(self) -> bool:
        return self.angle_deg <= MAX_ANGLE_DEG and self.offset <= MAX_OFFSET and self.overlap > 0


def seen_face(model: Model, element, registration: Registration) -> FacePolygon:
    """The face of ``element`` that looks towards the registered camera (project frame)."""
    return frame_face(model, element, seen_from=registration.matrix[:3, 3])


def guided_seed(
    face: FacePolygon,
    registration: Registration,
    intrinsics: Intrinsics,
    *,
    name: str,
) -> tuple[int, int]:
    """The pixel where a planned face should be seen: its most interior point, projected.

    The point of the face farthest from its edges (the pole of inaccessibility, so the middle
    of its widest board) is taken through the registration into the image. An element behind
    the camera or outside the image raises :class:`ElementError` saying where it projects.
    """
    label = polylabel(face.polygon, tolerance=1e-4)
    centre = registration.to_camera(face.from_plane(np.array([[label.x, label.y]])))[0]
    if centre[2] <= 0:
        raise ElementError(
            f"{name} is not in view of the camera: its face is behind the camera "
            f"(z = {centre[2]:.2f} m in the camera frame)."
        )
    u, v = intrinsics.project(centre)
    inside_u = SEED_MARGIN <= u < intrinsics.width - SEED_MARGIN
    if not (inside_u and SEED_MARGIN <= v < intrinsics.height - SEED_MARGIN):
        raise ElementError(
            f"{name} is not in view of the camera: its face projects to pixel "
            f"({u:.0f}, {v:.0f}), outside the {intrinsics.width}x{intrinsics.height} image."
        )
    return int(round(u)), int(round(v))


def face_match(
    face: FacePolygon, normal: np.ndarray, d: float, loops: Sequence[np.ndarray]
) -> FaceMatch:
    """Compare a measured plane (``normal · p + d = 0``, project frame) and its loops to a face.

    loops : the measured outer loop first, then holes, each (K, 3) metres, project frame.
    """
    normal = np.asarray(normal, np.float64)
    angle = np.degrees(np.arccos(np.clip(abs(normal @ face.normal), -1.0, 1.0)))
    centre = face.from_plane(np.array([face.polygon.centroid.coords[0]]))[0]
    offset = abs(normal @ centre + d)
    flat = [face.to_plane(loop) for loop in loops]
    measured = shapely.Polygon(flat[0], flat[1:]).buffer(0)
    union = measured.union(face.polygon).area
    overlap = measured.intersection(face.polygon).area / union if union > 0 else 0.0
    return FaceMatch(angle_deg=float(angle), offset=float(offset), overlap=float(overlap))


def pair_vertices(measured: np.ndarray, planned: np.ndarray, *, gate: float | None = None) -> Pairs:
    """Pair (N, 3) measured with (M, 3) planned vertices by assignment: at most min(N, M)
    pairs, and with ``gate`` (metres, :func:`match_gate`) none farther apart than it — a
    planned vertex with no measured one within the gate is unmeasured, not paired with a
    corner of something else.

    >>> planned = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1.0]])
    >>> measured = np.array([[0.004, 0, 0], [1.003, 0, 0], [4.0, 0, 1.0]])
    >>> pair_vertices(measured, planned, gate=0.1).planned_index.tolist()
    [0, 1]
    """
    rows, cols = match_vertices(measured, planned)
    if gate is not None:
        near = np.linalg.norm(measured[rows] - planned[cols], axis=1) <= gate
        rows, cols = rows[near], cols[near]
    order = np.argsort(cols)
    return Pairs(
        measured=measured[rows[order]], planned=planned[cols[order]], planned_index=cols[order]
    )


def match_gate(tolerance: float, noise: float = 0.0) -> float:
    """The farthest apart (metres) a measured and a planned vertex may be to pair: well
    beyond the tolerance (a vertex built far off must still pair, and FAIL), never so far that
    a corner of another board pairs instead.

    ``noise`` : the vertices' measurement noise, metres (1 sigma).

    >>> round(match_gate(0.02, 0.002), 3)
    0.112
    """
    return GATE_TOLERANCES * float(tolerance) + GATE_SIGMAS * float(noise)


def merge_close(points: np.ndarray, separation: float) -> np.ndarray:
    """(N, 3) points with each run of points closer than ``separation`` (metres) along the
    list merged into their mean: an outline's near-duplicate vertices (an export's 1 mm
    steps), which no sensor can tell apart, become one vertex. The first and last points of
    a closed loop are merged too. Returns (K, 3), K ≤ N, in the same order.

    >>> loop = np.array([[0, 0, 0], [1, 0, 0], [1.001, 0, 0], [1, 0, 1], [0, 0, 1.0]])
    >>> merge_close(loop, 0.005).round(4).tolist()
    [[0.0, 0.0, 0.0], [1.0005, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    groups: list[list[np.ndarray]] = []
    for point in points:
        if groups and np.linalg.norm(point - groups[-1][-1]) < separation:
            groups[-1].append(point)
        else:
            groups.append([point])
    if len(groups) > 1 and np.linalg.norm(groups[0][0] - groups[-1][-1]) < separation:
        groups[0] = groups.pop() + groups[0]
    return np.array([np.mean(group, axis=0) for group in groups]).reshape(-1, 3)


@dataclasses.dataclass(frozen=True, eq=False)
class MemberVertices:
    """The planned vertices of a face that lie on one member's own face.

    indices : (k,) int, rows of the face's planned vertex list. projections : (k, 3, 3), for
    each vertex the projection that keeps the part of a displacement this member can cause:
    across the member's edges through the vertex, and out of the face's plane. A member's
    own corner (two of its edges meet there) keeps the whole displacement; where a stud
    meets a rail, the stud takes the along-the-rail part and the rail the across part.
    """

    indices: np.ndarray
    projections: np.ndarray

    def displacement(self, displacements: np.ndarray) -> np.ndarray:
        """(k, 3) displacements of these vertices → the member's share of each."""
        return np.einsum("kij,kj->ki", self.projections, displacements)


def member_vertices(
    face: FacePolygon, planned: np.ndarray, *, tolerance: float = 1e-6
) -> dict[str, MemberVertices]:
    """For each member of the face, which planned vertices lie on its own face, and how.

    planned : (M, 3) metres, project frame (vertices of ``face``). Returns member GlobalId →
    :class:`MemberVertices`. A corner of the frame belongs to every board that meets there.
    """
    flat = face.to_plane(planned)
    out_of_plane = np.outer(face.normal, face.normal)
    found: dict[str, tuple[list[int], list[np.ndarray]]] = {}
    for planar in face.group.faces:
        rings = [face.to_plane(loop) for loop in planar.loops]
        for index, point in enumerate(flat):
            normals = _edge_normals(rings, point, tolerance)
            if not normals:
                continue
            indices, projections = found.setdefault(planar.member, ([], []))
            indices.append(index)
            projections.append(out_of_plane + _in_plane_projection(normals, face.axes))
    return {
        member: MemberVertices(np.array(indices), np.array(projections))
        for member, (indices, projections) in found.items()
    }


def _edge_normals(
    rings: Sequence[np.ndarray], point: np.ndarray, tolerance: float
) -> list[np.ndarray]:
    """Unit 2-D normals of the ring edges that pass within ``tolerance`` of ``point``."""
    normals = []
    for ring in rings:
        starts, ends = ring, np.roll(ring, -1, axis=0)
        edges = ends - starts
        lengths = np.linalg.norm(edges, axis=1)
        along = np.clip(
            np.einsum("ij,ij->i", point - starts, edges) / np.maximum(lengths**2, 1e-30), 0, 1
        )
        distance = np.linalg.norm(starts + along[:, None] * edges - point, axis=1)
        for edge, length in zip(
            edges[distance <= tolerance], lengths[distance <= tolerance], strict=True
        ):
            if length > 0:
                normals.append(np.array([-edge[1], edge[0]]) / length)
    return normals


def _in_plane_projection(normals: list[np.ndarray], axes: np.ndarray) -> np.ndarray:
    """(3, 3) projection onto the span of 2-D ``normals`` lifted into the face's plane."""
    stacked = np.array(normals)
    _, singular, vt = np.linalg.svd(stacked)
    rank = int(np.sum(singular > 1e-6 * singular[0]))
    basis = vt[:rank] @ axes
    return basis.T @ basis
