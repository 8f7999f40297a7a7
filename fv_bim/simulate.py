"""Simulated captures of planned IFC elements, moved by an injected as-built deviation.

What the camera would see of a frame built slightly wrong: each member's seen face (the
member's planar face parallel to the side of the frame that faces the camera) becomes a
:class:`fv_vision.sim.FrameShape` extruded through the member's depth, is moved by the
deviation (the whole assembly, or one member), and is rendered with the surveyed stakes as
round targets by :func:`fv_vision.sim.simulate_scene`. The result carries its truth: the
planned and as-built faces in the project and camera frames, and where each stake appears
in the image (the observations ``fv register`` and ``fv check`` read).

Frames: the camera pose is camera -> project, (4, 4) float64, metres (camera frame as
librealsense: x right, y down, z forward). A member's local frame has its seen face at
z = 0, local x and y in the face (:class:`fv_bim.faces.FacePolygon` ``axes``) and z along
the face's outward normal; its pose is local -> project.

Deviation (``DEV.json``): ``{"moves": [{"element": GUID, "shift": [dx, dy, dz],
"rotate_deg": a, "axis": [ax, ay, az]}]}``, metres and degrees, project frame. A move turns
the element by ``rotate_deg`` about ``axis`` (default: its seen face's normal, a turn in the
face's plane) through the centroid of its seen face, then shifts it; moves apply in order,
each about the centroid where the earlier moves left the element.

Example: the sample square frame seen from 1.5 m, shifted 10 mm along project x.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> model = open_model(sample_path("square_extrusion.ifc"))
    >>> frame = "2wm$rOUkDVYxf97ugwTJKF"
    >>> camera = CameraPose(camera_facing(model, frame, distance=1.5), width=212, height=120,
    ...                     frames=1, noise=False)
    >>> run = simulate(model, [frame], camera, moves=[Move(frame, shift=(0.01, 0, 0))])
    >>> [len(element.members) for element in run.elements]
    [4]
    >>> shift = run.elements[0].as_built_loops[0] - run.elements[0].planned_loops[0]
    >>> shift.mean(axis=0).round(6).tolist()
    [0.01, 0.0, 0.0]
    >>> sorted(run.observations)
    ['S1', 'S2', 'S3', 'S4', 'S5']
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import shapely

from fv_vision.capture import save_capture
from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.output import check_output_path, write_json, write_text
from fv_vision.sim import STAKE_RADIUS, FrameShape, SceneCapture, d455_intrinsics, simulate_scene
from fv_vision.transforms import check_transform

from .dread import body_representation
from .faces import FacePolygon, choose_side, face_polygon, frame_face, frame_members, planar_faces
from .model import Model
from .stakes import stakes_from_model

__all__ = [
    "CameraPose",
    "Move",
    "SimulatedMember",
    "SimulatedElement",
    "Simulation",
    "read_camera",
    "read_deviation",
    "look_at",
    "camera_facing",
    "simulate",
    "write_simulation",
]

#: Grid (metres) of the union of as-built member faces in the element's plane.
GRID = 1e-7
_UP = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass(frozen=True, eq=False)
class CameraPose:
    """Where the simulated camera stands and how it records.

    matrix : (4, 4) float64, camera -> project, metres, rigid. width, height : pixels of a
    D455-like depth stream (:func:`fv_vision.sim.d455_intrinsics`). frames, seed, noise : as
    :func:`fv_vision.sim.simulate_scene`. background : metres from the farthest element or
    stake to a fronto-parallel wall behind them (None: no wall). stake_radius : metres, the
    round targets drawn at the stakes (keep them a few pixels across for a robust
    observation: 3 cm is 4 px at 3 m on 848 x 480).
    """

    matrix: np.ndarray
    width: int = 848
    height: int = 480
    frames: int = 30
    seed: int = 0
    noise: bool = True
    background: float | None = 1.0
    stake_radius: float = STAKE_RADIUS

    def __post_init__(self) -> None:
        object.__setattr__(self, "matrix", _rigid(self.matrix, "camera pose matrix"))

    @property
    def intrinsics(self):
        """The depth stream's :class:`~fv_vision.camera.Intrinsics`."""
        return d455_intrinsics(self.width, self.height)

    @property
    def to_camera(self) -> np.ndarray:
        """(4, 4) float64, project -> camera."""
        return np.linalg.inv(self.matrix)

    def to_json(self) -> dict:
        return {
            "matrix": self.matrix.tolist(),
            "width": self.width,
            "height": self.height,
            "frames": self.frames,
            "seed": self.seed,
            "noise": self.noise,
            "background": self.background,
            "stake_radius": self.stake_radius,
            "intrinsics": self.intrinsics.to_dict(),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class Move:
    """One injected as-built deviation of an element (an assembly or one member).

    shift : (3,) metres, project frame. rotate_deg : degrees about ``axis`` ((3,) project
    frame, any length; None: the element's seen-face normal) through the seen face's centroid.
    """

    element: str
    shift: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    rotate_deg: float = 0.0
    axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "shift", _vector(self.shift, f"move of {self.element}: shift"))
        if not math.isfinite(float(self.rotate_deg)):
            raise FvError(
                f"move of {self.element}: rotate_deg {self.rotate_deg}; expected degrees."
            )
        object.__setattr__(self, "rotate_deg", float(self.rotate_deg))
        if self.axis is not None:
            axis = _vector(self.axis, f"move of {self.element}: axis")
            if not np.linalg.norm(axis) > 0:
                raise FvError(f"move of {self.element}: axis is zero; expected a direction.")
            object.__setattr__(self, "axis", axis / np.linalg.norm(axis))

    def matrix(self, centre: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """(4, 4) float64 project -> project: the turn about ``centre``, then the shift."""
        axis = self.axis if self.axis is not None else normal
        turn = np.eye(4)
        turn[:3, :3] = _rotation(axis, math.radians(self.rotate_deg))
        turn[:3, 3] = centre - turn[:3, :3] @ centre + self.shift
        return turn

    def to_json(self) -> dict:
        axis = None if self.axis is None else self.axis.tolist()
        return {
            "element": self.element,
            "shift": self.shift.tolist(),
            "rotate_deg": self.rotate_deg,
            "axis": axis,
        }


@dataclasses.dataclass(frozen=True, eq=False)
class SimulatedMember:
    """One rendered member: its seen face as a prism, planned and as built.

    shape : the seen face in the member's local 2-D frame, extruded by the member's depth
    along the face normal. planned, as_built : (4, 4) float64, local -> project.
    """

    global_id: str
    ifc_class: str
    name: str | None
    shape: FrameShape
    planned: np.ndarray
    as_built: np.ndarray

    def loops(self, pose: np.ndarray) -> tuple[np.ndarray, ...]:
        """The seen face's loops (outer first), each (K, 3) float64, through ``pose``
        (local -> the frame wanted: ``planned``, ``as_built`` or camera)."""
        return tuple(_apply(pose, _lift(ring)) for ring in self.shape.rings)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) the as-built seen face's area centroid, metres, project frame."""
        return _apply(self.as_built, _lift(np.array(self.shape.polygon.centroid.coords)))[0]


