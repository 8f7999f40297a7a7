"""Staked reference points: the stakes and observations CSVs, and the observed stakes.

Registration ties the camera to the project through stakes: points a surveyor has set out and
measured. Their **project coordinates** come from a stakes CSV (:func:`read_stakes`, header
``name,x,y,z[,marker]``, metres, project frame, or map coordinates converted through the
model's ``IfcMapConversion``; :func:`read_stake_markers` gives the AprilTag ids printed on
them); a model's own stake annotations and its georeference are :mod:`fv_bim.georef`'s. Their
**observations** say where each stake is in the capture (:func:`read_observations`, header
``name,u,v`` in pixels or ``name,x,y,z`` in metres, camera frame); :func:`observe` turns
pixels into camera points with the depth around them (:func:`fv_vision.observe.depth_at`),
and :func:`sightings` keeps the pixel and the depth apart, each with its standard deviation
(:class:`StakeSighting`), for the registration that weighs them. Names join the two.

Example: two stakes and the pixels where the camera sees them on a wall 2 m away.

    >>> import tempfile
    >>> from pathlib import Path
    >>> from fv_vision.camera import Intrinsics
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "stakes.csv").write_text("name,x,y,z\\nS1,1.0,2.0,0.0\\nS2,1.5,2.0,0.0\\n")
    >>> _ = (folder / "obs.csv").write_text("name,u,v\\nS1,20,12\\nS2,30,12\\n")
    >>> read_stakes(folder / "stakes.csv")["S2"].tolist()
    [1.5, 2.0, 0.0]
    >>> cam = Intrinsics(width=40, height=24, fx=40.0, fy=40.0, ppx=20.0, ppy=12.0)
    >>> wall = np.full((24, 40), 2.0)
    >>> points = observe(read_observations(folder / "obs.csv"), wall, cam)
    >>> points["S2"].round(6).tolist()
    [0.5, 0.0, 2.0]
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fv_vision.camera import D455, Intrinsics, StereoSensor, sensor_for_device
from fv_vision.capture import Capture
from fv_vision.errors import CaptureError, SeedError, StakeError
from fv_vision.filters import filter_capture
from fv_vision.markers import TAG_IDS
from fv_vision.observe import depth_at

from .georef import map_conversion
from .model import Model

__all__ = [
    "CRS",
    "DEFAULT_SIGMA_PX",
    "MARKER_IDS",
    "MAX_STAKE_COORDINATE",
    "STATIC_NOISE_SHARE",
    "Observations",
    "StakeSighting",
    "depth_noise_share",
    "observe",
    "read_observations",
    "read_stake_markers",
    "read_stakes",
    "sightings",
]

#: The frames stake coordinates can be given in (``read_stakes(crs=...)``, ``--stakes-crs``).
CRS = ("project", "map")
#: The largest coordinate a stakes or observations CSV may hold, in the file's unit. UTM
#: northings reach 1e7 m, which is 1e10 in a millimetre map unit; anything larger is a typo
#: or garbage, and numbers near 1e308 overflow in the registration's sums of squares.
MAX_STAKE_COORDINATE = 1e10
#: The ids of the AprilTag 36h11 family (587 codes), which a stakes CSV's ``marker`` names.
MARKER_IDS = TAG_IDS
#: The standard deviation, pixels, of each of u and v of a stake's pixel picked by hand.
DEFAULT_SIGMA_PX = 1.0
#: The share of a D4xx's one-frame depth noise *variance* that is the same in every frame (the
#: projector's pattern, the scene's texture, the calibration), which averaging frames leaves.
#: Intel publishes no split; 0.35 is the judgement the simulator is built on
#: (:class:`fv_vision.sim.StereoModel`, ``static_fraction``).
STATIC_NOISE_SHARE = 0.35
_STAKES_HEADER = "name,x,y,z"


# ----------------------------------------------------------------------------- reading CSV


def read_stakes(
    path: str | os.PathLike, *, crs: str = "project", model: Model | None = None
) -> dict[str, np.ndarray]:
    """Read surveyed stakes from a CSV with header ``name,x,y,z[,marker]``.

    path : the CSV; blank lines are skipped, other columns (``marker`` too, see
        :func:`read_stake_markers`) are ignored.
    crs : ``"project"`` (x, y, z in metres, project frame) or ``"map"`` (x, y, z are Easting,
        Northing and height in the map CRS's unit, converted through ``model``'s
        IfcMapConversion, see :class:`fv_bim.georef.MapConversion`).
    model : the georeferenced model; needed for ``crs="map"``.

    Returns stake name → (3,) float64, metres, project frame, in file order. Raises
    :class:`StakeError` naming the file, the line and the field.
    """
    if crs not in CRS:
        raise StakeError(f"stakes crs {crs!r} is not one of {', '.join(CRS)}.")
    if crs == "map" and model is None:
        raise StakeError(
            f"{path}: map coordinates need the model whose IfcMapConversion converts them."
        )
    rows = _read_rows(path, ("x", "y", "z"), what="stake")
    stakes = {name: np.array(values, np.float64) for name, values, _line in rows}
    if crs == "map":
        conversion = map_conversion(model)
        projected = conversion.to_project(np.array(list(stakes.values())))
        stakes = dict(zip(stakes, projected, strict=True))
    return stakes


def read_stake_markers(path: str | os.PathLike) -> dict[str, int]:
    """The AprilTag 36h11 id printed on each stake of a stakes CSV: its ``marker`` column.

    A stake whose ``marker`` cell is empty is a plain stake and is not listed; a file without
    the column has no markers. The rest of the file is checked as :func:`read_stakes` checks
    it. Returns stake name → id (0 to 586), in file order. Raises :class:`StakeError` naming
    the file and the line for an id that is not a whole number of the family, and naming both
    lines for an id printed on two stakes.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "stakes.csv"
        >>> _ = path.write_text("name,x,y,z,marker\\nS1,0,0,0,7\\nS2,1,0,0,\\nS3,0,1,0,12\\n")
        >>> read_stake_markers(path)
        {'S1': 7, 'S3': 12}
    """
    path = Path(path)
    header_line, header, lines = _read_csv(path, _STAKES_HEADER)
    rows = _rows(path, header_line, header, lines, ("x", "y", "z"), "stake")
    if "marker" not in header:
        return {}
    column = header.index("marker")
    markers: dict[str, int] = {}
    lines_of: dict[int, tuple[str, int]] = {}
    for (name, _values, number), (_number, row) in zip(rows, lines, strict=True):
        text = row[column].strip() if column < len(row) else ""
        if not text:
            continue
        if not (text.isascii() and text.isdigit() and int(text) in MARKER_IDS):
            raise StakeError(
                f"{path} line {number}: field marker of stake {name!r} is {text!r}; expected an "
                f"AprilTag 36h11 id, a whole number from 0 to {MARKER_IDS[-1]}, or nothing for a "
                "plain stake."
            )
        marker = int(text)
        if marker in lines_of:
            other, line = lines_of[marker]
            raise StakeError(
                f"{path}: marker {marker} is on stake {other!r} (line {line}) and on stake "
                f"{name!r} (line {number}); expected each AprilTag id on one stake."
            )
        lines_of[marker] = (name, number)
        markers[name] = marker
    return markers


def _read_rows(path, columns: tuple[str, ...], *, what: str) -> list[tuple[str, list[float], int]]:
    """(name, values, line) for each data line of a CSV with ``name`` and ``columns``."""
    path = Path(path)
    header_line, header, lines = _read_csv(path, ",".join(("name", *columns)))
    return _rows(path, header_line, header, lines, columns, what)


def _read_csv(path: Path, expected: str) -> tuple[int, list[str], list[tuple[int, list[str]]]]:
    """The header's line number, its lower-case cells, and the non-blank lines after it."""
    if not path.is_file():
        raise StakeError(f"{path}: no such file; expected a CSV with header {expected}.")
    try:
        with path.open(newline="", encoding="utf-8-sig") as stream:
            table = [(number, row) for number, row in enumerate(csv.reader(stream), start=1)]
    except (UnicodeDecodeError, csv.Error) as error:
        raise StakeError(f"{path}: cannot be read as CSV ({error}).") from None
    table = [(number, row) for number, row in table if any(cell.strip() for cell in row)]
    if not table:
        raise StakeError(f"{path}: the file is empty; expected a header {expected}.")
    header_line, header = table[0][0], [cell.strip().lower() for cell in table[0][1]]
    if len(table) == 1:
        raise StakeError(f"{path}: the file has a header but no rows.")
    return header_line, header, table[1:]


