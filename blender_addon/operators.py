"""The panel's operators: gather inputs, call one ``core`` step with its tools, report one
sentence.

Each ``poll()`` says why the operator is unavailable (``poll_message_set``); a domain error
(``FvError``) or any other failure becomes one sentence in Blender's report (an operator
called from Python then raises ``RuntimeError`` with it), never a traceback only. What the
panel shows is cached on the Scene (``props``) after the step. Every operator that changes the
scene or the IFC is one undo step (``UNDO``); with Bonsai the IFC edit is also one of Bonsai's
transactions, so the same Ctrl+Z takes both back. Each step first finds Bonsai's project as
it is now (``core.follow_plan``).
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from . import core, tool


def _props(context):
    return context.scene.framevision


def _session(context) -> core.Session:
    return tool.session(context.scene)


def _follow(context):
    """(session, plan) with the session on the plan as it is now; refused (FvError) when the
    session was opened on Bonsai's project and Bonsai has none loaded any more."""
    from fv_vision.errors import FvError

    props, sess = _props(context), _session(context)
    plan = tool.plan(props)
    if props.bonsai and not plan.live and sess.model is not None:
        raise FvError("Bonsai has no project loaded now; load it in Bonsai, then Open Model.")
    core.follow_plan(sess, plan)
    return sess, plan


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


def _inputs(props) -> tuple[str, ...]:
    """The panel's input files (plan, capture, stakes, observations), none of which an export
    may write over."""
    paths = (props.model_path, props.capture_path, props.stakes_path, props.obs_path)
    return tuple(_path(p) for p in paths if p)


def _needs_check(cls, context) -> bool:
    """``poll`` of the operators that work on the last check's results."""
    return _why_not(cls, None if _session(context).run is not None else "Run Check first.")


def _path(text: str) -> str:
    return bpy.path.abspath(text) if text else ""


def selected_elements(context) -> list[str]:
    """GlobalIds to work on: the typed GlobalId(s), else the selected objects' IFC elements,
    else the active object's."""
    return core.chosen_elements(
        tool.plan(_props(context)),
        _props(context).element_guid,
        context.selected_objects,
        context.active_object,
    )


class FV_OT_open_model(bpy.types.Operator):
    """Open the plan: Bonsai's loaded project, or the IFC file at the model path"""

    bl_idname = "fv.open_model"
    bl_label = "Open Model"
    bl_options = {"REGISTER", "UNDO"}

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
            plan = tool.plan(props, opening=True)
            found = core.open_plan(sess, plan, tool.BlenderScene(context.scene))
            props.cache_plan(plan)
            model = sess.model
            return (
                f"{props.model_label}: {model.schema}, {model.unit_name.lower()}, "
                f"{len(found)} objects; {core.describe_origin(props.transform())}."
            )

        return _attempt(self, action)


class FV_OT_load_capture(bpy.types.Operator):
    """Load the depth capture and filter its frames"""

    bl_idname = "fv.load_capture"
    bl_label = "Load Capture"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _why_not(
            cls, None if _props(context).capture_path else "Set the capture path first."
        )

    def execute(self, context):
        props = _props(context)

        def action():
            capture = _session(context).load_capture(_path(props.capture_path))
            props.cache_capture(capture)
            return f"{props.capture_frames} frames of {props.capture_width}x{props.capture_height}."

        return _attempt(self, action)


class FV_OT_register(bpy.types.Operator):
    """Find the camera pose from the stakes and their observations in the capture, and show
    the capture as a cloud in project coordinates with the stakes and their residuals"""

    bl_idname = "fv.register"
    bl_label = "Register"
    bl_options = {"REGISTER", "UNDO"}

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
            sess, _ = _follow(context)
            reg = sess.register(
                _path(props.stakes_path) or None, _path(props.obs_path), crs=props.stakes_crs
            )
            props.cache_registration(reg)
            core.show_registration(sess, tool.BlenderScene(context.scene))
            rejected = f", rejected {', '.join(reg.rejected)}" if reg.rejected else ""
            return f"registered: RMS {1000 * reg.rms:.1f} mm{rejected}."

        return _attempt(self, action)


class FV_OT_use_active(bpy.types.Operator):
    """Check the active object's IFC element"""

    bl_idname = "fv.use_active"
    bl_label = "Use Active Object"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        found = tool.plan(_props(context)).get_element(context.active_object)
        return _why_not(cls, None if found else "The active object is not an IFC element.")

    def execute(self, context):
        props = _props(context)
        props.element_guid = tool.plan(props).get_element(context.active_object)
        return {"FINISHED"}


