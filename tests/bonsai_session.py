"""Sessions of real Bonsai 0.8.1 (bpy 4.2.0) with the FrameVision add-on, one per process.

``tests/test_bonsai_real.py`` runs them with the Bonsai venv's python (``tests/bonsai_env.py``)::

    VENV/bin/python tests/bonsai_session.py SCENARIO OUT.json [--renders DIR] [--width PX] [--docs]

Each scenario works as a Bonsai user does: Bonsai opens the project (``bim.load_project``), the
add-on is enabled from an extension repository (so it imports as an installed extension does,
``bl_ext.<repository>.framevision``), the panel's operators and Bonsai's own ones are called,
and what was measured goes to ``OUT.json`` for the test to judge (a scenario that fails writes
its traceback there instead). The scenarios:

- ``project``: the rectangle frame (its centre stud 27 mm off) as Bonsai's project: Open Model,
  Load Capture, Register, Check, Bonsai's pset panel data, Write, Blender's undo, a refused
  save over the project, Bonsai's Save As and save, a plan changed under the results, isolate
  and Clear; renders of Bonsai's view before and after Check into ``--renders`` (with
  ``--docs`` also from the registered camera: the pictures of ``docs/blender.md``).
- ``far``: first the square sample checked without a Bonsai project (the add-on's own path on
  bpy 4.2); then ``IOSfiles_large_offset.ifc``, 1,000 km out with a false origin Bonsai turns
  by 5.26°: every element's planned surfaces against Bonsai's meshes.

The process ends with ``os._exit`` after flushing: bpy 4.2 can crash at interpreter exit.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_models"
CAPTURES = SAMPLES / "captures"
FAR_MODEL = REPO.parent / "shared" / "data" / "ifc" / "IOSfiles_large_offset.ifc"
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"
#: The extension repository the add-on is enabled from.
REPOSITORY = "fvtest"
PSET = "FV_AsBuiltDeviation"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", choices=sorted(SCENARIOS))
    parser.add_argument("out", type=Path, help="the JSON file the results go to")
    parser.add_argument("--renders", type=Path, help="folder for the PNGs of Bonsai's view")
    parser.add_argument("--width", type=int, default=320, help="render width in pixels")
    parser.add_argument(
        "--docs", action="store_true", help="also render from the registered camera (docs/)"
    )
    args = parser.parse_args(argv)
    home = Path(tempfile.mkdtemp(prefix="fv-bonsai-"))
    try:
        started = time.perf_counter()
        addon = start(home)
        SECONDS["start"] = time.perf_counter() - started
        results = SCENARIOS[args.scenario](addon, home, args) | {"seconds": SECONDS}
    except BaseException:
        results = {"error": traceback.format_exc()}
    args.out.write_text(json.dumps(results, indent=1, default=_plain))
    shutil.rmtree(home, ignore_errors=True)
    return 0 if "error" not in results else 1


def start(home: Path):
    """Blender with Bonsai and the add-on enabled, as a user has them; the add-on's package."""
    os.environ["BLENDER_USER_RESOURCES"] = str(home / "res")  # before bpy is imported
    os.environ["XDG_CACHE_HOME"] = str(home / "cache")
    import bpy

    addon_utils = importlib.import_module("addon_utils")  # on the path once bpy is imported
    addons = home / "res" / "scripts" / "addons"
    addons.mkdir(parents=True)
    (addons / "bonsai").symlink_to(Path(sys.prefix) / "bonsai-src" / "bonsai")
    extensions = home / "extensions"
    extensions.mkdir()
    (extensions / "framevision").symlink_to(REPO / "blender_addon")
    bpy.utils.refresh_script_paths()
    addon_utils.enable("bonsai", default_set=True, handle_error=_raise)
    bpy.context.preferences.extensions.repos.new(
        name=REPOSITORY, module=REPOSITORY, custom_directory=str(extensions), source="USER"
    )
    name = f"bl_ext.{REPOSITORY}.framevision"
    addon_utils.enable(name, default_set=True, handle_error=_raise)
    return importlib.import_module(name)


def _raise(error: BaseException) -> None:
    raise error


#: Wall-clock seconds of the steps a scenario times (:func:`timed`).
SECONDS: dict[str, float] = {}


def timed(name: str, operator, *args, **kwargs):
    """Call ``operator`` and keep its wall-clock time under ``name``."""
    started = time.perf_counter()
    result = operator(*args, **kwargs)
    SECONDS[name] = time.perf_counter() - started
    return result


