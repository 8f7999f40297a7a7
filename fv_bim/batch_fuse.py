"""One element seen in several captures: its views' figures fused by their uncertainties.

Each capture that measured an element gives one view: a :class:`fv_bim.results.Deviation`
with its ``uncertainty`` (the 95 % half-width of the Hausdorff distance). Views with a
verdict (enough of the element seen) and a known uncertainty are combined by inverse-variance
weighting: each figure (Hausdorff, mean and RMS deviation, the offsets in the project's and the
member's axes, the turn in the face, the registration RMS) is the mean of the views' weighted
by ``1 / uncertainty²``, and the fused uncertainty is ``1 / sqrt(sum(1 / uncertainty²))`` —
three equally good views give ``1/√3`` of one's. This takes the views' errors as independent:
each capture has its own registration and its own sensor noise.

Views that disagree are not averaged away: two views disagree when their offsets, or their
Hausdorff distances, differ by more than their combined band ``sqrt(u_i² + u_j²)``. Then the
element keeps the figures of its worst view (largest Hausdorff distance), its ``Method`` says
so, and :attr:`FusedElement.disagreement` says which views and by how much (the batch report
and index show it). Views without a verdict (too little seen) are listed but not combined;
an element no view measured keeps the view that saw most of it.

Example: three views of 4 mm uncertainty each, offsets 1 mm apart.

    >>> import datetime
    >>> when = datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc)
    >>> def view(x, name):
    ...     dev = Deviation(0.006, 0.004, 0.005, np.array([x, 0.0, 0.0]), 0.02, 0.002, 8,
    ...                     f"{name} sha256:0", "FrameVision plane-growing", when, uncertainty=0.004)
    ...     return View(name, dev)
    >>> fused = fuse_views([view(0.010, "a.npz"), view(0.011, "b.npz"), view(0.012, "c.npz")])
    >>> round(fused.deviation.uncertainty / 0.004, 3), fused.deviation.offset.round(4).tolist()
    (0.577, [0.011, 0.0, 0.0])
    >>> fused.disagreement is None, fused.deviation.method
    (True, 'FrameVision plane-growing, fused from 3 views')
"""

from __future__ import annotations

import dataclasses
import datetime
import itertools
import math
from collections.abc import Sequence

import numpy as np

from .results import Deviation

__all__ = [
    "View",
    "FusedElement",
    "fuse_views",
    "deviation_to_dict",
    "deviation_from_dict",
    "LABEL_LENGTH",
]

#: An IfcLabel holds at most this many characters (``CaptureSource``, ``Method``).
LABEL_LENGTH = 255


@dataclasses.dataclass(frozen=True, eq=False)
class View:
    """One capture's check of an element: the capture's name (as the manifest gives it) and
    the deviation it measured."""

    capture: str
    deviation: Deviation

    @property
    def uncertainty(self) -> float:
        """Metres, the view's 95 % half-width (NaN when unknown)."""
        return self.deviation.uncertainty

    @property
    def usable(self) -> bool:
        """Whether the view has a verdict and a known positive uncertainty to weigh it by."""
        u = self.deviation.uncertainty
        return self.deviation.measured and math.isfinite(u) and u > 0


@dataclasses.dataclass(frozen=True, eq=False)
class FusedElement:
    """An element's result over the batch: identity, the deviation written into its property
    set, every view, which of them were combined (indices into ``views``) and, when views
    disagree, a sentence that says how (else None). ``part_of``: the assembly it was checked
    with (None for an assembly)."""

    global_id: str
    ifc_class: str
    name: str | None
    part_of: str | None
    deviation: Deviation
    views: tuple[View, ...]
    combined: tuple[int, ...]
    disagreement: str | None = None


def fuse_views(
    views: Sequence[View],
    *,
    global_id: str = "",
    ifc_class: str = "",
    name: str | None = None,
    part_of: str | None = None,
) -> FusedElement:
    """Fuse one element's ``views`` (at least one) as the module says."""
    if not views:
        raise ValueError("fuse_views needs at least one view")
    views = tuple(views)
    usable = [i for i, v in enumerate(views) if v.usable]
    identity = {"global_id": global_id, "ifc_class": ifc_class, "name": name, "part_of": part_of}
    if not usable:
        measured = [i for i, v in enumerate(views) if v.deviation.measured]
        pick = measured or range(len(views))
        best = max(pick, key=lambda i: views[i].deviation.coverage)
        return FusedElement(
            **identity, deviation=views[best].deviation, views=views, combined=(best,)
        )
    if len(usable) == 1:
        return FusedElement(
            **identity, deviation=views[usable[0]].deviation, views=views, combined=tuple(usable)
        )
    chosen = [views[i] for i in usable]
    disagreement = _disagreement(chosen)
    if disagreement is not None:
        worst = max(usable, key=lambda i: views[i].deviation.hausdorff)
        deviation = dataclasses.replace(
            views[worst].deviation,
            method=_label(
                f"{views[worst].deviation.method}, worst of {len(usable)} disagreeing views"
            ),
        )
        return FusedElement(
            **identity,
            deviation=deviation,
            views=views,
            combined=(worst,),
            disagreement=disagreement,
        )
    return FusedElement(**identity, deviation=_combine(chosen), views=views, combined=tuple(usable))


