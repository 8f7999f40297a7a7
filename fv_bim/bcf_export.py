"""BCF topics for what a check found out of tolerance, to hand to whoever fixes the framing.

``fv check --bcf OUT.bcf`` (and the Blender add-on's Export BCF) writes one BCF topic per
checked element whose verdict is FAIL or INCONCLUSIVE (:data:`TOPIC_VERDICTS`; an element NOT
MEASURED has no figures to act on and gets none unless asked for). Each topic carries:

- a title with the figures (``IfcMember stud 2 2S$hMQ…: 25.9 mm beyond 20 mm tolerance``) and
  a description with the Hausdorff distance, its 95 % band, mean, RMS, offset, coverage,
  capture, model and when it was checked;
- one viewpoint: the element's GlobalId selected and coloured by its verdict
  (:data:`VERDICT_COLORS`; an assembly's members by theirs), and a perspective camera that is
  the registered capture camera — position, direction (+z), up (−y) in the project frame
  (IFC world coordinates, metres, as BCF's are) and the capture's vertical field of view —
  so that opening the topic looks at the element as the camera saw it;
- a snapshot: the depth image around the element with its planned outline (magenta), its
  measured outline (white) and an arrow at each matched vertex from planned to as-built in
  the colour of its distance against the tolerance (PNG, ``snapshot.png``).

BCF 2.1 is written by default (Solibri reads 2.1, not the 3.0 files IfcOpenShell's ``bcf``
library writes); 3.0 on request. The viewpoint is ``viewpoint.bcfv`` and every viewpoint has
its snapshot, as BIMcollab needs. 2.1's schema allows a field of view of 45–60° only: the
capture's is clamped into it there (a D4xx depth stream's is about 58°).

Example: the bundled rectangle frame, whose centre stud is 25 mm off its layout.

    >>> import tempfile, zipfile
    >>> from fv_samples import sample_path
    >>> from fv_bim.check import check_files
    >>> model, run = check_files(sample_path("rectangle_extrusion.ifc"),
    ...                          sample_path("captures/rectangle_stud_25mm.npz"),
    ...                          obs_path=sample_path("captures/rectangle_stud_25mm.obs.csv"),
    ...                          elements=["0phgXNje1PWPPAgyrtMffC"])
    >>> out = Path(tempfile.mkdtemp()) / "issues.bcf"
    >>> topics = write_bcf(run, out, model=model)
    >>> "2S$hMQbHTNpOfjKjV0_HAC" in [t.global_id for t in topics]  # the stud
    True
    >>> sorted({name.split("/")[-1] for name in zipfile.ZipFile(out).namelist()} - {""})
    ['bcf.version', 'markup.bcf', 'project.bcfp', 'snapshot.png', 'viewpoint.bcfv']
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import os
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from fv_vision.camera import Intrinsics
from fv_vision.errors import FvError, OutputError
from fv_vision.output import atomic_path
from fv_vision.overlay import colorize_depth

from .report_html import VERDICT_COLORS as REPORT_COLORS
from .results import VERDICTS, CheckRun, ElementCheck, Registration, deviation_state

__all__ = [
    "write_bcf",
    "bcf_topics",
    "camera_view",
    "render_snapshot",
    "CameraView",
    "Topic",
    "BCF_VERSIONS",
    "TOPIC_VERDICTS",
    "VERDICT_COLORS",
    "VIEWPOINT_FILE",
    "SNAPSHOT_FILE",
]

BCF_VERSIONS = ("2.1", "3.0")
#: The verdicts that get a topic unless told otherwise.
TOPIC_VERDICTS = ("FAIL", "INCONCLUSIVE")
#: A component's colour in the viewpoint by its verdict (RRGGBB, as BCF writes colours): the
#: HTML report's green, red and amber, grey for an element not measured.
VERDICT_COLORS = {verdict: c.lstrip("#").upper() for verdict, c in REPORT_COLORS.items()}
#: The one viewpoint's and its snapshot's names in a topic's folder (BIMcollab reads a 2.1
#: topic's viewpoint from ``viewpoint.bcfv`` only).
VIEWPOINT_FILE = "viewpoint.bcfv"
SNAPSHOT_FILE = "snapshot.png"
#: BCF 2.1's schema limits FieldOfView to this range, degrees.
FOV_RANGE_21 = (45.0, 60.0)
AUTHOR = "FrameVision"
PRIORITIES = {"FAIL": "High", "INCONCLUSIVE": "Normal", "NOT_MEASURED": "Low", "PASS": "Low"}
#: Topic GUIDs are UUID 5 of the run and the element under this namespace: the same run
#: exported twice gives the same topics, another check new ones.
_NAMESPACE = uuid.UUID("6f0b8a52-3c1e-5d27-9a0e-4b7c1f2e9d13")

_SNAPSHOT_WIDTH = 640
_BANNER_H = 44
_PLANNED_BGR = (200, 60, 255)  # the report's magenta, #ff3cc8
_MEASURED_BGR = (255, 255, 255)
_STATE_BGR = {"within": (55, 127, 26), "near": (11, 134, 212), "beyond": (40, 40, 198)}
_EXAGGERATIONS = (1, 2, 5, 10, 20, 50, 100)
#: An arrow shorter than this on the snapshot (pixels) is lengthened by a stated factor.
_VISIBLE_ARROW_PX = 24.0
_SUBPIXEL = 4


@dataclasses.dataclass(frozen=True)
class CameraView:
    """A BCF perspective camera, project frame (IFC world coordinates), metres.

    position : (3,) float64, metres. direction, up : (3,) float64 unit vectors (the camera's
    +z and −y). field_of_view : degrees, vertical (the image's rows). aspect_ratio : width /
    height of the image.
    """

    position: np.ndarray
    direction: np.ndarray
    up: np.ndarray
    field_of_view: float
    aspect_ratio: float


@dataclasses.dataclass(frozen=True)
class Topic:
    """One topic's content, whatever the BCF version: ``colors`` maps a GlobalId to RRGGBB;
    ``snapshot`` is the PNG's bytes."""

    guid: str
    viewpoint_guid: str
    global_id: str
    verdict: str
    title: str
    description: str
    priority: str
    labels: tuple[str, ...]
    colors: dict[str, str]
    snapshot: bytes


def camera_view(registration: Registration, intrinsics: Intrinsics) -> CameraView:
    """The registered capture camera as BCF's perspective camera.

    The registration's matrix maps the camera frame (x right, y down, z forward) to the
    project frame: its translation is where the camera is, its +z column where it looks and
    its −y column its up; the field of view is the image's vertical one, ``2 atan(H / 2 fy)``.

    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=848, height=480, fx=420.0, fy=420.0, ppx=424.0, ppy=240.0)
    >>> down = np.array([[1.0, 0, 0, 2], [0, 0, 1, 3], [0, -1, 0, 4], [0, 0, 0, 1]])
    >>> view = camera_view(Registration(down, 0.001, {}), cam)
    >>> view.position.tolist(), view.direction.tolist(), view.up.tolist()
    ([2.0, 3.0, 4.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    >>> round(view.field_of_view, 2), round(view.aspect_ratio, 3)
    (59.49, 1.767)
    """
    matrix = np.asarray(registration.matrix, np.float64)
    direction = registration.direction_to_project(np.array([0.0, 0.0, 1.0]))
    up = registration.direction_to_project(np.array([0.0, -1.0, 0.0]))
    fov = math.degrees(2.0 * math.atan(intrinsics.height / (2.0 * intrinsics.fy)))
    return CameraView(
        position=matrix[:3, 3].copy(),
        direction=direction / np.linalg.norm(direction),
        up=up / np.linalg.norm(up),
        field_of_view=fov,
        aspect_ratio=intrinsics.width / intrinsics.height,
    )


def write_bcf(
    run: CheckRun,
    path: str | os.PathLike,
    *,
    model=None,
    intrinsics: Intrinsics | None = None,
    version: str = "2.1",
    verdicts: Sequence[str] = TOPIC_VERDICTS,
    ifc_name: str | None = None,
    inputs: Iterable = (),
) -> list[Topic]:
    """Write the BCF file of ``run``: one topic per checked element whose verdict is in
    ``verdicts``, atomically, never over one of ``inputs``; returns the topics written.

    model : the checked :class:`fv_bim.model.Model`, for the IfcProject's GlobalId and name
    in the topics' header (without it the header names the file only). intrinsics : the
    capture's depth intrinsics (field of view, snapshot); read from ``run.capture_path`` when
    not given. version : "2.1" (default) or "3.0". ifc_name : the IFC file the topics refer
    to (the header's Filename); default the plan's. A run with no such element gives a BCF
    with no topic.
    """
    if version not in BCF_VERSIONS:
        raise FvError(f"BCF version {version!r}: expected one of {', '.join(BCF_VERSIONS)}.")
    unknown = [v for v in verdicts if v not in VERDICTS]
    if unknown:
        raise FvError(
            f"verdicts {', '.join(map(repr, unknown))}: expected some of {', '.join(VERDICTS)}."
        )
    if intrinsics is None:
        intrinsics = run.intrinsics or _capture_intrinsics(run)
    topics = bcf_topics(run, intrinsics, verdicts=verdicts)
    view = camera_view(run.registration, intrinsics)
    project = _project_of(model, run)
    header = _Header(
        filename=ifc_name or Path(run.model_path).name,
        ifc_project=project[0],
        date=run.checked_at,
    )
    writer = _write_21 if version == "2.1" else _write_30
    with atomic_path(path, inputs=inputs) as temp:
        writer(temp, topics, view, header, project_name=project[1], run=run)
    return topics


def bcf_topics(
    run: CheckRun, intrinsics: Intrinsics, *, verdicts: Sequence[str] = TOPIC_VERDICTS
) -> list[Topic]:
    """The topics of ``run``: each checked element (assemblies and members, in the report's
    order) whose verdict is in ``verdicts``, with its snapshot."""
    depth_rgb = colorize_depth(np.asarray(run.depth, np.float64))
    topics = []
    for check in run.all_checks:
        verdict = check.deviation.verdict
        if verdict not in verdicts:
            continue
        image = render_snapshot(
            check,
            depth_rgb,
            registration=run.registration,
            intrinsics=intrinsics,
            tolerance=run.tolerance,
        )
        ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if not ok:
            raise OutputError(f"the snapshot of {check.global_id} could not be encoded as PNG.")
        key = f"{run.model_path}|{run.capture_path}|{run.checked_at.isoformat()}|{check.global_id}"
        colors = {check.global_id: VERDICT_COLORS[verdict]}
        colors |= {m.global_id: VERDICT_COLORS[m.deviation.verdict] for m in check.members}
        topics.append(
            Topic(
                guid=str(uuid.uuid5(_NAMESPACE, key)),
                viewpoint_guid=str(uuid.uuid5(_NAMESPACE, key + "|viewpoint")),
                global_id=check.global_id,
                verdict=verdict,
                title=_title(check),
                description=_description(check, run),
                priority=PRIORITIES[verdict],
                labels=("FrameVision", verdict),
                colors=colors,
                snapshot=png.tobytes(),
            )
        )
    return topics


def render_snapshot(
    check: ElementCheck,
    depth_rgb: np.ndarray,
    *,
    registration: Registration,
    intrinsics: Intrinsics,
    tolerance: float,
    width: int = _SNAPSHOT_WIDTH,
) -> np.ndarray:
    """The report's depth picture of one element, as an image: the colourised depth cut to the
    element (a margin around its outlines), enlarged to ``width`` pixels, with the planned
    outline (magenta), the measured outline (white, corners circled), an arrow at each
    matched vertex from planned to as-built coloured by its distance against the tolerance
    (lengthened by a stated factor when too short to see) and a banner with the verdict.

    depth_rgb : (H, W, 3) uint8 RGB (:func:`fv_vision.overlay.colorize_depth`). A member
    drawn without pixel loops gets its project-frame loops projected through the
    registration and ``intrinsics``. Returns (h, width, 3) uint8 RGB.
    """
    planned_px = list(check.planned_px) or _project_loops(
        check.planned_loops, registration, intrinsics
    )
    measured_px = list(check.measured_px) or _project_loops(
        check.measured_loops, registration, intrinsics
    )
    start, end = (
        _project(np.asarray(p, np.float64).reshape(-1, 3), registration, intrinsics)
        for p in (check.planned, check.measured)
    )
    keep = np.isfinite(start).all(axis=1) & np.isfinite(end).all(axis=1)
    start, end = start[keep], end[keep]
    distances = np.linalg.norm(
        np.asarray(check.measured, np.float64) - np.asarray(check.planned, np.float64), axis=1
    )[keep]
    u0, v0, u1, v1 = _crop_box([*planned_px, *measured_px, start, end], depth_rgb.shape[:2])
    scale = width / (u1 - u0)
    height = max(1, int(round((v1 - v0) * scale)))
    crop = np.ascontiguousarray(depth_rgb[v0:v1, u0:u1][:, :, ::-1])  # BGR for OpenCV
    image = cv2.resize(crop, (width, height), interpolation=cv2.INTER_NEAREST)

    def to_image(points: np.ndarray) -> np.ndarray:
        # Pixel (u, v)'s centre is at (u, v) (DESIGN.md); in the enlarged image it is the
        # centre of its scale × scale block.
        shifted = (np.asarray(points, np.float64).reshape(-1, 2) - (u0, v0) + 0.5) * scale - 0.5
        return np.round(shifted * (1 << _SUBPIXEL)).astype(np.int32)

    for loop in planned_px:
        cv2.polylines(image, [to_image(loop)], True, _PLANNED_BGR, 2, cv2.LINE_AA, _SUBPIXEL)
    for loop in measured_px:
        points = to_image(loop)
        cv2.polylines(image, [points], True, _MEASURED_BGR, 2, cv2.LINE_AA, _SUBPIXEL)
        for point in points:
            cv2.circle(
                image,
                tuple(map(int, point)),
                5 << _SUBPIXEL,
                _MEASURED_BGR,
                1,
                cv2.LINE_AA,
                _SUBPIXEL,
            )
    longest = float(np.linalg.norm(end - start, axis=1).max() * scale) if len(start) else 0.0
    factor = next(
        (f for f in _EXAGGERATIONS if longest == 0.0 or longest * f >= _VISIBLE_ARROW_PX),
        _EXAGGERATIONS[-1],
    )
    tips = start + factor * (end - start)
    for a, b, distance in zip(to_image(start), to_image(tips), distances, strict=True):
        colour = _STATE_BGR[deviation_state(float(distance), tolerance)]
        cv2.arrowedLine(
            image,
            tuple(map(int, a)),
            tuple(map(int, b)),
            colour,
            3,
            cv2.LINE_AA,
            _SUBPIXEL,
            tipLength=0.3,
        )
        cv2.circle(image, tuple(map(int, a)), 4 << _SUBPIXEL, colour, -1, cv2.LINE_AA, _SUBPIXEL)
    banner = _banner(check, tolerance, factor, width)
    return np.vstack([banner, image])[:, :, ::-1].copy()


# --- pieces of a topic ----------------------------------------------------------------------


def _title(check: ElementCheck) -> str:
    dev = check.deviation
    who = " ".join(p for p in (check.ifc_class, check.name, check.global_id) if p)
    tol = f"{dev.tolerance * 1000:g} mm"
    if dev.verdict == "FAIL":
        return f"{who}: {_mm(dev.hausdorff)} beyond {tol} tolerance"
    if dev.verdict == "INCONCLUSIVE":
        return (
            f"{who}: {_mm(dev.hausdorff)} ± {_mm(dev.uncertainty)}, inconclusive against "
            f"{tol} tolerance"
        )
    if dev.verdict == "PASS":
        return f"{who}: {_mm(dev.hausdorff)} within {tol} tolerance"
    return f"{who}: not measured ({dev.reason or 'too little seen'})"


def _description(check: ElementCheck, run: CheckRun) -> str:
    dev = check.deviation
    name = f' "{check.name}"' if check.name else ""
    band = f" ± {_mm(dev.uncertainty)} (95 %)" if math.isfinite(dev.uncertainty) else ""
    offset = ", ".join(f"{1000 * c:+.1f}" for c in dev.offset) if dev.measured else "–"
    lines = [
        f"FrameVision check of {check.ifc_class}{name} ({check.global_id}): {dev.verdict}.",
        f"Hausdorff distance {_mm(dev.hausdorff)}{band}; tolerance {dev.tolerance * 1000:g} mm.",
        f"Mean deviation {_mm(dev.mean)}, RMS {_mm(dev.rms)}; offset x, y, z {offset} mm "
        "(as-built minus planned, project frame).",
        f"Coverage {100 * dev.coverage:.0f} % of the planned outline; {dev.matched_vertices} of "
        f"{dev.planned_vertices} planned vertices measured.",
        f"Registration RMS {_mm(run.registration.rms)}.",
        f"Capture: {Path(run.capture_path).name}. Model: {Path(run.model_path).name}. "
        f"Checked at {dev.checked_at.isoformat()}.",
    ]
    if dev.verdict == "INCONCLUSIVE":
        lines.insert(2, "The tolerance lies inside the 95 % band: this capture cannot decide.")
    if not dev.measured:
        lines.insert(2, f"Not measured: {dev.reason or 'too little seen'}.")
    return "\n".join(lines)


def _banner(check: ElementCheck, tolerance: float, factor: int, width: int) -> np.ndarray:
    """Two lines of text over the picture, ASCII (OpenCV's fonts have no ± or ×)."""
    dev = check.deviation
    colour = {"FAIL": (40, 40, 198), "INCONCLUSIVE": (0, 106, 178), "PASS": (55, 127, 26)}
    banner = np.full((_BANNER_H, width, 3), colour.get(dev.verdict, (128, 114, 107)), np.uint8)
    band = f" +/- {_mm(dev.uncertainty)}" if math.isfinite(dev.uncertainty) else ""
    first = f"{dev.verdict}  {check.name or check.global_id}  {_mm(dev.hausdorff)}{band}"
    second = f"tolerance {tolerance * 1000:g} mm; planned magenta, measured white"
    second += f", arrows x{factor}" if factor > 1 else ", arrows to scale"
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(
        banner,
        first.encode("ascii", "replace").decode(),
        (8, 18),
        font,
        0.55,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    cv2.putText(banner, second, (8, 37), font, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return banner


def _project(points: np.ndarray, registration: Registration, intrinsics: Intrinsics) -> np.ndarray:
    """(N, 3) project-frame points → (N, 2) pixels, NaN where behind the camera."""
    camera = registration.to_camera(points)
    pixels = np.full((len(points), 2), np.nan)
    ahead = camera[:, 2] > 1e-6
    if ahead.any():
        pixels[ahead] = intrinsics.project(camera[ahead])
    return pixels


def _project_loops(loops, registration: Registration, intrinsics: Intrinsics) -> list:
    projected = [_project(np.asarray(loop, np.float64), registration, intrinsics) for loop in loops]
    return [p for p in projected if len(p) and np.isfinite(p).all()]


def _crop_box(loops, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1): the outlines with a margin, as the report cuts its depth picture,
    in the image's aspect (as far as the image reaches); the whole image when there is
    nothing to frame."""
    height, width = shape
    points = [np.asarray(loop, np.float64).reshape(-1, 2) for loop in loops if len(loop)]
    points = np.vstack(points) if points else np.zeros((0, 2))
    points = points[np.isfinite(points).all(axis=1)]
    if not len(points):
        return 0, 0, width, height
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.15 * float(max(hi - lo)) + 8
    lo, hi = lo - pad, hi + pad
    # Widened (or heightened) to the image's shape: the snapshot then has the viewpoint
    # camera's aspect, and a stud seen end-on does not make a picture ten times as tall.
    centre, size = (lo + hi) / 2, hi - lo
    aspect = width / height
    size = np.maximum(size, (size[1] * aspect, size[0] / aspect))
    lo, hi = centre - size / 2, centre + size / 2
    u0, v0 = max(0, int(math.floor(lo[0]))), max(0, int(math.floor(lo[1])))
    u1 = min(width, int(math.ceil(hi[0])) + 1)
    v1 = min(height, int(math.ceil(hi[1])) + 1)
    if u1 - u0 < 2 or v1 - v0 < 2:
        return 0, 0, width, height
    return u0, v0, u1, v1


def _mm(metres: float) -> str:
    return f"{metres * 1000:.1f} mm" if math.isfinite(metres) else "–"


def _capture_intrinsics(run: CheckRun) -> Intrinsics:
    from fv_vision.capture import load_capture

    if not run.capture_path:
        raise FvError(
            "the check's capture has no file to read its intrinsics from; pass the capture's "
            "intrinsics to write_bcf."
        )
    return load_capture(run.capture_path, max_frames=1).intrinsics


def _project_of(model, run: CheckRun) -> tuple[str | None, str]:
    """(IfcProject GlobalId or None, the BCF project's name)."""
    stem = Path(run.model_path).stem
    if model is None:
        return None, stem
    projects = model.file.by_type("IfcProject")
    if not projects:
        return None, stem
    return projects[0].GlobalId, projects[0].Name or stem


@dataclasses.dataclass(frozen=True)
class _Header:
    filename: str
    ifc_project: str | None
    date: datetime.datetime


# --- the two versions -----------------------------------------------------------------------


def _write_21(path: Path, topics, view: CameraView, header: _Header, *, project_name, run):
    import bcf.v2.bcfxml
    import bcf.v2.model as mdl
    from bcf.v2.topic import TopicHandler
    from bcf.v2.visinfo import VisualizationInfoHandler
    from xsdata.models.datatype import XmlDateTime

    xml = bcf.v2.bcfxml.BcfXml.create_new(project_name)
    xml.project_info.project.project_id = str(uuid.uuid5(_NAMESPACE, run.model_path))
    when = XmlDateTime.from_datetime(run.checked_at)
    fov = min(max(view.field_of_view, FOV_RANGE_21[0]), FOV_RANGE_21[1])
    for topic in topics:
        handler = TopicHandler(topic_dir=Path(topic.guid))
        handler.markup = mdl.Markup(
            header=mdl.Header(
                file=[
                    mdl.HeaderFile(
                        filename=header.filename,
                        date=XmlDateTime.from_datetime(header.date),
                        ifc_project=header.ifc_project,
                        is_external=True,
                    )
                ]
            ),
            topic=mdl.Topic(
                guid=topic.guid,
                topic_type="Issue",
                topic_status="Open",
                title=topic.title,
                priority=topic.priority,
                labels=list(topic.labels),
                creation_date=when,
                creation_author=AUTHOR,
                description=topic.description,
            ),
            viewpoints=[
                mdl.ViewPoint(
                    viewpoint=VIEWPOINT_FILE, snapshot=SNAPSHOT_FILE, guid=topic.viewpoint_guid
                )
            ],
        )
        info = mdl.VisualizationInfo(
            guid=topic.viewpoint_guid,
            components=mdl.Components(
                selection=mdl.ComponentSelection(
                    component=[mdl.Component(ifc_guid=topic.global_id)]
                ),
                visibility=mdl.ComponentVisibility(default_visibility=True),
                coloring=mdl.ComponentColoring(
                    color=[
                        mdl.ComponentColoringColor(
                            color=colour, component=[mdl.Component(ifc_guid=g) for g in ids]
                        )
                        for colour, ids in _by_colour(topic.colors).items()
                    ]
                ),
            ),
            perspective_camera=mdl.PerspectiveCamera(
                camera_view_point=mdl.Point(**_xyz(view.position)),
                camera_direction=mdl.Direction(**_xyz(view.direction)),
                camera_up_vector=mdl.Direction(**_xyz(view.up)),
                field_of_view=round(fov, 6),
            ),
        )
        handler.viewpoints[VIEWPOINT_FILE] = VisualizationInfoHandler(info, snapshot=topic.snapshot)
        xml.topics[topic.guid] = handler
    xml.save(path)
    xml.close()


def _write_30(path: Path, topics, view: CameraView, header: _Header, *, project_name, run):
    import bcf.v3.bcfxml
    import bcf.v3.model as mdl
    from bcf.v3.topic import TopicHandler
    from bcf.v3.visinfo import VisualizationInfoHandler
    from xsdata.models.datatype import XmlDateTime

    extensions = mdl.Extensions(
        topic_types=mdl.ExtensionsTopicTypes(topic_type=["Issue"]),
        topic_statuses=mdl.ExtensionsTopicStatuses(topic_status=["Open", "Closed"]),
        priorities=mdl.ExtensionsPriorities(priority=sorted(set(PRIORITIES.values()))),
        topic_labels=mdl.ExtensionsTopicLabels(topic_label=["FrameVision", *VERDICTS]),
        users=mdl.ExtensionsUsers(user=[AUTHOR]),
    )
    xml = bcf.v3.bcfxml.BcfXml.create_new(project_name, extensions=extensions)
    xml.project_info.project.project_id = str(uuid.uuid5(_NAMESPACE, run.model_path))
    when = XmlDateTime.from_datetime(run.checked_at)
    for topic in topics:
        handler = TopicHandler(topic_dir=Path(topic.guid))
        handler.markup = mdl.Markup(
            header=mdl.Header(
                files=mdl.HeaderFiles(
                    file=[
                        mdl.File(
                            filename=header.filename,
                            date=XmlDateTime.from_datetime(header.date),
                            ifc_project=header.ifc_project,
                            is_external=True,
                        )
                    ]
                )
            ),
            topic=mdl.Topic(
                guid=topic.guid,
                topic_type="Issue",
                topic_status="Open",
                title=topic.title,
                priority=topic.priority,
                labels=mdl.TopicLabels(label=list(topic.labels)),
                creation_date=when,
                creation_author=AUTHOR,
                description=topic.description,
                viewpoints=mdl.TopicViewpoints(
                    view_point=[
                        mdl.ViewPoint(
                            viewpoint=VIEWPOINT_FILE,
                            snapshot=SNAPSHOT_FILE,
                            guid=topic.viewpoint_guid,
                        )
                    ]
                ),
            ),
        )
        info = mdl.VisualizationInfo(
            guid=topic.viewpoint_guid,
            components=mdl.Components(
                selection=mdl.ComponentSelection(
                    component=[mdl.Component(ifc_guid=topic.global_id)]
                ),
                visibility=mdl.ComponentVisibility(default_visibility=True),
                coloring=mdl.ComponentColoring(
                    color=[
                        mdl.ComponentColoringColor(
                            color=colour,
                            components=mdl.ComponentColoringColorComponents(
                                component=[mdl.Component(ifc_guid=g) for g in ids]
                            ),
                        )
                        for colour, ids in _by_colour(topic.colors).items()
                    ]
                ),
            ),
            perspective_camera=mdl.PerspectiveCamera(
                camera_view_point=mdl.Point(**_xyz(view.position)),
                camera_direction=mdl.Direction(**_xyz(view.direction)),
                camera_up_vector=mdl.Direction(**_xyz(view.up)),
                field_of_view=round(view.field_of_view, 6),
                aspect_ratio=round(view.aspect_ratio, 6),
            ),
        )
        handler.viewpoints[VIEWPOINT_FILE] = VisualizationInfoHandler(info, snapshot=topic.snapshot)
        xml.topics[topic.guid] = handler
    xml.save(path)
    xml.close()


def _by_colour(colors: dict[str, str]) -> dict[str, list[str]]:
    grouped: dict[str, list[str]] = {}
    for global_id, colour in colors.items():
        grouped.setdefault(colour, []).append(global_id)
    return grouped


def _xyz(vector: np.ndarray) -> dict[str, float]:
    return dict(zip("xyz", (float(c) for c in vector), strict=True))
