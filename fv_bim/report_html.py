"""The HTML report of a check: one self-contained page a BIM coordinator reads at a glance.

Top to bottom: a banner (green PASS, red FAIL, amber INCONCLUSIVE, with how many elements
are within the tolerance), the table of every checked element (its GlobalId, the offset in
its own axes — along, across, out of the face — and its turn in the face's plane, the offset
in the project's axes), then per element two pictures — the depth image with the measured
outline (white) and the planned outline projected through the registration (magenta,
dashed), and an elevation: the planned face (grey, each member named on it) and the as-built
outline (blue) in the face's own 2-D frame, seen from the camera, at true scale with a scale
bar and the project's and the element's axes, an arrow at each matched vertex from planned to
as-built, green within the tolerance and red beyond it, plus smaller arrows at the vertices
of members beyond the tolerance — and last the registration's residual per stake. Colours
follow the verdict: a figure beyond the tolerance is red wherever it is shown, amber is kept
for INCONCLUSIVE, and an assembly whose member fails reads FAIL, saying which member.
Deviation arrows are drawn to the same scale as the frame unless they would be too short to
see; then they are lengthened by a stated factor (×2, ×5, ×10, …) and get a scale bar of
their own. Labels are placed where they overlap no other label, vertex or arrow.

The page has no external reference: the depth picture is an inline PNG (base64) under inline
SVG, the styles are inline, nothing is fetched.

Example:
    >>> import datetime, numpy as np
    >>> from fv_bim.results import CheckRun, Deviation, ElementCheck, Registration
    >>> when = datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc)
    >>> dev = Deviation(0.03, 0.02, 0.02, np.array([0.02, 0, 0]), 0.02, 0.002, 1,
    ...                 "scan.npz", "FrameVision", when)
    >>> one = ElementCheck("2wm$rOUkDVYxf97ugwTJKF", "IfcMember", "Stud", dev,
    ...                    planned=np.zeros((1, 3)), measured=np.array([[0.02, 0, 0]]))
    >>> run = CheckRun("frame.ifc", "scan.npz", Registration(np.eye(4), 0.002, {"S1": 0.002}),
    ...                np.ones((4, 4)), (one,), 0.02, when)
    >>> page = render_html(run)
    >>> page.startswith("<!DOCTYPE html>"), "FAIL" in page, "http" in page
    (True, True, False)
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence

import cv2
import numpy as np
import shapely

from fv_vision.overlay import colorize_depth

from .results import CheckRun, ElementCheck, deviation_state

__all__ = [
    "render_html",
    "plan_view_svg",
    "depth_view_svg",
    "tolerance_color",
    "overall_verdict",
    "COLORS",
    "VERDICT_COLORS",
]

#: Colours of a vertex's deviation against the tolerance: within it, beyond it.
COLORS = {"within": "#1a7f37", "beyond": "#c62828"}
#: Colours of the verdicts; amber only for INCONCLUSIVE, so red always means beyond.
VERDICT_COLORS = {
    "PASS": COLORS["within"],
    "FAIL": COLORS["beyond"],
    "INCONCLUSIVE": "#b26a00",
    "NOT_MEASURED": "#6b7280",
}
_LEVEL = {color: level for level, color in COLORS.items()}
_PLANNED_FILL = "#d9dde3"
_PLANNED_LINE = "#4b5563"
_AS_BUILT = "#1565c0"
_MEASURED_PX = "#ffffff"
_PLANNED_PX = "#ff3cc8"
#: Shortest arrow (a fraction of the plan's larger side) that is drawn without lengthening.
_VISIBLE_ARROW = 0.04
#: Member vertices closer than this (metres) to one of the element's are that vertex.
_SAME_VERTEX = 1e-3
_EXAGGERATIONS = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
_PLAN_MAX_W = 880
_PLAN_MAX_H = 600
_PLAN_PAD = 40
#: Average advance of a label character at the page's 12 px label size (Chromium, sans-serif).
_CHAR_PX = 7.0
_MEMBER_NAME = "#374151"
_DEPTH_PX = 440


def render_html(run: CheckRun, *, inputs: tuple = ()) -> str:
    """The report of ``run`` as one HTML document (a str), with nothing outside it."""
    checks = run.all_checks
    within = sum(c.deviation.within_tolerance for c in checks)
    depth_rgb = colorize_depth(np.asarray(run.depth, np.float64))
    sections = [_element_section(element, depth_rgb, run.tolerance) for element in run.elements]
    files = [
        str(p) for p in dict.fromkeys((run.model_path, run.capture_path, *inputs)) if p is not None
    ]
    title = f"FrameVision check — {_name_of_path(run.model_path)}"
    return _PAGE.format(
        title=_e(title),
        defs=_arrow_defs(),
        style=_STYLE,
        banner=_banner(run, within, len(checks)),
        table=_table(run),
        sections="\n".join(sections),
        registration=_registration(run),
        files="".join(f"<li><code>{_e(f)}</code></li>" for f in files),
        checked_at=_e(run.checked_at.isoformat(timespec="seconds")),
    )


def tolerance_color(distance: float, tolerance: float) -> str:
    """The colour of a deviation: green ≤ tolerance, red beyond (however little).

    Example:
        >>> [tolerance_color(d, 0.02) for d in (0.02, 0.0201)] == list(COLORS.values())
        True
    """
    return COLORS["within" if deviation_state(distance, tolerance) == "within" else "beyond"]


def overall_verdict(check: ElementCheck) -> tuple[str, tuple[ElementCheck, ...]]:
    """The verdict of an element with its members' (FAIL before INCONCLUSIVE before
    NOT_MEASURED before PASS), and the members that make it worse than its own figures.

    Example: a frame whose own corners pass and one of whose members fails fails.

        >>> import datetime, numpy as np
        >>> from fv_bim.results import Deviation
        >>> when = datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc)
        >>> dev = lambda h: Deviation(h, h, h, np.zeros(3), 0.02, 0.001, 4, "s", "m", when)
        >>> stud = ElementCheck("b" * 22, "IfcMember", "stud 2", dev(0.03), np.zeros((4, 3)),
        ...                     np.zeros((4, 3)))
        >>> frame = ElementCheck("a" * 22, "IfcElementAssembly", "frame", dev(0.01),
        ...                      np.zeros((4, 3)), np.zeros((4, 3)), members=(stud,))
        >>> verdict, by = overall_verdict(frame)
        >>> verdict, [m.name for m in by]
        ('FAIL', ['stud 2'])
    """
    order = ("FAIL", "INCONCLUSIVE", "NOT_MEASURED", "PASS")
    own = check.deviation.verdict
    worst = min((own, *(m.deviation.verdict for m in check.members)), key=order.index)
    if worst == own:
        return own, ()
    return worst, tuple(m for m in check.members if m.deviation.verdict == worst)


def plan_view_svg(check: ElementCheck, *, tolerance: float) -> str:
    """Inline SVG: the elevation of the planned face and the as-built outline, seen from the
    camera, with the deviation at each vertex, each member named and the axes drawn.

    The 2-D frame is the check's planned-face frame (``face_origin``, ``face_axes``: x
    horizontal, y up, seen from the side the face's normal points to, the camera's).
    Distances are full 3-D distances; arrows show their in-plane part. Returns "" when the
    check has no face frame or fewer than three planned points.
    """
    if check.face_axes is None or len(check.planned) < 3:
        return ""
    origin, axes = check.face_origin, np.asarray(check.face_axes, np.float64)[:2]
    flat = lambda points: (np.asarray(points, np.float64).reshape(-1, 3) - origin) @ axes.T  # noqa: E731
    planned_loops = [flat(loop) for loop in check.planned_loops]
    measured_loops = [flat(loop) for loop in check.measured_loops]
    planned, measured = flat(check.planned), flat(check.measured)
    distances = np.linalg.norm(
        np.asarray(check.measured, float) - np.asarray(check.planned, float), axis=1
    )
    everything = np.vstack([planned, measured, *planned_loops, *measured_loops])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-3))
    size = np.maximum(hi - lo, 1e-3)
    scale = min(
        (_PLAN_MAX_W - 2 * _PLAN_PAD) / float(size[0]),
        (_PLAN_MAX_H - 2 * _PLAN_PAD) / float(size[1]),
    )
    lo, hi = lo - _PLAN_PAD / scale, hi + _PLAN_PAD / scale
    width, height = (hi - lo) * scale
    to_svg = lambda xy: np.column_stack([(xy[:, 0] - lo[0]) * scale, (hi[1] - xy[:, 1]) * scale])  # noqa: E731

    failing = [m for m in check.members if not m.deviation.within_tolerance and len(m.planned)]
    shifts = [measured - planned] + [flat(m.measured) - flat(m.planned) for m in failing]
    longest = max((float(np.linalg.norm(s, axis=1).max()) for s in shifts if len(s)), default=0.0)
    factor = _exaggeration(longest, span)
    parts = []
    if planned_loops:
        parts.append(
            _path(planned_loops, to_svg, fill=_PLANNED_FILL, stroke=_PLANNED_LINE, width=1.5)
        )
    if measured_loops:
        parts.append(_path(measured_loops, to_svg, fill="none", stroke=_AS_BUILT, width=2.0))
    arrows = [(planned, measured, distances, 4.0)]
    for member in failing:
        start, end = flat(member.planned), flat(member.measured)
        gaps = np.linalg.norm(
            np.asarray(member.measured, float) - np.asarray(member.planned, float), axis=1
        )
        # Where a member's vertex is one of the element's, the element's arrow is drawn.
        own = np.linalg.norm(start[:, None] - planned[None], axis=2).min(axis=1) > _SAME_VERTEX
        arrows.append((start[own], end[own], gaps[own], 3.0))
    labels = _Labels(width, height)
    for start, end, _, _ in arrows:
        labels.block_arrows(to_svg(start), to_svg(start + factor * (end - start)))
    parts.append(_member_names(check, flat, to_svg, labels))
    for start, end, gaps, radius in arrows:
        parts.append(_arrows(start, end, gaps, to_svg, factor, tolerance, radius=radius))
        for at, gap in zip(to_svg(start), gaps, strict=True):
            labels.add(at, f"{gap * 1000:.1f}")
    parts.append(labels.svg())
    legend, legend_w, legend_h = _legend_row(check, span, scale, factor, longest, height + 12)
    parts.append(legend)
    total_w = max(width, legend_w)
    return (
        f'<svg class="plan" viewBox="0 0 {total_w:.1f} {height + legend_h:.1f}" '
        f'width="{total_w:.0f}" height="{height + legend_h:.0f}" '
        f'role="img" aria-label="elevation of {_e(check.name or check.global_id)}">'
        + "".join(parts)
        + "</svg>"
    )


def _arrows(planned, measured, distances, to_svg, factor, tolerance, *, radius=4.0) -> str:
    """An arrow from each planned vertex towards its as-built one, lengthened by ``factor``."""
    parts = []
    tips = planned + factor * (measured - planned)
    for start, tip, distance in zip(to_svg(planned), to_svg(tips), distances, strict=True):
        colour = tolerance_color(float(distance), tolerance)
        parts.append(
            f'<line x1="{start[0]:.1f}" y1="{start[1]:.1f}" x2="{tip[0]:.1f}" y2="{tip[1]:.1f}" '
            f'stroke="{colour}" stroke-width="2.5" marker-end="url(#tip-{_LEVEL[colour]})"/>'
            f'<circle cx="{start[0]:.1f}" cy="{start[1]:.1f}" r="{radius}" fill="{colour}" '
            'stroke="#fff"/>'
        )
    return "".join(parts)


def _member_names(check: ElementCheck, flat, to_svg, labels: _Labels) -> str:
    """Each member's name on its planned face, along the member (turned for an upright one),
    at the spot of its centre line nearest its middle that no arrow or label crosses."""
    from .axes import long_direction

    parts = []
    for member in check.members:
        rings = [flat(loop) for loop in member.planned_loops if len(loop) >= 3]
        if not rings or not member.name:
            continue
        shape = shapely.union_all([shapely.make_valid(shapely.Polygon(r)) for r in rings])
        if shape.is_empty or shape.area <= 0:
            continue
        centre, direction, length, _ = long_direction(shape)
        upright = abs(direction[1]) > abs(direction[0])
        text = member.name
        long_px, short_px = len(text) * _CHAR_PX * 11 / 12 + 4, 14.0
        w, h = (short_px, long_px) if upright else (long_px, short_px)
        best = None
        for t in (0.0, -0.12, 0.12, -0.24, 0.24, -0.36, 0.36):
            x, y = to_svg(np.array([centre + t * length * direction]))[0]
            box = (x - w / 2, y - h / 2, x + w / 2, y + h / 2)
            crowd = sum(_overlap(box, other) for other in labels.obstacles)
            if best is None or crowd < best[0]:
                best = (crowd, box, x, y)
            if crowd == 0:
                break
        _, box, x, y = best
        labels.block(box)
        turn = f' transform="rotate(-90 {x:.1f} {y:.1f})"' if upright else ""
        parts.append(
            f'<text x="{x:.1f}" y="{y + 4:.1f}" text-anchor="middle" class="member"{turn}>'
            f"{_e(text)}</text>"
        )
    return "".join(parts)


class _Labels:
    """Greedy placement of vertex labels inside a ``width`` x ``height`` drawing: the nearest
    spot around the vertex, on widening rings, whose box overlaps no placed label, no member
    name, no vertex and no arrow; a label set off its vertex gets a thin leader line."""

    _RINGS = (7.0, 16.0, 28.0, 42.0, 60.0, 84.0)
    _DIRECTIONS = 16

    def __init__(self, width: float, height: float) -> None:
        self.width, self.height = width, height
        self.obstacles: list[tuple[float, float, float, float]] = []
        self.placed: list[tuple[tuple[float, float, float, float], str, tuple | None]] = []

    def block(self, box) -> None:
        self.obstacles.append(tuple(box))

    def block_arrows(self, starts: np.ndarray, tips: np.ndarray) -> None:
        """Keep labels off each vertex dot and each arrow (sampled every 4 px)."""
        for start, tip in zip(np.reshape(starts, (-1, 2)), np.reshape(tips, (-1, 2)), strict=True):
            steps = max(1, int(np.linalg.norm(tip - start) // 4))
            for t in np.linspace(0.0, 1.0, steps + 1):
                x, y = start + t * (tip - start)
                self.block((x - 4, y - 4, x + 4, y + 4))

    def add(self, at, text: str) -> None:
        width, height = _CHAR_PX * len(text) + 2, 15.0  # the font's whole line box
        best = None
        for ring in self._RINGS:
            for k in range(self._DIRECTIONS):
                angle = -math.pi / 4 + 2 * math.pi * k / self._DIRECTIONS
                dx, dy = math.cos(angle), math.sin(angle)
                cx = at[0] + dx * (ring + width / 2)
                cy = at[1] + dy * (ring + height / 2)
                box = (cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2)
                if box[0] < 1 or box[1] < 1 or box[2] > self.width - 1 or box[3] > self.height - 1:
                    continue
                crowd = sum(_overlap(box, other) for other in self.obstacles)
                if best is None or crowd < best[0]:
                    best = (crowd, box, ring)
                if crowd == 0:
                    break
            if best is not None and best[0] == 0:
                break
        if best is None:
            return
        _, box, ring = best
        self.obstacles.append(box)
        leader = None
        if ring > self._RINGS[1]:
            ends = np.clip(at, (box[0], box[1]), (box[2], box[3]))
            leader = (at[0], at[1], float(ends[0]), float(ends[1]))
        self.placed.append((box, text, leader))

    def svg(self) -> str:
        parts = []
        for box, text, leader in self.placed:
            if leader is not None:
                parts.append(
                    f'<line x1="{leader[0]:.1f}" y1="{leader[1]:.1f}" x2="{leader[2]:.1f}" '
                    f'y2="{leader[3]:.1f}" stroke="#6b7280" stroke-width="0.8"/>'
                )
            parts.append(
                f'<text x="{box[0] + 1:.1f}" y="{box[3] - 4:.1f}" class="lbl">{_e(text)}</text>'
            )
        return "".join(parts)


def _overlap(a, b) -> float:
    """The overlapping area of two boxes (x0, y0, x1, y1)."""
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def depth_view_svg(check: ElementCheck, depth_rgb: np.ndarray) -> str:
    """Inline SVG: the colourised depth (an inline PNG) with the measured and planned outlines.

    depth_rgb : (H, W, 3) uint8 RGB (fv_vision.overlay.colorize_depth). The picture is cut to
    the outlines with a margin; pixel (u, v)'s centre is at (u, v) as in DESIGN.md.
    """
    height, width = depth_rgb.shape[:2]
    loops = [
        np.asarray(loop, np.float64).reshape(-1, 2)
        for loop in (*check.planned_px, *check.measured_px)
    ]
    if loops:
        points = np.vstack(loops)
        lo, hi = points.min(axis=0), points.max(axis=0)
        pad = 0.15 * max(hi - lo) + 8
        u0, v0 = (max(0, int(math.floor(c - pad))) for c in lo)
        u1 = min(width, int(math.ceil(hi[0] + pad)) + 1)
        v1 = min(height, int(math.ceil(hi[1] + pad)) + 1)
        if u1 - u0 < 2 or v1 - v0 < 2:
            u0, v0, u1, v1 = 0, 0, width, height
    else:
        u0, v0, u1, v1 = 0, 0, width, height
    crop = np.ascontiguousarray(depth_rgb[v0:v1, u0:u1])
    png = _png_base64(crop)
    view_w, view_h = u1 - u0, v1 - v0
    shown_w = _DEPTH_PX
    shown_h = _DEPTH_PX * view_h / view_w
    parts = [
        f'<image x="{u0 - 0.5}" y="{v0 - 0.5}" width="{view_w}" height="{view_h}" '
        f'preserveAspectRatio="none" style="image-rendering:pixelated" '
        f'href="data:image/png;base64,{png}"/>'
    ]
    for loop in check.planned_px:
        parts.append(_polygon(loop, stroke=_PLANNED_PX, dash=True))
    for loop in check.measured_px:
        parts.append(_polygon(loop, stroke=_MEASURED_PX, dash=False))
        parts.extend(
            f'<circle cx="{u:.2f}" cy="{v:.2f}" r="3" fill="none" stroke="{_MEASURED_PX}" '
            'stroke-width="1.2" vector-effect="non-scaling-stroke"/>'
            for u, v in np.asarray(loop, np.float64).reshape(-1, 2)
        )
    if check.seed is not None:
        u, v = check.seed
        parts.append(
            f'<path d="M{u - 5},{v} H{u + 5} M{u},{v - 5} V{v + 5}" stroke="#ffff00" '
            'stroke-width="2" vector-effect="non-scaling-stroke"/>'
        )
    return (
        f'<svg class="depth" viewBox="{u0 - 0.5} {v0 - 0.5} {view_w} {view_h}" '
        f'width="{shown_w:.0f}" '
        f'height="{shown_h:.0f}" role="img" '
        f'aria-label="depth image of {_e(check.name or check.global_id)}">'
        + "".join(parts)
        + "</svg>"
    )


def _element_section(element: ElementCheck, depth_rgb, tolerance: float) -> str:
    verdict, by = overall_verdict(element)
    moved = [m for m in element.members if m.deviation.verdict == "FAIL"]
    unseen = [m for m in element.members if m.deviation.verdict == "NOT_MEASURED"]
    dev = element.deviation
    open_ = dev.verdict == "INCONCLUSIVE"
    own = "within" if dev.within_tolerance else "beyond"
    band = f" ±{_mm(dev.uncertainty)} (95%)" if math.isfinite(dev.uncertainty) else ""
    note = ""
    if by and dev.measured:
        note = (
            f"It reads {_word(verdict)} because its member{'s' * (len(by) > 1)} "
            + ", ".join(_e(_label(m)) for m in by)
            + f" {'do' if len(by) > 1 else 'does'}, though its own figures {_word(dev.verdict)}. "
        )
    if moved:
        note += "Members beyond the tolerance: " + ", ".join(_e(_label(m)) for m in moved) + ". "
    if unseen:
        note += (
            "Not measured (too little seen): "
            + ", ".join(f"{_e(_label(m))} ({_e(m.deviation.reason or 'unseen')})" for m in unseen)
            + ". "
        )
    if not note and element.members:
        note = "All measured members within the tolerance."
    measured = (
        f"{dev.matched_vertices} of {dev.planned_vertices} planned vertices measured "
        f"({100 * dev.coverage:.0f}% of the outline)."
    )
    if dev.measured:
        headline = (
            f"Hausdorff <b>{_mm(dev.hausdorff)}</b>{band} ({own} ±{_mm(tolerance)}"
            + ("; the tolerance lies inside the band, so the capture cannot decide" * open_)
            + f"); {_local_text(dev)}; offset in project x, y, z {_vector_mm(dev.offset)}; "
            f"{measured}"
        )
    else:
        headline = (
            f"<b>Not measured</b> ({_e(dev.reason or 'too little seen')}): {measured} "
            "No verdict without a capture that sees more of it."
        )
    plan = plan_view_svg(element, tolerance=tolerance)
    plan_figure = (
        f'<figure style="width:{_svg_width(plan)}px">{plan}<figcaption>Elevation seen from '
        "the camera, to scale: planned face "
        f"{_swatch(_PLANNED_FILL, _PLANNED_LINE, fill=True)} with its members named, as-built "
        f"outline {_swatch('none', _AS_BUILT)}. An arrow runs from each planned vertex to its "
        "as-built vertex, green within the tolerance, red beyond it; labels are the distance "
        "in mm.</figcaption></figure>"
        if plan
        else "<figure><p>Too few planned points for an elevation.</p></figure>"
    )
    return f"""
