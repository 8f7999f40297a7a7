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

import concurrent.futures
import functools
import math
import os
import warnings

import cv2
import numpy as np

from .camera import D455, Intrinsics, NoiseModel, sensor_for_device
from .capture import Capture
from .errors import CaptureError, FvError, FvWarning

__all__ = ["temporal_filter", "spatial_filter", "filter_capture", "default_fx"]

# The median absolute deviation of normally distributed values is 0.6745 sigma: times this, a
# MAD (or the median of absolute residuals about the fit) estimates sigma, unmoved by outliers.
MAD_TO_SIGMA = 1.4826

# The depth imagers of the D4xx family see about 87 degrees across; used for the noise
# model when a caller gives no focal length.
_D4XX_HFOV_DEG = 87.0

# A frame is part of the view when at most this share of its pixels lie outside the inlier
# window (k sigma, 3 by default) about the other frames' median. Gaussian noise puts 0.3 % of samples
# beyond 3 sigma and flying pixels at depth edges about 1 % more on a simulated D455; a
# noise model 1.5 times too small (3 sigma becomes 2: 4.6 %) stays under 10 %; a person
# walking through or a camera moved by a few centimetres changes far more of the image.
DISAGREEING_SHARE = 0.10
# Two frames cannot out-vote each other, and the median of two is their lower one, so
# their difference (sigma times the square root of 2) decides: the real D435 recording's
# two frames of one view already differ beyond 3 sigma on 7 % of the image. From three on.
_ONE_VIEW_FRAMES = 3

# Pixels per tile of the temporal filter: 30 uint16 rows of 16 384 (1 MB) stay in the cache.
_TILE = 16384
# The one-view check looks at every 4th pixel: 77 000 of a 640 x 480 image.
_CHECK_STRIDE = 4
_THREADS = min(4, os.cpu_count() or 1)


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
    sensor: NoiseModel = D455,
    fx: float | None = None,
    k: float = 3.0,
    one_view: bool = True,
    source: str = "",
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
    one_view : check that three frames or more are one stationary view (a frame with more
        than :data:`DISAGREEING_SHARE` of its pixels beyond ``k`` sigma of the median disagrees):
        frames that disagree with the others on a large part of the image are left out with
        an :class:`~fv_vision.errors.FvWarning` when most frames agree, else
        :class:`~fv_vision.errors.CaptureError`. ``source`` names the capture in messages.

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
    stack = depth.reshape(frames, height * width)
    result, disagreeing, split = _temporal_pass(stack, depth_scale, sensor, fx, k, persistence)
    if one_view and frames >= _ONE_VIEW_FRAMES:
        if disagreeing.max() > DISAGREEING_SHARE or split > DISAGREEING_SHARE:
            # Where two views are mixed about evenly the median is a patchwork of both, so
            # compare each frame with the frame that agreed best instead.
            disagreeing = _against_reference(
                stack, int(np.argmin(disagreeing)), depth_scale, sensor, fx, k
            )
        kept = _one_view(disagreeing, source, k)
        if len(kept) < frames:
            result = _temporal_pass(stack[kept], depth_scale, sensor, fx, k, persistence)[0]
    return result.reshape(height, width)


