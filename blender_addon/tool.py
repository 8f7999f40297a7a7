"""The Blender side: objects, colours, camera, render and .blend for a check (``bpy`` here).

Every point placed in Blender comes from the library in float64, project frame, and is moved
into the scene frame by a (4, 4) project → scene transform before it becomes float32 (see
``core`` for the choice of origin). Objects made here live in the "FrameVision" collection;
showing a new result replaces the previous one.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from . import core

COLLECTION = "FrameVision"
PLAN = "FV plan"
RESULTS = "FV as-built"
POINTS = "FV points"
OUTLINE_COLOUR = (0.0, 0.25, 1.0, 1.0)
PLANE_COLOUR = (0.0, 0.75, 0.9, 1.0)
TARGET_COLOUR = (0.55, 0.0, 0.75, 1.0)
DREAD_COLOUR = (0.05, 0.05, 0.05, 1.0)
GUID_KEY = "ifc_global_id"

_sessions: dict[str, core.Session] = {}


def session(scene) -> core.Session:
    """The scene's check session (kept while Blender runs; not saved in the .blend)."""
    return _sessions.setdefault(scene.name_full, core.Session())


def forget_sessions() -> None:
    _sessions.clear()


def bonsai_tool():
    """Bonsai's ``bonsai.tool`` when Bonsai is enabled and has a project loaded, else None.

    Cheap enough for ``poll()``: an add-on that is not enabled is not imported.
    """
    if "bonsai" not in sys.modules:
        return None
    try:
        import bonsai.tool as tool
    except ImportError:
        return None
    return tool if tool.Ifc.get() is not None else None


def bonsai_transform(tool, model) -> np.ndarray:
    """(4, 4) project → scene transform as Bonsai placed the model (its false origin).

    Read off the first product Bonsai has an object for: the object's world matrix against the
    product's placement (float64, :func:`fv_bim.model.placement_matrix`). The rotation is
    snapped to exact when it is within 1e-6 of a rotation Bonsai would use (float32 rounding of
    a far placement's axes would otherwise move points by decimetres); with no object, the
    identity.
    """
    from fv_bim.model import placement_matrix

    for product in model.file.by_type("IfcProduct"):
        obj = tool.Ifc.get_object(product)
        if obj is None or getattr(product, "ObjectPlacement", None) is None:
            continue
        world = np.array(obj.matrix_world, np.float64)
        placed = placement_matrix(model, product)
        rotation = world[:3, :3] @ placed[:3, :3].T
        rotation = _snap_rotation(rotation)
        transform = np.eye(4)
        transform[:3, :3] = rotation
        transform[:3, 3] = world[:3, 3] - rotation @ placed[:3, 3]
        return transform
    return np.eye(4)


