"""The polygons of a plane region: an outer loop and one loop per opening, in metres.

The paper approximates the grown plane "as a set of polygons" and reports their vertices.
A staircase of boundary pixels is not a polygon a plan can be checked against, so here
each side of the region becomes one straight edge placed with sub-pixel accuracy, and the
corners are where neighbouring edges meet: four for a rectangular frame, five for a
pentagon, and the same for each opening. The steps:

1. clean the mask: a small opening and closing (spurs, flying-pixel fringes, thin notches),
   then keep the seed's 8-connected component;
2. trace the boundary loops (OpenCV): the outer loop and one per hole, leaving out holes
   that enclose less than ``fill_below`` px² (dropouts; an opening is thousands);
3. find the corners: Douglas–Peucker with ``epsilon`` pixels, then, until none is left,
   merge sides shorter than ``min_side``, drop corners turning less than ``min_turn_deg``,
   and remove runs of short sides that are notches, bumps or bevels rather than sides;
4. fit a straight line to the boundary pixels of each side, leaving out the ends near the
   corners (rounded by the cleaning), robust to pixels far off it, and place it where the
   true edge lies (below);
5. intersect neighbouring lines for the sub-pixel corners;
6. lift each corner onto the fitted plane along its camera ray.

Where the edge lies: a mask that holds a pixel when its centre is inside the shape has its
boundary pixel centres (those with a 4-neighbour outside) spread evenly over a band of
width ``max(|n_u|, |n_v|)`` pixels inside an edge of unit normal ``n``, so on average half
of that inside: 0.5 px for an edge along a pixel axis, 0.35 px at 45°. ``edge_offset`` is
that inset for an axis-aligned edge; the move is ``edge_offset * max(|n_u|, |n_v|)``.
A least-squares line through a staircase of few steps (a side near a pixel axis) tilts
towards the steps, up to 1.5 px at its ends; so where the side's pixels are an exact
digital line, the edge is the centre of all lines that digitise to them, and only a noisy
side keeps its least-squares fit moved by that inset. Even so a mask cannot say where
within a pixel an edge along a row, column or diagonal lies: half a pixel either way.

Loops are ordered by the right-hand rule about the plane normal (which points at the
camera): the outer loop runs counter-clockwise as the camera sees it, holes clockwise.
Each loop starts at its corner nearest the image's top-left (smallest ``u + v``); holes are
sorted left to right by their centroids.

Example: a 40 x 20 pixel rectangle.

    >>> mask = np.zeros((40, 60), bool)
    >>> mask[10:30, 10:50] = True
    >>> outer, holes = outline_polygons(mask)
    >>> outer.round(3).tolist(), holes
    ([[9.5, 9.5], [9.5, 29.5], [49.5, 29.5], [49.5, 9.5]], ())
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .camera import Intrinsics
from .errors import FvError, RegionError
from .filters import MAD_TO_SIGMA
from .geometry import signed_area

if TYPE_CHECKING:
    from .plane import PlaneRegion

__all__ = ["FrameOutline", "OutlineOptions", "extract_outline", "outline_polygons"]


@dataclasses.dataclass(frozen=True, eq=False)
class FrameOutline:
    """The outline of one frame face, in the camera frame.

    outer : (K, 3) float64, metres, camera frame, corners on the plane ``normal . p + d = 0``.
    holes : tuple of (M, 3) float64, the same, one per opening.
    outer_px, holes_px : the same corners as (K, 2) / (M, 2) float64 sub-pixel (u, v).
    normal : (3,) float64 unit, camera frame, towards the camera; d : metres; rms : metres,
    the plane fit's residual; seed : (u, v) pixel the region grew from; pixels : the
    region's pixel count. The arrays are copied as float64 and made read-only.
    """

    outer: np.ndarray
    holes: tuple[np.ndarray, ...]
    outer_px: np.ndarray
    holes_px: tuple[np.ndarray, ...]
    normal: np.ndarray
    d: float
    rms: float
    seed: tuple[int, int]
    pixels: int

    def __post_init__(self) -> None:
        def frozen(array, columns: int) -> np.ndarray:
            array = np.array(array, dtype=np.float64).reshape(-1, columns)
            array.setflags(write=False)
            return array

        object.__setattr__(self, "outer", frozen(self.outer, 3))
        object.__setattr__(self, "holes", tuple(frozen(h, 3) for h in self.holes))
        object.__setattr__(self, "outer_px", frozen(self.outer_px, 2))
        object.__setattr__(self, "holes_px", tuple(frozen(h, 2) for h in self.holes_px))
        object.__setattr__(self, "normal", frozen(self.normal, 3)[0])

    def to_json(self) -> dict:
        """The Outline JSON of DESIGN.md: plain lists and numbers, metres, camera frame."""
        return {
            "frame": "camera",
            "units": "m",
            "seed": [int(self.seed[0]), int(self.seed[1])],
            "outer": self.outer.tolist(),
            "holes": [hole.tolist() for hole in self.holes],
            "plane": {
                "normal": [float(c) for c in self.normal],
                "d": float(self.d),
                "rms": float(self.rms),
            },
            "pixels": int(self.pixels),
        }


@dataclasses.dataclass(frozen=True)
class OutlineOptions:
    """How a region's outline is cleaned, traced and cut into straight sides (pixels).

    fill_below : holes that enclose fewer px² are dropouts and are left out (400).
    smooth : radius, pixels, of the square opening and closing (0 for none; 1).
    epsilon : Douglas–Peucker tolerance, pixels; also the reach of the artefact tests (3.0).
    min_side : shorter sides merge into one corner, pixels (8.0).
    min_turn_deg : corners turning less are dropped (15.0).
    corner_margin : boundary pixels this near a corner (plus 5 % of the side) are left out
        of the side's line fit (2.0).
    edge_offset : the mean inset, pixels, of boundary pixel centres inside an axis-aligned
        edge (0.5 for a mask that holds the pixels whose centre is inside).
    min_pixels : a smaller region is refused (100).
    edge_sigmas : the lateral noise of a region's edges is one pixel plus this many plane
        RMS, seen along the rays and across at the region's depth, in pixels (6.0: the ±3σ
        band of the growth's depth test); a boundary run within it of a straight line is one
        edge, so it replaces ``epsilon`` when larger, gaps narrower than it are closed and
        holes thinner than it are no openings. 0 keeps ``epsilon`` (a mask alone).

    Raises :class:`~fv_vision.errors.FvError` naming the first option out of its range.

    Example:
        >>> OutlineOptions(epsilon=2.0).epsilon, OutlineOptions().min_pixels
        (2.0, 100)
    """

    fill_below: int = 400
    smooth: int = 1
    epsilon: float = 3.0
    min_side: float = 8.0
    min_turn_deg: float = 15.0
    corner_margin: float = 2.0
    edge_offset: float = 0.5
    min_pixels: int = 100
    edge_sigmas: float = 6.0

    def __post_init__(self) -> None:
        limits = {
            "fill_below": (0, math.inf),
            "smooth": (0, 50),
            "epsilon": (0.1, 100.0),
            "min_side": (0, math.inf),
            "min_turn_deg": (0, 89.0),
            "corner_margin": (0, math.inf),
            "edge_offset": (0, 1.0),
            "min_pixels": (1, math.inf),
            "edge_sigmas": (0, 100.0),
        }
        for name, (low, high) in limits.items():
            value = getattr(self, name)
            integer = name in ("smooth", "min_pixels")
            ok = isinstance(value, int | np.integer) if integer else isinstance(value, int | float)
            if not ok or not low <= value <= high:
                kind = "an integer" if integer else "a number"
                raise FvError(f"{name}={value!r}: expected {kind} from {low} to {high}.")


def extract_outline(
    region: PlaneRegion,
    intrinsics: Intrinsics,
    *,
    options: OutlineOptions = OutlineOptions(),
) -> FrameOutline:
    """The outline of a grown plane region, its corners lifted onto the region's plane.

    region : a :class:`~fv_vision.plane.PlaneRegion` (mask (H, W) bool; plane ``normal``,
    ``d``; ``seed`` (u, v)). intrinsics : the depth stream's, of size W x H. options : an
    :class:`OutlineOptions`, as for :func:`outline_polygons`. Raises :class:`RegionError` when the region cannot be
    outlined or a corner's ray does not meet the plane in front of the camera.

    Example: a 0.2 m square 1 m in front of the camera.

        >>> from types import SimpleNamespace
        >>> cam = Intrinsics(width=64, height=48, fx=100.0, fy=100.0, ppx=31.5, ppy=23.5)
        >>> mask = np.zeros((48, 64), bool)
        >>> mask[14:34, 22:42] = True
        >>> region = SimpleNamespace(mask=mask, normal=np.array([0.0, 0.0, -1.0]), d=1.0,
        ...                          rms=0.001, seed=(32, 24), pixels=400)
        >>> outline = extract_outline(region, cam)
        >>> outline.outer.round(3).tolist()
        [[-0.1, -0.1, 1.0], [-0.1, 0.1, 1.0], [0.1, 0.1, 1.0], [0.1, -0.1, 1.0]]
    """
    mask = np.asarray(region.mask)
    if mask.shape != intrinsics.shape:
        raise RegionError(
            f"region: the mask has shape {mask.shape}; expected (H, W) = {intrinsics.shape}, "
            "the size of the intrinsics."
        )
    normal = np.asarray(region.normal, np.float64)
    d = float(region.d)
    if normal.shape != (3,) or not np.all(np.isfinite(normal)) or not math.isfinite(d):
        raise RegionError(
            f"region: plane normal {normal.tolist()}, d {d}; expected a finite (3,) normal."
        )
    if abs(np.linalg.norm(normal) - 1.0) > 1e-6:
        raise RegionError(
            f"region: the plane normal has length {np.linalg.norm(normal):.6f}; expected 1."
        )
    tolerance = _lateral_noise(mask, intrinsics, normal, d, float(region.rms), options)
    outer_px, holes_px = outline_polygons(
        mask, seed=tuple(region.seed), options=options, tolerance=tolerance
    )
    return FrameOutline(
        outer=_lift(outer_px, intrinsics, normal, d),
        holes=tuple(_lift(h, intrinsics, normal, d) for h in holes_px),
        outer_px=outer_px,
        holes_px=holes_px,
        normal=normal,
        d=d,
        rms=float(region.rms),
        seed=(int(region.seed[0]), int(region.seed[1])),
        pixels=int(region.pixels),
    )


def outline_polygons(
    mask: np.ndarray,
    *,
    seed: tuple[int, int] | None = None,
    options: OutlineOptions = OutlineOptions(),
    tolerance: float | None = None,
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The sub-pixel corner loops of a region mask: the 2-D part of :func:`extract_outline`.

    mask : (H, W) bool, the region; not modified.
    seed : (u, v); the component holding it is outlined (the nearest one when the seed is
        off the mask, the largest when None).
    options : an :class:`OutlineOptions` (the defaults when not given).
    tolerance : pixels, the lateral noise of the region's edges (see ``edge_sigmas``); the
        Douglas–Peucker tolerance when larger than ``options.epsilon``.

    Returns the outer loop (K, 2) float64 (u, v) and a tuple of hole loops (M, 2); see the
    module docstring for their order. Raises :class:`RegionError` when the mask is not a
    2-D boolean array, is too small, or has no closed outline.
    """
    if not isinstance(options, OutlineOptions):
        raise FvError(f"options is {type(options).__name__}; expected OutlineOptions.")
    image = _validate_mask(mask, seed, options.min_pixels)
    epsilon = max(options.epsilon, 0.0 if tolerance is None else float(tolerance))
    close = max(options.smooth, int(epsilon // RADIUS_DIV))
    cleaned, origin = _clean(
        image, seed, smooth=options.smooth, close=close, min_pixels=options.min_pixels
    )
    loops = [loop + origin for loop in _trace(cleaned, options.fill_below, epsilon)]
    corners = dict(
        epsilon=epsilon,
        reach=3.0 * options.epsilon,
        min_side=options.min_side,
        min_turn=math.radians(options.min_turn_deg),
        corner_margin=options.corner_margin,
        edge_offset=options.edge_offset,
    )
    outer = _loop_corners(loops[0], hole=False, **corners)
    holes = [_loop_corners(loop, hole=True, **corners) for loop in loops[1:]]
    holes = [h for h in holes if h is not None]
    if outer is None:
        raise RegionError(
            "region: its outline has fewer than 3 corners; expected a closed polygon."
        )
    holes.sort(key=lambda h: (round(float(h[:, 0].mean()), 6), float(h[:, 1].mean())))
    return outer, tuple(holes)


def _validate_mask(mask: np.ndarray, seed: tuple[int, int] | None, min_pixels: int) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise RegionError(f"mask: got {mask.dtype} {mask.shape}; expected a (H, W) bool array.")
    if seed is not None:
        u, v = seed
        if not (0 <= u < mask.shape[1] and 0 <= v < mask.shape[0]):
            raise RegionError(f"seed {u},{v}: outside the {mask.shape[1]}x{mask.shape[0]} mask.")
    count = int(np.count_nonzero(mask))
    if count < min_pixels:
        raise RegionError(f"region: {count} pixels; expected at least {min_pixels} to outline.")
    return np.ascontiguousarray(mask).view(np.uint8)


def _clean(image: np.ndarray, seed, *, smooth: int, close: int, min_pixels: int):
    """The region cropped to its bounding box (plus a margin), its gaps up to ``2 close + 1``
    px closed, then opened by ``smooth``, one 8-connected component: ((h, w) uint8 0/1,
    (u0, v0) of the crop)."""
    x, y, w, h = cv2.boundingRect(image)
    margin = max(smooth, close) + 2
    u0, v0 = max(x - margin, 0), max(y - margin, 0)
    u1, v1 = min(x + w + margin, image.shape[1]), min(y + h + margin, image.shape[0])
    region = np.ascontiguousarray(image[v0:v1, u0:u1])
    for radius, operation in ((close, cv2.MORPH_CLOSE), (smooth, cv2.MORPH_OPEN)):
        if radius > 0:
            size = (2 * radius + 1, 2 * radius + 1)
            kernel = cv2.getStructuringElement(cv2.MORPH_RECT, size)
            region = cv2.morphologyEx(region, operation, kernel)
    region = _component(region, None if seed is None else (seed[0] - u0, seed[1] - v0))
    if int(region.sum()) < min_pixels:
        raise RegionError(
            f"region: {int(region.sum())} pixels after cleaning; expected at least {min_pixels}."
        )
    return region, (u0, v0)


def _component(image: np.ndarray, seed) -> np.ndarray:
    """The 8-connected component holding ``seed``, or the nearest to it, or the largest."""
    inside = seed is not None and 0 <= seed[0] < image.shape[1] and 0 <= seed[1] < image.shape[0]
    if inside and image[seed[1], seed[0]]:
        filled = np.zeros((image.shape[0] + 2, image.shape[1] + 2), np.uint8)
        cv2.floodFill(image, filled, seed, 1, flags=8 | (1 << 8) | cv2.FLOODFILL_MASK_ONLY)
        return filled[1:-1, 1:-1]
    count, labels, stats, _ = cv2.connectedComponentsWithStats(image, connectivity=8)
    if count < 2:
        return np.zeros_like(image)
    if seed is None:
        keep = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    else:
        on = np.argwhere(labels > 0)
        nearest = np.argmin((on[:, 1] - seed[0]) ** 2 + (on[:, 0] - seed[1]) ** 2)
        keep = labels[tuple(on[nearest])]
    return (labels == keep).astype(np.uint8)


def _trace(region: np.ndarray, fill_below: float, width: float) -> list[np.ndarray]:
    """Boundary pixel centres of the outer loop, then of each hole: (N, 2) float64 (u, v).

    A hole whose loop encloses less than ``fill_below`` px² is a dropout and is left out.
    """
    contours, hierarchy = cv2.findContours(region, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise RegionError("region: no closed outline was found.")
    outer = [c for c, h in zip(contours, hierarchy[0], strict=True) if h[3] < 0]
    holes = [
        c
        for c, h in zip(contours, hierarchy[0], strict=True)
        if h[3] >= 0 and _resolved(c, fill_below, width)
    ]
    return [c[:, 0, :].astype(np.float64) for c in outer[:1] + holes]


def _resolved(contour: np.ndarray, fill_below: float, width: float) -> bool:
    area = cv2.contourArea(contour)
    return area >= fill_below and 2.0 * area / cv2.arcLength(contour, True) >= width


def _lateral_noise(mask, intrinsics, normal, d, rms, options) -> float:
    """Pixels a straight edge of this region wanders: one pixel plus the depth noise seen across."""
    return 1.0 + options.edge_sigmas * edge_noise_px(mask, intrinsics, normal, d, rms)


def edge_noise_px(
    mask: np.ndarray, intrinsics: Intrinsics, normal: np.ndarray, d: float, rms: float
) -> float:
    """How far, pixels (1 sigma), the depth noise moves a region's edges across the image.

    The plane's RMS ``rms`` (metres) seen across an edge at a pixel's depth and obliquity,
    the median over the region (mask (H, W) bool; plane ``normal . p + d = 0`` in the camera
    frame). 0.0 when the plane is not in front of the camera.
    """
    v, u = np.nonzero(mask[::4, ::4])
    rays = intrinsics.rays(4.0 * u, 4.0 * v)
    along = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -d / along
    cos = np.abs(along) / np.linalg.norm(rays, axis=1)
    ok = np.isfinite(z) & (z > 0)
    if not ok.any() or not math.isfinite(rms):
        return 0.0
    focal = 0.5 * (intrinsics.fx + intrinsics.fy)
    noise_px = rms * focal / (z[ok] * np.maximum(cos[ok], 0.1))
    return float(np.median(noise_px))


# Gaps up to half the tolerance wide are closed: a closing of radius tolerance / 4. Wider
# closings (tolerance / 2) also rounded a frame's inner corners at 3 m (the simulated square's
# Hausdorff rose from 4.6 to 6.3 mm) for no fewer corners on the real frames.
RADIUS_DIV = 4.0
SHORT_K = 8.0


def _loop_corners(
    points: np.ndarray,
    *,
    hole: bool,
    epsilon: float,
    reach: float,
    min_side: float,
    min_turn: float,
    corner_margin: float,
    edge_offset: float,
) -> np.ndarray | None:
    """The sub-pixel corners of one boundary loop, or None when it has fewer than three."""
    if len(points) < 6:
        return None
    corners = _corner_indices(
        points, epsilon=epsilon, min_side=min_side, min_turn=min_turn, corner_margin=corner_margin
    )
    if corners is None:
        return None
    # A side's edge depends only on its two corners: dropping a corner refits two sides.
    fitted: dict[tuple[int, int], tuple] = {}
    fit = functools.partial(
        _fit_edges,
        points,
        hole=hole,
        corner_margin=corner_margin,
        edge_offset=edge_offset,
        fitted=fitted,
    )
    edges = fit(corners)
    # The coarse corners are judged on a few pixels; a corner between two fitted sides that
    # hardly turn (a side face's sliver bending an edge) is no corner of the frame.
    while len(corners) > 3:
        turns = [_turn(edges[i - 1][1], edges[i][1]) for i in range(len(corners))]
        straightest = int(np.argmin(turns))
        if turns[straightest] >= min_turn:
            break
        corners = np.delete(np.asarray(corners), straightest)
        edges = fit(corners)
    # A corner is trusted as far from the coarse one as the cleaning and Douglas–Peucker
    # can put it, and no farther than a small share of its shorter side.
    coarse = points[corners]
    chord = np.hypot(*(_next(coarse) - coarse).T)
    reach = np.minimum(reach, 0.3 * np.minimum(chord, _previous(chord)))
    result = np.array(
        [
            _intersect(edges[i - 1], edges[i], coarse[i], reach=float(reach[i]))
            for i in range(len(corners))
        ]
    )
    return _orient(result, hole=hole)


def _fit_edges(
    points,
    corners,
    *,
    hole: bool,
    corner_margin: float,
    edge_offset: float,
    fitted: dict | None = None,
) -> list:
    """The sub-pixel edge line (point, direction) of each side between consecutive corners.

    ``fitted`` keeps the edges already fitted for this loop, by their (start, end) corners."""
    inside = 1.0 if signed_area(points) > 0 else -1.0
    fitted = {} if fitted is None else fitted
    edges = []
    for i in range(len(corners)):
        key = (int(corners[i]), int(corners[(i + 1) % len(corners)]))
        if key in fitted:
            edges.append(fitted[key])
            continue
        centre, direction, used = _fit_side(points, key[0], key[1], corner_margin)
        # Left of the direction is the loop's inside when its signed area is positive; the
        # region lies inside the outer loop and outside a hole loop.
        outward = inside * np.array([direction[1], -direction[0]])
        if hole:
            outward = -outward
        # The pixels of a digital straight line lie in a band under a pixel wide (a little
        # more about a least-squares line tilted by its steps); noisy sides skip the search.
        residual = (used - centre) @ np.array([-direction[1], direction[0]])
        clean = float(residual.max() - residual.min()) < 1.5
        edge = _digital_edge(used, outward, edge_offset) if clean else None
        if edge is None:
            shift = edge_offset * max(abs(outward[0]), abs(outward[1]))
            edge = (centre + shift * outward, direction)
        fitted[key] = edge
        edges.append(edge)
    return edges


def _turn(first: np.ndarray, second: np.ndarray) -> float:
    """The angle, radians, between two side directions."""
    return float(np.arccos(np.clip(abs(float(first @ second)), 0.0, 1.0)))


def _digital_edge(pixels: np.ndarray, outward: np.ndarray, edge_offset: float):
    """The edge at the centre of all lines that digitise to these boundary pixels, or None.

    A least-squares line through a staircase of few steps tilts towards the steps (a side
    near a pixel axis came out up to 1.5 px off at its ends). Each boundary pixel says the
    edge crosses its column (row, for a steep side) between its centre and its outward
    neighbour's, ``edge_offset ± 0.5`` px out; the lines meeting every such bound form a
    convex set in (slope, offset) whose centroid is the estimate. A noisy side has no such
    line (None): its least-squares fit stands.
    """
    axis = 1 if abs(outward[1]) >= abs(outward[0]) else 0
    sign = 1.0 if outward[axis] > 0 else -1.0
    s = pixels[:, 1 - axis]
    t = sign * pixels[:, axis]
    s0 = float(s.mean())
    x = s - s0
    low, high = t + edge_offset - 0.5, t + edge_offset + 0.5
    # Only the pixels on the convex hull of (s, t) can bind (exact on integer pixels).
    hull = cv2.convexHull(np.stack([s, t], axis=1).astype(np.int32), returnPoints=False)[:, 0]
    # Some line fits when the hull is less than a pixel high along the slope of one of its
    # edges (the least height is met there): a quick no for noisy sides.
    hx, ht = x[hull], t[hull]
    dx, dt = _next(hx) - hx, _next(ht) - ht
    slopes = np.append(dt[dx != 0] / dx[dx != 0], 0.0)
    heights = ht[None, :] - slopes[:, None] * hx[None, :]
    if float((heights.max(axis=1) - heights.min(axis=1)).min()) >= 1.0:
        return None
    centre = _preimage_centre(hx, low[hull], high[hull])
    if centre is None:
        return None
    a, b = centre
    point = np.empty(2)
    point[1 - axis], point[axis] = s0, sign * b
    direction = np.empty(2)
    direction[1 - axis], direction[axis] = 1.0, sign * a
    return point, direction / np.hypot(*direction)


def _preimage_centre(x: np.ndarray, low: np.ndarray, high: np.ndarray):
    """Centroid (a, b) of the lines ``t = a x + b`` with ``low < t <= high`` at every x.

    The set is a convex polygon in (a, b); its corners are where two bounds meet and no
    bound is broken. None when it is empty or flat (the pixels are no digital line).
    """
    ones = np.ones_like(x)
    # Each bound as alpha a + beta b <= gamma; |slope| <= 1.5 keeps the set closed.
    alpha = np.concatenate([-x, x, [1.0, -1.0]])
    beta = np.concatenate([-ones, ones, [0.0, 0.0]])
    gamma = np.concatenate([-low, high, [1.5, 1.5]])
    # Every pair of bounds, both ways round (a corner found twice adds no area).
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.outer(alpha, beta) - np.outer(beta, alpha)
        a = (np.outer(gamma, beta) - np.outer(beta, gamma)) / det
        b = (np.outer(alpha, gamma) - np.outer(gamma, alpha)) / det
    ok = np.abs(det) > 1e-12
    a, b = a[ok], b[ok]
    inside = np.all(np.outer(a, alpha) + np.outer(b, beta) <= gamma + 1e-9, axis=1)
    corners = np.stack([a[inside], b[inside]], axis=1)
    if len(corners) < 3:
        return None
    mean = corners.mean(axis=0)
    corners = corners[np.argsort(np.arctan2(*(corners - mean).T[::-1]))]
    cross = corners[:, 0] * _next(corners[:, 1]) - _next(corners[:, 0]) * corners[:, 1]
    area = cross.sum() / 2
    if area < 1e-9:
        return None
    return ((corners + _next(corners)) * cross[:, None]).sum(axis=0) / (6 * area)


def _corner_indices(
    points: np.ndarray, *, epsilon: float, min_side: float, min_turn: float, corner_margin: float
):
    """Indices into the loop of its corners, deterministic, in loop order; None if < 3."""
    approx = cv2.approxPolyDP(points.astype(np.int32).reshape(-1, 1, 2), epsilon, True)[:, 0, :]
    # Each vertex approxPolyDP kept is a loop pixel; take the first place the loop visits it
    # (np.unique gives each pixel's first index).
    keys, first = np.unique(_pixel_keys(points), return_index=True)
    idx = sorted(set(first[np.searchsorted(keys, _pixel_keys(approx))].tolist()))
    while len(idx) >= 3:
        merged = _drop_flattest(points, idx, min_turn=min_turn)
        if merged is None:
            merged = _merge_artefact(
                points, idx, epsilon=epsilon, min_turn=min_turn, corner_margin=corner_margin
            )
        if merged is None:
            merged = _merge_shortest(points, idx, min_side=min_side)
        if merged is None:
            return idx
        idx = merged
    return None


def _pixel_keys(pixels: np.ndarray) -> np.ndarray:
    """One int64 per (u, v) pixel (non-negative whole numbers below 2**31)."""
    pixels = np.asarray(pixels, np.int64)
    return (pixels[:, 0] << 32) | pixels[:, 1]


def _drop_flattest(points: np.ndarray, idx: list[int], *, min_turn: float):
    """Drop the corner turning least if it turns less than ``min_turn``; None if none does."""
    p = points[idx]
    side = _next(p) - p
    incoming = _previous(side)
    cross = incoming[:, 0] * side[:, 1] - incoming[:, 1] * side[:, 0]
    turn = np.abs(np.arctan2(cross, (incoming * side).sum(axis=1)))
    flattest = int(np.argmin(turn))
    if turn[flattest] < min_turn:
        return idx[:flattest] + idx[flattest + 1 :]
    return None


def _merge_shortest(points: np.ndarray, idx: list[int], *, min_side: float):
    """Merge the shortest side into one corner if shorter than ``min_side``; None if none is."""
    p = points[idx]
    length = np.hypot(*(_next(p) - p).T)
    shortest = int(np.argmin(length))
    if length[shortest] < min_side:
        a, b = idx[shortest], idx[(shortest + 1) % len(idx)]
        return sorted(set(idx) - {a, b} | {_arc_middle(a, b, len(points))})
    return None


def _merge_artefact(
    points: np.ndarray, idx: list[int], *, epsilon: float, min_turn: float, corner_margin: float
):
    """Remove a run of short sides that is no part of the shape; None when there is none.

    Sides up to ``8 epsilon`` long are short. A run of them is judged by the lines fitted
    to the long sides on either end: between two sides on one line it is a notch or bump
    (dropouts or flying pixels on an edge) and all its corners go; where the long sides
    meet and the run lies within ``epsilon`` of their lines it is a bevel (Douglas–Peucker
    cuts an obtuse corner when its first split lands a few pixels off it) and becomes
    their corner. Runs are tried shortest first.
    """
    n, k = len(points), len(idx)
    p = points[idx]
    length = np.hypot(*(_next(p) - p).T)
    short = length <= SHORT_K * epsilon
    if short.all() or not short.any():
        return None
    start = int(np.argmin(short))
    runs, current = [], []
    for side in ((start + j) % k for j in range(k)):
        if short[side]:
            current.append(side)
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    runs.sort(key=lambda run: (float(length[run].sum()), run[0]))
    for run in runs:
        first, last = run[0], run[-1]
        before_side, after_side = (first - 1) % k, (last + 1) % k
        if before_side == after_side:
            continue
        before = _fit_side(points, idx[before_side], idx[first], corner_margin)[:2]
        after = _fit_side(points, idx[after_side], idx[(after_side + 1) % k], corner_margin)[:2]
        a, b = idx[first], idx[after_side]
        gone = {idx[(first + j) % k] for j in range(len(run) + 1)}
        angle = math.acos(min(1.0, abs(float(before[1] @ after[1]))))
        if angle < min_turn:
            if _distance(after[0][None], before)[0] <= epsilon:
                return sorted(set(idx) - gone)
            continue
        arc = np.arange(a, a + (b - a) % n + 1) % n
        off = np.minimum(_distance(points[arc], before), _distance(points[arc], after))
        if float(off.max()) <= epsilon:
            corner = _intersect(before, after, points[_arc_middle(a, b, n)])
            nearest = int(arc[np.argmin(np.hypot(*(points[arc] - corner).T))])
            return sorted(set(idx) - gone | {nearest})
    return None


def _arc_middle(a: int, b: int, n: int) -> int:
    return (a + ((b - a) % n) // 2) % n


def _distance(points: np.ndarray, line) -> np.ndarray:
    centre, direction = line
    return np.abs((points - centre) @ np.array([-direction[1], direction[0]]))


def _fit_side(points: np.ndarray, start: int, end: int, margin: float):
    """Total least squares line through one side's boundary pixels.

    Returns (centre, unit direction along the loop, the (P, 2) pixels the fit kept).
    """
    n = len(points)
    arc = points[np.arange(start, start + (end - start) % n + 1) % n]
    trim = int(math.ceil(margin + 0.05 * len(arc)))
    if len(arc) - 2 * trim >= 3:
        arc = arc[trim:-trim]
    else:
        third = len(arc) // 3
        arc = arc[third : len(arc) - third] if len(arc) - 2 * third >= 2 else arc
    centre, direction = _tls(arc)
    # One robust refit: flying pixels and notches stand far off the line.
    residual = (arc - centre) @ np.array([-direction[1], direction[0]])
    if np.abs(residual).max() > 1.0:
        deviation = np.abs(residual - np.median(residual))
        keep = deviation <= max(1.0, 3.0 * MAD_TO_SIGMA * float(np.median(deviation)))
        if keep.sum() >= 2:
            arc = arc[keep]
            centre, direction = _tls(arc)
    # Keep the loop's direction of travel.
    if float((arc[-1] - arc[0]) @ direction) < 0:
        direction = -direction
    return centre, direction, arc


def _tls(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares line: (centre, unit direction), from the 2x2 scatter in closed form."""
    centre = points.mean(axis=0)
    du, dv = (points - centre).T
    angle = 0.5 * math.atan2(2.0 * float(du @ dv), float(du @ du - dv @ dv))
    return centre, np.array([math.cos(angle), math.sin(angle)])


def _intersect(first, second, near: np.ndarray, *, reach: float = math.inf) -> np.ndarray:
    """Where two lines (centre, unit direction) meet, if within ``reach`` of ``near``.

    Otherwise (nearly parallel lines, or a short side whose line extrapolates wildly) the
    mid-point of the two lines where they pass ``near``, the coarse corner.
    """
    (c1, t1), (c2, t2) = first, second
    det = t1[0] * (-t2[1]) - t1[1] * (-t2[0])
    if abs(det) > 1e-3:
        rhs = c2 - c1
        corner = c1 + (rhs[0] * (-t2[1]) - rhs[1] * (-t2[0])) / det * t1
        if math.dist(corner, near) <= reach:
            return corner
    on1 = c1 + ((near - c1) @ t1) * t1
    on2 = c2 + ((near - c2) @ t2) * t2
    return (on1 + on2) / 2


def _next(values: np.ndarray) -> np.ndarray:
    """The next element of a closed loop at each place (np.roll by -1, without its cost)."""
    return np.concatenate((values[1:], values[:1]))


def _previous(values: np.ndarray) -> np.ndarray:
    return np.concatenate((values[-1:], values[:-1]))


def _orient(corners: np.ndarray, *, hole: bool) -> np.ndarray:
    # In (u, v) with v down a negative shoelace area is counter-clockwise as the camera sees
    # it: the right-hand rule then gives the normal pointing at the camera.
    if (signed_area(corners) > 0) != hole:
        corners = corners[::-1]
    first = int(np.lexsort((corners[:, 0], np.round(corners.sum(axis=1), 6)))[0])
    return np.ascontiguousarray(np.roll(corners, -first, axis=0), dtype=np.float64)


def _lift(
    corners_px: np.ndarray, intrinsics: Intrinsics, normal: np.ndarray, d: float
) -> np.ndarray:
    """Corners (K, 2) (u, v) → (K, 3) metres, camera frame, where their rays meet the plane."""
    rays = intrinsics.rays(corners_px[:, 0], corners_px[:, 1])
    along = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -d / along
    if not np.all(np.isfinite(t) & (t > 0)):
        raise RegionError(
            "region: a corner's camera ray does not meet the plane in front of the camera."
        )
    return rays * t[:, None]
