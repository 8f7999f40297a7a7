"""``fv demo``: the whole flow on the bundled sample captures, with the truth beside it.

Each bundled capture (``sample_models/captures/manifest.json``) is a simulated D455 recording
of a sample plan's frame as it was built, with a known as-built deviation. The demo checks
each one as ``fv check`` would with no observations file (registration with the model's
stakes, found by their AprilTags in the capture's infrared; BIM-guided seeding, comparison,
write-back), writes the annotated IFC and the JSON and HTML reports into the
output folder, and prints the result table and, from the capture's truth file, how far the
measured corners are from where the frame really was built.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fv_vision.errors import FvError

from ._args import add_out_option

HELP = "run the whole check on the bundled sample captures and print the table"


def add_parser(subparsers) -> None:
    from fv_samples import sample_path

    parser = subparsers.add_parser(
        "demo",
        help=HELP,
        description="Check each bundled sample capture against its plan, as fv check does, and "
        "print the results beside the truth; the IFCs and reports go to the output folder. "
        "Exit status: 0 when every sample reads the verdict it was built to show (a FAIL "
        "sample failing is a success), 1 when one reads another, 2 on bad input.",
    )
    add_out_option(
        parser,
        default="fv-demo",
        metavar="DIR",
        help="folder for the annotated IFCs and the reports (default: ./fv-demo)",
    )
    parser.add_argument("--samples", default=str(sample_path("captures")), help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from ..check import check_files, write_outputs
    from ..report import format_run

    samples = Path(args.samples)
    manifest_path = samples / "manifest.json"
    if not manifest_path.is_file():
        raise FvError(f"{manifest_path}: the sample captures are missing; reinstall from a clone.")
    manifest = json.loads(manifest_path.read_text())
    tolerance = float(manifest["tolerance"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    models = samples.parent
    print(
        f"FrameVision demo: {len(manifest['captures'])} simulated D455 captures of the sample "
        f"frames, tolerance {1000 * tolerance:g} mm\n"
    )
    rows = []
    for entry in manifest["captures"]:
        name = entry["name"]
        print(f"== {name}: {entry['description']}")
        model, result = check_files(
            models / entry["model"],
            samples / entry["capture"],
            elements=[entry["element"]],
            tolerance=tolerance,
        )
        write_outputs(
            model,
            result,
            out=out / f"{name}.ifc",
            report=out / f"{name}.report.json",
            html=out / f"{name}.html",
        )
        print(format_run(result))
        truth = json.loads((samples / entry["truth"]).read_text())
        error = _error_against_truth(result.elements[0], truth)
        print(f"measured corners vs the frame as really built: Hausdorff {1000 * error:.1f} mm\n")
        check = result.elements[0]
        rows.append((name, check.deviation, error, entry.get("verdict")))
    print(
        f"{'capture':<26} {'verdict':>12} {'Hausdorff to plan':>18} {'±95%':>8} "
        f"{'measurement error':>18}"
    )
    words = {"PASS": "pass", "FAIL": "FAIL", "INCONCLUSIVE": "inconclusive"}
    for name, deviation, error, _ in rows:
        verdict = words.get(deviation.verdict, "unseen")
        band = f"{1000 * deviation.uncertainty:5.1f} mm" if deviation.uncertainty >= 0 else "—"
        print(
            f"{name:<26} {verdict:>12} {1000 * deviation.hausdorff:15.1f} mm {band:>8} "
            f"{1000 * error:15.1f} mm"
        )
    print(f"\nannotated IFCs and reports (open the .html files): {out.resolve()}")
    wrong = [(n, d.verdict, e) for n, d, _, e in rows if e is not None and d.verdict != e]
    for name, got, expected in wrong:
        print(f"{name}: reads {got}, but the sample is built to show {expected}", file=sys.stderr)
    return 1 if wrong else 0


def _error_against_truth(check, truth: dict) -> float:
    """Hausdorff distance, metres, between the measured corners and the true as-built ones."""
    import numpy as np

    from fv_vision.metrics import hausdorff

    element = next(e for e in truth["elements"] if e["global_id"] == check.global_id)
    built = element["as_built"]["project"]
    true_corners = np.vstack([np.asarray(built["outer"]), *map(np.asarray, built["holes"])])
    return hausdorff(np.vstack(check.measured_loops), true_corners)
