"""The as-built deviation of an element from its matched vertices.

The figures are those of ``FV_AsBuiltDeviation`` (DESIGN.md): the paper's Hausdorff distance
between the matched measured and planned vertices (the worst case), their mean and RMS
distance, and the offset, the mean displacement as-built minus planned, a vector in the
project frame and, given the member's axes (:func:`fv_bim.axes.face_axes`), the same offset
along, across and out of the member with its rotation in the face plane; with how much of the element was measured (matched of planned vertices, the
coverage of its outline). ``WithinTolerance`` is ``Hausdorff ≤ tolerance``; ``Verdict`` is
NOT_MEASURED when too little was seen for one.

Example: every vertex 3 mm to the right of its plan.

    >>> import datetime
    >>> planned = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1.0]])
    >>> dev = measure_deviation(planned + [0.003, 0, 0], planned, tolerance=0.002,
    ...                         registration_rms=0.001, capture_source="scan.npz",
    ...                         checked_at=datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc))
    >>> round(dev.hausdorff, 6), np.round(dev.offset, 6).tolist(), dev.within_tolerance
    (0.003, [0.003, 0.0, 0.0], False)

In a rail's own axes (2 m along x, 0.1 m tall, seen from -y) the same 3 mm is along it:

    >>> from fv_bim.axes import face_axes
    >>> rail = np.array([[0, 0, 0], [2, 0, 0], [2, 0, 0.1], [0, 0, 0.1]])
    >>> dev = measure_deviation(rail + [0.003, 0, 0], rail, tolerance=0.002,
    ...                         registration_rms=0.001, capture_source="scan.npz",
    ...                         checked_at=dev.checked_at, axes=face_axes([rail], normal=[0, -1, 0]))
    >>> np.round(dev.offset_local, 6).tolist(), round(dev.rotation_in_plane, 6)
    ([0.003, 0.0, 0.0], 0.0)
"""

from __future__ import annotations

import datetime
import math

import numpy as np

from fv_vision.metrics import hausdorff

from .axes import local_offset, rotation_in_plane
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
    planned_vertices: int | None = None,
    coverage: float | None = None,
    reason: str | None = None,
    uncertainty: float = math.nan,
    axes: np.ndarray | None = None,
) -> Deviation:
    """The deviation of paired vertices: ``measured[i]`` is the as-built ``planned[i]``.

    measured, planned : (M, 3) float64, metres, project frame, the matched vertices only; the
    Hausdorff distance, mean and RMS are over them (a vertex the capture did not see is
    unmeasured, never guessed). planned_vertices : how many vertices the planned outline has
    (default M). coverage : the share of the planned outline's
    length that was measured, 0–1 (default: the share of planned vertices matched). reason :
    why too little was seen, for the report (occluded, out of view, not found). uncertainty :
    metres, the 95 % half-width of the Hausdorff distance (:mod:`fv_bim.uncertainty`); NaN
    when unknown. axes : (3, 3) the member's axes, rows along, across, normal
    (:func:`fv_bim.axes.face_axes`); with them the offset in those axes and the in-plane
    rotation are given too (``offset_local``, ``rotation_in_plane``), else left None.
    """
    measured = np.asarray(measured, np.float64).reshape(-1, 3)
    planned = np.asarray(planned, np.float64).reshape(-1, 3)
    if planned_vertices is None:
        planned_vertices = len(planned)
    distances = np.linalg.norm(measured - planned, axis=1)
    seen = len(distances) > 0
    return Deviation(
        hausdorff=hausdorff(measured, planned) if seen else math.nan,
        mean=float(distances.mean()) if seen else math.nan,
        rms=float(np.sqrt(np.mean(distances**2))) if seen else math.nan,
        offset=(measured - planned).mean(axis=0) if seen else np.full(3, math.nan),
        tolerance=float(tolerance),
        registration_rms=float(registration_rms),
        matched_vertices=len(distances),
        capture_source=capture_source,
        method=METHOD,
        checked_at=checked_at,
        planned_vertices=int(planned_vertices),
        coverage=None if coverage is None else float(coverage),
        reason=reason,
        uncertainty=float(uncertainty),
        offset_local=local_offset(measured, planned, axes) if seen and axes is not None else None,
        rotation_in_plane=rotation_in_plane(measured, planned, axes) if axes is not None else None,
    )
