"""The add-on's settings and cached results, on the Scene as ``scene.framevision``.

What the panel shows is cached here by the operators, after each ``core`` step, through the
``cache_*`` methods (``draw()`` reads it and computes nothing). Lengths are metres. The
project → scene transform is kept as JSON text: Blender's float properties are float32, too
coarse for a far model's offset.
"""

from __future__ import annotations

import json
import math

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)


class FV_StakeResidual(bpy.types.PropertyGroup):
    residual: FloatProperty(name="Residual", unit="LENGTH", precision=4)
    rejected: BoolProperty(name="Rejected")


class FV_Result(bpy.types.PropertyGroup):
    global_id: StringProperty(name="GlobalId")
    ifc_class: StringProperty(name="Class")
    hausdorff: FloatProperty(name="Hausdorff", unit="LENGTH", precision=4)
    mean: FloatProperty(name="Mean", unit="LENGTH", precision=4)
    within: BoolProperty(name="Within tolerance")
    verdict: StringProperty(name="Verdict", description="PASS, FAIL, INCONCLUSIVE, NOT_MEASURED")
    uncertainty: FloatProperty(
        name="Uncertainty",
        unit="LENGTH",
        precision=4,
        default=-1.0,
        description="the deviation's 95 % uncertainty (negative: not known)",
    )
    state: StringProperty(name="State")
    member: BoolProperty(name="Member")


class FV_Point(bpy.types.PropertyGroup):
    kind: EnumProperty(
        items=(("DREAD", "D-READ", "planned point"), ("TARGET", "Target", "robot target"))
    )
    element: StringProperty(name="Element")
    member: StringProperty(name="Member")
    index: IntProperty(name="Index")
    trace: StringProperty(name="Trace")


