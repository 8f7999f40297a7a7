"""Grow the plane of a frame's face from one seed pixel of a depth image.

This is the paper's plane extraction, done on the depth image itself rather than on a point
cloud: start from a plane fitted around the seed, take every pixel whose surface normal is
within ``max_angle_deg`` of the plane's and whose depth is within ``k`` sigma of the plane
along its camera ray, keep the connected piece that holds the seed, refit the plane to it,
and repeat until the region stops changing.

Every threshold is derived from the depth camera's noise, which grows with the square of
the depth: ``sigma(z) = sensor.depth_rms(z, fx)`` for one frame, times a noise scale that is
measured in the image, around the seed and on the region (a filtered image of 30 frames is
about three times quieter than one frame; one frame of a far, textureless wall can be twice
as noisy as the model). So the same settings separate a board from a wall 0.1 m behind it
at 1 m and at 3 m, on one frame or on thirty. The angle test widens on noisy images to three
times the normals' own noise, so it does not cut a wall into islands.

Real D4xx images have holes and flying pixels. The connected piece is found with holes of
up to ``2 * gap`` pixels bridged (the mask itself never holds a pixel without depth), and
normals are smoothed over a small window, so isolated bad pixels do not stop the growth.
Pixels at the region's edges whose normals are smeared by that window are given back when
their depth lies on the plane.

A seed on an edge, a strip beside an occlusion shadow or a pixel without depth moves to the
surface that holds a good share of the pixels around it, and says so. The grown region is
then checked to be one plane (:func:`planarity`): a region over a crease, a step or a curved
thing is named with its figure, as a warning or, with ``strict=True``, a refusal.

For speed, a coarse pass on every third pixel with the depth test alone fits the plane to
the whole face and bounds the region (it also shows how thin the boards are, which sets the
normal window); normals and the full-size passes are computed inside
that box only (over the whole image if the region reaches the box's side). See
``docs/filters.md`` for the steps and their measurements.

Example: a 100 x 80 pixel panel turned 30 degrees, in front of a wall 2.5 m away.

    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=160, height=120, fx=100.0, fy=100.0, ppx=80.0, ppy=60.0)
    >>> normal = np.array([np.sin(np.radians(30)), 0.0, -np.cos(np.radians(30))])
    >>> rays = cam.rays(*np.meshgrid(np.arange(160.0), np.arange(120.0)))
    >>> depth = np.full((120, 160), 2.5)
    >>> depth[20:100, 30:130] = 1.3 / -(rays[20:100, 30:130] @ normal)
    >>> region = grow_plane(depth, cam, (80, 60))
    >>> region.pixels, region.touches_border
    (8000, False)
    >>> (np.round(region.normal, 6) + 0.0).tolist(), round(region.d, 6)
    ([0.5, 0.0, -0.866025], 1.3)
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import cv2
import numpy as np

from .camera import D455, Intrinsics, StereoSensor
from .errors import FvWarning, RegionError, SeedError
from .filters import MAD_TO_SIGMA, _check_image

__all__ = ["PlaneRegion", "grow_plane", "fit_plane", "planarity"]


@dataclasses.dataclass(frozen=True, eq=False)
class PlaneRegion:
    """The pixels of one plane grown from a seed, and the plane fitted to them.

    mask : (H, W) bool, pixels on the plane, connected to the seed (holes bridged); never a
        pixel without depth.
    normal : (3,) float64 unit, camera frame, pointing towards the camera (normal[2] < 0).
    d : metres; the plane is ``normal . p + d = 0``, so d > 0 for a plane in front.
    rms : metres, RMS orthogonal distance of the region's points to the plane.
    seed : (u, v) pixel actually used: the requested one, or the nearest pixel of the
        surface most pixels around it belong to (see :func:`grow_plane`).
    pixels : mask.sum().
    touches_border : the region comes within ``gap`` pixels of the image border, so the
        surface may go on beyond it and its outline may be cut.
    noise : the noise scale the thresholds used, a multiple of the sensor's one-frame sigma.
    requested_seed : (u, v) pixel given to :func:`grow_plane`; differs from ``seed`` when the
        seed moved.
    """

    mask: np.ndarray
    normal: np.ndarray
    d: float
    rms: float
    seed: tuple[int, int]
    pixels: int
    touches_border: bool
    noise: float = 1.0
    requested_seed: tuple[int, int] | None = None

    @property
    def seed_moved(self) -> bool:
        return self.requested_seed is not None and tuple(self.requested_seed) != self.seed


def grow_plane(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    seed: tuple[int, int],
    *,
    sensor: StereoSensor = D455,
    k: float = 3.0,
    max_angle_deg: float = 30.0,
    noise: float | None = None,
    gap: int = 3,
    snap: int = 5,
    normal_radius: int = 2,
    max_iterations: int = 12,
    strict: bool = False,
) -> PlaneRegion:
    """The plane region that holds ``seed``, grown over a filtered depth image.

    depth : (H, W) float64, metres, NaN where no data (the size of ``intrinsics``). Not modified.
    seed : (u, v) pixel = (column, row). The pixels with depth within ``snap`` pixels of it
        are cut into surfaces at depth jumps (and the pixels beside a jump dropped); a seed
        that is not on the largest of them (it has no depth, or it is on an edge, a thin strip
        or beside an occlusion shadow) moves to that surface's nearest pixel, with a warning,
        so that seeds a few pixels apart grow the same region.
        :class:`~fv_vision.errors.SeedError` if there is no depth near it or the seed is
        outside the image.
    sensor : sets sigma(z) = ``sensor.depth_rms(z, intrinsics.fx)``, metres.
    k : a pixel is on the plane when its depth is within ``k * noise * sigma(z)`` of the
        plane's along its ray ...
    max_angle_deg : ... and its normal (from a window of ``4 normal_radius + 1`` pixels) is
        within this angle of the plane's.
    noise : the image's noise as a multiple of the one-frame sigma; when None it is measured
        around the seed and on the region (robustly), and clamped to [0.2, 3].
    gap : holes (no depth) up to ``2 gap`` pixels wide do not split the region.
    max_iterations : refits at most; growth stops earlier when the region settles (changes
        by 0.5 % or less).
    strict : a region that is not one plane (see below) is a
        :class:`~fv_vision.errors.RegionError` instead of a warning.

    Warns :class:`~fv_vision.errors.FvWarning` when the region touches the image border, and
    when it is not one plane: its residuals about the plane split into two planes (a region
    straddling a crease, a step) or follow a curve (a cable, a mug), by more than the noise
    allows (see :func:`planarity`).
    Raises :class:`~fv_vision.errors.RegionError` when no plane can be fitted at the seed.
    """
    z = _check_image(depth, intrinsics)
    _check_options(k, max_angle_deg, noise, gap, snap, normal_radius, max_iterations)
    requested = _check_seed(z, seed)
    seed = _place_seed(z, requested, snap)
    image = _DepthView.whole(z, intrinsics, sensor, normal_radius)
    try:
        start = _start(image, seed, k, noise, gap, max_iterations)
        region = _grow_first(
            image, seed, start, normal_radius, k, max_angle_deg, noise, gap, max_iterations
        )
    except RegionError as error:
        if seed == requested:
            raise
        raise RegionError(
            f"{error} (seed {requested[0]},{requested[1]} was moved to {seed[0]},{seed[1]}.)"
        ) from None
    region = dataclasses.replace(region, requested_seed=requested)
    _judge_planarity(z, intrinsics, region, sensor, strict)
    if region.touches_border:
        warnings.warn(
            f"seed ({seed[0]}, {seed[1]}): the plane region reaches the image border; its "
            "outline may be cut.",
            FvWarning,
            stacklevel=2,
        )
    return region


def _place_seed(z: np.ndarray, requested: tuple[int, int], snap: int) -> tuple[int, int]:
    """:func:`_snap_seed`, with a warning naming both pixels when the seed moves."""
    seed = _snap_seed(z, requested, snap)
    if seed != requested:
        reason = "has no depth" if np.isnan(z[requested[1], requested[0]]) else "is on a depth edge"
        warnings.warn(
            f"seed {requested[0]},{requested[1]} {reason}; grown from {seed[0]},{seed[1]} "
            "instead, on the surface most pixels around it belong to.",
            FvWarning,
            stacklevel=3,
        )
    return seed


def _judge_planarity(z, intrinsics, region: PlaneRegion, sensor, strict: bool) -> None:
    """Warn, or refuse when ``strict``, when the region is not one plane."""
    problem = planarity(z, intrinsics, region, sensor=sensor)
    if problem is None:
        return
    u, v = region.seed
    message = f"seed ({u}, {v}): the region is not one plane: {problem}."
    if strict:
        raise RegionError(message + " Pick a seed inside one flat surface.")
    warnings.warn(message, FvWarning, stacklevel=3)


def _grow_first(image, seed, start, normal_radius, k, max_angle_deg, noise, gap, max_iterations):
    """The region grown with the widest normal window that fits across its boards."""
    options = dict(k=k, max_angle_deg=max_angle_deg, adapt=noise is None, gap=gap)
    # A normal window as wide as the boards smears every normal on them (a 38 mm stud is
    # 7 px wide at 2.2 m): two windows must fit across. The coarse region already shows the
    # boards' width (a little wider than the grown region's), so clearly thin boards start
    # with a smaller window, sparing a full-size growth.
    coarse_width = _thickness(start.coarse) * start.factor if start.coarse.any() else math.inf
    while normal_radius > 1 and coarse_width < _CLEARLY_THIN * 2 * (4 * normal_radius + 1):
        normal_radius -= 1
    image = dataclasses.replace(image, radius=normal_radius)
    region = _grow_at_radius(image, seed, start, max_iterations=max_iterations, **options)
    # The grown region decides: grow again with smaller windows until two fit across.
    # The seed's plane and the coarse pass do not depend on the window; they are kept.
    while normal_radius > 1 and _thickness(region.mask) < 2 * (4 * normal_radius + 1):
        normal_radius -= 1
        image = dataclasses.replace(image, radius=normal_radius)
        region = _grow_at_radius(image, seed, start, max_iterations=max_iterations, **options)
    return region


def _thickness(mask: np.ndarray) -> float:
    """The typical width of the region's boards, pixels: twice its area over its rim.

    A strip w pixels wide has two rim pixels per w pixels of area, whatever its length, and
    the junctions of a frame's boards hardly change the ratio (unlike a largest inscribed
    circle, which a corner inflates).
    """
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    inside = np.pad(mask[y : y + h, x : x + w], 1).view(np.uint8)
    rim = np.count_nonzero(inside & ~cv2.erode(inside, _CROSS).astype(bool))
    return 2.0 * np.count_nonzero(inside) / max(rim, 1)


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))

# Boards whose coarse region is narrower than this share of two normal windows are thin for
# that window without growing it: on the bench scenes the coarse width is 0-20 % above the
# grown one, so 0.8 leaves the borderline cases to the grown region.
_CLEARLY_THIN = 0.8


@dataclasses.dataclass(frozen=True, eq=False)
class _Start:
    """What the growth starts from, whatever the normal window: the coarse pass's result."""

    coarse: np.ndarray  # (h, w) bool on the coarse grid
    factor: int  # image pixels from one coarse pixel to the next
    normal: np.ndarray
    offset: float
    scale: float  # the noise scale, one-frame sigmas
    seed_plane: tuple[np.ndarray, float]  # the seed window's (normal, d), before the coarse pass