def spatial_filter(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    *,
    sensor: NoiseModel = D455,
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
    # float32 is exact enough (a part in 10^7 of 1/z is 0.1 um at 1 m) and twice as fast;
    # OpenCV's element-wise operations give the same float32 results as numpy's, faster.
    z32 = z.astype(np.float32)
    tolerance = (k * sensor.depth_rms(z, intrinsics.fx)).astype(np.float32)
    # No data is +inf in the shifted depths (never within tolerance: no pair) and 0 in the
    # shifted inverse depths, so no NaN reaches OpenCV's comparisons.
    far = np.where(valid, z32, np.float32(np.inf))
    inverse = np.zeros_like(z32)
    np.divide(np.float32(1.0), z32, out=inverse, where=valid)
    padded_z = np.pad(far, radius, constant_values=np.inf)
    padded_q = np.pad(inverse, radius, constant_values=0.0)

    def shifted(padded: np.ndarray, dv: int, du: int) -> np.ndarray:
        return padded[radius + dv : radius + dv + height, radius + du : radius + du + width]

    total = inverse.copy()
    weight = valid.astype(np.float32)
    for dv, du in _half_window(radius):
        ahead = cv2.absdiff(shifted(padded_z, dv, du), far)
        behind = cv2.absdiff(shifted(padded_z, -dv, -du), far)
        pair = cv2.compare(cv2.max(ahead, behind), tolerance, cv2.CMP_LE)
        both = cv2.add(shifted(padded_q, dv, du), shifted(padded_q, -dv, -du))
        cv2.add(total, both, dst=total, mask=pair)
        cv2.add(weight, 2.0, dst=weight, mask=pair)  # two samples a pair
    # Pixels with no pair of neighbours keep their depth exactly.
    smoothed = valid & (weight > 1)
    result = z.copy()
    result[smoothed] = weight[smoothed] / total[smoothed].astype(np.float64)
    return result


def filter_capture(
    capture: Capture,
    *,
    sensor: NoiseModel | None = None,
    persistence: float = 0.3,
    radius: int = 2,
    k: float = 3.0,
    spatial: bool = True,
    one_view: bool = True,
) -> np.ndarray:
    """The capture's frames filtered in time, then in space: the image a plane is grown on.

    sensor : the noise model; None takes the capture's camera
        (:func:`~fv_vision.camera.sensor_for_device`); :func:`fv_vision.noise.noise_model`
        gives one measured from the capture. Used at the capture's depth focal length.
    one_view : refuse frames that are not one stationary view (see :func:`temporal_filter`).
    ``spatial=False`` stops after the temporal step.

    Returns (H, W) float64, metres, NaN where no data.
    Raises CaptureError when most frames disagree with the others.
    """
    if sensor is None:
        sensor = sensor_for_device(capture.device)
    fx = capture.intrinsics.fx
    depth = temporal_filter(
        capture.depth,
        capture.depth_scale,
        persistence=persistence,
        sensor=sensor,
        fx=fx,
        k=k,
        one_view=one_view,
        source=capture.source,
    )
    if not spatial:
        return depth
    return spatial_filter(depth, capture.intrinsics, sensor=sensor, radius=radius, k=k)


def _temporal_pass(
    stack: np.ndarray,
    depth_scale: float,
    sensor: NoiseModel,
    fx: float,
    k: float,
    persistence: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The filtered pixels of (N, P) uint16 frames, and each frame's share that disagrees.

    Tile by tile, so that a tile's N rows stay in the cache through the sort and the means.
    Returns (P,) float64 metres (NaN = no data); (N,) float64: per frame, the share of its
    sampled pixels with data (where the result has data) beyond the inlier window; and the
    share of those pixels where fewer than 3/4 of the frames with data are inliers.
    """
    frames, pixels = stack.shape
    need = max(1, math.ceil(persistence * frames - 1e-9))
    network = _sorting_network(frames)
    result = np.full(pixels, np.nan)

    def tile(start: int) -> np.ndarray:
        block = stack[:, start : start + _TILE]
        out = result[start : start + _TILE]
        return _filter_tile(block, out, depth_scale, sensor, fx, k, need, network)

    # numpy releases the GIL in its loops, so tiles can run on both cores (on this loaded
    # shared machine it did not measurably help; on an idle one it should).
    if pixels <= _TILE:  # one tile (a crop round a tag): no pool to start and wait for
        counts = tile(0)
    else:
        with concurrent.futures.ThreadPoolExecutor(_THREADS) as pool:
            counts = sum(pool.map(tile, range(0, pixels, _TILE)))
    outside, compared = counts[:frames], counts[frames : 2 * frames]
    sampled, few = counts[2 * frames :]
    return result, outside / np.maximum(compared, 1), few / max(sampled, 1)


def _filter_tile(block, out, depth_scale, sensor, fx, k, need, network) -> np.ndarray:
    """Filter (N, T) uint16 ``block`` into ``out`` (T,) float64 metres; return the one-view
    counts: (N,) samples outside the window, (N,) samples compared, then sampled and few."""
    frames = len(block)
    count = np.count_nonzero(block, axis=0)
    centre = _median_of_valid(block, count, network)
    # The window is in raw units; at least one unit so that quantised depth keeps its
    # neighbouring levels (at 1 m a D455's noise is only about two units).
    sigma = sensor.depth_rms(centre * depth_scale, fx) / depth_scale
    half_width = np.maximum(k * sigma, 1.0)
    # Depth is whole units, so the window's ends round inwards to whole units; the lower
    # end is at least 1, which leaves no-data samples out.
    lower = np.clip(np.ceil(centre - half_width), 1, 65535).astype(np.uint16)
    upper = np.clip(np.floor(centre + half_width), 0, 65535).astype(np.uint16)
    kept = count >= need
    # The one-view check needs a share of the image, not every pixel: every 4th will do.
    kept_sample, lower_sample, upper_sample = (a[::_CHECK_STRIDE] for a in (kept, lower, upper))
    counts = np.zeros(2 * frames + 2, np.int64)
    total = np.zeros(block.shape[1], np.uint32)
    inliers = np.zeros(block.shape[1], np.uint16)
    for index, frame in enumerate(block):
        inside = (frame >= lower) & (frame <= upper)
        total += frame * inside
        inliers += inside
        sample = frame[::_CHECK_STRIDE]
        compared = np.count_nonzero((sample != 0) & kept_sample)
        counts[frames + index] = compared
        counts[index] = compared - np.count_nonzero(
            (sample >= lower_sample) & (sample <= upper_sample) & kept_sample
        )
    few = 4 * inliers[::_CHECK_STRIDE] < 3 * count[::_CHECK_STRIDE]
    counts[2 * frames :] = (np.count_nonzero(kept_sample), np.count_nonzero(few & kept_sample))
    keep = kept & (inliers > 0)
    out[keep] = total[keep] / inliers[keep] * depth_scale
    return counts


def _against_reference(
    stack: np.ndarray, reference: int, depth_scale: float, sensor: NoiseModel, fx: float, k: float
) -> np.ndarray:
    """(N,) share of each frame's sampled pixels beyond k sigma (of a difference: times the
    root of 2) of frame ``reference``, where both have data."""
    sample = stack[:, ::_CHECK_STRIDE]
    ref = sample[reference].astype(np.float64)
    has = ref > 0
    window = np.maximum(
        k * np.sqrt(2.0) * sensor.depth_rms(ref * depth_scale, fx) / depth_scale, 1.0
    )
    shares = np.zeros(len(stack))
    for index, frame in enumerate(sample):
        both = has & (frame > 0)
        beyond = np.abs(frame - ref) > window
        shares[index] = np.count_nonzero(beyond & both) / max(np.count_nonzero(both), 1)
    return shares


def _one_view(disagreeing: np.ndarray, source: str, k: float) -> np.ndarray:
    """The frames to keep, after refusing a capture that is not one view or warning."""
    odd = np.flatnonzero(disagreeing > DISAGREEING_SHARE)
    if len(odd) == 0:
        return np.arange(len(disagreeing))
    frames = len(disagreeing)
    name = source or "capture"
    share = round(100 * float(np.max(disagreeing[odd])))
    agreeing = np.flatnonzero(disagreeing <= DISAGREEING_SHARE)
    if 2 * len(odd) >= frames:
        raise CaptureError(
            f"{name}: {_frame_list(odd)} disagree with {_frame_list(agreeing)} on up to "
            f"{share} % of the image "
            f"(beyond {k:g} sigma of the noise); expected one stationary view."
        )
    warnings.warn(
        f"{name}: {_frame_list(odd)} disagree with the others on up to {share} % of the image "
        f"(beyond {k:g} sigma of the noise: the camera moved or something passed "
        f"through) and were left out; {frames - len(odd)} of {frames} frames were used.",
        FvWarning,
        stacklevel=3,
    )
    return agreeing


def _frame_list(indices: np.ndarray) -> str:
    """'frame 3', 'frames 5-9', 'frames 2, 5-9' for sorted frame indices."""
    runs, first = [], None
    for position, index in enumerate(indices):
        if first is None:
            first = index
        if position + 1 == len(indices) or indices[position + 1] != index + 1:
            runs.append(f"{first}" if first == index else f"{first}-{index}")
            first = None
    noun = "frame" if len(indices) == 1 else "frames"
    return f"{noun} {', '.join(runs)}"


def _median_of_valid(block: np.ndarray, count: np.ndarray, network) -> np.ndarray:
    """Per column of (N, P) uint16, the median of the non-zero values (float64; junk if none).

    A fixed network of min/max on whole rows sorts every column at once, several times
    faster than np.sort or np.median along the frames. Subtracting one wraps no data (0)
    round to 65535, so it sorts last and the median of the first ``count`` is the answer.
    """
    rows = list(block - np.uint16(1))
    spare = np.empty_like(rows[0])
    for a, b in network:
        np.minimum(rows[a], rows[b], out=spare)
        np.maximum(rows[a], rows[b], out=rows[b])
        rows[a], spare = spare, rows[a]
    middle = np.maximum(count - 1, 0) // 2
    ordered = np.stack(rows)
    return ordered[middle, np.arange(block.shape[1])].astype(np.float64) + 1.0


@functools.cache
def _sorting_network(n: int) -> tuple[tuple[int, int], ...]:
    """Comparators (low, high) that put the smallest ``n // 2 + 1`` of ``n`` inputs in order.

    Batcher's odd-even merge sort, without the comparators that only order the upper half:
    a median of up to ``n`` valid values never reads beyond rank ``(n - 1) // 2``.
    """
    needed = set(range(n // 2 + 1))
    pruned = []
    for a, b in reversed(_batcher(n)):
        if a in needed or b in needed:
            needed |= {a, b}
            pruned.append((a, b))
    return tuple(reversed(pruned))


def _batcher(n: int) -> list[tuple[int, int]]:
    """Batcher's odd-even merge sort for ``n`` inputs: comparator pairs (low, high) in order."""
    size = 1 << max(n - 1, 0).bit_length()
    pairs = []
    p = 1
    while p < size:
        step = p
        while step >= 1:
            for j in range(step % p, size - step, 2 * step):
                for i in range(min(step, size - j - step)):
                    a, b = i + j, i + j + step
                    if a // (2 * p) == b // (2 * p) and b < n:
                        pairs.append((a, b))
            step //= 2
        p *= 2
    return pairs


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
