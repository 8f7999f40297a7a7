"""The as-built deviation of an element from its matched vertices.

The figures are those of ``FV_AsBuiltDeviation`` (DESIGN.md): the paper's Hausdorff distance
between the measured and the planned vertex sets (the worst case), the mean and RMS distance
of the paired vertices, and the offset, the mean displacement as-built minus planned, a
vector in the project frame. ``WithinTolerance`` is ``Hausdorff ≤ tolerance``.

Example: every vertex 3 mm to the right of its plan.

    >>> import datetime
    >>> planned = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1.0]])
    >>> dev = measure_deviation(planned + [0.003, 0, 0], planned, tolerance=0.002,
    ...                         registration_rms=0.001, capture_source="scan.npz",
    ...                         checked_at=datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc))
    >>> round(dev.hausdorff, 6), np.round(dev.offset, 6).tolist(), dev.within_tolerance
    (0.003, [0.003, 0.0, 0.0], False)
"""

from __future__ import annotations

import datetime

import numpy as np

from fv_vision.metrics import hausdorff

from .results import Deviation

__all__ = ["measure_deviation", "METHOD"]

#: The ``Method`` label written into the property set.
METHOD = "FrameVision: depth plane growing, polygon outline, stake registration"


def measure_deviation(
    measured: np.ndarray,
    planned: np.ndarray,
    *,
    tolerance: float,
    registration_rms: float,
    capture_source: str,
    checked_at: datetime.datetime,
    measured_all: np.ndarray | None = None,
    planned_all: np.ndarray | None = None,
) -> Deviation:
    """The deviation of paired vertices: ``measured[i]`` is the as-built ``planned[i]``.

    measured, planned : (M, 3) float64, metres, project frame. The Hausdorff distance is
    taken between ``measured_all`` and ``planned_all`` (the whole vertex sets, so a corner
    without a partner counts) when given, else between the pairs.
    """
    measured = np.asarray(measured, np.float64)
    planned = np.asarray(planned, np.float64)
    distances = np.linalg.norm(measured - planned, axis=1)
    whole_measured = measured if measured_all is None else measured_all
    whole_planned = planned if planned_all is None else planned_all
    return Deviation(
        hausdorff=hausdorff(whole_measured, whole_planned),
        mean=float(distances.mean()),
        rms=float(np.sqrt(np.mean(distances**2))),
        offset=(measured - planned).mean(axis=0),
        tolerance=float(tolerance),
        registration_rms=float(registration_rms),
        matched_vertices=len(distances),
        capture_source=capture_source,
        method=METHOD,
        checked_at=checked_at,
    )
