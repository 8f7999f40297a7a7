"""The depth camera model: pinhole intrinsics, distortion, and the depth noise of known sensors.

Every part of FrameVision that turns pixels into metres or back goes through
:class:`Intrinsics`, so the camera frame is defined once (librealsense's: x right, y down,
z forward, origin at the depth imager; pixel ``(u, v)`` = (column, row), centre of the
top-left pixel at (0, 0)).

Example: deproject a pixel at 1 m and project it back.

    >>> cam = Intrinsics(width=848, height=480, fx=428.0, fy=428.0, ppx=424.0, ppy=240.0)
    >>> point = cam.deproject(np.array([524.0]), np.array([240.0]), np.array([1.0]))
    >>> point.round(4).tolist()
    [[0.2336, 0.0, 1.0]]
    >>> cam.project(point).round(6).tolist()
    [[524.0, 240.0]]
    >>> round(1000 * D455.depth_rms(1.0, cam.fx), 2)    # mm of noise at 1 m
    1.97
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .errors import CaptureError

__all__ = [
    "Intrinsics",
    "StereoSensor",
    "NoiseLaw",
    "NoiseModel",
    "D405",
    "D415",
    "D435",
    "D455",
    "L515",
    "AZURE_KINECT",
    "KINECT_V1",
    "KNOWN_SENSORS",
    "sensor_named",
    "known_sensor_for_device",
    "sensor_for_device",
]

DISTORTION_MODELS = ("none", "brown_conrady", "inverse_brown_conrady", "modified_brown_conrady")


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth stream, in pixels, with optional Brown–Conrady distortion.

    ``model`` is librealsense's distortion model name; ``coeffs`` are (k1, k2, p1, p2, k3).
    D4xx depth streams report ``brown_conrady`` with zero coefficients: no distortion.
    """

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: str = "none"
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise CaptureError(
                f"intrinsics: image size {self.width}x{self.height} must be positive."
            )
        if not (np.isfinite(self.fx) and np.isfinite(self.fy) and self.fx > 0 and self.fy > 0):
            raise CaptureError(
                f"intrinsics: fx={self.fx}, fy={self.fy}; expected positive focal lengths."
            )
        if not (np.isfinite(self.ppx) and np.isfinite(self.ppy)):
            raise CaptureError(
                f"intrinsics: ppx={self.ppx}, ppy={self.ppy}; expected finite numbers."
            )
        if self.model not in DISTORTION_MODELS:
            raise CaptureError(
                f"intrinsics: distortion model {self.model!r} is not one of {', '.join(DISTORTION_MODELS)}."
            )
        coeffs = tuple(float(c) for c in self.coeffs)
        if len(coeffs) != 5:
            raise CaptureError(
                f"intrinsics: expected 5 distortion coefficients, got {len(coeffs)}."
            )
        object.__setattr__(self, "coeffs", coeffs)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return (self.height, self.width)

    @property
    def distorted(self) -> bool:
        return self.model != "none" and any(c != 0.0 for c in self.coeffs)

    def deproject(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Pixels with depth to points.

        u, v : (...) float, pixels (column, row). z : (...) float, metres along the optical axis.
        Returns (..., 3) float64, metres, camera frame.
        """
        x, y = self._normalise(np.asarray(u, np.float64), np.asarray(v, np.float64))
        z = np.asarray(z, np.float64)
        return np.stack(np.broadcast_arrays(x * z, y * z, z), axis=-1)

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Pixels to rays with z = 1: (..., 3) float64, camera frame."""
        u = np.asarray(u, np.float64)
        return self.deproject(u, v, np.ones_like(u))

    def project(self, points: np.ndarray) -> np.ndarray:
        """Points to pixels.

        points : (..., 3) float64, metres, camera frame, z > 0. Returns (..., 2) float64 (u, v).
        """
        p = np.asarray(points, np.float64)
        x = p[..., 0] / p[..., 2]
        y = p[..., 1] / p[..., 2]
        if self.distorted:
            if self.model == "inverse_brown_conrady":
                x, y = _undistort(x, y, self.coeffs)
            else:
                x, y = _distort(x, y, self.coeffs)
        return np.stack([x * self.fx + self.ppx, y * self.fy + self.ppy], axis=-1)

    def _normalise(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = (u - self.ppx) / self.fx
        y = (v - self.ppy) / self.fy
        if self.distorted:
            if self.model == "inverse_brown_conrady":
                return _distort(x, y, self.coeffs)
            return _undistort(x, y, self.coeffs)
        return x, y

    def to_dict(self) -> dict:
        return dataclasses.asdict(self) | {"coeffs": list(self.coeffs)}


def _distort(x: np.ndarray, y: np.ndarray, c: tuple) -> tuple[np.ndarray, np.ndarray]:
    r2 = x * x + y * y
    f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
    xd = x * f + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x)
    yd = y * f + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y)
    return xd, yd


