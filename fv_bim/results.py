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
from fv_vision.errors import FvError, RegistrationError

__all__ = [
    "Registration",
    "Deviation",
    "ElementCheck",
    "CheckRun",
    "PSET_NAME",
    "PSET_LENGTHS",
    "PSET_OPTIONAL_LENGTHS",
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
    "DeviationUncertainty",
    "Tolerance",
    "RegistrationRMS",
)
#: Lengths a check may not know (a registration read from a transform JSON without its
#: covariance): left out of the property set rather than guessed.
PSET_OPTIONAL_LENGTHS = ("DeviationUncertainty",)


#: How a deviation reads against its tolerance, in the legend's order; "unchecked" is for
#: elements no check measured. The CLI table, the HTML report and the add-on all use these.
STATES = ("within", "near", "beyond", "unmeasured", "unchecked")
#: "near" reaches this many tolerances; beyond it is "beyond".
NEAR_FACTOR = 2.0
#: An element's verdicts (the pset's ``Verdict``): INCONCLUSIVE where the tolerance lies
#: inside the 95 % band of the Hausdorff distance (``DeviationUncertainty``).
VERDICTS = ("PASS", "FAIL", "INCONCLUSIVE", "NOT_MEASURED")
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

    covariance : the pose's covariance, (6, 6) float64 — (7, 7) for a similarity — or None
    when not known (a transform JSON without one). Its parameters are a small turn ``w``
    (rad, a rotation vector in the camera frame), a shift ``dt`` (metres, project frame) and,
    for a similarity, ``dlog_scale``: the true matrix is ``[s R exp([w]x), t + dt]`` with
    ``s = scale · exp(dlog_scale)`` about the fitted ``[scale R, t]``. ``dt`` is where the
    camera's origin is off, in the project frame. predicted_rms : metres, the RMS that the
    stakes' residuals should have if their observations and survey are as good as their
    standard deviations say (NaN when not known); an ``rms`` well above it means the stakes
    agree less well than they should. stakes : stake name → (the observed point, (3,) metres,
    camera frame; the surveyed point, (3,) metres, project frame), for every stake fitted or
    judged (the residuals' stakes; empty for a transform read from a file).

    Example: a registration that places the camera to 1 mm along each axis and turns it
    by 1 mrad about each, and a point 2 m ahead.

        >>> cov = np.diag([1e-6] * 3 + [1e-6] * 3)
        >>> reg = Registration(np.eye(4), 0.001, {}, covariance=cov, predicted_rms=0.001)
        >>> (np.sqrt(np.diag(reg.point_covariance(np.array([0.0, 0.0, 2.0])))) * 1000).round(3)
        array([2.236, 2.236, 1.   ])
    """

    matrix: np.ndarray
    rms: float
    residuals: dict[str, float]
    rejected: tuple[str, ...] = ()
    scale: float = 1.0
    covariance: np.ndarray | None = None
    predicted_rms: float = math.nan
    stakes: dict[str, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.covariance is not None:
            covariance = np.array(self.covariance, np.float64)
            if covariance.shape not in ((6, 6), (7, 7)) or not np.isfinite(covariance).all():
                raise RegistrationError(
                    f"the registration's covariance has shape {covariance.shape}; expected a "
                    "finite (6, 6), or (7, 7) for a similarity."
                )
            object.__setattr__(self, "covariance", covariance)

    def to_project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points → project frame, metres."""
        return transforms.apply(self.matrix, points)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) project-frame points → camera frame, metres."""
        return transforms.apply(transforms.invert(self.matrix), points)

    def direction_to_project(self, vectors: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame directions → project frame, same length (scale taken out)."""
        return transforms.apply_vector(self.matrix, vectors)

    def point_covariance(self, points_camera: np.ndarray) -> np.ndarray:
        """The covariance that the registration gives camera points carried to the project
        frame: (..., 3) camera-frame points, metres → (..., 3, 3) float64, m², project frame.

        It is the pose's alone (the points are taken as exact); add a point's own covariance,
        carried by the rotation, for a measured point. Raises :class:`RegistrationError` when
        the registration has no covariance.
        """
        covariance = self._pose_covariance()
        points = np.asarray(points_camera, np.float64)
        jacobian = project_point_jacobians(self.matrix, points, len(covariance))
        return jacobian @ covariance @ np.swapaxes(jacobian, -1, -2)

    def camera_point_covariance(self, points_project: np.ndarray) -> np.ndarray:
        """The covariance that the registration gives project points carried to the camera
        frame: (..., 3) project-frame points, metres → (..., 3, 3) float64, m², camera frame
        (the planned points where the capture should see them). Raises
        :class:`RegistrationError` when the registration has no covariance.
        """
        covariance = self._pose_covariance()
        camera = self.to_camera(np.asarray(points_project, np.float64))
        jacobian = camera_point_jacobians(self.matrix, camera, len(covariance))
        return jacobian @ covariance @ np.swapaxes(jacobian, -1, -2)

    def _pose_covariance(self) -> np.ndarray:
        if self.covariance is None:
            raise RegistrationError(
                "the registration has no covariance (a transform JSON written without one); "
                "register the capture again to know how far its points can be off."
            )
        return self.covariance

    def to_json(self) -> dict:
        """DESIGN.md's transform JSON, with the covariance and the predicted RMS when known."""
        payload = {
            "matrix": self.matrix.tolist(),
            "rms": self.rms,
            "residuals": dict(self.residuals),
            "rejected": list(self.rejected),
            "scale": self.scale,
        }
        if self.covariance is not None:
            payload["covariance"] = self.covariance.tolist()
        if math.isfinite(self.predicted_rms):
            payload["predicted_rms"] = self.predicted_rms
        return payload