def _rows(
    path: Path, header_line: int, header, lines, columns, what: str
) -> list[tuple[str, list[float], int]]:
    expected = ",".join(("name", *columns))
    missing = [c for c in ("name", *columns) if c not in header]
    if missing:
        raise StakeError(
            f"{path} line {header_line}: the header has no {', '.join(missing)}; "
            f"expected {expected}."
        )
    index = {name: header.index(name) for name in ("name", *columns)}
    seen: dict[str, int] = {}
    rows = []
    for number, row in lines:
        cells = [cell.strip() for cell in row] + [""] * len(header)
        name = cells[index["name"]]
        if not name:
            raise StakeError(f"{path} line {number}: the {what} has no name.")
        if name in seen:
            raise StakeError(
                f"{path} line {number}: {what} {name!r} appears twice (also line {seen[name]})."
            )
        seen[name] = number
        values = []
        for column in columns:
            text = cells[index[column]]
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise StakeError(
                    f"{path} line {number}: field {column} of {what} {name!r} is {text!r}; "
                    "expected a number."
                )
            if abs(value) > MAX_STAKE_COORDINATE:
                raise StakeError(
                    f"{path} line {number}: field {column} of {what} {name!r} is {text}, "
                    f"which is no plausible coordinate; expected |{column}| <= "
                    f"{MAX_STAKE_COORDINATE:g} in the file's unit."
                )
            values.append(value)
        rows.append((name, values, number))
    return rows


