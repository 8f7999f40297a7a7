"""Staked reference points: where they are in the project, and where the capture sees them.

Registration ties the camera to the project through stakes: points a surveyor has set out and
measured. Their **project coordinates** come from a stakes CSV (:func:`read_stakes`, header
``name,x,y,z``, metres, project frame), from ``IfcAnnotation`` points in the model
(:func:`stakes_from_model`), or from map coordinates (Easting, Northing, height in the map
CRS's unit) converted through the model's ``IfcMapConversion`` (:class:`MapConversion`).
Their **observations** say where each stake is in the capture (:func:`read_observations`,
header ``name,u,v`` in pixels or ``name,x,y,z`` in metres, camera frame); :func:`observe`
turns pixels into camera points with the depth around them. Names join the two.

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
import warnings
from pathlib import Path

import ifcopenshell.util.unit
import numpy as np

from fv_vision.camera import D455, Intrinsics, StereoSensor, sensor_for_device
from fv_vision.capture import Capture
from fv_vision.errors import CaptureError, FvWarning, ModelError, StakeError
from fv_vision.filters import filter_capture

from .model import Model, axis_placement_matrix, placement_matrix

__all__ = [
    "CRS",
    "MapConversion",
    "Observations",
    "StakeError",
    "map_conversion",
    "observe",
    "read_observations",
    "read_stakes",
    "stakes_from_model",
]

#: The frames stake coordinates can be given in (``read_stakes(crs=...)``, ``--stakes-crs``).
CRS = ("project", "map")
#: The ObjectType that marks an IfcAnnotation as a stake.
STAKE_OBJECT_TYPE = "Stake"

# A Scale this close to the unit ratio is the ratio times a grid factor (UTM's is within
# 0.04 %); further off it is a different mistake, not a grid factor.
_SCALE_SLACK = 0.01
# Depth samples within this many sensor sigmas of the fitted surface count as on it.
_INLIER_SIGMAS = 3.0
# The filtered depth is an average of millimetre levels; below this its noise model is moot.
_MIN_SIGMA = 0.0005
_MIN_SAMPLES = 6
_HYPOTHESES = 64


# ----------------------------------------------------------------------------- reading CSV


def read_stakes(
    path: str | os.PathLike, *, crs: str = "project", model: Model | None = None
) -> dict[str, np.ndarray]:
    """Read surveyed stakes from a CSV with header ``name,x,y,z``.

    path : the CSV; blank lines are skipped, other columns are ignored.
    crs : ``"project"`` (x, y, z in metres, project frame) or ``"map"`` (x, y, z are Easting,
        Northing and height in the map CRS's unit, converted through ``model``'s
        IfcMapConversion, see :class:`MapConversion`).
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
            values.append(value)
        rows.append((name, values, number))
    return rows


# ----------------------------------------------------------------------------- the model


def stakes_from_model(model: Model) -> dict[str, np.ndarray]:
    """The stakes the model carries: IfcAnnotations with ObjectType ``Stake``.

    Each stake is the origin of its placement, named by its ``Name``; (3,) float64, metres,
    project frame, in the order of the file. Raises :class:`StakeError` when the model has
    none, or a stake has no name or one already used.
    """
    stakes: dict[str, np.ndarray] = {}
    for annotation in model.file.by_type("IfcAnnotation"):
        if (annotation.ObjectType or "").strip().lower() != STAKE_OBJECT_TYPE.lower():
            continue
        name = (annotation.Name or "").strip()
        if not name:
            raise StakeError(f"{model.path.name}: stake annotation #{annotation.id()} has no Name.")
        if name in stakes:
            raise StakeError(f"{model.path.name}: two stake annotations are named {name!r}.")
        stakes[name] = placement_matrix(model, annotation)[:3, 3].copy()
    if not stakes:
        raise StakeError(
            f"{model.path.name}: has no stakes; expected IfcAnnotations with ObjectType "
            f"{STAKE_OBJECT_TYPE!r}, or give a stakes CSV."
        )
    return stakes


