"""The plan guides the measurement: each planned edge re-fitted to the region the camera saw.

A data-driven outline has to guess the corners from a staircase of boundary pixels; on real
plans it guesses wrong (a noggin end that sticks out, near-duplicate vertices, a region that
grew over part of the face). The plan knows the topology. So each planned face loop is taken
through the registration into the depth image, and each of its edges is measured where it
should be seen:

1. the planned loops go into the camera frame; vertices closer than the sensor can separate
   are merged (:func:`fv_bim.match.merge_close`) and vertices where the outline does not turn
   are dropped, since nothing places them along their line;
2. each edge gets a band around its projection, as wide as the registration and a few
   tolerances can move it (:func:`band_width`); the region's boundary pixels in that band
   whose outside neighbour lies on the edge's outward side, and is not a surface in front
   of the face (that is the occluder's edge), are its evidence;
3. a robust line fit: a Hough vote over slopes and offsets picks the best-supported line
   (the one nearest the plan among near-ties, so a parallel board in the band does not
   pull it), then total least squares with the far pixels trimmed (the plan's direction
   when the edge is too short to give one), placed on the true edge with the outline's
   sub-pixel edge model (boundary pixel centres lie ``edge_offset · max(|n_u|, |n_v|)``
   inside it, ``fv_vision.outline``) — or, where the region crept onto a side face seen
   obliquely, at the crease the depth profile across the edge shows (:func:`_creep`);
4. corners where neighbouring fitted edges meet, lifted along their rays onto the
   region's plane refitted clear of its edges, then into the project frame. Corner ``i``
   is the as-built planned vertex ``i``: no assignment is needed; a corner farther from
   its plan than :func:`fv_bim.match.match_gate` is unmeasured.

An edge the camera cannot see is unmeasured, with the reason: ``out of view`` (less than
half of it in the image, or behind the camera), ``occluded`` (something nearer covers it),
``no depth step`` (the surface beyond it is at the same depth, so no boundary exists),
``ragged`` (its pixels wander more than the sensor's lateral noise) or ``not found``. A
corner with an unmeasured edge is unmeasured: never guessed.

Example: a 0.4 m square 1.5 m in front of the camera, seen as a mask.

    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> from fv_vision.camera import Intrinsics
    >>> from fv_bim.results import Registration
    >>> cam = Intrinsics(width=160, height=120, fx=150.0, fy=150.0, ppx=79.5, ppy=59.5)
    >>> square = np.array([[-0.2, -0.2, 1.5], [-0.2, 0.2, 1.5], [0.2, 0.2, 1.5], [0.2, -0.2, 1.5]])
    >>> u, v = np.meshgrid(np.arange(160), np.arange(120))
    >>> mask = (abs(u - 79.5) < 20) & (abs(v - 59.5) < 20)
    >>> region = SimpleNamespace(mask=mask, normal=np.array([0.0, 0.0, -1.0]), d=1.5, rms=0.001)
    >>> face = measure_face(region, [square], intrinsics=cam, registration=Registration(
    ...     matrix=np.eye(4), rms=0.001, residuals={}), tolerance=0.02, noise_px=0.3)
    >>> np.round(face.measured, 3).tolist() == square.tolist(), face.coverage
    (True, 1.0)
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import Counter
from collections.abc import Sequence

import cv2
import numpy as np

from fv_vision.camera import Intrinsics
from fv_vision.filters import MAD_TO_SIGMA
from fv_vision.outline import OutlineOptions

from .match import match_gate, merge_close
from .results import Registration

__all__ = [
    "GuidedEdge",
    "GuidedFace",
    "measure_face",
    "band_width",
    "element_reason",
    "EDGE_REASONS",
]

#: Why an edge is unmeasured; :func:`element_reason` maps them to the pset's reasons.
EDGE_REASONS = ("out of view", "occluded", "no depth step", "ragged", "not found")
#: Half the band searched about a projected edge: this many tolerances (a board built that
#: far off is still found, and FAILs) plus this many registration RMS.
BAND_TOLERANCES = 3.0
BAND_SIGMAS = 3.0
#: Pixels added to the band: the pixel itself and the edge model's half pixel.
BAND_PIXELS = 2.0
#: Vertices closer than this many pixels are one vertex to the sensor.
SEPARATION_PX = 2.0
#: A vertex where the planned outline turns less is no corner: nothing places it on its line.
MIN_TURN_DEG = 10.0
#: An edge's fitted direction may differ from its projection by at most this much.
MAX_EDGE_TURN_DEG = 15.0
#: Share of an edge's sampled length that must have boundary pixels for it to be measured.
MIN_SUPPORT = 0.5
#: Share of an edge's projected length that must lie in the image.
MIN_IN_VIEW = 0.5
#: Fewer boundary pixels than this fit no line.
MIN_PIXELS = 3
#: Edges shorter than this (pixels of evidence along them) keep the plan's direction.
MIN_DIRECTION_SPAN = 8.0
#: Pixels an image border keeps: the region ends there, it is no edge of the face.
BORDER = 1
#: Pixels left out at each end of an edge, where the neighbouring edge's pixels and the
#: cleaning's rounding of the corner lie.
END_TRIM = 4.0
#: Pixels either side of a fitted edge searched for a crease (:func:`_creep`), how far
#: inside the boundary pixels' centres a crease may lie (pixels), the depth (metres) behind
#: the plane beyond which a pixel is on another surface, not the side face, and the least
#: rise (metres) that is a ramp.
CREEP_REACH = 10.0
CREEP_MIN = 0.5
CREEP_CAP = 0.25
CREEP_RISE = 0.008
#: Pixels an edge's neighbourhood keeps out of the plane refit, the fewest pixels that
#: refit needs, and the most it uses (a regular subsample beyond).
INTERIOR_MARGIN = 4
MIN_INTERIOR = 200
MAX_INTERIOR = 20000
#: Metres nearer the camera than the face's plane a surface is in front of it.
NEARER = 0.02
#: Lateral noise allowed for an edge's pixels, one sigma: a digital line's 0.3 px and the
#: depth noise seen across, times this.
RAGGED_SIGMAS = 3.0


@dataclasses.dataclass(frozen=True, eq=False)
class GuidedEdge:
    """One planned edge, from vertex ``start`` of loop ``loop`` to the next vertex.

    length : metres, planned. in_view : share of it inside the image, 0–1. line : the
    fitted edge in the image, ((2,) point, (2,) unit direction) in (u, v) pixels, or None
    when unmeasured; reason : then one of :data:`EDGE_REASONS`. pixels : boundary pixels used.
    """

    loop: int
    start: int
    length: float
    in_view: float
    line: tuple[np.ndarray, np.ndarray] | None
    reason: str | None
    pixels: int = 0

    @property
    def measured(self) -> bool:
        return self.line is not None


@dataclasses.dataclass(frozen=True, eq=False)
class GuidedFace:
    """A planned face measured edge by edge (see the module docstring).

    planned_loops : the planned loops measured, (K, 3) float64 metres, project frame (after
    merging vertices the sensor cannot separate). measured_loops : the same shape, row i the
    as-built planned vertex i, NaN where it is unmeasured. measured_px : (K, 2) (u, v)
    pixels, NaN likewise. edges : every planned edge, loop by loop.
    """

    planned_loops: tuple[np.ndarray, ...]
    measured_loops: tuple[np.ndarray, ...]
    measured_px: tuple[np.ndarray, ...]
    edges: tuple[GuidedEdge, ...]

    @property
    def planned(self) -> np.ndarray:
        """(M, 3) every planned vertex, loop after loop."""
        return np.vstack(self.planned_loops)

    @property
    def measured(self) -> np.ndarray:
        """(M, 3) the as-built vertices, NaN rows where unmeasured."""
        return np.vstack(self.measured_loops)

    @property
    def matched(self) -> np.ndarray:
        """(M,) bool: which planned vertices were measured."""
        return np.all(np.isfinite(self.measured), axis=1)

    @property
    def coverage(self) -> float:
        """Measured planned-edge length (its part in view) over the total planned length."""
        total = sum(edge.length for edge in self.edges)
        seen = sum(edge.length * edge.in_view for edge in self.edges if edge.measured)
        return float(min(1.0, seen / total)) if total > 0 else 0.0

    @property
    def reason(self) -> str | None:
        """Why most of the unmeasured outline is unmeasured (by length), or None."""
        return element_reason(self.edges)

    def loops_seen(self) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """The measured corners of each loop (project frame, and pixels), unmeasured left out."""
        keep = [np.all(np.isfinite(loop), axis=1) for loop in self.measured_loops]
        project = tuple(loop[k] for loop, k in zip(self.measured_loops, keep, strict=True))
        pixels = tuple(loop[k] for loop, k in zip(self.measured_px, keep, strict=True))
        return project, pixels


def element_reason(edges: Sequence[GuidedEdge]) -> str | None:
    """The pset's reason (occluded, out of view, not found) for the longest unmeasured share
    of ``edges``, or None when every edge was measured."""
    weights: Counter[str] = Counter()
    for edge in edges:
        if not edge.measured:
            weights[edge.reason or "not found"] += edge.length
    if not weights:
        return None
    edge_reason = weights.most_common(1)[0][0]
    return {"out of view": "out of view", "occluded": "occluded", "no depth step": "occluded"}.get(
        edge_reason, "not found"
    )


def band_width(tolerance: float, registration_rms: float) -> float:
    """Half the band, metres, searched about a projected planned edge for its pixels."""
    return BAND_TOLERANCES * float(tolerance) + BAND_SIGMAS * float(registration_rms)


def measure_face(
    region,
    loops: Sequence[np.ndarray],
    *,
    intrinsics: Intrinsics,
    registration: Registration,
    tolerance: float,
    noise_px: float,
    depth: np.ndarray | None = None,
) -> GuidedFace:
    """Measure planned face ``loops`` on a grown ``region`` of the depth image, edge by edge.

    region : a :class:`fv_vision.plane.PlaneRegion` (``mask`` (H, W) bool, the plane
    ``normal · p + d = 0`` in the camera frame, ``rms``). loops : the planned outer loop,
    then the holes, each (K, 3) float64 metres, project frame. registration : camera →
    project. tolerance : metres. noise_px : the lateral noise of an edge at this depth,
    pixels, one sigma. depth : the filtered image ((H, W) float64 metres, NaN = no data), to
    tell an occluded edge from one not found. Returns a :class:`GuidedFace`.
    """
    mask = _clean(np.asarray(region.mask, bool))
    normal, d = _interior_plane(region, mask, depth, intrinsics)
    nearer = None if depth is None else _nearer(depth, (normal, d), intrinsics)
    facing = _facing_boundaries(mask, nearer)
    band_m = band_width(tolerance, registration.rms)
    gate = match_gate(tolerance, registration.rms)
    planned_loops, measured_loops, measured_px, edges = [], [], [], []
    for index, loop in enumerate(_simplified(loops, intrinsics, registration)):
        camera = registration.to_camera(loop)
        region_side = _region_side(camera, intrinsics, hole=index > 0)
        loop_edges = []
        for start in range(len(loop)):
            a, b = camera[start], camera[(start + 1) % len(loop)]
            loop_edges.append(
                _measure_edge(
                    index,
                    start,
                    (a, b),
                    region_side,
                    mask=mask,
                    facing=facing,
                    nearer=nearer,
                    depth=depth,
                    plane=(normal, d),
                    intrinsics=intrinsics,
                    band_m=band_m,
                    noise_px=noise_px,
                )
            )
        corners_px = _corners(loop_edges, intrinsics)
        corners = _lift(corners_px, intrinsics, normal, d)
        as_built = registration.to_project(np.nan_to_num(corners))
        far = np.linalg.norm(as_built - loop, axis=1) > gate
        unmeasured = ~np.all(np.isfinite(corners), axis=1) | far
        as_built[unmeasured] = np.nan
        corners_px[unmeasured] = np.nan
        planned_loops.append(loop)
        measured_loops.append(as_built)
        measured_px.append(corners_px)
        edges += loop_edges
    return GuidedFace(
        planned_loops=tuple(planned_loops),
        measured_loops=tuple(measured_loops),
        measured_px=tuple(measured_px),
        edges=tuple(edges),
    )


def _clean(mask: np.ndarray) -> np.ndarray:
    """The region with its one-pixel spurs and notches smoothed, as the outline cleans it."""
    kernel = np.ones((3, 3), np.uint8)
    image = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(image, cv2.MORPH_CLOSE, kernel).astype(bool)


def _interior_plane(region, mask: np.ndarray, depth, intrinsics: Intrinsics):
    """The region's plane refitted clear of its edges, ``(normal, d)`` camera frame: the
    pixels the growth took past a crease lie behind the plane and pull a fit over the whole
    region back. The region's own plane when too few pixels are clear of the edges."""
    normal, d = np.asarray(region.normal, np.float64), float(region.d)
    if depth is None:
        return normal, d
    kernel = np.ones((2 * INTERIOR_MARGIN + 1, 2 * INTERIOR_MARGIN + 1), np.uint8)
    interior = cv2.erode(mask.astype(np.uint8), kernel).astype(bool) & np.isfinite(depth)
    v, u = np.nonzero(interior)
    if len(u) < MIN_INTERIOR:
        return normal, d
    step = max(1, len(u) // MAX_INTERIOR)
    u, v = u[::step], v[::step]
    points = intrinsics.deproject(u.astype(float), v.astype(float), depth[v, u])
    keep = np.ones(len(points), bool)
    for _ in range(2):
        centre = points[keep].mean(axis=0)
        fitted = np.linalg.svd(points[keep] - centre, full_matrices=False)[2][2]
        residual = (points - centre) @ fitted
        spread = MAD_TO_SIGMA * float(np.median(np.abs(residual[keep])))
        keep = np.abs(residual) <= 3.0 * max(spread, 1e-6)
    if fitted @ normal < 0:
        fitted = -fitted
    return fitted, -float(fitted @ centre)


def _facing_boundaries(mask: np.ndarray, nearer: np.ndarray | None) -> dict:
    """For each 4-neighbour step (du, dv), the region pixels whose neighbour that way is off
    the region. Off the image is not off the region (the face may go on beyond the border),
    nor is a ``nearer`` surface ((H, W) bool): where something in front hides the face, the
    boundary is that thing's edge, not the face's."""
    padded = np.pad(mask, 1, constant_values=True)
    hidden = np.pad(np.zeros_like(mask) if nearer is None else nearer, 1)
    height, width = mask.shape
    facing = {}
    for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        window = (slice(1 + dv, 1 + dv + height), slice(1 + du, 1 + du + width))
        facing[(du, dv)] = mask & ~padded[window] & ~hidden[window]
    return facing


def _simplified(
    loops: Sequence[np.ndarray], intrinsics: Intrinsics, registration: Registration
) -> list[np.ndarray]:
    """The planned loops with the vertices the sensor cannot separate merged and the vertices
    that do not turn dropped; loops left with fewer than 3 vertices are left out."""
    focal = 0.5 * (intrinsics.fx + intrinsics.fy)
    out = []
    for loop in loops:
        loop = np.asarray(loop, np.float64)
        depth = float(np.max(np.abs(registration.to_camera(loop)[:, 2])))
        loop = merge_close(loop, SEPARATION_PX * depth / focal)
        loop = _turning(loop)
        if len(loop) >= 3:
            out.append(loop)
    return out


def _turning(loop: np.ndarray) -> np.ndarray:
    """``loop`` without the vertices where it turns less than :data:`MIN_TURN_DEG`."""
    limit = math.sin(math.radians(MIN_TURN_DEG))
    while len(loop) > 3:
        incoming = loop - np.roll(loop, 1, axis=0)
        outgoing = np.roll(loop, -1, axis=0) - loop
        lengths = np.linalg.norm(incoming, axis=1) * np.linalg.norm(outgoing, axis=1)
        sines = np.linalg.norm(np.cross(incoming, outgoing), axis=1) / np.maximum(lengths, 1e-30)
        flattest = int(np.argmin(sines))
        if sines[flattest] >= limit:
            break
        loop = np.delete(loop, flattest, axis=0)
    return loop


def _region_side(camera: np.ndarray, intrinsics: Intrinsics, *, hole: bool) -> float:
    """+1 when the region lies left of each edge's direction in the image, else -1."""
    ahead = camera[:, 2] > 1e-6
    if ahead.sum() < 3:
        return 1.0
    pixels = intrinsics.project(camera[ahead])
    u, v = pixels.T
    area = 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(np.roll(u, -1), v))
    inside_left = 1.0 if area > 0 else -1.0
    return -inside_left if hole else inside_left


