"""A member's own axes on a face: along its length, across it in the face, out of the face.

A timber member seen on a face is a long rectangle (or a few): its axis is the long side of
the oriented bounding rectangle of its face polygon. In the face's 2-D frame
(:func:`fv_vision.geometry.plane_axes`: x horizontal, to the right seen from the side the
normal points to, y up as near as the plane allows) ``along`` points +x, or +y for a member
that runs along y: a rail's to the right, a stud's up, the same signs for the same plan.
``across`` is ``normal × along`` (a stud's points left, a rail's up): (along, across, normal)
is right-handed and a rotation counter-clockwise about the outward normal turns ``along``
toward ``across``. The offsets of ``FV_AsBuiltDeviation``
(``OffsetAlong``, ``OffsetAcross``, ``OffsetNormal``, ``RotationInPlane``) are read in these
axes, and :mod:`fv_bim.targets` puts its centre lines on the same long axis.

Example: a stud 45 mm wide and 2.4 m tall in the x-z plane, seen from -y, built 25 mm to
the right (+x, so -25 mm across) and turned 2 degrees.

    >>> stud = np.array([[0, 0, 0], [0.045, 0, 0], [0.045, 0, 2.4], [0, 0, 2.4]])
    >>> axes = face_axes([stud], normal=[0, -1, 0])
    >>> axes.round(6).tolist()
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    >>> turn = np.radians(2.0)
    >>> c, s = np.cos(turn), np.sin(turn)
    >>> centre = stud.mean(axis=0)
    >>> along, across = (stud - centre) @ axes[0], (stud - centre) @ axes[1]
    >>> built = (centre + [0.025, 0, 0] + np.outer(c * along - s * across, axes[0])
    ...          + np.outer(s * along + c * across, axes[1]))
    >>> local_offset(built, stud, axes).round(6).tolist()
    [0.0, -0.025, 0.0]
    >>> round(float(np.degrees(rotation_in_plane(built, stud, axes))), 6)
    2.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely

from fv_vision.errors import FvError
from fv_vision.geometry import plane_axes

__all__ = ["SQUARISH", "face_axes", "long_direction", "local_offset", "rotation_in_plane"]

#: A face whose bounding rectangle's long side is under this many times its short one has no
#: long axis: its "along" is the face's horizontal (x of its 2-D frame) instead.
SQUARISH = 1.2


def long_direction(shape) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The long side of a 2-D shape's oriented bounding rectangle.

    shape : a shapely geometry in a face's 2-D frame, metres. Returns ``(centre, direction,
    length, width)``: the rectangle's centre (2,) and unit long direction (2,), pointing +x
    (or +y when it runs along y), and its sides, metres.

        >>> long_direction(shapely.box(0, 0, 0.045, 2.4))[1].round(6).tolist()
        [0.0, 1.0]
    """
    corners = np.asarray(shapely.oriented_envelope(shape).exterior.coords)[:4]
    sides = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(sides, axis=1)
    long = int(np.argmax(lengths))
    direction = sides[long] / lengths[long]
    if direction[0] < -1e-9 or (abs(direction[0]) <= 1e-9 and direction[1] < 0):
        direction = -direction
    return corners.mean(axis=0), direction, float(lengths[long]), float(lengths[(long + 1) % 4])


def face_axes(loops: Sequence[np.ndarray], *, normal) -> np.ndarray:
    """The member's axes from its planned face: (3, 3) float64, rows along, across, normal.

    loops : the face's loops, each (K, 3) float64 metres, project frame (outer first, holes
    after; several outers for a member of several pieces are united). normal : (3,) the
    face's outward normal (the face's 2-D frame, and so the sign of ``along``, follows from it
    as in :class:`fv_bim.faces.FacePolygon`). A face with no long side (under
    :data:`SQUARISH` to one, a square frame) takes its horizontal as ``along``.

        >>> square = np.array([[0, 0, 0], [0.8, 0, 0], [0.8, 0, 0.8], [0, 0, 0.8]])
        >>> face_axes([square], normal=[0, -1, 0])[0].round(6).tolist()
        [1.0, 0.0, 0.0]
    """
    normal = np.asarray(normal, np.float64)
    normal = normal / np.linalg.norm(normal)
    frame = plane_axes(normal)
    rings = [np.asarray(loop, np.float64) @ frame.T for loop in loops if len(loop) >= 3]
    if not rings:
        raise FvError("a member's face has no loop of three or more vertices to take axes from.")
    shape = shapely.union_all([shapely.make_valid(shapely.Polygon(r)) for r in rings])
    _, direction, length, width = long_direction(shape)
    if not length > 0:
        raise FvError("a member's face has no extent to take axes from (all its vertices meet).")
    if width * SQUARISH > length:
        # No long side to speak of (a square or pentagonal frame): which side of the bounding
        # rectangle is "long" would be rounding noise, so "along" is the face's horizontal.
        direction = np.array([1.0, 0.0])
    along = direction @ frame
    return np.vstack([along, np.cross(normal, along), normal])


def local_offset(measured: np.ndarray, planned: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The mean displacement, as-built minus planned, in the member's axes.

    measured, planned : (M, 3) float64 metres, project frame, row i paired with row i, M >= 1.
    axes : (3, 3) from :func:`face_axes`. Returns (3,) float64 metres: along, across, normal.
    """
    displacement = np.asarray(measured, np.float64) - np.asarray(planned, np.float64)
    return displacement.mean(axis=0) @ np.asarray(axes, np.float64).T


def rotation_in_plane(measured: np.ndarray, planned: np.ndarray, axes: np.ndarray) -> float | None:
    """The in-plane rotation of the as-built vertices against the planned ones, radians.

    The rigid 2-D fit (Kabsch) in the face plane spanned by ``axes[0]`` and ``axes[1]``:
    counter-clockwise about ``axes[2]`` (the planned face's outward normal), as-built relative
    to planned. measured, planned : (M, 3) float64 metres, project frame, paired rows. None
    when fewer than two vertices, or all of them at one point, leave the rotation open.
    """
    axes = np.asarray(axes, np.float64)
    before = np.asarray(planned, np.float64) @ axes[:2].T
    after = np.asarray(measured, np.float64) @ axes[:2].T
    if len(before) < 2:
        return None
    before = before - before.mean(axis=0)
    after = after - after.mean(axis=0)
    if not np.any(np.linalg.norm(before, axis=1) > 1e-9):
        return None
    cross = float(np.sum(before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]))
    dot = float(np.sum(before * after))
    return math.atan2(cross, dot)
