"""The panel's operators: gather inputs, call one step of the session, report one sentence.

Each ``poll()`` says why the operator is unavailable (``poll_message_set``); a domain error
(``FvError``) or any other failure becomes one sentence in Blender's report (an operator
called from Python then raises ``RuntimeError`` with it), never a traceback only.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from . import core, tool


def _props(context):
    return context.scene.framevision


def _session(context) -> core.Session:
    return tool.session(context.scene)


def _attempt(operator, action) -> set:
    """Run ``action()``; its return (a sentence or None) is reported as INFO."""
    from fv_vision.errors import FvError

    try:
        message = action()
    except FvError as error:
        operator.report({"ERROR"}, str(error))
        return {"CANCELLED"}
    except Exception as error:  # a failure must reach the user, not the console only
        operator.report({"ERROR"}, f"{operator.bl_label} failed: {type(error).__name__}: {error}")
        return {"CANCELLED"}
    if message:
        operator.report({"INFO"}, message)
    return {"FINISHED"}


def _why_not(cls, reason: str | None) -> bool:
    if reason:
        cls.poll_message_set(reason)
        return False
    return True


def _path(text: str) -> str:
    return bpy.path.abspath(text) if text else ""


def selected_elements(context) -> list[str]:
    """GlobalIds to work on: the typed GlobalId(s), else the selected objects' IFC elements,
    else the active object's."""
    props = _props(context)
    typed = props.element_guid.replace(",", " ").split()
    if typed:
        return typed
    bonsai = tool.bonsai_tool()
    chosen = [tool.element_of(obj, bonsai) for obj in context.selected_objects]
    if not any(chosen):
        chosen = [tool.element_of(context.active_object, bonsai)]
    return list(dict.fromkeys(g for g in chosen if g))


class FV_OT_open_model(bpy.types.Operator):
    """Open the plan: Bonsai's loaded project, or the IFC file at the model path"""

    bl_idname = "fv.open_model"
    bl_label = "Open Model"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if tool.bonsai_tool() is not None:
            return True
        return _why_not(
            cls,
            None
            if _props(context).model_path
            else "Set the model's IFC path first, or load a project in Bonsai.",
        )

    def execute(self, context):
        props, sess = _props(context), _session(context)

        def action():
            bonsai = tool.bonsai_tool()
            if bonsai is not None:
                path = _path(props.model_path) or "bonsai-project.ifc"
                model = sess.use_model(core.model_from_file(bonsai.Ifc.get(), path))
                props.set_transform(tool.bonsai_transform(bonsai, model))
                props.bonsai, props.model_label = True, "Bonsai project"
                found = len(tool.bonsai_objects(bonsai, model))
            else:
                model = sess.open_model(_path(props.model_path))
                transform = tool.origin_transform(core.scene_origin(model))
                props.set_transform(transform)
                props.bonsai, props.model_label = False, model.path.name
                found = len(tool.build_plan(context.scene, model, transform))
            _reset_results(props)
            props.registered = False
            props.residuals.clear()
            origin = -props.transform()[:3, 3]
            return (
                f"{props.model_label}: {model.schema}, {model.unit_name.lower()}, "
                f"{found} objects; scene origin at project {origin.round(3).tolist()} m."
            )

        return _attempt(self, action)


class FV_OT_load_capture(bpy.types.Operator):
    """Load the depth capture and filter its frames"""

    bl_idname = "fv.load_capture"
    bl_label = "Load Capture"

    @classmethod
    def poll(cls, context):
        return _why_not(
            cls, None if _props(context).capture_path else "Set the capture path first."
        )

    def execute(self, context):
        props = _props(context)

        def action():
            capture = _session(context).load_capture(_path(props.capture_path))
            props.capture_frames = capture.depth.shape[0]
            props.capture_height, props.capture_width = capture.intrinsics.shape
            props.registered = False
            props.residuals.clear()
            _reset_results(props)
            return f"{props.capture_frames} frames of {props.capture_width}x{props.capture_height}."

        return _attempt(self, action)


