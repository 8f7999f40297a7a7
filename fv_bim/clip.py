"""Planar clips of traced solids: what an ``IfcBooleanClippingResult`` leaves of its operand.

DDS-CAD and SEMA cut studs and walls with half-spaces (a sloped top, a mitre): the body is
an ``IfcBooleanClippingResult`` whose FirstOperand is an extrusion (or a Brep, or another
clipping result) and whose SecondOperand an ``IfcHalfSpaceSolid`` bounded by an ``IfcPlane``.
The D-READ trace (:mod:`fv_bim.dread`) reads the operand's points and faces; this module
cuts that closed polyhedral mesh by the plane, exactly:

- every face loop (outer bound and holes) keeps its part on the kept side; a non-convex face
  the plane crosses several times may become several faces; the holes it keeps stay in the
  piece that contains them;
- the cut adds cap faces on the plane, chained from the segments where the faces were cut
  (outer loops and holes, nested by containment);
- a point within :data:`ON_PLANE` of the plane is kept as it is, never doubled by a cut
  point; a cut point is made once per edge, so the faces on both sides share it.

A cut point has no ``IfcCartesianPoint`` of its own: its chain (see :func:`clip_mesh`) ends
with the clipping result, the half-space and the half-space's plane, the entities that put it
where it is (on the plane, on an edge of the operand).

Arrays: ``points`` (K, 3) float64 metres in the item's frame; ``faces`` a list of faces,
each a list of int index loops into ``points`` (outer first, then holes; the outer runs
counter-clockwise seen from outside, holes clockwise); ``traces[i]`` the chain of
``points[i]``. Inputs are never modified.

Example: a 1 m cube with its top corner cut off by the plane x + y + z = 2.5.

    >>> import numpy as np
    >>> corners = np.array([(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    >>> quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    >>> faces = [[np.array(q)] for q in quads]
    >>> traces = [(("corner", i),) for i in range(8)]
    >>> cut = clip_mesh(corners, faces, traces, origin=np.array([1.0, 1.0, 0.5]),
    ...     normal=np.array([1.0, 1.0, 1.0]) / 3 ** 0.5, cut_chain=(("plane", 0),))
    >>> len(cut.points), len(cut.faces), cut.traces[-1]
    (10, 7, (('plane', 0),))
    >>> sorted(map(tuple, cut.points[7:].round(3).tolist()))
    [(0.5, 1.0, 1.0), (1.0, 0.5, 1.0), (1.0, 1.0, 0.5)]
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from fv_vision.geometry import newell_normal, plane_axes, signed_area

__all__ = ["Clipped", "NotClippable", "ON_PLANE", "clip_mesh", "removed_part_vertices"]

#: A point closer than this (metres) to the clipping plane lies on it: kept, never cut.
ON_PLANE = 1e-9

#: Faces and cap loops of less area (square metres) are slivers of the cut, dropped.
_SLIVER = 1e-14

#: Loops closer than this (metres) touch: containment allows it.
_TOUCH = 1e-12

Chain = tuple


class NotClippable(Exception):
    """The clip cannot be traced exactly (the message says why); IfcOpenShell builds it."""


@dataclasses.dataclass(frozen=True)
class Clipped:
    """The part of a mesh on the kept side: points (K, 3), faces, traces, as the input's."""

    points: np.ndarray
    faces: list[list[np.ndarray]]
    traces: list[Chain]