def _undistort(xd: np.ndarray, yd: np.ndarray, c: tuple) -> tuple[np.ndarray, np.ndarray]:
    # Fixed-point inversion of _distort, as librealsense does; converges in a few steps for
    # the mild distortion of depth imagers.
    x, y = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = x * x + y * y
        f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
        dx = 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x)
        dy = 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y)
        x = (xd - dx) / f
        y = (yd - dy) / f
    return x, y


@dataclasses.dataclass(frozen=True)
class StereoSensor:
    """The stereo parameters that set a stereo (or structured-light) camera's depth noise.

    RMS depth error at depth z is ``z² · subpixel / (fx · baseline)`` (Intel's D4xx tuning
    guide): ``baseline`` in metres, ``subpixel`` the RMS disparity error in pixels.
    """

    name: str
    baseline: float
    subpixel: float = 0.08

    def depth_rms(self, z: np.ndarray | float, fx: float) -> np.ndarray | float:
        """RMS depth noise, metres, at depth ``z`` (metres) for a focal length ``fx`` (pixels)."""
        return np.asarray(z, np.float64) ** 2 * self.subpixel / (fx * self.baseline)


@dataclasses.dataclass(frozen=True)
class NoiseLaw:
    """A depth noise law ``sigma(z) = at_1m · z**power`` metres, for cameras that are not D4xx.

    ``power`` is 0 (constant), 1 or 2. Time-of-flight noise does not depend on the focal
    length; a z² law is a disparity error, so with ``fx_ref`` (the focal length, pixels, it
    was measured at) it scales as ``fx_ref / fx`` for another focal length, like a
    :class:`StereoSensor`.

    >>> law = NoiseLaw("measured", at_1m=0.002, power=2, fx_ref=400.0)
    >>> round(1000 * float(law.depth_rms(2.0, 400.0)), 3), round(1000 * float(law.depth_rms(2.0, 800.0)), 3)
    (8.0, 4.0)
    """

    name: str
    at_1m: float
    power: int = 2
    fx_ref: float | None = None

    def __post_init__(self) -> None:
        if self.power not in (0, 1, 2):
            raise CaptureError(
                f"noise law {self.name!r}: power is {self.power}; expected 0, 1 or 2."
            )
        if not (np.isfinite(self.at_1m) and self.at_1m > 0):
            raise CaptureError(
                f"noise law {self.name!r}: sigma at 1 m is {self.at_1m}; expected metres > 0."
            )

    def depth_rms(self, z: np.ndarray | float, fx: float) -> np.ndarray | float:
        """RMS depth noise, metres, at depth ``z`` (metres) for a focal length ``fx`` (pixels)."""
        sigma = self.at_1m * np.asarray(z, np.float64) ** self.power
        if self.power == 2 and self.fx_ref is not None:
            sigma = sigma * (self.fx_ref / fx)
        return sigma


#: What has a ``depth_rms(z, fx)`` and a ``name``: every noise model the filters and the
#: plane growth accept.
NoiseModel = StereoSensor | NoiseLaw

