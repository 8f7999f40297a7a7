"""Rigid and similarity transforms as (4, 4) matrices: one check, one way to apply them.

Camera poses, the camera → project registration, robot frames and simulated moves are all
(4, 4) float64 matrices acting on column vectors, lengths in metres. :func:`check_transform`
is the one test that a matrix is what it claims to be (rigid, or rigid times a uniform scale),
with a sentence naming it when it is not; :func:`apply` carries points and :func:`apply_vector`
directions through one; :func:`invert` undoes one exactly (no general matrix inverse).

Example: a turn of 90° about z and a shift of 2 m along x, applied and undone.

    >>> turn = np.array([[0.0, -1, 0, 2], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    >>> check_transform(turn, name="pose")
    1.0
    >>> apply(turn, np.array([1.0, 0.0, 0.0])).tolist()
    [2.0, 1.0, 0.0]
    >>> apply(invert(turn), np.array([2.0, 1.0, 0.0])).tolist()
    [1.0, 0.0, 0.0]
    >>> check_transform(2 * np.eye(4), name="pose")
    Traceback (most recent call last):
    ...
    fv_vision.errors.FvError: pose: the last row is [0.0, 0.0, 0.0, 2.0]; expected [0, 0, 0, 1].
"""

from __future__ import annotations

import numpy as np

from .errors import FvError

__all__ = ["check_transform", "apply", "apply_vector", "invert", "RIGID_TOL"]

#: How far R^T R may be from the identity (after taking out the scale) for a matrix to count as
#: a rotation: float32 round trips and 12-digit JSON stay well inside, a shear does not.
RIGID_TOL = 1e-6


def check_transform(
    matrix, *, name: str = "transform", similarity: bool = False, error: type = FvError
) -> float:
    """Check ``matrix`` is a finite (4, 4) rigid transform (or, with ``similarity``, a rigid
    one times a uniform scale > 0) and return its scale (1.0 for a rigid one).

    Raises ``error`` (an :class:`~fv_vision.errors.FvError` class) with a sentence starting
    with ``name``.
    """
    try:
        array = np.asarray(matrix, np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: is not a 4x4 array of numbers.") from None
    if array.shape != (4, 4) or not np.isfinite(array).all():
        raise error(f"{name}: is not a 4x4 matrix of finite numbers (shape {array.shape}).")
    if not np.allclose(array[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise error(f"{name}: the last row is {array[3].tolist()}; expected [0, 0, 0, 1].")
    linear = array[:3, :3]
    det = float(np.linalg.det(linear))
    if not det > 0:
        raise error(
            f"{name}: mirrors or collapses space (determinant {det:g}); expected a rotation."
        )
    scale = float(np.cbrt(det))
    if not np.allclose(linear.T @ linear / scale**2, np.eye(3), atol=RIGID_TOL):
        raise error(
            f"{name}: the 3x3 part is not a rotation{' times a scale' if similarity else ''}; "
            f"expected a {'rigid or similarity' if similarity else 'rigid'} transform."
        )
    if not similarity and abs(scale - 1.0) > RIGID_TOL:
        raise error(
            f"{name}: scales lengths by {scale:.9g}; expected a rigid transform (a rotation and "
            "a translation)."
        )
    return scale if similarity else 1.0


def apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 3) points through the (4, 4) ``matrix``: (..., 3) float64, same unit."""
    p = np.asarray(points, np.float64)
    return p @ matrix[:3, :3].T + matrix[:3, 3]


def apply_vector(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(..., 3) directions through the rotation of ``matrix``, kept at their length (a
    similarity's scale is taken out)."""
    linear = matrix[:3, :3] / np.cbrt(np.linalg.det(matrix[:3, :3]))
    return np.asarray(vectors, np.float64) @ linear.T


def invert(matrix: np.ndarray) -> np.ndarray:
    """The inverse of a rigid or similarity (4, 4) matrix, from its transpose (exact to
    rounding, where a general inverse loses digits on far-away translations)."""
    linear = matrix[:3, :3]
    scale2 = np.cbrt(np.linalg.det(linear)) ** 2
    inverse = np.eye(4)
    inverse[:3, :3] = linear.T / scale2
    inverse[:3, 3] = -inverse[:3, :3] @ matrix[:3, 3]
    return inverse
