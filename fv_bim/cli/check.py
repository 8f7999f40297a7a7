"""``fv check``: register the capture, measure the frames, write the deviation into a new IFC."""

from __future__ import annotations

import argparse

from fv_vision.errors import FvError
from fv_vision.output import check_output_paths

from .extract import parse_seed

EXIT_PASSED, EXIT_FAILED = 0, 1
#: A bare tolerance above this (metres) is taken for millimetres written without the unit.
MAX_BARE_TOLERANCE = 0.5


def parse_length(text: str) -> float:
    """A length in metres from ``"0.02"``, ``"20mm"``, ``"2 cm"`` or ``"0.02m"``."""
    value = text.strip().lower().replace(" ", "")
    factor, unit = 1.0, ""
    for suffix, scale in (("mm", 0.001), ("cm", 0.01), ("m", 1.0)):
        if value.endswith(suffix):
            value, factor, unit = value[: -len(suffix)], scale, suffix
            break
    try:
        length = float(value) * factor
    except ValueError:
        raise FvError(
            f"--tolerance {text!r}: expected a positive length such as 0.02 or 20mm."
        ) from None
    if not unit and length > MAX_BARE_TOLERANCE:
        raise FvError(
            f"--tolerance {text}: a bare number is metres, so this is {length:g} m; "
            f"did you mean {value}mm?"
        )
    return length


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "check",
        help="check frames in a capture against the plan and write the deviation into a new IFC",
        description="Register the camera with staked reference points, measure each element's "
        "face in the capture, compare it with the plan and write FV_AsBuiltDeviation into a new "
        "IFC. Exit status: 0 all within tolerance, 1 some not, 2 bad input.",
    )
    parser.add_argument("model", help="the plan, an IFC file (never overwritten)")
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of 16-bit PNGs")
    parser.add_argument(
        "--stakes",
        metavar="S.csv",
        help="surveyed stakes (name,x,y,z); default: the model's IfcAnnotation stakes",
    )
    parser.add_argument(
        "--stakes-crs",
        choices=("project", "map"),
        default="project",
        help="the stakes' coordinates: project frame (default) or map (IfcMapConversion)",
    )
    parser.add_argument(
        "--obs",
        required=True,
        metavar="O.csv",
        help="where each stake is in the capture (name,u,v or name,x,y,z)",
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--element", nargs="+", metavar="GUID", help="elements to check (BIM-guided seeding)"
    )
    what.add_argument("--seed", nargs="+", metavar="U,V", help="seed pixels on the faces to check")
    parser.add_argument(
        "--tolerance",
        default="0.02",
        metavar="LENGTH",
        help="largest allowed Hausdorff distance, metres or with mm/cm (default 0.02)",
    )
    parser.add_argument(
        "--similarity", action="store_true", help="fit a scale in the registration too"
    )
    parser.add_argument(
        "--out", required=True, metavar="OUT.ifc", help="the new IFC with the deviations"
    )
    parser.add_argument("--report", metavar="R.json", help="write the JSON report")
    parser.add_argument("--html", metavar="R.html", help="write the HTML report")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_bim.check import check_files, check_tolerance, write_outputs

    tolerance = check_tolerance(parse_length(args.tolerance), name="--tolerance")
    seeds = [parse_seed(text) for text in args.seed or ()]
    inputs = tuple(p for p in (args.model, args.capture, args.stakes, args.obs) if p)
    outputs = [p for p in (args.out, args.report, args.html) if p]
    check_output_paths(outputs, inputs=inputs)
    model, run_ = check_files(
        args.model,
        args.capture,
        obs_path=args.obs,
        stakes_path=args.stakes,
        stakes_crs=args.stakes_crs,
        elements=args.element or (),
        seeds=seeds,
        tolerance=tolerance,
        similarity=args.similarity,
    )
    write_outputs(model, run_, out=args.out, report=args.report, html=args.html, inputs=inputs)
    print(format_run(run_))
    written = ", ".join(outputs)
    print(f"wrote {written}")
    return EXIT_PASSED if run_.passed else EXIT_FAILED


def format_run(run) -> str:
    """The result table, millimetres, one row per checked element and measured member."""
    tol_mm = 1000 * run.tolerance
    reg = run.registration
    lines = [
        f"registration: {len(reg.residuals) - len(reg.rejected)} stakes, rms {1000 * reg.rms:.1f} mm"
        + (f", rejected {', '.join(reg.rejected)}" if reg.rejected else ""),
        "",
        f"{'element':<44} {'Hausdorff':>9} {'mean':>6} {'RMS':>6} {'offset x, y, z (mm)':>22}  "
        f"within {tol_mm:g} mm",
    ]
    for element in run.elements:
        for check, indent in ((element, ""), *((m, "  ") for m in element.members)):
            d = check.deviation
            label = f"{indent}{check.ifc_class} {check.name or check.global_id}"[:44]
            offset = " ".join(f"{1000 * c:6.1f}" for c in d.offset)
            verdict = "yes" if d.within_tolerance else "NO"
            lines.append(
                f"{label:<44} {1000 * d.hausdorff:9.1f} {1000 * d.mean:6.1f} "
                f"{1000 * d.rms:6.1f} {offset:>22}  {verdict}"
            )
    failed = [c for c in run.all_checks if not c.deviation.within_tolerance]
    lines.append("")
    lines.append(
        "PASS: every checked element is within tolerance"
        if not failed
        else f"FAIL: {len(failed)} of {len(run.all_checks)} checked elements exceed {tol_mm:g} mm"
    )
    return "\n".join(lines)