# Intel RealSense D400 Series datasheet (doc. 337029): stereo baselines 18 mm (D405), 55 mm
# (D415), 50 mm (D435/D435i), 95 mm (D455). Subpixel 0.08 px RMS: Intel's "Tuning depth
# cameras for best performance" (depth RMS error = z² · subpixel / (fx · baseline)).
D405 = StereoSensor("D405", baseline=0.018)
D415 = StereoSensor("D415", baseline=0.055)
D435 = StereoSensor("D435", baseline=0.050)
D455 = StereoSensor("D455", baseline=0.095)
# Intel RealSense LiDAR Camera L515 datasheet: depth precision (1 sigma) about 2.5 mm at 1 m,
# growing to about 15.5 mm at 9 m: closer to linear than quadratic (time of flight).
L515 = NoiseLaw("L515", at_1m=0.0025, power=1)
# Microsoft, Azure Kinect DK hardware specification, depth camera: random error std <= 17 mm
# (systematic error < 11 mm + 0.1 % of distance). AMCW time of flight: noise about constant
# over the range; the figure is the specification's bound, so it is pessimistic.
AZURE_KINECT = NoiseLaw("Azure Kinect", at_1m=0.017, power=0)
# Khoshelham & Elberink 2012, "Accuracy and resolution of Kinect depth data for indoor mapping
# applications", Sensors 12(2): structured light triangulating over a 75 mm baseline; the
# random error grows with z² and reaches about 4 cm at 5 m, which at fx = 580 px is a
# disparity error of 0.04 · 580 · 0.075 / 25 = 0.07 px.
KINECT_V1 = StereoSensor("Kinect v1", baseline=0.075, subpixel=0.07)

#: The known sensors by the name ``--sensor`` takes (case-insensitive), aliases included.
KNOWN_SENSORS: dict[str, NoiseModel] = {
    "D405": D405,
    "D415": D415,
    "D435": D435,
    "D435i": D435,
    "D455": D455,
    "L515": L515,
    "Azure Kinect": AZURE_KINECT,
    "Kinect v1": KINECT_V1,
}

# Device names as cameras report them, most specific first ("Kinect" alone is the v1).
_DEVICE_PATTERNS: tuple[tuple[str, NoiseModel], ...] = (
    ("D405", D405),
    ("D415", D415),
    ("D435", D435),
    ("D455", D455),
    ("L515", L515),
    ("AZURE KINECT", AZURE_KINECT),
    ("KINECT V1", KINECT_V1),
    ("XBOX 360", KINECT_V1),
)


def sensor_named(name: str) -> NoiseModel:
    """The known sensor called ``name`` (as ``--sensor`` takes it, case-insensitive).

    >>> sensor_named("d435i").name
    'D435'
    >>> sensor_named("D999")
    Traceback (most recent call last):
    ...
    fv_vision.errors.CaptureError: unknown sensor 'D999'; expected one of D405, D415, D435, D435i, D455, L515, Azure Kinect, Kinect v1.
    """
    for key, sensor in KNOWN_SENSORS.items():
        if key.casefold() == str(name).strip().casefold():
            return sensor
    raise CaptureError(f"unknown sensor {name!r}; expected one of {', '.join(KNOWN_SENSORS)}.")


def known_sensor_for_device(name: str | None) -> NoiseModel | None:
    """The model of a camera from the device name it reports, or None when not known.

    >>> known_sensor_for_device("Intel RealSense D435I").name, known_sensor_for_device("Kinect")
    ('D435', None)
    """
    text = (name or "").upper()
    for pattern, sensor in _DEVICE_PATTERNS:
        if pattern in text:
            return sensor
    return None


def sensor_for_device(name: str | None) -> NoiseModel:
    """The noise model for a device name; the D455 (the paper's camera) if unknown.

    :func:`fv_vision.noise.noise_model` measures the noise instead of assuming a D455.

    >>> sensor_for_device("Intel RealSense D435I").name
    'D435'
    """
    return known_sensor_for_device(name) or D455
