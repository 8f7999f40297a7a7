"""Point clouds as files other programs open: LAS 1.4, LAZ and binary PLY.

Project coordinates can lie 10⁵–10⁶ m from the origin (a site's survey grid), where float32
keeps only decimetres. So LAS stores integers against an offset at the cloud's floor (its
minimum, rounded down to a whole unit) with a scale of at most 0.1 mm (:func:`las_scale`),
and PLY stores float64 x, y, z. Lengths are written in one unit (metres unless told, e.g. the
IFC project's unit): LAS names it in a WKT ``LOCAL_CS`` (no map CRS: these are project
coordinates, not a survey grid), PLY in its header comments. Intensity (left infrared) and
RGB colour go along when the cloud has them: LAS point format 7 with colour (16-bit RGB,
×257), else 6; PLY ``intensity`` (uint16) and ``red``/``green``/``blue`` (uint8). LAZ is
compressed by ``lazrs``. The suffix decides the format (:data:`CLOUD_SUFFIXES`); every file
is written atomically and never over an input (:mod:`fv_vision.output`).

Example: three points 500 km out, in a LAS file and back, to the tenth of a millimetre.

    >>> import tempfile, laspy
    >>> far = np.array([[512345.6789, 5400000.1234, 301.0], [512346.0, 5400001.0, 302.5],
    ...                 [512347.25, 5400000.5, 301.75]])
    >>> cloud = PointCloud(far, np.zeros((3, 2), np.int32), np.zeros((1, 1)), "project")
    >>> path = write_cloud(cloud, Path(tempfile.mkdtemp()) / "far.las")
    >>> back = laspy.read(path)
    >>> float(np.abs(back.xyz - far).max()) < 5e-5, back.header.point_format.id
    (True, 6)
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .cloud import IR_TO_INTENSITY, PointCloud
from .errors import FvError, OutputError
from .output import atomic_path, check_output_path

__all__ = [
    "CLOUD_SUFFIXES",
    "LengthUnit",
    "UNITS",
    "check_cloud_path",
    "las_scale",
    "write_cloud",
]

CLOUD_SUFFIXES = (".las", ".laz", ".ply")
#: The finest LAS step, metres: 0.1 mm keeps millimetres with a margin for rounding.
LAS_STEP = 1e-4


@dataclasses.dataclass(frozen=True)
class LengthUnit:
    """The length unit a cloud is written in: ``metres`` per unit, its name (as WKT spells
    it, e.g. "millimetre") and plural (default: the name and an s)."""

    name: str
    metres: float
    plural: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.metres) and self.metres > 0):
            raise FvError(f"unit {self.name!r}: {self.metres} metres per unit; expected > 0.")
        if not self.plural:
            object.__setattr__(self, "plural", f"{self.name}s")


#: The units ``fv export-cloud --units`` names.
UNITS = {
    "m": LengthUnit("metre", 1.0),
    "mm": LengthUnit("millimetre", 0.001),
    "cm": LengthUnit("centimetre", 0.01),
    "ft": LengthUnit("foot", 0.3048, "feet"),
    "in": LengthUnit("inch", 0.0254, "inches"),
}
METRE = UNITS["m"]


def check_cloud_path(path: str | os.PathLike, *, inputs: Iterable = ()) -> Path:
    """``path`` as a Path after checking its suffix names a cloud format and it can be
    written (:func:`~fv_vision.output.check_output_path`).

    >>> check_cloud_path("cloud.xyz")
    Traceback (most recent call last):
    ...
    fv_vision.errors.OutputError: cloud.xyz: cannot write a point cloud as '.xyz'; expected .las, .laz or .ply.
    """
    out = Path(path)
    if out.suffix.lower() not in CLOUD_SUFFIXES:
        got = repr(out.suffix) if out.suffix else "a name without suffix"
        raise OutputError(
            f"{out}: cannot write a point cloud as {got}; expected .las, .laz or .ply."
        )
    return check_output_path(out, inputs=inputs)


def las_scale(unit: LengthUnit) -> float:
    """The LAS coordinate step in ``unit``: the largest power of ten no coarser than 0.1 mm.

    >>> [las_scale(UNITS[name]) for name in ("m", "mm", "ft", "in")]
    [0.0001, 0.1, 0.0001, 0.001]
    """
    return 10.0 ** math.floor(math.log10(LAS_STEP / unit.metres) + 1e-9)


def write_cloud(
    cloud: PointCloud,
    path: str | os.PathLike,
    *,
    unit: LengthUnit = METRE,
    inputs: Iterable = (),
) -> Path:
    """Write ``cloud`` to ``path`` (.las, .laz or .ply by suffix) in ``unit``, atomically.

    cloud.points are metres; they are divided by ``unit.metres`` on the way out. Raises
    :class:`~fv_vision.errors.OutputError` for an unknown suffix, a path that is an input or
    cannot be written, or a cloud too wide for LAS's 32-bit integers at its scale.
    """
    inputs = tuple(inputs)
    out = check_cloud_path(path, inputs=inputs)
    coordinates = cloud.points / unit.metres
    with atomic_path(out, inputs=inputs) as temp:
        if out.suffix.lower() == ".ply":
            _write_ply(cloud, coordinates, unit, temp)
        else:
            _write_las(cloud, coordinates, unit, temp, compress=out.suffix.lower() == ".laz")
    return out


def _write_las(
    cloud: PointCloud, coordinates: np.ndarray, unit: LengthUnit, path: Path, *, compress: bool
) -> None:
    import laspy

    header = laspy.LasHeader(point_format=7 if cloud.color is not None else 6, version="1.4")
    scale = las_scale(unit)
    offset = np.floor(coordinates.min(axis=0)) if len(cloud) else np.zeros(3)
    steps = np.rint((coordinates - offset) / scale)
    if len(cloud) and steps.max() > np.iinfo(np.int32).max:
        raise OutputError(
            f"{path}: the cloud spans {np.ptp(coordinates, axis=0).max():.0f} {unit.plural}, "
            f"more than LAS holds at a {scale:g} step; expected a cloud of one capture."
        )
    header.offsets = offset
    header.scales = np.full(3, scale)
    header.generating_software = "FrameVision fv export-cloud"
    header.system_identifier = f"{cloud.frame} frame, {unit.plural}"[:32]  # a 32-byte field
    header.global_encoding.wkt = True
    header.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(_local_wkt(cloud.frame, unit)))
    # Sized up front: laspy grows an empty record by appending, a copy of every field.
    las = laspy.LasData(header, points=laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header))
    las.X, las.Y, las.Z = steps.astype(np.int32).T
    if cloud.intensity is not None:
        las.intensity = cloud.intensity
    if cloud.color is not None:
        rgb = cloud.color.astype(np.uint16) * IR_TO_INTENSITY
        las.red, las.green, las.blue = rgb.T
    las.write(path, do_compress=compress, laz_backend=laspy.LazBackend.Lazrs if compress else None)


def _local_wkt(frame: str, unit: LengthUnit) -> str:
    """A WKT 1 engineering CRS: the frame's axes in ``unit``, no datum on the Earth."""
    name = "IFC project frame" if frame == "project" else "RealSense camera frame"
    return (
        f'LOCAL_CS["FrameVision {name}",LOCAL_DATUM["{name}",0],'
        f'UNIT["{unit.name}",{unit.metres!r}],AXIS["X",OTHER],AXIS["Y",OTHER],AXIS["Z",OTHER]]'
    )


def _write_ply(cloud: PointCloud, coordinates: np.ndarray, unit: LengthUnit, path: Path) -> None:
    import plyfile

    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if cloud.intensity is not None:
        fields.append(("intensity", "<u2"))
    if cloud.color is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(cloud), dtype=fields)
    vertices["x"], vertices["y"], vertices["z"] = coordinates.T
    if cloud.intensity is not None:
        vertices["intensity"] = cloud.intensity
    if cloud.color is not None:
        vertices["red"], vertices["green"], vertices["blue"] = cloud.color.T
    comments = [
        "FrameVision fv export-cloud",
        f"frame {cloud.frame}",
        f"units {unit.name} ({unit.metres!r} m)",
    ]
    if cloud.intensity is not None:
        comments.append(f"intensity: mean of {cloud.ir_frames} left infrared frames x 257")
    element = plyfile.PlyElement.describe(vertices, "vertex")
    plyfile.PlyData([element], text=False, byte_order="<", comments=comments).write(str(path))