def project_point_jacobians(
    matrix: np.ndarray, points_camera: np.ndarray, parameters: int = 6
) -> np.ndarray:
    """How camera points carried to the project frame move with the pose: (..., 3) camera
    points, metres → (..., 3, parameters), d(project point) / d(pose parameters) of
    :class:`Registration`'s covariance (6, or 7 with the log of the scale) about ``matrix``."""
    points = np.asarray(points_camera, np.float64)
    linear = matrix[:3, :3]  # the scale times the rotation
    jacobian = np.zeros((*points.shape[:-1], 3, parameters))
    jacobian[..., :3] = -linear @ _cross_matrices(points)
    jacobian[..., 3:6] = np.eye(3)
    if parameters == 7:
        jacobian[..., 6] = points @ linear.T
    return jacobian


def camera_point_jacobians(
    matrix: np.ndarray, points_camera: np.ndarray, parameters: int = 6
) -> np.ndarray:
    """How project points carried into the camera frame move with the pose: given where they
    land, (..., 3) camera points, metres → (..., 3, parameters), d(camera point) /
    d(pose parameters) about ``matrix``, as :func:`project_point_jacobians`."""
    points = np.asarray(points_camera, np.float64)
    jacobian = np.zeros((*points.shape[:-1], 3, parameters))
    jacobian[..., :3] = _cross_matrices(points)
    jacobian[..., 3:6] = -transforms.invert(matrix)[:3, :3]
    if parameters == 7:
        jacobian[..., 6] = -points
    return jacobian


def _cross_matrices(points: np.ndarray) -> np.ndarray:
    """(..., 3, 3): for each point p the matrix [p]x with [p]x @ w = p × w."""
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [
            np.stack([zero, -z, y], axis=-1),
            np.stack([z, zero, -x], axis=-1),
            np.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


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
    uncertainty : metres, the half-width of the Hausdorff distance's 95 % band (the
    registration's and the outline's noise, :mod:`fv_bim.uncertainty`); NaN when unknown.
    offset_local : (3,) float64, metres, the offset in the member's own axes (along its
    length, across it in the face, out of the face; :mod:`fv_bim.axes`), as-built minus
    planned; None when not computed or nothing was matched. rotation_in_plane : radians,
    counter-clockwise about the planned face's outward normal, as-built relative to planned
    (a 2-D Kabsch fit of the matched vertices in the face); None when fewer than two vertices
    were matched.

    ``verdict`` is NOT_MEASURED when too little was seen for one (fewer than
    :data:`MIN_MATCHED` vertices, or a coverage below :data:`MIN_COVERAGE`); else PASS when
    the band lies within the tolerance, FAIL when beyond it and INCONCLUSIVE when the
    tolerance lies inside it (without an uncertainty, PASS or FAIL by ``hausdorff <=
    tolerance``). Without a coverage, the share of planned vertices matched stands for it.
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
    uncertainty: float = math.nan
    offset_local: np.ndarray | None = None
    rotation_in_plane: float | None = None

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
        """One of :data:`VERDICTS`: PASS, FAIL, INCONCLUSIVE or NOT_MEASURED."""
        from .uncertainty import verdict_of

        if not self.measured:
            return "NOT_MEASURED"
        return verdict_of(self.hausdorff, self.uncertainty, self.tolerance)

    @property
    def state(self) -> str:
        """:func:`deviation_state` of the Hausdorff distance against the tolerance, or
        "unmeasured"."""
        if not self.measured:
            return "unmeasured"
        return deviation_state(self.hausdorff, self.tolerance)

    def to_json(self) -> dict:
        """The property set's names and values (lengths in metres, ``RotationInPlane`` in
        radians, time as ISO 8601); the lengths of an element not measured are None (JSON
        null), never guessed, as are ``OffsetAlong``/``OffsetAcross``/``OffsetNormal`` and
        ``RotationInPlane`` when not computed."""
        lengths = (
            self.hausdorff,
            self.mean,
            self.rms,
            *map(float, self.offset),
            self.uncertainty,
            self.tolerance,
            self.registration_rms,
        )
        values = {
            name: float(value) if math.isfinite(value) else None
            for name, value in zip(PSET_LENGTHS, lengths, strict=True)
        }
        local = (None,) * 3 if self.offset_local is None else tuple(map(float, self.offset_local))
        values |= {
            name: value if value is not None and math.isfinite(value) else None
            for name, value in zip(
                ("OffsetAlong", "OffsetAcross", "OffsetNormal"), local, strict=True
            )
        }
        rotation = self.rotation_in_plane
        values["RotationInPlane"] = (
            float(rotation) if rotation is not None and math.isfinite(rotation) else None
        )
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
    intrinsics : the capture's depth intrinsics (:class:`fv_vision.camera.Intrinsics`), for
    what looks through its camera (a BCF viewpoint); None when not known.
    """

    model_path: str
    capture_path: str
    registration: Registration
    depth: np.ndarray
    elements: tuple[ElementCheck, ...]
    tolerance: float
    checked_at: datetime.datetime
    noise: str = ""
    intrinsics: object | None = None

    @property
    def all_checks(self) -> tuple[ElementCheck, ...]:
        """Every checked element, each assembly followed by its measured members."""
        return tuple(flatten_checks(self.elements))

    @property
    def passed(self) -> bool:
        """Every checked element PASSed (one not measured, or INCONCLUSIVE, does not pass)."""
        return self.passes()

    def passes(self, *, accept_inconclusive: bool = False) -> bool:
        """Every checked element PASSed, or with ``accept_inconclusive`` was INCONCLUSIVE:
        the tolerance within its band, so nothing shows it out of tolerance."""
        accepted = {"PASS", "INCONCLUSIVE"} if accept_inconclusive else {"PASS"}
        return all(c.deviation.verdict in accepted for c in self.all_checks)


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