class FV_OT_register(bpy.types.Operator):
    """Find the camera pose from the stakes and their observations in the capture"""

    bl_idname = "fv.register"
    bl_label = "Register"

    @classmethod
    def poll(cls, context):
        sess, props = _session(context), _props(context)
        reason = (
            "Open the model first."
            if sess.model is None
            else "Load the capture first."
            if sess.capture is None
            else "Set the observations CSV first."
            if not props.obs_path
            else None
        )
        return _why_not(cls, reason)

    def execute(self, context):
        props = _props(context)

        def action():
            reg = _session(context).register(
                _path(props.stakes_path) or None, _path(props.obs_path), crs=props.stakes_crs
            )
            props.registered, props.registration_rms = True, reg.rms
            props.residuals.clear()
            for name, residual in reg.residuals.items():
                row = props.residuals.add()
                row.name, row.residual, row.rejected = name, residual, name in reg.rejected
            _reset_results(props)
            rejected = f", rejected {', '.join(reg.rejected)}" if reg.rejected else ""
            return f"registered: RMS {1000 * reg.rms:.1f} mm{rejected}."

        return _attempt(self, action)


class FV_OT_use_active(bpy.types.Operator):
    """Check the active object's IFC element"""

    bl_idname = "fv.use_active"
    bl_label = "Use Active Object"

    @classmethod
    def poll(cls, context):
        found = tool.element_of(context.active_object, tool.bonsai_tool())
        return _why_not(cls, None if found else "The active object is not an IFC element.")

    def execute(self, context):
        _props(context).element_guid = tool.element_of(context.active_object, tool.bonsai_tool())
        return {"FINISHED"}


class FV_OT_check(bpy.types.Operator):
    """Measure the elements' faces in the capture and compare them with the plan"""

    bl_idname = "fv.check"
    bl_label = "Check"

    @classmethod
    def poll(cls, context):
        sess = _session(context)
        reason = (
            "Open the model first."
            if sess.model is None
            else "Register the capture first."
            if sess.registration is None
            else "Choose an element: a GlobalId, or select its object."
            if not selected_elements(context)
            else None
        )
        return _why_not(cls, reason)

    def execute(self, context):
        props, sess = _props(context), _session(context)

        def action():
            run = sess.check(selected_elements(context), tolerance=props.tolerance_m())
            show_check(context.scene, sess)
            failed = sum(not c.deviation.within_tolerance for c in run.all_checks)
            return (
                f"{len(run.all_checks)} checked, all within tolerance."
                if not failed
                else f"{failed} of {len(run.all_checks)} checked elements exceed the tolerance."
            )

        return _attempt(self, action)


def show_check(scene, sess: core.Session, *, plane: bool = True) -> dict:
    """Cache ``sess.run`` in the panel's list, colour the plan and show outlines and camera."""
    props = scene.framevision
    run = sess.run
    _reset_results(props)
    for element in run.elements:
        for check in (element, *element.members):
            row = props.results.add()
            row.name = f"{check.ifc_class} {check.name or check.global_id}"
            row.global_id, row.ifc_class = check.global_id, check.ifc_class
            row.hausdorff, row.mean = check.deviation.hausdorff, check.deviation.mean
            row.within = check.deviation.within_tolerance
            row.state = core.deviation_state(check.deviation.hausdorff, run.tolerance)
            row.member = check is not element
    props.checked_tolerance = run.tolerance
    states = core.element_states(sess.model, run)
    bonsai = tool.bonsai_tool() if props.bonsai else None
    if bonsai is not None:
        tool.colour(tool.bonsai_objects(bonsai, sess.model), states, materials=False)
    else:
        tool.colour(plan_objects(), states, materials=True)
    return tool.show_run(scene, sess, props.transform(), plane=plane)


def plan_objects() -> dict:
    """GlobalId → the plan objects the add-on built."""
    plan = bpy.data.collections.get(tool.PLAN)
    return {
        obj[tool.GUID_KEY]: obj for obj in (plan.objects if plan else ()) if tool.GUID_KEY in obj
    }


