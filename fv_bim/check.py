"""Check framing as built against the plan: the work behind ``fv check``.

For each element to check, the planned face that looks towards the registered camera is
projected into the depth image to pick the seed pixel (BIM-guided seeding; or the user gives
seeds and the planned face is found from the outline); the vision method measures the face's
outline; the outline goes into the project frame through the registration; its vertices are
paired with the planned ones and the deviation computed, for the element and for each member
whose face was measured. The capture is filtered once for all elements.

Example: the bundled square frame, registered with its stakes, checked from its GlobalId.

    >>> from fv_samples import sample_path
    >>> model, run = check_files(sample_path("square_extrusion.ifc"),
    ...                          sample_path("captures/square_ok.npz"),
    ...                          obs_path=sample_path("captures/square_ok.obs.csv"),
    ...                          elements=["2wm$rOUkDVYxf97ugwTJKF"])
    >>> [c.ifc_class for c in run.all_checks][:2], run.passed, run.registration.rms < 0.005
    (['IfcElementAssembly', 'IfcMember'], True, True)
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fv_vision.capture import Capture
from fv_vision.errors import ElementError, FvError
from fv_vision.extract import Extraction, extract_frame
from fv_vision.filters import filter_capture

from .deviation import measure_deviation
from .faces import FacePolygon
from .match import (
    MemberVertices,
    face_match,
    guided_seed,
    member_vertices,
    pair_vertices,
    seen_face,
)
from .model import Model, whole_of
from .results import CheckRun, ElementCheck, Registration, flatten_checks

__all__ = [
    "check_capture",
    "check_files",
    "write_outputs",
    "check_tolerance",
    "DEFAULT_TOLERANCE",
    "EXIT_PASSED",
    "EXIT_FAILED",
    "EXIT_BAD_INPUT",
    "FRAME_CLASSES",
]

DEFAULT_TOLERANCE = 0.02
#: Exit statuses of a check (``fv check``, ``fv demo``, the Blender batch): every element
#: passed, some did not, the input was bad.
EXIT_PASSED, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: Below this overlap a member's measured outline is its whole frame's, not its own.
MIN_MEMBER_OVERLAP = 0.5
#: The element classes a seed's outline is matched against when no element is named.
FRAME_CLASSES = ("IfcElementAssembly", "IfcWallElementedCase")


def check_tolerance(value: float, *, name: str = "tolerance") -> float:
    """``value`` as a tolerance in metres, or :class:`FvError` if it is not a positive length."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise FvError(f"{name} is {value!r}; expected a positive length in metres such as 0.02.")
    return float(value)


def check_capture(
    model: Model,
    capture: Capture,
    registration: Registration,
    *,
    elements: Sequence[str] = (),
    seeds: Sequence[tuple[int, int]] = (),
    tolerance: float = DEFAULT_TOLERANCE,
    depth: np.ndarray | None = None,
    checked_at: datetime.datetime | None = None,
) -> CheckRun:
    """Check ``elements`` (GlobalIds) and the faces under ``seeds`` (pixels) in one capture.

    ``registration`` maps camera to project coordinates. ``depth`` is the filtered capture
    ((H, W) float64 metres, NaN = no data) when the caller has it already.
    """
    tolerance = check_tolerance(tolerance)
    if not elements and not seeds:
        raise FvError("nothing to check: give at least one element GlobalId or seed pixel.")
    checked_at = checked_at or datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    if depth is None:
        depth = filter_capture(capture)
    context = _Context(model, capture, registration, depth, tolerance, checked_at)
    checks = [context.check_element(global_id) for global_id in dict.fromkeys(elements)]
    checks += [context.check_seed(tuple(seed)) for seed in dict.fromkeys(map(tuple, seeds))]
    flatten_checks(checks)
    return CheckRun(
        model_path=str(model.path),
        capture_path=capture.source,
        registration=registration,
        depth=depth,
        elements=tuple(checks),
        tolerance=tolerance,
        checked_at=checked_at,
    )


