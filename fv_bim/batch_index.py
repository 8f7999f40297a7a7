"""What a batch writes beside its IFC: the report JSON and the HTML index.

The report JSON (``fv batch --report``) holds the batch's summary, one entry per manifest
capture (status, why it failed, its registration, its own report) and one per element,
worst first, with the property set's fields (metres) as written into the IFC plus the
element's views: how many were combined, their own figures, and the disagreement between
them when there is one. The HTML index (``fv batch --html``) shows the same on one
self-contained page: the worst elements first, then every capture, each linking to the
capture's own report. See docs/batch.md.
"""

from __future__ import annotations

import html as _html
import os
from pathlib import Path
from typing import TYPE_CHECKING

from .report_html import VERDICT_COLORS
from .results import VERDICTS

if TYPE_CHECKING:
    from .batch import BatchResult

__all__ = ["batch_report", "render_index", "BATCH_REPORT_VERSION"]

#: The version of the batch report's layout (docs/batch.md).
BATCH_REPORT_VERSION = 1


def batch_report(result: BatchResult) -> dict:
    """The batch report as a JSON-ready dict (lengths in metres, project frame)."""
    elements = []
    for element in result.elements:
        elements.append(
            {
                "global_id": element.global_id,
                "ifc_class": element.ifc_class,
                "name": element.name,
                "part_of": element.part_of,
                **element.deviation.to_json(),
                "views": len(element.views),
                "combined": [element.views[i].capture for i in element.combined],
                "disagreement": element.disagreement,
                "per_view": [
                    {"capture": view.capture, **view.deviation.to_json()} for view in element.views
                ],
            }
        )
    captures = [
        {
            "index": c.index,
            "capture": c.capture,
            "status": c.status,
            "error": c.error,
            "duplicate_of": c.duplicate_of,
            "sha256": c.source,
            "registration_rms": c.registration_rms,
            "elements": c.elements,
            "skipped": list(c.skipped),
            "report": c.report,
            "seconds": round(c.seconds, 3),
            "warnings": list(c.warnings),
        }
        for c in result.captures
    ]
    return {
        "report": "FrameVision batch",
        "version": BATCH_REPORT_VERSION,
        "units": "m",
        "frame": "project",
        "manifest": str(result.manifest.path),
        "model": str(result.manifest.model),
        "tolerance": result.manifest.tolerance,
        "exit_status": result.exit_status(),
        "summary": _summary(result),
        "captures": captures,
        "elements": elements,
    }


def _summary(result: BatchResult) -> dict:
    statuses = [c.status for c in result.captures]
    return {
        "captures": len(statuses),
        **{s: statuses.count(s) for s in ("checked", "cached", "failed", "duplicate")},
        "elements": len(result.elements),
        "verdicts": {v: sum(e.deviation.verdict == v for e in result.elements) for v in VERDICTS},
        "disagreements": sum(e.disagreement is not None for e in result.elements),
    }


def render_index(result: BatchResult, *, out: Path) -> str:
    """The HTML index as text; links to the captures' reports are relative to ``out``."""
    summary = _summary(result)
    verdicts = ", ".join(f"{n} {v}" for v, n in summary["verdicts"].items() if n)
    banner = (
        f"{summary['captures']} captures: {summary['checked'] + summary['cached']} checked "
        f"({summary['cached']} from the cache), {summary['failed']} failed, "
        f"{summary['duplicate']} duplicates; {summary['elements']} elements: {verdicts or 'none'}"
        f"; {summary['disagreements']} with views that disagree."
    )
    reports = {c.capture: _link(c.report, out) for c in result.captures if c.report}
    names = {e.global_id: e.name or e.global_id for e in result.elements}
    rows = "\n".join(_element_row(e, reports, names) for e in result.elements)
    capture_rows = "\n".join(_capture_row(c, out) for c in result.captures)
    title = f"FrameVision batch — {_e(Path(result.manifest.path).name)}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #1f2328; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}