def _reset_results(props) -> None:
    props.results.clear()
    props.annotated = False


class FV_OT_write_deviation(bpy.types.Operator):
    """Write FV_AsBuiltDeviation on the checked elements of the open IFC (in memory)"""

    bl_idname = "fv.write_deviation"
    bl_label = "Write Deviation to IFC"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, None if _session(context).run is not None else "Run Check first.")

    def execute(self, context):
        def action():
            psets = _session(context).write_deviation()
            _props(context).annotated = True
            return f"FV_AsBuiltDeviation written on {len(psets)} elements; save the IFC to keep it."

        return _attempt(self, action)


class FV_OT_save_ifc(bpy.types.Operator, ExportHelper):
    """Save the IFC (with the written deviation) as a new file"""

    bl_idname = "fv.save_ifc"
    bl_label = "Save IFC As…"
    filename_ext = ".ifc"
    filter_glob: StringProperty(default="*.ifc", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return _why_not(
            cls, None if _session(context).model is not None else "Open the model first."
        )

    def execute(self, context):
        props = _props(context)

        def action():
            inputs = tuple(
                _path(p) for p in (props.capture_path, props.stakes_path, props.obs_path) if p
            )
            out = _session(context).save_ifc(self.filepath, inputs=inputs)
            return f"saved {out}."

        return _attempt(self, action)


class FV_OT_show_points(bpy.types.Operator):
    """Show the selected elements' planned D-READ points (project coordinates)"""

    bl_idname = "fv.show_points"
    bl_label = "Show D-READ Points"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, _selection_missing(context, "elements"))

    def execute(self, context):
        sess = _session(context)

        def action():
            traced = sess.trace(_with_parts(sess.model, selected_elements(context)))
            rows = [
                (
                    element.global_id,
                    element.name or "",
                    index,
                    f"{element.name or element.global_id} #{index}",
                    " < ".join(f"#{step} {kind}" for step, kind in chain),
                )
                for element in traced
                for index, chain in enumerate(element.traces)
            ]
            points = _stack([e.points for e in traced])
            _show_point_set(
                context,
                "DREAD",
                "FV D-READ points",
                rows,
                points,
                colour=tool.DREAD_COLOUR,
                radius=0.008,
            )
            return f"{len(points)} D-READ points of {len(traced)} elements."

        return _attempt(self, action)


class FV_OT_show_targets(bpy.types.Operator):
    """Show robot target points along the members of the selected frames (project coordinates)"""

    bl_idname = "fv.show_targets"
    bl_label = "Show Target Points"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, _selection_missing(context, "frames"))

    def execute(self, context):
        props, sess = _props(context), _session(context)

        def action():
            found = sess.target_points(
                selected_elements(context), spacing=float(f"{props.spacing:.6g}")
            )
            rows = [
                (
                    targets.element,
                    point.name or point.member,
                    point.index,
                    f"{point.name or point.member} #{point.index}",
                    None,
                )
                for targets in found
                for point in targets.points
            ]
            positions = _stack([t.positions for t in found])
            _show_point_set(
                context,
                "TARGET",
                "FV targets",
                rows,
                positions,
                colour=tool.TARGET_COLOUR,
                radius=0.012,
            )
            return f"{len(positions)} target points."

        return _attempt(self, action)


def _selection_missing(context, what: str) -> str | None:
    """Why the points of the selection cannot be shown, or None."""
    if _session(context).model is None:
        return "Open the model first."
    if not selected_elements(context):
        return f"Select {what} or type a GlobalId."
    return None


