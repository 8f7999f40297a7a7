"""What the add-on does, without Blender: the panel's steps over the FrameVision library.

Bonsai's split. Each function here is a few lines of pseudocode that receives its *tools* as
arguments: a :class:`Plan` (where the model comes from — a standalone IFC file the add-on
opens, or Bonsai's live project — and which objects show its elements) and a :class:`Scene`
(the Blender objects the add-on makes: colours, outlines, points, the camera). ``tool.py``
implements both for Blender and Bonsai; the tests pass plain fakes. Nothing here imports
``bpy``, so all of it is tested where Blender is not installed.

The check's data is a :class:`Session`: the model, the capture and its filtered depth, the
registration, the last run and the last planned points, each step one call into ``fv_bim`` /
``fv_vision``.

Where the session lives. A session holds an ifcopenshell file, a capture of up to hundreds of
megabytes and the run's arrays, none of which a Blender property can store, so it is a runtime
object: one per scene, kept by ``tool.session(scene)`` under the scene's ``session_uid``
(stable across renames) while Blender runs, and dropped when a file is loaded or the add-on is
unregistered. What the panel draws is cached in the Scene's PropertyGroup instead (``props``),
so it is saved with the .blend and ``draw()`` never needs the session. This is the pattern of
Bonsai's own ``IfcStore``, which holds the open IFC file outside Blender's data for the same
reason.

Scene frame: Blender shows project coordinates (metres) minus a *scene origin*, because
Blender stores float32 (a model 1,000 km out would lose its millimetres). Without Bonsai the
origin is :func:`scene_origin` of the model; with Bonsai it is the false origin Bonsai chose,
a shift and a turn about the vertical, read from Bonsai's georeference settings
(``tool.bonsai_transform``, :func:`origin_transform`). Points always come from the library in
float64 and are moved into the scene frame with :func:`to_scene` before Blender sees them.

A live plan (Bonsai's project) is looked up again at every step (:func:`follow_plan`): Bonsai
replaces its file on Save As, revert and reload, and edits it in place. The check remembers what
it measured against (:func:`plan_snapshot`), so a write after the plan changed is refused
rather than put on elements the check did not see.

Example: the square sample frame checked from its capture.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> session = Session()
    >>> session.use_model(open_model(sample_path("square_extrusion.ifc"))).schema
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
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

__all__ = [
    "Plan",
    "Scene",
    "Session",
    "PointRow",
    "STATE_COLORS",
    "FAR",
    "CLOUD_POINTS",
    "open_plan",
    "place_plan",
    "follow_plan",
    "check_elements",
    "show_check",
    "show_registration",
    "clear_scene",
    "write_deviation",
    "save_ifc",
    "export_bcf",
    "export_as_built_targets",
    "export_cloud",
    "show_dread_points",
    "show_targets",
    "export_points",
    "export_targets",
    "chosen_elements",
    "with_parts",
    "element_states",
    "color_state",
    "plan_snapshot",
    "plan_changes",
    "scene_origin",
    "origin_transform",
    "describe_origin",
    "to_scene",
    "camera_pose",
    "camera_lens",
    "plane_points",
    "cloud_points",
    "stake_points",
]

#: RGBA, linear, for each of the library's states (``fv_bim.results.STATES``): within
#: tolerance green, near (up to twice) amber, beyond red, not checked grey.
STATE_COLORS = {
    "within": (0.05, 0.60, 0.10, 1.0),
    "near": (1.00, 0.45, 0.00, 1.0),
    "beyond": (0.80, 0.03, 0.03, 1.0),
    "unmeasured": (0.25, 0.35, 0.90, 1.0),
    "unchecked": (0.45, 0.45, 0.45, 1.0),
}
#: Beyond this distance from the project origin (metres) the scene gets its own origin:
#: float32 resolves about 0.06 mm at 1 km, 1 mm only up to about 16 km.
FAR = 1000.0
#: Most points of the capture shown as its cloud: enough to read the surfaces a coordinator
#: compares with the plan, few enough for a viewport that stays fluid (display only).
CLOUD_POINTS = 20000
#: A planned point that moved by more than this (metres) since the check is a changed plan:
#: far below any tolerance, far above float64 noise and a file's written precision.
PLAN_MOVED = 1e-6


class Plan(Protocol):
    """Where the model comes from and which objects show its elements.

    ``tool.StandalonePlan`` opens the IFC file itself and builds its objects;
    ``tool.BonsaiPlan`` takes Bonsai's live project and Bonsai's objects. ``live`` is True for
    Bonsai's: its objects' materials are the IFC's styles, so only their colour is changed, and
    its file is looked up at every step (:func:`follow_plan`).
    """

    live: bool

    def get_path(self) -> str:
        """The plan's IFC path now (what is never overwritten; Bonsai's moves on Save As)."""

    def get_label(self) -> str:
        """What the panel calls the plan: the file name, or "Bonsai project"."""

    def get_model(self):
        """The plan's :class:`fv_bim.model.Model` (opened, or Bonsai's own file as it is now;
        not a copy)."""

    def get_transform(self, model) -> np.ndarray:
        """(4, 4) float64 project → scene transform (metres) for ``model``."""

    def show(self, model, transform: np.ndarray) -> dict:
        """Make sure ``model``'s elements are shown; GlobalId → object."""

    def get_objects(self, model) -> dict:
        """GlobalId → the object showing each of ``model``'s elements."""

    def get_element(self, obj) -> str | None:
        """The GlobalId of the element behind ``obj``, or None."""

    def edit(self, name: str, action):
        """Run ``action()``, which edits the model's file, as one step the user can undo (with
        Bonsai: one of Bonsai's IFC transactions, so Bonsai's undo takes it back, marks the
        project as changed and reloads its panels); returns what ``action`` returns."""


