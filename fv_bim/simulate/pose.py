"""Where the simulated camera stands: its pose, and poses that look at an element.

A pose is camera -> project, (4, 4) float64, metres, the camera frame as librealsense's
(x right, y down, z forward). :func:`look_at` points a camera from an eye at a target;
:func:`camera_facing` stands it in front of an element's seen face; :class:`CameraPose` adds
how it records (image size, frames, noise, the wall behind, the stakes' targets).

Example: a camera 2 m south of a point 1 m up, looking north.

    >>> pose = CameraPose(look_at([0, -2, 1], [0, 0, 1]), width=424, height=240)
    >>> pose.matrix[:3, 2].round(6).tolist(), pose.intrinsics.width
    ([0.0, 1.0, 0.0], 424)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fv_vision.errors import FvError
from fv_vision.sim import STAKE_RADIUS, d455_intrinsics
from fv_vision.transforms import invert

from ..faces import frame_face
from ..model import Model
from .checks import is_number, rigid

__all__ = ["CameraPose", "look_at", "camera_facing", "rotation"]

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
        object.__setattr__(self, "matrix", rigid(self.matrix, "camera pose matrix"))

    @property
    def intrinsics(self):
        """The depth stream's :class:`~fv_vision.camera.Intrinsics`."""
        return d455_intrinsics(self.width, self.height)

    @property
    def to_camera(self) -> np.ndarray:
        """(4, 4) float64, project -> camera."""
        return invert(self.matrix)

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
        if not is_number(value):
            raise FvError(f"camera_facing: {label} is {value!r}; expected a finite number.")
    if not distance > 0:
        raise FvError(f"camera_facing: distance is {distance}; expected metres > 0.")
    face = frame_face(model, element, toward=toward)
    centre = face.from_plane(np.array(face.polygon.centroid.coords))[0]
    offset = rotation(_UP, math.radians(yaw_deg)) @ (distance * face.normal)
    eye = centre + offset + height_offset * _UP
    up = _UP if np.linalg.norm(np.cross(centre - eye, _UP)) > 1e-9 * distance else face.axes[1]
    matrix = look_at(eye, centre, up=up)
    matrix[:3, :3] = matrix[:3, :3] @ rotation(np.array([0.0, 0.0, 1.0]), math.radians(roll_deg))
    return matrix


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``angle`` radians about ``axis`` (any length; Rodrigues).

    >>> (rotation(np.array([0.0, 0.0, 2.0]), math.pi / 2).round(12) + 0.0).tolist()
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