<section class="element">
  <h2><span class="pill {_PILL[verdict]}">{verdict.replace("_", " ")}</span>
    {_e(_label(element))}
    <small>{_e(element.ifc_class)} · <code>{_e(element.global_id)}</code></small></h2>
  <p class="headline">{headline}
    {note}</p>
  <div class="figures">
    <figure style="width:{_DEPTH_PX}px">{depth_view_svg(element, depth_rgb)}
      <figcaption>Depth image (near red, far blue,
      no data black): measured outline {_swatch("#333", _MEASURED_PX, fill=True)}, planned
      outline projected through the registration
      {_swatch("#333", _PLANNED_PX, fill=True, dash=True)},
      seed {_swatch("#333", "#ffff00", fill=True)}.</figcaption></figure>
    {plan_figure}
  </div>
</section>"""


_PILL = {"PASS": "ok", "FAIL": "bad", "INCONCLUSIVE": "open", "NOT_MEASURED": "unseen"}


def _word(verdict: str) -> str:
    return {"PASS": "pass", "FAIL": "fail", "INCONCLUSIVE": "are inconclusive"}.get(
        verdict, "are not measured"
    )


def _local_text(dev) -> str:
    """The offset in the element's own axes and its turn in the face, for the headline."""
    local = getattr(dev, "offset_local", None)
    turn = getattr(dev, "rotation_in_plane", None)
    parts = []
    if local is not None and np.isfinite(local).all():
        along, across, normal = (_signed_mm(c) for c in local)
        parts.append(f"offset along {along}, across {across}, out of the face {normal} mm")
    if turn is not None and math.isfinite(turn):
        parts.append(f"turned <b>{_degrees(turn)}°</b> in its plane")
    return "; ".join(parts) or "no offset in its own axes"


