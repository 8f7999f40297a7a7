"""Turn a stack of noisy depth frames into one clean depth image, without moving surfaces.

The paper combines several frames "over a short span of time" and then smooths them
spatially before growing a plane. Both steps here are built so that they reduce noise but
keep the geometry where it is (the measurements in ``docs/filters.md``):

- :func:`temporal_filter` takes, per pixel, the median of the frames that have data, then
  the mean of the samples within ``k`` sigma of it, where sigma is the sensor's noise at
  that depth. A flying pixel (a sample that jumped to the background or in between) is left
  out instead of pulling the mean; a pixel with data in too few frames becomes no data.
- :func:`spatial_filter` averages inverse depth over a small window. On a plane ``1 / z`` is
  linear in ``(u, v)``, so the mean over a window that is symmetric about the centre equals
  the centre's value: neighbours are taken in opposite pairs, and a pair only when both lie
  within ``k`` sigma of the centre's depth. The average never reaches across a depth step or
  a hole, and it does not shift a plane when some neighbours are missing.

Example: thirty noisy frames of a wall 1 m in front of a D455.

    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=64, height=48, fx=428.0, fy=428.0, ppx=32.0, ppy=24.0)
    >>> rng = np.random.default_rng(0)
    >>> frames = np.rint(1000 + rng.normal(0, 2, (30, 48, 64))).astype(np.uint16)
    >>> depth = spatial_filter(temporal_filter(frames, 0.001, fx=cam.fx), cam)
    >>> depth.shape, depth.dtype
    ((48, 64), dtype('float64'))
    >>> abs(np.nanmean(depth) - 1.0) < 1e-4, bool(np.nanstd(depth) < 1e-3)
    (True, True)
"""

from __future__ import annotations

import math

import numpy as np

from .camera import D455, Intrinsics, StereoSensor, sensor_for_device
from .capture import Capture
from .errors import CaptureError, FvError

__all__ = ["temporal_filter", "spatial_filter", "filter_capture", "default_fx"]

# The median absolute deviation of normally distributed values is 0.6745 sigma: times this, a
# MAD (or the median of absolute residuals about the fit) estimates sigma, unmoved by outliers.
MAD_TO_SIGMA = 1.4826

# The depth imagers of the D4xx family see about 87 degrees across; used for the noise
# model when a caller gives no focal length.
_D4XX_HFOV_DEG = 87.0


def default_fx(width: int) -> float:
    """The focal length, pixels, of a D4xx depth stream ``width`` pixels wide (87° across).

    >>> round(default_fx(848), 1)
    446.8
    """
    return 0.5 * width / math.tan(math.radians(_D4XX_HFOV_DEG / 2))


