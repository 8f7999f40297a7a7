"""How far a measured outline is from the true one: the paper's two error figures.

The paper scores each frame by the Hausdorff distance between the measured and the known
vertex sets (its "accuracy", the worst case) and by the mean vertex error. The mean needs
pairs; here the pairs are the assignment that minimises the summed distance (Hungarian
method), so it does not depend on the order or the starting corner of either loop. With
unequal counts, ``min(N, M)`` pairs are made and the extra vertices are left out.

Example: a square measured 1 cm to the right, listed from another corner.

    >>> true = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    >>> measured = np.roll(true, 1, axis=0) + [0.01, 0.0]
    >>> round(hausdorff(measured, true), 6), round(mean_vertex_error(measured, true), 6)
    (0.01, 0.01)
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .errors import FvError

__all__ = ["hausdorff", "mean_vertex_error", "match_vertices"]


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """The symmetric Hausdorff distance between two point sets.

    a : (N, D), b : (M, D) float, the same unit (metres in FrameVision) and frame.
    Returns the largest distance from a point of either set to the nearest point of the
    other, in that unit.

    >>> hausdorff(np.array([[0.0, 0.0]]), np.array([[0.0, 0.0], [3.0, 4.0]]))
    5.0
    """
    a, b = _points(a, "a"), _points(b, "b")
    _same_dimension(a, b)
    forward, _ = cKDTree(b).query(a)
    backward, _ = cKDTree(a).query(b)
    return float(max(forward.max(), backward.max()))


def match_vertices(measured: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pair measured vertices with true ones, minimising the summed distance.

    measured : (N, D), true : (M, D) float, same unit and frame. Returns
    ``(index_measured, index_true)``, two (min(N, M),) int64 arrays; ``measured[i]`` pairs
    with ``true[j]``, sorted by ``index_measured``.

    >>> match_vertices(np.array([[1.0, 0.1], [0.0, 0.0]]), np.array([[0.0, 0.0], [1.0, 0.0]]))
    (array([0, 1]), array([1, 0]))
    """
    measured, true = _points(measured, "measured"), _points(true, "true")
    _same_dimension(measured, true)
    rows, cols = linear_sum_assignment(cdist(measured, true))
    return rows.astype(np.int64), cols.astype(np.int64)


def mean_vertex_error(measured: np.ndarray, true: np.ndarray) -> float:
    """The mean distance between paired vertices (pairs from :func:`match_vertices`).

    measured : (N, D), true : (M, D) float, same unit and frame; returns that unit.

    >>> mean_vertex_error(np.array([[0.0, 1.0], [2.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]]))
    0.5
    """
    measured, true = _points(measured, "measured"), _points(true, "true")
    rows, cols = match_vertices(measured, true)
    return float(np.linalg.norm(measured[rows] - true[cols], axis=1).mean())


def _points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
        raise FvError(
            f"{name}: got shape {array.shape}; expected a non-empty (N, D) array of points."
        )
    if not np.all(np.isfinite(array)):
        raise FvError(f"{name}: holds NaN or infinite coordinates; expected finite points.")
    return array


def _same_dimension(a: np.ndarray, b: np.ndarray) -> None:
    if a.shape[1] != b.shape[1]:
        raise FvError(
            f"points: {a.shape[1]}-D and {b.shape[1]}-D sets cannot be compared; expected one D."
        )
