"""What the add-on does, without Blender: a check session over the FrameVision library.

The panel's steps — open the model (or take Bonsai's), load the capture, register with the
stakes, check elements, write the deviation, trace points — are each one call into
``fv_bim`` / ``fv_vision`` held together by a :class:`Session`. Nothing here imports ``bpy``,
so it is tested without Blender; ``tool.py`` turns the results into Blender objects.

Scene frame: Blender shows project coordinates (metres) minus a *scene origin*, because
Blender stores float32 (a model 1,000 km out would lose its millimetres). Without Bonsai the
origin is :func:`scene_origin` of the model; with Bonsai it is whatever false origin Bonsai
chose, read off its objects (``tool.bonsai_transform``). Points always come from the library in
float64 and are moved into the scene frame with :func:`to_scene` before Blender sees them.

Example: the square sample frame checked from its capture.

    >>> from fv_samples import sample_path
    >>> session = Session()
    >>> session.open_model(sample_path("square_extrusion.ifc")).schema
    'IFC4'
    >>> session.load_capture(sample_path("captures/square_ok.npz")).shape
    (480, 848)
    >>> reg = session.register(None, sample_path("captures/square_ok.obs.csv"))
    >>> run = session.check(["2wm$rOUkDVYxf97ugwTJKF"], tolerance=0.02)
    >>> states = element_states(session.model, run)
    >>> states["2wm$rOUkDVYxf97ugwTJKF"], states[session.model.file.by_type("IfcSite")[0].GlobalId]
    ('within', 'unchecked')
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "Session",
    "STATES",
    "STATE_COLOURS",
    "STATE_LABELS",
    "deviation_state",
    "element_states",
    "scene_origin",
    "to_scene",
    "camera_pose",
    "camera_lens",
    "plane_points",
    "model_from_file",
    "FAR",
]

#: The colour states of planned elements, in the legend's order.
STATES = ("within", "amber", "beyond", "unchecked")
#: RGBA, linear: within tolerance green, up to twice amber, beyond red, not checked grey.
STATE_COLOURS = {
    "within": (0.05, 0.60, 0.10, 1.0),
    "amber": (1.00, 0.45, 0.00, 1.0),
    "beyond": (0.80, 0.03, 0.03, 1.0),
    "unchecked": (0.45, 0.45, 0.45, 1.0),
}
STATE_LABELS = {
    "within": "within tolerance",
    "amber": "up to twice the tolerance",
    "beyond": "beyond twice the tolerance",
    "unchecked": "not checked",
}
#: Beyond this distance from the project origin (metres) the scene gets its own origin:
#: float32 resolves about 0.06 mm at 1 km, 1 mm only up to about 16 km.
FAR = 1000.0


def deviation_state(hausdorff: float, tolerance: float) -> str:
    """ "within" (≤ tolerance), "amber" (≤ 2 × tolerance) or "beyond"; metres.

    Example:
        >>> [deviation_state(h, 0.02) for h in (0.02, 0.03, 0.041)]
        ['within', 'amber', 'beyond']
    """
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise ValueError(f"tolerance is {tolerance!r}; expected a positive length in metres.")
    if hausdorff <= tolerance:
        return "within"
    return "amber" if hausdorff <= 2 * tolerance else "beyond"


def element_states(model, run) -> dict[str, str]:
    """GlobalId → colour state for every product of ``model``.

    An element checked itself (an assembly, a measured member) takes its own state; a part of
    a checked assembly that was not measured on its own takes the assembly's; the rest is
    "unchecked".
    """
    import ifcopenshell.util.element

    own = {
        c.global_id: deviation_state(c.deviation.hausdorff, run.tolerance) for c in run.all_checks
    }
    states = {}
    for product in model.file.by_type("IfcProduct"):
        state, element = own.get(product.GlobalId), product
        while state is None and element is not None:
            element = ifcopenshell.util.element.get_aggregate(element)
            state = own.get(element.GlobalId) if element is not None else None
        states[product.GlobalId] = state or "unchecked"
    return states


def scene_origin(model) -> np.ndarray:
    """(3,) float64, metres, project frame: the point that becomes Blender's origin.

    The project origin when every placed product is within :data:`FAR` of it; otherwise the
    mean of the products' placement locations, rounded to whole metres (so scene coordinates
    stay small and the offset is easy to read back).

    Example:
        >>> from fv_samples import sample_path
        >>> from fv_bim.model import open_model
        >>> scene_origin(open_model(sample_path("square_extrusion.ifc"))).tolist()
        [0.0, 0.0, 0.0]
    """
    from fv_bim.model import placement_matrix

    locations = [
        placement_matrix(model, p)[:3, 3]
        for p in model.file.by_type("IfcProduct")
        if getattr(p, "ObjectPlacement", None) is not None
    ]
    if not locations or np.abs(locations).max() <= FAR:
        return np.zeros(3)
    return np.round(np.mean(locations, axis=0))


def to_scene(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 3) project-frame points (metres) → scene frame through ``transform`` (4, 4)."""
    p = np.asarray(points, np.float64)
    return p @ transform[:3, :3].T + transform[:3, 3]


