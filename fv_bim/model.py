"""Opening an IFC model: its schema, its length unit, and where its products are placed.

Everything FrameVision takes from an IFC file passes through a :class:`Model`, so the
conversion from project units to metres happens once, here (DESIGN.md, units and frames).
:func:`placement_matrix` walks a product's ``IfcLocalPlacement`` chain up to the world
coordinate system in float64 and returns it in metres: a model placed 1,000 km from its
origin keeps its millimetres (a float64 at 1e6 m resolves 1e-10 m).

Example: a millimetre model with one product placed 1,000 km out.

    >>> import tempfile, ifcopenshell
    >>> f = ifcopenshell.file(schema="IFC4")
    >>> unit = f.createIfcSIUnit(None, "LENGTHUNIT", "MILLI", "METRE")
    >>> project = f.createIfcProject(ifcopenshell.guid.new(), Name="P",
    ...                              UnitsInContext=f.createIfcUnitAssignment([unit]))
    >>> where = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((1e9, 2.5, 0.0)))
    >>> wall = f.createIfcWall(ifcopenshell.guid.new(), Name="W",
    ...                        ObjectPlacement=f.createIfcLocalPlacement(None, where))
    >>> path = tempfile.mkdtemp() + "/tiny.ifc"; f.write(path)
    >>> model = open_model(path)
    >>> model.schema, model.unit_name, model.unit_scale
    ('IFC4', 'MILLIMETRE', 0.001)
    >>> placement_matrix(model, model.by_guid(wall.GlobalId))[:3, 3].tolist()
    [1000000.0, 0.0025, 0.0]
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import warnings
from pathlib import Path

import ifcopenshell
import ifcopenshell.util.placement
import ifcopenshell.util.unit
import numpy as np

from fv_vision.errors import ElementError, FvWarning, ModelError

from . import attributes

__all__ = [
    "Model",
    "open_model",
    "model_of_file",
    "placement_matrix",
    "placement_chain",
    "axis_placement_matrix",
    "parts_of",
    "whole_of",
    "wholes_of",
    "SCHEMAS",
    "MAX_COORDINATE",
    "MAX_PLACEMENT_DEPTH",
]

#: The IFC schemas FrameVision reads (``Model.schema``).
SCHEMAS = ("IFC2X3", "IFC4", "IFC4X3")
#: Characters in an IFC GlobalId (128 bits in IFC's base 64).
GLOBAL_ID_LENGTH = 22

#: Most IfcLocalPlacements above one product. Real exports nest a handful (site, building,
#: storey, assembly, part); a deeper chain is a broken file, and IfcOpenShell's geometry
#: would recurse along it.
MAX_PLACEMENT_DEPTH = 1000

#: Farthest (metres) a placement or a planned point may be from the project origin: a
#: million kilometres is beyond any building, keeps registrations' sums finite and the
#: D-READ weld keys (coordinate / 1e-9 m) inside int64.
MAX_COORDINATE = 1e9

_SPF_MAGIC = b"ISO-10303-21"
_SPF_END = b"END-ISO-10303-21"
_TAIL_BYTES = 4096
# A quoted string ('' is a quote inside it; the loop unrolled, which is faster) or a comment.
_STRING_OR_COMMENT = re.compile(rb"'[^']*(?:''[^']*)*'|/\*.*?\*/", re.DOTALL)
# With strings and comments blanked, "#id =" is only ever an instance's start: a reference in
# the parameters is followed by a comma or a bracket.
_DEFINED = re.compile(rb"#(\d+)\s*=")
_ID = re.compile(rb"#(\d+)")  # every id, defined or referenced


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """An opened IFC file with its schema and length unit.

    ``unit_scale`` is metres per project length unit (0.001 for millimetres, 0.0254 for
    inches); ``unit_name`` is IfcOpenShell's full unit name ("MILLIMETRE", "INCH", ...).
    ``repairs`` says what the file held that IfcOpenShell dropped on reading, so a file
    written from ``file`` would differ from the input (:mod:`fv_bim.writeback` warns).
    Keep the Model alive as long as its entities are used: ``file`` owns them.
    """

    file: ifcopenshell.file
    path: Path
    schema: str
    unit_scale: float
    unit_name: str
    #: What IfcOpenShell repaired on reading (duplicate ids, unknown or malformed entities,
    #: references to entities the file does not define), as a phrase; "" if nothing.
    repairs: str = ""
    _placements: dict = dataclasses.field(default_factory=dict, init=False, repr=False)
    # Placements from each cached one to the world, itself included (the depth guard).
    _placement_depths: dict = dataclasses.field(default_factory=dict, init=False, repr=False)

    def by_guid(self, global_id: str) -> ifcopenshell.entity_instance:
        """The entity with ``global_id``; :class:`ElementError` if the file has none, saying
        how to list them, and to quote one that a shell cut at a ``$`` (an IFC GlobalId has
        22 characters, ``$`` among them; unquoted, ``2S$hMQb...`` arrives as ``2S``)."""
        try:
            return self.file.by_guid(global_id)
        except RuntimeError:
            pass
        listing = f"list the model's GlobalIds with `fv points {self.path}`"
        if len(global_id) >= GLOBAL_ID_LENGTH:
            raise ElementError(
                f"{self.path.name}: no element has GlobalId {global_id!r}; {listing}."
            )
        starting = [
            e.GlobalId for e in self.file.by_type("IfcRoot") if e.GlobalId.startswith(global_id)
        ]
        like = f" (the model has '{sorted(starting)[0]}')" if global_id and starting else ""
        raise ElementError(
            f"{self.path.name}: no element has GlobalId {global_id!r}, which has "
            f"{len(global_id)} of a GlobalId's {GLOBAL_ID_LENGTH} characters: a shell cuts an "
            f"unquoted GlobalId at its '$', so put it in single quotes{like}, or {listing}."
        )


def open_model(path: str | os.PathLike) -> Model:
    """Open an IFC2X3, IFC4 or IFC4X3 STEP file and read its length unit.

    Raises :class:`ModelError` (one sentence) for a missing file, a file that is not IFC, a
    truncated file, a missing or unsupported schema and a file without an IfcProject. A
    project without a length unit is read in metres (IFC's default), with an
    :class:`FvWarning` that says so.
    """
    path = Path(path)
    _check_spf(path)
    try:
        ifc = ifcopenshell.open(str(path))
    except ifcopenshell.SchemaError as error:
        schema = _schema_of(error)
        if not schema:
            raise ModelError(
                f"{path}: the file declares no schema (its FILE_SCHEMA is empty); "
                f"expected one of {', '.join(SCHEMAS)}."
            ) from None
        raise ModelError(
            f"{path}: {schema} is not supported; expected one of {', '.join(SCHEMAS)}."
        ) from None
    except (ifcopenshell.Error, OSError) as error:
        raise ModelError(f"{path}: cannot be read as IFC ({error}).") from None
    return model_of_file(ifc, path, repairs=_repairs(path, ifc))


def model_of_file(ifc: ifcopenshell.file, path: str | os.PathLike, *, repairs: str = "") -> Model:
    """A :class:`Model` around an IFC file already open in memory (Bonsai's live project),
    not a copy: the same schema and unit checks as :func:`open_model`. ``path`` is where the
    file lives (for messages, and so no output overwrites it); ``repairs`` what IfcOpenShell
    changed on reading, when known.
    """
    path = Path(path)
    if ifc.schema not in SCHEMAS:
        raise ModelError(
            f"{path}: schema {ifc.schema_identifier} is not supported; "
            f"expected one of {', '.join(SCHEMAS)}."
        )
    if not ifc.by_type("IfcProject"):
        raise ModelError(
            f"{path}: the file has no IfcProject; expected one, which holds the units and "
            "contexts every IFC file needs."
        )
    unit_scale, unit_name = _length_unit(ifc, path)
    return Model(
        file=ifc,
        path=path,
        schema=ifc.schema,
        unit_scale=unit_scale,
        unit_name=unit_name,
        repairs=repairs,
    )


def parts_of(element) -> list:
    """The element's direct parts: what it aggregates (IfcRelAggregates) and nests
    (IfcRelNests), in relation order. An assembly's members, a wall's studs and plates.

    This and :func:`whole_of` are the one walk of the aggregation tree; callers that go
    deeper recurse on them.
    """
    return [
        part
        for relation in (
            *(getattr(element, "IsDecomposedBy", None) or ()),
            *(getattr(element, "IsNestedBy", None) or ()),
        )
        for part in relation.RelatedObjects
    ]


def whole_of(element):
    """The element this one is aggregated or nested in (an assembly, a wall), or None."""
    for relation in (
        *(getattr(element, "Decomposes", None) or ()),
        *(getattr(element, "Nests", None) or ()),
    ):
        return relation.RelatingObject
    return None


def wholes_of(element) -> list:
    """Every element ``element`` is part of, nearest first (its assembly, that one's wall, the
    storey, ...). A file whose aggregation leads back to an element is refused
    (:class:`ModelError`), never walked for ever."""
    found, seen = [], {element.id()}
    whole = whole_of(element)
    while whole is not None:
        if whole.id() in seen:
            raise ModelError(
                f"#{whole.id()} {whole.is_a()}: its aggregation or nesting leads back to itself "
                "(a cycle); expected a tree of parts."
            )
        seen.add(whole.id())
        found.append(whole)
        whole = whole_of(whole)
    return found


def placement_matrix(model: Model, product_or_placement) -> np.ndarray:
    """Where a product (or an IfcObjectPlacement / IfcAxis2Placement) sits in the world.

    Returns a (4, 4) float64 matrix, metres, project frame: it maps local coordinates in
    metres to world coordinates in metres (rotation part unitless, translation in metres).
    A product without ``ObjectPlacement`` is at the origin. Matrices of IfcLocalPlacements
    are cached on the model (they repeat along every chain).
    """
    entity = product_or_placement
    if not isinstance(entity, ifcopenshell.entity_instance):
        raise ElementError(
            f"placement_matrix: expected an IFC product or placement, got {type(entity).__name__}."
        )
    if entity.is_a("IfcProduct"):
        entity = attributes.OBJECT_PLACEMENT(entity)
        if entity is None:
            return np.eye(4)
    if entity.is_a("IfcPlacement"):
        return axis_placement_matrix(entity, model.unit_scale)
    if entity.is_a("IfcObjectPlacement"):
        return _object_placement(model, entity).copy()
    raise ElementError(
        f"{model.path.name}: #{entity.id()} is an {entity.is_a()}; "
        "expected a product or a placement."
    )


def placement_chain(product) -> tuple[tuple[int, str], ...]:
    """The placements a product's position comes from, its own first: ((id, type), ...).

    Example:
        >>> import ifcopenshell
        >>> f = ifcopenshell.file(schema="IFC4")
        >>> up = f.createIfcLocalPlacement(None, f.createIfcAxis2Placement3D(
        ...     f.createIfcCartesianPoint((0.0, 0.0, 0.0))))
        >>> own = f.createIfcLocalPlacement(up, up.RelativePlacement)
        >>> [step == (p.id(), "IfcLocalPlacement") for step, p in
        ...  zip(placement_chain(f.createIfcMember(ObjectPlacement=own)), (own, up))]
        [True, True]
    """
    return tuple((p.id(), p.is_a()) for p in _placements_up(product.ObjectPlacement))


def _placements_up(placement, *, where: str = "") -> list:
    """The placement and those it is relative to, up to the world.

    Walked in a loop, not recursively. A cycle, and a chain deeper than
    :data:`MAX_PLACEMENT_DEPTH`, are refused with :class:`ElementError`; ``where`` (a file
    name) begins its sentence.
    """
    chain, seen = [], set()
    while placement is not None:
        problem = None
        if placement.id() in seen:
            problem = f"returns to #{placement.id()} (a cycle)"
        elif len(chain) == MAX_PLACEMENT_DEPTH:
            problem = f"is deeper than {MAX_PLACEMENT_DEPTH} placements"
        if problem:
            raise ElementError(
                f"{where}{': ' if where else ''}#{chain[0].id()} {chain[0].is_a()}: its "
                f"PlacementRelTo chain {problem}; expected a chain that ends at the world "
                "coordinate system within a few placements."
            )
        seen.add(placement.id())
        chain.append(placement)
        placement = placement.PlacementRelTo if placement.is_a("IfcLocalPlacement") else None
    return chain


def axis_placement_matrix(placement, unit_scale: float) -> np.ndarray:
    """An IfcAxis2Placement3D / IfcAxis2Placement2D as a (4, 4) float64 matrix, metres.

    Axes follow IFC (and IfcOpenShell): z = Axis (default +z), x = RefDirection made
    orthogonal to z (default +x), y = z × x. The location is scaled by ``unit_scale``.

    Example: a board lying along y, 2 m (2000 mm) up.

        >>> import ifcopenshell
        >>> f = ifcopenshell.file(schema="IFC4")
        >>> lying = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 2000.0)),
        ...     f.createIfcDirection((0.0, 1.0, 0.0)), f.createIfcDirection((1.0, 0.0, 0.0)))
        >>> axis_placement_matrix(lying, 0.001).round(12).tolist()
        [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0]]
    """
    kind = placement.is_a()
    location = attributes.LOCATION(placement) if placement.is_a("IfcPlacement") else None
    if location is None:
        raise ElementError(
            f"#{placement.id()}: {kind} has no Location; expected an IfcCartesianPoint."
        )
    if location.is_a() != "IfcCartesianPoint":
        raise ElementError(
            f"#{placement.id()}: {kind} located by {location.is_a()} is not supported; "
            "expected an IfcCartesianPoint."
        )
    coordinates = (*attributes.COORDINATES(location), 0.0, 0.0)[:3]
    ratios = attributes.DIRECTION_RATIOS
    if kind == "IfcAxis2Placement2D":
        z = (0.0, 0.0, 1.0)
        ref = attributes.REF_DIRECTION_2D(placement)
        x = (*ratios(ref)[:2], 0.0) if ref is not None else (1.0, 0.0, 0.0)
    elif kind == "IfcAxis2Placement3D":
        axis, ref = attributes.AXIS(placement), attributes.REF_DIRECTION_3D(placement)
        z = ratios(axis) if axis is not None else (0.0, 0.0, 1.0)
        x = ratios(ref) if ref is not None else (1.0, 0.0, 0.0)
    else:
        raise ElementError(
            f"#{placement.id()}: {placement.is_a()} is not supported; "
            "expected an IfcAxis2Placement."
        )
    tx, ty, tz = (c * unit_scale for c in coordinates)
    if tuple(z) == (0.0, 0.0, 1.0) and tuple(x) == (1.0, 0.0, 0.0):
        return np.array(((1.0, 0, 0, tx), (0, 1.0, 0, ty), (0, 0, 1.0, tz), (0, 0, 0, 1.0)))
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = _orthonormal_axes(z, x, placement)
    return np.array(((x0, y0, z0, tx), (x1, y1, z1, ty), (x2, y2, z2, tz), (0, 0, 0, 1.0)))


def _orthonormal_axes(z, x, entity) -> tuple:
    """Rows of the rotation whose columns are (x, y, z), as IfcOpenShell builds them.

    Plain floats: these are 3-vectors by the thousand, where numpy's per-call cost dominates.
    """
    z_norm = math.sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
    if z_norm == 0.0:
        raise ElementError(f"#{entity.id()}: {entity.is_a()} has a zero-length Axis.")
    z0, z1, z2 = z[0] / z_norm, z[1] / z_norm, z[2] / z_norm
    along = x[0] * z0 + x[1] * z1 + x[2] * z2
    x0, x1, x2 = x[0] - along * z0, x[1] - along * z1, x[2] - along * z2
    x_norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if x_norm < 1e-12:
        raise ElementError(
            f"#{entity.id()}: {entity.is_a()} has a RefDirection parallel to its Axis."
        )
    x0, x1, x2 = x0 / x_norm, x1 / x_norm, x2 / x_norm
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    return ((x0, y0, z0), (x1, y1, z1), (x2, y2, z2))


def _object_placement(model: Model, placement) -> np.ndarray:
    """The placement's matrix: its chain is walked up to the first cached (or the world)
    placement, then composed downwards, caching each; a placement farther than
    :data:`MAX_COORDINATE` (or not finite: numbers near 1e308 add up to infinity) is
    refused."""
    cache = model._placements
    cached = cache.get(placement.id())
    if cached is not None:
        return cached
    # Up to the first placement already composed (its own chain was checked then) or the
    # world; the cycle and depth checks of _placements_up, without walking the cached part
    # again (its depth is cached with it).
    depths = model._placement_depths
    pending, seen, step, matrix, depth = [], set(), placement, None, 0
    while step is not None:
        key = step.id()
        matrix = cache.get(key)
        if matrix is not None:
            depth = depths[key]
            break
        if key in seen or len(pending) == MAX_PLACEMENT_DEPTH:
            _placements_up(placement, where=model.path.name)  # raises, naming the problem
        seen.add(key)
        pending.append(step)
        step = attributes.PLACEMENT_REL_TO(step) if step.is_a("IfcLocalPlacement") else None
    if depth + len(pending) > MAX_PLACEMENT_DEPTH:
        _placements_up(placement, where=model.path.name)  # raises: the chain is too deep
    for step in reversed(pending):
        depth += 1
        matrix = _own_placement(model, step, matrix)
        if not np.abs(matrix).max() <= MAX_COORDINATE:  # NaN compares False: refused too
            raise ElementError(
                f"{model.path.name}: #{step.id()} {step.is_a()} (with the placements it is "
                "relative to) puts its products at coordinates that are not finite or farther "
                f"than {MAX_COORDINATE:.0e} m from the project origin; expected the "
                "coordinates of a building."
            )
        cache[step.id()] = matrix
        depths[step.id()] = depth
    return matrix


def _own_placement(model: Model, placement, parent: np.ndarray | None) -> np.ndarray:
    if not placement.is_a("IfcLocalPlacement"):
        return _other_placement(model, placement)
    relative = attributes.RELATIVE_PLACEMENT(placement)
    if relative is None:
        raise ElementError(
            f"{model.path.name}: #{placement.id()} IfcLocalPlacement has no RelativePlacement; "
            "expected an IfcAxis2Placement."
        )
    local = axis_placement_matrix(relative, model.unit_scale)
    if parent is None:
        return local
    # The parent is bounded (checked) and the rotation's entries are at most 1: a bounded
    # translation cannot overflow. A wild one may; the caller refuses what comes out.
    if np.abs(local[:3, 3]).max() <= MAX_COORDINATE:
        return parent @ local
    with np.errstate(over="ignore", invalid="ignore"):
        return parent @ local


def _other_placement(model: Model, placement) -> np.ndarray:
    """Grid and linear placements: IfcOpenShell's reading, converted to metres."""
    try:
        matrix = np.array(ifcopenshell.util.placement.get_local_placement(placement), dtype=float)
    except Exception as error:  # IfcOpenShell raises assorted errors for odd placements
        raise ElementError(
            f"{model.path.name}: #{placement.id()} {placement.is_a()} cannot be resolved ({error})."
        ) from None
    matrix[:3, 3] *= model.unit_scale
    return matrix


