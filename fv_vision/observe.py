"""The depth of the surface at a sub-pixel, robust to holes, flying pixels and depth edges.

A stake is observed at a pixel, usually on a round target a few pixels across; the raw depth
there may be missing (a hole), wrong (a flying pixel between two surfaces) or on the far side
of an edge. So the depth is read from the surface *around* the pixel: on a plane, inverse
depth is linear in (u, v) (``1/z = (n · ((u - ppx)/fx, (v - ppy)/fy, 1)) / d`` for the plane
``n · p = d``), so a plane is fitted to 1/z over the (2 radius + 1)² window, robustly (the
most support near the centre among planes through sample triples, refitted by least squares),
samples further than three sensor sigmas from it are left out, and the plane's depth at the
pixel is the answer. This is pixel geometry only: no IFC, no stakes file.

Example: a wall tilted about the camera's y axis, ``z = 2 + x / 2``, with no data at the
pixel asked for.

    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=40, height=24, fx=40.0, fy=40.0, ppx=20.0, ppy=12.0)
    >>> v, u = np.mgrid[0:24, 0:40]
    >>> depth = 2.0 / (1.0 - 0.5 * (u - cam.ppx) / cam.fx)
    >>> depth[12, 30] = np.nan
    >>> round(depth_at(depth, 30.0, 12.0, cam), 9)
    2.285714286
    >>> round(2.0 / (1.0 - 0.5 * (30.0 - cam.ppx) / cam.fx), 9)   # the plane's depth there
    2.285714286
"""

from __future__ import annotations

import math

import numpy as np

from .camera import D455, Intrinsics, StereoSensor
from .errors import FvError, SeedError

__all__ = ["check_depth_image", "depth_at", "inverse_depth_plane"]

# Depth samples within this many sensor sigmas of the fitted surface count as on it.
_INLIER_SIGMAS = 3.0
# The filtered depth is an average of millimetre levels; below this its noise model is moot.
_MIN_SIGMA = 0.0005
# Fewer samples than this on the surface leave its plane (three unknowns) barely determined.
_MIN_SAMPLES = 6
# Sample triples tried for the robust plane: with half the window on the pixel's surface, the
# chance that none of 64 triples lies wholly on it is below 1e-3.
_HYPOTHESES = 64
# Least-squares refits after the robust pick; the inliers settle in one or two.
_REFITS = 3


def depth_at(
    depth: np.ndarray,
    u: float,
    v: float,
    intrinsics: Intrinsics,
    *,
    sensor: StereoSensor = D455,
    radius: int = 4,
) -> float:
    """The depth of the surface at sub-pixel ``(u, v)``, metres, from a plane fitted around it.

    depth : (H, W) float, metres along the optical axis, NaN (or <= 0) where no data; a
        filtered image (:func:`fv_vision.filters.filter_capture`) or one frame. Not changed.
    u, v : the pixel, (column, row); the centre of the top-left pixel is (0, 0).
    intrinsics : the depth stream's, for its shape and focal length (the noise model).
    sensor : the stereo noise model that sets which samples lie on the surface.
    radius : half the window's side, pixels (>= 1): samples within ``radius`` of the pixel
        are fitted, those nearer the pixel weigh more.

    Returns the plane's depth at the pixel, float, metres, > 0. Raises :class:`SeedError`
    when the pixel is outside the image, has fewer than six samples with depth around it, or
    the samples fit no surface; :class:`FvError` for arguments of the wrong kind.
    """
    _check(depth, u, v, intrinsics, sensor, radius)
    uu, vv, z = _window(depth, u, v, radius)
    design = np.column_stack([uu, vv, np.ones_like(uu)])
    sigma = np.maximum(sensor.depth_rms(z, intrinsics.fx), _MIN_SIGMA)
    # Samples near the pixel count more, so that a window across a depth edge takes the
    # surface the pixel is on, not the larger one.
    weight = np.exp(-(uu**2 + vv**2) / (2.0 * (radius / 2.0) ** 2))
    coef, inliers = inverse_depth_plane(design, z, sigma, weight=weight)
    if inliers.sum() < _MIN_SAMPLES:
        raise SeedError(
            f"the depth around pixel ({u:g}, {v:g}) fits no surface (only "
            f"{int(inliers.sum())} of {len(z)} pixels agree); expected the stake on a surface."
        )
    value = float(1.0 / coef[2])
    if not (math.isfinite(value) and value > 0):
        raise SeedError(f"the depth around pixel ({u:g}, {v:g}) gives no surface there.")
    return value


