"""A stand-in for Bonsai — NOT Bonsai — with exactly the calls the FrameVision add-on makes.

Bonsai (the IfcOpenShell project's Blender add-on) is not on PyPI, so the add-on's Bonsai path
is tested against this: ``bonsai.tool.Ifc.get()`` (the open project's ifcopenshell file or
None), ``Ifc.get_object(element)`` (the element's Blender object or None) and
``Ifc.get_entity(obj)`` (the object's element or None). :func:`place_like_bonsai` makes objects
the way Bonsai places a project: one object per product with a body, its world matrix the
product's placement moved by Bonsai's false origin.
"""

from __future__ import annotations

import sys
import types

import numpy as np


class Ifc:
    """bonsai.tool.Ifc with the three class methods the add-on calls."""

    file = None
    objects: dict[str, str] = {}  # GlobalId -> object name

    @classmethod
    def get(cls):
        return cls.file

    @classmethod
    def get_object(cls, element):
        import bpy

        name = cls.objects.get(element.GlobalId)
        return bpy.data.objects.get(name) if name else None

    @classmethod
    def get_entity(cls, obj):
        for global_id, name in cls.objects.items():
            if obj is not None and obj.name == name:
                return cls.file.by_guid(global_id)
        return None


def install(monkeypatch, ifc_file, objects: dict) -> None:
    """Make ``import bonsai.tool`` find this stand-in, with ``ifc_file`` loaded."""
    package = types.ModuleType("bonsai")
    package.__doc__ = "Stand-in for Bonsai (tests/bonsai_standin.py)."
    tool = types.ModuleType("bonsai.tool")
    tool.Ifc = type(
        "Ifc", (Ifc,), {"file": ifc_file, "objects": {g: o.name for g, o in objects.items()}}
    )
    package.tool = tool
    monkeypatch.setitem(sys.modules, "bonsai", package)
    monkeypatch.setitem(sys.modules, "bonsai.tool", tool)


def place_like_bonsai(model, false_origin) -> dict:
    """GlobalId -> object: an object per product with a body at its placement − false_origin."""
    import bpy
    from mathutils import Matrix

    from fv_bim.dread import body_representation
    from fv_bim.model import placement_matrix

    objects = {}
    for product in model.file.by_type("IfcProduct"):
        if body_representation(product) is None:
            continue
        world = placement_matrix(model, product).copy()
        world[:3, 3] -= np.asarray(false_origin, np.float64)
        name = f"{product.is_a()}/{product.Name}"
        obj = bpy.data.objects.new(name, bpy.data.meshes.new(name))
        obj.matrix_world = Matrix(world.tolist())
        bpy.context.scene.collection.objects.link(obj)
        objects[product.GlobalId] = obj
    return objects
