"""Check framing as built against the plan: the work behind ``fv check``.

For each element to check, the planned face the registered camera sees is projected into
the depth image: its most interior point is the seed the plane grows from, and its loops
guide the measurement (:mod:`fv_bim.guided`): each planned edge is re-fitted to the grown
region's boundary near it, the corners are where neighbouring fitted edges meet, so corner i
is the as-built planned vertex i; edges the camera cannot see are unmeasured, never guessed.
Members in the frame's plane get their share of the frame's corners; a member whose own face
lies elsewhere (a noggin set back, blocking, a plate on edge) is seeded inside its own
projected face and measured on its own region. With seeds given by the user instead, the
data-driven outline is measured and matched to the planned face it shows, its vertices paired
within a gate (:func:`fv_bim.match.match_gate`). The capture is filtered once for all
elements.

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

import dataclasses
import datetime
import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import shapely
from shapely.ops import polylabel

from fv_vision.camera import NoiseModel
from fv_vision.capture import Capture
from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.extract import Extraction, extract_frame
from fv_vision.filters import filter_capture
from fv_vision.noise import noise_model
from fv_vision.outline import edge_noise_px
from fv_vision.plane import PlaneRegion, grow_plane

from .axes import face_axes
from .deviation import measure_deviation
from .faces import FacePolygon, faces_by_member, frame_members, member_face, visible_face
from .guided import GuidedFace, band_width, element_reason, measure_face
from .match import (
    FaceMatch,
    MemberVertices,
    face_match,
    guided_seed,
    match_gate,
    member_vertices,
    pair_vertices,
    seen_face,
)
from .model import Model, whole_of
from .results import CheckRun, ElementCheck, Registration, flatten_checks
from .uncertainty import corner_covariances, deviation_uncertainty
from .writeback import capture_source

__all__ = [
    "check_capture",
    "check_files",
    "prepare_capture",
    "PreparedCapture",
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
#: Metres a planned vertex may lie off a member's edge and still be on it (a vertex merged
#: from an export's near-duplicates lies half their distance off).
ON_EDGE = 1e-3
#: Share of a member's face that must be left once nearer faces are taken off for it to be
#: seeded on its own.
MIN_VISIBLE_SHARE = 0.1
#: Seeds tried on a planned face before it is declared not seen.
MAX_SEEDS = 4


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
    sensor: NoiseModel | str | None = None,
    checked_at: datetime.datetime | None = None,
) -> CheckRun:
    """Check ``elements`` (GlobalIds) and the faces under ``seeds`` (pixels) in one capture.

    ``registration`` maps camera to project coordinates. ``depth`` is the filtered capture
    ((H, W) float64 metres, NaN = no data) when the caller has it already. ``sensor``: the
    noise model or a known sensor's name; by default the capture's device's, else estimated
    (:func:`fv_vision.noise.noise_model`; ``CheckRun.noise`` says which and why).
    """
    tolerance = check_tolerance(tolerance)
    if not elements and not seeds:
        raise FvError("nothing to check: give at least one element GlobalId or seed pixel.")
    checked_at = checked_at or datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    if sensor is None or isinstance(sensor, str):
        sensor, noise = noise_model(capture, sensor=sensor)
    else:
        noise = f"{sensor.name} model, as given"
    if depth is None:
        depth = filter_capture(capture, sensor=sensor)
    context = _Context(model, capture, registration, depth, tolerance, checked_at, sensor)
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
        noise=noise,
        intrinsics=capture.intrinsics,
    )


def check_files(
    model_path,
    capture_path,
    *,
    obs_path=None,
    stakes_path=None,
    stakes_crs: str = "project",
    elements: Sequence[str] = (),
    seeds: Sequence[tuple[int, int]] = (),
    tolerance: float = DEFAULT_TOLERANCE,
    similarity: bool = False,
    sensor: str | None = None,
) -> tuple[Model, CheckRun]:
    """The whole check from files: open, filter, register with the stakes, check.

    Stakes come from ``stakes_path`` (a stakes CSV, ``stakes_crs`` "project" or "map") or,
    without it, from the model's ``IfcAnnotation`` stakes. They are observed as ``obs_path``
    says (an observations CSV) or, without one, found by their markers (the stakes CSV's
    marker column, or the stake annotations' ``FV_Stake.Marker``) in the capture's infrared or
    colour image (:mod:`fv_bim.find_stakes`). ``sensor`` names the camera's noise model
    (``--sensor``). Nothing is written; returns the model (to write the deviations into) and
    the run.
    """
    from .model import open_model

    tolerance = check_tolerance(tolerance)
    model = open_model(model_path)
    for global_id in elements:  # a mistyped GlobalId is told before the slow steps
        model.by_guid(global_id)
    ready = prepare_capture(
        model,
        capture_path,
        obs_path=obs_path,
        stakes_path=stakes_path,
        stakes_crs=stakes_crs,
        similarity=similarity,
        sensor=sensor,
    )
    run = check_capture(
        model,
        ready.capture,
        ready.registration,
        elements=elements,
        seeds=seeds,
        tolerance=tolerance,
        depth=ready.depth,
        sensor=ready.sensor,
    )
    return model, dataclasses.replace(run, noise=ready.noise)


@dataclasses.dataclass(frozen=True, eq=False)
class PreparedCapture:
    """A capture loaded, filtered and registered, ready to check elements on: ``depth`` (H, W)
    float64 metres, NaN = no data; ``sensor`` the noise model and ``noise`` why (a sentence)."""

    capture: Capture
    depth: np.ndarray
    sensor: NoiseModel
    noise: str
    registration: Registration


def prepare_capture(
    model: Model,
    capture_path,
    *,
    obs_path=None,
    stakes_path=None,
    stakes_crs: str = "project",
    similarity: bool = False,
    sensor: str | None = None,
) -> PreparedCapture:
    """Load a capture, filter it with its noise model and register it with the stakes, as
    :func:`check_files` does before checking (stakes and observations as it takes them)."""
    from fv_vision.capture import load_capture

    from .register import register_capture

    capture = load_capture(capture_path)
    model_of_noise, why = noise_model(capture, sensor=sensor)
    depth = filter_capture(capture, sensor=model_of_noise)
    registration = register_capture(
        model,
        capture,
        depth=depth,
        obs_path=obs_path,
        stakes_path=stakes_path,
        stakes_crs=stakes_crs,
        similarity=similarity,
        sensor=model_of_noise,
    )
    return PreparedCapture(capture, depth, model_of_noise, why, registration)


def write_outputs(
    model: Model,
    run: CheckRun,
    *,
    out,
    report=None,
    html=None,
    bcf=None,
    bcf_version: str = "2.1",
    targets=None,
    targets_frame: str = "project",
    robot_base: np.ndarray | None = None,
    inputs: tuple = (),
) -> None:
    """Write the annotated IFC and, when asked, the JSON and HTML reports and the BCF topics
    (:func:`fv_bim.bcf_export.write_bcf`, referring to the annotated IFC): all of them or,
    when one fails, none (an earlier run's files stay as they were). ``targets``: where to
    write the as-built targets JSON (:func:`fv_bim.targets.as_built_targets`) in
    ``targets_frame``, "project", "camera" (this run's registration) or "robot" (through
    ``robot_base``, (4, 4) robot base -> project)."""
    from fv_vision.output import all_or_nothing, write_json, write_text

    from .bcf_export import write_bcf
    from .report import write_report_html, write_report_json
    from .targets import targets_csv, targets_json
    from .writeback import check_ifc_path, write_deviations

    check_ifc_path(out, inputs=(model.path, *inputs))
    aims = _as_built_targets(run, targets_frame, robot_base) if targets else None
    paths = [p for p in (out, report, html, bcf, targets) if p]
    with all_or_nothing(paths, inputs=inputs) as temps:
        written = iter(temps)
        write_deviations(model, run.elements, next(written), inputs=inputs)
        if report:
            write_report_json(run, next(written), inputs=inputs)
        if html:
            write_report_html(run, next(written), inputs=inputs)
        if bcf:
            write_bcf(
                run,
                next(written),
                model=model,
                version=bcf_version,
                ifc_name=Path(out).name,
                inputs=inputs,
            )
        if targets and str(targets).lower().endswith(".csv"):
            write_text(next(written), targets_csv([aims]), inputs=inputs)
        elif targets:
            write_json(next(written), targets_json(aims, file=run.model_path), inputs=inputs)


def _as_built_targets(run: CheckRun, frame: str, robot_base):
    """The run's as-built targets in ``frame`` (the camera's is the run's registration)."""
    from .targets import as_built_targets

    transform = {"project": None, "camera": run.registration.matrix}.get(frame, robot_base)
    return as_built_targets(run, transform=transform, frame=frame)


class _Context:
    """What every element check of one run shares."""

    def __init__(self, model, capture, registration, depth, tolerance, checked_at, sensor):
        self.model = model
        self.capture = capture
        self.registration = registration
        self.depth = depth
        self.tolerance = tolerance
        self.checked_at = checked_at
        self.sensor = sensor  # the noise model plane growth uses everywhere
        self.source = capture_source(capture.source)  # hashed once for every element

    def check_element(self, global_id: str) -> ElementCheck:
        element = self.model.by_guid(global_id)
        groups, by_member = faces_by_member(self.model, element)
        eye = self.registration.matrix[:3, 3]
        face = visible_face(self.model, element, seen_from=eye, groups=groups)
        seed = guided_seed(face, self.registration, self.capture.intrinsics, name=_label(element))
        region, match = self._grow_on_face(face, seed)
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
        guided = self._measure(region, face)
        members = self._members(element, face, region, guided, by_member)
        return self._guided_check(element, face, region, guided, members=members)

    def check_seed(self, seed: tuple[int, int]) -> ElementCheck:
        extraction = extract_frame(self.capture, seed, depth=self.depth, sensor=self.sensor)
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

    # --- the plan-guided measurement ------------------------------------------------------

    def _grow_on_face(self, face: FacePolygon, seed: tuple[int, int]):
        """The region grown at ``seed`` and how well it shows ``face``. A frame of boards a
        few pixels wide can put the seed on a board's side face or on its edge: then the
        middles of the face's largest boards are tried (at most :data:`MAX_SEEDS`), and the
        first region that shows the face is kept; otherwise the first one is returned."""
        intrinsics = self.capture.intrinsics
        attempts = []
        for index, pixel in enumerate(self._face_seeds(face, seed)):
            # Only the kept region's warnings are the user's: the others grew on other faces.
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always")
                try:
                    region = grow_plane(self.depth, intrinsics, pixel, sensor=self.sensor)
                except FvError:
                    if index == 0:
                        raise
                    continue
            match = self._region_match(face, region)
            attempts.append((region, match, said))
            if match.plausible:
                break
        region, match, said = attempts[-1] if attempts[-1][1].plausible else attempts[0]
        for warning in said:
            warnings.warn_explicit(
                warning.message, warning.category, warning.filename, warning.lineno
            )
        return region, match

    def _face_seeds(self, face: FacePolygon, seed: tuple[int, int]):
        yield seed
        intrinsics = self.capture.intrinsics
        boards = sorted(face.group.faces, key=lambda f: -f.area)[: MAX_SEEDS - 1]
        for board in boards:
            ring = shapely.Polygon(face.to_plane(board.loops[0])).buffer(0)
            if ring.is_empty or not isinstance(ring, shapely.Polygon):
                continue
            label = polylabel(ring, tolerance=1e-4)
            centre = self.registration.to_camera(face.from_plane(np.array([[label.x, label.y]])))
            if centre[0, 2] <= 0:
                continue
            u, v = intrinsics.project(centre[0])
            if 2 <= u < intrinsics.width - 2 and 2 <= v < intrinsics.height - 2:
                yield int(round(u)), int(round(v))

    def _region_match(self, face: FacePolygon, region: PlaneRegion) -> FaceMatch:
        """How well a grown region shows a planned face: plane angle and offset (project
        frame), and the overlap in the image of the region with the projected face."""
        normal = self.registration.direction_to_project(region.normal)
        point = self.registration.to_project(-region.d * np.asarray(region.normal))
        angle = np.degrees(np.arccos(np.clip(abs(float(normal @ face.normal)), 0.0, 1.0)))
        centre = face.from_plane(np.array([face.polygon.centroid.coords[0]]))[0]
        offset = abs(float(normal @ (centre - point)))
        planned = self._face_mask(face, region.mask.shape)
        union = np.count_nonzero(planned | region.mask)
        overlap = np.count_nonzero(planned & region.mask) / union if union else 0.0
        return FaceMatch(angle_deg=float(angle), offset=offset, overlap=float(overlap))

    def _face_mask(self, face: FacePolygon, shape) -> np.ndarray:
        """(H, W) bool: the pixels the planned face projects onto (its part in front)."""
        image = np.zeros(shape, np.uint8)
        rings = []
        for loop in (face.outer, *face.holes):
            camera = self.registration.to_camera(loop)
            camera = camera[camera[:, 2] > 1e-3]
            if len(camera) >= 3:
                pixels = self.capture.intrinsics.project(camera)
                pixels = np.clip(pixels, -1e5, 1e5)
                rings.append(np.round(16 * pixels).astype(np.int32).reshape(-1, 1, 2))
        if rings:
            cv2.fillPoly(image, rings, 1, shift=4)
        return image.astype(bool)

    def _measure(self, region: PlaneRegion, face: FacePolygon) -> GuidedFace:
        intrinsics = self.capture.intrinsics
        seed_ray = intrinsics.rays(np.array(region.seed[0], float), np.array(region.seed[1], float))
        distance = float(-region.d / (seed_ray @ region.normal)) * float(np.linalg.norm(seed_ray))
        noise_px = float(region.rms) * 0.5 * (intrinsics.fx + intrinsics.fy) / max(distance, 1e-3)
        return measure_face(
            region,
            (face.outer, *face.holes),
            intrinsics=intrinsics,
            registration=self.registration,
            tolerance=self.tolerance,
            noise_px=noise_px,
            depth=self.depth,
        )

    def _guided_check(
        self, element, face: FacePolygon, region, guided: GuidedFace, *, members=()
    ) -> ElementCheck:
        matched = guided.matched
        measured_loops, measured_px = guided.loops_seen()
        return self._record(
            element,
            face,
            guided.measured[matched],
            guided.planned[matched],
            planned_vertices=len(matched),
            coverage=guided.coverage,
            reason=guided.reason,
            seen_on=region,
            planned_loops=guided.planned_loops,
            measured_loops=measured_loops,
            planned_px=tuple(self._to_pixels(loop) for loop in guided.planned_loops),
            measured_px=measured_px,
            seed=tuple(region.seed),
            region=region.mask,
            members=tuple(members),
        )

    def _members(
        self, element, face: FacePolygon, region: PlaneRegion, guided: GuidedFace, by_member: dict
    ) -> list[ElementCheck]:
        """Each member's own check: from its share of the frame's corners when its face is in
        the frame's plane, else measured on its own face."""
        planned = guided.planned
        shares = member_vertices(face, planned, tolerance=ON_EDGE)
        checks = []
        for member in frame_members(self.model, element):
            if member.GlobalId == element.GlobalId:  # a member is no member of itself
                continue
            if member.GlobalId in face.group.members:
                share = shares.get(member.GlobalId)
                check = self._share_check(member, face, region, guided, share)
            else:
                check = self._own_face_check(member, face, by_member.get(member.GlobalId, []))
            if check is not None:
                checks.append(check)
        return checks

    def _share_check(
        self,
        member,
        face: FacePolygon,
        region: PlaneRegion,
        guided: GuidedFace,
        on_member: MemberVertices | None,
    ) -> ElementCheck:
        """A member in the frame's plane: the frame's measured corners on its face, each
        displacement split by the member's edges through the corner (``MemberVertices``)."""
        planned_all, matched = guided.planned, guided.matched
        own_loops = tuple(
            loop for f in face.group.faces if f.member == member.GlobalId for loop in f.loops
        )
        if on_member is None:
            on_member = MemberVertices(np.zeros(0, int), np.zeros((0, 3, 3)))
        keep = matched[on_member.indices]
        share = MemberVertices(on_member.indices[keep], on_member.projections[keep])
        member_planned = planned_all[share.indices]
        displacement = guided.measured[share.indices] - member_planned
        member_measured = member_planned + share.displacement(displacement)
        coverage, reason = self._member_coverage(face, guided, own_loops)
        return self._record(
            member,
            face,
            member_measured,
            member_planned,
            planned_vertices=len(on_member.indices),
            coverage=coverage,
            reason=reason,
            seen_on=region,
            planned_loops=own_loops,
        )

    def _member_coverage(self, face: FacePolygon, guided: GuidedFace, own_loops):
        """The share of a member's part of the frame's outline that was measured, and why the
        rest was not. Where a board meets another board in its plane there is no edge for
        any camera to see, so only its part of the frame's outline counts."""
        rings = [face.to_plane(loop) for loop in own_loops]
        outline = shapely.MultiLineString([np.vstack([r, r[:1]]) for r in rings])
        measured, unmeasured = [], []
        for edge in guided.edges:
            loop = guided.planned_loops[edge.loop]
            a, b = face.to_plane(loop[[edge.start, (edge.start + 1) % len(loop)]])
            segment = shapely.LineString([a, b]).buffer(ON_EDGE, cap_style="flat")
            (measured if edge.measured else unmeasured).append((segment, edge))
        everything = shapely.union_all([segment for segment, _ in measured + unmeasured])
        total = outline.intersection(everything).length
        if total <= ON_EDGE:
            return 0.0, "occluded"
        seen = shapely.union_all([segment for segment, _ in measured]) if measured else None
        coverage = outline.intersection(seen).length / total if seen is not None else 0.0
        along = [e for segment, e in unmeasured if outline.intersection(segment).length > ON_EDGE]
        return float(min(coverage, 1.0)), element_reason(along)

    def _own_face_check(self, member, face: FacePolygon, groups) -> ElementCheck | None:
        """A member whose face is not in the frame's plane (a noggin set back, blocking, a
        plate on edge), measured on its own region: seeded inside the part of its face that
        the frame's face does not hide, away from its edges. None when no face of the member
        looks the frame's way (nothing of it can be seen from this side)."""
        own = member_face(groups, face.normal)
        if own is None:
            return None
        eye = self.registration.matrix[:3, 3]
        visible = own.polygon
        if float(face.normal @ eye + face.d) < float(own.normal @ eye + own.d):
            flat = [own.to_plane(loop) for loop in (face.outer, *face.holes)]
            visible = visible.difference(shapely.Polygon(flat[0], flat[1:]).buffer(0))
        pieces = [g for g in getattr(visible, "geoms", [visible]) if isinstance(g, shapely.Polygon)]
        pieces = [p for p in pieces if not p.is_empty]
        if not pieces or sum(p.area for p in pieces) < MIN_VISIBLE_SHARE * own.area:
            return self._member_not_measured(member, own, "occluded")
        label = polylabel(max(pieces, key=lambda p: p.area), tolerance=1e-4)
        centre = self.registration.to_camera(own.from_plane(np.array([[label.x, label.y]])))[0]
        intrinsics = self.capture.intrinsics
        if centre[2] <= 0:
            return self._member_not_measured(member, own, "out of view")
        u, v = intrinsics.project(centre)
        if not (2 <= u < intrinsics.width - 2 and 2 <= v < intrinsics.height - 2):
            return self._member_not_measured(member, own, "out of view")
        seed = (int(round(u)), int(round(v)))
        z = self.depth[seed[1], seed[0]]
        band = band_width(self.tolerance, self.registration.rms)
        if np.isfinite(z) and z < centre[2] - band:
            return self._member_not_measured(member, own, "occluded")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FvWarning)
                region = grow_plane(self.depth, intrinsics, seed, sensor=self.sensor)
        except FvError:
            return self._member_not_measured(member, own, "not found")
        match = self._region_match(own, region)
        if not (match.plausible and match.offset <= band):
            # A nearer surface grew there: something in front of the member hides it.
            ray = intrinsics.rays(np.array(float(seed[0])), np.array(float(seed[1])))
            nearer = -region.d / float(ray @ region.normal) < centre[2] - band
            return self._member_not_measured(member, own, "occluded" if nearer else "not found")
        return self._guided_check(member, own, region, self._measure(region, own))

    def _member_not_measured(self, member, own: FacePolygon, reason: str) -> ElementCheck:
        loops = (own.outer, *own.holes)
        nothing = np.zeros((0, 3))
        return self._record(
            member,
            own,
            nothing,
            nothing,
            planned_vertices=sum(len(loop) for loop in loops),
            coverage=0.0,
            reason=reason,
            planned_loops=loops,
        )

    # --- the data-driven outline (checks from seeds) ---------------------------------------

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
        gate = match_gate(self.tolerance, self.registration.rms)
        pairs = pair_vertices(measured, planned, gate=gate)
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
                self._record(
                    member,
                    face,
                    member_measured,
                    member_planned,
                    planned_vertices=len(on_member.indices),
                    reason="not found",
                    seen_on=extraction.region,
                    planned_loops=tuple(
                        next(f.loops for f in face.group.faces if f.member == member_id)
                    ),
                    seed=extraction.outline.seed,
                    region=extraction.region.mask,
                )
            )
        outline = extraction.outline
        return self._record(
            element,
            face,
            pairs.measured,
            pairs.planned,
            planned_vertices=len(planned),
            coverage=_paired_coverage(planned_loops, pairs.planned_index),
            reason="not found",
            seen_on=extraction.region,
            planned_loops=tuple(planned_loops),
            measured_loops=tuple(loops),
            planned_px=tuple(self._to_pixels(loop) for loop in planned_loops),
            measured_px=(outline.outer_px, *outline.holes_px),
            seed=outline.seed,
            region=extraction.region.mask,
            members=tuple(members),
        )

    def _record(
        self,
        entity,
        face: FacePolygon,
        measured,
        planned,
        *,
        planned_vertices,
        coverage=None,
        reason=None,
        seen_on: PlaneRegion | None = None,
        **drawn,
    ) -> ElementCheck:
        """The check of ``entity`` from its matched vertices (``measured[i]`` is the as-built
        ``planned[i]``), measured on the region ``seen_on`` and drawn in ``face``'s frame;
        ``drawn`` are the other ElementCheck fields (loops, pixels, seed, region, members).
        The offsets along, across and out of the element, and its in-plane rotation, are read
        in the axes of its planned loops on ``face`` (an assembly's: its whole face's)."""
        loops = drawn.get("planned_loops") or (face.outer, *face.holes)
        deviation = measure_deviation(
            measured,
            planned,
            tolerance=self.tolerance,
            registration_rms=self.registration.rms,
            capture_source=self.source,
            checked_at=self.checked_at,
            planned_vertices=planned_vertices,
            coverage=coverage,
            reason=reason,
            uncertainty=self._uncertainty(measured, planned, seen_on),
            axes=face_axes(loops, normal=face.normal),
        )
        return ElementCheck(
            global_id=entity.GlobalId,
            ifc_class=entity.is_a(),
            name=getattr(entity, "Name", None),
            deviation=deviation,
            planned=planned,
            measured=measured,
            face_origin=face.origin,
            face_axes=face.axes,
            **drawn,
        )

    def _uncertainty(self, measured, planned, region: PlaneRegion | None) -> float:
        """The 95 % half-width of the Hausdorff distance of these matched vertices, metres:
        their corners' noise on ``region`` and the registration's (NaN with no vertices, and
        for a registration without a covariance: a band without the pose would claim too
        much)."""
        if region is None or not len(measured) or self.registration.covariance is None:
            return math.nan
        intrinsics = self.capture.intrinsics
        camera = self.registration.to_camera(np.asarray(measured, np.float64))
        noise = edge_noise_px(region.mask, intrinsics, region.normal, region.d, region.rms)
        corners = corner_covariances(camera, intrinsics, region.normal, region.d, noise)
        return deviation_uncertainty(
            camera, corners, planned, self.registration.matrix, self.registration.covariance
        )

    def _to_pixels(self, loop: np.ndarray) -> np.ndarray:
        return self.capture.intrinsics.project(self.registration.to_camera(loop))


def _paired_coverage(loops: Sequence[np.ndarray], paired: np.ndarray) -> float:
    """The share of the planned outline's length whose edges have both ends paired."""
    seen = np.zeros(sum(len(loop) for loop in loops), bool)
    seen[paired] = True
    total = measured = 0.0
    first = 0
    for loop in loops:
        lengths = np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)
        ends = seen[first : first + len(loop)]
        total += float(lengths.sum())
        measured += float(lengths[ends & np.roll(ends, -1)].sum())
        first += len(loop)
    return measured / total if total > 0 else 0.0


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