def _svg_width(svg: str) -> str:
    return svg.split(' width="', 1)[1].split('"', 1)[0]


def _swatch(background: str, line: str, *, fill: bool = False, dash: bool = False) -> str:
    """A small inline legend key: a line of colour ``line`` on ``background``."""
    dashes = ' stroke-dasharray="4 2"' if dash else ""
    box = f'<rect width="24" height="12" fill="{background}" rx="2"/>' if fill else ""
    return (
        f'<svg class="key" width="24" height="12">{box}<line x1="3" y1="6" x2="21" y2="6" '
        f'stroke="{line}" stroke-width="2.5"{dashes}/></svg>'
    )


def _banner(run: CheckRun, within: int, total: int) -> str:
    ok = run.passed
    reg = run.registration
    used = len(reg.residuals) - len(reg.rejected)
    rejected = f"; left out as wrong: {', '.join(map(_e, reg.rejected))}" if reg.rejected else ""
    verdicts = [c.deviation.verdict for c in run.all_checks]
    open_ = not ok and "FAIL" not in verdicts and "INCONCLUSIVE" in verdicts
    verdict = "PASS" if ok else "INCONCLUSIVE" if open_ else "FAIL"
    line = (
        f"all {total} checked elements within ±{_mm(run.tolerance)}"
        if ok
        else f"{verdicts.count('INCONCLUSIVE')} of {total} checked elements within their "
        f"uncertainty of ±{_mm(run.tolerance)}, none beyond it"
        if open_
        else f"{total - within} of {total} checked elements beyond ±{_mm(run.tolerance)}"
    )
    style = "ok" if ok else "open" if open_ else "bad"
    return (
        f'<header class="banner {style}"><h1>{verdict}: {line}</h1>'
        f"<p>{_e(_name_of_path(run.model_path))} · capture {_e(_name_of_path(run.capture_path))} · "
        f"registration RMS {_mm(reg.rms)} from {used} stakes{rejected}</p></header>"
    )


