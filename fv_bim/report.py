"""The reports of a check: a JSON for programs and one self-contained HTML page for people.

The JSON (``fv check --report``) holds one entry per checked element, each assembly followed
by its measured members, with the fields of the ``FV_AsBuiltDeviation`` property set in
metres plus ``global_id``, ``ifc_class``, ``name`` and ``part_of`` (the assembly a member was
checked with, else null); beside them the run's inputs, tolerance, verdict and registration.
The HTML (``fv check --html``) shows the same at a glance; see :mod:`fv_bim.report_html` and
docs/report.md. Both are written atomically and never over an input.

Example:
    >>> import datetime, numpy as np
    >>> from fv_bim.results import CheckRun, Deviation, ElementCheck, Registration
    >>> when = datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc)
    >>> dev = Deviation(0.012, 0.006, 0.007, np.array([0.005, 0, 0]), 0.02, 0.002, 8,
    ...                 "scan.npz", "FrameVision plane-growing", when)
    >>> frame = ElementCheck("2wm$rOUkDVYxf97ugwTJKF", "IfcElementAssembly", "Square", dev,
    ...                      planned=np.zeros((8, 3)), measured=np.zeros((8, 3)))
    >>> run = CheckRun("frame.ifc", "scan.npz", Registration(np.eye(4), 0.002, {"S1": 0.002}),
    ...                np.ones((4, 4)), (frame,), 0.02, when)
    >>> report = report_json(run)
    >>> report["passed"], report["summary"], report["elements"][0]["HausdorffDistance"]
    (True, {'elements': 1, 'within_tolerance': 1, 'verdicts': {'PASS': 1, 'FAIL': 0, 'INCONCLUSIVE': 0, 'NOT_MEASURED': 0}}, 0.012)
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from fv_vision.errors import FvError
from fv_vision.output import check_output_path, write_json, write_text

from .report_html import overall_verdict, render_html
from .results import STATE_LABELS, VERDICTS, CheckRun

__all__ = ["REPORT_VERSION", "report_json", "format_run", "write_report_json", "write_report_html"]

#: The version of the report JSON's layout (docs/report.md); raised when a key changes meaning.
REPORT_VERSION = 1


def report_json(run: CheckRun, *, inputs: tuple = ()) -> dict:
    """The check report as a JSON-ready dict (lengths in metres, project frame).

    inputs : further input files of the run (stakes, observations) to list under ``inputs``
    after the model and the capture. Raises :class:`FvError` for a figure that is not a finite
    number (JSON has no NaN).
    """
    entries = []
    for element in run.elements:
        entries.append(element.to_json() | {"part_of": None})
        entries.extend(
            member.to_json() | {"part_of": element.global_id} for member in element.members
        )
    for entry in entries:
        _check_finite(entry, entry["global_id"])
    registration = run.registration.to_json() | {"scale": float(run.registration.scale)}
    _check_finite(registration | {"matrix": None}, "registration")
    listed = [str(p) for p in (run.model_path, run.capture_path, *inputs) if p is not None]
    return {
        "report": "FrameVision check",
        "version": REPORT_VERSION,
        "units": "m",
        "frame": "project",
        "model": str(run.model_path),
        "capture": str(run.capture_path),
        "inputs": list(dict.fromkeys(listed)),
        "checked_at": run.checked_at.isoformat(timespec="seconds"),
        "tolerance": float(run.tolerance),
        "passed": run.passed,
        "summary": {
            "elements": len(entries),
            "within_tolerance": sum(bool(e["WithinTolerance"]) for e in entries),
            "verdicts": {v: sum(e["Verdict"] == v for e in entries) for v in VERDICTS},
        },
        "registration": registration,
        "elements": entries,
    }


def write_report_json(run: CheckRun, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """Write :func:`report_json` to ``path`` atomically; never over the model, capture or inputs."""
    guarded = (run.model_path, run.capture_path, *inputs)
    return write_json(path, report_json(run, inputs=inputs), inputs=guarded)


def write_report_html(run: CheckRun, path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """Write the one-page HTML report (:func:`fv_bim.report_html.render_html`) atomically."""
    guarded = (run.model_path, run.capture_path, *inputs)
    check_output_path(path, inputs=guarded)
    return write_text(path, render_html(run, inputs=inputs), inputs=guarded)


def _check_finite(entry: dict, label: str) -> None:
    for key, value in entry.items():
        values = value.values() if isinstance(value, dict) else [value]
        for number in values:
            if isinstance(number, float) and not math.isfinite(number):
                raise FvError(f"report: {label} has {key} = {number}; expected a finite number.")


def format_run(run: CheckRun) -> str:
    """The result table for a terminal: one row per checked element and measured member with
    its GlobalId, millimetres, the offset in the element's own axes (along, across, out of
    the face) and its turn in the face's plane in degrees, then the verdict line. An assembly
    whose member fails reads NO, naming the member."""
    tol_mm = 1000 * run.tolerance
    reg = run.registration
    lines = [
        f"registration: {len(reg.residuals) - len(reg.rejected)} stakes, rms {1000 * reg.rms:.1f} mm"
        + (f", rejected {', '.join(reg.rejected)}" if reg.rejected else ""),
        *([f"noise model: {run.noise}"] if run.noise else []),
        "",
        f"{'element':<34} {'GlobalId':<22} {'Hausdorff':>9} {'±95%':>5} {'mean':>6} "
        f"{'along, across, normal mm':>27} {'turn°':>6}  within {tol_mm:g} mm",
    ]
    for element in run.elements:
        for check, indent in ((element, ""), *((m, "  ") for m in element.members)):
            d = check.deviation
            label = f"{indent}{check.ifc_class} {check.name or check.global_id}"
            if len(label) > 34:
                label = label[:33] + "…"
            local = getattr(d, "offset_local", None)
            offset = " ".join(_mm(c, 8) for c in (np.full(3, np.nan) if local is None else local))
            turn = getattr(d, "rotation_in_plane", None)
            turn_text = (
                f"{round(math.degrees(turn), 2) + 0.0:+6.2f}" if turn is not None else f"{'-':>6}"
            )
            verdict = {
                "NOT_MEASURED": f"not measured ({d.reason or 'too little seen'})",
                "INCONCLUSIVE": "inconclusive (the tolerance is inside the ±95% band)",
                "PASS": "yes",
            }.get(d.verdict, f"NO ({STATE_LABELS[d.state]})")
            overall, by = overall_verdict(check) if not indent else (d.verdict, ())
            if by:
                names = ", ".join(m.name or m.global_id for m in by)
                verdict = {
                    "FAIL": f"NO: member {names} beyond",
                    "INCONCLUSIVE": f"inconclusive: member {names}",
                }.get(overall, f"not measured: member {names}")
            lines.append(
                f"{label:<34} {check.global_id:<22} {_mm(d.hausdorff, 9)} {_mm(d.uncertainty, 5)} "
                f"{_mm(d.mean, 6)} {offset:>27} {turn_text}  {verdict}"
            )
    checks = run.all_checks
    counts = {v: sum(c.deviation.verdict == v for c in checks) for v in VERDICTS}
    lines.append("")
    if counts["PASS"] == len(checks):
        lines.append("PASS: every checked element is within tolerance")
    else:
        parts = [
            *[f"{counts['FAIL']} of {len(checks)} checked elements exceed {tol_mm:g} mm"]
            * bool(counts["FAIL"]),
            *[f"{counts['INCONCLUSIVE']} inconclusive (within their uncertainty of it)"]
            * bool(counts["INCONCLUSIVE"]),
            *[f"{counts['NOT_MEASURED']} not measured (too little seen for a verdict)"]
            * bool(counts["NOT_MEASURED"]),
        ]
        lines.append("FAIL: " + "; ".join(parts))
    return "\n".join(lines)


def _mm(metres: float, width: int) -> str:
    """Millimetres right-aligned in ``width`` characters; a figure not measured is a dash."""
    return f"{1000 * metres:{width}.1f}" if math.isfinite(metres) else f"{'-':>{width}}"
