"""What a check produces: the registration, per-element deviations, and the whole run.

These are plain records shared by the steps of ``fv check``: :mod:`fv_bim.register` makes the
:class:`Registration`, :mod:`fv_bim.deviation` the :class:`ElementCheck` records,
:mod:`fv_bim.writeback` turns each :class:`Deviation` into the ``FV_AsBuiltDeviation``
property set and :mod:`fv_bim.report` into the JSON and HTML reports. Lengths are metres;
points are in the project frame unless a field says otherwise.

Example:
    >>> import datetime
    >>> dev = Deviation(hausdorff=0.012, mean=0.006, rms=0.007, offset=np.array([0.005, 0, 0]),
    ...                 tolerance=0.02, registration_rms=0.002, matched_vertices=8,
    ...                 capture_source="scan.npz", method="FrameVision plane-growing",
    ...                 checked_at=datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc))
    >>> dev.within_tolerance
    True
    >>> dev.to_json()["HausdorffDistance"], dev.to_json()["CheckedAt"]
    (0.012, '2026-12-13T00:00:00+00:00')
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from collections.abc import Sequence

import numpy as np

from fv_vision import transforms
from fv_vision.errors import FvError

__all__ = [
    "Registration",
    "Deviation",
    "ElementCheck",
    "CheckRun",
    "PSET_NAME",
    "PSET_LENGTHS",
    "STATES",
    "STATE_LABELS",
    "NEAR_FACTOR",
    "VERDICTS",
    "MIN_MATCHED",
    "MIN_COVERAGE",
    "deviation_state",
    "flatten_checks",
]

PSET_NAME = "FV_AsBuiltDeviation"
#: The property set's length properties (IfcLengthMeasure in project units), in DESIGN.md order.
PSET_LENGTHS = (
    "HausdorffDistance",
    "MeanDeviation",
    "RMSDeviation",
    "OffsetX",
    "OffsetY",
    "OffsetZ",
    "Tolerance",
    "RegistrationRMS",
)


#: How a deviation reads against its tolerance, in the legend's order; "unchecked" is for
#: elements no check measured. The CLI table, the HTML report and the add-on all use these.
STATES = ("within", "near", "beyond", "unmeasured", "unchecked")
#: "near" reaches this many tolerances; beyond it is "beyond".
NEAR_FACTOR = 2.0
#: An element's verdicts (the pset's ``Verdict``); INCONCLUSIVE arrives with the uncertainty.
VERDICTS = ("PASS", "FAIL", "NOT_MEASURED")
#: Fewer matched vertices than this give no verdict (a member's own corners on its frame's
#: face can be as few as two: a stud between two rails).
MIN_MATCHED = 1
#: Below this share of its planned outline measured an element gets no verdict: half its
#: outline unseen, a shift along the unseen part would go unnoticed.
MIN_COVERAGE = 0.5
STATE_LABELS = {
    "within": "within tolerance",
    "near": "up to twice the tolerance",
    "beyond": "beyond twice the tolerance",
    "unmeasured": "checked, too little seen for a verdict",
    "unchecked": "not checked",
}


def deviation_state(distance: float, tolerance: float) -> str:
    """ "within" (≤ tolerance), "near" (≤ 2 × tolerance) or "beyond"; both in metres.

    >>> [deviation_state(h, 0.02) for h in (0.02, 0.03, 0.041)]
    ['within', 'near', 'beyond']
    """
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise FvError(f"tolerance is {tolerance!r}; expected a positive length in metres.")
    if distance <= tolerance:
        return "within"
    return "near" if distance <= NEAR_FACTOR * tolerance else "beyond"


@dataclasses.dataclass(frozen=True, eq=False)
class Registration:
    """The camera→project transform found from staked reference points.

    matrix : (4, 4) float64, maps camera-frame points (metres) to project-frame points (metres).
    rms : metres, RMS of the used stakes' residuals. residuals : stake name → metres (every
    stake, used or not). rejected : names of stakes left out as wrong. scale : 1.0 for a rigid
    fit, the fitted scale for a similarity.
    """

    matrix: np.ndarray
    rms: float
    residuals: dict[str, float]
    rejected: tuple[str, ...] = ()
    scale: float = 1.0

    def to_project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points → project frame, metres."""
        return transforms.apply(self.matrix, points)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) project-frame points → camera frame, metres."""
        return transforms.apply(transforms.invert(self.matrix), points)

    def direction_to_project(self, vectors: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame directions → project frame, same length (scale taken out)."""
        return transforms.apply_vector(self.matrix, vectors)

    def to_json(self) -> dict:
        """DESIGN.md's transform JSON."""
        return {
            "matrix": self.matrix.tolist(),
            "rms": self.rms,
            "residuals": dict(self.residuals),
            "rejected": list(self.rejected),
            "scale": self.scale,
        }


