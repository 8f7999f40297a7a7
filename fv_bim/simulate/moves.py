"""The injected as-built deviation: moves of whole elements or single members.

A :class:`Move` turns an element by ``rotate_deg`` about ``axis`` (default: its seen face's
normal, a turn in the face's plane) through the centroid of its seen face, then shifts it;
metres, degrees, project frame. :func:`move_members` applies a run's moves in order, each
about the centroid where the earlier moves left the element.

Example: a quarter turn about z through (1, 0, 0), then a shift of 1 m along z.

    >>> move = Move("abc", shift=(0.0, 0.0, 1.0), rotate_deg=90.0, axis=(0.0, 0.0, 1.0))
    >>> matrix = move.matrix(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    >>> (matrix @ [2.0, 0.0, 0.0, 1.0]).round(12).tolist()
    [1.0, 1.0, 1.0, 1.0]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from fv_vision.errors import ElementError, FvError

from ..faces import frame_members
from ..model import Model
from .checks import vector
from .pose import rotation

__all__ = ["Move", "move_members"]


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
        object.__setattr__(self, "shift", vector(self.shift, f"move of {self.element}: shift"))
        if not math.isfinite(float(self.rotate_deg)):
            raise FvError(
                f"move of {self.element}: rotate_deg {self.rotate_deg}; expected degrees."
            )
        object.__setattr__(self, "rotate_deg", float(self.rotate_deg))
        if self.axis is not None:
            axis = vector(self.axis, f"move of {self.element}: axis")
            if not np.linalg.norm(axis) > 0:
                raise FvError(f"move of {self.element}: axis is zero; expected a direction.")
            object.__setattr__(self, "axis", axis / np.linalg.norm(axis))

    def matrix(self, centre: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """(4, 4) float64 project -> project: the turn about ``centre``, then the shift."""
        axis = self.axis if self.axis is not None else normal
        turn = np.eye(4)
        turn[:3, :3] = rotation(axis, math.radians(self.rotate_deg))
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


def move_members(model: Model, planned: Sequence, moves: Sequence[Move]):
    """Apply ``moves`` to ``planned`` (the scene's planned elements: ``entity`` and
    ``members``, :class:`~fv_bim.simulate.result.SimulatedMember` with their planned poses).

    Returns per element, per member, the as-built (4, 4) local -> project after every move;
    and per element the (4, 4) project -> project motion of the moves of the element itself.
    Raises :class:`FvError` for a move of something that is not simulated.
    """
    poses = [[m.planned for m in element.members] for element in planned]
    motions = [np.eye(4) for _ in planned]
    for move in moves:
        targets = _move_targets(model, planned, move.element)
        members = [planned[e].members[m] for e, m in targets]
        current = [poses[e][m] for e, m in targets]
        areas = np.array([m.shape.area for m in members])
        centroids = np.array(
            [m.face_centroid(pose) for m, pose in zip(members, current, strict=True)]
        )
        centre = (centroids * areas[:, None]).sum(axis=0) / areas.sum()
        normal = (np.array([pose[:3, 2] for pose in current]) * areas[:, None]).sum(axis=0)
        turn = move.matrix(centre, normal / np.linalg.norm(normal))
        for e, m in targets:
            poses[e][m] = turn @ poses[e][m]
        for e, element in enumerate(planned):
            if element.entity.GlobalId == move.element:
                motions[e] = turn @ motions[e]
    return poses, motions


def _move_targets(model: Model, planned, guid: str) -> list[tuple[int, int]]:
    """(element index, member index) of the members a move of ``guid`` carries."""
    for e, element in enumerate(planned):
        if element.entity.GlobalId == guid:
            return [(e, m) for m in range(len(element.members))]
    for e, element in enumerate(planned):
        for m, member in enumerate(element.members):
            if member.global_id == guid:
                return [(e, m)]
    part = _find(model, guid)
    carried = {p.GlobalId for p in frame_members(model, part)} if part is not None else set()
    for e, element in enumerate(planned):
        inside = [m for m, member in enumerate(element.members) if member.global_id in carried]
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
