"""The Blender side: the Plan and Scene tools of ``core`` (``bpy`` here), and render and .blend.

:class:`StandalonePlan` is the IFC file the add-on opens and shows itself; :class:`BonsaiPlan`
is Bonsai's live project and Bonsai's objects; :class:`BlenderScene` makes the add-on's objects
in a scene. Every point placed in Blender comes from the library in float64, project frame,
and is moved into the scene frame by a (4, 4) project → scene transform before it becomes
float32 (see ``core`` for the choice of origin). Objects made here live in the "FrameVision"
collection; showing a new result replaces the previous one.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import bpy
import numpy as np
from bpy.app.handlers import persistent
from mathutils import Matrix, Vector

from . import core

COLLECTION = "FrameVision"
PLAN = "FV plan"
RESULTS = "FV as-built"
POINTS = "FV points"
#: core's layers → collection names.
LAYERS = {"plan": PLAN, "as-built": RESULTS, "points": POINTS}
OUTLINE_COLOR = (0.0, 0.25, 1.0, 1.0)
PLANE_COLOR = (0.0, 0.75, 0.9, 1.0)
TARGET_COLOR = (0.55, 0.0, 0.75, 1.0)
DREAD_COLOR = (0.05, 0.05, 0.05, 1.0)
#: Point kinds → (layer, colour, marker radius in metres or None). Plane points are many and
#: only shown in the viewport; planned points get a small sphere each so they show in renders.
POINT_STYLES = {
    "plane": ("as-built", PLANE_COLOR, None),
    "dread": ("points", DREAD_COLOR, 0.008),
    "target": ("points", TARGET_COLOR, 0.012),
}
GUID_KEY = "ifc_global_id"

#: Clip range of the cameras, metres: nearer than a depth camera measures (D4xx: from about
#: 0.1 m), and farther than a site it sees.
CLIP_START, CLIP_END = 0.05, 200.0
#: The overview camera, looking at the models' bounding box. Default direction (x, y, z) from
#: the box's centre: front left (-y is Blender's front) and above, about 35° up.
OVERVIEW_DIRECTION = (-0.55, -1.0, 0.7)
#: Toward the measured side the camera also steps to its right by this much and up by this
#: much (per unit of the facing direction): the frame seen at an angle, not flat on.
OVERVIEW_SIDE, OVERVIEW_RISE = 0.6, 0.5
#: A facing direction this close to vertical (|cos| of its angle to up) keeps the default: a
#: frame measured from above has no side to stand on.
OVERVIEW_STEEP = 0.95
#: A normal lens on Blender's 36 mm sensor: little perspective distortion at this distance.
OVERVIEW_LENS = 35.0
#: The box's diagonal times this spans the narrower half-view (0.5 would touch the edges), plus
#: a stand-off in metres so a small model is not seen from inside its clip start.
OVERVIEW_FILL, OVERVIEW_STANDOFF = 0.45, 0.3
#: Clip end as a multiple of the camera's distance: the whole model and what is behind it.
OVERVIEW_CLIP_FACTOR = 10.0

#: The check session of each scene while Blender runs, by ``Scene.session_uid`` (stable when
#: the scene is renamed). A runtime dict, not the Scene's properties: a session holds the
#: ifcopenshell file and the capture, which no Blender property can store (``core``, "Where
#: the session lives"). Emptied when a file is loaded and when the add-on is unregistered.
_SESSIONS: dict[int, core.Session] = {}


def session(scene) -> core.Session:
    """The scene's check session (kept while Blender runs; not saved in the .blend)."""
    return _SESSIONS.setdefault(scene.session_uid, core.Session())


def forget_sessions() -> None:
    _SESSIONS.clear()


@persistent
def forget_on_load(_filepath) -> None:
    # A session holds the model and capture of the file that was open; a loaded .blend keeps
    # its cached results in the Scene properties but must open its model again.
    forget_sessions()