@dataclasses.dataclass(frozen=True, eq=False)
class SimulatedElement:
    """One requested element: its members and its seen face, planned and as built.

    planned_loops, as_built_loops : outer loop then holes, each (K, 3) float64, metres,
    project frame. The as-built face is the union of the members' as-built faces in the
    plane the element's own moves put its planned face in (members moved out of that plane
    are projected onto it). pixels : how many depth pixels see the members' seen faces.
    """

    global_id: str
    ifc_class: str
    name: str | None
    members: tuple[SimulatedMember, ...]
    planned_loops: tuple[np.ndarray, ...]
    as_built_loops: tuple[np.ndarray, ...]
    normal: np.ndarray
    pixels: int = 0


@dataclasses.dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated capture of planned elements, with its truth.

    scene : the render (:class:`fv_vision.sim.SceneCapture`; solid i is the i-th member over
    all elements in order, target k the k-th stake in ``stakes`` order). stakes : name ->
    (3,) metres, project frame. observations : name -> (2,) (u, v) pixels of the visible
    stakes. hidden : name -> why a stake is not observed.
    """

    model_path: str
    scene: SceneCapture
    camera: CameraPose
    elements: tuple[SimulatedElement, ...]
    moves: tuple[Move, ...]
    stakes: dict[str, np.ndarray]
    observations: dict[str, np.ndarray]
    hidden: dict[str, str]
    wall_distance: float | None

    def observations_csv(self) -> str:
        """DESIGN.md's observations CSV, ``name,u,v``, pixels to 1e-4."""
        rows = ["name,u,v"] + [
            f"{name},{u:.4f},{v:.4f}" for name, (u, v) in self.observations.items()
        ]
        return "\n".join(rows) + "\n"

    def truth_json(self) -> dict:
        """The truth: camera, moves, per element and member the planned and as-built faces in
        the project and camera frames, and each stake with its pixel. Metres."""
        to_camera = self.camera.to_camera
        stakes = []
        for k, (name, point) in enumerate(self.stakes.items()):
            seen = name in self.observations
            stakes.append(
                {
                    "name": name,
                    "project": point.tolist(),
                    "camera": self.scene.targets[k].tolist(),
                    "pixel": self.observations[name].tolist() if seen else None,
                    "visible": seen,
                    "reason": self.hidden.get(name, ""),
                }
            )
        return {
            "model": self.model_path,
            "units": "m",
            "camera": self.camera.to_json(),
            "wall_distance": self.wall_distance,
            "moves": [move.to_json() for move in self.moves],
            "elements": [_element_json(element, to_camera) for element in self.elements],
            "stakes": stakes,
        }