class FV_OT_check(bpy.types.Operator):
    """Measure the elements' faces in the capture and compare them with the plan"""

    bl_idname = "fv.check"
    bl_label = "Check"
    bl_options = {"REGISTER", "UNDO"}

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
        props = _props(context)

        def action():
            props.reset_results()
            sess, plan = _follow(context)
            run = core.check_elements(
                sess,
                plan,
                tool.BlenderScene(context.scene),
                selected_elements(context),
                tolerance=props.tolerance_m(),
                isolate=props.isolate_checked,
            )
            props.cache_run(run, sess.run_token)
            return _verdicts([c.deviation.verdict for c in run.all_checks])

        return _attempt(self, action)


def _verdicts(verdicts: list[str]) -> str:
    """The check's report: how many failed, were left open by the uncertainty, or unseen."""
    failed, unseen = verdicts.count("FAIL"), verdicts.count("NOT_MEASURED")
    open_ = verdicts.count("INCONCLUSIVE")
    if not failed and not unseen and not open_:
        return f"{len(verdicts)} checked, all within tolerance."
    notes = [f"{open_} inconclusive (the tolerance lies within the uncertainty)"] if open_ else []
    notes += [f"{unseen} not measured (too little seen)"] if unseen else []
    return f"{failed} of {len(verdicts)} checked elements exceed the tolerance" + (
        f"; {'; '.join(notes)}." if notes else "."
    )


class FV_OT_write_deviation(bpy.types.Operator):
    """Write FV_AsBuiltDeviation on the checked elements of the open IFC (in memory; with
    Bonsai, its project, as one step Bonsai's undo takes back)"""

    bl_idname = "fv.write_deviation"
    bl_label = "Write Deviation to IFC"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _needs_check(cls, context)

    def execute(self, context):
        def action():
            sess, plan = _follow(context)
            psets = core.write_deviation(sess, plan)
            _props(context).annotated = True
            keep = "save the project in Bonsai" if plan.live else "save the IFC"
            return f"FV_AsBuiltDeviation written on {len(psets)} elements; {keep} to keep it."

        return _attempt(self, action)


class FV_OT_save_ifc(bpy.types.Operator, ExportHelper):
    """Save the IFC (with the written deviation) as a new file, never over the open project
    or an input"""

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
            sess, plan = _follow(context)
            out = core.save_ifc(sess, plan, self.filepath, inputs=_inputs(props))
            return f"saved {out}."

        return _attempt(self, action)


class FV_OT_export_bcf(bpy.types.Operator, ExportHelper):
    """Export a BCF topic for each element beyond the tolerance or inconclusive, with the
    capture camera's viewpoint and a snapshot, as fv check --bcf does"""

    bl_idname = "fv.export_bcf"
    bl_label = "Export BCF…"
    filename_ext = ".bcf"
    filter_glob: StringProperty(default="*.bcf;*.bcfzip", options={"HIDDEN"})
    version: EnumProperty(
        name="BCF Version",
        items=(
            ("2.1", "BCF 2.1", "Read by Solibri, BIMcollab and Bonsai"),
            ("3.0", "BCF 3.0", "The newer version; Solibri does not read it"),
        ),
        default="2.1",
    )

    @classmethod
    def poll(cls, context):
        return _needs_check(cls, context)

    def execute(self, context):
        props = _props(context)

        def action():
            sess, plan = _follow(context)
            topics = core.export_bcf(
                sess,
                plan,
                self.filepath,
                version=self.version,
                inputs=_inputs(props),
            )
            count = f"{len(topics)} BCF {self.version} topic" + ("" if len(topics) == 1 else "s")
            return f"wrote {count} to {self.filepath}."

        return _attempt(self, action)


class FV_OT_export_as_built_targets(bpy.types.Operator, ExportHelper):
    """Export robot targets on each checked member's as-built face (its measured outline and
    plane), as fv check --targets does: JSON, metres, in the project, camera or robot frame"""

    bl_idname = "fv.export_as_built_targets"
    bl_label = "Export As-Built Targets…"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})
    frame: EnumProperty(
        name="Frame",
        items=(
            ("project", "Project", "the IFC project's coordinates"),
            ("camera", "Camera", "the depth camera's frame (the check's registration)"),
            ("robot", "Robot", "the robot base's frame, through the robot base file"),
        ),
        default="project",
    )
    robot_base: StringProperty(
        name="Robot Base",
        subtype="FILE_PATH",
        description="for the robot frame: a JSON file with the robot base -> project 4x4 (a "
        'plain list or {"matrix": ...}), as fv check --robot-base reads it',
    )

    @classmethod
    def poll(cls, context):
        return _needs_check(cls, context)

    def execute(self, context):
        props = _props(context)

        def action():
            sess, plan = _follow(context)
            aims = core.export_as_built_targets(
                sess,
                plan,
                self.filepath,
                frame=self.frame,
                robot_base=_path(self.robot_base) or None,
                inputs=_inputs(props),
            )
            measured = sum(p.source == "measured" for p in aims.points)
            return (
                f"wrote {len(aims.points)} targets ({measured} on the as-built faces), "
                f"{self.frame} frame, to {self.filepath}."
            )

        return _attempt(self, action)