class Scene(Protocol):
    """The Blender objects the add-on makes in the scene, and the scene's transform.

    Points and loops given to it are already in the scene frame (see :func:`to_scene`).
    Layers: "capture" (the registered cloud, the stakes and their residuals; cleared for each
    registration), "as-built" (outlines, plane points, camera; cleared for each check) and
    "points" (D-READ and target points; a point set replaces the one of the same name).
    """

    def get_transform(self) -> np.ndarray:
        """(4, 4) float64 project → scene (identity until a plan is placed)."""

    def set_transform(self, transform: np.ndarray) -> None: ...

    def color_objects(self, objects: dict, states: dict, *, materials: bool) -> None:
        """Colour each GlobalId's object by its state (missing: "unchecked"); with
        ``materials`` also give it the state's material. An object coloured before and not
        in ``objects`` gets its own colour back."""

    def show_colors(self) -> None:
        """Make object colours show in the 3D views (Bonsai's views colour by material),
        keeping the user's shading for :meth:`restore`."""

    def isolate(self, objects) -> None:
        """Hide ``objects``; those hidden before and not among them are shown again."""

    def has_surface(self, obj) -> bool:
        """Whether ``obj`` shows a surface its colour is seen on (not an Empty, not None)."""

    def restore(self) -> None:
        """Undo what the add-on did to the scene: objects get their own colours back, the
        views their shading, hidden objects show again, and the add-on's objects go."""

    def clear(self, layer: str) -> None: ...

    def show_outline(self, name: str, loops: Sequence[np.ndarray], *, state: str | None = None):
        """A closed wire per (K, 3) loop, in the "as-built" layer: the as-built colour, or
        the colour of ``state``."""

    def show_points(self, name: str, points: np.ndarray, *, kind: str):
        """A point object at (N, 3) ``points``; kind "plane" (in "as-built"), "cloud",
        "stake" or "observed" (in "capture"), "dread" or "target" (in "points")."""

    def show_labels(self, name: str, points: np.ndarray, texts: Sequence[str]):
        """A text at each of the (N, 3) ``points``, in the "capture" layer."""

    def show_camera(self, matrix: np.ndarray, lens: dict):
        """A camera at the (4, 4) world ``matrix`` with :func:`camera_lens`'s settings."""


class PointRow(NamedTuple):
    """One planned point as the panel lists it; ``trace`` for D-READ points only."""

    element: str
    member: str
    index: int
    label: str
    trace: str | None = None


# --- the panel's steps --------------------------------------------------------------------


def open_plan(session: Session, plan: Plan, scene: Scene) -> dict:
    """Start ``session`` on the plan's model and show it; GlobalId → object."""
    session.use_model(plan.get_model())
    return place_plan(session, plan, scene)


def place_plan(session: Session, plan: Plan, scene: Scene) -> dict:
    """Give the scene the plan's transform and show the session's model through it."""
    transform = plan.get_transform(session.model)
    scene.set_transform(transform)
    return plan.show(session.model, transform)