def _snap_rotation(rotation: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(rotation)
    rotation = u @ vt
    rounded = np.round(rotation)
    return np.where(np.abs(rotation - rounded) < 1e-6, rounded, rotation)


def origin_transform(origin: np.ndarray) -> np.ndarray:
    """(4, 4) project → scene: a translation by -origin (metres)."""
    transform = np.eye(4)
    transform[:3, 3] = -np.asarray(origin, np.float64)
    return transform


def collection(scene, name: str = COLLECTION, *, clear: bool = False):
    """The named collection under the scene's FrameVision collection (made when missing)."""
    top = bpy.data.collections.get(COLLECTION)
    if top is None:
        top = bpy.data.collections.new(COLLECTION)
    if top.name not in scene.collection.children:
        scene.collection.children.link(top)
    if name == COLLECTION:
        return top
    child = bpy.data.collections.get(name)
    if child is None:
        child = bpy.data.collections.new(name)
    if child.name not in top.children:
        top.children.link(child)
    if clear:
        for obj in list(child.objects):
            data = obj.data
            bpy.data.objects.remove(obj, do_unlink=True)
            if data is not None and data.users == 0:
                _remove_data(data)
    return child


def _remove_data(data) -> None:
    stores = (
        (bpy.types.Mesh, bpy.data.meshes),
        (bpy.types.Curve, bpy.data.curves),
        (bpy.types.Camera, bpy.data.cameras),
    )
    for kind, store in stores:
        if isinstance(data, kind):
            store.remove(data)
            return


def build_plan(scene, model, transform: np.ndarray) -> dict:
    """One mesh object per element with a body, from ``ifcopenshell.geom`` (world, metres).

    Named "IfcClass/Name" with the GlobalId in ``obj["ifc_global_id"]``; placed in the scene
    frame through ``transform``. Returns GlobalId → object.
    """
    import ifcopenshell.geom

    from fv_bim.dread import geom_settings

    target = collection(scene, PLAN, clear=True)
    iterator = ifcopenshell.geom.iterator(geom_settings(), model.file, 1)
    objects = {}
    if not iterator.initialize():
        return objects
    while True:
        shape = iterator.get()
        element = model.file.by_guid(shape.guid)
        if not element.is_a("IfcOpeningElement") and not element.is_a("IfcSpace"):
            verts = core.to_scene(
                transform, np.array(shape.geometry.verts, np.float64).reshape(-1, 3)
            )
            faces = np.array(shape.geometry.faces, np.int64).reshape(-1, 3)
            name = f"{element.is_a()}/{getattr(element, 'Name', None) or element.GlobalId}"
            mesh = bpy.data.meshes.new(name)
            mesh.from_pydata(verts.tolist(), [], faces.tolist())
            obj = bpy.data.objects.new(name, mesh)
            obj[GUID_KEY] = element.GlobalId
            obj["ifc_class"] = element.is_a()
            target.objects.link(obj)
            objects[element.GlobalId] = obj
        if not iterator.next():
            return objects


def bonsai_objects(tool, model) -> dict:
    """GlobalId → Bonsai's object for every product Bonsai shows."""
    found = {}
    for product in model.file.by_type("IfcProduct"):
        obj = tool.Ifc.get_object(product)
        if obj is not None:
            found[product.GlobalId] = obj
    return found


def element_of(obj, tool=None) -> str | None:
    """The GlobalId of the IFC element behind ``obj`` (Bonsai's entity, or ours), or None."""
    if obj is None:
        return None
    if tool is not None:
        entity = tool.Ifc.get_entity(obj)
        if entity is not None:
            return entity.GlobalId
    return obj.get(GUID_KEY)


def colour(objects: dict, states: dict, *, materials: bool) -> None:
    """Object colour per state (Workbench "Object" colour); with ``materials`` also a state
    material (our own objects only: Bonsai's materials are the IFC's styles)."""
    for global_id, obj in objects.items():
        state = states.get(global_id, "unchecked")
        obj.color = core.STATE_COLOURS[state]
        if materials and obj.type == "MESH":
            obj.data.materials.clear()
            obj.data.materials.append(_material(f"FV {state}", core.STATE_COLOURS[state]))


def _material(name: str, rgba) -> bpy.types.Material:
    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    material.diffuse_color = rgba
    return material


def show_run(scene, sess: core.Session, transform: np.ndarray, *, plane: bool = True) -> dict:
    """As-built outlines (wire), plane points and the registered camera for ``sess.run``.

    Returns {"outlines": [...], "planes": [...], "camera": obj}.
    """
    target = collection(scene, RESULTS, clear=True)
    run = sess.run
    shown = {"outlines": [], "planes": []}
    for check in run.elements:
        label = check.name or check.global_id
        loops = [core.to_scene(transform, loop) for loop in check.measured_loops]
        shown["outlines"].append(_wire(f"FV as-built {label}", loops, target))
        if plane and check.seed is not None:
            points = core.plane_points(sess.capture, sess.depth, sess.registration, check.seed)
            shown["planes"].append(
                point_object(
                    f"FV plane {label}",
                    core.to_scene(transform, points),
                    target,
                    colour=PLANE_COLOUR,
                )
            )
    shown["camera"] = camera_object(
        scene, sess.registration, sess.capture.intrinsics, transform, target
    )
    return shown


def _wire(name: str, loops, target, *, radius: float = 0.008):
    """A closed poly curve per loop, beveled so it also shows in renders."""
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = radius
    for loop in loops:
        spline = curve.splines.new("POLY")
        spline.points.add(len(loop) - 1)
        for point, (x, y, z) in zip(spline.points, loop.tolist(), strict=True):
            point.co = (x, y, z, 1.0)
        spline.use_cyclic_u = True
    obj = bpy.data.objects.new(name, curve)
    obj.color = OUTLINE_COLOUR
    curve.materials.append(_material("FV as-built", OUTLINE_COLOUR))
    target.objects.link(obj)
    return obj


def point_object(name: str, points: np.ndarray, target, *, colour, radius: float | None = None):
    """A mesh of vertices only at ``points`` (scene frame); with ``radius`` a small sphere is
    instanced at each vertex so the points show in renders."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(points, np.float64).reshape(-1, 3).tolist(), [], [])
    obj = bpy.data.objects.new(name, mesh)
    obj.color = colour
    target.objects.link(obj)
    if radius:
        import bmesh

        sphere = bpy.data.meshes.new(f"{name} marker")
        bm = bmesh.new()
        bmesh.ops.create_icosphere(bm, subdivisions=1, radius=radius)
        bm.to_mesh(sphere)
        bm.free()
        sphere.materials.append(_material(f"{name} marker", colour))
        marker = bpy.data.objects.new(f"{name} marker", sphere)
        marker.color = colour
        marker.parent = obj
        target.objects.link(marker)
        obj.instance_type = "VERTS"
    return obj


def camera_object(scene, registration, intrinsics, transform: np.ndarray, target):
    """A camera at the registered pose with the capture's field of view."""
    lens = core.camera_lens(intrinsics)
    data = bpy.data.cameras.new("FV camera")
    data.lens, data.sensor_width, data.sensor_fit = (
        lens["lens"],
        lens["sensor_width"],
        lens["sensor_fit"],
    )
    data.shift_x, data.shift_y = lens["shift_x"], lens["shift_y"]
    data.clip_start, data.clip_end = 0.05, 200.0
    obj = bpy.data.objects.new("FV camera", data)
    obj.matrix_world = Matrix((transform @ core.camera_pose(registration)).tolist())
    obj["resolution"] = list(lens["resolution"])
    target.objects.link(obj)
    return obj


def overview_camera(
    scene, objects, *, toward=None, aspect: float = 9 / 16, name: str = "FV overview"
):
    """A camera framing ``objects`` from above and to the side of ``toward`` (a scene-frame
    point, e.g. the registered camera: the side that was measured), else from the front left;
    ``aspect`` is the render's height / width."""
    corners = np.array(
        [list(obj.matrix_world @ Vector(c)) for obj in objects for c in obj.bound_box]
    )
    centre = (corners.min(axis=0) + corners.max(axis=0)) / 2
    size = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
    up = Vector((0.0, 0.0, 1.0))
    direction = Vector((-0.55, -1.0, 0.7))
    if toward is not None:
        facing = Vector((np.asarray(toward, np.float64) - centre).tolist()).normalized()
        if abs(facing.dot(up)) < 0.95:  # a frame seen from above keeps the default
            direction = facing + 0.6 * facing.cross(up) + 0.5 * up
    direction = direction.normalized()
    data = bpy.data.cameras.new(name)
    data.lens = 35.0
    half_view = math.tan(data.angle / 2) * min(1.0, aspect)
    distance = 0.45 * size / half_view + 0.3
    obj = bpy.data.objects.new(name, data)
    obj.location = Vector(centre.tolist()) + direction * distance
    obj.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    data.clip_start, data.clip_end = 0.05, 10 * distance
    collection(scene, RESULTS).objects.link(obj)
    return obj


def render(
    scene,
    camera,
    path,
    *,
    engine: str = "WORKBENCH",
    width: int = 480,
    height: int | None = None,
    inputs: tuple = (),
) -> Path:
    """Render ``scene`` from ``camera`` to a PNG at ``path`` (atomically); Workbench with object
    colours, or Cycles on the CPU with few samples."""
    from fv_vision.output import atomic_path

    size = camera.get("resolution")
    aspect = (size[1] / size[0]) if size else 9 / 16
    render_settings = scene.render
    render_settings.resolution_x = width
    render_settings.resolution_y = height or round(width * aspect)
    render_settings.resolution_percentage = 100
    image = render_settings.image_settings
    image.file_format, image.color_mode, image.color_depth, image.compression = (
        "PNG",
        "RGB",
        "8",
        100,
    )
    render_settings.use_file_extension = False
    render_settings.dither_intensity = 0.0  # flat colours compress tenfold without the noise
    if engine == "CYCLES":
        render_settings.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 16
    else:
        render_settings.engine = "BLENDER_WORKBENCH"
        shading = scene.display.shading
        shading.light = "STUDIO"
        shading.color_type = "OBJECT"
        shading.show_object_outline = True
        shading.show_cavity = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("FV world")
    scene.world.color = (0.85, 0.86, 0.88)
    scene.camera = camera
    with atomic_path(path, inputs=inputs) as tmp:
        render_settings.filepath = str(tmp)
        bpy.ops.render.render(write_still=True, scene=scene.name)
    return Path(path)


def save_blend(path, *, inputs: tuple = ()) -> Path:
    """Save the open file as ``path`` (atomically, as a copy; no .blend1 backup)."""
    from fv_vision.output import atomic_path

    with atomic_path(path, inputs=inputs) as tmp:
        tmp.unlink()  # Blender backs up a file it overwrites (.blend1); let it write a new one
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, check_existing=False)
    return Path(path)