class FV_OT_export_cloud(bpy.types.Operator, ExportHelper):
    """Export the registered capture as a point cloud in project coordinates (metres), as
    fv export-cloud does: the file's suffix picks LAS, LAZ or PLY"""

    bl_idname = "fv.export_cloud"
    bl_label = "Export Cloud…"
    filename_ext = ".las"
    check_extension = None  # the suffix the user types picks the format, as fv export-cloud
    filter_glob: StringProperty(default="*.las;*.laz;*.ply", options={"HIDDEN"})
    regions: BoolProperty(
        name="Checked Regions Only",
        description="only the pixels of the planes the last check measured, not the whole capture",
    )

    @classmethod
    def poll(cls, context):
        registered = _session(context).registration is not None
        return _why_not(cls, None if registered else "Register the capture first.")

    def execute(self, context):
        props = _props(context)

        def action():
            sess, plan = _follow(context)
            cloud = core.export_cloud(
                sess,
                plan,
                self.filepath,
                regions=self.regions,
                inputs=_inputs(props),
            )
            kept = " in the checked regions" if self.regions else ""
            return f"wrote {len(cloud)} points{kept}, project frame, metres, to {self.filepath}."

        return _attempt(self, action)


class FV_OT_show_points(bpy.types.Operator):
    """Show the selected elements' planned D-READ points (project coordinates)"""

    bl_idname = "fv.show_points"
    bl_label = "Show D-READ Points"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _why_not(cls, _selection_missing(context, "elements"))

    def execute(self, context):
        props, sess = _props(context), _session(context)

        def action():
            _follow(context)
            scene = tool.BlenderScene(context.scene)
            props.cache_points(
                "DREAD", core.show_dread_points(sess, scene, selected_elements(context))
            )
            count = sum(len(e.points) for e in sess.traced)
            return f"{count} D-READ points of {len(sess.traced)} elements."

        return _attempt(self, action)


class FV_OT_show_targets(bpy.types.Operator):
    """Show robot target points along the members of the selected frames (project coordinates)"""

    bl_idname = "fv.show_targets"
    bl_label = "Show Target Points"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _why_not(cls, _selection_missing(context, "frames"))

    def execute(self, context):
        props, sess = _props(context), _session(context)

        def action():
            _follow(context)
            rows = core.show_targets(
                sess,
                tool.BlenderScene(context.scene),
                selected_elements(context),
                spacing=props.spacing_m(),
            )
            props.cache_points("TARGET", rows)
            return f"{len(rows)} target points."

        return _attempt(self, action)


def _selection_missing(context, what: str) -> str | None:
    """Why the points of the selection cannot be shown, or None."""
    if _session(context).model is None:
        return "Open the model first."
    if not selected_elements(context):
        return f"Select {what} or type a GlobalId."
    return None


class FV_OT_export_points(bpy.types.Operator, ExportHelper):
    """Export the shown D-READ points as fv points does (CSV or JSON, metres, project frame)"""

    bl_idname = "fv.export_points"
    bl_label = "Export D-READ Points"
    filename_ext = ".json"

    @classmethod
    def poll(cls, context):
        return _why_not(cls, None if _session(context).traced else "Show D-READ points first.")

    def execute(self, context):
        def action():
            core.export_points(_follow(context)[0], self.filepath)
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
        def action():
            core.export_targets(_follow(context)[0], self.filepath)
            return f"wrote {self.filepath}."

        return _attempt(self, action)


class FV_OT_clear(bpy.types.Operator):
    """Take the check out of the scene: objects get their own colours back, the views their
    shading, hidden elements show again, and the cloud, outlines, camera and points go"""

    bl_idname = "fv.clear"
    bl_label = "Clear"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def action():
            core.clear_scene(tool.BlenderScene(context.scene))
            return "the check's colours and objects are taken out of the scene."

        return _attempt(self, action)


classes = (
    FV_OT_open_model,
    FV_OT_load_capture,
    FV_OT_register,
    FV_OT_use_active,
    FV_OT_check,
    FV_OT_write_deviation,
    FV_OT_save_ifc,
    FV_OT_export_bcf,
    FV_OT_export_as_built_targets,
    FV_OT_export_cloud,
    FV_OT_show_points,
    FV_OT_show_targets,
    FV_OT_export_points,
    FV_OT_export_targets,
    FV_OT_clear,
)