def check_depth_image(depth, intrinsics, *, caller: str) -> None:
    """Refuse (:class:`FvError`, naming ``caller``) a depth that is no (H, W) float image in
    metres, or intrinsics that are not its."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "f":
        got = getattr(depth, "dtype", type(depth).__name__)
        raise FvError(
            f"{caller}: depth is {got} {getattr(depth, 'shape', '')}; expected (H, W) float "
            "metres, NaN = no data."
        )
    if not isinstance(intrinsics, Intrinsics) or depth.shape != intrinsics.shape:
        raise FvError(
            f"{caller}: the depth is {depth.shape[1]}x{depth.shape[0]}; expected the "
            "Intrinsics of that image."
        )


def _check(depth, u, v, intrinsics, sensor, radius) -> None:
    check_depth_image(depth, intrinsics, caller="depth_at")
    if not isinstance(sensor, StereoSensor):
        raise FvError(f"depth_at: sensor is {sensor!r}; expected a StereoSensor.")
    if not (isinstance(radius, int | np.integer) and radius >= 1):
        raise FvError(f"depth_at: radius is {radius!r}; expected a whole number of pixels >= 1.")
    height, width = depth.shape
    if not (math.isfinite(u) and math.isfinite(v)):
        raise SeedError(f"pixel ({u:g}, {v:g}) is not a pixel; expected finite numbers.")
    if not (-0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5):
        raise SeedError(f"pixel ({u:g}, {v:g}) is outside the {width}x{height} depth image.")


def _window(depth, u, v, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples with depth within ``radius`` of the pixel: (N,) offsets u, v from it and z."""
    height, width = depth.shape
    cu, cv = int(round(u)), int(round(v))
    rows = slice(max(cv - radius, 0), min(cv + radius + 1, height))
    cols = slice(max(cu - radius, 0), min(cu + radius + 1, width))
    vv, uu = np.mgrid[rows, cols]
    z = depth[rows, cols]
    valid = np.isfinite(z) & (z > 0)
    if valid.sum() < _MIN_SAMPLES:
        raise SeedError(
            f"pixel ({u:g}, {v:g}) has depth at only {int(valid.sum())} pixels within "
            f"{radius} px; expected the stake on a surface the camera sees."
        )
    return uu[valid] - u, vv[valid] - v, z[valid]


def inverse_depth_plane(
    design: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
    *,
    weight: np.ndarray | None = None,
    most: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The plane in inverse depth that most of the samples lie on, robustly, refitted by
    least squares: ``(coef (3,), inliers (N,) bool)`` with ``1 / z ≈ design @ coef``.

    design : (N, 3) float64, each sample's two image coordinates (any linear ones: pixel
    offsets, or normalised ray components) and 1; z : (N,) depths, metres, > 0; sigma : (N,)
    the sensor's noise there, metres. A sample within three sigmas of a plane is on it. The
    plane is picked among those through sample triples (and the flat one at the median depth)
    by the most ``weight`` on it (default one each), scored on an even subsample of ``most``
    samples when there are more; then refitted on every sample. One fit for
    :func:`depth_at` and the markers' points (:func:`fv_vision.markers.marker_point`).
    """
    q = 1.0 / z
    pick = np.arange(len(z))
    if most is not None and len(z) > most:
        pick = np.linspace(0, len(z) - 1, most).astype(int)
    rows, z_pick = design[pick], z[pick]
    weight = np.ones(len(pick)) if weight is None else np.asarray(weight)[pick]
    triples = np.random.default_rng(0).integers(0, len(pick), size=(_HYPOTHESES, 3))
    systems = rows[triples]
    solvable = np.abs(np.linalg.det(systems)) > 1e-9
    planes = np.linalg.solve(systems[solvable], q[pick][triples[solvable]][..., None])[..., 0]
    # The median depth as a flat plane is one hypothesis: it wins where the samples are flat.
    planes = np.vstack([[0.0, 0.0, 1.0 / np.median(z)], planes])
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (
            np.abs(1.0 / (rows @ planes.T) - z_pick[:, None])
            <= (_INLIER_SIGMAS * sigma[pick])[:, None]
        )
        best = planes[np.argmax(weight @ inside)]
        inliers = np.abs(1.0 / (design @ best) - z) <= _INLIER_SIGMAS * sigma
    return _refit(design, q, z, sigma, inliers)


def _refit(design, q, z, sigma, inliers) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane (3,) in inverse depth on ``inliers``, and the inliers it keeps."""
    for _ in range(_REFITS):
        coef = np.linalg.lstsq(design[inliers], q[inliers], rcond=None)[0]
        refit = np.abs(1.0 / (design @ coef) - z) <= _INLIER_SIGMAS * sigma
        if refit.sum() < _MIN_SAMPLES or np.array_equal(refit, inliers):
            break
        inliers = refit
    return coef, inliers
