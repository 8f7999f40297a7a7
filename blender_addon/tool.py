"""The Blender side: the Plan and Scene tools of ``core`` (``bpy`` here), and render and .blend.

:class:`StandalonePlan` is the IFC file the add-on opens and shows itself; :class:`BonsaiPlan`
is Bonsai's live project and Bonsai's objects; :class:`BlenderScene` makes the add-on's objects
in a scene. Every point placed in Blender comes from the library in float64, project frame,
and is moved into the scene frame by a (4, 4) project → scene transform before it becomes
float32 (see ``core`` for the choice of origin). Objects made here live in the "FrameVision"
collection; showing a new result replaces the previous one.

What the add-on changes on objects that are not its own (Bonsai's) it can take back: an
object's own colour is kept in its ``fv_color`` property while the add-on colours it, an object
it hid carries ``fv_hidden``, and the views' shading it switched is kept on the Scene
(``FV_SceneProps.saved_shading``); :meth:`BlenderScene.restore` puts all of it back.
"""

from __future__ import annotations

import json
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
CAPTURE = "FV capture"
RESULTS = "FV as-built"
POINTS = "FV points"
#: core's layers → collection names.
LAYERS = {"plan": PLAN, "capture": CAPTURE, "as-built": RESULTS, "points": POINTS}
OUTLINE_COLOR = (0.0, 0.25, 1.0, 1.0)
PLANE_COLOR = (0.0, 0.75, 0.9, 1.0)
TARGET_COLOR = (0.55, 0.0, 0.75, 1.0)
DREAD_COLOR = (0.05, 0.05, 0.05, 1.0)
CLOUD_COLOR = (0.55, 0.62, 0.70, 1.0)
STAKE_COLOR = (0.85, 0.10, 0.65, 1.0)
OBSERVED_COLOR = (0.0, 0.80, 0.85, 1.0)
LABEL_COLOR = (0.08, 0.08, 0.08, 1.0)
#: Point kinds → (layer, colour, marker radius in metres or None). Plane points are many and
#: only shown in the viewport; the cloud, the stakes and the planned points get a small sphere
#: each, so they show in object mode and in renders.
POINT_STYLES = {
    "plane": ("as-built", PLANE_COLOR, None),
    "cloud": ("capture", CLOUD_COLOR, 0.004),
    "stake": ("capture", STAKE_COLOR, 0.015),
    "observed": ("capture", OBSERVED_COLOR, 0.01),
    "dread": ("points", DREAD_COLOR, 0.008),
    "target": ("points", TARGET_COLOR, 0.012),
}
#: Height of a stake's label (metres) and how far above the stake it stands.
LABEL_SIZE, LABEL_RISE = 0.04, 0.03
#: Custom properties the add-on leaves on objects that are not its own (see above).
OWN_COLOR_KEY, HIDDEN_KEY, MATERIAL_KEY = "fv_color", "fv_hidden", "fv_material"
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


@persistent
def forget_undone(*_args) -> None:
    """After an undo or redo: a session whose results the panel no longer lists (the check
    was undone) forgets them, so Write never puts on the IFC what the panel does not show."""
    for scene in bpy.data.scenes:
        found = _SESSIONS.get(scene.session_uid)
        if found is not None and found.run_token != scene.framevision.run_token:
            found.forget_run()


def plan(props, *, opening: bool = False):
    """The plan tool: Bonsai's project when Bonsai has one loaded and it is being opened
    (``opening``) or was opened, else the IFC file at ``props.model_path``."""
    bonsai = bonsai_tool()
    if bonsai is not None and (opening or props.bonsai):
        return BonsaiPlan(bonsai, props.id_data)
    path = bpy.path.abspath(props.model_path) if props.model_path else ""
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

    def edit(self, name: str, action):
        return action()  # the add-on's own file: Blender's undo step is the operator's


#: What the plan's path reads as for a Bonsai project never saved (nothing on disk to guard).
UNSAVED = "(unsaved Bonsai project)"


