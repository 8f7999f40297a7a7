"""FrameVision for Blender: check timber framing as built against the IFC plan.

A thin interface over ``fv_bim`` and ``fv_vision`` (no algorithm here), split as Bonsai is:
``core`` is the panel's steps without Blender, receiving a Plan and a Scene tool; ``tool``
implements them for Blender and Bonsai; ``props`` the Scene settings and cached results,
``operators`` and ``ui`` the panel (3D viewport sidebar, tab "FrameVision"); ``batch.py`` is
the headless ``blender -b`` check. Works with Bonsai (its open project is what is checked and
annotated) and without it (the add-on opens the IFC and builds the objects itself).

``bpy`` is imported when Blender registers the add-on, not with the package, so ``core`` is
imported and tested where Blender is not installed.
"""

from __future__ import annotations


def _classes() -> tuple:
    from . import operators, props, ui

    return (*props.classes, *operators.classes, *ui.classes)


def _handlers(bpy, tool) -> tuple:
    """(handler list, handler): sessions are dropped when a file is loaded, and forget a check
    the user undid."""
    handlers = bpy.app.handlers
    return (
        (handlers.load_post, tool.forget_on_load),
        (handlers.undo_post, tool.forget_undone),
        (handlers.redo_post, tool.forget_undone),
    )


def register() -> None:
    import bpy

    from . import props, tool

    register_classes, _ = bpy.utils.register_classes_factory(_classes())
    register_classes()
    props.register()
    for handlers, handler in _handlers(bpy, tool):
        handlers.append(handler)


def unregister() -> None:
    import bpy

    from . import props, tool

    for handlers, handler in _handlers(bpy, tool):
        if handler in handlers:
            handlers.remove(handler)
    props.unregister()
    _, unregister_classes = bpy.utils.register_classes_factory(_classes())
    unregister_classes()
    tool.forget_sessions()