# --- the scenarios ------------------------------------------------------------------------


def project(addon, home: Path, args) -> dict:
    """The whole panel flow on Bonsai's project, with Bonsai's undo, save and panels."""
    import bonsai.tool as bonsai
    import bpy
    from bonsai.bim.ifc import IfcStore
    from bonsai.bim.module.pset.data import ObjectPsetsData

    tool = addon.tool
    work = home / "work"
    work.mkdir()
    shutil.copy(SAMPLES / "rectangle_extrusion.ifc", work / "rectangle.ifc")
    timed("bim.load_project", bpy.ops.bim.load_project, filepath=str(work / "rectangle.ifc"))
    loaded = bonsai.Ifc.get()
    scene = bpy.context.scene
    props = scene.framevision
    found = {"loaded": {"path": bonsai.Ifc.get_path(), "shading": tool.shadings(scene)}}
    original_colors = {obj.name: list(obj.color) for obj in bpy.data.objects}

    timed("fv.open_model", bpy.ops.fv.open_model)
    session = tool.session(scene)
    found["opened"] = {
        "live_file": session.model.file is loaded,
        "label": props.model_label,
        "bonsai": props.bonsai,
    }
    props.capture_path = str(CAPTURES / "rectangle_stud_25mm.npz")
    props.obs_path = str(CAPTURES / "rectangle_stud_25mm.obs.csv")
    timed("fv.load_capture", bpy.ops.fv.load_capture)
    timed("fv.register", bpy.ops.fv.register)
    found["registered"] = _registration(tool, session)
    renders = args.renders or work
    renders.mkdir(parents=True, exist_ok=True)
    objects = tool.bonsai_objects(bonsai, session.model)
    frame = [objects[g] for g in tool.core.with_parts(session.model, [RECTANGLE])]
    lens = tool.core.to_scene(props.transform(), session.registration.to_project(np.zeros(3)))
    overview = (frame, lens)  # the frame from above the side the capture saw
    found["before"] = _render(tool, scene, overview, renders / "blender_bonsai_before.png", args)
    bpy.ops.ed.undo_push(message="project loaded and registered")

    props.element_guid = RECTANGLE
    # True: an undo step, as a click in the panel makes.
    timed("fv.check", bpy.ops.fv.check, "EXEC_DEFAULT", True)
    found["checked"] = _checked(tool, bonsai, session, scene, original_colors)
    found["check"] = _render(tool, scene, overview, renders / "blender_bonsai_check.png", args)
    if args.docs:  # each Workbench render costs seconds on a CPU: the tests look at two
        _render(tool, scene, None, renders / "blender_bonsai_registered.png", args)

    bpy.context.view_layer.objects.active = bonsai.Ifc.get_object(
        bonsai.Ifc.get().by_guid(RECTANGLE)
    )
    ObjectPsetsData.load()  # what Bonsai's Object Properties panel shows for the frame
    panel_before = [p["Name"] for p in ObjectPsetsData.data["psets"]]
    dirty_before = scene.BIMProperties.is_dirty
    history_before = len(IfcStore.history)
    timed("fv.write_deviation", bpy.ops.fv.write_deviation, "EXEC_DEFAULT", True)
    if not ObjectPsetsData.is_loaded:  # as the panel's draw() does
        ObjectPsetsData.load()
    found["written"] = {
        "dirty_before": dirty_before,
        "dirty": scene.BIMProperties.is_dirty,
        "history": [history_before, len(IfcStore.history)],
        "on_live_file": _psets(bonsai.Ifc.get(), session.run),
        "expected": _expected(session.run),
        "panel_before": panel_before,
        "panel": {
            p["Name"]: {q["Name"]: q["NominalValue"] for q in p["Properties"]}
            for p in ObjectPsetsData.data["psets"]
        },
    }

    timed("ed.undo", bpy.ops.ed.undo)
    scene = bpy.context.scene  # Blender's undo loads the scene again: earlier references die
    props = scene.framevision
    found["undone"] = {
        "on_live_file": _psets(bonsai.Ifc.get(), session.run),
        "dirty": scene.BIMProperties.is_dirty,
        "history": len(IfcStore.history),
        "results_listed": len(props.results),
    }

    props.model_path = str(SAMPLES / "rectangle_extrusion.ifc")  # an input left from before
    project_path = Path(bonsai.Ifc.get_path())
    before = (project_path.stat().st_mtime_ns, project_path.read_bytes())
    found["refused"] = {
        "project": _refusal(bpy.ops.fv.save_ifc, filepath=str(project_path)),
        "input": _refusal(bpy.ops.fv.save_ifc, filepath=props.model_path),
        "unchanged": before == (project_path.stat().st_mtime_ns, project_path.read_bytes()),
    }

    saved = work / "saved as.ifc"
    timed("bim.save_project (as)", bpy.ops.bim.save_project, filepath=str(saved))
    reloaded = bonsai.Ifc.get()
    bpy.ops.fv.write_deviation("EXEC_DEFAULT", True)
    on_reloaded = _psets(reloaded, session.run)
    bpy.ops.bim.save_project(filepath=str(saved))
    from fv_bim.model import open_model

    found["saved_as"] = {
        "new_file": reloaded is not loaded,
        "path": bonsai.Ifc.get_path(),
        "saved": str(saved),
        "on_live_file": on_reloaded,
        "on_disk": _psets(open_model(saved).file, session.run),
        "old_project_untouched": PSET not in project_path.read_text(),
    }

    stud = next(m for m in bonsai.Ifc.get().by_type("IfcMember") if m.Name == "stud 2")
    point = stud.ObjectPlacement.RelativePlacement.Location
    x, y, z = point.Coordinates
    point.Coordinates = (x + 0.01, y, z)  # Bonsai's project changes under the results
    history_before = len(IfcStore.history)
    found["changed"] = {
        "write": _refusal(bpy.ops.fv.write_deviation),
        "dirty": scene.BIMProperties.is_dirty,  # Bonsai's Save just ran: nothing to save
        "history": [history_before, len(IfcStore.history)],
    }
    point.Coordinates = (x, y, z)

    props.isolate_checked = True
    timed("fv.check (again)", bpy.ops.fv.check, "EXEC_DEFAULT", True)
    hidden = [obj.name for obj in scene.objects if obj.hide_get()]
    timed("fv.clear", bpy.ops.fv.clear, "EXEC_DEFAULT", True)
    found["cleared"] = {
        "hidden_by_isolate": hidden,
        "hidden_after": [obj.name for obj in scene.objects if obj.hide_get()],
        "shading": tool.shadings(scene),
        "changed_colors": [
            name
            for name, color in original_colors.items()
            if name in bpy.data.objects and list(bpy.data.objects[name].color) != color
        ],
        "framevision_objects": [
            obj.name for obj in bpy.data.collections[tool.COLLECTION].all_objects
        ],
    }
    return found