def camera_pose(registration) -> np.ndarray:
    """(4, 4) float64: a Blender camera's world matrix (project frame) at the registered pose.

    The depth camera looks along +z with y down (librealsense); a Blender camera looks along
    its -z with y up, so the camera frame's y and z axes are flipped.

    Example:
        >>> from fv_bim.results import Registration
        >>> pose = camera_pose(Registration(np.eye(4), 0.0, {}))
        >>> (pose[:3, :3] @ [0, 0, -1]).tolist()           # looking along the depth axis
        [0.0, 0.0, 1.0]
    """
    matrix = np.array(registration.matrix, np.float64)
    matrix[:3, :3] /= registration.scale
    return matrix @ np.diag([1.0, -1.0, -1.0, 1.0])


def camera_lens(intrinsics) -> dict:
    """Blender camera settings matching ``intrinsics``: lens (mm on a 36 mm wide sensor),
    sensor fit, principal-point shift and the image size in pixels (fx is used; D4xx depth
    streams have fx ≈ fy).

    Example:
        >>> from fv_vision.camera import Intrinsics
        >>> lens = camera_lens(Intrinsics(848, 480, 424.0, 424.0, 423.5, 239.5))
        >>> lens["lens"], lens["shift_x"], lens["shift_y"]
        (18.0, 0.0, 0.0)
    """
    width, height = intrinsics.width, intrinsics.height
    longest = max(width, height)
    sensor = 36.0
    return {
        "lens": intrinsics.fx * sensor / width,
        "sensor_width": sensor,
        "sensor_fit": "HORIZONTAL",
        # Pixel centres sit at half-integers of Blender's image plane (ours at integers).
        "shift_x": (width / 2 - intrinsics.ppx - 0.5) / longest,
        "shift_y": (intrinsics.ppy + 0.5 - height / 2) / longest,
        "resolution": (width, height),
    }


def plane_points(capture, depth, registration, seed, *, max_points: int = 5000) -> np.ndarray:
    """The measured plane's points: (K, 3) float64, metres, project frame, at most max_points.

    The plane is grown again from the check's ``seed`` (the library's extraction, on the
    filtered ``depth``); its pixels are deprojected and carried into the project frame. Every
    k-th pixel is kept so a point object stays light (display only).
    """
    from fv_vision.extract import extract_frame

    mask = extract_frame(capture, tuple(seed), depth=depth).region.mask
    v, u = np.nonzero(mask)
    step = max(1, math.ceil(len(u) / max_points))
    u, v = u[::step], v[::step]
    camera = capture.intrinsics.deproject(u, v, depth[v, u])
    return registration.to_project(camera)


def model_from_file(ifc_file, path: str | os.PathLike):
    """A :class:`fv_bim.model.Model` around an already opened file (Bonsai's), not a copy."""
    import ifcopenshell.util.unit

    from fv_bim.model import Model

    unit = ifcopenshell.util.unit.get_project_unit(ifc_file, "LENGTHUNIT")
    name = ifcopenshell.util.unit.get_full_unit_name(unit) if unit is not None else "METRE"
    scale = ifcopenshell.util.unit.calculate_unit_scale(ifc_file)
    return Model(
        file=ifc_file, path=Path(path), schema=ifc_file.schema, unit_scale=scale, unit_name=name
    )