def clip_mesh(
    points: np.ndarray,
    faces: list[list[np.ndarray]],
    traces: list[Chain],
    *,
    origin: np.ndarray,
    normal: np.ndarray,
    cut_chain: Chain,
) -> Clipped:
    """Take away the side of the plane through ``origin`` that unit ``normal`` points to.

    ``points`` on the plane (within :data:`ON_PLANE`) are kept; the vertices taken away are
    dropped; every edge the plane crosses gives one new point, traced ``cut_chain``. A mesh
    wholly on the kept side comes back unchanged (same arrays). Raises :class:`NotClippable`
    where the exact cut is not a plain polygon clip: the plane takes all of the solid, a
    face lies in the plane with the solid on the side taken away, or the faces' loops do not
    pair up along the cut (an open or inconsistently oriented mesh).
    """
    distance = (points - origin) @ normal
    side = np.where(distance > ON_PLANE, 1, np.where(distance < -ON_PLANE, -1, 0))
    if not (side > 0).any():
        return Clipped(points, faces, traces)
    if not (side < 0).any():
        raise NotClippable("the plane takes away the whole solid")
    cut = _Cut(points, distance, side, normal, traces, cut_chain)
    kept_faces: list[list[np.ndarray]] = []
    for face in faces:
        kept_faces.extend(cut.face(face))
    kept_faces.extend(cut.caps())
    return _compact(cut, kept_faces)


def removed_part_vertices(points: np.ndarray, faces, *, origin, normal) -> np.ndarray:
    """(M, 3) the vertices of the part of the mesh on the side ``normal`` points to: the
    points on that side or on the plane, and where the plane crosses the edges."""
    distance = (points - origin) @ normal
    kept = [points[distance >= -ON_PLANE]]
    for face in faces:
        for loop in face:
            following = np.concatenate((loop[1:], loop[:1]))
            a, b = distance[loop], distance[following]
            crossing = ((a > ON_PLANE) & (b < -ON_PLANE)) | ((a < -ON_PLANE) & (b > ON_PLANE))
            if crossing.any():
                kept.append(_crossed(points, distance, loop[crossing], following[crossing]))
    return np.concatenate(kept)


def _crossed(points: np.ndarray, distance: np.ndarray, i, j) -> np.ndarray:
    """Where the plane crosses the edges from ``points[i]`` to ``points[j]`` (indices or
    index arrays), from their signed ``distance``s: (3,) or (N, 3)."""
    share = np.asarray(distance[i] / (distance[i] - distance[j]))[..., None]
    return points[i] + (points[j] - points[i]) * share