def _element_json(element: SimulatedElement, to_camera: np.ndarray) -> dict:
    return {
        "global_id": element.global_id,
        "ifc_class": element.ifc_class,
        "name": element.name,
        "pixels": element.pixels,
        "planned": _loops_json(element.planned_loops, to_camera),
        "as_built": _loops_json(element.as_built_loops, to_camera),
        "members": [
            {
                "global_id": member.global_id,
                "ifc_class": member.ifc_class,
                "name": member.name,
                "depth": member.shape.board_depth,
                "planned": _loops_json(member.loops(member.planned), to_camera),
                "as_built": _loops_json(member.loops(member.as_built), to_camera),
                "pose": (to_camera @ member.as_built).tolist(),
            }
            for member in element.members
        ],
    }


def _loops_json(loops: Sequence[np.ndarray], to_camera: np.ndarray) -> dict:
    def frame(matrix):
        rings = [_apply(matrix, loop).tolist() for loop in loops]
        return {"outer": rings[0], "holes": rings[1:]}

    return {"project": frame(np.eye(4)), "camera": frame(to_camera)}


# --- reading the inputs -----------------------------------------------------------------------


def read_camera(path: str | os.PathLike) -> CameraPose:
    """A camera pose JSON: ``{"matrix": 4x4 camera -> project}`` or ``{"eye": [x, y, z],
    "target": [x, y, z], "up": [0, 0, 1]}`` (project frame, metres), with optional
    ``width``, ``height`` (848 x 480), ``frames`` (30), ``seed`` (0), ``noise`` (true),
    ``background`` (1.0 m, or null) and ``stake_radius`` (0.03 m). Errors name the file and
    the field.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "pose.json"
        >>> _ = path.write_text('{"eye": [0, -2, 1], "target": [0, 0, 1], "width": 424, '
        ...                     '"height": 240}')
        >>> pose = read_camera(path)
        >>> pose.matrix[:3, 2].round(6).tolist(), pose.width     # the camera looks along +y
        ([0.0, 1.0, 0.0], 424)
    """
    source = Path(path)
    data = _read_json(source, "camera pose")
    known = {
        "matrix",
        "eye",
        "target",
        "up",
        "width",
        "height",
        "frames",
        "seed",
        "noise",
        "background",
        "stake_radius",
    }
    _no_unknown(data, known, source)
    if "matrix" in data:
        if "eye" in data or "target" in data:
            raise FvError(f"{source}: give either 'matrix' or 'eye' and 'target', not both.")
        matrix = np.array(_numbers(data["matrix"], (4, 4), source, "matrix"))
        try:
            matrix = _rigid(matrix, "matrix")
        except FvError as error:
            raise FvError(f"{source}: field {error}") from None
    elif "eye" in data and "target" in data:
        eye = _numbers(data["eye"], (3,), source, "eye")
        target = _numbers(data["target"], (3,), source, "target")
        up = _numbers(data.get("up", [0, 0, 1]), (3,), source, "up")
        try:
            matrix = look_at(eye, target, up=up)
        except FvError as error:
            raise FvError(f"{source}: {error}") from None
    else:
        raise FvError(
            f"{source}: expected a field 'matrix' (4x4 camera -> project) or 'eye' and "
            "'target' (metres, project frame)."
        )
    options = {}
    for field, low in (("width", 2), ("height", 2), ("frames", 1), ("seed", 0)):
        if field in data:
            value = data[field]
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise FvError(
                    f"{source}: field {field!r} is {value!r}; expected an integer >= {low}."
                )
            options[field] = value
    if "noise" in data:
        if not isinstance(data["noise"], bool):
            raise FvError(f"{source}: field 'noise' is {data['noise']!r}; expected true or false.")
        options["noise"] = data["noise"]
    if "background" in data:
        value = data["background"]
        if value is not None and not (_is_number(value) and value > 0):
            raise FvError(
                f"{source}: field 'background' is {value!r}; expected metres > 0 or null."
            )
        options["background"] = value
    if "stake_radius" in data:
        value = data["stake_radius"]
        if not (_is_number(value) and value > 0):
            raise FvError(f"{source}: field 'stake_radius' is {value!r}; expected metres > 0.")
        options["stake_radius"] = value
    return CameraPose(matrix, **options)


