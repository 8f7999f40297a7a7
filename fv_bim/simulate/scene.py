"""Building and rendering the scene of a simulation: the planned elements' seen faces as
prisms, moved as built, with the stakes as round targets.

Each member's seen face (its planar face parallel to the side of the element that faces the
camera) becomes a :class:`fv_vision.sim.FrameShape` extruded through the member's depth,
posed in the face's own 2-D frame (:class:`fv_bim.faces.FacePolygon` ``origin`` and
``axes``), moved by the moves (:func:`~fv_bim.simulate.moves.move_members`) and rendered by
:func:`fv_vision.sim.simulate_scene`. Example: :mod:`fv_bim.simulate`.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import shapely

from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.sim import FrameShape, SceneCapture, simulate_scene
from fv_vision.transforms import apply, invert

from ..dread import body_representation
from ..faces import FacePolygon, choose_side, face_polygon, frame_members, planar_faces
from ..georef import stakes_from_model
from ..model import Model
from .moves import Move, move_members
from .pose import CameraPose
from .result import SimulatedElement, SimulatedMember, Simulation

__all__ = ["simulate", "GRID"]

#: Grid (metres) of the union of as-built member faces in the element's plane.
GRID = 1e-7


class _PlannedElement(NamedTuple):
    """A requested element as planned: its entity, its members with a face toward the camera
    (planned poses), and its own seen face."""

    entity: object
    members: list[SimulatedMember]
    face: FacePolygon


def simulate(
    model: Model,
    elements: Sequence[str],
    camera: CameraPose,
    *,
    moves: Sequence[Move] = (),
    stakes: Mapping[str, np.ndarray] | None = None,
    markers: Mapping[str, int] | None = None,
) -> Simulation:
    """Render what ``camera`` sees of ``elements`` (GlobalIds of assemblies, elemented walls
    or members), moved by ``moves``, with ``stakes`` (name -> (3,) metres, project frame;
    default the model's IfcAnnotation stakes,
    :func:`fv_bim.georef.stakes_from_model`) as round targets; a stake named in ``markers``
    (name -> AprilTag 36h11 id) carries that tag instead, on a plate facing the camera, seen
    in the capture's infrared.

    Stakes that are not visible (outside the image, behind the camera or the frame, in the
    stereo shadow) are left out of the observations with a :class:`FvWarning` naming them.
    Raises :class:`ElementError` for an unknown GlobalId, an element without members with a
    body, or one not in view of the camera (saying where it projects); :class:`FvError` for
    a move of an element that is not simulated. Example: :mod:`fv_bim.simulate`.
    """
    if not isinstance(camera, CameraPose):
        raise FvError(f"camera is {type(camera).__name__}; expected a CameraPose.")
    if not elements:
        raise FvError("simulate: no elements given; expected at least one GlobalId.")
    stakes = dict(stakes_from_model(model) if stakes is None else stakes)
    if not stakes:
        raise FvError("simulate: no stakes given; expected at least one name -> (x, y, z).")
    eye = camera.matrix[:3, 3]
    planned = [_planned_element(model, guid, eye) for guid in dict.fromkeys(elements)]
    moves = tuple(moves)
    poses, motions = move_members(model, planned, moves)
    to_camera = camera.to_camera
    for element, element_poses in zip(planned, poses, strict=True):
        _check_in_view(element, element_poses, to_camera, camera)
    shapes = [m.shape for element in planned for m in element.members]
    local_to_camera = [to_camera @ pose for element_poses in poses for pose in element_poses]
    centres = apply(to_camera, np.array(list(stakes.values())))
    wall = _wall_distance(shapes, local_to_camera, centres, camera.background)
    scene = simulate_scene(
        list(zip(shapes, local_to_camera, strict=True)),
        targets=centres,
        target_radius=camera.stake_radius,
        markers=[None if markers is None else markers.get(name) for name in stakes],
        frames=camera.frames,
        intrinsics=camera.intrinsics,
        wall_distance=wall,
        noise=camera.noise,
        seed=camera.seed,
    )
    records = _records(planned, poses, motions, scene)
    observations, hidden = _observed(stakes, scene)
    for record in records:
        if record.pixels == 0:
            raise ElementError(
                f"{model.path.name}: {record.ifc_class} {record.global_id} is not in "
                "view of the camera: it is hidden behind other elements."
            )
    return Simulation(
        model_path=str(model.path),
        scene=scene,
        camera=camera,
        elements=records,
        moves=moves,
        stakes=stakes,
        observations=observations,
        hidden=hidden,
        wall_distance=wall,
    )


def _planned_element(model: Model, guid: str, eye: np.ndarray) -> _PlannedElement:
    """The element ``guid`` as planned, its seen face the side facing ``eye``."""
    entity = model.by_guid(guid)
    groups = planar_faces(model, entity)
    try:
        face = face_polygon(groups[choose_side(groups, seen_from=eye)])
    except ElementError:
        raise ElementError(
            f"{model.path.name}: {entity.is_a()} {guid} shows no face to the camera "
            f"at {eye.round(3).tolist()}."
        ) from None
    parts = [p for p in frame_members(model, entity) if body_representation(p) is not None]
    members = [m for m in (_member(model, part, face.normal) for part in parts) if m is not None]
    return _PlannedElement(entity, members, face)


def _member(model: Model, part, normal: np.ndarray) -> SimulatedMember | None:
    groups = planar_faces(model, part)
    best = max(groups, key=lambda group: float(group.normal @ normal))
    if best.normal @ normal <= 0:
        warnings.warn(
            f"{part.is_a()} {part.GlobalId} has no face toward the camera; left out.",
            FvWarning,
            stacklevel=3,
        )
        return None
    face = face_polygon(best)
    vertices = np.vstack([loop for group in groups for f in group.faces for loop in f.loops])
    depth = -float(((vertices - face.origin) @ face.normal).min())
    holes = tuple(np.asarray(ring.coords)[:-1] for ring in face.polygon.interiors)
    shape = FrameShape(
        part.Name or part.GlobalId,
        np.asarray(face.polygon.exterior.coords)[:-1],
        holes,
        board_depth=max(depth, 1e-6),
    )
    planned = _face_frame(face)
    return SimulatedMember(part.GlobalId, part.is_a(), part.Name, shape, planned, planned)


def _face_frame(face: FacePolygon) -> np.ndarray:
    """(4, 4) local -> project of the face's own 2-D frame (``origin``, ``axes``), local z
    along its outward normal (``axes[0] x axes[1] = normal``, so the frame is rigid)."""
    matrix = np.eye(4)
    matrix[:3, :3] = np.column_stack([face.axes[0], face.axes[1], face.normal])
    matrix[:3, 3] = face.origin
    matrix.setflags(write=False)
    return matrix


def _check_in_view(element: _PlannedElement, poses, to_camera, camera: CameraPose) -> None:
    entity = element.entity
    points = np.vstack(
        [
            loop
            for member, pose in zip(element.members, poses, strict=True)
            for loop in member.loops(to_camera @ pose)
        ]
    )
    cam = camera.intrinsics
    label = f"{entity.is_a()} {entity.GlobalId}" + (f" ({entity.Name})" if entity.Name else "")
    ahead = points[:, 2] > 1e-6
    if not ahead.any():
        raise ElementError(
            f"{label} is not in view of the camera: it lies behind it (camera z "
            f"{points[:, 2].min():.2f} to {points[:, 2].max():.2f} m)."
        )
    pixels = cam.project(points[ahead])
    low, high = pixels.min(axis=0), pixels.max(axis=0)
    inside = (
        (high[0] >= -0.5)
        & (low[0] < cam.width - 0.5)
        & (high[1] >= -0.5)
        & (low[1] < cam.height - 0.5)
    )
    if not inside:
        raise ElementError(
            f"{label} is not in view of the camera: its face projects to u {low[0]:.0f} to "
            f"{high[0]:.0f}, v {low[1]:.0f} to {high[1]:.0f}, outside the {cam.width}x{cam.height} "
            "image."
        )
    partly = (
        (not ahead.all())
        or (low[0] < -0.5)
        or (high[0] > cam.width - 0.5)
        or (low[1] < -0.5)
        or (high[1] > cam.height - 0.5)
    )
    if partly:
        warnings.warn(
            f"{label} is only partly in view of the camera (its face projects to u "
            f"{low[0]:.0f} to {high[0]:.0f}, v {low[1]:.0f} to {high[1]:.0f}).",
            FvWarning,
            stacklevel=3,
        )


def _wall_distance(shapes, poses, centres, background: float | None) -> float | None:
    if background is None:
        return None
    depths = [
        apply(pose, np.column_stack([ring, np.full(len(ring), z)]))[:, 2]
        for shape, pose in zip(shapes, poses, strict=True)
        for ring in shape.rings
        for z in (0.0, -shape.board_depth)
    ]
    ahead = centres[centres[:, 2] > 0, 2]
    farthest = max(float(np.max(np.concatenate([*depths, ahead]))), 0.0)
    return farthest + background


def _observed(stakes: dict, scene: SceneCapture) -> tuple[dict, dict]:
    """The visible stakes' pixels, and why each other stake is hidden (with a warning)."""
    observations, hidden = {}, {}
    for name, pixel, reason in zip(stakes, scene.target_pixels, scene.target_hidden, strict=True):
        if reason:
            hidden[name] = reason
        else:
            observations[name] = pixel
    if hidden:
        listed = "; ".join(f"{name} {reason}" for name, reason in hidden.items())
        warnings.warn(f"stakes not observed: {listed}.", FvWarning, stacklevel=3)
    return observations, hidden