def far(addon, home: Path, args) -> dict:
    """Every element of the far model: the library's planned surfaces against Bonsai's meshes,
    through the add-on's transform."""
    import bonsai.tool as bonsai
    import bpy
    import ifcopenshell.geom

    from fv_bim.dread import body_representation, geom_settings, trace_element
    from fv_vision.errors import ElementError

    core = addon.core
    found = {"standalone": _standalone(addon)}
    work = home / "work"
    work.mkdir()
    shutil.copy(FAR_MODEL, work / "far.ifc")
    timed("bim.load_project", bpy.ops.bim.load_project, filepath=str(work / "far.ifc"))
    scene = bpy.context.scene
    timed("fv.open_model", bpy.ops.fv.open_model)
    props = scene.framevision
    model = addon.tool.session(scene).model
    transform = props.transform()
    georeference = scene.BIMGeoreferenceProperties
    found |= {
        "georeference": {
            name: getattr(georeference, name)
            for name in (
                "has_blender_offset",
                "blender_offset_x",
                "blender_offset_y",
                "blender_offset_z",
                "blender_x_axis_abscissa",
                "blender_x_axis_ordinate",
            )
        },
        "unit_scale": model.unit_scale,
        "transform": transform,
        "described": core.describe_origin(transform),
        "deflection": [
            scene.BIMProjectProperties.deflection_tolerance,
            scene.BIMProjectProperties.angular_tolerance,
        ],
        "elements": [],
        "without_body": [],
    }
    to_project = np.linalg.inv(transform)
    for product in model.file.by_type("IfcProduct"):
        obj = bonsai.Ifc.get_object(product)
        if obj is None or obj.type != "MESH" or not len(obj.data.vertices):
            continue
        if body_representation(product) is None:  # drawn, not built: an annotation's lines
            found["without_body"].append(f"{product.is_a()} {product.GlobalId}")
            continue
        verts, triangles = _mesh(obj)
        shape = ifcopenshell.geom.create_shape(geom_settings(), product)
        planned = np.array(shape.geometry.verts, np.float64).reshape(-1, 3)
        planned_triangles = planned[np.array(shape.geometry.faces).reshape(-1, 3)]
        row = {
            "class": product.is_a(),
            "name": product.Name,
            "global_id": product.GlobalId,
            "bonsai_vertices": len(verts),
            # Bonsai's vertices (its display mesh, float32) on the library's planned surfaces
            # (ifcopenshell.geom in float64, project frame), through the add-on's transform.
            "bonsai_on_plan": float(
                _distances(core.to_scene(to_project, verts), planned_triangles).max()
            ),
        }
        try:
            traced = trace_element(model, product)
        except ElementError as error:
            row["trace"] = str(error)
        else:
            scene_points = core.to_scene(transform, traced.points)
            row |= {
                "source": traced.source,
                "points": len(traced.points),
                # The library's planned points on Bonsai's mesh, in the scene frame.
                "plan_on_bonsai": float(_distances(scene_points, verts[triangles]).max()),
                # ... and to Bonsai's nearest vertex (what the issue measured: 87 mm, 5.9 mm).
                "nearest_vertex": float(
                    np.linalg.norm(scene_points[:, None] - verts[None], axis=2).min(axis=1).max()
                ),
            }
        found["elements"].append(row)
    return found