def _start(
    image: _DepthView, seed: tuple[int, int], k: float, noise: float | None, gap: int, iterations
) -> _Start:
    """The seed window's plane, refined and bounded by the coarse pass."""
    normal, offset, measured = _fit_seed_window(image, seed, k)
    seed_plane = normal, offset
    scale = _clamp_noise(measured) if noise is None else float(noise)
    # The seed window's plane is only good near the seed: the coarse pass takes at least the
    # one-frame sigma, so that a refit on a large region replaces it.
    coarse, normal, offset, factor, spread = _coarse_region(
        image, seed, normal, offset, k * max(scale, 1.0), gap, iterations
    )
    if noise is None:
        scale = _clamp_noise(max(measured, spread))
    return _Start(coarse, factor, normal, offset, scale, seed_plane)


def _grow_at_radius(
    image: _DepthView,
    seed: tuple[int, int],
    start: _Start,
    *,
    k: float,
    max_angle_deg: float,
    adapt: bool,
    gap: int,
    max_iterations: int,
) -> PlaneRegion:
    """One growth with normals from windows of ``4 image.radius + 1`` pixels."""
    angle = max(max_angle_deg, _normal_noise_deg(image, seed, start.scale))
    settings = _Growth(
        k=k,
        scale=start.scale,
        cos_max=math.cos(math.radians(angle)),
        gap=gap,
        max_iterations=max_iterations,
        loose_first=start.factor == 1,  # else the coarse pass has fitted the plane to the region
        adapt=adapt,
    )
    margin = start.factor + 2 * image.reach + gap + 2
    box = _bounding_box(start.coarse, start.factor, seed, margin)
    scene = image.crop(box)
    grown = _grow_from_start(scene, seed, start, settings)
    if grown is not None and scene is not image and scene.cut(grown[0], gap + 1):
        # The region reached the box's side: grow on over the whole image, from the plane
        # and noise the box's region settled on (or, when that plane has left the seed,
        # from the start again).
        scene = image
        _, normal, offset, scale = grown
        steady = dataclasses.replace(settings, scale=scale, loose_first=False)
        grown = _grow(scene, seed, normal, offset, steady) or _grow_from_start(
            scene, seed, start, settings
        )
    if grown is None or not grown[0].any():
        raise RegionError(
            f"seed ({seed[0]}, {seed[1]}): no plane grows from it; pick a pixel inside a flat "
            "surface."
        )
    mask, normal, offset, scale = grown
    normal, offset, rms = scene.fit(mask)
    mask = scene.paste(mask)
    touches = _touches_border(mask, gap)
    return PlaneRegion(
        mask=mask,
        normal=normal,
        d=offset,
        rms=rms,
        seed=seed,
        pixels=np.count_nonzero(mask),
        touches_border=touches,
        noise=scale,
    )