def read_deviation(path: str | os.PathLike) -> tuple[Move, ...]:
    """A deviation JSON, ``{"moves": [{"element": GUID, "shift": [dx, dy, dz],
    "rotate_deg": a, "axis": [ax, ay, az]}, ...]}`` (metres, degrees, project frame; shift,
    rotate_deg and axis optional). Errors name the file, the move and the field.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "dev.json"
        >>> _ = path.write_text('{"moves": [{"element": "abc", "shift": [0.01, 0, 0]}]}')
        >>> [(move.element, move.shift.tolist()) for move in read_deviation(path)]
        [('abc', [0.01, 0.0, 0.0])]
    """
    source = Path(path)
    data = _read_json(source, "deviation")
    _no_unknown(data, {"moves"}, source)
    moves = data.get("moves")
    if not isinstance(moves, list):
        raise FvError(
            f"{source}: field 'moves' is missing or not a list; expected a list of moves."
        )
    result = []
    for index, entry in enumerate(moves):
        label = f"moves[{index}]"
        if not isinstance(entry, dict):
            raise FvError(f'{source}: {label} is not an object; expected {{"element": GUID, ...}}.')
        _no_unknown(entry, {"element", "shift", "rotate_deg", "axis"}, source, label)
        if not isinstance(entry.get("element"), str) or not entry["element"]:
            raise FvError(f"{source}: {label} field 'element' is missing; expected a GlobalId.")
        shift = _numbers(entry.get("shift", [0, 0, 0]), (3,), source, f"{label} field 'shift'")
        angle = entry.get("rotate_deg", 0.0)
        if not _is_number(angle):
            raise FvError(f"{source}: {label} field 'rotate_deg' is {angle!r}; expected degrees.")
        axis = None
        if entry.get("axis") is not None:
            axis = _numbers(entry["axis"], (3,), source, f"{label} field 'axis'")
            if not np.linalg.norm(axis) > 0:
                raise FvError(f"{source}: {label} field 'axis' is zero; expected a direction.")
        result.append(Move(entry["element"], shift=shift, rotate_deg=float(angle), axis=axis))
    return tuple(result)


def _read_json(source: Path, what: str) -> dict:
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except OSError as error:
        raise FvError(f"{source}: cannot read the {what} file ({error.strerror}).") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise FvError(f"{source}: not valid JSON ({error}); expected a {what} object.") from None
    if not isinstance(data, dict):
        raise FvError(f"{source}: holds a {type(data).__name__}; expected a {what} object.")
    return data


def _no_unknown(data: Mapping, known: set, source: Path, label: str = "") -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        where = f"{label} " if label else ""
        raise FvError(
            f"{source}: {where}field {unknown[0]!r} is unknown; expected one of "
            f"{', '.join(sorted(known))}."
        )


