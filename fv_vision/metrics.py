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
    return float(max(_nearest(a, b).max(), _nearest(b, a).max()))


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
    return _assignment(_distances(measured, true))


def mean_vertex_error(measured: np.ndarray, true: np.ndarray) -> float:
    """The mean distance between paired vertices (pairs from :func:`match_vertices`).

    measured : (N, D), true : (M, D) float, same unit and frame; returns that unit.

    >>> mean_vertex_error(np.array([[0.0, 1.0], [2.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]]))
    0.5
    """
    measured, true = _points(measured, "measured"), _points(true, "true")
    rows, cols = match_vertices(measured, true)
    return float(np.linalg.norm(measured[rows] - true[cols], axis=1).mean())


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) Euclidean distances between the rows of ``a`` and of ``b``."""
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))


def _nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) the distance from each point of ``a`` to the nearest point of ``b``.

    Vertex sets are tens to a few thousand points: brute force in blocks costs less than
    importing a k-d tree.
    """
    return np.concatenate([_distances(block, b).min(axis=1) for block in _blocks(a)])


def _blocks(points: np.ndarray, size: int = 2048):
    return (points[start : start + size] for start in range(0, len(points), size))


def _assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairing of rows with columns of least summed ``cost`` ((N, M) float, finite):
    (rows, cols), min(N, M) pairs sorted by row.

    Shortest augmenting paths with dual potentials (the Jonker–Volgenant family): each row
    in turn is joined by the cheapest path in reduced costs, which keeps every earlier
    pairing optimal. O(N^2 M) with the inner loop over columns in NumPy; outlines have tens
    of vertices.
    """
    transposed = cost.shape[0] > cost.shape[1]
    cost = cost.T if transposed else cost
    rows, cols = cost.shape
    u, v = np.zeros(rows), np.zeros(cols)
    col_of_row = np.full(rows, -1)
    row_of_col = np.full(cols, -1)
    for start in range(rows):
        shortest = np.full(cols, np.inf)
        path = np.full(cols, -1)
        seen_rows = np.zeros(rows, bool)
        seen_cols = np.zeros(cols, bool)
        row, reached, sink = start, 0.0, -1
        while sink < 0:
            seen_rows[row] = True
            reduced = reached + cost[row] - u[row] - v
            better = ~seen_cols & (reduced < shortest)
            shortest[better] = reduced[better]
            path[better] = row
            candidates = np.where(seen_cols, np.inf, shortest)
            # Among equal paths a free column ends the search at once.
            least = candidates.min()
            ties = np.flatnonzero(candidates == least)
            free = ties[row_of_col[ties] < 0]
            column = int(free[0] if len(free) else ties[0])
            reached = float(least)
            seen_cols[column] = True
            if row_of_col[column] < 0:
                sink = column
            else:
                row = int(row_of_col[column])
        u[start] += reached
        others = seen_rows.copy()
        others[start] = False
        u[others] += reached - shortest[col_of_row[others]]
        v[seen_cols] -= reached - shortest[seen_cols]
        column = sink
        while True:
            row = int(path[column])
            row_of_col[column] = row
            col_of_row[row], column = column, col_of_row[row]
            if row == start:
                break
    pairs = np.arange(rows, dtype=np.int64), col_of_row.astype(np.int64)
    if transposed:
        order = np.argsort(pairs[1])
        return pairs[1][order], pairs[0][order]
    return pairs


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
