"""Fast reads of the few IFC attributes the traces read for every element.

``entity.Name`` in IfcOpenShell looks the attribute up by name on each read (its category,
then its index) before reading it; a large model's trace reads some twenty attributes per
element, and those lookups are a third of its time. These readers go straight to the
attribute's index, which is the same in IFC2X3, IFC4 and IFC4X3 for every entity that has
the attribute (``tests/test_model.py`` checks each against the three schemas). With an
IfcOpenShell whose entities have no ``get_argument`` (0.8), they read by name.

Each reader takes an entity of the class named in its comment (or a subtype) and returns
what ``getattr(entity, name)`` returns.

Example:

    >>> import ifcopenshell
    >>> f = ifcopenshell.file(schema="IFC4")
    >>> point = f.createIfcCartesianPoint((1.0, 2.0, 3.0))
    >>> COORDINATES(point)
    (1.0, 2.0, 3.0)
"""

from __future__ import annotations

import operator

import ifcopenshell

__all__ = [
    "READERS",
    "GLOBAL_ID",
    "NAME",
    "OBJECT_PLACEMENT",
    "REPRESENTATION",
    "PLACEMENT_REL_TO",
    "RELATIVE_PLACEMENT",
    "LOCATION",
    "AXIS",
    "REF_DIRECTION_3D",
    "REF_DIRECTION_2D",
    "COORDINATES",
    "DIRECTION_RATIOS",
    "REPRESENTATIONS",
    "REPRESENTATION_IDENTIFIER",
    "ITEMS",
    "SWEPT_AREA",
    "POSITION",
    "EXTRUDED_DIRECTION",
    "DEPTH",
]

_BY_INDEX = hasattr(ifcopenshell.entity_instance, "get_argument")

#: (entity that declares it, attribute, index in all three schemas) for each reader.
READERS: dict[str, tuple[str, str, int]] = {}


def _reader(key: str, entity: str, name: str, index: int):
    READERS[key] = (entity, name, index)
    if _BY_INDEX:
        return operator.methodcaller("get_argument", index)
    return operator.attrgetter(name)


GLOBAL_ID = _reader("GLOBAL_ID", "IfcRoot", "GlobalId", 0)
NAME = _reader("NAME", "IfcRoot", "Name", 2)
OBJECT_PLACEMENT = _reader("OBJECT_PLACEMENT", "IfcProduct", "ObjectPlacement", 5)
REPRESENTATION = _reader("REPRESENTATION", "IfcProduct", "Representation", 6)
PLACEMENT_REL_TO = _reader("PLACEMENT_REL_TO", "IfcLocalPlacement", "PlacementRelTo", 0)
RELATIVE_PLACEMENT = _reader("RELATIVE_PLACEMENT", "IfcLocalPlacement", "RelativePlacement", 1)
LOCATION = _reader("LOCATION", "IfcPlacement", "Location", 0)
AXIS = _reader("AXIS", "IfcAxis2Placement3D", "Axis", 1)
REF_DIRECTION_3D = _reader("REF_DIRECTION_3D", "IfcAxis2Placement3D", "RefDirection", 2)
REF_DIRECTION_2D = _reader("REF_DIRECTION_2D", "IfcAxis2Placement2D", "RefDirection", 1)
COORDINATES = _reader("COORDINATES", "IfcCartesianPoint", "Coordinates", 0)
DIRECTION_RATIOS = _reader("DIRECTION_RATIOS", "IfcDirection", "DirectionRatios", 0)
REPRESENTATIONS = _reader("REPRESENTATIONS", "IfcProductRepresentation", "Representations", 2)
REPRESENTATION_IDENTIFIER = _reader(
    "REPRESENTATION_IDENTIFIER", "IfcRepresentation", "RepresentationIdentifier", 1
)
ITEMS = _reader("ITEMS", "IfcRepresentation", "Items", 3)
SWEPT_AREA = _reader("SWEPT_AREA", "IfcSweptAreaSolid", "SweptArea", 0)
POSITION = _reader("POSITION", "IfcSweptAreaSolid", "Position", 1)
EXTRUDED_DIRECTION = _reader("EXTRUDED_DIRECTION", "IfcExtrudedAreaSolid", "ExtrudedDirection", 2)
DEPTH = _reader("DEPTH", "IfcExtrudedAreaSolid", "Depth", 3)