def follow_plan(session: Session, plan: Plan) -> None:
    """Put ``session`` on a live plan's file as it is now, before a step uses it.

    Bonsai replaces its file on Save As, revert and reload (an earlier file object takes edits
    that nobody saves) and edits it in place (placements an earlier step read may have moved),
    so its model is looked up again for every step; the capture, the registration and the
    results stay, and the results find their elements again by GlobalId. A plan the add-on
    opened itself is kept.
    """
    if plan.live and session.model is not None:
        session.model = plan.get_model()


def check_elements(
    session: Session,
    plan: Plan,
    scene: Scene,
    elements: Sequence[str],
    *,
    tolerance: float,
    isolate: bool = False,
):
    """Check ``elements`` (GlobalIds) against the plan and show the result."""
    run = session.check(elements, tolerance=tolerance)
    show_check(session, plan, scene, isolate=isolate)
    return run


def show_check(
    session: Session, plan: Plan, scene: Scene, *, plane: bool = True, isolate: bool = False
) -> dict:
    """Colour the plan by ``session.run``'s deviations; show the as-built outlines, the
    measured planes' points (with ``plane``) and the camera at the registered pose.

    The add-on's own objects are all coloured (grey: not checked); a live plan's checked
    objects only, the rest left as they were, and the views switched to object colours. With
    ``isolate`` the plan's unchecked objects are hidden instead. A checked element without a
    surface of its own (an assembly is an Empty in Bonsai) is marked by its planned outline in
    its state's colour.

    Returns {"outlines": [...], "markers": [...], "planes": [...], "camera": obj}.
    """
    session.need("run")
    run, transform = session.run, scene.get_transform()
    states = element_states(session.model, run)
    objects = plan.get_objects(session.model)
    checked = {g: obj for g, obj in objects.items() if states.get(g, "unchecked") != "unchecked"}
    scene.color_objects(checked if plan.live else objects, states, materials=not plan.live)
    if plan.live:
        scene.show_colors()
    scene.isolate([obj for g, obj in objects.items() if g not in checked] if isolate else [])
    scene.clear("as-built")
    shown = {"outlines": [], "markers": [], "planes": []}
    for check in run.elements:
        label = check.name or check.global_id
        loops = [to_scene(transform, loop) for loop in check.measured_loops]
        shown["outlines"].append(scene.show_outline(f"FV as-built {label}", loops))
        if not scene.has_surface(objects.get(check.global_id)):
            planned = [to_scene(transform, loop) for loop in check.planned_loops]
            shown["markers"].append(
                scene.show_outline(f"FV planned {label}", planned, state=states[check.global_id])
            )
        if plane and check.region is not None:
            points = plane_points(
                session.capture, session.depth, session.registration, check.region
            )
            shown["planes"].append(
                scene.show_points(f"FV plane {label}", to_scene(transform, points), kind="plane")
            )
    pose = transform @ camera_pose(session.registration)
    shown["camera"] = scene.show_camera(pose, camera_lens(session.capture.intrinsics))
    return shown


def show_registration(session: Session, scene: Scene, *, cloud: bool = True) -> dict:
    """Show the registered capture in project coordinates: its points as a cloud (with
    ``cloud``), each stake where it was surveyed and where the capture observed it, and a
    label with its residual (the registration's; "rejected" for a stake left out).

    Returns {"cloud": obj or None, "surveyed": obj, "observed": obj, "labels": [...]}.
    """
    session.need("registration")
    transform, registration = scene.get_transform(), session.registration
    scene.clear("capture")
    shown = {"cloud": None}
    if cloud:
        points = cloud_points(session.capture, session.depth, registration)
        shown["cloud"] = scene.show_points(
            "FV capture cloud", to_scene(transform, points), kind="cloud"
        )
    names, surveyed, observed = stake_points(session)
    shown["surveyed"] = scene.show_points(
        "FV stakes surveyed", to_scene(transform, surveyed), kind="stake"
    )
    shown["observed"] = scene.show_points(
        "FV stakes observed", to_scene(transform, observed), kind="observed"
    )
    texts = [
        f"{name} {1000 * registration.residuals[name]:.1f} mm"
        + (" rejected" if name in registration.rejected else "")
        for name in names
    ]
    shown["labels"] = scene.show_labels("FV stake", to_scene(transform, surveyed), texts)
    return shown


