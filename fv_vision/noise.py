"""Which depth noise model a capture gets, and a measured one when the camera is not known.

Every threshold of the filters and of the plane growth follows the camera's one-frame depth
noise ``sigma(z)``. For a named D4xx (or another camera in
:data:`~fv_vision.camera.KNOWN_SENSORS`) the model comes from its data sheet; for an unknown
camera, assuming a D455 is wrong by a factor of two or more (a Kinect v1 frame got the D455
model in issue 9), so the law is measured from the capture itself:

- with several frames, from the temporal spread of each pixel (robust: its median absolute
  deviation), binned by depth;
- with one frame, from the residuals of small local plane fits (robust: the median absolute
  residual of each window, fitted again without its outliers), binned by depth.

The per-bin figures are fitted with ``sigma = a z²`` (stereo), ``a z`` and ``a`` (constant),
and the law that fits best in log space is used (z² when the depths span too little to tell).

Example: a simulated D455 capture whose device name was lost.

    >>> import dataclasses
    >>> from fv_vision import sim
    >>> shot = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.5), frames=10,
    ...                             intrinsics=sim.d455_intrinsics(424, 240), seed=1)
    >>> model, reason = noise_model(dataclasses.replace(shot.capture, device=None))
    >>> reason.split(":")[0]
    'no device named; noise estimated from 10 frames'
    >>> noise_model(shot.capture)[1]
    "device 'Intel RealSense D455 (simulated)' → D455 model"
    >>> noise_model(shot.capture, sensor="Azure Kinect")[1]
    '--sensor Azure Kinect'
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .camera import D455, NoiseLaw, NoiseModel, known_sensor_for_device, sensor_named
from .capture import Capture
from .errors import CaptureError

__all__ = ["noise_model", "estimate_noise", "NoiseEstimate"]

# 1.4826 x a median absolute deviation estimates sigma of normal data, unmoved by outliers.
_MAD_TO_SIGMA = 1.4826
# Pixels sampled per axis step: a 640 x 480 capture gives about 19 000 pixels (more than
# enough for a median per depth bin), and the estimate costs a few tens of milliseconds.
_STRIDE = 4
# Depth bins 10 % wide (a log scale: z² changes by 21 % across one), each with at least this
# many samples, so that a bin's median is within a few per cent of its value.
_BIN_RATIO = 1.10
_MIN_SAMPLES = 200
# With depths spanning less than this ratio the laws cannot be told apart: assume z².
_MIN_SPAN = 1.5
# Another law replaces z² only when its log misfit is below this share of z²'s.
_CLEARLY_BETTER = 0.7
# One-frame plane windows: 7 x 7 pixels, long enough (49 samples) for a robust residual and
# short enough to stay on one surface; a window needs all its pixels with data.
_WINDOW = 7


@dataclasses.dataclass(frozen=True)
class NoiseEstimate:
    """A noise law measured from a capture, with the per-depth figures it was fitted to.

    law : the fitted :class:`~fv_vision.camera.NoiseLaw` (its ``depth_rms(z, fx)``).
    method : "temporal" (spread over frames) or "local planes" (one frame).
    depths, sigmas : (B,) float64 metres: bin centres and the measured sigma in each.
    misfit : {power: RMS of log(measured / law)} for the three laws tried.
    """

    law: NoiseLaw
    method: str
    depths: np.ndarray
    sigmas: np.ndarray
    misfit: dict[int, float]


def noise_model(capture: Capture, *, sensor: str | None = None) -> tuple[NoiseModel, str]:
    """The noise model to filter and grow planes with, and one sentence saying why.

    sensor : a name from :data:`~fv_vision.camera.KNOWN_SENSORS` (``--sensor``), which wins;
        else the capture's device name when it is a known camera; else the law measured from
        the capture (:func:`estimate_noise`).

    Returns (model, reason); the model has ``name`` and ``depth_rms(z, fx)``.
    Raises CaptureError for an unknown ``sensor`` name (the sentence lists the known ones)
    or when the noise cannot be measured.
    """
    if sensor is not None:
        return sensor_named(sensor), f"--sensor {sensor}"
    known = known_sensor_for_device(capture.device)
    if known is not None:
        return known, f"device {capture.device!r} → {known.name} model"
    estimate = estimate_noise(capture)
    law = estimate.law
    why = "no device named" if not capture.device else f"device {capture.device!r} not known"
    fx = capture.intrinsics.fx
    at_1m = 1000 * float(law.depth_rms(1.0, fx))
    if estimate.method == "temporal":
        return law, (
            f"{why}; noise estimated from {capture.frames} frames: {at_1m:.1f} mm at 1 m, "
            f"{_LAW[law.power]}"
        )
    # One frame's local plane fits see only the noise that differs from pixel to pixel; a
    # stereo camera's noise is also correlated over its matching window (the estimate read
    # 20 % low on the simulator, a third of the D435 bag's model), so it is a lower bound: it
    # can raise the model above the D455's (a noisier camera, a Kinect), never lower it.
    z = float(np.median(capture.depth[0][capture.depth[0] > 0])) * capture.depth_scale
    read, floor = (1000 * float(m.depth_rms(z, fx)) for m in (law, FALLBACK_SENSOR))
    if read <= floor:
        return FALLBACK_SENSOR, (
            f"{why}; one frame's local plane fits read {read:.1f} mm at its {z:.1f} m, no more "
            f"than a {FALLBACK_SENSOR.name} ({floor:.1f} mm), so the {FALLBACK_SENSOR.name} model "
            "is used (one frame cannot see correlated noise; more frames or --sensor tell it)"
        )
    return law, (
        f"{why}; noise estimated from one frame: {at_1m:.1f} mm at 1 m, {_LAW[law.power]} "
        "(a lower bound: one frame cannot see correlated noise)"
    )


_LAW = {0: "constant", 1: "z law", 2: "z² law"}
#: The model of a camera that names no device, unless its data show it noisier (the paper's
#: camera; :func:`fv_vision.camera.sensor_for_device` falls back to it too).
FALLBACK_SENSOR = D455


def estimate_noise(capture: Capture) -> NoiseEstimate:
    """The one-frame depth noise law of a capture, measured from its own frames.

    Three frames or more: the temporal spread of each sampled pixel with data in every
    frame (1.4826 x its median absolute deviation about its median, with the quantisation
    of the depth unit taken out); fewer: the robust residual of 7 x 7 local plane fits of
    the first frame. Either is binned by depth and fitted with ``a z²``, ``a z`` and ``a``.

    Note that the temporal spread leaves out the part of the noise that is the same in
    every frame (D4xx depth has one, from the projector pattern and the texture): the
    figure is the noise the temporal filter sees, which can be below the one-frame RMS.

    Raises CaptureError naming the capture when too few pixels have depth to measure.
    """
    if capture.frames >= 3:
        depths, sigmas, method = *_temporal_samples(capture), "temporal"
    else:
        depths, sigmas, method = *_plane_samples(capture), "local planes"
    centres, values = _binned(depths, sigmas)
    if len(centres) == 0:
        raise CaptureError(
            f"{capture.source or 'capture'}: too few pixels with depth to measure the noise "
            f"(need {_MIN_SAMPLES} at one depth); name the camera with --sensor."
        )
    law, misfit = _fit_law(centres, values, capture.intrinsics.fx)
    return NoiseEstimate(law, method, centres, values, misfit)


def _temporal_samples(capture: Capture) -> tuple[np.ndarray, np.ndarray]:
    """Depth (m) and temporal sigma (m) of sampled pixels with data in every frame."""
    stack = capture.depth[:, ::_STRIDE, ::_STRIDE].reshape(capture.frames, -1)
    stack = stack[:, np.all(stack != 0, axis=0)].astype(np.float64)
    centre = np.median(stack, axis=0)
    # D4xx depth comes in disparity steps (1/32 px: 5 mm at 2.5 m on a D455), so a MAD of
    # so few distinct values is coarse: it only sets which samples are outliers (beyond 4
    # robust sigma, at least 2 units: flying pixels), and the spread is the inliers' std.
    mad = np.median(np.abs(stack - centre), axis=0)
    window = np.maximum(4.0 * _MAD_TO_SIGMA * mad, 2.0)
    inlier = np.abs(stack - centre) <= window
    n = inlier.sum(axis=0)
    mean = np.sum(stack * inlier, axis=0) / n
    variance = np.sum(((stack - mean) * inlier) ** 2, axis=0) / np.maximum(n - 1, 1)
    # Rounding to whole units adds 1/12 unit² of variance (Sheppard's correction).
    variance -= 1.0 / 12.0
    keep = (n >= max(3, capture.frames // 2)) & (variance > 0)
    sigma = np.sqrt(variance[keep]) * capture.depth_scale
    return centre[keep] * capture.depth_scale, sigma * _static_factor(capture)


def _static_factor(capture: Capture) -> float:
    """How much larger one frame's noise is than its part that changes from frame to frame.

    Stereo depth has a part that is the same in every frame (projector pattern, texture,
    calibration), which no temporal spread shows. Local plane fits see both parts on one
    frame, and only the changing part on the difference of two frames (where the surface
    cancels); their ratio scales the temporal spread up, whatever the spatial correlation
    of the noise (it lowers both alike). At least 1.
    """
    # Every other image row (windows 7 px wide, 14 px tall) at half the cost: 3 000 windows
    # of a 640 x 480 frame still give the ratio within a few per cent.
    first, second = capture.depth_m(0)[::2], capture.depth_m(1)[::2]
    one = _window_sigma(first, inverse=True)
    both = np.isfinite(one) & np.isfinite(
        difference := _window_sigma(
            (first - second) / np.sqrt(2.0), inverse=False, valid=np.isfinite(first)
        )
    )
    if np.count_nonzero(both) < _MIN_SAMPLES:
        return 1.0
    return max(1.0, float(np.median(one[both] / np.maximum(difference[both], 1e-12))))


def _plane_samples(capture: Capture) -> tuple[np.ndarray, np.ndarray]:
    """Depth (m) and residual sigma (m) of 7 x 7 windows of frame 0 fitted with a plane."""
    z = capture.depth_m(0)
    sigma = _window_sigma(z, inverse=True)
    centre = _blocks(z)[0]
    centre = np.median(centre, axis=1)
    variance = sigma**2 - capture.depth_scale**2 / 12.0
    keep = np.isfinite(variance) & (variance > 0)
    return centre[keep], np.sqrt(variance[keep])


def _blocks(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, 49) values of the image's 7 x 7 windows, and which windows have every pixel."""
    rows, cols = (n // _WINDOW for n in image.shape)
    blocks = image[: rows * _WINDOW, : cols * _WINDOW].reshape(rows, _WINDOW, cols, _WINDOW)
    blocks = blocks.transpose(0, 2, 1, 3).reshape(-1, _WINDOW * _WINDOW)
    return blocks, np.all(np.isfinite(blocks), axis=1)


def _window_sigma(image: np.ndarray, *, inverse: bool, valid=None) -> np.ndarray:
    """(B,) robust residual sigma, metres, of a plane fitted to each 7 x 7 window; NaN if any
    pixel has no data. ``inverse``: fit 1 / z (a plane in depth) and give depth residuals."""
    blocks, full = _blocks(image if valid is None else np.where(valid, image, np.nan))
    values = blocks[full]
    # On a plane inverse depth is linear in the pixel: fit a + b u + c v to 1 / z.
    fitted = 1.0 / values if inverse else values
    v, u = np.mgrid[:_WINDOW, :_WINDOW].reshape(2, -1) - (_WINDOW - 1) / 2
    design = np.stack([np.ones_like(u), u, v], axis=1)
    weights = np.ones_like(fitted)
    for _ in range(2):
        residual = _weighted_residual(design, fitted, weights)
        scale = _MAD_TO_SIGMA * np.median(np.abs(residual), axis=1, keepdims=True)
        weights = (np.abs(residual) <= 3.0 * np.maximum(scale, 1e-12)).astype(np.float64)
    residual = _weighted_residual(design, fitted, weights)
    # n / (n - 3) for the three fitted parameters; a 1/z residual times z² is a depth one.
    dof = _WINDOW * _WINDOW / (_WINDOW * _WINDOW - 3)
    sigma = _MAD_TO_SIGMA * np.median(np.abs(residual), axis=1) * np.sqrt(dof)
    if inverse:
        sigma *= np.median(values, axis=1) ** 2
    out = np.full(len(blocks), np.nan)
    out[full] = sigma
    return out


def _weighted_residual(design: np.ndarray, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Residuals of per-row weighted least squares fits of ``design`` (n, 3) to (B, n)."""
    outer = (design[:, :, None] * design[:, None, :]).reshape(len(design), -1)
    normal = (weights @ outer).reshape(-1, 3, 3)
    rhs = (weights * values) @ design
    coeffs = np.linalg.solve(normal, rhs[..., None])[..., 0]
    return values - coeffs @ design.T


def _binned(depths: np.ndarray, sigmas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median depth and median sigma of each 10 %-wide depth bin with enough samples."""
    if len(depths) == 0:
        return np.empty(0), np.empty(0)
    index = np.floor(np.log(depths) / np.log(_BIN_RATIO)).astype(np.int64)
    centres, values = [], []
    for bin_index in np.unique(index):
        inside = index == bin_index
        if np.count_nonzero(inside) >= _MIN_SAMPLES:
            centres.append(np.median(depths[inside]))
            values.append(np.median(sigmas[inside]))
    return np.asarray(centres), np.asarray(values)


def _fit_law(depths: np.ndarray, sigmas: np.ndarray, fx: float) -> tuple[NoiseLaw, dict]:
    """The best of sigma = a z^p, p in (2, 1, 0), fitted in log space (z² if undecidable)."""
    logs = np.log(sigmas)
    misfit, scales = {}, {}
    for power in (2, 1, 0):
        # The median in log space: a bin on an edge or a curved surface does not pull it.
        offset = float(np.median(logs - power * np.log(depths)))
        scales[power] = float(np.exp(offset))
        misfit[power] = float(np.sqrt(np.mean((logs - power * np.log(depths) - offset) ** 2)))
    span = float(depths.max() / depths.min())
    best = min(misfit, key=misfit.get)
    # The stereo law is the prior: another law must fit clearly better to replace it.
    power = 2 if span < _MIN_SPAN or misfit[best] > _CLEARLY_BETTER * misfit[2] else best
    name = f"measured ({_LAW[power]})"
    return NoiseLaw(name, at_1m=scales[power], power=power, fx_ref=fx), misfit