class FV_SceneProps(bpy.types.PropertyGroup):
    model_path: StringProperty(
        name="Model", subtype="FILE_PATH", description="the plan, an IFC file"
    )
    model_label: StringProperty(name="Loaded model")
    bonsai: BoolProperty(name="Bonsai project", description="the model is Bonsai's open project")
    capture_path: StringProperty(
        name="Capture",
        subtype="FILE_PATH",
        description=".npz, .bag, .db3 or a folder of 16-bit PNGs",
    )
    capture_frames: IntProperty(name="Frames")
    capture_width: IntProperty(name="Width")
    capture_height: IntProperty(name="Height")
    stakes_path: StringProperty(
        name="Stakes",
        subtype="FILE_PATH",
        description="surveyed stakes CSV (empty: the model's IfcAnnotation stakes)",
    )
    stakes_crs: EnumProperty(
        name="Stakes in",
        items=(
            ("project", "Project", "project frame"),
            ("map", "Map", "map coordinates (IfcMapConversion)"),
        ),
    )
    obs_path: StringProperty(
        name="Observations",
        subtype="FILE_PATH",
        description="where each stake is in the capture (name,u,v or name,x,y,z)",
    )
    registered: BoolProperty(name="Registered")
    registration_rms: FloatProperty(name="Registration RMS", unit="LENGTH", precision=4)
    residuals: CollectionProperty(type=FV_StakeResidual)
    residual_index: IntProperty()
    element_guid: StringProperty(
        name="Element",
        description="GlobalId of the element to check (empty: the active object's IFC element)",
    )
    tolerance: FloatProperty(
        name="Tolerance",
        default=0.02,
        min=1e-4,
        max=1.0,
        unit="LENGTH",
        precision=3,
        description="largest allowed Hausdorff distance",
    )
    results: CollectionProperty(type=FV_Result)
    result_index: IntProperty()
    checked_tolerance: FloatProperty(name="Checked with", unit="LENGTH", precision=3)
    run_token: StringProperty(name="Listed check", description="names the listed check's run")
    isolate_checked: BoolProperty(
        name="Isolate checked",
        description="hide the plan's elements the check did not measure (Clear shows them again)",
    )
    saved_shading: StringProperty(
        name="Shading before the check",
        description="JSON: each view's colour type before Check switched it to object colours",
    )
    annotated: BoolProperty(name="Deviation written")
    points: CollectionProperty(type=FV_Point)
    point_index: IntProperty()
    spacing: FloatProperty(
        name="Target spacing", default=0.15, min=0.01, unit="LENGTH", precision=3
    )
    scene_transform: StringProperty(name="Project to scene", description="(4, 4) JSON, metres")

    def transform(self) -> np.ndarray:
        """(4, 4) float64 project → scene (identity until a model is loaded)."""
        return (
            np.array(json.loads(self.scene_transform), np.float64)
            if self.scene_transform
            else np.eye(4)
        )

    def set_transform(self, matrix: np.ndarray) -> None:
        self.scene_transform = json.dumps(np.asarray(matrix, np.float64).tolist())

    def tolerance_m(self) -> float:
        """The tolerance in metres, without float32's tail (0.02, not 0.0199999995)."""
        return float(f"{self.tolerance:.6g}")

    def spacing_m(self) -> float:
        """The target spacing in metres, without float32's tail."""
        return float(f"{self.spacing:.6g}")

    def cache_plan(self, plan) -> None:
        """A new plan: its label, and nothing registered or checked yet."""
        self.bonsai, self.model_label = plan.live, plan.get_label()
        self.reset_results()
        self.registered = False
        self.residuals.clear()

    def cache_capture(self, capture) -> None:
        """A new capture: its size, and nothing registered or checked yet."""
        self.capture_frames = capture.depth.shape[0]
        self.capture_height, self.capture_width = capture.intrinsics.shape
        self.registered = False
        self.residuals.clear()
        self.reset_results()

    def cache_registration(self, registration) -> None:
        """RMS and each stake's residual (rejected ones marked); earlier results are void."""
        self.registered, self.registration_rms = True, registration.rms
        self.residuals.clear()
        for name, residual in registration.residuals.items():
            row = self.residuals.add()
            row.name, row.residual = name, residual
            row.rejected = name in registration.rejected
        self.reset_results()

    def cache_run(self, run, token: str = "") -> None:
        """A row per checked element (assemblies first, then their members), the tolerance
        the legend shows, and ``token`` (the session's ``run_token``). A row's uncertainty is
        the deviation's when it has a finite one (negative otherwise)."""
        from . import core

        self.reset_results()
        for element in run.elements:
            for check in (element, *element.members):
                deviation = check.deviation
                row = self.results.add()
                row.name = f"{check.ifc_class} {check.name or check.global_id}"
                row.global_id, row.ifc_class = check.global_id, check.ifc_class
                row.hausdorff, row.mean = deviation.hausdorff, deviation.mean
                row.within = deviation.within_tolerance
                row.verdict = deviation.verdict
                uncertainty = getattr(deviation, "uncertainty", None)
                known = uncertainty is not None and math.isfinite(uncertainty)
                row.uncertainty = uncertainty if known else -1.0
                row.state = core.color_state(deviation)
                row.member = check is not element
        self.checked_tolerance = run.tolerance
        self.run_token = token

    def cache_points(self, kind: str, rows) -> None:
        """Replace the listed points of ``kind`` ("DREAD", "TARGET") by ``rows``
        (``core.PointRow``)."""
        for index in reversed(range(len(self.points))):
            if self.points[index].kind == kind:
                self.points.remove(index)
        for element, member, index, label, trace in rows:
            row = self.points.add()
            row.kind, row.element, row.member, row.index = kind, element, member, index
            row.name = label
            if trace is not None:
                row.trace = trace

    def reset_results(self) -> None:
        self.results.clear()
        self.run_token = ""
        self.annotated = False


classes = (FV_StakeResidual, FV_Result, FV_Point, FV_SceneProps)


def register() -> None:
    bpy.types.Scene.framevision = PointerProperty(type=FV_SceneProps)


def unregister() -> None:
    del bpy.types.Scene.framevision
