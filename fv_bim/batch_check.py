"""One capture of a batch, checked where it runs (a local process or a Dask worker).

:func:`check_task` is what a worker runs: it reads the capture itself (the client sends
paths, never depth images), filters and registers it, picks the elements to check — the
entry's, or every element the capture sees (:func:`seen_elements`) — checks each, and
answers with a small JSON-ready dict: the figures of every element checked (the assembly
and its members), the elements it could not check and why, and, when asked, the capture's
own HTML report (:mod:`fv_bim.report_html`) as text. A capture that cannot be used (missing,
broken, stakes that do not register) is an answer too, ``"status": "failed"`` with the one
sentence that says why: one bad capture never stops the others.

"Every element the capture sees": each frame element of the model (``IfcElementAssembly``,
``IfcWallElementedCase``; a member belongs to its frame's check) whose planned face, the side
that looks at the registered camera, lies in front of the camera with at least
:data:`MIN_SEEN_PIXELS` of its area projected inside the image and at least
:data:`MIN_SEEN_SHARE` of that area in the image (a panel cut by the image's edge is left to
the capture that sees it whole), and within :data:`MAX_SEEN_INCIDENCE_DEG` of facing the
camera (the angle between the face's normal and the ray to its centre: seen more obliquely,
boards show their side faces beside their fronts, and a capture aimed at a neighbouring panel
measures the silhouette; that panel is left to the captures that face it). Occlusion is not
reasoned about here: an element hidden behind another is measured, found not to be there,
and reported NOT_MEASURED.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import warnings

from fv_vision.errors import FvError

__all__ = [
    "CaptureTask",
    "check_task",
    "seen_elements",
    "MIN_SEEN_PIXELS",
    "MIN_SEEN_SHARE",
    "MAX_SEEN_INCIDENCE_DEG",
]

#: Pixels of a planned face inside the image below which it is not "seen" by the capture.
MIN_SEEN_PIXELS = 500
#: Share of a planned face's projected area that must be inside the image.
MIN_SEEN_SHARE = 0.8
#: Degrees between a planned face's normal and the ray to its centre beyond which it is not
#: "seen": 89 mm boards 45° off show 4-5 px of side face at 8 mm a pixel, and the measured
#: outline lands on their silhouette (docs/batch.md).
MAX_SEEN_INCIDENCE_DEG = 30.0

_MODELS: dict = {}  # one open model per worker process: (path, size, mtime) -> Model


@dataclasses.dataclass(frozen=True)
class CaptureTask:
    """What a worker needs to check one capture: paths (as strings, so they travel to any
    worker), the elements (None: those it sees), the tolerance (metres), the cache key and
    whether to render the capture's HTML report."""

    key: str
    model: str
    capture: str
    name: str
    stakes: str | None
    obs: str | None
    elements: tuple[str, ...] | None
    tolerance: float
    html: bool


def check_task(task: CaptureTask) -> dict:
    """Check one capture; never raises for a bad input (the answer says ``failed``)."""
    start = time.perf_counter()
    answer = {"key": task.key, "capture": task.name, "status": "failed", "error": None}
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            answer |= _check(task)
        answer["warnings"] = sorted({str(w.message) for w in said})
    except FvError as error:
        answer["error"] = str(error)
    except Exception as error:  # a bug, or an input no check foresaw: still one sentence
        answer["error"] = f"unexpected {type(error).__name__}: {error}"
    answer["seconds"] = time.perf_counter() - start
    return answer