def _combine(views: Sequence[View]) -> Deviation:
    devs = [v.deviation for v in views]
    weights = np.array([1.0 / d.uncertainty**2 for d in devs])
    weights = weights / weights.sum()

    def mean(values) -> float:
        return float(np.dot(weights, np.asarray(values, np.float64)))

    local = None
    if all(d.offset_local is not None for d in devs):
        local = weights @ np.array([d.offset_local for d in devs])
    rotations = [d.rotation_in_plane for d in devs]
    rotation = mean(rotations) if all(r is not None for r in rotations) else None
    first = devs[0]
    return Deviation(
        hausdorff=mean([d.hausdorff for d in devs]),
        mean=mean([d.mean for d in devs]),
        rms=mean([d.rms for d in devs]),
        offset=weights @ np.array([d.offset for d in devs]),
        tolerance=first.tolerance,
        registration_rms=mean([d.registration_rms for d in devs]),
        matched_vertices=max(d.matched_vertices for d in devs),
        capture_source=_sources(views),
        method=_label(f"{first.method}, fused from {len(devs)} views"),
        checked_at=max(d.checked_at for d in devs),
        planned_vertices=max(d.planned_vertices for d in devs),
        coverage=max(d.coverage for d in devs),
        uncertainty=float(1.0 / math.sqrt(sum(1.0 / d.uncertainty**2 for d in devs))),
        offset_local=local,
        rotation_in_plane=rotation,
    )


def _disagreement(views: Sequence[View]) -> str | None:
    """The worst pair of views whose offsets or Hausdorff distances differ beyond their
    combined band, as a sentence; None when all agree."""
    worst = None
    for a, b in itertools.combinations(views, 2):
        band = math.hypot(a.uncertainty, b.uncertainty)
        offset = float(np.linalg.norm(a.deviation.offset - b.deviation.offset))
        distance = abs(a.deviation.hausdorff - b.deviation.hausdorff)
        excess = max(offset, distance) / band
        if excess > 1 and (worst is None or excess > worst[0]):
            what = "offsets" if offset >= distance else "Hausdorff distances"
            worst = (excess, a, b, what, max(offset, distance), band)
    if worst is None:
        return None
    _, a, b, what, by, band = worst
    return (
        f"views {a.capture} and {b.capture} disagree: their {what} differ by "
        f"{1000 * by:.1f} mm, beyond their combined 95 % band of {1000 * band:.1f} mm."
    )


def _sources(views: Sequence[View]) -> str:
    """``CaptureSource`` of a fused element: the captures' names, shortened to fit a label
    (their SHA-256 are in the batch report)."""
    names = [v.capture for v in views]
    text = ", ".join(names)
    for kept in range(len(names) - 1, 0, -1):
        if len(text) <= LABEL_LENGTH:
            break
        text = f"{', '.join(names[:kept])} and {len(names) - kept} more"
    return _label(text)


def _label(text: str) -> str:
    return text if len(text) <= LABEL_LENGTH else text[: LABEL_LENGTH - 1] + "…"


def deviation_to_dict(deviation: Deviation) -> dict:
    """A :class:`Deviation` as JSON-ready fields (metres, radians; None for NaN), read back
    by :func:`deviation_from_dict` (the batch's cache and its workers' answers)."""

    def number(value):
        return None if value is None or not math.isfinite(value) else float(value)

    return {
        "hausdorff": number(deviation.hausdorff),
        "mean": number(deviation.mean),
        "rms": number(deviation.rms),
        "offset": [number(v) for v in deviation.offset],
        "tolerance": float(deviation.tolerance),
        "registration_rms": number(deviation.registration_rms),
        "matched_vertices": int(deviation.matched_vertices),
        "planned_vertices": int(deviation.planned_vertices),
        "coverage": float(deviation.coverage),
        "reason": deviation.reason,
        "uncertainty": number(deviation.uncertainty),
        "offset_local": None
        if deviation.offset_local is None
        else [number(v) for v in deviation.offset_local],
        "rotation_in_plane": number(deviation.rotation_in_plane),
        "capture_source": deviation.capture_source,
        "method": deviation.method,
        "checked_at": deviation.checked_at.isoformat(),
    }


def deviation_from_dict(data: dict) -> Deviation:
    """The :class:`Deviation` that :func:`deviation_to_dict` wrote."""

    def number(value) -> float:
        return math.nan if value is None else float(value)

    local = data.get("offset_local")
    rotation = data.get("rotation_in_plane")
    return Deviation(
        hausdorff=number(data["hausdorff"]),
        mean=number(data["mean"]),
        rms=number(data["rms"]),
        offset=np.array([number(v) for v in data["offset"]]),
        tolerance=float(data["tolerance"]),
        registration_rms=number(data["registration_rms"]),
        matched_vertices=int(data["matched_vertices"]),
        capture_source=data["capture_source"],
        method=data["method"],
        checked_at=datetime.datetime.fromisoformat(data["checked_at"]),
        planned_vertices=int(data["planned_vertices"]),
        coverage=float(data["coverage"]),
        reason=data.get("reason"),
        uncertainty=number(data.get("uncertainty")),
        offset_local=None if local is None else np.array([number(v) for v in local]),
        rotation_in_plane=None if rotation is None else float(rotation),
    )