def _measure_edge(
    loop: int,
    start: int,
    ends: tuple[np.ndarray, np.ndarray],
    region_side: float,
    *,
    mask,
    facing,
    nearer,
    depth,
    plane,
    intrinsics: Intrinsics,
    band_m: float,
    noise_px: float,
) -> GuidedEdge:
    a, b = ends
    length = float(np.linalg.norm(b - a))

    def unmeasured(reason: str, in_view: float = 0.0) -> GuidedEdge:
        return GuidedEdge(loop, start, length, in_view, None, reason)

    if min(a[2], b[2]) <= 1e-3:
        return unmeasured("out of view")
    pa, pb = intrinsics.project(np.array([a, b]))
    span = float(np.hypot(*(pb - pa)))
    if span < 1e-6:
        return unmeasured("out of view")
    direction = (pb - pa) / span
    left = np.array([-direction[1], direction[0]])
    outward = -region_side * left
    clipped = _clip(pa, direction, span, mask.shape)
    if clipped is None:
        return unmeasured("out of view")
    t0, t1 = clipped
    in_view = (t1 - t0) / span
    if in_view < MIN_IN_VIEW:
        return unmeasured("out of view", in_view)
    focal = 0.5 * (intrinsics.fx + intrinsics.fy)
    band = band_m * focal / float(0.5 * (a[2] + b[2])) + BAND_PIXELS
    trim = min(END_TRIM, 0.25 * (t1 - t0))
    lo, hi = t0 + trim, t1 - trim
    points = _candidates(facing, outward, pa, direction, lo, hi, band)
    line = _fit_line(points, pa, direction, outward, noise_px)
    if isinstance(line, str):
        reason = line
        if reason == "not found":
            reason = _why_unseen(mask, nearer, pa, direction, outward, lo, hi, band)
        return unmeasured(reason, in_view)
    centre, fitted, used = line
    if _support(used, pa, direction, lo, hi) < MIN_SUPPORT:
        # Boundary pixels all along the edge that no line holds: the edge wanders.
        if _support(points, pa, direction, lo, hi) >= MIN_SUPPORT:
            return unmeasured("ragged", in_view)
        reason = _why_unseen(mask, nearer, pa, direction, outward, lo, hi, band)
        return unmeasured(reason, in_view)
    normal = np.array([fitted[1], -fitted[0]])
    if normal @ outward < 0:
        normal = -normal
    creep = (
        None
        if depth is None
        else _creep(depth, plane, intrinsics, centre, fitted, normal, lo, hi, pa, direction)
    )
    if creep is None:
        inset = OutlineOptions().edge_offset * max(abs(normal[0]), abs(normal[1]))
        centre = centre + inset * normal
    else:
        centre = centre - creep * normal
    return GuidedEdge(loop, start, length, in_view, (centre, fitted), None, len(used))


