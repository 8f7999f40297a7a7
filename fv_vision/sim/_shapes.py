"""What is simulated: frames as extruded polygons with holes, where they stand, the camera."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from ..camera import Intrinsics
from ..errors import FvError
from ..geometry import signed_area

BOARD_FACE = 0.089  # a 2x4's wide face, metres
BOARD_DEPTH = 0.038  # a 2x4's narrow face, metres
PAPER_FRAMES = ("square", "rectangle", "pentagon")


@dataclasses.dataclass(frozen=True, eq=False)
class FrameShape:
    """A frame as a polygon with holes in its local plane, extruded ``board_depth`` backwards.

    outer : (K, 2) float64, metres, counter-clockwise. holes : each (M, 2) float64, metres,
    clockwise, inside ``outer``. The front face is at local z = 0, the back at
    ``-board_depth``. Arrays are copied and made read-only.

    Example:
        >>> board = FrameShape("board", np.array([[0, 0], [1, 0], [1, 0.1], [0, 0.1]]))
        >>> round(board.area, 3), board.holes
        (0.1, ())
    """

    name: str
    outer: np.ndarray
    holes: tuple[np.ndarray, ...] = ()
    board_depth: float = BOARD_DEPTH

    def __post_init__(self) -> None:
        label = f"frame {self.name!r}"
        outer = _ring(self.outer, f"{label}: outer")
        if signed_area(outer) <= 0:
            raise FvError(f"{label}: the outer loop is clockwise; expected counter-clockwise.")
        holes = []
        for index, hole in enumerate(self.holes):
            ring = _ring(hole, f"{label}: hole {index}")
            if signed_area(ring) >= 0:
                raise FvError(f"{label}: hole {index} is counter-clockwise; expected clockwise.")
            holes.append(ring)
        if not (math.isfinite(self.board_depth) and self.board_depth > 0):
            raise FvError(f"{label}: board_depth is {self.board_depth}; expected metres > 0.")
        polygon = shapely.Polygon(outer, holes)
        if not polygon.is_valid:
            raise FvError(
                f"{label}: {shapely.is_valid_reason(polygon)}; expected holes inside the outer "
                "loop and no crossing edges."
            )
        object.__setattr__(self, "outer", outer)
        object.__setattr__(self, "holes", tuple(holes))
        object.__setattr__(self, "board_depth", float(self.board_depth))

    @property
    def rings(self) -> tuple[np.ndarray, ...]:
        """The outer loop, then the holes."""
        return (self.outer, *self.holes)

    @property
    def polygon(self) -> shapely.Polygon:
        """The front face as a shapely polygon, local metres."""
        return shapely.Polygon(self.outer, self.holes)

    @property
    def area(self) -> float:
        """The front face's area, square metres."""
        return float(self.polygon.area)


def _ring(points: np.ndarray, label: str) -> np.ndarray:
    ring = np.array(points, dtype=np.float64)
    if ring.ndim != 2 or ring.shape[1] != 2 or not np.isfinite(ring).all():
        raise FvError(f"{label} has shape {ring.shape}; expected finite (K, 2) metres.")
    if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(ring) < 3:
        raise FvError(f"{label} has {len(ring)} vertices; expected at least 3.")
    ring.setflags(write=False)
    return ring


def paper_frame(name: str) -> FrameShape:
    """One of the paper's three test frames of 2x4 boards (89 mm face, 38 mm deep).

    ``"square"``: 0.8 x 0.8 m outside, one hole. ``"rectangle"``: 1.6 x 0.8 m with a centre
    stud, two holes. ``"pentagon"``: regular, 0.525 m sides, a vertex up, one hole inset by
    the board face (edges parallel). Each is centred on the local origin.

    Example:
        >>> [len(paper_frame(name).holes) for name in PAPER_FRAMES]
        [1, 2, 1]
    """
    face = BOARD_FACE
    if name == "square":
        return FrameShape(
            name, _rectangle(0.8, 0.8), (_rectangle(0.8 - 2 * face, 0.8 - 2 * face)[::-1],)
        )
    if name == "rectangle":
        width = (1.6 - 3 * face) / 2
        centre = (face + width) / 2
        holes = tuple(_rectangle(width, 0.8 - 2 * face, (x, 0.0))[::-1] for x in (-centre, centre))
        return FrameShape(name, _rectangle(1.6, 0.8), holes)
    if name == "pentagon":
        angle = math.pi / 5
        circumradius = 0.525 / (2 * math.sin(angle))
        inner = (circumradius * math.cos(angle) - face) / math.cos(angle)
        return FrameShape(
            name, _regular_polygon(5, circumradius), (_regular_polygon(5, inner)[::-1],)
        )
    raise FvError(f"frame name {name!r} is not one of {', '.join(PAPER_FRAMES)}.")


def _rectangle(width: float, height: float, centre: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    x, y = width / 2, height / 2
    return np.array([[-x, -y], [x, -y], [x, y], [-x, y]]) + np.asarray(centre)


def _regular_polygon(sides: int, circumradius: float) -> np.ndarray:
    angles = math.pi / 2 + 2 * math.pi * np.arange(sides) / sides
    return circumradius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def pose_facing(
    distance: float,
    *,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Where a frame stands in front of the camera: (4, 4) float64, local -> camera, metres.

    The frame's local origin sits on the optical axis at z = ``distance`` (moved by
    ``offset`` along camera x, y), facing the camera (local x -> camera x, local y -> camera
    -y, local z -> camera -z). Positive ``yaw_deg`` turns it about its vertical axis so its
    right edge goes away from the camera; positive ``pitch_deg`` tilts its top edge towards
    the camera.

    Example:
        >>> (pose_facing(1.5) @ [0.4, 0.4, 0.0, 1.0]).tolist()
        [0.4, -0.4, 1.5, 1.0]
    """
    values = (distance, yaw_deg, pitch_deg, *offset)
    if len(offset) != 2 or not all(math.isfinite(float(value)) for value in values):
        raise FvError(f"pose_facing: distance, angles and offset {offset} must be finite numbers.")
    if distance <= 0:
        raise FvError(f"pose_facing: distance is {distance}; expected metres > 0.")
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    turn = np.array(
        [[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]]
    )
    tilt = np.array(
        [[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]]
    )
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ turn @ tilt
    pose[:3, 3] = (float(offset[0]), float(offset[1]), float(distance))
    return pose


def d455_intrinsics(width: int = 848, height: int = 480) -> Intrinsics:
    """Depth intrinsics like a real D455's: fx = fy = 428 px at 848 x 480, scaled with width.

    The principal point is a few pixels off the image centre, as on real units (+2.6 px in
    u, -1.9 px in v at 848 x 480), so code that assumes the centre shows its error.

    Example:
        >>> cam = d455_intrinsics()
        >>> cam.fx, round(cam.ppx, 1), round(cam.ppy, 1)
        (428.0, 426.1, 237.6)
    """
    if not (isinstance(width, int | np.integer) and isinstance(height, int | np.integer)):
        raise FvError(f"d455_intrinsics: size {width!r} x {height!r}; expected integer pixels.")
    if width < 2 or height < 2:
        raise FvError(f"d455_intrinsics: size {width} x {height}; expected at least 2 x 2 pixels.")
    scale = width / 848
    return Intrinsics(
        width=int(width),
        height=int(height),
        fx=428.0 * scale,
        fy=428.0 * scale,
        ppx=(width - 1) / 2 + 2.6 * scale,
        ppy=(height - 1) / 2 - 1.9 * scale,
    )
