"""The checks of the numbers a simulation is given: finite numbers, 3-vectors, rigid poses.

Shared by the camera pose, the moves and the readers of their JSON files, so that a number
is accepted or refused the same way whether it comes from Python or from a file.
"""

from __future__ import annotations

import math

import numpy as np

from fv_vision.errors import FvError
from fv_vision.transforms import check_transform

__all__ = ["is_number", "vector", "rigid"]


def is_number(value) -> bool:
    """Whether ``value`` is a finite int or float (a bool is not a number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def vector(value, label: str) -> np.ndarray:
    """``value`` as a read-only (3,) float64; :class:`FvError` starting with ``label`` if not."""
    array = np.array(value, dtype=np.float64)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise FvError(f"{label} has shape {array.shape}; expected 3 finite numbers.")
    array.setflags(write=False)
    return array


def rigid(matrix, label: str) -> np.ndarray:
    """``matrix`` as a read-only (4, 4) float64 after :func:`fv_vision.transforms.check_transform`."""
    array = np.array(matrix, dtype=np.float64)
    check_transform(array, name=label)
    array.setflags(write=False)
    return array