# ----------------------------------------------------------------------------- observations


@dataclasses.dataclass(frozen=True, eq=False)
class Observations:
    """Where each stake is in the capture.

    kind : ``"pixel"`` — values are (2,) float64 (u, v) = (column, row) pixels; or
    ``"camera"`` — values are (3,) float64, metres, camera frame, z > 0.
    values : stake name → its observation. source : the file, for messages.
    """

    kind: str
    values: dict[str, np.ndarray]
    source: str = ""

    def __post_init__(self) -> None:
        label = self.source or "observations"
        if self.kind not in ("pixel", "camera"):
            raise StakeError(f"{label}: kind {self.kind!r}; expected 'pixel' or 'camera'.")
        size = 2 if self.kind == "pixel" else 3
        values = {}
        for name, value in self.values.items():
            array = np.array(value, np.float64)
            if array.shape != (size,) or not np.isfinite(array).all():
                raise StakeError(
                    f"{label}: observation {name!r} is {value!r}; expected {size} finite numbers."
                )
            if self.kind == "camera" and array[2] <= 0:
                raise StakeError(
                    f"{label}: observation {name!r} has z = {array[2]}; expected a point in front "
                    "of the camera (z > 0 m)."
                )
            values[str(name)] = array
        if not values:
            raise StakeError(f"{label}: has no observations.")
        object.__setattr__(self, "values", values)


def read_observations(path: str | os.PathLike) -> Observations:
    """Read where the stakes are in the capture: header ``name,u,v`` or ``name,x,y,z``.

    ``u, v`` are pixels (column, row; the centre of the top-left pixel is 0, 0); ``x, y, z``
    are metres in the camera frame. Raises :class:`StakeError` naming the file, the line and
    the field.
    """
    path = Path(path)
    expected = "name,u,v or name,x,y,z"
    header_line, header, _lines = _read_csv(path, expected)
    pixel = {"u", "v"} <= set(header)
    camera = {"x", "y", "z"} <= set(header)
    if pixel == camera:
        why = "both u,v and x,y,z" if pixel else "neither u,v nor x,y,z"
        raise StakeError(f"{path} line {header_line}: the header has {why}; expected {expected}.")
    if "name" not in header:
        raise StakeError(f"{path} line {header_line}: the header has no name; expected {expected}.")
    columns = ("u", "v") if pixel else ("x", "y", "z")
    extra = [c for c in header if c not in {"name", *columns}]
    if camera and "marker" in extra:
        raise StakeError(
            f"{path} line {header_line}: is a stakes file (name,x,y,z,marker: surveyed points, "
            "project frame), not observations of where the camera sees the stakes; expected "
            f"{expected} (e.g. from fv observe), or no observations to find the markers."
        )
    if extra:
        raise StakeError(
            f"{path} line {header_line}: the header has the column(s) {', '.join(extra)} "
            f"beside {','.join(columns)}; expected {expected}."
        )
    rows = _read_rows(path, columns, what="observation")
    if camera:
        for name, (_x, _y, z), number in rows:
            if z <= 0:
                raise StakeError(
                    f"{path} line {number}: observation {name!r} has z = {z:g} m; expected a "
                    "point in front of the camera (z > 0)."
                )
    values = {name: values for name, values, _ in rows}
    return Observations("pixel" if pixel else "camera", values, source=str(path))