def plan(props, *, opening: bool = False):
    """The plan tool: Bonsai's project when Bonsai has one loaded and it is being opened
    (``opening``) or was opened, else the IFC file at ``props.model_path``."""
    path = bpy.path.abspath(props.model_path) if props.model_path else ""
    bonsai = bonsai_tool()
    if bonsai is not None and (opening or props.bonsai):
        return BonsaiPlan(bonsai, path)
    return StandalonePlan(props.id_data, path)


class StandalonePlan:
    """The plan as an IFC file the add-on opens itself, shown by objects it builds
    (:func:`build_plan`) in the "FV plan" collection."""

    live = False

    def __init__(self, scene, path: str):
        self.scene, self.path = scene, path

    def get_path(self) -> str:
        return self.path

    def get_label(self) -> str:
        return Path(self.path).name

    def get_model(self):
        from fv_bim.model import open_model

        return open_model(self.path)

    def get_transform(self, model) -> np.ndarray:
        return core.origin_transform(core.scene_origin(model))

    def show(self, model, transform: np.ndarray) -> dict:
        return build_plan(self.scene, model, transform)

    def get_objects(self, model) -> dict:
        return plan_objects()

    def get_element(self, obj) -> str | None:
        return element_of(obj, bonsai_tool())


class BonsaiPlan:
    """The plan as Bonsai's live project: its own ifcopenshell file (not a copy) and its
    objects, placed at Bonsai's false origin. The add-on calls three things of Bonsai's:
    ``Ifc.get()``, ``Ifc.get_object(element)`` and ``Ifc.get_entity(obj)``."""

    live = True

    def __init__(self, bonsai, path: str):
        self.bonsai, self.path = bonsai, path or "bonsai-project.ifc"

    def get_path(self) -> str:
        return self.path

    def get_label(self) -> str:
        return "Bonsai project"

    def get_model(self):
        from fv_bim.model import model_of_file

        return model_of_file(self.bonsai.Ifc.get(), self.path)

    def get_transform(self, model) -> np.ndarray:
        return bonsai_transform(self.bonsai, model)

    def show(self, model, transform: np.ndarray) -> dict:
        return bonsai_objects(self.bonsai, model)  # Bonsai shows its project itself

    def get_objects(self, model) -> dict:
        return bonsai_objects(self.bonsai, model)

    def get_element(self, obj) -> str | None:
        return element_of(obj, self.bonsai)


class BlenderScene:
    """core's Scene tool on a Blender scene: the transform in ``scene.framevision``, objects
    in the FrameVision collections."""

    def __init__(self, scene):
        self.scene = scene

    def get_transform(self) -> np.ndarray:
        return self.scene.framevision.transform()

    def set_transform(self, transform: np.ndarray) -> None:
        self.scene.framevision.set_transform(transform)

    def color_objects(self, objects: dict, states: dict, *, materials: bool) -> None:
        color_objects(objects, states, materials=materials)

    def clear(self, layer: str) -> None:
        collection(self.scene, LAYERS[layer], clear=True)

    def show_outline(self, name: str, loops):
        return _wire(name, loops, collection(self.scene, RESULTS))

    def show_points(self, name: str, points: np.ndarray, *, kind: str):
        layer, color, radius = POINT_STYLES[kind]
        target = collection(self.scene, LAYERS[layer])
        if layer == "points":
            _remove_named(target, name)
        return point_object(name, points, target, color=color, radius=radius)

    def show_camera(self, matrix: np.ndarray, lens: dict):
        return camera_object(matrix, lens, collection(self.scene, RESULTS))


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


def plan_objects() -> dict:
    """GlobalId → the plan objects the add-on built."""
    plan = bpy.data.collections.get(PLAN)
    return {obj[GUID_KEY]: obj for obj in (plan.objects if plan else ()) if GUID_KEY in obj}