def _table(run: CheckRun) -> str:
    rows = []
    for element in run.elements:
        for check, member in ((element, False), *((m, True) for m in element.members)):
            dev = check.deviation
            verdict, by = (dev.verdict, ()) if member else overall_verdict(check)
            colour = VERDICT_COLORS[dev.verdict] if dev.measured else "inherit"
            word = verdict.replace("_", " ").lower()
            why = ""
            if by:
                names = ", ".join(_e(_label(m)) for m in by)
                why = f'<br><small class="why">member {names}</small>'
            local = getattr(dev, "offset_local", None)
            turn = getattr(dev, "rotation_in_plane", None)
            rows.append(
                f'<tr class="{"member" if member else "assembly"}">'
                f"<td>{_e(_label(check))}<br><small>{_e(check.ifc_class)} · "
                f"<code>{_e(check.global_id)}</code></small></td>"
                f'<td class="num" style="color:{colour}">'
                f"<b>{_mm(dev.hausdorff, unit=False)}</b></td>"
                f'<td class="num">{_mm(dev.uncertainty, unit=False)}</td>'
                f'<td class="num">{_mm(dev.mean, unit=False)}</td>'
                f'<td class="num">{_vector_mm(local, unit=False)}</td>'
                f'<td class="num">{_degrees(turn)}</td>'
                f'<td class="num">{_vector_mm(dev.offset, unit=False)}</td>'
                f'<td class="num">{dev.matched_vertices} of {dev.planned_vertices}</td>'
                f'<td><span class="pill {_PILL[verdict]}">{word}</span>{why}'
                "</td></tr>"
            )
    return (
        "<table><thead><tr><th>Element</th><th>Hausdorff mm</th><th>± 95% mm</th>"
        "<th>Mean mm</th><th>Offset along, across, normal mm</th><th>Turn °</th>"
        "<th>Offset x, y, z mm</th><th>Vertices measured</th>"
        "<th>Verdict</th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
    )