def observe(
    observations: Observations,
    capture_or_depth: Capture | np.ndarray | None,
    intrinsics: Intrinsics | None = None,
    *,
    radius: int = 4,
    sensor: StereoSensor | None = None,
) -> dict[str, np.ndarray]:
    """The observed stakes as camera points: name → (3,) float64, metres, camera frame.

    Camera-frame observations are returned as they are. A pixel is deprojected with the depth
    of the surface *around* it (:func:`fv_vision.observe.depth_at`: a robust plane in inverse
    depth over the (2 radius + 1)² window), so that a hole (NaN) or a flying pixel at the
    pixel itself does not matter.

    capture_or_depth : a :class:`Capture` (filtered here; its intrinsics and device are used)
        or a filtered depth image, (H, W) float64, metres, NaN = no data, with ``intrinsics``.
        Not needed (None) for camera-frame observations.
    sensor : the noise model for a depth image; default the capture's device, else the D455.
    """
    if not isinstance(observations, Observations):
        raise StakeError(f"observe: expected Observations, got {type(observations).__name__}.")
    if observations.kind == "camera":
        return {name: value.copy() for name, value in observations.values.items()}
    depth, intrinsics, sensor = _depth_source(capture_or_depth, intrinsics, sensor)
    if not (isinstance(radius, int | np.integer) and radius >= 1):
        raise StakeError(f"observe: radius is {radius!r}; expected a whole number of pixels >= 1.")
    label = observations.source or "observations"
    points = {}
    for name, (u, v) in observations.values.items():
        try:
            z = depth_at(depth, u, v, intrinsics, sensor=sensor, radius=int(radius))
        except SeedError as error:
            raise StakeError(f"{label}: stake {name!r}: {error}") from None
        points[name] = intrinsics.deproject(np.array(u), np.array(v), np.array(z)).reshape(3)
    return points


@dataclasses.dataclass(frozen=True, eq=False)
class StakeSighting:
    """One stake as the capture sees it: its pixel and the depth there, each with its spread.

    pixel : (2,) float64, (u, v) = (column, row), pixels.
    point : (3,) float64, metres, camera frame: the pixel deprojected at its depth, so
        ``point[2]`` is the depth (metres along the optical axis), > 0.
    sigma_px : pixels, the standard deviation of each of u and v (:data:`DEFAULT_SIGMA_PX`
        for a pixel picked by hand; an AprilTag detector's own figure for a marker).
    sigma_depth : metres, the standard deviation of the depth read at the pixel.
    depth_slope : (2,) float64, metres per pixel, how the surface's depth changes with u and
        with v at the pixel: a pixel picked ``e`` px off is read at a depth ``slope · e`` off,
        so on a slanted surface the pixel's error and the depth's are one error.
    """

    pixel: np.ndarray
    point: np.ndarray
    sigma_px: float
    sigma_depth: float
    depth_slope: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        for name, size in (("pixel", 2), ("point", 3), ("depth_slope", 2)):
            array = np.array(getattr(self, name), np.float64)
            if array.shape != (size,) or not np.isfinite(array).all():
                raise StakeError(
                    f"stake sighting: {name} is {getattr(self, name)!r}; expected {size} finite "
                    "numbers."
                )
            object.__setattr__(self, name, array)
        if not self.point[2] > 0:
            raise StakeError(
                f"stake sighting: the point has z = {self.point[2]:g} m; expected a point in "
                "front of the camera (z > 0)."
            )
        for name, unit in (("sigma_px", "pixels"), ("sigma_depth", "metres")):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and value > 0):
                raise StakeError(
                    f"stake sighting: {name} is {value!r}; expected a standard deviation in "
                    f"{unit} > 0."
                )
            if not math.isfinite(value):
                raise StakeError(f"stake sighting: {name} is {value!r}; expected a finite number.")

    @property
    def covariance(self) -> np.ndarray:
        """(3, 3) float64: the covariance of (u, v, depth), in px², px · m and m²."""
        spread = np.zeros((3, 3))
        spread[:2, :2] = np.eye(2) * self.sigma_px**2
        spread[2, :2] = spread[:2, 2] = self.sigma_px**2 * self.depth_slope
        spread[2, 2] = self.sigma_px**2 * self.depth_slope @ self.depth_slope + self.sigma_depth**2
        return spread


