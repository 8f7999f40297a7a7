"""Staked reference points: the stakes and observations CSVs, and the observed stakes.

Registration ties the camera to the project through stakes: points a surveyor has set out and
measured. Their **project coordinates** come from a stakes CSV (:func:`read_stakes`, header
``name,x,y,z``, metres, project frame, or map coordinates converted through the model's
``IfcMapConversion``); a model's own stake annotations and its georeference are
:mod:`fv_bim.georef`'s. Their **observations** say where each stake is in the capture
(:func:`read_observations`, header ``name,u,v`` in pixels or ``name,x,y,z`` in metres, camera
frame); :func:`observe` turns pixels into camera points with the depth around them
(:func:`fv_vision.observe.depth_at`). Names join the two.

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
import math
import os
from pathlib import Path

import numpy as np

from fv_vision.camera import D455, Intrinsics, StereoSensor, sensor_for_device
from fv_vision.capture import Capture
from fv_vision.errors import CaptureError, SeedError, StakeError
from fv_vision.filters import filter_capture
from fv_vision.observe import depth_at

from .georef import map_conversion
from .model import Model

__all__ = [
    "CRS",
    "MAX_STAKE_COORDINATE",
    "Observations",
    "observe",
    "read_observations",
    "read_stakes",
]

#: The frames stake coordinates can be given in (``read_stakes(crs=...)``, ``--stakes-crs``).
CRS = ("project", "map")
#: The largest coordinate a stakes or observations CSV may hold, in the file's unit. UTM
#: northings reach 1e7 m, which is 1e10 in a millimetre map unit; anything larger is a typo
#: or garbage, and numbers near 1e308 overflow in the registration's sums of squares.
MAX_STAKE_COORDINATE = 1e10


# ----------------------------------------------------------------------------- reading CSV


def read_stakes(
    path: str | os.PathLike, *, crs: str = "project", model: Model | None = None
) -> dict[str, np.ndarray]:
    """Read surveyed stakes from a CSV with header ``name,x,y,z``.

    path : the CSV; blank lines are skipped, other columns are ignored.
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


def _read_rows(path, columns: tuple[str, ...], *, what: str) -> list[tuple[str, list[float], int]]:
    """(name, values, line) for each data line of a CSV with ``name`` and ``columns``."""
    path = Path(path)
    expected = ",".join(("name", *columns))
    header_line, header, lines = _read_csv(path, expected)
    missing = [c for c in ("name", *columns) if c not in header]
    if missing:
        raise StakeError(
            f"{path} line {header_line}: the header has no {', '.join(missing)}; "
            f"expected {expected}."
        )
    return _rows(path, header, lines, columns, what)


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


def _rows(path: Path, header, lines, columns, what: str) -> list[tuple[str, list[float], int]]:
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