@dataclasses.dataclass(frozen=True, eq=False)
class Deviation:
    """The as-built deviation of one element: the fields of ``FV_AsBuiltDeviation``.

    hausdorff, mean, rms : metres, over the matched (measured) vertices only; NaN when none
    was matched. offset : (3,) float64, metres, project frame: mean displacement of the
    matched vertices, as-built minus planned. tolerance, registration_rms : metres.
    matched_vertices, planned_vertices : how many of the planned outline's vertices were
    measured, of how many (the others are unmeasured: occluded, out of view, not found, and
    never guessed). coverage : the share of the planned outline's length that was measured,
    0–1. reason : why an element was not measured, when it was not. checked_at : aware.

    ``verdict`` is NOT_MEASURED when too little was seen for one (fewer than
    :data:`MIN_MATCHED` vertices, or a coverage below :data:`MIN_COVERAGE`), else PASS or FAIL
    by ``hausdorff <= tolerance``. Without a coverage, the share of planned vertices matched
    stands for it.
    """

    hausdorff: float
    mean: float
    rms: float
    offset: np.ndarray
    tolerance: float
    registration_rms: float
    matched_vertices: int
    capture_source: str
    method: str
    checked_at: datetime.datetime
    planned_vertices: int | None = None
    coverage: float | None = None
    reason: str | None = None

    def __post_init__(self) -> None:
        if self.planned_vertices is None:
            object.__setattr__(self, "planned_vertices", int(self.matched_vertices))
        if self.coverage is None:  # no outline lengths known: the share of vertices measured
            share = self.matched_vertices / self.planned_vertices if self.planned_vertices else 0
            object.__setattr__(self, "coverage", float(share))
        if not 0.0 <= self.coverage <= 1.0:
            raise FvError(f"coverage is {self.coverage!r}; expected a share from 0 to 1.")

    @property
    def measured(self) -> bool:
        """Whether enough of the element was seen for a verdict."""
        return self.matched_vertices >= MIN_MATCHED and self.coverage >= MIN_COVERAGE

    @property
    def within_tolerance(self) -> bool:
        """``HausdorffDistance <= Tolerance`` (False for an element not measured)."""
        return bool(self.measured and self.hausdorff <= self.tolerance)

    @property
    def verdict(self) -> str:
        """One of :data:`VERDICTS`: PASS, FAIL or NOT_MEASURED."""
        if not self.measured:
            return "NOT_MEASURED"
        return "PASS" if self.within_tolerance else "FAIL"

    @property
    def state(self) -> str:
        """:func:`deviation_state` of the Hausdorff distance against the tolerance, or
        "unmeasured"."""
        if not self.measured:
            return "unmeasured"
        return deviation_state(self.hausdorff, self.tolerance)

    def to_json(self) -> dict:
        """The property set's names and values (lengths in metres, time as ISO 8601); the
        lengths of an element not measured are None (JSON null), never guessed."""
        lengths = (
            self.hausdorff,
            self.mean,
            self.rms,
            *map(float, self.offset),
            self.tolerance,
            self.registration_rms,
        )
        values = {
            name: float(value) if math.isfinite(value) else None
            for name, value in zip(PSET_LENGTHS, lengths, strict=True)
        }
        return {
            **values,
            "WithinTolerance": self.within_tolerance,
            "Verdict": self.verdict,
            "Coverage": float(self.coverage),
            "MatchedVertices": int(self.matched_vertices),
            "PlannedVertices": int(self.planned_vertices),
            "CaptureSource": self.capture_source,
            "Method": self.method,
            "CheckedAt": self.checked_at.isoformat(),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class ElementCheck:
    """One checked element (an assembly, or a member whose face was measured).

    planned, measured : (M, 3) float64, metres, project frame — the matched vertices, row i of
    one paired with row i of the other. planned_loops, measured_loops : the planned face and
    the measured outline as loops (outer first), project frame. planned_px, measured_px : the
    same loops in the depth image, (K, 2) (u, v) pixels. seed : the pixel the plane grew from.
    members : the measured members' own checks (empty for a member).
    """

    global_id: str
    ifc_class: str
    name: str | None
    deviation: Deviation
    planned: np.ndarray
    measured: np.ndarray
    planned_loops: tuple[np.ndarray, ...] = ()
    measured_loops: tuple[np.ndarray, ...] = ()
    planned_px: tuple[np.ndarray, ...] = ()
    measured_px: tuple[np.ndarray, ...] = ()
    seed: tuple[int, int] | None = None
    region: np.ndarray | None = None
    face_origin: np.ndarray | None = None
    face_axes: np.ndarray | None = None
    members: tuple[ElementCheck, ...] = ()

    def to_json(self) -> dict:
        """The report entry: identity, the property set's fields and, for an element not
        measured, the reason."""
        return {
            "global_id": self.global_id,
            "ifc_class": self.ifc_class,
            "name": self.name,
            **self.deviation.to_json(),
            "reason": None if self.deviation.measured else self.deviation.reason,
        }


@dataclasses.dataclass(frozen=True, eq=False)
class CheckRun:
    """A whole ``fv check``: inputs, registration, the filtered depth and the element checks.

    noise : which noise model the capture was measured with, and why (a sentence).

    depth : (H, W) float64, metres, NaN = no data (the filtered capture, for pictures).
    """

    model_path: str
    capture_path: str
    registration: Registration
    depth: np.ndarray
    elements: tuple[ElementCheck, ...]
    tolerance: float
    checked_at: datetime.datetime
    noise: str = ""

    @property
    def all_checks(self) -> tuple[ElementCheck, ...]:
        """Every checked element, each assembly followed by its measured members."""
        return tuple(flatten_checks(self.elements))

    @property
    def passed(self) -> bool:
        """Every checked element PASSed (one not measured does not pass)."""
        return all(c.deviation.verdict == "PASS" for c in self.all_checks)


def flatten_checks(checks: Sequence[ElementCheck]) -> list[ElementCheck]:
    """Each check followed by its members' checks; refused (:class:`FvError`) when one
    element appears twice, since an element gets one property set."""
    flat = [c for check in checks for c in (check, *check.members)]
    seen: set[str] = set()
    for item in flat:
        if item.global_id in seen:
            raise FvError(
                f"{item.ifc_class} {item.global_id} would be checked twice (on its own and as a "
                "member, or under two seeds); check an assembly or its members, not both."
            )
        seen.add(item.global_id)
    return flat