class BonsaiPlan:
    """The plan as Bonsai's live project: its own ifcopenshell file (not a copy) and its
    objects, placed at Bonsai's false origin. Each call asks Bonsai again (``Ifc.get()``,
    ``Ifc.get_path()``): Bonsai replaces its file on Save As, revert and reload. Edits run as
    Bonsai's IFC operations (``Ifc.Operator``); objects are ``Ifc.get_object(element)`` and
    ``Ifc.get_entity(obj)``; the false origin is Bonsai's georeference settings."""

    live = True

    def __init__(self, bonsai, scene):
        self.bonsai, self.scene = bonsai, scene

    def get_path(self) -> str:
        return self.bonsai.Ifc.get_path() or ""

    def get_label(self) -> str:
        return "Bonsai project"

    def get_model(self):
        from fv_bim.model import model_of_file

        return model_of_file(self.bonsai.Ifc.get(), self.get_path() or UNSAVED)

    def get_transform(self, model) -> np.ndarray:
        return bonsai_transform(self.scene, model.unit_scale)

    def show(self, model, transform: np.ndarray) -> dict:
        return bonsai_objects(self.bonsai, model)  # Bonsai shows its project itself

    def get_objects(self, model) -> dict:
        return bonsai_objects(self.bonsai, model)

    def get_element(self, obj) -> str | None:
        return element_of(obj, self.bonsai)

    def edit(self, name: str, action):
        return bonsai_edit(self.bonsai, name, action)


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

    def show_colors(self) -> None:
        props = self.scene.framevision
        if not props.saved_shading:  # a second check keeps the user's shading of the first
            props.saved_shading = json.dumps(shadings(self.scene))
        for shading in _shading_settings(self.scene).values():
            shading.color_type = "OBJECT"

    def isolate(self, objects) -> None:
        hide = {obj.name for obj in objects}
        shown = bpy.context.view_layer.objects  # hiding is the view layer's (H, Alt+H)
        for obj in shown:
            if obj.get(HIDDEN_KEY) and obj.name not in hide:
                obj.hide_set(False)
                del obj[HIDDEN_KEY]
        for obj in objects:
            if obj.name in shown and not obj.hide_get():
                obj.hide_set(True)
                obj[HIDDEN_KEY] = True

    def has_surface(self, obj) -> bool:
        return obj is not None and obj.type == "MESH"

    def restore(self) -> None:
        color_objects({}, {}, materials=False)
        self.isolate([])
        props = self.scene.framevision
        if props.saved_shading:
            settings = _shading_settings(self.scene)
            for key, color_type in json.loads(props.saved_shading).items():
                if key in settings:
                    settings[key].color_type = color_type
            props.saved_shading = ""
        for layer in ("capture", "as-built", "points"):
            self.clear(layer)

    def clear(self, layer: str) -> None:
        collection(self.scene, LAYERS[layer], clear=True)

    def show_outline(self, name: str, loops, *, state: str | None = None):
        color = OUTLINE_COLOR if state is None else core.STATE_COLORS[state]
        return _wire(name, loops, collection(self.scene, RESULTS), color=color)

    def show_points(self, name: str, points: np.ndarray, *, kind: str):
        layer, color, radius = POINT_STYLES[kind]
        target = collection(self.scene, LAYERS[layer])
        if layer == "points":
            _remove_named(target, name)
        return point_object(name, points, target, color=color, radius=radius)

    def show_labels(self, name: str, points: np.ndarray, texts):
        target = collection(self.scene, CAPTURE)
        return [
            _label(f"{name} {text}", text, point, target)
            for point, text in zip(np.asarray(points).reshape(-1, 3), texts, strict=True)
        ]

    def show_camera(self, matrix: np.ndarray, lens: dict):
        return camera_object(matrix, lens, collection(self.scene, RESULTS))


def _shading_settings(scene) -> dict:
    """Every shading whose colour type decides what the user sees of ``scene``: each 3D view
    ("screen/area/space") and the scene's own (Workbench renders); by a stable key."""
    found = {"scene": scene.display.shading}
    for screen in bpy.data.screens:
        for a, area in enumerate(screen.areas):
            for s, space in enumerate(area.spaces):
                if space.type == "VIEW_3D":
                    found[f"{screen.name}/{a}/{s}"] = space.shading
    return found