def _records(planned, poses, motions, scene: SceneCapture) -> tuple[SimulatedElement, ...]:
    records, first = [], 0
    for element, element_poses, frame in zip(planned, poses, motions, strict=True):
        entity, members, face = element
        moved = tuple(
            dataclasses.replace(m, as_built=pose)
            for m, pose in zip(members, element_poses, strict=True)
        )
        pixels = sum(int(np.count_nonzero(scene.solid_mask(first + i))) for i in range(len(moved)))
        first += len(moved)
        records.append(
            SimulatedElement(
                global_id=entity.GlobalId,
                ifc_class=entity.is_a(),
                name=entity.Name,
                members=moved,
                planned_loops=(face.outer, *face.holes),
                as_built_loops=_as_built_face(face, moved, frame),
                normal=frame[:3, :3] @ face.normal,
                pixels=pixels,
            )
        )
    return tuple(records)


def _as_built_face(face: FacePolygon, members, motion: np.ndarray) -> tuple[np.ndarray, ...]:
    """The element's as-built face: ``face`` carried by ``motion`` when every member moved
    with the element (the loops keep the planned vertex order), else the union of the
    members' as-built faces in the plane ``motion`` puts ``face`` in, each loop starting at
    the vertex nearest the start of the planned loop it replaces."""
    planned = tuple(apply(motion, loop) for loop in (face.outer, *face.holes))
    if all(np.allclose(m.as_built, motion @ m.planned, rtol=0, atol=1e-12) for m in members):
        return planned
    back = invert(motion)
    pieces = []
    for member in members:
        rings = [face.to_plane(apply(back, loop)) for loop in member.loops(member.as_built)]
        pieces.append(shapely.Polygon(rings[0], rings[1:]))
    union = shapely.union_all(pieces, grid_size=GRID)
    polygons = [g for g in getattr(union, "geoms", [union]) if isinstance(g, shapely.Polygon)]
    polygon = shapely.geometry.polygon.orient(max(polygons, key=lambda p: p.area), sign=1.0)
    polygon = shapely.simplify(polygon, GRID)
    loops = [
        apply(motion, face.from_plane(np.asarray(ring.coords)[:-1]))
        for ring in (polygon.exterior, *polygon.interiors)
    ]
    return tuple(_start_near(loop, planned) for loop in loops)


def _start_near(loop: np.ndarray, planned: Sequence[np.ndarray]) -> np.ndarray:
    """``loop`` rolled to start at its vertex nearest the first vertex of the nearest loop."""
    nearest = min(planned, key=lambda ring: np.linalg.norm(ring.mean(axis=0) - loop.mean(axis=0)))
    return np.roll(loop, -int(np.argmin(np.linalg.norm(loop - nearest[0], axis=1))), axis=0)