def temporal_filter(
    depth: np.ndarray,
    depth_scale: float,
    *,
    persistence: float = 0.3,
    sensor: StereoSensor = D455,
    fx: float | None = None,
    k: float = 3.0,
) -> np.ndarray:
    """One depth image from N frames of a stationary view, robust to dropouts and flying pixels.

    depth : (N, H, W) uint16, raw depth units, 0 = no data. Not modified.
    depth_scale : metres per depth unit (0.001 for D4xx).
    persistence : a pixel has data in the result only when at least this fraction of the
        frames had data there (librealsense's temporal filter "persistency"), in (0, 1].
    sensor, fx : the noise model, ``sensor.depth_rms(z, fx)`` metres at depth z; ``fx``
        defaults to :func:`default_fx` of the image width.
    k : samples further than ``k`` sigma (at least one depth unit) from the pixel's median
        are left out of its mean.

    Returns (H, W) float64, metres, NaN where no data.
    """
    _check_stack(depth)
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise FvError(f"depth_scale is {depth_scale}; expected metres per unit > 0.")
    if not (0.0 < persistence <= 1.0):
        raise FvError(f"persistence is {persistence}; expected a fraction in (0, 1].")
    if not k > 0:
        raise FvError(f"k is {k}; expected a positive number of sigmas.")
    frames, height, width = depth.shape
    fx = default_fx(width) if fx is None else _check_fx(fx)

    count = np.zeros((height, width), np.uint16)
    for frame in depth:
        count += frame != 0
    centre = _median_of_valid(depth, count)
    # The window is in raw units; at least one unit so that quantised depth keeps its
    # neighbouring levels (at 1 m a D455's noise is only about two units).
    sigma = sensor.depth_rms(centre * depth_scale, fx) / depth_scale
    half_width = np.maximum(k * sigma, 1.0)
    # Depth is whole units, so the window's ends round inwards to whole units; the lower
    # end is at least 1, which leaves no-data samples out.
    lower = np.clip(np.ceil(centre - half_width), 1, 65535).astype(np.uint16)
    upper = np.clip(np.floor(centre + half_width), 0, 65535).astype(np.uint16)
    total = np.zeros((height, width), np.uint32)
    inliers = np.zeros((height, width), np.uint16)
    inside = np.empty((height, width), bool)
    below = np.empty((height, width), bool)
    for frame in depth:
        np.greater_equal(frame, lower, out=inside)
        np.less_equal(frame, upper, out=below)
        inside &= below
        total += frame * inside
        inliers += inside
    keep = (count >= max(1, math.ceil(persistence * frames - 1e-9))) & (inliers > 0)
    result = np.full((height, width), np.nan)
    result[keep] = total[keep] / inliers[keep] * depth_scale
    return result


def spatial_filter(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    *,
    sensor: StereoSensor = D455,
    radius: int = 2,
    k: float = 3.0,
) -> np.ndarray:
    """Smooth a depth image without moving its planes or its edges.

    depth : (H, W) float64, metres, NaN where no data (the size of ``intrinsics``). Not modified.
    intrinsics : the depth stream's; its ``fx`` sets the noise model.
    sensor : the noise model, ``sensor.depth_rms(z, fx)`` metres at depth z.
    radius : the window is (2 radius + 1) pixels square.
    k : a pair of opposite neighbours joins the average only when both are within ``k``
        sigma of the centre's depth.

    Returns (H, W) float64, metres, NaN exactly where ``depth`` has no data.
    """
    z = _check_image(depth, intrinsics)
    if not (isinstance(radius, int | np.integer) and radius >= 0):
        raise FvError(f"radius is {radius!r}; expected a whole number of pixels >= 0.")
    if not k > 0:
        raise FvError(f"k is {k}; expected a positive number of sigmas.")
    valid = np.isfinite(z)
    if radius == 0 or not valid.any():
        return z.copy()
    height, width = z.shape
    # float32 is exact enough (a part in 10^7 of 1/z is 0.1 um at 1 m) and twice as fast.
    z32 = z.astype(np.float32)
    tolerance = (k * sensor.depth_rms(z, intrinsics.fx)).astype(np.float32)
    inverse = np.full_like(z32, np.nan)
    np.divide(np.float32(1.0), z32, out=inverse, where=valid)
    padded_z = np.pad(z32, radius, constant_values=np.nan)
    padded_q = np.pad(inverse, radius, constant_values=np.nan)

    def shifted(padded: np.ndarray, dv: int, du: int) -> np.ndarray:
        return padded[radius + dv : radius + dv + height, radius + du : radius + du + width]

    total = np.where(valid, inverse, np.float32(0.0))
    weight = valid.astype(np.float32)
    ahead, behind, both = (np.empty((height, width), np.float32) for _ in range(3))
    for dv, du in _half_window(radius):
        np.subtract(shifted(padded_z, dv, du), z32, out=ahead)
        np.subtract(shifted(padded_z, -dv, -du), z32, out=behind)
        pair = (np.abs(ahead, out=ahead) <= tolerance) & (np.abs(behind, out=behind) <= tolerance)
        np.add(shifted(padded_q, dv, du), shifted(padded_q, -dv, -du), out=both)
        total += np.where(pair, both, np.float32(0.0))
        weight += pair
        weight += pair  # two samples a pair
    # Pixels with no pair of neighbours keep their depth exactly.
    smoothed = valid & (weight > 1)
    result = z.copy()
    result[smoothed] = weight[smoothed] / total[smoothed].astype(np.float64)
    return result