def _grow_from_start(scene: _DepthView, seed, start: _Start, settings: _Growth):
    """:func:`_grow` from the coarse pass's plane, or, when that plane has left the seed
    (a coarse region that crept over a bent wall turned it by degrees), from the seed
    window's."""
    return _grow(scene, seed, start.normal, start.offset, settings) or _grow(
        scene, seed, *start.seed_plane, settings
    )


@dataclasses.dataclass(frozen=True)
class _Growth:
    """The thresholds of the growing passes."""

    k: float
    scale: float  # the image's noise, in one-frame sigmas
    cos_max: float  # of the largest angle between a pixel's normal and the plane's
    gap: int
    max_iterations: int
    loose_first: bool  # the first pass takes at least the one-frame sigma
    adapt: bool  # the noise scale is measured (it may grow with the region)


def _grow(
    scene: _DepthView, seed: tuple[int, int], normal: np.ndarray, offset: float, settings: _Growth
) -> tuple[np.ndarray, np.ndarray, float, float] | None:
    """Grow, refit and repeat inside ``scene``: (mask, normal, d, noise scale), or None."""
    local = scene.local(seed)
    mask = None
    scale = settings.scale
    facing_normal = facing = None
    for iteration in range(settings.max_iterations):
        loose = iteration == 0 and settings.loose_first
        sigmas = settings.k * (max(scale, 1.0) if loose else scale)
        # The angle test is tens of degrees wide: a refit that turns the plane by less than
        # a degree leaves it as it was.
        if facing is None or abs(float(normal @ facing_normal)) < _REUSE_FACING_COS:
            facing_normal, facing = normal, scene.facing(normal, settings.cos_max)
        candidates = scene.on_plane(normal, offset, sigmas) & facing
        grown = _seed_component(candidates, scene.bridgeable, local, settings.gap)
        if _collapsed(grown, mask):
            break
        if mask is not None and np.count_nonzero(grown ^ mask) <= _SETTLED * grown.sum():
            mask = grown  # settled: the plane fitted to the last region stands
            break
        mask = grown
        before = normal, offset
        normal, offset, _ = scene.fit(mask, at_most=_STEERING_POINTS)
        if settings.adapt:
            # The full-size region can show more noise than the coarse one (a wall's far end).
            scale = _clamp_noise(max(scale, scene.noise_scale(mask, normal, offset)))
        if iteration > 0 and scene.plane_shift(mask, before, (normal, offset)) < _STEADY * sigmas:
            # The refit moved the plane by a small share of the band it takes pixels in,
            # anywhere on the region: the next pass would differ only at the band's edges
            # (a grazing floor creeps on by a few per cent a pass, for ten passes).
            break
    if mask is None:
        return None
    on_plane = scene.on_plane(normal, offset, settings.k * scale)
    mask = _complete_edges(mask, on_plane, scene, local, settings.gap)
    return mask, normal, offset, scale