def depth_noise_share(frames: int) -> float:
    """The standard deviation of a stake's depth read off a capture of ``frames`` frames, as a
    share of the sensor's one-frame noise ``depth_rms(z, fx)``.

    The temporal filter averages the part of the noise that changes from frame to frame and
    leaves the rest: ``sqrt(s + (1 - s) / frames)``, ``s`` = :data:`STATIC_NOISE_SHARE`. The
    plane :func:`fv_vision.observe.depth_at` fits over its window earns no credit: the stereo
    matcher shares errors between neighbouring pixels (its matching window) and a calibration
    error is smooth across the image, so the window's 81 samples are far from 81 independent
    ones. The simulator, whose noise is correlated over one pixel only, reads its stakes'
    depths better than this (``docs/registration.md``): the figure is meant not to be
    optimistic on a real camera.

    >>> round(depth_noise_share(30), 2), depth_noise_share(1)
    (0.61, 1.0)
    """
    if isinstance(frames, bool) or not (isinstance(frames, int | np.integer) and frames >= 1):
        raise StakeError(f"frames is {frames!r}; expected a whole number of frames >= 1.")
    return math.sqrt(STATIC_NOISE_SHARE + (1.0 - STATIC_NOISE_SHARE) / int(frames))


def sightings(
    observations: Observations,
    capture_or_depth: Capture | np.ndarray,
    intrinsics: Intrinsics | None = None,
    *,
    radius: int = 4,
    sensor: StereoSensor | None = None,
    frames: int | None = None,
    sigma_px: float | Mapping[str, float] = DEFAULT_SIGMA_PX,
    depth_share: float | None = None,
    depths: Mapping[str, tuple[float, float]] | None = None,
) -> dict[str, StakeSighting]:
    """The observed stakes' pixels with their depths, each with its standard deviation, for a
    registration that weighs them (:func:`fv_bim.register.register`): name →
    :class:`StakeSighting`.

    The depth at each pixel is read as :func:`observe` reads it (the plane of the surface
    around it), and so is its slope (against the depth one pixel along u and along v). The depth's
    standard deviation is the sensor's one-frame noise at that depth times ``depth_share``.

    observations : pixel observations (``name,u,v``); camera-frame ones have no pixel and are
        refused (register them as points, :func:`observe`).
    capture_or_depth, intrinsics, radius, sensor : as for :func:`observe`.
    frames : how many frames the filtered depth averages; default the capture's, or 1 for a
        depth image (a single frame: no credit taken).
    sigma_px : pixels, the standard deviation of u and of v: one figure for every stake, or
        stake name → figure (a marker detector's), :data:`DEFAULT_SIGMA_PX` for those it
        does not name.
    depth_share : the depth's standard deviation as a share of the one-frame noise; default
        :func:`depth_noise_share` of ``frames``.
    depths : stake name -> (depth, its standard deviation), metres, read better elsewhere
        than at the pixel: a marker's, from the plane of the depth over the whole tag
        (:func:`fv_bim.find_stakes.sighting_depths`). The stakes it names take these
        instead; their slope is still read round the pixel.

    Raises :class:`StakeError` as :func:`observe` does (naming the file, the stake and, for a
    pixel outside the image, the image's size), and for a standard deviation that is not a
    positive number.

    Example: a stake on a wall 2 m in front of a D455, in a 30-frame capture.

        >>> from fv_vision.camera import D455
        >>> cam = Intrinsics(width=40, height=24, fx=40.0, fy=40.0, ppx=20.0, ppy=12.0)
        >>> seen = sightings(Observations("pixel", {"S1": (30, 12)}), np.full((24, 40), 2.0),
        ...                  cam, frames=30)["S1"]
        >>> seen.point.round(6).tolist(), seen.sigma_px
        ([0.5, 0.0, 2.0], 1.0)
        >>> round(seen.sigma_depth / float(D455.depth_rms(2.0, cam.fx)), 2)
        0.61
    """
    if not isinstance(observations, Observations):
        raise StakeError(f"sightings: expected Observations, got {type(observations).__name__}.")
    label = observations.source or "observations"
    if observations.kind != "pixel":
        raise StakeError(
            f"{label}: camera-frame observations (name,x,y,z) have no pixel to weigh; expected "
            "pixels (name,u,v), or register the points as they are (observe)."
        )
    if frames is None:
        frames = capture_or_depth.frames if isinstance(capture_or_depth, Capture) else 1
    share = depth_noise_share(frames) if depth_share is None else depth_share
    if isinstance(share, bool) or not (isinstance(share, int | float) and 0 < share < math.inf):
        raise StakeError(f"depth_share is {share!r}; expected a positive number.")
    spreads = _pixel_spreads(sigma_px, observations)
    depth, intrinsics, sensor = _depth_source(capture_or_depth, intrinsics, sensor)
    if not (isinstance(radius, int | np.integer) and radius >= 1):
        raise StakeError(
            f"sightings: radius is {radius!r}; expected a whole number of pixels >= 1."
        )
    read = functools.partial(
        depth_at, depth, intrinsics=intrinsics, sensor=sensor, radius=int(radius)
    )
    given = dict(depths or {})
    unknown = [name for name in given if name not in observations.values]
    if unknown:
        raise StakeError(f"depths name {', '.join(map(str, unknown))}; expected observed stakes.")
    seen = {}
    for name, pixel in observations.values.items():
        try:
            window = read(*pixel)
        except SeedError as error:
            if name not in given:
                raise StakeError(f"{label}: stake {name!r}: {error}") from None
            window = None
        if name in given:
            z, sigma_z = given[name]
        else:
            z, sigma_z = window, share * float(sensor.depth_rms(window, intrinsics.fx))
        # The slope compares the window's depth one pixel over with the window's own here:
        # one estimator on both sides (a depth read otherwise would differ by its own error).
        slope = np.zeros(2) if window is None else _depth_slope(read, pixel, window, depth.shape)
        seen[name] = StakeSighting(
            pixel=pixel,
            point=intrinsics.deproject(*pixel, np.array(z)).reshape(3),
            sigma_px=spreads[name],
            sigma_depth=float(sigma_z),
            depth_slope=slope,
        )
    return seen