@dataclasses.dataclass
class Session:
    """One coordinator's check, step by step; each step calls the library once.

    model : :class:`fv_bim.model.Model`; capture : :class:`fv_vision.capture.Capture`;
    depth : (H, W) float64 metres, NaN = no data, the filtered capture; registration :
    camera → project; run : the last :class:`fv_bim.results.CheckRun`; traced, targets : the
    last planned points (``ElementPoints``, ``Targets``).
    """

    model: object = None
    capture: object = None
    depth: np.ndarray | None = None
    registration: object = None
    run: object = None
    traced: list = dataclasses.field(default_factory=list)
    targets: list = dataclasses.field(default_factory=list)
    annotated: bool = False

    def open_model(self, path: str | os.PathLike):
        from fv_bim.model import open_model

        return self.use_model(open_model(path))

    def use_model(self, model):
        """Start over on ``model`` (a new plan invalidates the registration and results)."""
        self.model, self.registration, self.run = model, None, None
        self.traced, self.targets, self.annotated = [], [], False
        return model

    def load_capture(self, path: str | os.PathLike):
        from fv_vision.capture import load_capture
        from fv_vision.filters import filter_capture

        capture = load_capture(path)
        self.capture, self.depth = capture, filter_capture(capture)
        self.registration = self.run = None
        return capture

    def register(
        self,
        stakes: str | os.PathLike | None,
        observations: str | os.PathLike,
        *,
        crs: str = "project",
        similarity: bool = False,
    ):
        """Register with surveyed ``stakes`` (a CSV; None: the model's IfcAnnotation stakes)."""
        from fv_bim.register import register
        from fv_bim.stakes import observe, read_observations, read_stakes, stakes_from_model
        from fv_vision.camera import sensor_for_device

        self._need("model", "capture")
        if stakes:
            surveyed = read_stakes(stakes, crs=crs, model=self.model)
        else:
            surveyed = stakes_from_model(self.model)
        sensor = sensor_for_device(self.capture.device)
        observed = observe(
            read_observations(observations), self.depth, self.capture.intrinsics, sensor=sensor
        )
        self.registration = register(observed, surveyed, similarity=similarity)
        self.run = None
        return self.registration

    def check(self, elements: Sequence[str], *, tolerance: float):
        from fv_bim.check import check_capture

        self._need("model", "capture", "registration")
        self.run = check_capture(
            self.model,
            self.capture,
            self.registration,
            elements=list(elements),
            tolerance=tolerance,
            depth=self.depth,
        )
        self.annotated = False
        return self.run

    def write_deviation(self) -> list:
        """FV_AsBuiltDeviation on each checked element of the model's own file, in memory."""
        from fv_bim.writeback import annotate

        self._need("run")
        psets = annotate(self.model, self.run.elements)
        self.annotated = True
        return psets

    def save_ifc(self, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
        """Write the model's file to a new ``path`` atomically (never the model's own file)."""
        from fv_vision.output import atomic_path, check_output_path

        self._need("model")
        guarded = (self.model.path, *inputs)
        out = check_output_path(path, inputs=guarded)
        with atomic_path(out, inputs=guarded) as tmp:
            self.model.file.write(str(tmp))
        return out

    def trace(self, elements: Sequence[str]) -> list:
        """D-READ points of ``elements`` (GlobalIds), as ``fv points`` traces them."""
        from fv_bim.dread import trace_element

        self._need("model")
        self.traced = [trace_element(self.model, self.model.by_guid(g)) for g in elements]
        return self.traced

    def target_points(self, elements: Sequence[str], *, spacing: float) -> list:
        """Robot targets of ``elements`` in the project frame, as ``fv targets`` makes them."""
        from fv_bim.targets import target_points

        self._need("model")
        self.targets = [
            target_points(self.model, self.model.by_guid(g), spacing=spacing) for g in elements
        ]
        return self.targets

    def _need(self, *steps: str) -> None:
        missing = {
            "model": "open the model",
            "capture": "load the capture",
            "registration": "register the capture with the stakes",
            "run": "run Check",
        }
        for step in steps:
            if getattr(self, step) is None:
                from fv_vision.errors import FvError

                raise FvError(f"{missing[step]} first.")