def check_files(
    model_path,
    capture_path,
    *,
    obs_path,
    stakes_path=None,
    stakes_crs: str = "project",
    elements: Sequence[str] = (),
    seeds: Sequence[tuple[int, int]] = (),
    tolerance: float = DEFAULT_TOLERANCE,
    similarity: bool = False,
) -> tuple[Model, CheckRun]:
    """The whole check from files: open, filter, register with the stakes, check.

    Stakes come from ``stakes_path`` (a stakes CSV, ``stakes_crs`` "project" or "map") or,
    without it, from the model's ``IfcAnnotation`` stakes. Nothing is written; returns the
    model (to write the deviations into) and the run.
    """
    from fv_vision.capture import load_capture

    from .model import open_model
    from .register import register_capture

    tolerance = check_tolerance(tolerance)
    model = open_model(model_path)
    capture = load_capture(capture_path)
    depth = filter_capture(capture)
    registration = register_capture(
        model,
        capture,
        depth=depth,
        obs_path=obs_path,
        stakes_path=stakes_path,
        stakes_crs=stakes_crs,
        similarity=similarity,
    )
    run = check_capture(
        model,
        capture,
        registration,
        elements=elements,
        seeds=seeds,
        tolerance=tolerance,
        depth=depth,
    )
    return model, run


def write_outputs(
    model: Model, run: CheckRun, *, out, report=None, html=None, inputs: tuple = ()
) -> None:
    """Write the annotated IFC and, when asked, the JSON and HTML reports: all of them or,
    when one fails, none (an earlier run's files stay as they were)."""
    from fv_vision.output import all_or_nothing

    from .report import write_report_html, write_report_json
    from .writeback import check_ifc_path, write_deviations

    check_ifc_path(out, inputs=(model.path, *inputs))
    paths = [p for p in (out, report, html) if p]
    with all_or_nothing(paths, inputs=inputs) as temps:
        written = iter(temps)
        write_deviations(model, run.elements, next(written), inputs=inputs)
        if report:
            write_report_json(run, next(written), inputs=inputs)
        if html:
            write_report_html(run, next(written), inputs=inputs)