@dataclasses.dataclass(frozen=True, eq=False)
class MapConversion:
    """A model's IfcMapConversion: between map coordinates and the project frame.

    Map coordinates are (Easting, Northing, height) in the map unit (the projected CRS's
    ``MapUnit``, the project's length unit when it has none). IFC's conversion takes a point
    in project units, scales it by ``scale`` and the axis ``factors``, turns it
    anticlockwise by ``angle`` (from XAxisAbscissa / XAxisOrdinate) and adds the origin
    (Eastings, Northings, OrthogonalHeight). ``scale`` is map units per project unit, so a
    millimetre project on a map in metres has 0.001 (:func:`map_conversion` checks this).
    ``wcs`` is the model context's world coordinate system, (4, 4) metres; like IfcOpenShell,
    the conversion applies to project points expressed in it.

    Example: a metre project whose x axis points north-east, 100 m east of the map origin.

        >>> c = MapConversion(origin=(100.0, 0.0, 0.0), angle=math.pi / 4, scale=1.0)
        >>> c.to_map(np.array([[math.sqrt(2), 0.0, 1.0]])).round(9).tolist()
        [[101.0, 1.0, 1.0]]
        >>> c.to_project(np.array([[101.0, 1.0, 1.0]])).round(9).tolist()
        [[1.414213562, 0.0, 1.0]]
    """

    origin: tuple[float, float, float]
    angle: float
    scale: float
    factors: tuple[float, float, float] = (1.0, 1.0, 1.0)
    project_unit: float = 1.0
    map_unit: float = 1.0
    wcs: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    def to_project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) map coordinates (map unit) → (..., 3) float64, metres, project frame."""
        enh = np.asarray(points, np.float64)
        shifted = enh - np.asarray(self.origin)
        c, s = math.cos(self.angle), math.sin(self.angle)
        local = np.stack(
            [
                c * shifted[..., 0] + s * shifted[..., 1],
                -s * shifted[..., 0] + c * shifted[..., 1],
                shifted[..., 2],
            ],
            axis=-1,
        )
        metres = local / (self.scale * np.asarray(self.factors)) * self.project_unit
        return metres @ self.wcs[:3, :3].T + self.wcs[:3, 3]

    def to_map(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) float64 metres, project frame → (..., 3) map coordinates (map unit)."""
        p = np.asarray(points, np.float64)
        inverse = np.linalg.inv(self.wcs)
        local = (p @ inverse[:3, :3].T + inverse[:3, 3]) / self.project_unit
        local = local * self.scale * np.asarray(self.factors)
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.stack(
            [
                c * local[..., 0] - s * local[..., 1],
                s * local[..., 0] + c * local[..., 1],
                local[..., 2],
            ],
            axis=-1,
        ) + np.asarray(self.origin)


def map_conversion(model: Model) -> MapConversion:
    """The model's IfcMapConversion (IFC4, IFC4X3; IfcMapConversionScaled's factors too).

    IFC assumes a Scale of 1.0 when it is omitted, which puts a millimetre project on a map
    in metres a thousand times too large; and some files write the ratio upside down (1000).
    So the Scale is checked against the ratio of the two length units: a Scale within 1 % of
    it is used as written (a grid factor), a missing Scale, a Scale of 1.0 across different
    units and a Scale equal to the inverted ratio are replaced by the ratio with an
    :class:`FvWarning`, and any other Scale is refused (:class:`ModelError`).
    """
    name = model.path.name
    conversion = _find_conversion(model)
    target = conversion.TargetCRS
    map_unit = getattr(target, "MapUnit", None) if target is not None else None
    map_metres = model.unit_scale
    if map_unit is not None:
        map_metres = ifcopenshell.util.unit.get_named_unit_scale(map_unit)
    ratio = model.unit_scale / map_metres
    scale = _checked_scale(conversion.Scale, ratio, name)
    abscissa = conversion.XAxisAbscissa
    ordinate = conversion.XAxisOrdinate
    if abscissa is None and ordinate is None:
        angle = 0.0
    elif not (abscissa or ordinate):
        raise ModelError(f"{name}: IfcMapConversion's XAxisAbscissa and XAxisOrdinate are zero.")
    else:
        angle = math.atan2(float(ordinate or 0.0), float(abscissa or 0.0))
    factors = (1.0, 1.0, 1.0)
    if conversion.is_a("IfcMapConversionScaled"):
        factors = (float(conversion.FactorX), float(conversion.FactorY), float(conversion.FactorZ))
    context = conversion.SourceCRS
    wcs = np.eye(4)
    if context is not None and context.is_a("IfcGeometricRepresentationContext"):
        placement = context.WorldCoordinateSystem
        if placement is not None and placement.is_a("IfcAxis2Placement3D"):
            wcs = axis_placement_matrix(placement, model.unit_scale)
    return MapConversion(
        origin=(
            float(conversion.Eastings),
            float(conversion.Northings),
            float(conversion.OrthogonalHeight or 0.0),
        ),
        angle=angle,
        scale=scale,
        factors=factors,
        project_unit=model.unit_scale,
        map_unit=map_metres,
        wcs=wcs,
    )


def _find_conversion(model: Model):
    name = model.path.name
    if model.schema == "IFC2X3":
        raise ModelError(
            f"{name}: is IFC2X3, which has no IfcMapConversion; expected an IFC4 or IFC4X3 model "
            "for map stakes."
        )
    conversions = model.file.by_type("IfcMapConversion")
    if not conversions:
        raise ModelError(
            f"{name}: has no IfcMapConversion; expected a georeferenced model for map stakes."
        )

    def is_model_context(conversion) -> bool:
        source = conversion.SourceCRS
        return bool(
            source is not None
            and source.is_a("IfcGeometricRepresentationContext")
            and not source.is_a("IfcGeometricRepresentationSubContext")
            and source.ContextType == "Model"
        )

    preferred = [c for c in conversions if is_model_context(c)]
    return (preferred or conversions)[0]


