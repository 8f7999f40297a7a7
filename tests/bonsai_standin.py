"""A stand-in for Bonsai — NOT Bonsai — with exactly the calls the FrameVision add-on makes.

The add-on's Bonsai path is tested against real Bonsai 0.8.1 (``tests/test_bonsai_real.py``,
on bpy 4.2); this stand-in keeps a fast check of the same path in the main environment
(bpy 5.0). It offers ``bonsai.tool.Ifc.get()`` (the open project's ifcopenshell file or None),
``Ifc.get_path()``, ``Ifc.get_object(element)``, ``Ifc.get_entity(obj)`` and ``Ifc.Operator``
(an IFC edit run through ``execute``, recorded in ``Ifc.edits``), and Bonsai's georeference
settings on the scene (``BIMGeoreferenceProperties``: the false origin's offset in project
units, as text, and its x axis). :func:`place_like_bonsai` makes objects the way Bonsai places
a project: one object per product (an Empty where it has no body), its world matrix the
product's placement moved by Bonsai's false origin.
"""

from __future__ import annotations

import functools
import sys
import types

import numpy as np


class Ifc:
    """bonsai.tool.Ifc with the class methods the add-on calls."""

    file = None
    path = ""
    objects: dict[str, str] = {}  # GlobalId -> object name
    edits: list[str] = []

    @classmethod
    def get(cls):
        return cls.file

    @classmethod
    def get_path(cls):
        return cls.path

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

    class Operator:
        """An IFC edit: ``execute`` runs ``_execute`` (Bonsai wraps it in its transaction)."""

        def execute(self, context):
            Ifc.edits.append(self.bl_idname)
            self._execute(context)
            return {"FINISHED"}


def install(monkeypatch, model, objects: dict, *, false_origin=(0.0, 0.0, 0.0), x_axis=(1, 0)):
    """Make ``import bonsai.tool`` find this stand-in with ``model``'s file loaded from its
    path, ``objects`` (GlobalId → object) as Bonsai's, and Bonsai's false origin (metres,
    project frame; ``x_axis`` its x axis) in the scene's georeference settings."""
    import bpy

    package = types.ModuleType("bonsai")
    package.__doc__ = "Stand-in for Bonsai (tests/bonsai_standin.py)."
    tool = types.ModuleType("bonsai.tool")
    tool.Ifc = type(
        "Ifc",
        (Ifc,),
        {
            "file": model.file,
            "path": str(model.path),
            "objects": {g: o.name for g, o in objects.items()},
        },
    )
    Ifc.edits = []
    package.tool = tool
    monkeypatch.setitem(sys.modules, "bonsai", package)
    monkeypatch.setitem(sys.modules, "bonsai.tool", tool)
    georeference_type = _georeference()
    if not georeference_type.is_registered:
        bpy.utils.register_class(georeference_type)
    monkeypatch.setattr(
        bpy.types.Scene,
        "BIMGeoreferenceProperties",
        bpy.props.PointerProperty(type=georeference_type),
        raising=False,
    )
    georeference = bpy.context.scene.BIMGeoreferenceProperties
    offset = np.asarray(false_origin, np.float64) / model.unit_scale
    georeference.has_blender_offset = bool(offset.any() or tuple(x_axis) != (1, 0))
    georeference.blender_offset_x, georeference.blender_offset_y = repr(offset[0]), repr(offset[1])
    georeference.blender_offset_z = repr(offset[2])
    georeference.blender_x_axis_abscissa = repr(float(x_axis[0]))
    georeference.blender_x_axis_ordinate = repr(float(x_axis[1]))


@functools.cache
def _georeference():
    """The part of Bonsai's BIMGeoreferenceProperties the add-on reads, as a PropertyGroup
    (made when first needed: it needs bpy)."""
    import bpy

    text = bpy.props.StringProperty
    fields = {
        "has_blender_offset": bpy.props.BoolProperty(),
        "blender_offset_x": text(default="0"),
        "blender_offset_y": text(default="0"),
        "blender_offset_z": text(default="0"),
        "blender_x_axis_abscissa": text(default="1"),
        "blender_x_axis_ordinate": text(default="0"),
    }
    return type("Georeference", (bpy.types.PropertyGroup,), {"__annotations__": fields})


def place_like_bonsai(model, false_origin, x_axis=(1, 0)) -> dict:
    """GlobalId -> object: an object per placed product, as Bonsai's loader makes them (a mesh
    for a product with a body, an Empty for the rest: spatial elements, assemblies), its world
    matrix the product's placement carried through the false origin (``false_origin`` in
    metres, project frame, the scene's x axis along ``x_axis``)."""
    import bpy
    from mathutils import Matrix

    from blender_addon.core import origin_transform
    from fv_bim.dread import body_representation
    from fv_bim.model import placement_matrix

    transform = origin_transform(false_origin, x_axis)
    objects = {}
    for product in model.file.by_type("IfcProduct"):
        if product.ObjectPlacement is None:
            continue
        name = f"{product.is_a()}/{product.Name}"
        data = bpy.data.meshes.new(name) if body_representation(product) is not None else None
        obj = bpy.data.objects.new(name, data)
        obj.matrix_world = Matrix((transform @ placement_matrix(model, product)).tolist())
        bpy.context.scene.collection.objects.link(obj)
        objects[product.GlobalId] = obj
    return objects