def shadings(scene) -> dict:
    """Each 3D view's colour type (and the scene's, "scene"), by :func:`_shading_settings`'s
    keys: what Check switches and Clear gives back."""
    return {key: shading.color_type for key, shading in _shading_settings(scene).items()}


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


def bonsai_transform(scene, unit_scale: float) -> np.ndarray:
    """(4, 4) float64 project → scene transform as Bonsai placed the model: its false origin,
    exactly as Bonsai keeps it in ``scene.BIMGeoreferenceProperties`` (the offset as text, in
    project units, and the scene's x axis as abscissa and ordinate; ``unit_scale`` is metres
    per project unit). The identity when Bonsai set no false origin."""
    georeference = scene.BIMGeoreferenceProperties
    if not georeference.has_blender_offset:
        return np.eye(4)
    offset = [
        float(georeference.blender_offset_x),
        float(georeference.blender_offset_y),
        float(georeference.blender_offset_z),
    ]
    x_axis = (
        float(georeference.blender_x_axis_abscissa),
        float(georeference.blender_x_axis_ordinate),
    )
    return core.origin_transform(np.array(offset) * unit_scale, x_axis)


def bonsai_edit(tool, name: str, action):
    """Run ``action()`` as one of Bonsai's IFC operations (a ``tool.Ifc.Operator`` named
    ``name``): inside Bonsai's transaction, so Bonsai's undo takes it back, the project is
    marked as changed and Bonsai's panels reload their data. Returns ``action()``'s result."""

    class Edit(tool.Ifc.Operator):
        bl_idname = name

        def _execute(self, context):
            self.result = action()

    edit = Edit()
    edit.execute(bpy.context)
    return edit.result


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
    material (our own objects only: Bonsai's materials are the IFC's styles). The first time
    an object is coloured its own colour is kept (``fv_color``); an object coloured before and
    not in ``objects`` gets it back, and loses the state material it got."""
    chosen = {obj.name for obj in objects.values()}
    for obj in bpy.data.objects:
        if OWN_COLOR_KEY in obj and obj.name not in chosen:
            obj.color = obj[OWN_COLOR_KEY]
            del obj[OWN_COLOR_KEY]
            if obj.get(MATERIAL_KEY):
                obj.data.materials.clear()
                del obj[MATERIAL_KEY]
    for global_id, obj in objects.items():
        state = states.get(global_id, "unchecked")
        if OWN_COLOR_KEY not in obj:
            obj[OWN_COLOR_KEY] = list(obj.color)
        obj.color = core.STATE_COLORS[state]
        if materials and obj.type == "MESH":
            obj.data.materials.clear()
            obj.data.materials.append(_material(f"FV {state}", core.STATE_COLORS[state]))
            obj[MATERIAL_KEY] = True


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


def _wire(name: str, loops, target, *, color, radius: float = 0.008):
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
    obj.color = color
    curve.materials.append(_material(_color_name(color), color))
    target.objects.link(obj)
    return obj


def _label(name: str, text: str, point, target):
    """A text standing upright above ``point`` (scene frame), facing the front (-y)."""
    curve = bpy.data.curves.new(name, "FONT")
    curve.body, curve.size, curve.align_x = text, LABEL_SIZE, "CENTER"
    curve.materials.append(_material("FV label", LABEL_COLOR))
    obj = bpy.data.objects.new(name, curve)
    obj.location = Vector(np.asarray(point, np.float64).tolist()) + Vector((0, 0, LABEL_RISE))
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    obj.color = LABEL_COLOR
    target.objects.link(obj)
    return obj


def _color_name(color) -> str:
    """The material name of an outline colour: "FV as-built", or the state's ("FV near")."""
    states = {rgba: state for state, rgba in core.STATE_COLORS.items()}
    return f"FV {states[tuple(color)]}" if tuple(color) in states else "FV as-built"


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
    color_type: str = "OBJECT",
    inputs: tuple = (),
) -> Path:
    """Render ``scene`` from ``camera`` to a PNG at ``path`` (atomically); Workbench with object
    colours (or another of the 3D view's colour types, such as the "MATERIAL" of Bonsai's
    views), or Cycles on the CPU with few samples."""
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
        shading.color_type = color_type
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