def _pixel_spreads(sigma_px, observations: Observations) -> dict[str, float]:
    """Each observed stake's pixel standard deviation, from one figure or a mapping."""
    given = dict(sigma_px) if isinstance(sigma_px, Mapping) else {}
    unknown = [name for name in given if name not in observations.values]
    if unknown:
        raise StakeError(
            f"sigma_px names {', '.join(map(str, unknown))}, which "
            f"{'are' if len(unknown) > 1 else 'is'} not observed; expected observed stakes."
        )
    default = DEFAULT_SIGMA_PX if isinstance(sigma_px, Mapping) else sigma_px
    spreads = {name: given.get(name, default) for name in observations.values}
    for name, value in spreads.items():
        if isinstance(value, bool) or not (isinstance(value, int | float) and 0 < value < math.inf):
            raise StakeError(
                f"sigma_px of stake {name!r} is {value!r}; expected a standard deviation in "
                "pixels > 0."
            )
    return {name: float(value) for name, value in spreads.items()}


def _depth_slope(read, pixel: np.ndarray, depth: float, shape: tuple[int, int]) -> np.ndarray:
    """(2,) metres per pixel: the change of the depth read with u and with v at ``pixel``,
    whose own depth is ``depth``.

    From the depth one pixel further along each axis (one pixel back at the image's last
    column or row). Where that pixel reads no surface the slope along its axis is taken as
    zero: the stake's own depth stands, only the tie between its pixel's error and its
    depth's is lost.
    """
    slope = np.zeros(2)
    for axis, size in enumerate((shape[1], shape[0])):
        step = 1.0 if pixel[axis] + 1.0 <= size - 1.0 else -1.0
        other = pixel.copy()
        other[axis] += step
        try:
            slope[axis] = (read(*other) - depth) / step
        except SeedError:
            continue
    return slope


def _depth_source(capture_or_depth, intrinsics, sensor):
    if isinstance(capture_or_depth, Capture):
        capture = capture_or_depth
        depth = filter_capture(capture)
        return depth, capture.intrinsics, sensor or sensor_for_device(capture.device)
    depth = capture_or_depth
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "f":
        got = getattr(depth, "dtype", type(depth).__name__)
        raise StakeError(
            f"observe: the depth is {got} {getattr(depth, 'shape', '')}; expected a Capture or "
            "(H, W) float metres, NaN = no data, to deproject pixel observations."
        )
    if not isinstance(intrinsics, Intrinsics):
        raise StakeError("observe: a depth image needs its Intrinsics to deproject pixels.")
    if depth.shape != intrinsics.shape:
        raise CaptureError(
            f"observe: the depth is {depth.shape[1]}x{depth.shape[0]} but the intrinsics are for "
            f"{intrinsics.width}x{intrinsics.height}."
        )
    return depth, intrinsics, sensor or D455
