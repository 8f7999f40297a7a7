"""Write the as-built deviation back into the plan: ``FV_AsBuiltDeviation`` in a new IFC.

A BIM coordinator reads a check where the plan lives: on each checked element (the
``IfcElementAssembly`` or ``IfcWallElementedCase`` and the ``IfcMember`` s whose faces were
measured) a property set ``FV_AsBuiltDeviation`` (DESIGN.md) holds the figures of
:class:`fv_bim.results.Deviation`. Lengths are converted from metres to the project's length
unit here, once, rounded to 0.1 mm and written as ``IfcLengthMeasure`` (never bare reals,
which would be unitless); the offset comes both in the project's axes (``OffsetX/Y/Z``) and
in the member's own (``OffsetAlong/Across/Normal``), the turn in the face's plane as
``RotationInPlane``, an ``IfcPlaneAngleMeasure`` in the project's angle unit;
``WithinTolerance`` is an ``IfcBoolean``, ``MatchedVertices`` an ``IfcInteger``,
``CaptureSource`` (the file and its SHA-256) and ``Method`` are ``IfcLabel`` s and
``CheckedAt`` an ``IfcDateTime`` in ISO 8601 to the second (IFC2X3 has no ``IfcDateTime``:
there it is an ``IfcLabel`` holding the same string). Every property carries a Description
that says what it means and in which unit (:func:`pset_descriptions`).

Contract: :func:`annotate` edits the model's in-memory file (the Blender add-on keeps using
it); :func:`write_deviations` annotates and then writes a **new** file atomically, never the
model's own path nor any other input. A property set already on an element (from an earlier
check) is edited in place, so a second check leaves one set with the new values.

Example: a 12 mm Hausdorff distance on the sample square frame (a metre model).

    >>> import datetime, tempfile
    >>> import numpy as np
    >>> from fv_bim.model import open_model
    >>> from fv_bim.results import Deviation, ElementCheck
    >>> from fv_samples import sample_path
    >>> model = open_model(sample_path("square_extrusion.ifc"))
    >>> frame = model.file.by_type("IfcElementAssembly")[0]
    >>> dev = Deviation(hausdorff=0.012, mean=0.006, rms=0.007, offset=np.array([0.005, 0, 0]),
    ...                 tolerance=0.02, registration_rms=0.002, matched_vertices=8,
    ...                 capture_source="scan.npz", method="FrameVision plane-growing",
    ...                 checked_at=datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc))
    >>> check = ElementCheck(frame.GlobalId, "IfcElementAssembly", frame.Name, dev,
    ...                      planned=np.zeros((0, 3)), measured=np.zeros((0, 3)))
    >>> out = write_deviations(model, [check], tempfile.mkdtemp() + "/checked.ifc")
    >>> back = read_deviation(open_model(out), frame.GlobalId)
    >>> back["HausdorffDistance"], back["WithinTolerance"], back["CheckedAt"]
    (0.012, True, '2026-12-13T00:00:00+00:00')
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import ifcopenshell
import ifcopenshell.api.pset
import ifcopenshell.util.element
import ifcopenshell.util.unit

from fv_vision.errors import FvError, FvWarning, ModelError, OutputError
from fv_vision.output import atomic_path, check_output_path

from .model import Model
from .results import (
    PSET_LENGTHS,
    PSET_NAME,
    PSET_OPTIONAL_LENGTHS,
    Deviation,
    ElementCheck,
    flatten_checks,
)

__all__ = [
    "annotate",
    "write_deviations",
    "write_ifc",
    "check_ifc_path",
    "read_deviation",
    "pset_properties",
    "pset_descriptions",
    "angle_unit",
    "capture_source",
    "PSET_ALL_LENGTHS",
    "LOCAL_OFFSETS",
    "LENGTH_RESOLUTION",
    "ANGLE_RESOLUTION",
]

#: The output suffix :func:`write_deviations` accepts (IFC STEP physical files).
IFC_SUFFIX = ".ifc"
#: The offset in the member's own axes: along its length, across it in its face, out of it.
LOCAL_OFFSETS = ("OffsetAlong", "OffsetAcross", "OffsetNormal")
#: Every length of the property set (IfcLengthMeasure, project units), in DESIGN.md's order.
PSET_ALL_LENGTHS = (
    *PSET_LENGTHS[:6],
    *LOCAL_OFFSETS,
    *(name for name in PSET_LENGTHS[6:] if name not in LOCAL_OFFSETS),
)
#: Lengths an element may lack while measured: left out rather than guessed.
_OPTIONAL_LENGTHS = (*PSET_OPTIONAL_LENGTHS, *LOCAL_OFFSETS)
#: What the property set's figures resolve, metres and radians: 0.1 mm and 0.001°. Finer
#: digits are noise (the sensor's own is about 2 mm at 1 m) that a reader has to wade through.
LENGTH_RESOLUTION = 1e-4
ANGLE_RESOLUTION = math.radians(0.001)


def write_deviations(
    model: Model,
    checks: Sequence[ElementCheck],
    out_path: str | os.PathLike,
    *,
    inputs: tuple = (),
) -> Path:
    """Annotate ``model`` with every check (and its members) and write a new IFC file.

    checks : the element checks; each ``check.global_id`` and each member's must be in the
    model. out_path : a ``.ifc`` path in an existing folder, not ``model.path`` and not any
    path in ``inputs`` (:class:`OutputError`). The path is checked before the model is touched;
    the file appears at once, complete, or not at all. Returns ``out_path`` as a Path.

    A model IfcOpenShell repaired on reading is written as repaired, with a warning
    (:func:`write_ifc`).
    """
    out = check_ifc_path(out_path, inputs=(model.path, *inputs))
    annotate(model, checks)
    return write_ifc(model, out, inputs=inputs)


def check_ifc_path(path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """``path`` as a Path after checking it can take a new IFC: a ``.ifc`` name in an existing
    folder, none of ``inputs`` (:class:`OutputError` otherwise). Call it before the work that
    produces the file, so a bad name is refused at once."""
    out = Path(path)
    if out.suffix.lower() != IFC_SUFFIX:
        raise OutputError(f"{out}: the output IFC must be a {IFC_SUFFIX} file.")
    return check_output_path(out, inputs=inputs)


def write_ifc(model: Model, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """Write ``model.file`` as it is now to a new IFC at ``path``, atomically, never over the
    model's own file or ``inputs``. The one IFC writer of FrameVision (``fv check``, the
    add-on's Save IFC As).

    A model IfcOpenShell repaired on reading (``model.repairs``) is written as repaired, so
    the new file differs from the plan beyond what FrameVision added: an :class:`FvWarning`
    says so.
    """
    guarded = (model.path, *inputs)
    out = check_ifc_path(path, inputs=guarded)
    with atomic_path(out, inputs=guarded) as tmp:
        model.file.write(str(tmp))
    if model.repairs:
        warnings.warn(
            f"the new IFC differs from {model.path.name} beyond {PSET_NAME}: IfcOpenShell "
            f"repaired the plan on reading ({model.repairs}) and the repair was written.",
            FvWarning,
            stacklevel=3,
        )
    return out


def annotate(model: Model, checks: Sequence[ElementCheck]) -> list[ifcopenshell.entity_instance]:
    """Put ``FV_AsBuiltDeviation`` on each checked element of ``model.file``, in memory.

    Every check is validated (element present, once; finite lengths), and so is the file
    (an IFC2X3 file must say who owns new entities), before the first edit, so a refused call
    leaves the file as it was. Returns the property sets, in check order (each assembly
    followed by its members).
    """
    flat = flatten_checks(checks)
    if not flat:
        raise FvError("write-back: no element checks were given; expected at least one.")
    _check_owner(model)
    elements = [model.by_guid(check.global_id) for check in flat]
    properties = [pset_properties(model, check.deviation, label=check.global_id) for check in flat]
    descriptions = pset_descriptions(model)
    return [
        _put_pset(model, element, props, descriptions)
        for element, props in zip(elements, properties, strict=True)
    ]


def pset_properties(model: Model, deviation: Deviation, *, label: str = "deviation") -> dict:
    """The property set's values as typed IFC values of ``model.file``, in project units.

    Lengths are ``IfcLengthMeasure`` in the project's length unit and ``RotationInPlane`` an
    ``IfcPlaneAngleMeasure`` in its angle unit (radians, or a conversion-based degree), each
    rounded to the decimal that resolves 0.1 mm (0.001°): four decimals in a metre model, one
    in a millimetre model. Verdicts come from the unrounded figures. A value of None (not
    measured, or not computed for this element) deletes the property an earlier check wrote.

    label : names the element in the error raised for a length that is not finite.

    Example:
        >>> import datetime, numpy as np
        >>> from fv_bim.model import open_model
        >>> from fv_samples import sample_path
        >>> model = open_model(sample_path("stud_wall_mm.ifc"))
        >>> dev = Deviation(0.01234567, 0.006, 0.007, np.array([0.005, 0, 0]), 0.02, 0.002, 8,
        ...                 "scan.npz", "FrameVision", datetime.datetime(2026, 12, 13, 9, 30))
        >>> props = pset_properties(model, dev)
        >>> props["HausdorffDistance"].is_a(), props["HausdorffDistance"].wrappedValue
        ('IfcLengthMeasure', 12.3)
        >>> props["CheckedAt"]
        IfcDateTime('2026-12-13T09:30:00')
    """
    values = deviation.to_json()
    lengths = {n: _finite(values[n]) for n in PSET_ALL_LENGTHS}
    properties: dict = {}
    for name, metres in lengths.items():
        if metres is None and (not deviation.measured or name in _OPTIONAL_LENGTHS):
            # Not measured: no figure is written (none is guessed), and an earlier check's
            # figure is taken out (edit_pset deletes a property set to None).
            properties[name] = None
            continue
        if metres is None or not math.isfinite(metres):
            raise FvError(f"{label}: {name} is {metres}; expected a finite length in metres.")
        value = _rounded(metres / model.unit_scale, LENGTH_RESOLUTION / model.unit_scale)
        properties[name] = model.file.createIfcLengthMeasure(value)
    _keep_within_tolerance(model, properties, deviation)
    turn = _finite(values["RotationInPlane"])
    if turn is None:
        properties["RotationInPlane"] = None
    else:
        scale, _ = angle_unit(model)
        value = _rounded(turn / scale, ANGLE_RESOLUTION / scale)
        properties["RotationInPlane"] = model.file.createIfcPlaneAngleMeasure(value)
    stamp = deviation.checked_at.isoformat(timespec="seconds")
    date_type = "IfcLabel" if model.schema == "IFC2X3" else "IfcDateTime"
    properties |= {
        "WithinTolerance": model.file.createIfcBoolean(values["WithinTolerance"]),
        "Verdict": model.file.createIfcLabel(values["Verdict"]),
        "Coverage": model.file.createIfcNormalisedRatioMeasure(values["Coverage"]),
        "MatchedVertices": model.file.createIfcInteger(values["MatchedVertices"]),
        "PlannedVertices": model.file.createIfcInteger(values["PlannedVertices"]),
        "CaptureSource": model.file.createIfcLabel(values["CaptureSource"]),
        "Method": model.file.createIfcLabel(values["Method"]),
        "CheckedAt": model.file.create_entity(date_type, stamp),
    }
    return properties


def _keep_within_tolerance(model: Model, properties: dict, deviation: Deviation) -> None:
    """Round HausdorffDistance the way its verdict goes, so that the written figures still
    say ``WithinTolerance`` = ``HausdorffDistance <= Tolerance`` (DESIGN.md): 20.04 mm against
    20 mm is written 20.1, not 20.0, and 20.00 mm passes as 20.0 whatever the last digit."""
    hausdorff, tolerance = properties.get("HausdorffDistance"), properties.get("Tolerance")
    if hausdorff is None or tolerance is None:
        return
    h, tol = hausdorff.wrappedValue, tolerance.wrappedValue
    step = LENGTH_RESOLUTION / model.unit_scale
    if deviation.within_tolerance and h > tol:
        properties["HausdorffDistance"] = model.file.createIfcLengthMeasure(tol)
    elif not deviation.within_tolerance and deviation.measured and h <= tol:
        value = _rounded(tol + step, step)
        properties["HausdorffDistance"] = model.file.createIfcLengthMeasure(value)


def pset_descriptions(model: Model) -> dict[str, str]:
    """One sentence per property of ``FV_AsBuiltDeviation``: its meaning, frame and unit (the
    model's own length and angle units named), written as each property's Description.

    Example:
        >>> from fv_bim.model import open_model
        >>> from fv_samples import sample_path
        >>> pset_descriptions(open_model(sample_path("stud_wall_mm.ifc")))["Tolerance"]
        'Largest HausdorffDistance this check allows, in millimetres (the project length unit).'
    """
    length = f"in {_plural(model.unit_name)} (the project length unit)"
    _, angle = angle_unit(model)
    offset = "Mean displacement of the matched vertices, as-built minus planned,"
    return {
        "HausdorffDistance": "Largest distance from a measured vertex to its planned one, over "
        f"the matched vertices only, {length}.",
        "MeanDeviation": "Mean distance from a measured vertex to its planned one, over the "
        f"matched vertices, {length}.",
        "RMSDeviation": "Root mean square of the distances from the measured vertices to their "
        f"planned ones, {length}.",
        "OffsetX": f"{offset} along the project X axis, {length}.",
        "OffsetY": f"{offset} along the project Y axis, {length}.",
        "OffsetZ": f"{offset} along the project Z axis, {length}.",
        "OffsetAlong": f"{offset} along the member's length, {length}.",
        "OffsetAcross": f"{offset} across the member within its planned face, {length}.",
        "OffsetNormal": f"{offset} out of the planned face along its outward normal, {length}.",
        "DeviationUncertainty": "Half-width of the 95 % band of HausdorffDistance from the "
        f"registration's and the outline's noise, {length}.",
        "Tolerance": f"Largest HausdorffDistance this check allows, {length}.",
        "RegistrationRMS": "RMS residual of the surveyed stakes that placed the camera in the "
        f"project, {length}.",
        "RotationInPlane": "Turn of the as-built face against the planned one in its plane, "
        f"counter-clockwise about the planned face's outward normal, in {angle} (the project "
        "angle unit).",
        "WithinTolerance": "True when HausdorffDistance is at most Tolerance (compared before "
        "rounding); false when it is not or when the element was not measured.",
        "Verdict": "PASS, FAIL, INCONCLUSIVE (the tolerance lies inside the 95 % band) or "
        "NOT_MEASURED (too little of the element seen for a verdict).",
        "Coverage": "Share from 0 to 1 of the planned face's outline that the capture measured.",
        "MatchedVertices": "Number of planned vertices whose as-built position was measured.",
        "PlannedVertices": "Number of vertices of the planned face's outline; those not matched "
        "were not seen and are not guessed.",
        "CaptureSource": "The capture file that was measured and the SHA-256 of its bytes.",
        "Method": "How the as-built geometry was measured.",
        "CheckedAt": "When the check ran, ISO 8601 date and time with its UTC offset.",
    }


def angle_unit(model: Model) -> tuple[float, str]:
    """The project's plane angle unit: radians per unit and its name in the plural
    ("radians", "degrees"). A project that assigns none is in radians, IFC's default.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> angle_unit(open_model(sample_path("square_extrusion.ifc")))
    (1.0, 'radians')
    """
    unit = ifcopenshell.util.unit.get_project_unit(model.file, "PLANEANGLEUNIT")
    if unit is None:
        return 1.0, "radians"
    scale = float(ifcopenshell.util.unit.calculate_unit_scale(model.file, "PLANEANGLEUNIT"))
    if unit.is_a("IfcSIUnit"):
        return scale, _plural(ifcopenshell.util.unit.get_full_unit_name(unit))
    return scale, _plural(str(unit.Name))


def capture_source(path: str | os.PathLike | None) -> str:
    """``CaptureSource``: the capture's file name and the SHA-256 of its bytes, read in
    blocks so a large recording is never held in memory; for a folder of PNGs the digest of
    its files (each relative path, a NUL, its bytes, in sorted order); the name alone for a
    capture that is not on disk (a live camera).

    >>> import tempfile
    >>> scan = Path(tempfile.mkdtemp()) / "scan.npz"
    >>> _ = scan.write_bytes(b"")
    >>> capture_source(scan)
    'scan.npz sha256:e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855'
    """
    if path is None or not str(path):
        return "capture"
    source = Path(path)
    if source.is_file():
        with source.open("rb") as stream:
            digest = hashlib.file_digest(stream, "sha256")
    elif source.is_dir():
        digest = hashlib.sha256()
        for file in sorted(p for p in source.rglob("*") if p.is_file()):
            digest.update(file.relative_to(source).as_posix().encode() + b"\0")
            with file.open("rb") as stream:
                digest.update(hashlib.file_digest(stream, "sha256").digest())
    else:
        return source.name or str(path)
    return f"{source.name} sha256:{digest.hexdigest()}"


def read_deviation(model: Model, global_id: str) -> dict | None:
    """The element's ``FV_AsBuiltDeviation`` as plain values, lengths in METRES and
    ``RotationInPlane`` in radians; None if absent.

    Keys are the property names (as :meth:`Deviation.to_json`); ``CheckedAt`` is the ISO 8601
    string as written. Raises :class:`fv_vision.errors.ElementError` for an unknown GlobalId.
    """
    element = model.by_guid(global_id)
    pset = ifcopenshell.util.element.get_pset(element, PSET_NAME)
    if not pset:
        return None
    values = {name: value for name, value in pset.items() if name != "id"}
    for name in PSET_ALL_LENGTHS:
        if values.get(name) is not None:
            values[name] = _metres(values[name], model)
    if values.get("RotationInPlane") is not None:
        values["RotationInPlane"] = float(
            f"{values['RotationInPlane'] * angle_unit(model)[0]:.12g}"
        )
    return values


def _finite(metres: float | None) -> float | None:
    return metres if metres is None or math.isfinite(metres) else None


def _rounded(value: float, step: float) -> float:
    """``value`` to the decimal that resolves ``step`` (both in the same unit)."""
    decimals = math.ceil(-math.log10(step) - 1e-9)
    return round(value, decimals) + 0.0  # + 0.0: no "-0.0" in the file


def _plural(unit_name: str) -> str:
    name = unit_name.lower()
    return {"inch": "inches", "foot": "feet"}.get(name, name + "s")


def _check_owner(model: Model) -> None:
    """IFC2X3 requires an IfcOwnerHistory on every new property set and relation, and
    IfcOpenShell builds it from the file's IfcPersonAndOrganization and IfcApplication."""
    if model.schema != "IFC2X3":
        return
    missing = [
        name
        for name in ("IfcPersonAndOrganization", "IfcApplication")
        if not model.file.by_type(name)
    ]
    if missing:
        raise ModelError(
            f"{model.path.name}: is labelled IFC2X3 but has no {' and no '.join(missing)}, "
            "from which IFC2X3 requires the owner history of new property sets (is it IFC4 "
            "content labelled IFC2X3?); expected a complete IFC2X3 file."
        )


def _put_pset(
    model: Model, element, properties: dict, descriptions: dict
) -> ifcopenshell.entity_instance:
    """Edit the element's own pset if it has one, else add one: never a twin. Each property
    gets its Description (edit_pset writes values only)."""
    existing = ifcopenshell.util.element.get_pset(element, PSET_NAME, should_inherit=False)
    if existing:
        pset = model.file.by_id(existing["id"])
    else:
        pset = ifcopenshell.api.pset.add_pset(model.file, product=element, name=PSET_NAME)
    ifcopenshell.api.pset.edit_pset(model.file, pset=pset, properties=properties)
    for prop in pset.HasProperties:
        if prop.Name in descriptions:
            # IFC4X3 renamed a property's Description to Specification.
            field = "Description" if hasattr(prop, "Description") else "Specification"
            setattr(prop, field, descriptions[prop.Name])
    return pset


def _metres(value: float, model: Model) -> float:
    return float(f"{value * model.unit_scale:.12g}")