def _show_point_set(context, kind: str, name: str, rows, points, *, colour, radius) -> None:
    """List ``rows`` (element, member, index, label, trace or None) in the panel under
    ``kind`` and show ``points`` (project frame) as the point object ``name``."""
    props = _props(context)
    _clear_points(props, kind)
    target = tool.collection(context.scene, tool.POINTS)
    _remove_named(target, name)
    for element, member, index, label, trace in rows:
        row = props.points.add()
        row.kind, row.element, row.member, row.index, row.name = kind, element, member, index, label
        if trace is not None:
            row.trace = trace
    tool.point_object(
        name, core.to_scene(props.transform(), points), target, colour=colour, radius=radius
    )


class FV_OT_export_points(bpy.types.Operator, ExportHelper):
    """Export the shown D-READ points as fv points does (CSV or JSON, metres, project frame)"""

    bl_idname = "fv.export_points"
    bl_label = "Export D-READ Points"
    filename_ext = ".json"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, None if _session(context).traced else "Show D-READ points first.")

    def execute(self, context):
        from fv_bim.dread import points_csv, points_json
        from fv_vision.output import write_json, write_text

        sess = _session(context)

        def action():
            if self.filepath.lower().endswith(".csv"):
                write_text(self.filepath, points_csv(sess.traced), inputs=(sess.model.path,))
            else:
                write_json(
                    self.filepath,
                    points_json(sess.model, sess.traced, []),
                    inputs=(sess.model.path,),
                )
            return f"wrote {self.filepath}."

        return _attempt(self, action)


class FV_OT_export_targets(bpy.types.Operator, ExportHelper):
    """Export the shown target points as fv targets does (JSON; or CSV, metres, project frame)"""

    bl_idname = "fv.export_targets"
    bl_label = "Export Target Points"
    filename_ext = ".json"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, None if _session(context).targets else "Show target points first.")

    def execute(self, context):
        from fv_bim.targets import targets_json
        from fv_vision.output import write_json, write_text

        sess = _session(context)

        def action():
            file = str(sess.model.path)
            if self.filepath.lower().endswith(".csv"):
                rows = ["element,member,name,face,index,x,y,z"] + [
                    f"{t.element},{p.member},{p.name or ''},{p.face},{p.index},"
                    + ",".join(repr(c) for c in p.position.tolist())
                    for t in sess.targets
                    for p in t.points
                ]
                write_text(self.filepath, "\n".join(rows) + "\n", inputs=(sess.model.path,))
            else:
                payload = [targets_json(t, file=file) for t in sess.targets]
                write_json(
                    self.filepath,
                    payload[0] if len(payload) == 1 else payload,
                    inputs=(sess.model.path,),
                )
            return f"wrote {self.filepath}."

        return _attempt(self, action)


def _with_parts(model, global_ids: list[str]) -> list[str]:
    """Assemblies stand for their parts (their geometry is in the parts)."""
    import ifcopenshell.util.element

    from fv_bim.dread import body_representation

    chosen = []
    for global_id in global_ids:
        element = model.by_guid(global_id)
        parts = (
            []
            if body_representation(element)
            else ifcopenshell.util.element.get_decomposition(element)
        )
        chosen += [p.GlobalId for p in parts if body_representation(p)] or [global_id]
    return list(dict.fromkeys(chosen))


def _stack(arrays) -> np.ndarray:
    return np.vstack(
        [np.asarray(a, np.float64).reshape(-1, 3) for a in arrays] or [np.zeros((0, 3))]
    )


def _clear_points(props, kind: str) -> None:
    for index in reversed(range(len(props.points))):
        if props.points[index].kind == kind:
            props.points.remove(index)


def _remove_named(target, name: str) -> None:
    for obj in list(target.objects):
        if (
            obj.name == name
            or obj.name.startswith(f"{name} marker")
            or obj.name.startswith(f"{name}.")
        ):
            bpy.data.objects.remove(obj, do_unlink=True)


classes = (
    FV_OT_open_model,
    FV_OT_load_capture,
    FV_OT_register,
    FV_OT_use_active,
    FV_OT_check,
    FV_OT_write_deviation,
    FV_OT_save_ifc,
    FV_OT_show_points,
    FV_OT_show_targets,
    FV_OT_export_points,
    FV_OT_export_targets,
)
