"""Write the as-built deviation back into the plan: ``FV_AsBuiltDeviation`` in a new IFC.

A BIM coordinator reads a check where the plan lives: on each checked element (the
``IfcElementAssembly`` or ``IfcWallElementedCase`` and the ``IfcMember`` s whose faces were
measured) a property set ``FV_AsBuiltDeviation`` (DESIGN.md) holds the figures of
:class:`fv_bim.results.Deviation`. Lengths are converted from metres to the project's length
unit here, once, and written as ``IfcLengthMeasure`` (never bare reals, which would be
unitless); ``WithinTolerance`` is an ``IfcBoolean``, ``MatchedVertices`` an ``IfcInteger``,
``CaptureSource`` and ``Method`` are ``IfcLabel`` s and ``CheckedAt`` an ``IfcDateTime`` in
ISO 8601 to the second (IFC2X3 has no ``IfcDateTime``: there it is an ``IfcLabel`` holding
the same string).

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

import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import ifcopenshell
import ifcopenshell.api.pset
import ifcopenshell.util.element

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
]

#: The output suffix :func:`write_deviations` accepts (IFC STEP physical files).
IFC_SUFFIX = ".ifc"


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
    return [
        _put_pset(model, element, props)
        for element, props in zip(elements, properties, strict=True)
    ]


def pset_properties(model: Model, deviation: Deviation, *, label: str = "deviation") -> dict:
    """The property set's values as typed IFC values of ``model.file``, lengths in project units.

    label : names the element in the error raised for a length that is not finite.

    Example:
        >>> import datetime, numpy as np
        >>> from fv_bim.model import open_model
        >>> from fv_samples import sample_path
        >>> model = open_model(sample_path("stud_wall_mm.ifc"))
        >>> dev = Deviation(0.012, 0.006, 0.007, np.array([0.005, 0, 0]), 0.02, 0.002, 8,
        ...                 "scan.npz", "FrameVision", datetime.datetime(2026, 12, 13, 9, 30))
        >>> props = pset_properties(model, dev)
        >>> props["HausdorffDistance"].is_a(), props["HausdorffDistance"].wrappedValue
        ('IfcLengthMeasure', 12.0)
        >>> props["CheckedAt"]
        IfcDateTime('2026-12-13T09:30:00')
    """
    values = deviation.to_json()
    properties: dict = {}
    for name in PSET_LENGTHS:
        metres = values[name]
        if metres is None and (not deviation.measured or name in PSET_OPTIONAL_LENGTHS):
            # Not measured: no figure is written (none is guessed), and an earlier check's
            # figure is taken out (edit_pset deletes a property set to None).
            properties[name] = None
            continue
        if metres is None or not math.isfinite(metres):
            raise FvError(f"{label}: {name} is {metres}; expected a finite length in metres.")
        properties[name] = model.file.createIfcLengthMeasure(_project_units(metres, model))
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


def read_deviation(model: Model, global_id: str) -> dict | None:
    """The element's ``FV_AsBuiltDeviation`` as plain values, lengths in METRES; None if absent.

    Keys are the property names (as :meth:`Deviation.to_json`); ``CheckedAt`` is the ISO 8601
    string as written. Raises :class:`fv_vision.errors.ElementError` for an unknown GlobalId.
    """
    element = model.by_guid(global_id)
    pset = ifcopenshell.util.element.get_pset(element, PSET_NAME)
    if not pset:
        return None
    values = {name: value for name, value in pset.items() if name != "id"}
    for name in PSET_LENGTHS:
        if values.get(name) is not None:
            values[name] = _metres(values[name], model)
    return values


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


def _put_pset(model: Model, element, properties: dict) -> ifcopenshell.entity_instance:
    """Edit the element's own pset if it has one, else add one: never a twin."""
    existing = ifcopenshell.util.element.get_pset(element, PSET_NAME, should_inherit=False)
    if existing:
        pset = model.file.by_id(existing["id"])
    else:
        pset = ifcopenshell.api.pset.add_pset(model.file, product=element, name=PSET_NAME)
    ifcopenshell.api.pset.edit_pset(model.file, pset=pset, properties=properties)
    return pset


def _project_units(metres: float, model: Model) -> float:
    """Metres → project units, rounded off the float noise of the division (1e-12 relative)."""
    value = metres / model.unit_scale
    return float(f"{value:.12g}")


def _metres(value: float, model: Model) -> float:
    return float(f"{value * model.unit_scale:.12g}")
