"""The FrameVision panel in the 3D viewport's sidebar: layout only, from cached properties."""

from __future__ import annotations

import bpy

from fv_bim.results import NEAR_FACTOR, STATE_LABELS, STATES

_ICONS = bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys()


def _icon(*names: str) -> str:
    return next((name for name in names if name in _ICONS), "NONE")


#: Legend icons (collection colours: 04 green, 02 orange, 01 red; a plain one for grey).
STATE_ICONS = {
    "within": _icon("COLLECTION_COLOR_04"),
    "near": _icon("COLLECTION_COLOR_02"),
    "beyond": _icon("COLLECTION_COLOR_01"),
    "unmeasured": _icon("COLLECTION_COLOR_05"),
    "unchecked": _icon("OUTLINER_COLLECTION"),
}


CLOUD_ICON = _icon("OUTLINER_OB_POINTCLOUD", "POINTCLOUD_DATA")


class FV_UL_results(bpy.types.UIList):
    """Element, Hausdorff (± its uncertainty when known), mean, verdict."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0):
        row = layout.row(align=True)
        row.label(
            text=("   " if item.member else "") + item.name,
            icon=STATE_ICONS.get(item.state, "NONE"),
        )
        measured = item.state != "unmeasured"
        spread = f" ± {1000 * item.uncertainty:.1f}" if item.uncertainty >= 0 else ""
        row.label(text=f"{1000 * item.hausdorff:.1f}{spread}" if measured else "-")
        row.label(text=f"{1000 * item.mean:.1f}" if measured else "-")
        row.label(text=item.verdict)


class FV_UL_residuals(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0):
        row = layout.row()
        row.label(text=item.name, icon="X" if item.rejected else "PINNED")
        row.label(text=f"{1000 * item.residual:.1f} mm" + (" (rejected)" if item.rejected else ""))


class FV_UL_points(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0):
        layout.label(text=item.name, icon="DOT" if item.kind == "DREAD" else "PIVOT_CURSOR")


class FV_PT_framevision(bpy.types.Panel):
    bl_idname = "FV_PT_framevision"
    bl_label = "FrameVision"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "FrameVision"

    def draw(self, context):
        props = context.scene.framevision
        layout = self.layout
        _model(layout, props)
        _capture(layout, props)
        _registration(layout, props)
        _check(layout, props)
        _points(layout, props)


def _model(layout, props):
    box = layout.box()
    box.label(text="Model", icon="FILE_3D")
    box.prop(props, "model_path", text="")
    row = box.row()
    row.operator("fv.open_model")
    if props.model_label:
        row.label(text=props.model_label, icon="LINKED" if props.bonsai else "CHECKMARK")


def _capture(layout, props):
    box = layout.box()
    box.label(text="Capture", icon="CAMERA_DATA")
    box.prop(props, "capture_path", text="")
    row = box.row()
    row.operator("fv.load_capture")
    if props.capture_frames:
        row.label(
            text=f"{props.capture_frames} frames, {props.capture_width}x{props.capture_height}"
        )


def _registration(layout, props):
    box = layout.box()
    box.label(text="Stakes and observations", icon="PINNED")
    box.prop(props, "stakes_path")
    box.prop(props, "stakes_crs")
    box.prop(props, "obs_path")
    row = box.row()
    row.operator("fv.register")
    if props.registered:
        row.label(text=f"RMS {1000 * props.registration_rms:.1f} mm")
        box.label(text="Cloud and stakes in the scene (FV capture)", icon=CLOUD_ICON)
        box.template_list(
            "FV_UL_residuals", "", props, "residuals", props, "residual_index", rows=3
        )
        box.operator("fv.export_cloud", text="Export Cloud", icon=CLOUD_ICON)


def _check(layout, props):
    box = layout.box()
    box.label(text="Check", icon="CHECKMARK")
    row = box.row(align=True)
    row.prop(props, "element_guid")
    row.operator("fv.use_active", text="", icon="RESTRICT_SELECT_OFF")
    box.prop(props, "tolerance")
    box.prop(props, "isolate_checked")
    row = box.row(align=True)
    row.operator("fv.check", icon="PLAY")
    row.operator("fv.clear", icon="X")
    if len(props.results):
        header = box.row(align=True)
        for title in ("element", "Hausdorff mm", "mean mm", "verdict"):
            header.label(text=title)
        box.template_list("FV_UL_results", "", props, "results", props, "result_index", rows=4)
    row = box.row(align=True)
    row.operator("fv.write_deviation", icon="EXPORT")
    row.operator("fv.save_ifc", icon="FILE_TICK")
    row = box.row(align=True)
    row.operator("fv.export_bcf", text="Export BCF", icon="URL")
    row.operator("fv.export_as_built_targets", text="Export Targets", icon="PIVOT_CURSOR")
    if props.annotated:
        box.label(text="FV_AsBuiltDeviation written (not saved yet)", icon="INFO")
    legend = box.column(align=True)
    tolerance_mm = 1000 * (props.checked_tolerance or props.tolerance)
    limits = {
        "within": f"≤ {tolerance_mm:g} mm",
        "near": f"≤ {NEAR_FACTOR * tolerance_mm:g} mm",
        "beyond": f"> {NEAR_FACTOR * tolerance_mm:g} mm",
        "unmeasured": "",
        "unchecked": "",
    }
    for state in STATES:
        legend.label(text=f"{STATE_LABELS[state]} {limits[state]}".strip(), icon=STATE_ICONS[state])


def _points(layout, props):
    box = layout.box()
    box.label(text="Planned points", icon="DOT")
    row = box.row(align=True)
    row.operator("fv.show_points")
    row.operator("fv.show_targets")
    box.prop(props, "spacing")
    if len(props.points):
        box.template_list("FV_UL_points", "", props, "points", props, "point_index", rows=4)
        if 0 <= props.point_index < len(props.points):
            point = props.points[props.point_index]
            box.label(text=f"member: {point.member or point.element}")
            if point.trace:
                box.label(text=f"trace: {point.trace}")
    row = box.row(align=True)
    row.operator("fv.export_points", text="Export Points")
    row.operator("fv.export_targets", text="Export Targets")


classes = (FV_UL_results, FV_UL_residuals, FV_UL_points, FV_PT_framevision)