def planarity(
    depth: np.ndarray, intrinsics: Intrinsics, region: PlaneRegion, *, sensor: StereoSensor = D455
) -> str | None:
    """Why ``region`` is not one plane, as a phrase with the figure, or None if it is one.

    The residuals of the region's pixels about its plane, in one-frame sigmas of the sensor
    at each pixel's depth, are explained by two models: a quadratic in the plane's own
    coordinates (a curved surface) and two planes (a crease or a step; the pixels go to the
    nearer one, a few times over). A model counts when what it explains stands well above
    what it leaves (the noise): two planes apart by ``_SPLIT_SIGMAS`` times that noise, or a
    curve whose sag is ``_CURVE_SIGMAS`` times it; and in either case by at least
    ``_STRUCTURE_FLOOR`` one-frame sigmas, which real D4xx surfaces stay within (their
    calibration bends a flat wall by about one sigma).

    depth : (H, W) float64 metres, NaN = no data, the image the region grew on.
    """
    index = np.flatnonzero(region.mask)
    if len(index) < _PLANARITY_LEAST:
        return None
    index = index[:: max(1, len(index) // _PLANARITY_POINTS)]
    rows, cols = np.divmod(index, intrinsics.width)
    z = depth.reshape(-1)[index]
    points = intrinsics.deproject(cols.astype(float), rows.astype(float), z)
    across = _apply(points, region.normal)
    # A depth error moves a point along its ray: its share across the plane counts.
    sigma = _one_frame_sigma(sensor, z, intrinsics.fx) * np.abs(across / z)
    residual = (across + region.d) / sigma
    # Two planes ``g`` apart, a crease or a curve of that size leave at least about 0.29 g
    # (a ramp's RMS, g / sqrt(12)) about one plane: residuals quieter than a quarter of the
    # floor hold nothing the check could report (a filtered capture of a flat face).
    if float(np.sqrt(np.mean(residual**2))) < _STRUCTURE_FLOOR / 4:
        return None
    axes = np.linalg.svd(np.eye(3) - np.outer(region.normal, region.normal))[0][:, :2]
    moved = points - points.mean(axis=0)
    planar = np.stack([_apply(moved, axis) for axis in axes.T], axis=1)  # (N, 2) m in the plane
    quadratic, curved_rest, curve = _curve(planar, residual, sigma)
    split_rest, split = _two_planes(planar, residual, sigma, quadratic)
    if split is not None and split_rest <= curved_rest:
        gap, angle, noise = split
        if gap > max(_SPLIT_SIGMAS * noise, _STRUCTURE_FLOOR):
            if angle >= _CREASE_DEG:
                return f"its pixels lie on two planes {angle:.0f}° apart"
            typical = float(np.median(sigma))
            return f"its residuals split into two groups {1000 * gap * typical:.0f} mm apart"
    sag, length, noise = curve
    if sag > max(_CURVE_SIGMAS * noise, _STRUCTURE_FLOOR):
        typical = float(np.median(sigma))
        return f"it curves by {1000 * sag * typical:.0f} mm over {length:.2f} m"
    return None


def _one_frame_sigma(sensor, z: np.ndarray, fx: float) -> np.ndarray:
    """One frame's depth noise, metres, at depths ``z`` (metres, any float array): the
    sensor's law, with the rounding to whole depth units (1 mm on a D4xx) beside it, which
    a near surface's law falls below (0.1 mm at 0.3 m for a D455; a grazing floor runs from
    there to metres away)."""
    law = np.asarray(sensor.depth_rms(z, fx), z.dtype)
    return np.sqrt(law * law + z.dtype.type(_DEPTH_UNIT**2 / 12.0))


# The depth unit of the captures, metres (librealsense's default for D4xx; a depth image in
# metres has lost it).
_DEPTH_UNIT = 0.001


def _design(planar: np.ndarray, quadratic: bool) -> np.ndarray:
    s, t = planar[:, 0], planar[:, 1]
    columns = [np.ones_like(s), s, t] + ([s * s, s * t, t * t] if quadratic else [])
    return np.stack(columns, axis=1)


def _weighted_fit(design: np.ndarray, residual: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Least squares of ``residual`` (in sigmas) by ``design / sigma`` (metres to sigmas)."""
    return _solve(design / sigma[:, None], residual)


def _solve(design: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Least squares by the normal equations, summed without BLAS: on a busy machine its
    threads make these (N, 3) products a hundred times slower."""
    gram = np.einsum("ij,ik->jk", design, design)
    return np.linalg.lstsq(gram, np.einsum("ij,i->j", design, values), rcond=None)[0]


def _apply(design: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    return np.einsum("ij,j->i", design, coefficients)


def _side_fits(design: np.ndarray, residual: np.ndarray, starts: np.ndarray):
    """One plane fitted to each side of each split, all splits at once.

    starts : (K, N) bool. A side's least squares needs only its sums of the design's outer
    products and of its products with the residual, so the splits cost one pass over the
    points, not two fits each. Returns the (K, 2, 3) fits and the (K,) RMS they leave, inf
    where a side holds too few pixels.
    """
    count = design.shape[0]
    outer = (design[:, :, None] * design[:, None, :]).reshape(count, -1)
    per_point = np.concatenate([outer, design * residual[:, None], residual[:, None] ** 2], 1)
    sides = np.stack([per_point[start].sum(axis=0) for start in starts])
    both = np.stack([sides, per_point.sum(axis=0) - sides], axis=1)  # (K, 2, 13)
    gram = both[..., :9].reshape(*both.shape[:2], 3, 3) + 1e-12 * np.eye(3)
    product = both[..., 9:12]
    fits = np.linalg.solve(gram, product[..., None])[..., 0]
    left = both[..., 12] - np.einsum("kgj,kgj->kg", product, fits)
    small = np.minimum(starts.sum(axis=1), count - starts.sum(axis=1)) < _SPLIT_LEAST * count
    rms = np.sqrt(np.maximum(left.sum(axis=1), 0.0) / count)
    return fits, np.where(small, np.inf, rms)


def _robust_sigma(values: np.ndarray) -> float:
    return max(MAD_TO_SIGMA * float(np.median(np.abs(values - np.median(values)))), 1e-6)


def _curve(planar, residual, sigma):
    """The quadratic model: its coefficients, the noise it leaves, and (sag, length, noise).

    The sag is the spread (1st to 99th percentile) of the quadratic's part that no plane
    takes, in sigmas; the length is the region's extent, metres, along the direction it
    bends most.
    """
    design = _design(planar, True)
    coefficients = _weighted_fit(design, residual, sigma)
    fitted = _apply(design, coefficients) / sigma
    noise = _robust_sigma(residual - fitted)
    linear = _design(planar, False) / sigma[:, None]
    bend = fitted - _apply(linear, _solve(linear, fitted))
    sag = float(np.subtract(*np.percentile(bend, [99, 1])))
    a, b, c = coefficients[3:]
    direction = np.linalg.eigh(np.array([[2 * a, b], [b, 2 * c]]))[1]
    values = np.abs(np.linalg.eigvalsh(np.array([[2 * a, b], [b, 2 * c]])))
    along = _apply(planar, direction[:, int(np.argmax(values))])
    length = float(np.subtract(*np.percentile(along, [99, 1])))
    return coefficients, noise, (sag, length, noise)


def _two_planes(planar, residual, sigma, quadratic):
    """The two-plane model: the noise it leaves and (gap, angle degrees, noise), or None.

    The split starts from the best of: the residual's side of its median, the side of the
    line through the quadratic's apex across its strongest bend (a crease), and lines across
    the region (a step); then each pixel goes to the nearer plane a few times over. The gap
    is the median distance between the two planes over the region, in sigmas.
    """
    design = _design(planar, False) / sigma[:, None]
    a, b, c = quadratic[3:]
    hessian = np.array([[2 * a, b], [b, 2 * c]])
    values, vectors = np.linalg.eigh(hessian)
    direction = vectors[:, int(np.argmax(np.abs(values)))]
    along = _apply(planar, direction)
    bend = float(direction @ hessian @ direction)
    apex = -float(quadratic[1:3] @ direction) / bend if bend else math.nan
    low, high = np.percentile(along, [10, 90])
    apex = float(np.clip(apex, low, high)) if np.isfinite(apex) else float(np.median(along))
    starts = [residual > np.median(residual), along > apex]
    # A step is fitted by a tilted plane, whose residuals change sign within each side: lines
    # across the region's middle in four directions start the split too.
    for angle in np.radians([0.0, 45.0, 90.0, 135.0]):
        across = _apply(planar, np.array([math.cos(angle), math.sin(angle)]))
        starts.append(across > np.median(across))
    fits, rms = _side_fits(design, residual, np.array(starts))
    best = int(np.argmin(rms))
    if not np.isfinite(rms[best]):
        return math.inf, None
    fits = fits[best]
    for _ in range(_SPLIT_ROUNDS):
        rests = residual[:, None] - np.einsum("ij,gj->ig", design, fits)
        labels = np.abs(rests[:, 0]) < np.abs(rests[:, 1])
        refit, rms = _side_fits(design, residual, labels[None])
        if not np.isfinite(rms[0]):
            break
        fits = refit[0]
    rests = residual[:, None] - np.einsum("ij,gj->ig", design, fits)
    nearer = np.abs(rests[:, 0]) < np.abs(rests[:, 1])
    noise = _robust_sigma(np.where(nearer, rests[:, 0], rests[:, 1]))
    gap = float(np.median(np.abs(_apply(design, fits[0] - fits[1]))))
    # Each plane's slopes against the region's plane, metres of residual per metre.
    tilts = [np.array([*fit[1:], -1.0]) for fit in fits]
    cos = abs(tilts[0] @ tilts[1]) / (np.linalg.norm(tilts[0]) * np.linalg.norm(tilts[1]))
    return noise, (gap, math.degrees(math.acos(min(cos, 1.0))), noise)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Total least squares plane through points: (normal, d, rms).

    points : (N, 3) float64, metres, camera frame, N >= 3. The normal (3,) is unit and faces
    the camera (``normal . p + d = 0`` with d > 0 for a plane in front of it); rms is the RMS
    orthogonal distance, metres.

    >>> normal, d, rms = fit_plane(np.array([[0, 0, 2.0], [1, 0, 2], [0, 1, 2], [1, 1, 2]]))
    >>> normal.tolist(), d, rms
    ([0.0, 0.0, -1.0], 2.0, 0.0)
    """
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise RegionError(f"points are {points.shape}; expected (N, 3) with N >= 3 to fit a plane.")
    return _fit_columns(np.ascontiguousarray(points.T))


def _fit_columns(columns: np.ndarray) -> tuple[np.ndarray, float, float]:
    """:func:`fit_plane` of (3, N) float64 coordinates: (normal, d, rms)."""
    count = columns.shape[1]
    # Moments about one of the points keep the sums small; rows of a (3, N) array sum fast
    # where the columns of an (N, 3) array do not.
    origin = columns[:, 0].copy()
    moved = columns - origin[:, None]
    first = moved.sum(axis=1)
    # Summed without BLAS, whose threads make this (3, N) product slow on a busy machine.
    scatter = np.einsum("in,jn->ij", moved, moved) - np.outer(first, first) / count
    values, vectors = np.linalg.eigh(scatter)
    normal = vectors[:, 0]
    offset = -float(normal @ (origin + first / count))
    if offset < 0:
        normal, offset = -normal, -offset
    rms = math.sqrt(max(float(values[0]), 0.0) / count)
    return normal + 0.0, offset, rms  # + 0.0 turns -0.0 into 0.0


def _normal_noise_deg(image: _DepthView, seed: tuple[int, int], scale: float) -> float:
    """Three times the normals' angular noise at the seed's depth, degrees, at most 60.

    A normal is the difference of two (2r+1)^2 box means 2r pixels apart; with depth noise
    ``scale * sigma(z)`` its angle varies by about sqrt(2) (sigma / z) fx / (2r (2r + 1)).
    Noisy images (one frame of a far wall) get a wider angle, so the angle test does not
    cut the region into islands; the depth test still bounds it.
    """
    r = image.radius
    relative = float(image.relative_at(np.array([seed[1] * image.shape[1] + seed[0]]))[0])
    relative *= scale
    noise = math.sqrt(2.0) * relative * image.intrinsics.fx / (2 * r * (2 * r + 1))
    return min(3.0 * math.degrees(math.atan(noise)), 60.0)


def _coarse_region(
    image: _DepthView,
    seed: tuple[int, int],
    normal: np.ndarray,
    offset: float,
    sigmas: float,
    gap: int,
    max_iterations: int,
) -> tuple[np.ndarray, np.ndarray, float, int, float]:
    """Grow on every ``factor``-th pixel with the depth test alone.

    It bounds the region and replaces the seed window's plane, which is only good near the
    seed, at a small part of the cost of a full-size pass. Returns the mask on the coarse
    grid (pixel (i, j) is image pixel (factor i, factor j); a small image is not thinned),
    the plane (normal, d), the factor and the region's noise scale (0 if it has none).
    """
    height, width = image.shape
    factor = max(1, int(math.sqrt(height * width / _COARSE_PIXELS)))
    coarse = image.thin(factor)
    local = (seed[0] // factor, seed[1] // factor)
    gap = max(1, round(gap / factor))
    holes = ~coarse.valid
    mask = np.zeros(coarse.shape, bool)
    for _ in range(max_iterations):
        grown = _seed_component(coarse.on_plane(normal, offset, sigmas), holes, local, gap)
        if _collapsed(grown, mask):
            break
        settled = np.count_nonzero(grown ^ mask) <= _SETTLED_COARSE * grown.sum()
        mask = grown
        normal, offset, _ = coarse.fit(mask)
        if settled:
            break
    spread = coarse.noise_scale(mask, normal, offset) if mask.any() else 0.0
    return mask, normal, offset, factor, spread


def _collapsed(grown: np.ndarray, previous: np.ndarray | None) -> bool:
    """Whether a pass lost the region: too few pixels to fit, or under half the last one.

    A refit can tilt the plane off the seed's surface (towards a larger one next to it);
    then the last region and its plane are kept.
    """
    count = np.count_nonzero(grown)
    return count < 3 or (previous is not None and count < 0.5 * np.count_nonzero(previous))


# The coarse pass thins the image to about this many pixels (3 x 3 thinning at 848 x 480).
_COARSE_PIXELS = 30_000


@dataclasses.dataclass(frozen=True, eq=False)
class _DepthView:
    """A box of the depth image with what every growing step reads from it.

    Arrays are (h, w) for the box at ``origin`` = (row, column) in the (H, W) image;
    float32 where only thresholds are taken from them, float64 where points are fitted.
    """

    depth32: np.ndarray  # float32 metres, NaN = no data
    valid: np.ndarray  # bool
    ray_x: np.ndarray  # float32, x / z of each pixel's ray
    ray_y: np.ndarray  # float32, y / z
    image_depth: np.ndarray  # (H, W) float64 metres, the whole image, for fitting points
    image_rays: tuple[np.ndarray, np.ndarray]  # the whole image's ray x / z and y / z, float64
    intrinsics: Intrinsics
    sensor: StereoSensor
    radius: int
    origin: tuple[int, int] = (0, 0)  # image row and column of the box's first pixel
    step: int = 1  # image pixels from one box pixel to the next

    _BOX = ("depth32", "valid", "ray_x", "ray_y")

    @classmethod
    def whole(
        cls, z: np.ndarray, intrinsics: Intrinsics, sensor: StereoSensor, radius: int
    ) -> _DepthView:
        rays, ray_x, ray_y = _rays(intrinsics)
        depth32 = z.astype(np.float32)
        return cls(
            depth32=depth32,
            valid=np.isfinite(depth32),
            ray_x=ray_x,
            ray_y=ray_y,
            image_depth=z,
            image_rays=rays,
            intrinsics=intrinsics,
            sensor=sensor,
            radius=radius,
        )

    @functools.cached_property
    def relative(self) -> np.ndarray:
        """(h, w) float32, the one-frame noise over the depth, sigma(z) / z, NaN = no data.

        Computed for the box that needs it (the coarse grid, the growth's box), not for the
        whole image; :meth:`relative_at` gives it at a few pixels without the array."""
        return self._relative(self.depth32)

    def relative_at(self, index: np.ndarray) -> np.ndarray:
        """:attr:`relative` at flat ``index`` (N,), float32."""
        if "relative" in self.__dict__:
            return self.relative.take(index)
        return self._relative(self.depth32.take(index))

    def _relative(self, depth32: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            sigma = _one_frame_sigma(self.sensor, depth32, self.intrinsics.fx)
            return (sigma / depth32).astype(np.float32)

    def crop(self, box: tuple[slice, slice]) -> _DepthView:
        """The scene inside ``box`` (rows, columns of this whole-image scene)."""
        if box == (slice(0, self.shape[0]), slice(0, self.shape[1])):
            return self
        fields = {name: np.ascontiguousarray(getattr(self, name)[box]) for name in self._BOX}
        origin = (box[0].start, box[1].start)
        return dataclasses.replace(self, **fields, origin=origin)

    def thin(self, factor: int) -> _DepthView:
        """Every ``factor``-th pixel of each row and column of this whole-image scene."""
        if factor == 1:
            return self
        grid = (slice(None, None, factor), slice(None, None, factor))
        depth32 = np.ascontiguousarray(self.depth32[grid])
        ray_x, ray_y = _thinned_rays(self.intrinsics, factor)
        return dataclasses.replace(
            self, depth32=depth32, valid=np.isfinite(depth32), ray_x=ray_x, ray_y=ray_y, step=factor
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth32.shape

    @property
    def reach(self) -> int:
        """Pixels from a pixel to the farthest one its normal depends on."""
        return 2 * self.radius

    @functools.cached_property
    def normals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:func:`_normals` of the box: three unscaled components and their length."""
        return _normals(
            self.depth32, self.valid, self.ray_x, self.ray_y, self.intrinsics, self.radius
        )

    @functools.cached_property
    def bridgeable(self) -> np.ndarray:
        """(h, w) bool: no depth or no normal, the holes a region may be bridged over."""
        known = np.zeros(self.shape, bool)
        known[self._inner] = np.isfinite(self.normals[3])
        return ~(self.valid & known)

    @property
    def _inner(self) -> tuple[slice, slice]:
        r = self.radius
        return slice(r, self.shape[0] - r), slice(r, self.shape[1] - r)

    def local(self, pixel: tuple[int, int]) -> tuple[int, int]:
        """An image pixel (u, v) in this box's coordinates."""
        return pixel[0] - self.origin[1], pixel[1] - self.origin[0]

    def paste(self, mask: np.ndarray) -> np.ndarray:
        """This box's (h, w) mask placed in a whole-image one (H, W)."""
        full = np.zeros(self.intrinsics.shape, bool)
        row, col = self.origin
        full[row : row + mask.shape[0], col : col + mask.shape[1]] = mask
        return full

    def cut(self, mask: np.ndarray, margin: int) -> bool:
        """Whether ``mask`` comes within ``margin`` pixels of a box side inside the image."""
        height, width = self.intrinsics.shape
        row, col = self.origin
        h, w = mask.shape
        return bool(
            (row > 0 and mask[:margin].any())
            or (row + h < height and mask[-margin:].any())
            or (col > 0 and mask[:, :margin].any())
            or (col + w < width and mask[:, -margin:].any())
        )

    def on_plane(self, normal: np.ndarray, offset: float, sigmas: float) -> np.ndarray:
        """Pixels whose depth is within ``sigmas`` one-frame sigma of the plane's, (h, w) bool.

        On the plane, inverse depth is ``a x + b y + c`` with (a, b, c) = -normal / d, and
        ``z q - 1`` is the depth's error over the plane's depth.
        """
        return np.abs(self.relative_error(normal, offset)) <= np.float32(sigmas) * self.relative

    def relative_error(
        self, normal: np.ndarray, offset: float, index: np.ndarray | None = None
    ) -> np.ndarray:
        """(z - z_plane) / z_plane of every pixel (h, w), or of those at flat ``index`` (N,)."""
        a, b, c = (-np.asarray(normal, np.float64) / max(offset, 1e-12)).astype(np.float32)
        if index is None:
            inverse = cv2.addWeighted(self.ray_x, float(a), self.ray_y, float(b), float(c))
            return self.depth32 * inverse - np.float32(1.0)
        inverse = a * self.ray_x.take(index) + b * self.ray_y.take(index) + c
        return self.depth32.take(index) * inverse - np.float32(1.0)

    def facing(self, normal: np.ndarray, cos_max: float) -> np.ndarray:
        """Pixels whose normal is within the angle of ``normal`` (either way round)."""
        x, y, z, length = self.normals
        dot = cv2.addWeighted(x, float(normal[0]), y, float(normal[1]), 0.0)
        dot = cv2.scaleAdd(z, float(normal[2]), dot)
        result = np.zeros(self.shape, bool)
        result[self._inner] = np.abs(dot) >= np.float32(cos_max) * length
        return result

    def columns(self, index: np.ndarray) -> np.ndarray:
        """(3, N) float64 x, y, z, metres, camera frame, of the pixels at flat ``index``."""
        if self.step == 1 and self.shape == self.intrinsics.shape:
            pixel = index
        else:
            rows, cols = np.divmod(index, self.shape[1])
            start = self.origin[0] * self.intrinsics.width + self.origin[1]
            pixel = rows * (self.step * self.intrinsics.width) + cols * self.step + start
        columns = np.empty((3, len(pixel)))
        z = self.image_depth.take(pixel, out=columns[2])
        for row, ray in enumerate(self.image_rays):
            np.multiply(ray.take(pixel, out=columns[row]), z, out=columns[row])
        return columns

    def fit(
        self, mask: np.ndarray, *, at_most: int | None = None
    ) -> tuple[np.ndarray, float, float]:
        """:func:`fit_plane` to the points under ``mask``, or to an even sample of
        ``at_most`` of them (a refit during growth only steers the next pass)."""
        index = np.flatnonzero(mask)
        if at_most is not None and len(index) > at_most:
            index = index[:: -(-len(index) // at_most)]
        return _fit_columns(self.columns(index))

    def plane_shift(self, mask: np.ndarray, first, second) -> float:
        """How far two planes (normal, d) lie apart over the region, in one-frame sigmas:
        the largest difference of their depths along the rays of an even sample of the
        region's pixels, over the sensor's sigma there."""
        index = np.flatnonzero(mask)
        index = index[:: max(1, len(index) // _SHIFT_POINTS)]
        apart = self.relative_error(*first, index) - self.relative_error(*second, index)
        return float(np.max(np.abs(apart) / self.relative_at(index)))

    def noise_scale(self, mask: np.ndarray, normal: np.ndarray, offset: float) -> float:
        """The spread of the region's depth residuals in one-frame sigmas (robust RMS)."""
        index = np.flatnonzero(mask)
        index = index[:: max(1, len(index) // _STEERING_POINTS)]  # a median needs no more
        ratio = self.relative_error(normal, offset, index) / self.relative_at(index)
        return float(MAD_TO_SIGMA * np.median(np.abs(ratio)))


@functools.lru_cache(maxsize=4)
def _rays(intrinsics: Intrinsics) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """Every pixel's ray x / z and y / z: as float64 (H, W) arrays, and as float32; cached."""
    u, v = np.meshgrid(
        np.arange(intrinsics.width, dtype=float), np.arange(intrinsics.height, dtype=float)
    )
    rays = intrinsics.rays(u, v)
    exact = (np.ascontiguousarray(rays[..., 0]), np.ascontiguousarray(rays[..., 1]))
    ray_x = rays[..., 0].astype(np.float32)
    ray_y = rays[..., 1].astype(np.float32)
    for array in (*exact, ray_x, ray_y):
        array.setflags(write=False)
    return exact, ray_x, ray_y


@functools.lru_cache(maxsize=4)
def _thinned_rays(intrinsics: Intrinsics, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """The float32 rays of every ``factor``-th pixel of each row and column; cached."""
    _, ray_x, ray_y = _rays(intrinsics)
    grid = (slice(None, None, factor), slice(None, None, factor))
    thinned = (np.ascontiguousarray(ray_x[grid]), np.ascontiguousarray(ray_y[grid]))
    for array in thinned:
        array.setflags(write=False)
    return thinned


def _normals(
    depth: np.ndarray,
    valid: np.ndarray,
    ray_x: np.ndarray,
    ray_y: np.ndarray,
    intrinsics: Intrinsics,
    radius: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Normals, unscaled, from the gradient of inverse depth box-averaged over the window.

    On a plane ``n . p + d = 0`` the inverse depth ``q = -(n . ray) / d`` is linear in the
    pixel, so ``-n`` is parallel to ``(fx q_u, fy q_v, q - fx q_u x - fy q_v y)`` (x, y the
    ray's): one box filter and two differences, where a point map needs three of each.

    depth : (h, w) float32 metres, NaN = no data; valid : where it has depth. Returns those
    three components and their length for the pixels ``radius`` or more from the box's
    sides, each (h - 2 radius, w - 2 radius) float32; NaN where a difference has no data.
    """
    height, width = depth.shape
    if min(height, width) <= 2 * radius:
        empty = np.full((max(height - 2 * radius, 0), max(width - 2 * radius, 0)), np.nan)
        return (empty.astype(np.float32),) * 4
    size = (2 * radius + 1, 2 * radius + 1)
    # A 3 x 3 median first: it keeps a plane (the median of a linear function over a
    # symmetric window is its centre value) and edges, and drops isolated flying pixels,
    # which would otherwise spoil every normal whose window holds one.
    median = cv2.medianBlur(np.where(valid, depth, np.float32(0.0)), 3)
    valid = valid & (median > 0)
    inverse = np.zeros_like(depth)
    np.divide(np.float32(1.0), median, out=inverse, where=valid)
    count = cv2.boxFilter(
        valid.astype(np.float32), -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT
    )
    summed = cv2.boxFilter(inverse, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = summed / count  # 0 / 0 = NaN where the box has no depth
    h = radius
    inner = (slice(h, -h), slice(h, -h))
    grad_u = cv2.subtract(mean[h:-h, 2 * h :], mean[h:-h, : -2 * h])
    grad_u *= np.float32(intrinsics.fx / (2 * h))
    grad_v = cv2.subtract(mean[2 * h :, h:-h], mean[: -2 * h, h:-h])
    grad_v *= np.float32(intrinsics.fy / (2 * h))
    along = mean[inner] - grad_u * ray_x[inner] - grad_v * ray_y[inner]
    length = cv2.magnitude(cv2.magnitude(grad_u, grad_v), along)
    return grad_u, grad_v, along, length


def _check_seed(z: np.ndarray, seed: tuple[int, int]) -> tuple[int, int]:
    """The seed as (u, v) ints inside the image, or a SeedError naming it."""
    height, width = z.shape
    try:
        u, v = (int(c) for c in seed)
        exact = all(float(c) == int(c) for c in seed)
    except (TypeError, ValueError):
        raise SeedError(f"seed {seed!r} is not a pixel; expected (u, v) whole numbers.") from None
    if not exact:
        raise SeedError(f"seed {tuple(seed)} is not a pixel; expected (u, v) whole numbers.")
    if not (0 <= u < width and 0 <= v < height):
        raise SeedError(
            f"seed ({u}, {v}) is outside the {width}x{height} depth image; "
            f"expected 0 <= u < {width} and 0 <= v < {height}."
        )
    return u, v


def _snap_seed(z: np.ndarray, seed: tuple[int, int], snap: int) -> tuple[int, int]:
    """The seed, or the nearest pixel of a surface that holds a good share of the pixels
    within ``snap`` of it (the largest if none does).

    The window's pixels with depth are joined to their 4-neighbours unless the depth jumps
    between them by more than ``_EDGE_JUMP`` of the depth; the pixels beside a jump belong to
    no surface (their normals and depths are an edge's).
    """
    u, v = seed
    height, width = z.shape
    v0, v1 = max(v - snap, 0), min(v + snap + 1, height)
    u0, u1 = max(u - snap, 0), min(u + snap + 1, width)
    window = z[v0:v1, u0:u1]
    valid = np.isfinite(window)
    rows, cols = np.mgrid[v0:v1, u0:u1]
    near = (rows - v) ** 2 + (cols - u) ** 2 <= snap * snap
    if not (valid & near).any():
        raise SeedError(
            f"seed ({u}, {v}) has no depth within {snap} pixels; pick a pixel on the surface."
        )
    filled = np.where(valid, window, 0.0)
    inside = valid.copy()
    for first, second in (
        ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),  # rows
        ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),  # columns
    ):
        a, b = filled[first], filled[second]
        jump = valid[first] & valid[second] & (np.abs(a - b) > _EDGE_JUMP * np.minimum(a, b))
        inside[first] &= ~jump
        inside[second] &= ~jump
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        inside.view(np.uint8), connectivity=4
    )
    areas = stats[1:, cv2.CC_STAT_AREA]
    if count < 2:  # every pixel is beside a jump: the nearest one with depth
        surface = valid & near
    else:
        # A thin board is a minority in the window, yet a surface: it is kept when it holds
        # a good share of the window; a strip or a speck beside a shadow is not.
        large = np.flatnonzero(areas >= _SURFACE_SHARE * np.count_nonzero(near))
        keep = large + 1 if len(large) else [1 + int(np.argmax(areas))]
        surface = np.isin(labels, keep)
    if surface[v - v0, u - u0]:
        return u, v
    if valid[v - v0, u - u0]:
        # Off an edge, the seed goes a normal window's reach inside the surface, where its
        # normals are the surface's own.
        inset = cv2.erode(surface.view(np.uint8), np.ones((5, 5), np.uint8)).view(bool)
        surface = inset if inset.any() else surface
    surface = surface & near if (surface & near).any() else surface
    distance = np.where(surface, (rows - v) ** 2 + (cols - u) ** 2, np.iinfo(np.int64).max)
    best = np.unravel_index(int(np.argmin(distance)), distance.shape)
    return int(cols[best]), int(rows[best])


# Neighbouring pixels whose depths differ by more than this share of the depth are on two
# surfaces: a floor seen at 80° from its normal steps by 1 % of the depth per pixel at
# 617 px focal length, a box 0.1 m before a wall at 2 m by 5 %.
_EDGE_JUMP = 0.03
# A surface holds at least this share of the window round the seed: a 38 mm stud 6 px wide
# at 2.5 m fills a third of an 11 px window, a strip left between a shadow and a crease a
# few per cent.
_SURFACE_SHARE = 0.25


def _fit_seed_window(
    scene: _DepthView, seed: tuple[int, int], k: float
) -> tuple[np.ndarray, float, float]:
    """The plane around the seed and the noise it shows: (normal, d, noise scale).

    A 5 x 5 core gives the first plane; windows of 11, 21 and 41 pixels refine it with the
    pixels near it (within ``k`` times the window's robust spread), as long as those are at
    least half the window, so a window that reaches over an edge does not tilt the plane and
    a noisy one (a far wall in one frame) still gives its orientation. The noise is measured
    in the 11 x 11 window.
    """
    u, v = seed
    core = _window_pixels(scene, seed, 2)
    if len(core) < 6:
        raise RegionError(
            f"seed ({u}, {v}): too few pixels with depth around it to fit a plane "
            f"({len(core)} of 25); pick a pixel inside a surface."
        )
    normal, offset, _ = _fit_columns(scene.columns(core))
    spread = math.inf
    for half in (5, 5, 10, 20):
        area = _window_pixels(scene, seed, half)
        ratio = np.abs(scene.relative_error(normal, offset, area) / scene.relative_at(area))
        # Pixels near the plane by the window's own robust spread. A window whose spread
        # jumps, or whose near pixels are less than half of it, reaches onto other surfaces
        # (round a thin board) and is not used; correlated noise grows it only slowly.
        wider = max(MAD_TO_SIGMA * float(np.median(ratio)), _NOISE_RANGE[0])
        inside = area[ratio <= k * wider]
        if wider > 2.5 * spread or len(inside) < max(6, len(area) // 2):
            break
        spread = min(spread, wider) if half == 5 else wider
        normal, offset, _ = _fit_columns(scene.columns(inside))
    area = _window_pixels(scene, seed, 5)
    ratio = scene.relative_error(normal, offset, area) / scene.relative_at(area)
    ratio = ratio[np.abs(ratio) <= k].astype(np.float64)
    measured = float(np.sqrt(np.sum(ratio**2) / max(len(ratio) - 3, 1)))
    return normal, offset, measured


def _window_pixels(scene: _DepthView, seed: tuple[int, int], half: int) -> np.ndarray:
    """Flat indices of the pixels with depth in the (2 half + 1)^2 window about the seed."""
    u, v = seed
    height, width = scene.shape
    rows = np.arange(max(v - half, 0), min(v + half + 1, height))
    cols = np.arange(max(u - half, 0), min(u + half + 1, width))
    index = (rows[:, None] * width + cols[None, :]).reshape(-1)
    return index[scene.valid.take(index)]


def _seed_component(
    candidates: np.ndarray, bridgeable: np.ndarray, seed: tuple[int, int], gap: int
) -> np.ndarray:
    """The candidates connected to the seed, with holes up to ``2 gap`` pixels bridged.

    candidates, bridgeable : (h, w) bool; ``bridgeable`` marks the holes (no depth, no
    normal) that may join two pieces. Returns (h, w) bool, a subset of ``candidates``.
    """
    layer = candidates.astype(np.uint8)
    if gap > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap + 1, 2 * gap + 1))
        layer |= cv2.dilate(layer, kernel) & bridgeable.view(np.uint8)
    start = _nearest_set(layer, seed, gap + 2)
    if start is None:
        return np.zeros_like(candidates)
    # A flood fill from the seed costs what the region costs; labelling the image, more.
    cv2.floodFill(layer, None, start, 2, 0, 0, 8)
    return (layer == 2) & candidates


def _bounding_box(
    coarse: np.ndarray, factor: int, seed: tuple[int, int], margin: int
) -> tuple[slice, slice]:
    """Image rows and columns of the box around a coarse mask and the seed, plus ``margin``."""
    rows = np.flatnonzero(coarse.any(axis=1)) * factor
    cols = np.flatnonzero(coarse.any(axis=0)) * factor
    u, v = seed
    top, bottom = min(rows.min(initial=v), v), max(rows.max(initial=v), v)
    left, right = min(cols.min(initial=u), u), max(cols.max(initial=u), u)
    height, width = coarse.shape[0] * factor, coarse.shape[1] * factor
    return (
        slice(max(top - margin, 0), min(bottom + margin + 1, height)),
        slice(max(left - margin, 0), min(right + margin + 1, width)),
    )


def _nearest_set(layer: np.ndarray, seed: tuple[int, int], reach: int) -> tuple[int, int] | None:
    """The seed if ``layer`` is set there, else the nearest set pixel within ``reach``."""
    u, v = seed
    if layer[v, u]:
        return u, v
    v0, u0 = max(v - reach, 0), max(u - reach, 0)
    rows, cols = np.nonzero(layer[v0 : v + reach + 1, u0 : u + reach + 1])
    if len(rows) == 0:
        return None
    best = np.argmin((rows + v0 - v) ** 2 + (cols + u0 - u) ** 2)
    return int(cols[best] + u0), int(rows[best] + v0)


def _complete_edges(
    mask: np.ndarray, on_plane: np.ndarray, scene: _DepthView, seed: tuple[int, int], gap: int
) -> np.ndarray:
    """Give back the pixels next to the region that lie on its plane.

    Within a normal window of an edge the normals are smeared, so the angle test drops a
    rim of pixels that are on the plane; the depth test alone decides there.
    """
    # A square window: the rim is as wide at the region's corners as along its sides.
    kernel = np.ones((2 * scene.reach + 1, 2 * scene.reach + 1), np.uint8)
    near = cv2.dilate(mask.view(np.uint8), kernel).view(bool)
    return _seed_component(mask | (near & on_plane), scene.bridgeable, seed, gap)


def _touches_border(mask: np.ndarray, margin: int) -> bool:
    m = max(margin, 0) + 1
    return bool(mask[:m].any() or mask[-m:].any() or mask[:, :m].any() or mask[:, -m:].any())


# A refit turning the plane by less than this (1°) keeps the last angle test.
_REUSE_FACING_COS = math.cos(math.radians(1.0))

# A pass has settled when it changes at most this share of the region's pixels: the next
# refit would move the plane by less than the noise. A full-size pass costs much more and its
# region's edges are completed afterwards, so 0.5 % is close enough there. The coarse pass
# is cheap and its plane seeds every full-size pass, so it runs to 0.2 %.
_SETTLED = 0.005
_SETTLED_COARSE = 0.002

# A pass is steady when its refit moves the plane by less than this share of the depth band
# it takes pixels in, anywhere on the region (judged on about _SHIFT_POINTS of its pixels).
_STEADY = 0.1
_SHIFT_POINTS = 2000

# Points a refit during growth takes at most; the region's final plane is fitted to all.
_STEERING_POINTS = 8000

# Not one plane. A region of fewer pixels is not judged; larger ones on an even sample of
# about this many (the figures change by a few per cent from 6,000).
_PLANARITY_LEAST = 200
_PLANARITY_POINTS = 2000
# Two groups of Gaussian noise split at its median are 1.6 of its sigmas apart, leaving 0.6:
# a gap of 2.7 times what is left. Six times is no accident of noise; a fitted quadratic's
# sag on noise alone is a fraction of a sigma, so six times is no accident either.
_SPLIT_SIGMAS = 6.0
_CURVE_SIGMAS = 6.0
# ... and the structure must reach this many one-frame sigmas at its depth: a filtered real
# D4xx surface bends by about one (the calibration's low-order error).
_STRUCTURE_FLOOR = 2.0
# Two planes at least this far apart in angle are called a crease, else a step.
_CREASE_DEG = 2.0
# The smaller group holds at least this share of the pixels (else a few stray pixels would
# make a "plane"); the pixels go to the nearer plane this many times.
_SPLIT_LEAST = 0.1
_SPLIT_ROUNDS = 3

# The noise scale, in one-frame sigmas, is kept within this range: below it the depth unit
# (1 mm) dominates; above it the image is not the camera's depth.
_NOISE_RANGE = (0.2, 3.0)


def _clamp_noise(scale: float) -> float:
    return min(max(scale, _NOISE_RANGE[0]), _NOISE_RANGE[1])


def _check_options(
    k: float,
    max_angle_deg: float,
    noise: float | None,
    gap: int,
    snap: int,
    normal_radius: int,
    max_iterations: int,
) -> None:
    if not k > 0:
        raise RegionError(f"k is {k}; expected a positive number of sigmas.")
    if not 0 < max_angle_deg < 90:
        raise RegionError(f"max_angle_deg is {max_angle_deg}; expected an angle in (0, 90).")
    if noise is not None and not (np.isfinite(noise) and noise > 0):
        raise RegionError(f"noise is {noise}; expected a positive multiple of the sensor sigma.")
    for name, value, least in (
        ("gap", gap, 0),
        ("snap", snap, 0),
        ("normal_radius", normal_radius, 1),
        ("max_iterations", max_iterations, 1),
    ):
        if not (isinstance(value, int | np.integer) and value >= least):
            raise RegionError(f"{name} is {value!r}; expected a whole number >= {least}.")