def filter_capture(
    capture: Capture,
    *,
    persistence: float = 0.3,
    radius: int = 2,
    k: float = 3.0,
    spatial: bool = True,
) -> np.ndarray:
    """The capture's frames filtered in time, then in space: the image a plane is grown on.

    The noise model is the capture's camera (:func:`~fv_vision.camera.sensor_for_device`)
    at its depth focal length. ``spatial=False`` stops after the temporal step.
    Returns (H, W) float64, metres, NaN where no data.
    """
    sensor = sensor_for_device(capture.device)
    fx = capture.intrinsics.fx
    depth = temporal_filter(
        capture.depth, capture.depth_scale, persistence=persistence, sensor=sensor, fx=fx, k=k
    )
    if not spatial:
        return depth
    return spatial_filter(depth, capture.intrinsics, sensor=sensor, radius=radius, k=k)


def _median_of_valid(depth: np.ndarray, count: np.ndarray) -> np.ndarray:
    # np.median over axis 0 of a (30, 480, 848) stack takes several times as long as sorting
    # it lane by lane. Subtracting one wraps no data (0) round to 65535, so it sorts last.
    frames, height, width = depth.shape
    lanes = (depth - np.uint16(1)).reshape(frames, -1).T.copy()
    lanes.sort(axis=1)
    middle = np.maximum(count.reshape(-1).astype(np.intp) - 1, 0) // 2
    centre = lanes.reshape(-1)[np.arange(height * width) * frames + middle]
    return centre.reshape(height, width).astype(np.float64) + 1.0


def _half_window(radius: int) -> list[tuple[int, int]]:
    """One offset (dv, du) of each opposite pair in a (2r+1)^2 window, the centre left out."""
    return [
        (dv, du)
        for dv in range(0, radius + 1)
        for du in range(-radius, radius + 1)
        if dv > 0 or du > 0
    ]


def _check_stack(depth: np.ndarray) -> None:
    if not isinstance(depth, np.ndarray) or depth.dtype != np.uint16 or depth.ndim != 3:
        got = getattr(depth, "dtype", type(depth).__name__)
        shape = getattr(depth, "shape", "?")
        raise CaptureError(f"depth is {got} {shape}; expected uint16 (N, H, W) raw depth units.")
    if depth.shape[0] == 0:
        raise CaptureError("depth has no frames; expected uint16 (N, H, W) with N >= 1.")


def _check_fx(fx: float) -> float:
    if not (np.isfinite(fx) and fx > 0):
        raise FvError(f"fx is {fx}; expected a focal length in pixels > 0.")
    return float(fx)


def _check_image(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """The depth image as float64 metres with NaN for no data, after checking its contract."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "f":
        got = getattr(depth, "dtype", type(depth).__name__)
        shape = getattr(depth, "shape", "?")
        raise FvError(f"depth is {got} {shape}; expected float (H, W) metres, NaN = no data.")
    if depth.shape != intrinsics.shape:
        raise FvError(
            f"depth is {depth.shape[1]}x{depth.shape[0]} but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}."
        )
    z = np.asarray(depth, np.float64)
    # fmin / fmax skip NaN: one pass each, where masking the finite values costs several.
    low, high = np.fmin.reduce(z, axis=None), np.fmax.reduce(z, axis=None)
    if low <= 0 or high == np.inf:
        raise FvError(
            f"depth has values from {low} to {high}; expected metres > 0, NaN where no data."
        )
    return z
