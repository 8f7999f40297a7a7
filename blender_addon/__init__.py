"""FrameVision for Blender: check timber framing as built against the IFC plan.

A thin interface over ``fv_bim`` and ``fv_vision`` (no algorithm here): ``core`` is the check
session without Blender, ``tool`` the Blender objects, ``props`` the Scene settings,
``operators`` and ``ui`` the panel (3D viewport sidebar, tab "FrameVision"); ``batch.py`` is
the headless ``blender -b`` check. Works with Bonsai (its open project is what is checked and
annotated) and without it (the add-on opens the IFC and builds the objects itself).
"""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from . import operators, props, tool, ui

classes = (*props.classes, *operators.classes, *ui.classes)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


@persistent
def _forget_on_load(_filepath) -> None:
    # A session holds the model and capture of the file that was open; a loaded .blend keeps
    # its cached results in the Scene properties but must open its model again.
    tool.forget_sessions()


def register() -> None:
    _register_classes()
    props.register()
    bpy.app.handlers.load_post.append(_forget_on_load)


def unregister() -> None:
    if _forget_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_forget_on_load)
    props.unregister()
    _unregister_classes()
    tool.forget_sessions()
