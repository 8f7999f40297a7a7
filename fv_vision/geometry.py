"""Plane geometry shared by the image side and the plan side: areas, normals, plane frames.

One convention throughout: a 2-D loop's :func:`signed_area` is positive when it runs
anticlockwise with x to the right and y up (the mathematical sense). In image coordinates
(u right, v down) the same formula is positive for a loop that runs *clockwise on screen*.
A 3-D loop's :func:`newell_normal` follows the right-hand rule. :func:`plane_axes` gives a
plane two in-plane axes, x horizontal and y as near "up" as the plane allows, with
``x × y = normal``, so a face drawn in them is seen from the side its normal points to.

Example: a unit square in the ground plane, anticlockwise seen from above.

    >>> square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> signed_area(square[:, :2]), newell_normal(square).tolist()
    (1.0, [0.0, 0.0, 2.0])
    >>> (plane_axes(np.array([0.0, -1.0, 0.0])).round(12) + 0.0).tolist()   # a wall facing -y
    [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["signed_area", "newell_normal", "plane_axes", "UP"]

#: The project frame's up (IFC's +z), the direction a plane frame's y leans to.
UP = np.array([0.0, 0.0, 1.0])
# A normal this close to vertical has no horizontal direction of its own.
_VERTICAL = 1e-9


def signed_area(loop: np.ndarray) -> float:
    """The shoelace area of a closed loop (N, 2), in its unit squared; positive anticlockwise
    (x right, y up), so positive *clockwise on screen* for image loops (u right, v down).

    >>> signed_area(np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]))
    -1.0
    """
    loop = np.asarray(loop, np.float64)
    x, y = loop[:, 0], loop[:, 1]
    # np.roll(., -1) by concatenation: the same numbers, a fifth of the cost on short loops.
    x1, y1 = np.concatenate((x[1:], x[:1])), np.concatenate((y[1:], y[:1]))
    return 0.5 * float(np.dot(x, y1) - np.dot(x1, y))


def newell_normal(loop: np.ndarray) -> np.ndarray:
    """Twice the vector area of a closed 3-D loop (M, 3): (3,) float64 along the loop's normal
    by the right-hand rule, its length twice the loop's area. Subtract a point of the loop
    first when it lies far from the origin (precision)."""
    loop = np.asarray(loop, np.float64)
    x, y, z = loop.T
    x1, y1, z1 = np.concatenate((loop[1:], loop[:1])).T
    # np.cross(loop, next).sum(axis=0), by components: np.cross costs more than the sums
    # on the few corners of a face.
    return np.array(((y * z1 - z * y1).sum(), (z * x1 - x * z1).sum(), (x * y1 - y * x1).sum()))


def plane_axes(normal: np.ndarray, *, up: np.ndarray = UP) -> np.ndarray:
    """(2, 3) float64: unit in-plane axes x, y of the plane with unit ``normal``.

    x is horizontal (``up × normal``), y completes ``x × y = normal``, so y points as near
    ``up`` as the plane allows; for a horizontal plane x is the project's x axis.
    """
    # Plain floats: one 3-vector at a time, where numpy's per-call cost dominates.
    n0, n1, n2 = (float(c) for c in normal)
    u0, u1, u2 = (float(c) for c in up)
    x0, x1, x2 = u1 * n2 - u2 * n1, u2 * n0 - u0 * n2, u0 * n1 - u1 * n0
    if math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) < _VERTICAL:
        x0, x1, x2 = 1.0 - n0 * n0, -n0 * n1, -n0 * n2
    length = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / length, x1 / length, x2 / length
    y = (n1 * x2 - n2 * x1, n2 * x0 - n0 * x2, n0 * x1 - n1 * x0)
    return np.array(((x0, x1, x2), y))