class _Context:
    """What every element check of one run shares."""

    def __init__(self, model, capture, registration, depth, tolerance, checked_at) -> None:
        self.model = model
        self.capture = capture
        self.registration = registration
        self.depth = depth
        self.tolerance = tolerance
        self.checked_at = checked_at

    def check_element(self, global_id: str) -> ElementCheck:
        element = self.model.by_guid(global_id)
        face = seen_face(self.model, element, self.registration)
        seed = guided_seed(face, self.registration, self.capture.intrinsics, name=_label(element))
        extraction = extract_frame(self.capture, seed, depth=self.depth)
        loops = self._measured_loops(extraction)
        match = face_match(
            face, self._measured_normal(extraction), self._measured_d(extraction), loops
        )
        if not match.plausible:
            raise ElementError(
                f"{_label(element)}: the surface at pixel {seed[0]},{seed[1]}, where its planned face "
                f"should be seen, is not that face ({match.angle_deg:.0f}° from it, "
                f"{1000 * match.offset:.0f} mm away, {100 * match.overlap:.0f}% overlap); "
                "is the element built, in view and unobstructed?"
            )
        whole = whole_of(element)
        if whole is not None and match.overlap < MIN_MEMBER_OVERLAP:
            raise ElementError(
                f"{_label(element)}: its face grows into the face of {_label(whole)}, which "
                f"it is part of ({100 * match.overlap:.0f}% of the measured outline is its own); "
                "check that element instead: its members get their own figures."
            )
        return self._element_check(element, face, extraction, loops)

    def check_seed(self, seed: tuple[int, int]) -> ElementCheck:
        extraction = extract_frame(self.capture, seed, depth=self.depth)
        loops = self._measured_loops(extraction)
        normal, d = self._measured_normal(extraction), self._measured_d(extraction)
        best = None
        for element in _frame_elements(self.model):
            try:
                face = seen_face(self.model, element, self.registration)
            except ElementError:
                continue
            match = face_match(face, normal, d, loops)
            if match.plausible and (best is None or match.overlap > best[0].overlap):
                best = (match, element, face)
        if best is None:
            raise ElementError(
                f"the outline grown at seed {seed[0]},{seed[1]} matches no planned frame face in "
                f"{self.model.path.name} ({', '.join(FRAME_CLASSES)})."
            )
        return self._element_check(best[1], best[2], extraction, loops)

    def _measured_loops(self, extraction: Extraction) -> list[np.ndarray]:
        outline = extraction.outline
        return [self.registration.to_project(loop) for loop in (outline.outer, *outline.holes)]

    def _measured_normal(self, extraction: Extraction) -> np.ndarray:
        return self.registration.direction_to_project(extraction.outline.normal)

    def _measured_d(self, extraction: Extraction) -> float:
        # A point of the measured plane, carried into the project frame, fixes its offset there.
        outline = extraction.outline
        point = self.registration.to_project(-outline.d * outline.normal)
        return float(-self._measured_normal(extraction) @ point)

    def _element_check(
        self, element, face: FacePolygon, extraction: Extraction, loops
    ) -> ElementCheck:
        planned_loops = (face.outer, *face.holes)
        planned = np.vstack(planned_loops)
        measured = np.vstack(loops)
        pairs = pair_vertices(measured, planned)
        deviation = self._deviation(pairs.measured, pairs.planned, measured, planned)
        members = []
        displacement = pairs.measured - pairs.planned
        for member_id, on_member in member_vertices(face, planned).items():
            if member_id == element.GlobalId:  # a member checked on its own is no member of itself
                continue
            chosen = np.flatnonzero(np.isin(pairs.planned_index, on_member.indices))
            if not chosen.size:
                continue
            rows = np.searchsorted(on_member.indices, pairs.planned_index[chosen])
            share = MemberVertices(on_member.indices[rows], on_member.projections[rows])
            member_planned = pairs.planned[chosen]
            member_measured = member_planned + share.displacement(displacement[chosen])
            member = self.model.by_guid(member_id)
            members.append(
                ElementCheck(
                    global_id=member_id,
                    ifc_class=member.is_a(),
                    name=getattr(member, "Name", None),
                    deviation=self._deviation(member_measured, member_planned),
                    planned=member_planned,
                    measured=member_measured,
                    planned_loops=tuple(
                        next(f.loops for f in face.group.faces if f.member == member_id)
                    ),
                    seed=extraction.outline.seed,
                    region=extraction.region.mask,
                    face_origin=face.origin,
                    face_axes=face.axes,
                )
            )
        outline = extraction.outline
        return ElementCheck(
            global_id=element.GlobalId,
            ifc_class=element.is_a(),
            name=getattr(element, "Name", None),
            deviation=deviation,
            planned=pairs.planned,
            measured=pairs.measured,
            planned_loops=tuple(planned_loops),
            measured_loops=tuple(loops),
            planned_px=tuple(self._to_pixels(loop) for loop in planned_loops),
            measured_px=(outline.outer_px, *outline.holes_px),
            seed=outline.seed,
            region=extraction.region.mask,
            face_origin=face.origin,
            face_axes=face.axes,
            members=tuple(members),
        )

    def _deviation(self, measured, planned, measured_all=None, planned_all=None):
        return measure_deviation(
            measured,
            planned,
            tolerance=self.tolerance,
            registration_rms=self.registration.rms,
            capture_source=_source_name(self.capture),
            checked_at=self.checked_at,
            measured_all=measured_all,
            planned_all=planned_all,
        )

    def _to_pixels(self, loop: np.ndarray) -> np.ndarray:
        return self.capture.intrinsics.project(self.registration.to_camera(loop))


def _frame_elements(model: Model) -> list:
    found = []
    for ifc_class in FRAME_CLASSES:
        try:
            found += model.file.by_type(ifc_class)
        except RuntimeError:  # the class is not in this schema (IFC2X3 has no elemented case)
            continue
    return found


def _label(element) -> str:
    name = getattr(element, "Name", None)
    return f"{element.is_a()} {element.GlobalId}" + (f" ({name})" if name else "")


def _source_name(capture: Capture) -> str:
    return Path(capture.source).name if capture.source else "capture"