def _standalone(addon) -> dict:
    """The square sample checked with Bonsai enabled but no project loaded, on bpy 4.2: the
    add-on opens the IFC and builds its objects itself (taken away again after)."""
    import bpy

    scene = bpy.context.scene
    props = scene.framevision
    props.model_path = str(SAMPLES / "square_extrusion.ifc")
    props.capture_path = str(CAPTURES / "square_ok.npz")
    props.obs_path = str(CAPTURES / "square_ok.obs.csv")
    props.element_guid = "2wm$rOUkDVYxf97ugwTJKF"
    for step in ("open_model", "load_capture", "register", "check"):
        getattr(bpy.ops.fv, step)()
    found = {
        "plan": sorted(addon.tool.plan_objects()),
        "bonsai": props.bonsai,
        "results": {r.global_id: [r.hausdorff, r.verdict, r.state] for r in props.results},
    }
    bpy.ops.fv.clear()
    addon.tool.collection(scene, addon.tool.PLAN, clear=True)
    return found


SCENARIOS = {"project": project, "far": far}


# --- what a scenario measures -------------------------------------------------------------


def _registration(tool, session) -> dict:
    import bpy

    names, surveyed, observed = tool.core.stake_points(session)
    transform = bpy.context.scene.framevision.transform()
    shown = {
        kind: _vertices(bpy.data.objects[f"FV stakes {kind}"]) for kind in ("surveyed", "observed")
    }
    cloud = bpy.data.objects["FV capture cloud"]
    return {
        "names": names,
        "residuals": [session.registration.residuals[n] for n in names],
        "shown_distances": np.linalg.norm(shown["surveyed"] - shown["observed"], axis=1),
        "surveyed_error": np.abs(shown["surveyed"] - tool.core.to_scene(transform, surveyed)).max(),
        "labels": [
            obj.data.body
            for obj in bpy.data.collections[tool.CAPTURE].objects
            if obj.type == "FONT"
        ],
        "cloud_points": len(cloud.data.vertices),
        "cloud_error": np.abs(
            _vertices(cloud)
            - tool.core.to_scene(
                transform,
                tool.core.cloud_points(session.capture, session.depth, session.registration),
            )
        ).max(),
    }


def _checked(tool, bonsai, session, scene, original_colors: dict) -> dict:
    """Which Bonsai objects the check coloured, and how the views show them."""
    import bpy

    states = tool.core.element_states(session.model, session.run)
    objects = tool.bonsai_objects(bonsai, session.model)
    colored, untouched = {}, []
    for global_id, obj in objects.items():
        if states[global_id] != "unchecked":
            colored[obj.name] = {
                "state": states[global_id],
                "color": list(obj.color),
                "type": obj.type,
                "expected": list(tool.core.STATE_COLORS[states[global_id]]),
            }
        elif list(obj.color) == original_colors[obj.name]:
            untouched.append(obj.name)
    marker = bpy.data.objects.get(f"FV planned {session.run.elements[0].name}")
    return {
        "colored": colored,
        "unchecked": sum(1 for g in objects if states[g] == "unchecked"),
        "untouched": untouched,
        "shading": tool.shadings(scene),
        "marker": None if marker is None else {"type": marker.type, "color": list(marker.color)},
        "frame_state": states[RECTANGLE],
        "frame_object": bonsai.Ifc.get_object(bonsai.Ifc.get().by_guid(RECTANGLE)).type,
    }