def _creep(depth, plane, intrinsics, centre, fitted, normal, lo, hi, start, direction):
    """How far (pixels) the region crept past a crease onto a side face seen obliquely (a
    plate's underside through an opening, a stud's side seen from an angle): the side face's
    first pixels lie within the depth noise of the plane, so the growth takes them. Across
    the edge the depth behind the plane, the median along the edge, is flat and then rises
    along the side face. A side face square to the plane (a board's) rises at a rate the
    geometry gives (:func:`_side_slope`), so each of its samples past the level places the
    crease, at the sample's own offset (the pixel it rounded to, not the offset it was taken
    for); their median is the crease. Negative when the crease lies beyond the boundary
    pixels' centres. None when there is no ramp (a depth step), the side face is hidden, or
    the crease lies :data:`CREEP_MIN` or more inside the boundary (the region stopped short
    of it: the outline's edge model places that edge)."""
    along = (centre - start) @ direction
    steps = np.arange(lo, hi + 1e-9, 1.0) - along
    offsets = np.arange(-CREEP_REACH, CREEP_REACH + 1e-9, 1.0)
    points = centre + steps[:, None, None] * fitted + offsets[None, :, None] * normal
    height, width = depth.shape
    u, v = np.round(points[..., 0]).astype(int), np.round(points[..., 1]).astype(int)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    z = np.full(u.shape, np.nan)
    z[inside] = depth[v[inside], u[inside]]
    plane_normal, d = plane
    rays = intrinsics.rays(points[..., 0], points[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        behind = z - (-d / (rays @ plane_normal))
    behind[~(np.abs(behind) < CREEP_CAP)] = np.nan
    enough = np.sum(np.isfinite(behind), axis=0) >= max(3, 0.3 * len(steps))
    if not enough.any():
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        profile = np.where(enough, np.nanmedian(behind, axis=0), np.nan)
    flat_part = profile[(offsets >= -4) & (offsets <= -2)]
    if not np.isfinite(flat_part).all():
        return None
    flat = float(np.median(flat_part))
    rise = max(CREEP_RISE, 4.0 * float(np.ptp(flat_part)))
    first = next((i for i in np.flatnonzero(offsets >= -3) if profile[i] > flat + rise), None)
    if first is None:
        return None
    slope = _side_slope(intrinsics, plane, centre, normal)
    if slope is None:
        return None
    # A side face rises a slope a pixel, twice that where the filters and noise steepen it:
    # a steeper step is a depth step onto another surface behind, no side face.
    steepest = 2.0 * slope + rise
    if not profile[first] - profile[first - 1] <= steepest:
        return None
    ramp = [first]
    for i in range(first + 1, min(first + 6, len(offsets))):
        step = profile[i] - profile[i - 1]
        if not np.isfinite(profile[i]) or not 0 < step <= steepest:
            break
        ramp.append(i)
    # Each sample's own offset: the pixel it rounded to, not the offset it was taken for.
    across = (np.stack([u, v], axis=-1) - centre) @ normal
    estimates = across[:, ramp] - (behind[:, ramp] - flat) / slope
    crease = float(np.nanmedian(estimates))
    return -crease if -CREEP_REACH / 2 < crease < CREEP_MIN else None


def _side_slope(intrinsics, plane, centre, normal) -> float | None:
    """Metres behind the plane per pixel outward, along a side face square to the plane at
    the edge through pixel ``centre`` (a board's side): None when such a face is hidden."""
    plane_normal, d = plane
    ray = intrinsics.rays(np.array([centre[0]]), np.array([centre[1]]))[0]
    foot = ray * (-d / float(ray @ plane_normal))
    back = plane_normal if plane_normal @ foot > 0 else -plane_normal
    step = 0.01 * back  # a centimetre back: the rate at the crease, where it is used
    pixels = intrinsics.project(np.array([foot, foot + step]))
    outward = float((pixels[1] - pixels[0]) @ normal)
    if outward <= 0.01:
        return None
    far = intrinsics.rays(np.array([pixels[1][0]]), np.array([pixels[1][1]]))[0]
    behind = float((foot + step)[2] - (-d / float(far @ plane_normal)) * far[2])
    return behind / outward if behind > 0 else None


def _support(points: np.ndarray, start, direction, lo: float, hi: float) -> float:
    """The share of the edge from ``lo`` to ``hi`` (pixels along it) that ``points`` cover."""
    along = (points - start) @ direction
    return np.unique(np.floor(along)).size / max(hi - lo, 1.0)


def _clip(start: np.ndarray, direction: np.ndarray, span: float, shape) -> tuple | None:
    """The part [t0, t1] (pixels from ``start``) of the segment inside the image less
    :data:`BORDER` (Liang–Barsky), or None."""
    height, width = shape
    t0, t1 = 0.0, span
    for origin, step, low, high in (
        (start[0], direction[0], BORDER, width - 1 - BORDER),
        (start[1], direction[1], BORDER, height - 1 - BORDER),
    ):
        if abs(step) < 1e-12:
            if not low <= origin <= high:
                return None
            continue
        first, second = (low - origin) / step, (high - origin) / step
        t0, t1 = max(t0, min(first, second)), min(t1, max(first, second))
    return (t0, t1) if t1 > t0 else None


def _candidates(facing, outward, start, direction, lo, hi, band) -> np.ndarray:
    """(P, 2) (u, v) region pixels within ``band`` of the edge, between ``lo`` and ``hi``
    along it, whose off-region neighbour lies on the edge's outward side."""
    height, width = next(iter(facing.values())).shape
    ends = np.array([start + lo * direction, start + hi * direction])
    low = np.floor(ends.min(axis=0) - band).astype(int)
    high = np.ceil(ends.max(axis=0) + band).astype(int)
    u0, v0 = max(low[0], 0), max(low[1], 0)
    u1, v1 = min(high[0], width - 1), min(high[1], height - 1)
    if u1 < u0 or v1 < v0:
        return np.empty((0, 2))
    window = np.zeros((v1 - v0 + 1, u1 - u0 + 1), bool)
    for (du, dv), boundary in facing.items():
        if du * outward[0] + dv * outward[1] > 0.38:  # within 67.5° of the outward normal
            window |= boundary[v0 : v1 + 1, u0 : u1 + 1]
    v, u = np.nonzero(window)
    points = np.column_stack([u + u0, v + v0]).astype(np.float64)
    rel = points - start
    along, across = rel @ direction, rel @ outward
    keep = (along >= lo) & (along <= hi) & (np.abs(across) <= band)
    return points[keep]


def _fit_line(points, start, direction, outward, noise_px):
    """The robust edge line through ``points``: (centre, unit direction, pixels used), or the
    reason it cannot be fitted ("not found", "ragged")."""
    if len(points) < MIN_PIXELS:
        return "not found"
    rel = points - start
    along, across = rel @ direction, rel @ outward
    used = points[_strongest_line(along, across)]
    if len(used) < MIN_PIXELS:
        return "not found"
    for _ in range(3):
        centre, fitted = _line(used, direction)
        normal = np.array([-fitted[1], fitted[0]])
        residual = (used - centre) @ normal
        spread = MAD_TO_SIGMA * float(np.median(np.abs(residual - np.median(residual))))
        keep = np.abs(residual - np.median(residual)) <= max(1.0, 3.0 * spread)
        if keep.all() or keep.sum() < MIN_PIXELS:
            break
        used = used[keep]
    centre, fitted = _line(used, direction)
    normal = np.array([-fitted[1], fitted[0]])
    residual = (used - centre) @ normal
    if float(np.std(residual)) > RAGGED_SIGMAS * math.hypot(0.3, noise_px):
        return "ragged"
    if abs(float(fitted @ direction)) < math.cos(math.radians(MAX_EDGE_TURN_DEG)):
        return "not found"
    if fitted @ direction < 0:
        fitted = -fitted
    return centre, fitted, used


def _strongest_line(along: np.ndarray, across: np.ndarray) -> np.ndarray:
    """(P,) bool: the pixels on the best-supported line in the band (a Hough vote over
    slopes within :data:`MAX_EDGE_TURN_DEG` and 1-px offsets). Lines with nearly the most
    votes go to the one nearest the planned edge: a parallel edge of another board in the
    band does not pull the fit."""
    middle = 0.5 * float(along.max() + along.min())
    span = float(along.max() - along.min())
    if span < MIN_DIRECTION_SPAN:
        slopes = np.zeros(1)
    else:
        steepest = math.tan(math.radians(MAX_EDGE_TURN_DEG))
        slopes = np.arange(-steepest, steepest + 1e-12, 1.0 / span)
    intercepts = across[None, :] - slopes[:, None] * (along - middle)[None, :]
    low = float(intercepts.min())
    bins = np.floor(intercepts - low).astype(np.int64)
    width = int(bins.max()) + 2
    votes = np.zeros((len(slopes), width))
    np.add.at(votes, (np.repeat(np.arange(len(slopes)), len(along)), bins.ravel()), 1.0)
    votes[:, :-1] += votes[:, 1:]  # two-pixel windows: an edge's pixels straddle a bin
    strong = np.argwhere(votes >= 0.9 * votes.max())
    offsets = low + strong[:, 1] + 1.0
    ends = np.abs(offsets)[:, None] + np.abs(slopes[strong[:, 0]])[:, None] * 0.5 * span
    k, b = strong[int(np.argmin(ends[:, 0]))]
    offset = low + b + 1.0
    return np.abs(across - slopes[k] * (along - middle) - offset) <= 1.5


def _line(points: np.ndarray, planned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares line (centre, unit direction); the planned direction when the
    points span too little along it to give one."""
    centre = points.mean(axis=0)
    along = (points - centre) @ planned
    if float(along.max() - along.min()) < MIN_DIRECTION_SPAN:
        return centre, planned
    du, dv = (points - centre).T
    angle = 0.5 * math.atan2(2.0 * float(du @ dv), float(du @ du - dv @ dv))
    return centre, np.array([math.cos(angle), math.sin(angle)])


def _why_unseen(mask, nearer, start, direction, outward, lo, hi, band) -> str:
    """Why an edge in view shows no boundary: what lies just beyond it, and just inside it."""
    steps = np.arange(lo, hi + 1e-9, 1.0)
    if not len(steps):
        return "not found"
    offsets = np.arange(2.0, max(band, 3.0), 2.0)
    height, width = mask.shape

    def sample(sign: float):
        points = start + steps[:, None, None] * direction + sign * offsets[None, :, None] * outward
        u, v = np.round(points.reshape(-1, 2)).astype(int).T
        ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        return u[ok], v[ok]

    outside, inside = sample(1.0), sample(-1.0)
    if len(outside[0]) and float(mask[outside[1], outside[0]].mean()) > 0.5:
        return "no depth step"
    if nearer is not None:
        for u, v in (inside, outside):
            if len(u) and float(nearer[v, u].mean()) > 0.5:
                return "occluded"
    return "not found"


def _nearer(depth: np.ndarray, plane, intrinsics: Intrinsics) -> np.ndarray:
    """(H, W) bool: pixels whose surface is nearer the camera than the plane by more than
    :data:`NEARER`: something in front of the face."""
    normal, d = plane
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    rays = intrinsics.rays(u.astype(float), v.astype(float))
    with np.errstate(divide="ignore", invalid="ignore"):
        on_plane = -d / (rays @ normal)
        return np.isfinite(depth) & (depth < on_plane - NEARER)


def _corners(edges: Sequence[GuidedEdge], intrinsics: Intrinsics) -> np.ndarray:
    """(K, 2) sub-pixel corners: vertex i where edges i - 1 and i meet; NaN where either is
    unmeasured or they hardly turn."""
    corners = np.full((len(edges), 2), np.nan)
    limit = math.sin(math.radians(MIN_TURN_DEG / 2))
    for i, (before, after) in enumerate(
        zip(np.roll(np.array(edges, object), 1), edges, strict=True)
    ):
        if not (before.measured and after.measured):
            continue
        (c1, t1), (c2, t2) = before.line, after.line
        det = t1[0] * -t2[1] - t1[1] * -t2[0]
        if abs(det) < limit:
            continue
        rhs = c2 - c1
        corners[i] = c1 + (rhs[0] * -t2[1] - rhs[1] * -t2[0]) / det * t1
    height, width = intrinsics.height, intrinsics.width
    outside = ~(
        (corners[:, 0] >= -0.5)
        & (corners[:, 0] <= width - 0.5)
        & (corners[:, 1] >= -0.5)
        & (corners[:, 1] <= height - 0.5)
    )
    corners[outside] = np.nan
    return corners


def _lift(corners_px: np.ndarray, intrinsics: Intrinsics, normal: np.ndarray, d: float):
    """(K, 2) pixels → (K, 3) metres, camera frame, on the plane; NaN rows stay NaN."""
    out = np.full((len(corners_px), 3), np.nan)
    ok = np.all(np.isfinite(corners_px), axis=1)
    if ok.any():
        rays = intrinsics.rays(corners_px[ok, 0], corners_px[ok, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -d / (rays @ normal)
        points = rays * t[:, None]
        points[~(np.isfinite(t) & (t > 0))] = np.nan
        out[ok] = points
    return out