class _Cut:
    """One clip in progress: the cut points made so far and the cap's segments."""

    def __init__(self, points, distance, side, normal, traces, cut_chain):
        self.points, self.distance, self.side = points, distance, side
        self.normal = normal
        self.new_points: list[np.ndarray] = []
        self.new_traces: list[Chain] = []
        self.traces, self.cut_chain = traces, cut_chain
        self.on_edge: dict[tuple[int, int], int] = {}
        self.segments: list[tuple[int, int]] = []
        # Face normals by the id of the face's outer loop (the input's arrays, alive
        # throughout the cut).
        self.normals: dict[int, np.ndarray] = {}

    def crossing(self, i: int, j: int) -> int:
        """The index of the cut point on edge (i, j), made once for both of its faces."""
        key = (i, j) if i < j else (j, i)
        index = self.on_edge.get(key)
        if index is None:
            self.new_points.append(_crossed(self.points, self.distance, *key))
            self.new_traces.append(self.cut_chain)
            index = self.on_edge[key] = len(self.points) + len(self.new_points) - 1
        return index

    def face(self, face: list[np.ndarray]) -> list[list[np.ndarray]]:
        """What is kept of one face: none, the face itself, or its pieces."""
        sides = [self.side[loop] for loop in face]
        if not any((s > 0).any() for s in sides):
            if all((s == 0).all() for s in sides) and self._face_normal(face[0]) @ self.normal < 0:
                raise NotClippable(
                    "a face lies in the clipping plane with the solid on the side taken away"
                )
            return [face]
        if not any((s < 0).any() for s in sides):
            chains = self._pieces(face[0])  # only its cut segments count (for the cap)
            self._pair(face[0], chains)
            return []
        chains, whole = [], []
        for loop in face:
            if (self.side[loop] > 0).any():
                chains.extend(self._pieces(loop))
            else:
                whole.append(loop)
        outers = self._pair(face[0], chains)
        return _with_holes(self._axes(face[0]), self._coordinates, outers, whole)

    def _pieces(self, loop: np.ndarray) -> list[list[int]]:
        """The kept runs of a loop, each from where it enters the kept side (a point on the
        plane or a cut point) to where it leaves it; a single point where the loop only
        touches the plane is no run."""
        ring = loop.tolist()
        side = self.side[loop].tolist()
        count = len(ring)
        if min(side) > 0:
            return []
        start = next(k for k in range(count) if side[k] > 0 and side[k - 1] <= 0)
        ring = ring[start:] + ring[:start]
        side = side[start:] + side[:start]
        runs, at = [], 0
        while at < count:
            while at < count and side[at] > 0:
                at += 1
            if at == count:
                break
            first = at
            while at < count and side[at] <= 0:
                at += 1
            run = ring[first:at]
            enter = run[0] if side[first] == 0 else self.crossing(ring[first - 1], run[0])
            leave = run[-1] if side[at - 1] == 0 else self.crossing(run[-1], ring[at % count])
            piece = (
                ([] if enter == run[0] else [enter]) + run + ([] if leave == run[-1] else [leave])
            )
            if len(piece) > 1:
                runs.append(piece)
        return runs

    def _pair(self, outer: np.ndarray, chains: list[list[int]]) -> list[list[int]]:
        """Join the kept runs of one face along the cut into loops; record the cut segments.

        Along the direction ``face normal × plane normal`` the face's kept side lies to the
        left, so the points where runs leave and enter alternate along it: leave, enter,
        leave, enter; each leave is joined to the enter after it.
        """
        if not chains:
            return []
        (a0, a1, a2), (b0, b1, b2) = self._face_normal(outer).tolist(), self.normal.tolist()
        direction = np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))
        if np.linalg.norm(direction) < 1e-9:
            raise NotClippable("a face almost parallel to the clipping plane is cut")
        ends = []
        for number, chain in enumerate(chains):
            ends.append((self._coordinates(chain[-1]) @ direction, 0, number))
            ends.append((self._coordinates(chain[0]) @ direction, 1, number))
        ends.sort()
        if [kind for _, kind, _ in ends] != [0, 1] * len(chains):
            raise NotClippable("the faces' cuts do not pair up (an open or mis-oriented shell)")
        following = {}
        for k in range(0, len(ends), 2):
            leave, enter = chains[ends[k][2]][-1], chains[ends[k + 1][2]][0]
            following[ends[k][2]] = ends[k + 1][2]
            if leave != enter:
                self.segments.append((leave, enter))
        loops, done = [], set()
        for number in range(len(chains)):
            if number in done:
                continue
            loop, at = [], number
            while at not in done:
                done.add(at)
                loop.extend(chains[at])
                at = following[at]
            if at != number:
                raise NotClippable("the faces' cuts do not close (an open shell)")
            loops.append(loop)
        return loops

    def _face_normal(self, outer: np.ndarray) -> np.ndarray:
        """The unit normal of a face of the input, by its outer loop (computed once)."""
        key = id(outer)
        normal = self.normals.get(key)
        if normal is None:
            corners = self.points[outer]
            normal = newell_normal(corners - corners[0])
            length = math.sqrt(float(normal @ normal))
            if not length > 0.0:
                raise NotClippable("a face of zero area (its corners on one line) is cut")
            normal = self.normals[key] = normal / length
        return normal

    def _axes(self, outer: np.ndarray) -> np.ndarray:
        return plane_axes(self._face_normal(outer))

    def _coordinates(self, index: int) -> np.ndarray:
        if index < len(self.points):
            return self.points[index]
        return self.new_points[index - len(self.points)]

    def caps(self) -> list[list[np.ndarray]]:
        """The cap faces on the plane: the cut segments chained into loops, each outer loop
        with the holes it contains, seen from the side taken away (the cap's outside)."""
        neighbours: dict[int, list[int]] = {}
        for a, b in self.segments:
            neighbours.setdefault(a, []).append(b)
            neighbours.setdefault(b, []).append(a)
        if any(len(n) != 2 for n in neighbours.values()):
            raise NotClippable("the cut through the solid is not a simple polygon")
        loops, seen = [], set()
        for begin in neighbours:
            if begin in seen:
                continue
            loop, previous, at = [begin], None, begin
            seen.add(begin)
            while True:
                a, b = neighbours[at]
                step = b if a == previous else a
                if step == begin:
                    break
                loop.append(step)
                seen.add(step)
                previous, at = at, step
            loops.append(loop)
        return _nest(plane_axes(self.normal), self._coordinates, loops)