def _numbers(value, shape: tuple, source: Path, field: str) -> np.ndarray:
    name = field if field.startswith("moves[") else f"field {field!r}"
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape != shape or not np.isfinite(array).all() or _has_bool(value):
        expected = "a 4x4 list of numbers" if shape == (4, 4) else f"{shape[0]} numbers"
        raise FvError(f"{source}: {name} is {value!r}; expected {expected}.")
    return array


def _has_bool(value) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, list) and any(_has_bool(item) for item in value)


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _vector(value, label: str) -> np.ndarray:
    array = np.array(value, dtype=np.float64)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise FvError(f"{label} has shape {array.shape}; expected 3 finite numbers.")
    array.setflags(write=False)
    return array


def _rigid(matrix, label: str) -> np.ndarray:
    array = np.array(matrix, dtype=np.float64)
    check_transform(array, name=label)
    array.setflags(write=False)
    return array


# --- camera poses -----------------------------------------------------------------------------


def look_at(eye, target, *, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) float64 camera -> project for a camera at ``eye`` looking at ``target``.

    eye, target, up : (3,) metres / a direction, project frame. The camera's z axis points
    at the target, its x axis is horizontal (perpendicular to ``up``) to the right, its y
    axis points down, as librealsense's camera frame.

    Example:
        >>> look_at([0, -2, 1], [0, 0, 1])[:3, :3].round(6).tolist()
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    """
    eye, target, up = (np.asarray(v, dtype=np.float64).reshape(3) for v in (eye, target, up))
    forward = target - eye
    if not np.linalg.norm(forward) > 0:
        raise FvError("eye and target are the same point; expected the camera to look somewhere.")
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if not np.linalg.norm(right) > 1e-9:
        raise FvError(
            f"the view direction {forward.round(6).tolist()} is parallel to up "
            f"{up.tolist()}; expected another 'up'."
        )
    right /= np.linalg.norm(right)
    matrix = np.eye(4)
    matrix[:3, :3] = np.column_stack([right, np.cross(forward, right), forward])
    matrix[:3, 3] = eye
    return matrix


def camera_facing(
    model: Model,
    element,
    *,
    distance: float = 1.5,
    yaw_deg: float = 0.0,
    height_offset: float = 0.0,
    roll_deg: float = 0.0,
    toward: np.ndarray | None = None,
) -> np.ndarray:
    """(4, 4) float64 camera -> project: a camera looking at the centroid of an element's
    seen face from ``distance`` metres along the face's normal.

    ``yaw_deg`` walks the camera around the centroid about the vertical (project z);
    ``height_offset`` raises it (metres) while it still looks at the centroid; ``roll_deg``
    turns it about its optical axis (90: portrait, the image's long side vertical, for tall
    walls seen from close by; positive turns the image's top to the right). The side
    seen is :func:`fv_bim.faces.frame_face`'s (``toward``: a direction from the frame to the
    camera; default the largest side). Example: :mod:`fv_bim.simulate`.
    """
    for label, value in (
        ("distance", distance),
        ("yaw_deg", yaw_deg),
        ("height_offset", height_offset),
        ("roll_deg", roll_deg),
    ):
        if not _is_number(value):
            raise FvError(f"camera_facing: {label} is {value!r}; expected a finite number.")
    if not distance > 0:
        raise FvError(f"camera_facing: distance is {distance}; expected metres > 0.")
    face = frame_face(model, element, toward=toward)
    centre = face.from_plane(np.array(face.polygon.centroid.coords))[0]
    offset = _rotation(_UP, math.radians(yaw_deg)) @ (distance * face.normal)
    eye = centre + offset + height_offset * _UP
    up = _UP if np.linalg.norm(np.cross(centre - eye, _UP)) > 1e-9 * distance else face.axes[1]
    matrix = look_at(eye, centre, up=up)
    matrix[:3, :3] = matrix[:3, :3] @ _rotation(np.array([0.0, 0.0, 1.0]), math.radians(roll_deg))
    return matrix


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


# --- building and rendering the scene ---------------------------------------------------------


def simulate(
    model: Model,
    elements: Sequence[str],
    camera: CameraPose,
    *,
    moves: Sequence[Move] = (),
    stakes: Mapping[str, np.ndarray] | None = None,
) -> Simulation:
    """Render what ``camera`` sees of ``elements`` (GlobalIds of assemblies, elemented walls
    or members), moved by ``moves``, with ``stakes`` (name -> (3,) metres, project frame;
    default the model's IfcAnnotation stakes,
    :func:`fv_bim.stakes.stakes_from_model`) as round targets.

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
    built = [_element_members(model, guid, eye) for guid in dict.fromkeys(elements)]
    moves = tuple(moves)
    poses, motions = _apply_moves(model, built, moves)
    to_camera = camera.to_camera
    for (entity, members, _face), element_poses in zip(built, poses, strict=True):
        _check_in_view(entity, members, element_poses, to_camera, camera)
    shapes = [m.shape for _, members, _ in built for m in members]
    local_to_camera = [to_camera @ pose for element_poses in poses for pose in element_poses]
    centres = _apply(to_camera, np.array(list(stakes.values())))
    wall = _wall_distance(shapes, local_to_camera, centres, camera.background)
    scene = simulate_scene(
        list(zip(shapes, local_to_camera, strict=True)),
        targets=centres,
        target_radius=camera.stake_radius,
        frames=camera.frames,
        intrinsics=camera.intrinsics,
        wall_distance=wall,
        noise=camera.noise,
        seed=camera.seed,
    )
    records = _records(built, poses, motions, scene)
    observations, hidden = {}, {}
    for (name, _), pixel, reason in zip(
        stakes.items(), scene.target_pixels, scene.target_hidden, strict=True
    ):
        if reason:
            hidden[name] = reason
        else:
            observations[name] = pixel
    if hidden:
        listed = "; ".join(f"{name} {reason}" for name, reason in hidden.items())
        warnings.warn(f"stakes not observed: {listed}.", FvWarning, stacklevel=2)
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


