"""Stake markers: AprilTag 36h11 tags found in the infrared image, with sub-pixel centres and
the 3D point each marks.

A stake carries a printed AprilTag 36h11 whose centre is the surveyed point. The tags are
found in the left infrared image (pixel-aligned with depth on a D4xx) by OpenCV's ArUco
detector, whose corners are then refined: OpenCV's own refinements are off by 0.1 to 0.9 px on
tags of a few pixels a cell (its AprilTag refinement by half a pixel in u and v, the pixel
convention of the AprilTag library). Each side of the black square is fitted over the pixels
of a band along it with a blurred step edge between the tag's dark and bright levels (read at
its border cells and its quiet zone), its offset, slope and blur free, robustly so that the
emitter's dots do not pull it; neighbouring sides' lines meet at the corners, and the centre
is where the diagonals cross (the projection of the tag's centre, which the mean of the
corners is not under perspective). The fitted pixels are read where they are, with no
interpolation, so the corners are in the project's pixel convention: the centre of the
top-left pixel is (0, 0). The images are taken as undistorted, as D4xx infrared and depth
streams are. The 3D point is where the centre's ray meets a plane fitted robustly to the
depth over the tag.

Example: a tag 1.2 m in front of a simulated D455, found and placed in 3D.

    >>> from fv_vision import sim
    >>> shot = sim.simulate_scene([], targets=[[0.05, 0.02, 1.2]], markers=[42], frames=1,
    ...                           intrinsics=sim.d455_intrinsics(424, 240), noise=False)
    >>> (marker,) = find_markers(shot.capture.ir[0])
    >>> marker.id, bool(np.abs(marker.centre - shot.target_pixels[0]).max() < 0.1)
    (42, True)
    >>> point, sigma = marker_point(shot.capture.depth_m(0), shot.capture.intrinsics, marker)
    >>> (1000 * point).round().tolist()
    [50.0, 20.0, 1200.0]
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable

import cv2
import numpy as np
from scipy.special import ndtr

from .camera import D455, Intrinsics, NoiseModel
from .errors import FvError, StakeError
from .observe import _MIN_SIGMA, check_depth_image, inverse_depth_plane

__all__ = ["Marker", "find_markers", "marker_point", "TAG_CELLS", "TAG_IDS"]

#: Cells across an AprilTag 36h11's black square: 6 data cells inside a one-cell black border.
TAG_CELLS = 8
#: The ids of the AprilTag 36h11 family: 587 codes, 0 to 586.
TAG_IDS = range(587)
# Pixels kept clear of each corner when fitting a side: the neighbouring side's blurred edge
# reaches about this far.
_CORNER_CLEAR = 2.0
# The band fitted along a side reaches a cell inside (the black border, before the data
# cells) and outside (the white quiet zone), less the blur's reach (px), and no further than
# the blurred edge itself spreads: beyond it the pixels only repeat the known levels.
_BLUR_REACH = 1.2
_REACH = (1.5, 3.0)
# Fewer pixels than this in a side's band, sides shorter than this, or cells narrower than
# this across a side (its black border) leave the fit loose.
_MIN_BAND_PIXELS = 24
_MIN_SIDE_PX = 12.0
_MIN_CELL_PX = 1.5
# Levenberg-Marquardt steps of the edge fit; it settles in three to five.
_STEPS = 8
# Residuals beyond this many robust sigmas weigh less (Huber): the emitter's bright dots.
_HUBER = 2.0
# The centre's sigma never falls below this, px: what the edge model leaves unmodelled
# (the blur's true shape, the pixel's area) is not in the fit's covariance.
_SIGMA_FLOOR = 0.03
# The depth over the tag is read inside the quad shrunk by one cell each side (the data
# cells, clear of the tag's and the plate's edges), and a plane must hold this share of it.
_MIN_DEPTH_PIXELS = 12
_MIN_PLANE_SHARE = 0.7
# ... and its residuals there must be within this many times the sensor's noise (RMS): 1.0
# for one frame, less once filtered; 1.7 for depth spread evenly over the three sigmas.
_MAX_NOISE_RATIO = 1.4
# Samples the robust plane is picked on; the least-squares refit then takes every pixel.
_PLANE_SUBSAMPLE = 300
# Depth noise of neighbouring pixels is shared (stereo matching over a window, then the
# spatial filter): one independent sample per this many pixels, for the point's sigma (7 x 7,
# from the scatter of simulated points against their reported sigma).
_PIXELS_PER_SAMPLE = 49.0


@dataclasses.dataclass(frozen=True, eq=False)
class Marker:
    """An AprilTag 36h11 found in an image.

    id : the tag's id (0 to 586).
    corners : (4, 2) float64 (u, v), pixels: the corners of the black square, top-left,
        top-right, bottom-right, bottom-left as printed (OpenCV's order, whatever the tag's
        rotation in the image).
    centre : (2,) float64 (u, v): where the quad's diagonals cross, the projection of the
        tag's centre.
    sigma : float, px: the estimated RMS of the centre's error (both axes together), from
        the edge fits' residuals.
    """

    id: int
    corners: np.ndarray
    centre: np.ndarray
    sigma: float


def find_markers(
    image: np.ndarray,
    *,
    ids: Iterable[int] | None = None,
) -> tuple[Marker, ...]:
    """The AprilTag 36h11 markers in ``image``, with sub-pixel corners and centres.

    image : (H, W) uint8, an infrared image (or (H, W, 3) uint8 RGB, converted to grey).
    ids : the ids to look for (the stakes' markers); None keeps every tag found.

    Returns the markers sorted by id. A tag the detector finds but whose sides cannot be
    fitted (under 12 px a side, its black border under 1.5 px wide, cut by the image border)
    is left out. Raises
    :class:`StakeError` when one id is found twice (two stakes with the same tag), and
    :class:`FvError` for an image or ids of the wrong kind.
    """
    grey = _grey(image)
    wanted = _check_ids(ids)
    corners, found = _detect(grey)
    keep = [k for k, marker in enumerate(found) if wanted is None or marker in wanted]
    _refuse_twins([found[k] for k in keep], [corners[k] for k in keep])
    markers = []
    for k in keep:
        refined = _refine(grey, corners[k])
        if refined is not None:
            markers.append(Marker(int(found[k]), *refined))
    return tuple(sorted(markers, key=lambda marker: marker.id))


def marker_point(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    marker: Marker,
    *,
    sensor: NoiseModel = D455,
) -> tuple[np.ndarray, float]:
    """The 3D point a marker marks: its centre's ray met by the plane of the depth over it.

    depth : (H, W) float64, metres along the optical axis, NaN (or <= 0) where no data; the
        filtered capture (:func:`fv_vision.filters.filter_capture`), pixel-aligned with the
        image the marker was found in. intrinsics : the depth stream's. sensor : the depth
        noise model, which sets which depth samples lie on the tag's plane.

    The plane is fitted in inverse depth (linear in the normalised image coordinates for any
    plane) to the depth inside the tag's quad shrunk by one cell each side, robustly: the
    plane through sample triples that holds the most samples within three sensor sigmas,
    refitted by least squares (as :func:`fv_vision.observe.depth_at`).

    Returns the point, (3,) float64, metres, camera frame, and its sigma along the ray,
    metres. Raises :class:`StakeError` naming the marker when the quad has too little depth
    or its depth fits no plane: fewer than 70 % of the samples within three sensor sigmas of
    it, or their residuals' RMS over 1.4 sensor sigmas.
    """
    _check_point_args(depth, intrinsics, marker)
    rays, z = _quad_depth(depth, intrinsics, marker)
    centre_ray = intrinsics.rays(marker.centre[0], marker.centre[1])
    design = np.column_stack(
        [rays[:, 0] - centre_ray[0], rays[:, 1] - centre_ray[1], np.ones(len(z))]
    )
    q = 1.0 / z
    sigma = np.maximum(sensor.depth_rms(z, intrinsics.fx), _MIN_SIGMA)
    coef, inliers = inverse_depth_plane(design, z, sigma, most=_PLANE_SUBSAMPLE)
    _check_plane(marker, z, sigma, 1.0 / (design @ coef), inliers)
    z_centre = 1.0 / coef[2]
    if not (math.isfinite(z_centre) and z_centre > 0):
        raise StakeError(
            f"marker {marker.id}: the plane of the depth over the tag misses its centre's ray."
        )
    return centre_ray * z_centre, _sigma_along_ray(design, q, inliers, coef, centre_ray, z_centre)


# --- finding the tags -------------------------------------------------------------------------


def _grey(image) -> np.ndarray:
    ok = isinstance(image, np.ndarray) and image.dtype == np.uint8
    if ok and image.ndim == 2:
        return image
    if ok and image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    got = f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}"
    raise FvError(
        f"find_markers: image is {got.strip()}; expected uint8 (H, W) infrared or (H, W, 3) RGB."
    )


def _check_ids(ids) -> frozenset[int] | None:
    if ids is None:
        return None
    try:
        values = list(ids)
    except TypeError:
        raise FvError(
            f"find_markers: ids is {ids!r}; expected AprilTag ids (integers) or None."
        ) from None
    if not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in values):
        raise FvError(
            f"find_markers: ids are {values!r}; expected AprilTag ids (integers) or None."
        )
    return frozenset(int(v) for v in values)


@functools.cache
def _detector() -> cv2.aruco.ArucoDetector:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    parameters = cv2.aruco.DetectorParameters()
    # The corners are refined here, from the edges; OpenCV's refinement would only cost time.
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    # Each cell's bit is read from its middle 40 % (OpenCV's default reads 74 %): on tags of
    # 3 px a cell the blurred edges of the neighbouring cells reach further in. Of 48
    # simulated tags 2.1 to 2.6 m away turned 25 to 45 degrees, 41 decode instead of 30,
    # none wrongly.
    parameters.perspectiveRemoveIgnoredMarginPerCell = 0.3
    return cv2.aruco.ArucoDetector(dictionary, parameters)


def _detect(grey: np.ndarray) -> tuple[list[np.ndarray], list[int]]:
    """OpenCV's detections: (4, 2) float64 corners each, and the ids."""
    corners, ids, _ = _detector().detectMarkers(grey)
    if ids is None:
        return [], []
    return [c.reshape(4, 2).astype(np.float64) for c in corners], [int(i) for i in ids.ravel()]


def _refuse_twins(ids: list[int], corners: list[np.ndarray]) -> None:
    seen: dict[int, np.ndarray] = {}
    for marker, quad in zip(ids, corners, strict=True):
        centre = quad.mean(axis=0)
        if marker in seen:
            first = seen[marker]
            raise StakeError(
                f"marker {marker} is in the image twice, at pixels ({first[0]:.1f}, "
                f"{first[1]:.1f}) and ({centre[0]:.1f}, {centre[1]:.1f}); expected one stake "
                "per tag id."
            )
        seen[marker] = centre


# --- refining the corners ---------------------------------------------------------------------


def _refine(grey: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Corners (4, 2), centre (2,) and its sigma from edge fits round OpenCV's ``quad``;
    None when a side cannot be fitted."""
    levels = _levels(grey, quad)
    frames = [_side_frame(quad, side) for side in range(4)]
    if levels is None or any(frame is None for frame in frames):
        return None
    # Across a side a cell is an eighth of the tag's width at right angles to it (from the
    # side to the opposite one), which foreshortening and shear make shorter than the side.
    middles, normals = np.array([f[0] for f in frames]), np.array([f[2] for f in frames])
    across = np.abs(np.sum((np.roll(middles, 2, axis=0) - middles) * normals, axis=1)) / TAG_CELLS
    if across.min() < _MIN_CELL_PX:
        return None
    reaches = np.clip(across - _BLUR_REACH, *_REACH)
    bands = [_band(grey, middle, along, normal, length / 2 - _CORNER_CLEAR, reach)
             for (middle, along, normal, length), reach in zip(frames, reaches, strict=True)]  # fmt: skip
    if any(len(band[2]) < _MIN_BAND_PIXELS for band in bands):
        return None
    fitted = _edge_fit(bands, levels)
    if fitted is None:
        return None
    sides = _Sides(*(np.array([frame[k] for frame in frames]) for k in range(3)), fitted[0])
    corners, centres = sides.corners_and_centre(sides.params[None])
    if not (np.isfinite(corners).all() and np.isfinite(centres).all()):
        return None
    return corners[0], centres[0], sides.centre_sigma(fitted[1])


@dataclasses.dataclass(frozen=True)
class _Sides:
    """The four fitted sides of a quad: each the line through ``middle + offset * normal``
    along ``along + slope * normal``. middle, along, normal : (4, 2); params : (4, 2) the
    fitted (offset px, slope)."""

    middle: np.ndarray
    along: np.ndarray
    normal: np.ndarray
    params: np.ndarray

    def corners_and_centre(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For a batch of params (B, 4, 2): corners (B, 4, 2), corner k where side k - 1
        meets side k, and centres (B, 2), where the diagonals cross (NaN where parallel)."""
        point = self.middle + params[..., :1] * self.normal
        direction = self.along + params[..., 1:] * self.normal
        perpendicular = np.stack([-direction[..., 1], direction[..., 0]], axis=-1)
        lines = np.concatenate(
            [perpendicular, -np.sum(perpendicular * point, axis=-1, keepdims=True)], axis=-1
        )
        corners = np.cross(np.roll(lines, 1, axis=-2), lines)
        diagonals = np.cross(corners[..., [0, 1], :], corners[..., [2, 3], :])
        centre = np.cross(diagonals[..., 0, :], diagonals[..., 1, :])
        with np.errstate(divide="ignore", invalid="ignore"):
            return corners[..., :2] / corners[..., 2:], centre[..., :2] / centre[..., 2:]

    def centre_sigma(self, covariances: np.ndarray) -> float:
        """RMS error of the centre, px, from each side's (offset, slope) covariance (4, 2, 2),
        propagated through the corners and diagonals by finite differences."""
        steps = np.array([1e-4, 1e-6])
        batch = np.repeat(self.params[None], 9, axis=0)
        for k in range(8):
            batch[k + 1, k // 2, k % 2] += steps[k % 2]
        _, centres = self.corners_and_centre(batch)
        jacobian = (centres[1:] - centres[0]).T / np.tile(steps, 4)
        blocks = np.zeros((8, 8))
        for k, covariance in enumerate(covariances):
            blocks[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = covariance
        variance = float(np.trace(jacobian @ blocks @ jacobian.T))
        return math.hypot(math.sqrt(max(variance, 0.0)), _SIGMA_FLOOR)


def _levels(image: np.ndarray, quad: np.ndarray) -> tuple[float, float] | None:
    """The tag's dark and bright levels: the medians at the centres of its 28 border cells
    and along the quiet zone half a cell outside them; None for a tag without contrast."""
    centres = (np.arange(TAG_CELLS) + 0.5) / TAG_CELLS
    first, last = np.zeros(TAG_CELLS) + centres[0], np.zeros(TAG_CELLS) + centres[-1]
    border = np.concatenate(
        [np.column_stack(pair) for pair in
         ((centres, first), (centres, last), (first, centres), (last, centres))]
    )  # fmt: skip
    ring = (border - 0.5) * (1 + 2 / (TAG_CELLS - 1)) + 0.5
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    homography = cv2.getPerspectiveTransform(square, quad.astype(np.float32))
    dark, bright = (
        float(np.median(_bilinear(image, cv2.perspectiveTransform(grid[None], homography)[0])))
        for grid in (border, ring)
    )
    if not bright - dark > 5.0:
        return None
    return dark, bright


def _bilinear(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n,) values of ``image`` at points (n, 2) (u, v), bilinearly, clamped to the image."""
    height, width = image.shape
    u = np.clip(points[:, 0], 0, width - 1)
    v = np.clip(points[:, 1], 0, height - 1)
    u0, v0 = (
        np.minimum(np.floor(u).astype(int), width - 2),
        np.minimum(np.floor(v).astype(int), height - 2),
    )
    fu, fv = u - u0, v - v0
    top = image[v0, u0] * (1 - fu) + image[v0, u0 + 1].astype(np.float64) * fu
    bottom = image[v0 + 1, u0] * (1 - fu) + image[v0 + 1, u0 + 1].astype(np.float64) * fu
    return top * (1 - fv) + bottom * fv


def _side_frame(quad: np.ndarray, side: int):
    """Side ``side`` of ``quad`` (from corner ``side`` to the next): its middle, direction and
    outward normal (2,) each and its length, px; None when too short to fit."""
    start, end = quad[side], quad[(side + 1) % 4]
    length = float(np.hypot(*(end - start)))
    if not length >= _MIN_SIDE_PX:
        return None
    along = (end - start) / length
    normal = np.array([along[1], -along[0]])
    middle = (start + end) / 2
    if normal @ (middle - quad.mean(axis=0)) < 0:
        normal = -normal
    return middle, along, normal, length


def _band(image, middle, along, normal, half_length, reach):
    """The pixels within ``half_length`` of ``middle`` along the side and ``reach`` across
    it: their coordinates along (a) and across (d, outwards) and their values."""
    height, width = image.shape
    extent = np.abs(along) * half_length + np.abs(normal) * reach
    low, high = np.floor(middle - extent).astype(int), np.ceil(middle + extent).astype(int)
    # A band that leaves the image is not fitted: the tag is cut by the border.
    if (low < 0).any() or high[0] >= width or high[1] >= height:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    v, u = np.mgrid[low[1] : high[1] + 1, low[0] : high[0] + 1]
    du, dv = u.ravel() - middle[0], v.ravel() - middle[1]
    a = du * along[0] + dv * along[1]
    d = du * normal[0] + dv * normal[1]
    inside = (np.abs(a) <= half_length) & (np.abs(d) <= reach)
    values = image[v.ravel()[inside], u.ravel()[inside]].astype(np.float64)
    return a[inside], d[inside], values


def _edge_fit(bands, levels) -> tuple[np.ndarray, np.ndarray] | None:
    """Each side's band fitted with ``Phi((d - offset - slope a) / blur)``, the values scaled
    so the tag's dark level is 0 and its bright level 1; the four sides at once.

    Levenberg-Marquardt steps on Huber-weighted residuals (one robust scale for the tag),
    each side from the offset where as many of its pixels are dark as its band's share
    inside the edge. Returns the sides' (offset, slope) (4, 2) and covariances (4, 2, 2), or
    None when a side does not settle on an edge (a blur under two pixels, within two pixels
    of the start).
    """
    counts = np.array([len(band[2]) for band in bands])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    side = np.repeat(np.arange(4), counts)
    a, d, values = (np.concatenate([band[k] for band in bands]) for k in range(3))
    values = (values - levels[0]) / (levels[1] - levels[0])
    reach = np.maximum.reduceat(np.abs(d), starts)
    dark_share = np.add.reduceat((values < 0.5).astype(np.float64), starts) / counts
    params = np.column_stack([reach * (2 * dark_share - 1), np.zeros(4), np.full(4, 0.8)])
    residual, jacobian = _edge_model(params[side], a, d, values)
    scale = _robust_scale(residual)
    weight = _huber(residual, scale)
    damping = np.full(4, 1e-3)
    for step_index in range(_STEPS):
        normal, gradient, cost = _normal_equations(jacobian, residual, weight, starts)
        damped = normal + damping[:, None, None] * (normal * np.eye(3))
        try:
            step = np.linalg.solve(damped, gradient[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return None
        trial = params + step
        trial[:, 2] = np.clip(trial[:, 2], 0.2, 3.0)
        trial_residual, trial_jacobian = _edge_model(trial[side], a, d, values)
        better = np.add.reduceat(weight * trial_residual**2, starts) < cost
        params[better] = trial[better]
        moved = better[side]
        residual[moved], jacobian[moved] = trial_residual[moved], trial_jacobian[moved]
        damping = np.where(better, np.maximum(damping / 10, 1e-6), damping * 10)
        if step_index == 0:
            # The first step takes out most of the start's offsets, which set the first scale.
            scale = _robust_scale(residual)
        weight = _huber(residual, scale)
        if np.abs(step[:, :2]).max() < 1e-3:
            break
    if not (
        np.all((params[:, 2] > 0.2) & (params[:, 2] < 2.0)) and np.abs(params[:, 0]).max() < 2.0
    ):
        return None
    normal, _, cost = _normal_equations(jacobian, residual, weight, starts)
    dof = np.maximum(np.add.reduceat(weight, starts) - 3, 1.0)
    inflation = _correlation_inflation(a, d, residual * np.sqrt(weight), side)
    try:
        covariance = np.linalg.inv(normal) * (inflation * cost / dof)[:, None, None]
    except np.linalg.LinAlgError:
        return None
    return params[:, :2].copy(), covariance[:, :2, :2]


def _correlation_inflation(a, d, residual, side) -> np.ndarray:
    """(4,) how much more each side's fit varies than independent residuals would make it:
    ``(1 + rho) / (1 - rho)`` for the correlation ``rho`` of neighbouring residuals along the
    side. Sensor noise is independent from pixel to pixel (1); the emitter's dots, each
    spread over a few pixels by the blur, are not."""
    row = np.round(d)
    order = np.lexsort((a, row, side))
    r, a, row, side = residual[order], a[order], row[order], side[order]
    pairs = (side[1:] == side[:-1]) & (row[1:] == row[:-1]) & (np.diff(a) < 1.5)
    shared = np.bincount(side[1:][pairs], (r[1:] * r[:-1])[pairs], minlength=4)
    rho = np.clip(shared / np.maximum(np.bincount(side, r * r, minlength=4), 1e-12), 0.0, 0.8)
    return (1 + rho) / (1 - rho)


def _normal_equations(jacobian, residual, weight, starts):
    """Per side: the weighted normal matrix (4, 3, 3), gradient (4, 3) and cost (4,)."""
    weighted = jacobian * weight[:, None]
    outer = weighted[:, :, None] * jacobian[:, None, :]
    normal = np.add.reduceat(outer, starts, axis=0)
    gradient = np.add.reduceat(weighted * residual[:, None], starts, axis=0)
    return normal, gradient, np.add.reduceat(weight * residual**2, starts)


def _robust_scale(residual: np.ndarray) -> float:
    """The residuals' robust sigma: 1.4826 times the median absolute residual."""
    return 1.4826 * float(np.median(np.abs(residual))) + 1e-6


def _huber(residual: np.ndarray, scale: float) -> np.ndarray:
    """Huber weights of residuals beyond ``_HUBER`` robust sigmas ``scale``."""
    ratio = np.abs(residual) / (_HUBER * scale)
    return np.where(ratio <= 1, 1.0, 1.0 / np.maximum(ratio, 1e-12))


def _edge_model(params, a, d, values):
    """Residuals (n,) of the blurred step edge, params (n, 3) per pixel, and their Jacobian
    (n, 3) with respect to (offset, slope, blur)."""
    offset, slope, blur = params.T
    z = (d - offset - slope * a) / blur
    # Far from the edge the density is 0: its tiny values would square into subnormal
    # numbers, which slow every product with them a hundredfold.
    density = np.where(np.abs(z) < 8.0, np.exp(-0.5 * z * z), 0.0)
    term = -density / (math.sqrt(2 * math.pi) * blur)
    return values - ndtr(z), np.column_stack([term, term * a, term * z])


# --- the 3D point -----------------------------------------------------------------------------


def _check_point_args(depth, intrinsics, marker) -> None:
    check_depth_image(depth, intrinsics, caller="marker_point")
    if not isinstance(marker, Marker):
        raise FvError(f"marker_point: marker is {type(marker).__name__}; expected a Marker.")


def _quad_depth(depth, intrinsics, marker) -> tuple[np.ndarray, np.ndarray]:
    """Rays (N, 3) and depths (N,) of the pixels with depth inside the shrunk quad."""
    inner = _shrunk(marker.corners, 1.0 / TAG_CELLS)
    height, width = depth.shape
    low = np.clip(np.floor(inner.min(axis=0)).astype(int), 0, [width - 1, height - 1])
    high = np.clip(np.ceil(inner.max(axis=0)).astype(int), 0, [width - 1, height - 1])
    mask = np.zeros((high[1] - low[1] + 1, high[0] - low[0] + 1), np.uint8)
    # Vertices in 1/16 px (4 fractional bits), so the quad is rasterised at sub-pixel accuracy.
    vertices = np.round((inner - low) * 16).astype(np.int32)
    cv2.fillConvexPoly(mask, vertices, 1, cv2.LINE_8, 4)
    v, u = np.nonzero(mask)
    v, u = v + low[1], u + low[0]
    z = depth[v, u]
    valid = np.isfinite(z) & (z > 0)
    if valid.sum() < _MIN_DEPTH_PIXELS:
        raise StakeError(
            f"marker {marker.id}: only {int(valid.sum())} pixels inside the tag at "
            f"({marker.centre[0]:.1f}, {marker.centre[1]:.1f}) have depth; expected at least "
            f"{_MIN_DEPTH_PIXELS}."
        )
    return intrinsics.rays(u[valid], v[valid]), z[valid]


def _shrunk(corners: np.ndarray, share: float) -> np.ndarray:
    """The quad's corners moved in by ``share`` of the tag each side, through the homography
    of the unit square (so a cell stays a cell under perspective)."""
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
    homography = cv2.getPerspectiveTransform(square.astype(np.float32), corners.astype(np.float32))
    inner = square * (1 - 2 * share) + share
    return cv2.perspectiveTransform(inner[None], homography)[0].astype(np.float64)


def _check_plane(marker, z, sigma, fitted, inliers) -> None:
    """Refuse a plane that most of the depth is not on, or that it lies on with residuals
    beyond the sensor's noise (a plane tilted across a step holds three quarters of it, each
    sample within three sigmas, but spread evenly over them)."""
    if inliers.mean() < _MIN_PLANE_SHARE:
        raise StakeError(
            f"marker {marker.id}: the depth over the tag fits no plane (only "
            f"{int(inliers.sum())} of {len(z)} pixels lie within three sensor sigmas of the "
            "best one); expected the tag on a flat plate."
        )
    ratio = math.sqrt(float(np.mean(((fitted - z)[inliers] / sigma[inliers]) ** 2)))
    if ratio > _MAX_NOISE_RATIO:
        raise StakeError(
            f"marker {marker.id}: the depth over the tag fits no plane (its residuals are "
            f"{ratio:.1f} times the sensor's noise); expected the tag on a flat plate."
        )


def _sigma_along_ray(design, q, inliers, coef, centre_ray, z_centre) -> float:
    """The plane's depth sigma at the centre, as a distance along the ray, metres."""
    rows = design[inliers]
    residual = q[inliers] - rows @ coef
    samples = max(len(residual) / _PIXELS_PER_SAMPLE, 4.0)
    variance_q = float(np.sum(residual**2)) / max(len(residual) - 3, 1)
    unscaled = np.linalg.inv(rows.T @ rows)[2, 2] * len(residual) / samples
    sigma_z = z_centre**2 * math.sqrt(max(variance_q * unscaled, 0.0))
    return float(sigma_z * np.linalg.norm(centre_ray))