def _psets(ifc_file, run) -> dict:
    """GlobalId → the element's FV_AsBuiltDeviation in ``ifc_file`` (None where it has none)."""
    import ifcopenshell.util.element

    return {
        check.global_id: ifcopenshell.util.element.get_pset(
            ifc_file.by_guid(check.global_id), PSET, should_inherit=False
        )
        for check in run.all_checks
    }


def _expected(run) -> dict:
    return {
        c.global_id: {"HausdorffDistance": c.deviation.hausdorff, "Verdict": c.deviation.verdict}
        for c in run.all_checks
    }


def _refusal(operator, **kwargs) -> str | None:
    """The one sentence an operator refused with, or None when it ran."""
    try:
        operator(**kwargs)
    except RuntimeError as error:
        return str(error)
    return None


def _render(tool, scene, overview, path: Path, args) -> dict:
    """Render what Bonsai's 3D view shows (Workbench in the view's colour type) from an
    overview camera, ``overview`` = (objects to frame, the side to look from), or, with None,
    from the registered camera; the PNG's path and the colour type."""
    import bpy

    view = next(
        space.shading
        for area in bpy.context.screen.areas
        if area.type == "VIEW_3D"
        for space in area.spaces
        if space.type == "VIEW_3D"
    )
    if overview is None:
        camera = bpy.data.objects["FV camera"]
    else:
        objects, toward = overview
        camera = tool.overview_camera(scene, objects, toward=toward, name="FV overview")
        camera["resolution"] = [16, 9]
    timed(
        f"render {path.name}",
        tool.render,
        scene,
        camera,
        path,
        width=args.width,
        color_type=view.color_type,
    )
    if overview is not None:
        bpy.data.objects.remove(camera, do_unlink=True)
    return {"png": str(path), "color_type": view.color_type}


def _vertices(obj) -> np.ndarray:
    """(N, 3) float64: a mesh's vertices in the scene frame (its float32 data, world matrix)."""
    verts = np.zeros(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", verts)
    world = np.array(obj.matrix_world, np.float64)
    return verts.reshape(-1, 3).astype(np.float64) @ world[:3, :3].T + world[:3, 3]


def _mesh(obj) -> tuple[np.ndarray, np.ndarray]:
    """A mesh's vertices in the scene frame, (N, 3) float64, and its triangles, (T, 3)."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    triangles = np.zeros(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    return _vertices(obj), triangles.reshape(-1, 3)


def _distances(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(N,) float64: each of the (N, 3) points' distance to the nearest of the (T, 3, 3)
    triangles (the closest point of each triangle by its Voronoi regions, Ericson's
    "Real-Time Collision Detection", 5.1.5)."""
    p = points[:, None, :]
    a, b, c = (triangles[None, :, i] for i in range(3))
    ab, ac = b - a, c - a
    d1, d2 = _dot(ab, p - a), _dot(ac, p - a)
    d3, d4 = _dot(ab, p - b), _dot(ac, p - b)
    d5, d6 = _dot(ab, p - c), _dot(ac, p - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = a + ab * (vb / (va + vb + vc))[..., None] + ac * (vc / (va + vb + vc))[..., None]
        on_ab = a + ab * (d1 / (d1 - d3))[..., None]
        on_ac = a + ac * (d2 / (d2 - d6))[..., None]
        on_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None]
    regions = [  # checked in this order; the first that holds gives the closest point
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), on_ab),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), on_ac),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), on_bc),
    ]
    closest = inside
    for held, point in reversed(regions):
        closest = np.where(held[..., None], np.broadcast_to(point, closest.shape), closest)
    return np.nanmin(np.linalg.norm(p - closest, axis=-1), axis=1)  # NaN: degenerate triangle


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return (u * v).sum(axis=-1)


def _plain(value):
    """JSON for numpy values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


if __name__ == "__main__":
    status = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