def _with_holes(axes, coordinates, outers, holes) -> list[list[np.ndarray]]:
    """Faces from the outer loops of a cut face and its loops the cut missed (holes)."""
    flat = [np.array([coordinates(i) @ axes.T for i in loop]) for loop in outers]
    kept = [k for k, corners in enumerate(flat) if abs(signed_area(corners)) > _SLIVER]
    if any(signed_area(flat[k]) < 0 for k in kept):
        raise NotClippable("a cut face turned inside out (a mis-oriented shell)")
    faces = [[np.array(outers[k])] for k in kept]
    for hole in holes:
        ring = shapely.Polygon([coordinates(int(i)) @ axes.T for i in hole])
        home = [
            n
            for n, k in enumerate(kept)
            if len(kept) == 1 or _holds(shapely.Polygon(flat[k]), ring)
        ]
        if not home:
            raise NotClippable("a hole of a cut face lies in none of its pieces")
        faces[home[0]].append(hole)
    return faces


def _holds(outer: shapely.Polygon, inner: shapely.Polygon) -> bool:
    """Whether ``inner`` lies within ``outer``, touching its boundary allowed, and is the
    smaller of the two."""
    return outer.area > inner.area and outer.buffer(_TOUCH).covers(inner)


def _nest(axes, coordinates, loops) -> list[list[np.ndarray]]:
    """Cap faces from closed loops on the plane: a loop inside an odd number of others is a
    hole of the smallest outer loop around it; outers counter-clockwise seen from ``axes``'
    normal, holes clockwise."""
    flat = [np.array([coordinates(i) @ axes.T for i in loop]) for loop in loops]
    areas = [signed_area(corners) for corners in flat]
    keep = [k for k in range(len(loops)) if abs(areas[k]) > _SLIVER]
    polygons = {k: shapely.Polygon(flat[k]) for k in keep}
    # Containment of whole loops: a loop may touch another (a cut through an edge of a void
    # puts a vertex of the void's section on the outer section), so a vertex is no probe.
    inside = {k: [j for j in keep if j != k and _holds(polygons[j], polygons[k])] for k in keep}
    faces: dict[int, list[np.ndarray]] = {}
    holes = []
    for k in keep:
        outer = len(inside[k]) % 2 == 0
        loop = np.array(loops[k])
        if (areas[k] > 0) != outer:
            loop = loop[::-1]
        if outer:
            faces[k] = [loop]
        else:
            holes.append((k, loop))
    for k, loop in holes:
        around = [j for j in inside[k] if j in faces]
        home = min(around, key=lambda j: polygons[j].area)
        faces[home].append(loop)
    return list(faces.values())


def _compact(cut: _Cut, faces: list[list[np.ndarray]]) -> Clipped:
    """The points the kept faces use, in order (original ones first), renumbered."""
    every = np.concatenate([cut.points, np.asarray(cut.new_points).reshape(-1, 3)])
    traces = list(cut.traces) + cut.new_traces
    used = np.zeros(len(every), dtype=bool)
    for face in faces:
        for loop in face:
            used[loop] = True
    renumber = np.cumsum(used) - 1
    return Clipped(
        points=every[used],
        faces=[[renumber[np.asarray(loop)] for loop in face] for face in faces],
        traces=[t for t, u in zip(traces, used.tolist(), strict=True) if u],
    )