def clear_scene(scene: Scene) -> None:
    """Take the check's display away: objects get their own colours back, the views the
    user's shading, hidden objects show again and the add-on's objects go (the plan and the
    session stay)."""
    scene.restore()


def write_deviation(session: Session, plan: Plan) -> list:
    """``FV_AsBuiltDeviation`` on each checked element of the plan's file, as one undoable
    edit of the plan (:meth:`Plan.edit`). Refused (:class:`FvError`) when the plan changed
    since the check, before the edit begins (Bonsai would count an edit that fails as a
    change to save)."""
    from fv_vision.errors import FvError

    session.need("run")
    changed = session.plan_changes()
    if changed:
        listed = ", ".join(changed[:3]) + (
            f" and {len(changed) - 3} more" if len(changed) > 3 else ""
        )
        raise FvError(
            f"the plan changed since the check ({listed}: moved, reshaped or removed); "
            "run Check again before writing its results."
        )
    return plan.edit("fv.write_deviation", session.write_deviation)


def save_ifc(session: Session, plan: Plan, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """Write the plan's file, with what was written on it, to a new IFC at ``path``; never the
    plan's own file (Bonsai's open project is saved by Bonsai) nor one of ``inputs``."""
    from fv_vision.errors import OutputError

    project = plan.get_path()
    if plan.live and project and Path(path).resolve() == Path(project).resolve():
        raise OutputError(
            f"{path}: is Bonsai's open project; save it with Bonsai's own Save, and give Save "
            "IFC As a new file."
        )
    return session.save_ifc(path, inputs=_guarded(plan, inputs))


def _guarded(plan: Plan, inputs: tuple, *extra) -> tuple:
    """What an export may not write over: the panel's ``inputs``, the plan's own file and any
    ``extra`` file the export reads."""
    return (*inputs, *(p for p in (plan.get_path(), *extra) if p))


def export_bcf(
    session: Session,
    plan: Plan,
    path: str | os.PathLike,
    *,
    version: str = "2.1",
    inputs: tuple = (),
) -> list:
    """The last check's BCF topics at ``path``, as ``fv check --bcf`` writes them
    (:func:`fv_bim.bcf_export.write_bcf`), referring to the plan's file; never over the plan's
    own file nor one of ``inputs``. Returns the topics written."""
    from fv_bim.bcf_export import write_bcf

    session.need("run")
    project = plan.get_path()
    return write_bcf(
        session.run,
        path,
        model=session.model,
        intrinsics=session.capture.intrinsics if session.capture is not None else None,
        version=version,
        ifc_name=Path(project).name if project else None,
        inputs=_guarded(plan, inputs),
    )


def export_as_built_targets(
    session: Session,
    plan: Plan,
    path: str | os.PathLike,
    *,
    frame: str = "project",
    robot_base: str | os.PathLike | None = None,
    inputs: tuple = (),
):
    """The last check's as-built robot targets (:func:`fv_bim.targets.as_built_targets`) as
    the targets JSON ``fv check --targets`` writes, at ``path``, atomically; never over the
    plan's own file, the robot base file nor one of ``inputs``. Returns the ``Targets``.

    ``frame``: "project", "camera" (the check's registration) or "robot" (through
    ``robot_base``, a JSON file with the robot base -> project 4x4, a plain list or
    ``{"matrix": ...}``, as ``fv check --robot-base`` reads it).
    """
    from fv_bim.register import read_transform
    from fv_bim.targets import as_built_targets, targets_json
    from fv_vision.errors import FvError
    from fv_vision.output import check_output_path, write_json

    session.need("run")
    if frame == "robot" and not robot_base:
        raise FvError("the robot frame needs the robot base file (robot base -> project 4x4).")
    guarded = _guarded(plan, inputs, robot_base)
    check_output_path(path, inputs=guarded)  # before reading the base, not after
    run = session.run
    base = read_transform(robot_base).matrix if frame == "robot" else None
    transform = {"project": None, "camera": run.registration.matrix}.get(frame, base)
    aims = as_built_targets(run, transform=transform, frame=frame)
    write_json(path, targets_json(aims, file=run.model_path), inputs=guarded)
    return aims


def export_cloud(
    session: Session,
    plan: Plan,
    path: str | os.PathLike,
    *,
    regions: bool = False,
    inputs: tuple = (),
):
    """The registered capture as a point cloud in project coordinates (metres) at ``path``:
    .las, .laz or .ply by its suffix, as ``fv export-cloud`` writes it
    (:func:`fv_vision.cloud.capture_cloud` on the session's filtered depth,
    :func:`fv_vision.cloud_write.write_cloud`), atomically; never over the plan's own file nor
    one of ``inputs``. With ``regions`` only the pixels of the planes the last check grew
    (each checked element's ``region``). Returns the ``PointCloud`` written."""
    from fv_vision.cloud import capture_cloud
    from fv_vision.cloud_write import check_cloud_path, write_cloud

    session.need("registration")
    guarded = _guarded(plan, inputs)
    check_cloud_path(path, inputs=guarded)  # before the work, not after it
    mask = _measured_regions(session) if regions else None
    cloud = capture_cloud(
        session.capture, depth=session.depth, transform=session.registration.matrix, mask=mask
    )
    write_cloud(cloud, path, inputs=guarded)
    return cloud


def _measured_regions(session: Session) -> np.ndarray:
    """(H, W) bool: the union of the last check's grown regions; refused when it has none."""
    from fv_vision.errors import FvError

    session.need("run")
    masks = [c.region for c in session.run.all_checks if c.region is not None]
    if not masks:
        raise FvError(
            "the last check measured no region (nothing was seen); export the whole capture."
        )
    return np.logical_or.reduce(masks)


def show_dread_points(session: Session, scene: Scene, elements: Sequence[str]) -> list[PointRow]:
    """Trace the D-READ points of ``elements`` (an assembly: its parts) and show them;
    returns the panel's rows, one per point."""
    traced = session.trace(with_parts(session.model, elements))
    points = _stack([e.points for e in traced])
    scene.show_points("FV D-READ points", to_scene(scene.get_transform(), points), kind="dread")
    return [
        PointRow(
            element.global_id,
            element.name or "",
            index,
            f"{element.name or element.global_id} #{index}",
            " < ".join(f"#{step} {kind}" for step, kind in chain),
        )
        for element in traced
        for index, chain in enumerate(element.traces)
    ]


def show_targets(
    session: Session, scene: Scene, elements: Sequence[str], *, spacing: float
) -> list[PointRow]:
    """Lay out robot targets along the members of ``elements`` (frames) and show them;
    returns the panel's rows, one per target."""
    found = session.target_points(elements, spacing=spacing)
    points = _stack([t.positions for t in found])
    scene.show_points("FV targets", to_scene(scene.get_transform(), points), kind="target")
    return [
        PointRow(
            targets.element,
            point.name or point.member,
            point.index,
            f"{point.name or point.member} #{point.index}",
        )
        for targets in found
        for point in targets.points
    ]


def export_points(session: Session, path: str | os.PathLike) -> Path:
    """Write the shown D-READ points as ``fv points`` does: CSV for a .csv path, else JSON."""
    from fv_bim.dread import points_csv, points_json
    from fv_vision.output import write_json_arrays, write_text

    session.need("traced")
    guarded = (session.model.path,)
    if str(path).lower().endswith(".csv"):
        return write_text(path, points_csv(session.traced), inputs=guarded)
    return write_json_arrays(path, points_json(session.model, session.traced, []), inputs=guarded)


def export_targets(session: Session, path: str | os.PathLike) -> Path:
    """Write the shown targets as ``fv targets`` does: CSV for a .csv path, else JSON (one
    frame's object, or a list of them)."""
    from fv_bim.targets import targets_csv, targets_json
    from fv_vision.output import write_json, write_text

    session.need("targets")
    guarded = (session.model.path,)
    if str(path).lower().endswith(".csv"):
        return write_text(path, targets_csv(session.targets), inputs=guarded)
    payload = [targets_json(t, file=str(session.model.path)) for t in session.targets]
    return write_json(path, payload[0] if len(payload) == 1 else payload, inputs=guarded)


def chosen_elements(plan: Plan, typed: str, selected: Sequence, active) -> list[str]:
    """GlobalIds to work on: the ``typed`` GlobalId(s) (space- or comma-separated), else the
    ``selected`` objects' elements, else the ``active`` object's.

    Example:
        >>> chosen_elements(None, "2wm$rOUkDVYxf97ugwTJKF, 0phgXNje1PWPPAgyrtMffC", [], None)
        ['2wm$rOUkDVYxf97ugwTJKF', '0phgXNje1PWPPAgyrtMffC']
    """
    typed_ids = typed.replace(",", " ").split()
    if typed_ids:
        return typed_ids
    chosen = [plan.get_element(obj) for obj in selected]
    if not any(chosen):
        chosen = [plan.get_element(active)]
    return list(dict.fromkeys(g for g in chosen if g))


# --- the library's results, for the scene -------------------------------------------------


def with_parts(model, global_ids: Sequence[str]) -> list[str]:
    """Each element's parts whose bodies make it (``fv_bim.faces.frame_members``: an
    assembly's members, a member itself), in order, each once."""
    from fv_bim.faces import frame_members

    chosen = []
    for global_id in global_ids:
        parts = frame_members(model, model.by_guid(global_id))
        chosen += [part.GlobalId for part in parts] or [global_id]
    return list(dict.fromkeys(chosen))


def element_states(model, run) -> dict[str, str]:
    """GlobalId → state (``fv_bim.results.STATES``) for every product of ``model``.

    An element checked itself (an assembly, a measured member) takes its own state
    (:func:`color_state`); a part of a checked assembly that was not measured on its own takes
    the assembly's; the rest is "unchecked".
    """
    from fv_bim.model import wholes_of

    own = {c.global_id: color_state(c.deviation) for c in run.all_checks}
    states = {}
    for product in model.file.by_type("IfcProduct"):
        inherited = (own.get(w.GlobalId) for w in (product, *wholes_of(product)))
        states[product.GlobalId] = next((s for s in inherited if s is not None), "unchecked")
    return states


def color_state(deviation) -> str:
    """The state an element is coloured by: the deviation's own, except that a verdict the
    uncertainty leaves open (INCONCLUSIVE) reads as "near" — neither passed nor failed.

    Example:
        >>> from types import SimpleNamespace as D
        >>> color_state(D(state="within", verdict="PASS")), color_state(
        ...     D(state="within", verdict="INCONCLUSIVE"))
        ('within', 'near')
    """
    return "near" if deviation.verdict == "INCONCLUSIVE" else deviation.state


def plan_snapshot(model, global_ids: Sequence[str]) -> dict:
    """What a check of ``global_ids`` measured against, to tell later whether the plan moved
    under its results: GlobalId → (placement (4, 4), planned points (N, 3)), float64, metres,
    project frame, for each element and each of its parts (``fv_bim.dread`` points; none for
    an element without a body of its own, such as an assembly)."""
    return {
        g: _planned(model, g) for g in dict.fromkeys([*global_ids, *with_parts(model, global_ids)])
    }


def plan_changes(model, snapshot: dict) -> list[str]:
    """The elements of ``snapshot`` (:func:`plan_snapshot`) that ``model`` no longer has, or
    has moved or reshaped by more than :data:`PLAN_MOVED`: their names (else GlobalIds)."""
    changed = []
    for global_id, (placement, points) in snapshot.items():
        now = _planned(model, global_id)
        if (
            now is None
            or now[1].shape != points.shape
            or np.abs(now[0] - placement).max() > PLAN_MOVED
            or (len(points) and np.abs(now[1] - points).max() > PLAN_MOVED)
        ):
            element = _element(model, global_id)
            changed.append((element is not None and element.Name) or global_id)
    return changed


def _planned(model, global_id: str):
    from fv_bim.dread import body_representation, trace_element
    from fv_bim.model import placement_matrix
    from fv_vision.errors import ElementError

    element = _element(model, global_id)
    if element is None:
        return None
    points = np.zeros((0, 3))
    if body_representation(element) is not None:
        try:
            points = trace_element(model, element).points
        except ElementError:  # a part no check measures (its body untraceable): placement only
            pass
    return placement_matrix(model, element), points


def _element(model, global_id: str):
    from fv_vision.errors import ElementError

    try:
        return model.by_guid(global_id)
    except ElementError:
        return None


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


def origin_transform(origin: np.ndarray, x_axis: Sequence[float] = (1.0, 0.0)) -> np.ndarray:
    """(4, 4) project → scene for a scene origin at ``origin`` ((3,), metres, project frame)
    whose x axis points along ``x_axis`` (the project's (x, y) of that direction; a turn
    about the vertical, as Bonsai's false origin has: ``blender_x_axis_abscissa``,
    ``..._ordinate``). The default x axis is the project's own: a translation by -origin.

    Example: a scene origin 100 m east, its x axis the project's north.

        >>> transform = origin_transform([100.0, 0.0, 2.0], (0.0, 1.0))
        >>> to_scene(transform, [100.0, 1.0, 2.0]).round(12).tolist()
        [1.0, 0.0, 0.0]
        >>> origin_transform([100.0, 0.0, 2.0])[:3, 3].tolist()
        [-100.0, 0.0, -2.0]
    """
    from fv_vision.errors import FvError

    length = math.hypot(*x_axis)
    if not (math.isfinite(length) and length > 0):
        raise FvError(f"the scene's x axis is {tuple(x_axis)}; expected a non-zero direction.")
    cos, sin = x_axis[0] / length, x_axis[1] / length
    turn = np.array(((cos, sin, 0.0), (-sin, cos, 0.0), (0.0, 0.0, 1.0)))  # project → scene
    transform = np.eye(4)
    transform[:3, :3] = turn
    transform[:3, 3] = -turn @ np.asarray(origin, np.float64)
    return transform


def describe_origin(transform: np.ndarray) -> str:
    """Where the scene's origin is, in project coordinates (metres), and how its axes turn.

    Example:
        >>> describe_origin(origin_transform([100.0, 0.0, 2.0], (0.0, 1.0)))
        'scene origin at project [100.0, 0.0, 2.0] m, turned 90° about the vertical'
    """
    inverse = np.linalg.inv(transform)
    origin = (inverse[:3, 3].round(3) + 0.0).tolist()  # + 0.0: no "-0.0"
    turn = math.degrees(math.atan2(inverse[1, 0], inverse[0, 0]))
    turned = f", turned {turn:.6g}° about the vertical" if abs(turn) > 1e-9 else ""
    return f"scene origin at project {origin} m{turned}"


def to_scene(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 3) project-frame points (metres) → scene frame through ``transform`` (4, 4)."""
    from fv_vision.transforms import apply

    return apply(transform, points)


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


def plane_points(capture, depth, registration, region, *, max_points: int = 5000) -> np.ndarray:
    """The measured plane's points: (K, 3) float64, metres, project frame, at most max_points.

    ``region`` is the check's grown region ((H, W) bool, ``ElementCheck.region``): its pixels
    on the filtered ``depth`` are deprojected and carried into the project frame, no plane
    grown again. Every k-th pixel is kept so a point object stays light (display only).
    """
    v, u = np.nonzero(region)
    step = max(1, math.ceil(len(u) / max_points))
    u, v = u[::step], v[::step]
    camera = capture.intrinsics.deproject(u, v, depth[v, u])
    return registration.to_project(camera)


def cloud_points(capture, depth, registration, *, max_points: int = CLOUD_POINTS) -> np.ndarray:
    """The capture as a point cloud: every pixel with depth, deprojected from the filtered
    ``depth`` ((H, W) float64, metres, NaN = no data) and carried into the project frame;
    (K, 3) float64, metres, at most ``max_points`` (every k-th pixel kept: display only)."""
    return plane_points(capture, depth, registration, np.isfinite(depth), max_points=max_points)


def stake_points(session: Session) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The registered stakes: (names, surveyed, observed), each (N, 3) float64, metres, project
    frame, for the stakes both surveyed and observed. ``surveyed`` is what the registration
    fitted to (the stakes CSV or the model's stake annotations); ``observed`` is each stake as
    the capture saw it (a pixel with its depth, or a tag's point) carried through the
    registration, so the distance between the two is the stake's residual."""
    session.need("registration")
    stakes = session.registration.stakes
    names = list(stakes)
    observed = session.registration.to_project(_stack([stakes[n][0] for n in names]))
    return names, _stack([stakes[n][1] for n in names]), observed


def _stack(arrays) -> np.ndarray:
    return np.vstack(
        [np.asarray(a, np.float64).reshape(-1, 3) for a in arrays] or [np.zeros((0, 3))]
    )


@dataclasses.dataclass
class Session:
    """One coordinator's check, step by step; each step calls the library once.

    model : :class:`fv_bim.model.Model`; capture : :class:`fv_vision.capture.Capture`;
    depth : (H, W) float64 metres, NaN = no data, the filtered capture; registration :
    camera → project; run : the last :class:`fv_bim.results.CheckRun`; traced, targets : the
    last planned points (``ElementPoints``, ``Targets``).

    checked_plan : what the run measured against (:func:`plan_snapshot`; None for a run made
    elsewhere); run_token : names the run, so the panel can tell whether what it lists is it.
    """

    model: object = None
    capture: object = None
    depth: np.ndarray | None = None
    registration: object = None
    run: object = None
    traced: list = dataclasses.field(default_factory=list)
    targets: list = dataclasses.field(default_factory=list)
    checked_plan: dict | None = None
    run_token: str = ""

    def use_model(self, model):
        """Start over on ``model`` (a new plan invalidates the registration and results)."""
        self.model, self.registration = model, None
        self.traced, self.targets = [], []
        self.forget_run()
        return model

    def forget_run(self) -> None:
        """Drop the results (a new registration or capture, or a check the user undid)."""
        self.run, self.checked_plan, self.run_token = None, None, ""

    def load_capture(self, path: str | os.PathLike):
        from fv_vision.capture import load_capture
        from fv_vision.filters import filter_capture

        capture = load_capture(path)
        self.capture, self.depth = capture, filter_capture(capture)
        self.registration = None
        self.forget_run()
        return capture

    def register(
        self,
        stakes: str | os.PathLike | None,
        observations: str | os.PathLike,
        *,
        crs: str = "project",
        similarity: bool = False,
    ):
        """Register with surveyed ``stakes`` (a CSV; None: the model's IfcAnnotation stakes),
        as ``fv check`` does (``fv_bim.register.register_capture``)."""
        from fv_bim.register import register_capture

        self.need("model", "capture")
        self.registration = register_capture(
            self.model,
            self.capture,
            obs_path=observations,
            stakes_path=stakes,
            stakes_crs=crs,
            depth=self.depth,
            similarity=similarity,
        )
        self.forget_run()
        return self.registration

    def check(self, elements: Sequence[str], *, tolerance: float):
        from fv_bim.check import check_capture

        self.need("model", "capture", "registration")
        self.forget_run()  # a check that fails leaves no results of an earlier one to write
        self.run = check_capture(
            self.model,
            self.capture,
            self.registration,
            elements=list(elements),
            tolerance=tolerance,
            depth=self.depth,
        )
        self.checked_plan = plan_snapshot(self.model, [c.global_id for c in self.run.all_checks])
        self.run_token = uuid.uuid4().hex
        return self.run

    def write_deviation(self) -> list:
        """FV_AsBuiltDeviation on each checked element of the model's file, in memory, found
        by GlobalId (:func:`write_deviation` first refuses a plan that changed)."""
        from fv_bim.writeback import annotate

        self.need("run")
        return annotate(self.model, self.run.elements)

    def plan_changes(self) -> list[str]:
        """The checked elements the model has moved, reshaped or lost since the check
        (:func:`plan_changes`); none for a run made elsewhere."""
        return plan_changes(self.model, self.checked_plan) if self.checked_plan else []

    def save_ifc(self, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
        """Write the model's file to a new ``path`` atomically (never the model's own file),
        as ``fv check`` writes its IFC (:func:`fv_bim.writeback.write_ifc`)."""
        from fv_bim.writeback import write_ifc

        self.need("model")
        return write_ifc(self.model, path, inputs=inputs)

    def trace(self, elements: Sequence[str]) -> list:
        """D-READ points of ``elements`` (GlobalIds), as ``fv points`` traces them."""
        from fv_bim.dread import trace_element

        self.need("model")
        self.traced = [trace_element(self.model, self.model.by_guid(g)) for g in elements]
        return self.traced

    def target_points(self, elements: Sequence[str], *, spacing: float) -> list:
        """Robot targets of ``elements`` in the project frame, as ``fv targets`` makes them."""
        from fv_bim.targets import target_points

        self.need("model")
        self.targets = [
            target_points(self.model, self.model.by_guid(g), spacing=spacing) for g in elements
        ]
        return self.targets

    def need(self, *steps: str) -> None:
        """Refuse (:class:`FvError`, naming the step to do first) unless ``steps`` are done."""
        missing = {
            "model": "open the model",
            "capture": "load the capture",
            "registration": "register the capture with the stakes",
            "run": "run Check",
            "traced": "show D-READ points",
            "targets": "show target points",
        }
        for step in steps:
            if not _done(getattr(self, step)):
                from fv_vision.errors import FvError

                raise FvError(f"{missing[step]} first.")


def _done(value) -> bool:
    return bool(value) if isinstance(value, list) else value is not None