def _checked_scale(raw: float | None, ratio: float, name: str) -> float:
    """The Scale to use, map units per project unit, given ``ratio`` from the length units."""
    same_units = math.isclose(ratio, 1.0)
    if raw is None or (raw == 1.0 and not same_units):
        if not same_units:
            written = "omitted" if raw is None else "1.0"
            warnings.warn(
                f"{name}: IfcMapConversion.Scale is {written} but the project and map length "
                f"units differ; using their ratio, {ratio:g}.",
                FvWarning,
                stacklevel=3,
            )
        return ratio
    raw = float(raw)
    if not (math.isfinite(raw) and raw > 0):
        raise ModelError(f"{name}: IfcMapConversion.Scale is {raw}; expected a positive number.")
    if abs(raw / ratio - 1.0) <= _SCALE_SLACK:
        return raw
    if abs(raw * ratio - 1.0) <= _SCALE_SLACK:
        warnings.warn(
            f"{name}: IfcMapConversion.Scale is {raw:g}, the inverse of the ratio of the "
            f"project and map length units; using {1.0 / raw:g}.",
            FvWarning,
            stacklevel=3,
        )
        return 1.0 / raw
    raise ModelError(
        f"{name}: IfcMapConversion.Scale is {raw:g}; expected about {ratio:g} map units per "
        "project unit, from the length units."
    )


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
    *around* it, so that a hole (NaN) or a flying pixel at the pixel itself does not matter:
    inverse depth is linear in (u, v) on a plane, so a plane is fitted to 1/z over the
    (2 radius + 1)² window, robustly (the most support near the centre among planes through
    sample triples, refitted by least squares), samples further than three sensor sigmas
    from it are left out, and the plane's depth at the pixel is used.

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
        z = _depth_at(depth, u, v, intrinsics, sensor, int(radius), f"{label}: stake {name!r}")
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


def _depth_at(depth, u, v, intrinsics, sensor, radius, label) -> float:
    """The depth of the surface at sub-pixel (u, v), fitted over the window around it."""
    height, width = depth.shape
    if not (-0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5):
        raise StakeError(
            f"{label}: pixel ({u:g}, {v:g}) is outside the {width}x{height} depth image."
        )
    cu, cv = int(round(u)), int(round(v))
    rows = slice(max(cv - radius, 0), min(cv + radius + 1, height))
    cols = slice(max(cu - radius, 0), min(cu + radius + 1, width))
    vv, uu = np.mgrid[rows, cols]
    z = depth[rows, cols]
    valid = np.isfinite(z) & (z > 0)
    if valid.sum() < _MIN_SAMPLES:
        raise StakeError(
            f"{label}: pixel ({u:g}, {v:g}) has depth at only {int(valid.sum())} pixels within "
            f"{radius} px; expected the stake on a surface the camera sees."
        )
    uu, vv, z = uu[valid] - u, vv[valid] - v, z[valid]
    sigma = np.maximum(sensor.depth_rms(z, intrinsics.fx), _MIN_SIGMA)
    design = np.column_stack([uu, vv, np.ones_like(uu)])
    q = 1.0 / z
    # Samples near the pixel count more, so that a window across a depth edge takes the
    # surface the pixel is on, not the larger one.
    weight = np.exp(-(uu**2 + vv**2) / (2.0 * (radius / 2.0) ** 2))
    inliers = _best_plane(design, q, z, sigma, weight)
    for _ in range(3):
        coef = np.linalg.lstsq(design[inliers], q[inliers], rcond=None)[0]
        refit = np.abs(1.0 / (design @ coef) - z) <= _INLIER_SIGMAS * sigma
        if refit.sum() < _MIN_SAMPLES or np.array_equal(refit, inliers):
            break
        inliers = refit
    if inliers.sum() < _MIN_SAMPLES:
        raise StakeError(
            f"{label}: the depth around pixel ({u:g}, {v:g}) fits no surface (only "
            f"{int(inliers.sum())} of {len(z)} pixels agree); expected the stake on a surface."
        )
    value = float(1.0 / coef[2])
    if not (math.isfinite(value) and value > 0):
        raise StakeError(f"{label}: the depth around pixel ({u:g}, {v:g}) gives no surface there.")
    return value


def _best_plane(design, q, z, sigma, weight) -> np.ndarray:
    """Inliers of the plane in inverse depth with the most weight, among sample triples."""
    count = len(q)
    rng = np.random.default_rng(0)
    triples = rng.integers(0, count, size=(_HYPOTHESES, 3))
    best, best_score = None, -1.0
    # The median depth as a flat plane is one hypothesis: it wins where the window is flat.
    candidates = [np.array([0.0, 0.0, 1.0 / np.median(z)])]
    for triple in triples:
        a = design[triple]
        if abs(np.linalg.det(a)) > 1e-9:
            candidates.append(np.linalg.solve(a, q[triple]))
    for coef in candidates:
        fitted = design @ coef
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = np.abs(1.0 / fitted - z) <= _INLIER_SIGMAS * sigma
        score = float(weight[inside].sum())
        if score > best_score:
            best, best_score = inside, score
    return best