def _element_members(model: Model, guid: str, eye: np.ndarray):
    """(entity, planned members, planned FacePolygon of the side facing ``eye``)."""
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
    return entity, members, face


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
    """(4, 4) local -> project of a face's 2-D frame, local z along the outward normal."""
    matrix = np.eye(4)
    matrix[:3, :3] = np.column_stack([face.axes[0], face.axes[1], face.normal])
    matrix[:3, 3] = face.origin
    matrix.setflags(write=False)
    return matrix


def _apply_moves(model: Model, built, moves: Sequence[Move]):
    """Per element, per member, the as-built (4, 4) local -> project after every move; and per
    element the (4, 4) project -> project motion of the moves of the element itself."""
    poses = [[m.planned for m in members] for _, members, _ in built]
    motions = [np.eye(4) for _ in built]
    for move in moves:
        targets = _move_targets(model, built, move.element)
        members = [built[e][1][m] for e, m in targets]
        current = [poses[e][m] for e, m in targets]
        areas = np.array([m.shape.area for m in members])
        centroids = np.array(
            [
                _apply(pose, _lift(np.array(m.shape.polygon.centroid.coords)))[0]
                for m, pose in zip(members, current, strict=True)
            ]
        )
        centre = (centroids * areas[:, None]).sum(axis=0) / areas.sum()
        normal = (np.array([pose[:3, 2] for pose in current]) * areas[:, None]).sum(axis=0)
        turn = move.matrix(centre, normal / np.linalg.norm(normal))
        for e, m in targets:
            poses[e][m] = turn @ poses[e][m]
        for e, (entity, _, _) in enumerate(built):
            if entity.GlobalId == move.element:
                motions[e] = turn @ motions[e]
    return poses, motions


def _move_targets(model: Model, built, guid: str) -> list[tuple[int, int]]:
    """(element index, member index) of the members a move of ``guid`` carries."""
    for e, (entity, members, _) in enumerate(built):
        if entity.GlobalId == guid:
            return [(e, m) for m in range(len(members))]
    for e, (_, members, _) in enumerate(built):
        for m, member in enumerate(members):
            if member.global_id == guid:
                return [(e, m)]
    part = _find(model, guid)
    carried = {p.GlobalId for p in frame_members(model, part)} if part is not None else set()
    for e, (_, members, _) in enumerate(built):
        inside = [m for m, member in enumerate(members) if member.global_id in carried]
        if inside:
            return [(e, m) for m in inside]
    raise FvError(
        f"the deviation moves {guid!r}, which is not one of the simulated elements or "
        "their members."
    )