def element_of(obj, tool=None) -> str | None:
    """The GlobalId of the IFC element behind ``obj`` (Bonsai's entity, or ours), or None."""
    if obj is None:
        return None
    if tool is not None:
        entity = tool.Ifc.get_entity(obj)
        if entity is not None:
            return entity.GlobalId
    return obj.get(GUID_KEY)


def color_objects(objects: dict, states: dict, *, materials: bool) -> None:
    """Object colour per state (Workbench "Object" colour); with ``materials`` also a state
    material (our own objects only: Bonsai's materials are the IFC's styles)."""
    for global_id, obj in objects.items():
        state = states.get(global_id, "unchecked")
        obj.color = core.STATE_COLORS[state]
        if materials and obj.type == "MESH":
            obj.data.materials.clear()
            obj.data.materials.append(_material(f"FV {state}", core.STATE_COLORS[state]))


def _remove_named(target, name: str) -> None:
    """Remove the point object ``name`` from ``target``, with its marker and numbered copies."""
    for obj in list(target.objects):
        if (
            obj.name == name
            or obj.name.startswith(f"{name} marker")
            or obj.name.startswith(f"{name}.")
        ):
            bpy.data.objects.remove(obj, do_unlink=True)


def _material(name: str, rgba) -> bpy.types.Material:
    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    material.diffuse_color = rgba
    return material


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
    obj.color = OUTLINE_COLOR
    curve.materials.append(_material("FV as-built", OUTLINE_COLOR))
    target.objects.link(obj)
    return obj


def point_object(name: str, points: np.ndarray, target, *, color, radius: float | None = None):
    """A mesh of vertices only at ``points`` (scene frame); with ``radius`` a small sphere is
    instanced at each vertex so the points show in renders."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(points, np.float64).reshape(-1, 3).tolist(), [], [])
    obj = bpy.data.objects.new(name, mesh)
    obj.color = color
    target.objects.link(obj)
    if radius:
        import bmesh

        sphere = bpy.data.meshes.new(f"{name} marker")
        bm = bmesh.new()
        bmesh.ops.create_icosphere(bm, subdivisions=1, radius=radius)
        bm.to_mesh(sphere)
        bm.free()
        sphere.materials.append(_material(f"{name} marker", color))
        marker = bpy.data.objects.new(f"{name} marker", sphere)
        marker.color = color
        marker.parent = obj
        target.objects.link(marker)
        obj.instance_type = "VERTS"
    return obj


def camera_object(matrix: np.ndarray, lens: dict, target):
    """A camera at the (4, 4) scene-frame world ``matrix`` with ``core.camera_lens``'s
    ``lens`` settings; its image size is kept as ``obj["resolution"]`` for renders."""
    data = bpy.data.cameras.new("FV camera")
    data.lens, data.sensor_width, data.sensor_fit = (
        lens["lens"],
        lens["sensor_width"],
        lens["sensor_fit"],
    )
    data.shift_x, data.shift_y = lens["shift_x"], lens["shift_y"]
    data.clip_start, data.clip_end = CLIP_START, CLIP_END
    obj = bpy.data.objects.new("FV camera", data)
    obj.matrix_world = Matrix(np.asarray(matrix, np.float64).tolist())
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
    direction = Vector(OVERVIEW_DIRECTION)
    if toward is not None:
        facing = Vector((np.asarray(toward, np.float64) - centre).tolist()).normalized()
        if abs(facing.dot(up)) < OVERVIEW_STEEP:
            direction = facing + OVERVIEW_SIDE * facing.cross(up) + OVERVIEW_RISE * up
    direction = direction.normalized()
    data = bpy.data.cameras.new(name)
    data.lens = OVERVIEW_LENS
    half_view = math.tan(data.angle / 2) * min(1.0, aspect)
    distance = OVERVIEW_FILL * size / half_view + OVERVIEW_STANDOFF
    obj = bpy.data.objects.new(name, data)
    obj.location = Vector(centre.tolist()) + direction * distance
    obj.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    data.clip_start, data.clip_end = CLIP_START, OVERVIEW_CLIP_FACTOR * distance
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