def _registration(run: CheckRun) -> str:
    reg = run.registration
    worst = max([*reg.residuals.values(), 1e-9])
    rows = []
    for name, residual in reg.residuals.items():
        out = name in reg.rejected
        bar = 100.0 * residual / worst
        rows.append(
            f'<tr class="{"rejected" if out else ""}"><td>{_e(name)}</td>'
            f'<td class="num">{_mm(residual, unit=False)}</td>'
            f'<td class="barcell"><span class="bar" style="width:{bar:.1f}%"></span></td>'
            f"<td>{'left out (wrong stake)' if out else 'used'}</td></tr>"
        )
    kind = "rigid" if reg.scale == 1.0 else f"similarity, scale {reg.scale:.6f}"
    return (
        f"<p>Camera → project transform by least squares ({kind}); RMS {_mm(reg.rms)} "
        f'over the stakes used.</p><table class="stakes"><thead><tr><th>Stake</th>'
        f"<th>Residual mm</th><th></th><th></th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _exaggeration(longest: float, span: float) -> int:
    """The smallest factor from 1, 2, 5, 10, … that makes the longest arrow visible."""
    for factor in _EXAGGERATIONS:
        if longest * factor >= _VISIBLE_ARROW * span or longest == 0.0:
            return factor
    return _EXAGGERATIONS[-1]


def _arrow_defs() -> str:
    """Arrowheads, one per tolerance colour, defined once for every plan view on the page."""
    markers = "".join(
        f'<marker id="tip-{level}" viewBox="0 0 10 10" refX="8" refY="5" markerWidth="5" '
        f'markerHeight="5" orient="auto"><path d="M0,0 L10,5 L0,10 z" fill="{colour}"/></marker>'
        for level, colour in (*COLORS.items(), ("axis", "#111"))
    )
    return (
        '<svg width="0" height="0" style="position:absolute" aria-hidden="true">'
        f"<defs>{markers}</defs></svg>"
    )


def _legend_row(check: ElementCheck, span, scale, factor, longest, y) -> tuple[str, float, float]:
    """Under the elevation: the scale bars (the frame's, and the arrows' when lengthened) and
    the axes — the project's X, Y, Z as they lie in the drawing and the element's own along
    and across. Returns the SVG, the width it needs and its height."""
    length = _nice(span / 4)
    parts = [_bar(10, y, length * scale, _length_text(length))]
    widths = [10 + max(length * scale, _text_px(_length_text(length)))]
    if factor > 1:
        deviation = _nice(max(longest, 1e-4))
        text = f"{_length_text(deviation)} deviation (arrows ×{factor})"
        parts.append(_bar(10, y + 40, deviation * factor * scale, text))
        widths.append(10 + max(deviation * factor * scale, _text_px(text)))
    else:
        text = "arrows to the same scale"
        parts.append(f'<text x="10" y="{y + 56:.1f}" class="lbl">{text}</text>')
        widths.append(10 + _text_px(text))
    x = max(widths) + 40
    axes = np.asarray(check.face_axes, np.float64)[:2]
    normal = np.cross(axes[0], axes[1])
    project = [
        (name, axes @ e, float(normal @ e)) for name, e in zip("XYZ", np.eye(3), strict=True)
    ]
    parts.append(_triad(x, y + 40, project, "project axes"))
    own = _own_axes(check, normal)
    if own is not None:
        along, across = own
        parts.append(
            _triad(
                x + 150,
                y + 40,
                [("along", axes @ along, 0.0), ("across", axes @ across, 0.0)],
                "element axes",
            )
        )
    return "".join(parts), x + (320 if own is not None else 150), 112.0


def _own_axes(check: ElementCheck, normal: np.ndarray):
    """The element's along and across directions (project frame), as its offsets are read."""
    from .axes import face_axes

    try:
        frame = face_axes(check.planned_loops, normal=normal)
    except Exception:  # noqa: BLE001 - no loops to take axes from: no element axes drawn
        return None
    return frame[0], frame[1]


def _triad(x: float, y: float, arrows, title: str) -> str:
    """Arrows from (x, y) for directions given in the drawing's 2-D frame (y up), each
    labelled; one nearly out of the drawing is shown as a dot (towards the viewer) or a
    cross (away)."""
    parts = [f'<text x="{x - 20:.1f}" y="{y + 26:.1f}" class="lbl">{_e(title)}</text>']
    notes, placed = [], []
    for name, direction, out in arrows:
        reach = float(np.linalg.norm(direction))
        if reach < 0.5:
            notes.append(f"{name} {'⊙ toward you' if out > 0 else '⊗ away'}")
            continue
        dx, dy = 34 * direction[0], -34 * direction[1]
        parts.append(
            f'<line x1="{x:.1f}" y1="{y:.1f}" x2="{x + dx:.1f}" y2="{y + dy:.1f}" '
            'stroke="#111" stroke-width="1.5" marker-end="url(#tip-axis)"/>'
        )
        tx, ty = x + dx * 1.3, y + dy * 1.3 + 4
        while any(abs(tx - ox) < 24 and abs(ty - oy) < 13 for ox, oy in placed):
            ty += 13  # two axes nearly alike: their names one under the other
        placed.append((tx, ty))
        anchor = "end" if dx < -5 else "start" if dx > 5 else "middle"
        parts.append(
            f'<text x="{tx:.1f}" y="{ty:.1f}" text-anchor="{anchor}" class="lbl">{_e(name)}</text>'
        )
    for index, note in enumerate(notes):
        parts.append(
            f'<text x="{x - 20:.1f}" y="{y + 40 + 14 * index:.1f}" class="lbl">{_e(note)}</text>'
        )
    return "".join(parts)


def _text_px(text: str) -> float:
    return _CHAR_PX * len(text) + 4


def _bar(x: float, y: float, length: float, text: str) -> str:
    return (
        f'<path d="M{x:.1f},{y:.1f} v8 h{length:.1f} v-8" fill="none" stroke="#111" '
        'stroke-width="1.5"/>'
        f'<text x="{x:.1f}" y="{y + 24:.1f}" class="lbl">{_e(text)}</text>'
    )


def _nice(value: float) -> float:
    """The largest 1, 2 or 5 × 10^k not above ``value``."""
    power = 10 ** math.floor(math.log10(value))
    for step in (5, 2, 1):
        if step * power <= value:
            return step * power
    return power


def _length_text(metres: float) -> str:
    return f"{metres:g} m" if metres >= 0.1 else f"{metres * 1000:g} mm"


def _path(loops: Sequence[np.ndarray], to_svg, *, fill: str, stroke: str, width: float) -> str:
    d = " ".join(
        "M" + " L".join(f"{x:.1f},{y:.1f}" for x, y in to_svg(loop)) + " Z"
        for loop in loops
        if len(loop)
    )
    return (
        f'<path d="{d}" fill="{fill}" fill-rule="evenodd" stroke="{stroke}" '
        f'stroke-width="{width}" stroke-linejoin="round"/>'
    )


def _polygon(loop: np.ndarray, *, stroke: str, dash: bool) -> str:
    points = " ".join(f"{u:.2f},{v:.2f}" for u, v in np.asarray(loop, np.float64).reshape(-1, 2))
    dashes = ' stroke-dasharray="6 4"' if dash else ""
    return (
        f'<polygon points="{points}" fill="none" stroke="{stroke}" stroke-width="2"{dashes} '
        'vector-effect="non-scaling-stroke"/>'
    )


def _png_base64(rgb: np.ndarray) -> str:
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("OpenCV could not encode the depth picture as PNG")
    return base64.b64encode(encoded.tobytes()).decode("ascii")


def _label(check: ElementCheck) -> str:
    return check.name or check.global_id


def _name_of_path(path) -> str:
    return str(path).replace("\\", "/").rsplit("/", 1)[-1]


def _mm(metres: float, *, unit: bool = True) -> str:
    if not math.isfinite(metres):
        return "–"  # not measured: no figure, none guessed
    text = f"{metres * 1000:.1f}"
    return f"{text} mm" if unit else text


def _vector_mm(vector, *, unit: bool = True) -> str:
    if vector is None or not np.isfinite(np.asarray(vector, np.float64)).all():
        return "–"
    text = ", ".join(_signed_mm(c) for c in np.asarray(vector, np.float64))
    return f"({text}) mm" if unit else text


def _signed_mm(metres: float) -> str:
    return f"{round(metres * 1000, 1) + 0.0:+.1f}"


def _degrees(radians: float | None) -> str:
    """Degrees with a sign to 0.01°; a dash when not known."""
    if radians is None or not math.isfinite(radians):
        return "–"
    return f"{round(math.degrees(radians), 2) + 0.0:+.2f}"


def _e(text) -> str:
    return html.escape(str(text), quote=True)


_STYLE = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#111;
background:#f6f7f9}
main{max-width:1120px;margin:0 auto;padding:0 20px 40px}
.banner{padding:18px 28px;color:#fff}
.banner.ok{background:#1a7f37}.banner.bad{background:#c62828}.banner.open{background:#b26a00}
.banner h1{margin:0;font-size:28px}.banner p{margin:6px 0 0;opacity:.92}
h2{font-size:19px;margin:28px 0 8px}h2 small{font-weight:400;color:#555;font-size:13px}
table{border-collapse:collapse;background:#fff;width:100%;font-size:14px}
th,td{border-bottom:1px solid #e3e5e8;padding:6px 10px;text-align:left;vertical-align:top}
th{background:#eef0f3;font-weight:600}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tr.member td:first-child{padding-left:28px}tr.assembly td{font-weight:600}
tr.assembly small,tr.member small{font-weight:400;color:#666}
.pill{display:inline-block;padding:1px 9px;border-radius:10px;color:#fff;font-size:13px;
font-weight:600}
.pill.ok{background:#1a7f37}.pill.bad{background:#c62828}.pill.open{background:#b26a00}
.pill.unseen{background:#6b7280}
.element{background:#fff;border:1px solid #e3e5e8;border-radius:6px;padding:4px 18px 12px;
margin-top:22px}
.figures{display:flex;flex-wrap:wrap;gap:18px}figure{margin:0}
figcaption{font-size:13px;color:#444;margin-top:4px}
svg.depth{background:#000;border-radius:3px}
svg .lbl{font-size:12px;fill:#111;paint-order:stroke;stroke:#fff;stroke-width:3px}
svg .member{font-size:11px;font-style:italic;fill:#374151;paint-order:stroke;stroke:#fff;
stroke-width:3px}td small.why{color:#c62828;font-weight:400}
svg.key{vertical-align:middle}
.legend span.sw{display:inline-block;width:12px;height:12px;border-radius:6px;margin:0 4px 0 12px;
vertical-align:middle}
.stakes{max-width:560px}.barcell{width:180px}.bar{display:inline-block;height:10px;background:#6b7280}
tr.rejected td{color:#c62828}code{font-size:12px}ul.files{font-size:13px;color:#444}
"""

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<meta name="viewport" content="width=device-width, initial-scale=1"><style>{style}</style></head>
<body>
{defs}
{banner}
<main>
<h2>Elements</h2>
{table}
<p class="legend">Colours follow the verdict:
<span class="sw" style="background:#1a7f37"></span>within the tolerance
<span class="sw" style="background:#c62828"></span>beyond it
<span class="sw" style="background:#b26a00"></span>inconclusive (the tolerance lies inside the
95% band) <span class="sw" style="background:#6b7280"></span>not measured. Offsets are the
mean displacement of the measured vertices, as-built minus planned: along the element's
length, across it in its face and out of the face (toward the camera +), and in the project's
x, y, z; the turn is in the face's plane, counter-clockwise as seen from the camera +.</p>
{sections}
<h2>Registration</h2>
{registration}
<h2>Inputs</h2>
<ul class="files">{files}</ul>
<p class="legend">Checked at {checked_at} by FrameVision.</p>
</main>
</body></html>
"""