def _find(model: Model, guid: str):
    try:
        return model.by_guid(guid)
    except ElementError:
        return None


def _check_in_view(entity, members, poses, to_camera, camera: CameraPose) -> None:
    points = np.vstack(
        [
            _apply(to_camera @ pose, _lift(ring))
            for member, pose in zip(members, poses, strict=True)
            for ring in member.shape.rings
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
        _apply(pose, np.column_stack([ring, np.full(len(ring), z)]))[:, 2]
        for shape, pose in zip(shapes, poses, strict=True)
        for ring in shape.rings
        for z in (0.0, -shape.board_depth)
    ]
    ahead = centres[centres[:, 2] > 0, 2]
    farthest = max(float(np.max(np.concatenate([*depths, ahead]))), 0.0)
    return farthest + background


def _records(built, poses, motions, scene: SceneCapture) -> tuple[SimulatedElement, ...]:
    records, first = [], 0
    for (entity, members, face), element_poses, frame in zip(built, poses, motions, strict=True):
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
    planned = tuple(_apply(motion, loop) for loop in (face.outer, *face.holes))
    if all(np.allclose(m.as_built, motion @ m.planned, rtol=0, atol=1e-12) for m in members):
        return planned
    back = np.linalg.inv(motion)
    pieces = []
    for member in members:
        rings = [face.to_plane(_apply(back, loop)) for loop in member.loops(member.as_built)]
        pieces.append(shapely.Polygon(rings[0], rings[1:]))
    union = shapely.union_all(pieces, grid_size=GRID)
    polygons = [g for g in getattr(union, "geoms", [union]) if isinstance(g, shapely.Polygon)]
    polygon = shapely.geometry.polygon.orient(max(polygons, key=lambda p: p.area), sign=1.0)
    polygon = shapely.simplify(polygon, GRID)
    loops = [
        _apply(motion, face.from_plane(np.asarray(ring.coords)[:-1]))
        for ring in (polygon.exterior, *polygon.interiors)
    ]
    return tuple(_start_near(loop, planned) for loop in loops)


def _start_near(loop: np.ndarray, planned: Sequence[np.ndarray]) -> np.ndarray:
    """``loop`` rolled to start at its vertex nearest the first vertex of the nearest loop."""
    nearest = min(planned, key=lambda ring: np.linalg.norm(ring.mean(axis=0) - loop.mean(axis=0)))
    return np.roll(loop, -int(np.argmin(np.linalg.norm(loop - nearest[0], axis=1))), axis=0)


def _lift(ring: np.ndarray) -> np.ndarray:
    ring = np.asarray(ring, dtype=np.float64)
    return np.column_stack([ring, np.zeros(len(ring))])


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:3, :3].T + matrix[:3, 3]


# --- writing ----------------------------------------------------------------------------------


def write_simulation(
    run: Simulation,
    out: str | os.PathLike,
    *,
    obs: str | os.PathLike | None = None,
    truth: str | os.PathLike | None = None,
    inputs: tuple = (),
) -> tuple[Path, Path, Path]:
    """Write the capture ``.npz``, the observations CSV (default ``<out stem>.obs.csv``) and
    the truth JSON (default ``<out stem>.truth.json``) beside it, each atomically; every
    folder is checked before anything is written. Returns the three paths."""
    out = Path(out)
    if out.suffix.lower() != ".npz":
        raise FvError(f"{out}: the capture is written as .npz; expected a path ending in .npz.")
    obs = Path(obs) if obs is not None else out.with_suffix(".obs.csv")
    truth = Path(truth) if truth is not None else out.with_suffix(".truth.json")
    if len({out.resolve(), obs.resolve(), truth.resolve()}) < 3:
        raise FvError(f"{out}: the capture, observations and truth need three different paths.")
    for path in (out, obs, truth):
        check_output_path(path, inputs=inputs)
    save_capture(run.scene.capture, out)
    write_text(obs, run.observations_csv(), inputs=inputs)
    write_json(truth, run.truth_json(), inputs=inputs)
    return out, obs, truth
