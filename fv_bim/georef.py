"""Stakes and map coordinates in the IFC model: stake annotations and IfcMapConversion.

A model can carry its stakes itself, as ``IfcAnnotation`` points with ObjectType ``Stake``
(:func:`stakes_from_model`), so that ``fv check`` needs no stakes CSV. A surveyor may instead
give Easting, Northing and height on the site's map; a georeferenced model's
``IfcMapConversion`` (:func:`map_conversion`, :class:`MapConversion`) takes them to the
project frame. Both read the IFC once and give metres in the project frame; the CSVs
themselves are :mod:`fv_bim.stakes`'s.

Example: a metre project whose x axis points north, 500 m east and 1 km north of the map's
origin.

    >>> conversion = MapConversion(origin=(500.0, 1000.0, 0.0), angle=math.pi / 2, scale=1.0)
    >>> conversion.to_map(np.array([2.0, 0.0, 1.5])).round(9).tolist()
    [500.0, 1002.0, 1.5]
    >>> conversion.to_project(np.array([500.0, 1002.0, 1.5])).round(9).tolist()
    [2.0, 0.0, 1.5]
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import ifcopenshell.util.unit
import numpy as np

from fv_vision.errors import FvWarning, ModelError, StakeError
from fv_vision.transforms import apply, invert

from .model import Model, axis_placement_matrix, placement_matrix

__all__ = [
    "MapConversion",
    "STAKE_MARKER_PROPERTY",
    "STAKE_OBJECT_TYPE",
    "STAKE_PSET",
    "map_conversion",
    "stake_markers_from_model",
    "stakes_from_model",
]

#: The ObjectType that marks an IfcAnnotation as a stake.
STAKE_OBJECT_TYPE = "Stake"
#: The property set and property (IfcInteger) that give the AprilTag 36h11 id printed on a
#: stake annotation's stake, as a stakes CSV's ``marker`` column does.
STAKE_PSET, STAKE_MARKER_PROPERTY = "FV_Stake", "Marker"

# A Scale this close to the unit ratio is the ratio times a grid factor (UTM's is within
# 0.04 %); further off it is a different mistake, not a grid factor.
_SCALE_SLACK = 0.01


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


def stake_markers_from_model(model: Model) -> dict[str, int]:
    """The AprilTag 36h11 id printed on each stake the model carries: the ``Marker`` property
    (IfcInteger) of the stake annotation's ``FV_Stake`` property set, as a stakes CSV's
    ``marker`` column gives it. A stake without one is a plain stake and is not listed.

    Raises :class:`StakeError` for an id that is not a whole number from 0 to 586, or one id
    on two stakes (each printed tag is unique).
    """
    import ifcopenshell.util.element

    from .stakes import MARKER_IDS

    markers: dict[str, int] = {}
    for annotation in model.file.by_type("IfcAnnotation"):
        if (annotation.ObjectType or "").strip().lower() != STAKE_OBJECT_TYPE.lower():
            continue
        pset = ifcopenshell.util.element.get_pset(annotation, STAKE_PSET) or {}
        value = pset.get(STAKE_MARKER_PROPERTY)
        if value is None:
            continue
        name = (annotation.Name or "").strip()
        if isinstance(value, bool) or not isinstance(value, int) or value not in MARKER_IDS:
            raise StakeError(
                f"{model.path.name}: stake {name!r} has {STAKE_PSET}.{STAKE_MARKER_PROPERTY} "
                f"{value!r}; expected an AprilTag 36h11 id, a whole number from 0 to 586."
            )
        other = next((n for n, m in markers.items() if m == value), None)
        if other is not None:
            raise StakeError(
                f"{model.path.name}: marker {value} is on stake {other!r} and on stake {name!r}; "
                "each printed tag must be unique."
            )
        markers[name] = int(value)
    return markers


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
        return apply(self.wcs, metres)

    def to_map(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) float64 metres, project frame → (..., 3) map coordinates (map unit)."""
        p = np.asarray(points, np.float64)
        local = apply(invert(self.wcs), p) / self.project_unit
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