th, td {{ border-bottom: 1px solid #d0d7de; padding: 3px 8px; text-align: left; }}
td.n {{ text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }}
.verdict {{ font-weight: 600; color: white; border-radius: 3px; padding: 0 5px; }}
.flag {{ color: #cf222e; font-weight: 600; }}
.failed {{ color: #cf222e; }}
small {{ color: #57606a; }}
</style></head><body>
<h1>{title}</h1>
<p>Model {_e(result.manifest.model)}, tolerance {_mm(result.manifest.tolerance)}.
{_e(banner)}</p>
<h2>Elements, worst first</h2>
<table><tr><th>verdict</th><th>element</th><th>class</th><th>part of</th>
<th>Hausdorff</th><th>± 95 %</th><th>offset x, y, z</th><th>coverage</th><th>views</th>
<th>per view (Hausdorff)</th></tr>
{rows}
</table>
<h2>Captures</h2>
<table><tr><th>#</th><th>capture</th><th>status</th><th>elements</th><th>registration RMS</th>
<th>notes</th></tr>
{capture_rows}
</table>
<p><small>Lengths in millimetres, project frame. An element seen in several captures has its
views fused by their uncertainties; views that disagree beyond their combined band are
flagged, and the element keeps its worst view's figures.</small></p>
</body></html>
"""


def _element_row(element, reports: dict, names: dict) -> str:
    dev = element.deviation
    verdict = dev.verdict
    badge = (
        f'<span class="verdict" style="background:{VERDICT_COLORS[verdict]}">{_e(verdict)}</span>'
    )
    label = _e(element.name or element.global_id)
    title = _e(element.global_id)
    measured = dev.measured
    offset = ", ".join(_mm(v, unit=False) for v in dev.offset) if measured else "—"
    views = []
    for i, view in enumerate(element.views):
        text = _mm(view.deviation.hausdorff) if view.deviation.measured else "not measured"
        name = _e(view.capture)
        link = reports.get(view.capture)
        name = f'<a href="{_e(link)}">{name}</a>' if link else name
        used = "" if i in element.combined else " <small>(not combined)</small>"
        views.append(f"{name}: {text}{used}")
    flag = ""
    if element.disagreement:
        flag = f'<br><span class="flag">⚠ views disagree</span> <small>{_e(element.disagreement)}</small>'

    return (
        f'<tr><td>{badge}</td><td title="{title}">{label}</td><td>{_e(element.ifc_class)}</td>'
        f"<td>{_e(names.get(element.part_of, element.part_of or ''))}</td>"
        f'<td class="n">{_mm(dev.hausdorff) if measured else "—"}</td>'
        f'<td class="n">{_mm(dev.uncertainty) if measured else "—"}</td>'
        f'<td class="n">{offset}</td><td class="n">{100 * dev.coverage:.0f} %</td>'
        f'<td class="n">{len(element.combined)} of {len(element.views)}</td>'
        f"<td>{'<br>'.join(views)}{flag}</td></tr>"
    )


def _capture_row(capture, out: Path) -> str:
    name = _e(capture.capture)
    if capture.report:
        name = f'<a href="{_e(_link(capture.report, out))}">{name}</a>'
    notes = ""
    if capture.error:
        notes = f'<span class="failed">{_e(capture.error)}</span>'
    elif capture.duplicate_of is not None:
        notes = f"the same capture as #{capture.duplicate_of}: checked once"
    elif capture.skipped:
        notes = "; ".join(_e(s["reason"]) for s in capture.skipped)
    rms = _mm(capture.registration_rms) if capture.registration_rms is not None else "—"
    status = capture.status
    css = ' class="failed"' if status == "failed" else ""
    return (
        f"<tr><td>{capture.index}</td><td>{name}</td><td{css}>{_e(status)}</td>"
        f'<td class="n">{capture.elements}</td><td class="n">{rms}</td><td>{notes}</td></tr>'
    )


def _link(target: str, out: Path) -> str:
    return Path(os.path.relpath(target, Path(out).resolve().parent)).as_posix()


def _mm(metres, *, unit: bool = True) -> str:
    if metres is None or metres != metres:
        return "—"
    return f"{1000 * metres:.1f}" + (" mm" if unit else "")


def _e(text) -> str:
    return _html.escape(str(text))