def _check(task: CaptureTask) -> dict:
    from .check import check_capture, prepare_capture

    model = _model(task.model)
    ready = prepare_capture(model, task.capture, obs_path=task.obs, stakes_path=task.stakes)
    capture, depth, registration = ready.capture, ready.depth, ready.registration
    if task.elements is None:
        wanted, skipped = seen_elements(model, capture.intrinsics, registration), []
    else:
        wanted, skipped = _known(model, task.elements)
    if not wanted:
        why = "; ".join(s["reason"] for s in skipped) or (
            f"none of the model's frames is in view with {MIN_SEEN_PIXELS} pixels or more."
        )
        raise FvError(f"{task.name}: no element to check: {why}")
    common = {"tolerance": task.tolerance, "depth": depth, "sensor": ready.sensor}
    try:
        runs = [check_capture(model, capture, registration, elements=wanted, **common)]
    except FvError:  # find the element that cannot be checked; check the others
        runs = []
        for global_id in wanted:
            try:
                runs.append(
                    check_capture(model, capture, registration, elements=[global_id], **common)
                )
            except FvError as error:
                skipped.append({"global_id": global_id, "reason": str(error)})
    if not runs:
        raise FvError(f"{task.name}: no element could be checked: {skipped[0]['reason']}")
    return {
        "status": "checked",
        "registration_rms": registration.rms,
        "elements": [entry for run in runs for entry in _entries(run)],
        "skipped": skipped,
        "html": _html(runs, task) if task.html else None,
    }


def seen_elements(model, intrinsics, registration) -> list[str]:
    """The GlobalIds of the frame elements the registered capture sees (module docstring's
    rule), in the model's order."""
    import numpy as np
    import shapely

    from .check import FRAME_CLASSES
    from .match import seen_face

    image = shapely.box(0, 0, intrinsics.width, intrinsics.height)
    seen = []
    for ifc_class in FRAME_CLASSES:
        try:
            elements = model.file.by_type(ifc_class)
        except RuntimeError:  # not in this schema (IFC2X3 has no elemented case)
            continue
        for element in elements:
            try:
                face = seen_face(model, element, registration)
            except FvError:
                continue
            loops = [registration.to_camera(loop) for loop in (face.outer, *face.holes)]
            if any(np.any(loop[:, 2] <= 0.05) for loop in loops):
                continue
            if _incidence_deg(loops[0]) > MAX_SEEN_INCIDENCE_DEG:
                continue
            pixels = [intrinsics.project(loop) for loop in loops]
            polygon = shapely.Polygon(pixels[0], pixels[1:]).buffer(0)
            inside = polygon.intersection(image).area
            if inside >= MIN_SEEN_PIXELS and inside >= MIN_SEEN_SHARE * polygon.area:
                seen.append(element.GlobalId)
    return seen


def _incidence_deg(outer) -> float:
    """Degrees between a face's normal and the ray from the camera to its centre; ``outer``
    (K, 3) its outer loop in the camera frame."""
    import numpy as np

    from fv_vision.geometry import newell_normal

    normal = newell_normal(outer - outer[0])
    centre = outer.mean(axis=0)
    cos = abs(float(normal @ centre)) / (np.linalg.norm(normal) * np.linalg.norm(centre))
    return math.degrees(math.acos(min(cos, 1.0)))


def _known(model, elements) -> tuple[list[str], list[dict]]:
    wanted, skipped = [], []
    for global_id in elements:
        try:
            model.by_guid(global_id)
            wanted.append(global_id)
        except FvError as error:
            skipped.append({"global_id": global_id, "reason": str(error)})
    return wanted, skipped


def _entries(run) -> list[dict]:
    from .batch_fuse import deviation_to_dict

    entries = []
    for element in run.elements:
        for check, part_of in ((element, None), *((m, element.global_id) for m in element.members)):
            entries.append(
                {
                    "global_id": check.global_id,
                    "ifc_class": check.ifc_class,
                    "name": check.name,
                    "part_of": part_of,
                    "deviation": deviation_to_dict(check.deviation),
                }
            )
    return entries


def _html(runs, task: CaptureTask) -> str:
    """The capture's own report: one page for all its elements."""
    from .report_html import render_html

    run = runs[0]
    if len(runs) > 1:
        run = dataclasses.replace(run, elements=tuple(e for r in runs for e in r.elements))
    inputs = tuple(p for p in (task.stakes, task.obs) if p)
    return render_html(run, inputs=inputs)


def _model(path: str):
    """The model, opened once per worker process (re-opened when the file changes)."""
    from .model import open_model

    stat = os.stat(path)
    key = (os.path.realpath(path), stat.st_size, stat.st_mtime_ns)
    if key not in _MODELS:
        _MODELS.clear()
        _MODELS[key] = open_model(path)
    return _MODELS[key]
