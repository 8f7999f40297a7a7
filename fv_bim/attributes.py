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

#: (entity that declares it, attribute, index in all three schemas, reader) for each reader.
READERS: list[tuple[str, str, int, object]] = []


def _reader(entity: str, name: str, index: int):
    read = operator.methodcaller("get_argument", index) if _BY_INDEX else operator.attrgetter(name)
    READERS.append((entity, name, index, read))
    return read


GLOBAL_ID = _reader("IfcRoot", "GlobalId", 0)
NAME = _reader("IfcRoot", "Name", 2)
OBJECT_PLACEMENT = _reader("IfcProduct", "ObjectPlacement", 5)
REPRESENTATION = _reader("IfcProduct", "Representation", 6)
PLACEMENT_REL_TO = _reader("IfcLocalPlacement", "PlacementRelTo", 0)
RELATIVE_PLACEMENT = _reader("IfcLocalPlacement", "RelativePlacement", 1)
LOCATION = _reader("IfcPlacement", "Location", 0)
AXIS = _reader("IfcAxis2Placement3D", "Axis", 1)
REF_DIRECTION_3D = _reader("IfcAxis2Placement3D", "RefDirection", 2)
REF_DIRECTION_2D = _reader("IfcAxis2Placement2D", "RefDirection", 1)
COORDINATES = _reader("IfcCartesianPoint", "Coordinates", 0)
DIRECTION_RATIOS = _reader("IfcDirection", "DirectionRatios", 0)
REPRESENTATIONS = _reader("IfcProductRepresentation", "Representations", 2)
REPRESENTATION_IDENTIFIER = _reader("IfcRepresentation", "RepresentationIdentifier", 1)
ITEMS = _reader("IfcRepresentation", "Items", 3)
SWEPT_AREA = _reader("IfcSweptAreaSolid", "SweptArea", 0)
POSITION = _reader("IfcSweptAreaSolid", "Position", 1)
EXTRUDED_DIRECTION = _reader("IfcExtrudedAreaSolid", "ExtrudedDirection", 2)
DEPTH = _reader("IfcExtrudedAreaSolid", "Depth", 3)
