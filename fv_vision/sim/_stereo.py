"""The D4xx stereo model: what the camera does to the geometric depth, in disparity space."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import ndimage

from ..errors import FvError

DEPTH_SCALE = 0.001  # metres per depth unit, the D4xx default


@dataclasses.dataclass(frozen=True)
class StereoModel:
    """What a D4xx stereo camera does to the geometric depth. Each effect has one field.

    The defaults describe a D455 indoors at 848 x 480 with the emitter on, and are what
    :func:`simulate_capture` uses with ``noise=True``; :meth:`ideal` switches every effect off.

    disparity_rms : RMS disparity error, px; None takes the sensor's ``subpixel`` (0.08 px on
        D4xx, Intel's figure for a textured scene), which gives depth RMS
        ``z² · subpixel / (fx · baseline)``: 2.0 mm at 1 m, 7.9 mm at 2 m on a D455.
    static_fraction : the share of the disparity noise *variance* that is fixed for the whole
        capture (0.35, a judgement: Intel publishes no split). Real D4xx depth does not average
        to the truth over time, since the projector pattern, the scene texture and the
        calibration leave a stable error; with 0.35 a 30-frame mean keeps about 60 % of the
        single-frame RMS, where white temporal noise would keep 18 %.
    correlation_px : the standard deviation, px, of the Gaussian that correlates the noise
        over neighbouring pixels (1.0): block matching over a window shares errors between
        neighbours. The field is renormalised so each pixel's RMS is ``disparity_rms``.
    disparity_step : subpixel quantum, px (1/32: D4xx disparities carry 5 fractional bits).
        Depth is then rounded to the 1 mm depth unit.
    dropout : per-frame chance that any pixel has no depth (0.002: fill rates of 99+ % on
        textured indoor scenes).
    edge_dropout : per-frame chance of no depth for pixels within a pixel of a depth edge
        (0.25: matching windows that straddle an edge often fail the left-right check).
    flying : per-frame chance that a pixel whose footprint straddles a depth edge reports a
        disparity between foreground and background, weighted by how much of the pixel each
        covers (0.3).
    edge_jump : the depth step, m, that counts as a depth edge (0.02 m; a 2x4 turned away
        from the camera has no step between its front and side faces).
    subsamples : sub-pixel rays per axis used to find how much of a pixel each surface covers
        at depth edges (3, so 9 rays a pixel).
    shadows : background seen by the left (depth) imager but hidden from the right imager,
        ``baseline`` to its right, gets no depth: the invalid band left of near objects.
    min_z, max_z : the working range, m (0.4 m: the D455's min-Z at 848 x 480; 10 m).
        Depth outside it is reported as 0.

    Example:
        >>> StereoModel().static_fraction, StereoModel.ideal().shadows
        (0.35, False)
    """

    disparity_rms: float | None = None
    static_fraction: float = 0.35
    correlation_px: float = 1.0
    disparity_step: float = 1 / 32
    dropout: float = 0.002
    edge_dropout: float = 0.25
    flying: float = 0.3
    edge_jump: float = 0.02
    subsamples: int = 3
    shadows: bool = True
    min_z: float = 0.4
    max_z: float = 10.0

    def __post_init__(self) -> None:
        if self.disparity_rms is not None and not at_least(self.disparity_rms, 0.0):
            raise FvError(f"disparity_rms is {self.disparity_rms}; expected pixels >= 0 or None.")
        for name in ("static_fraction", "dropout", "edge_dropout", "flying"):
            value = getattr(self, name)
            if not (at_least(value, 0.0) and value <= 1.0):
                raise FvError(f"{name} is {value}; expected a fraction between 0 and 1.")
        for name in ("correlation_px", "disparity_step", "min_z"):
            if not at_least(getattr(self, name), 0.0):
                raise FvError(f"{name} is {getattr(self, name)}; expected a number >= 0.")
        if not (at_least(self.edge_jump, 0.0) and self.edge_jump > 0):
            raise FvError(f"edge_jump is {self.edge_jump}; expected metres > 0.")
        if not (isinstance(self.subsamples, int) and self.subsamples >= 1):
            raise FvError(f"subsamples is {self.subsamples!r}; expected an integer >= 1.")
        if not self.max_z > self.min_z:
            raise FvError(f"max_z is {self.max_z}; expected metres beyond min_z = {self.min_z}.")

    @classmethod
    def ideal(cls) -> StereoModel:
        """A perfect depth camera: the geometric depth, rounded only to the depth unit."""
        return cls(
            disparity_rms=0.0,
            disparity_step=0.0,
            dropout=0.0,
            edge_dropout=0.0,
            flying=0.0,
            shadows=False,
            min_z=0.0,
            max_z=math.inf,
        )


def at_least(value: float, low: float) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value >= low


def stereo_frames(scene, camera, sensor, model, frames, rng) -> np.ndarray:
    """The D4xx model, frame by frame in disparity space: (N, H, W) uint16 depth units."""
    focal_baseline = camera.fx * sensor.baseline
    valid = np.isfinite(scene.depth) & ~scene.shadow
    disparity = np.zeros(scene.depth.shape)
    np.divide(focal_baseline, scene.depth, out=disparity, where=valid)
    rms = sensor.subpixel if model.disparity_rms is None else model.disparity_rms
    static = np.sqrt(model.static_fraction) * rms * _correlated_noise(rng, disparity.shape, model)
    fly_disparity = focal_baseline * (
        scene.mixed_cover / scene.mixed_near + (1 - scene.mixed_cover) / scene.mixed_far
    )
    edge_index = np.flatnonzero(scene.edge)
    out = np.zeros((frames, *disparity.shape), np.uint16)
    for frame in range(frames):
        d = disparity.copy()
        if model.flying > 0:
            flies = rng.random(len(fly_disparity)) < model.flying
            d.flat[scene.mixed_index[flies]] = fly_disparity[flies]
        if rms > 0:
            temporal = _correlated_noise(rng, d.shape, model)
            d += static + np.sqrt(1 - model.static_fraction) * rms * temporal
        if model.disparity_step > 0:
            d = np.round(d / model.disparity_step) * model.disparity_step
        ok = valid & (d > 0)
        if model.dropout > 0:
            ok &= rng.random(d.shape) >= model.dropout
        if model.edge_dropout > 0:
            ok.flat[edge_index] &= rng.random(len(edge_index)) >= model.edge_dropout
        out[frame] = _to_depth_units(d, ok, focal_baseline, model)
    return out


def _to_depth_units(disparity, ok, focal_baseline, model) -> np.ndarray:
    z = np.full(disparity.shape, np.inf)
    np.divide(focal_baseline, disparity, out=z, where=ok)
    units = np.round(z / DEPTH_SCALE)
    keep = ok & (z >= model.min_z) & (z <= model.max_z) & (units >= 1) & (units <= 65535)
    return np.where(keep, units, 0).astype(np.uint16)


def _correlated_noise(rng, shape, model) -> np.ndarray:
    """A zero-mean field with unit RMS per pixel, Gaussian-correlated over correlation_px."""
    field = rng.standard_normal(shape, dtype=np.float32)
    sigma = model.correlation_px
    if sigma == 0:
        return field
    field = ndimage.gaussian_filter(field, sigma, mode="wrap")
    return field / _kernel_rms(sigma)


def _kernel_rms(sigma: float) -> float:
    # The RMS of unit white noise after the filter is the root of the kernel's energy.
    radius = int(4.0 * sigma + 0.5)
    delta = np.zeros((4 * radius + 3, 4 * radius + 3))
    delta[2 * radius + 1, 2 * radius + 1] = 1.0
    kernel = ndimage.gaussian_filter(delta, sigma, mode="constant")
    return float(np.sqrt(np.sum(kernel**2)))