def _check_spf(path: Path) -> None:
    """A STEP physical file that begins and ends as one (catches cut downloads)."""
    if not path.exists():
        raise ModelError(f"{path}: no such file.")
    if not path.is_file():
        raise ModelError(f"{path}: is not a file; expected an IFC (.ifc) file.")
    size = path.stat().st_size
    with path.open("rb") as stream:
        head = stream.read(256).lstrip(b"\xef\xbb\xbf \t\r\n")
        stream.seek(max(0, size - _TAIL_BYTES))
        tail = stream.read()
    if not head.startswith(_SPF_MAGIC):
        raise ModelError(f"{path}: is not an IFC file; expected an ISO-10303-21 STEP file.")
    if _SPF_END not in tail:
        raise ModelError(f"{path}: the file is truncated; it does not end with END-ISO-10303-21.")


def _repairs(path: Path, ifc: ifcopenshell.file) -> str:
    """What the STEP text holds that the parsed file does not, as a phrase ("" if nothing).

    IfcOpenShell keeps one of entities that share an id, drops unknown and malformed
    entities, and leaves references to undefined ids empty; written again, such a file is
    silently repaired. Counted from the ``#id=`` instances and ``#id`` references of the
    text (quoted strings and comments left out).
    """
    text = _STRING_OR_COMMENT.sub(b" ", path.read_bytes().split(b"DATA;", 1)[-1])
    defined = [int(i) for i in _DEFINED.findall(text)]
    unique = set(defined)
    held = len(ifc.entity_names())  # the ids of the parsed instances, without wrapping each
    undefined = {int(i) for i in set(_ID.findall(text))} - unique
    found = [
        f"{count} {one if count == 1 else many}"
        for count, one, many in (
            (len(defined) - len(unique), "entity with a repeated id", "entities with repeated ids"),
            (len(unique) - held, "unknown or malformed entity", "unknown or malformed entities"),
            (len(undefined), "reference to an undefined id", "references to undefined ids"),
        )
        if count > 0
    ]
    return ", ".join(found)


def _schema_of(error: Exception) -> str:
    text = str(error)
    return text.split(":", 1)[1].strip() if ":" in text else text


def _length_unit(ifc: ifcopenshell.file, path: Path) -> tuple[float, str]:
    has_project = bool(ifc.by_type("IfcProject"))
    unit = ifcopenshell.util.unit.get_project_unit(ifc, "LENGTHUNIT") if has_project else None
    if unit is None:
        warnings.warn(
            f"{path.name}: the project assigns no length unit; assumed metres (IFC's default).",
            FvWarning,
            stacklevel=3,
        )
        return 1.0, "METRE"
    scale = float(ifcopenshell.util.unit.calculate_unit_scale(ifc))
    return scale, ifcopenshell.util.unit.get_full_unit_name(unit)
