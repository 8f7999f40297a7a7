"""``fv check``: register the capture, measure the frames, write the deviation into a new IFC."""

from __future__ import annotations

import argparse

from ._args import add_out_option, add_sensor_options, parse_seed
from .targets import add_check_options as add_target_options

HELP = "check frames in a capture against the plan and write the deviation into a new IFC"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "check",
        help=HELP,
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
        metavar="O.csv",
        help="where each stake is in the capture (name,u,v or name,x,y,z); default: find the "
        "stakes' AprilTag markers (the stakes CSV's marker column) in the capture",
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
    add_out_option(parser, metavar="OUT.ifc", help="the new IFC with the deviations")
    parser.add_argument("--report", metavar="R.json", help="write the JSON report")
    parser.add_argument("--html", metavar="R.html", help="write the HTML report")
    parser.add_argument(
        "--bcf",
        metavar="R.bcf",
        help="write a BCF topic for each element beyond the tolerance or inconclusive, with "
        "the capture camera's viewpoint and a snapshot (see docs/bcf.md)",
    )
    parser.add_argument(
        "--bcf-version",
        choices=("2.1", "3.0"),
        default="2.1",
        help="BCF version of --bcf: 2.1 (default; Solibri, BIMcollab) or 3.0",
    )
    add_target_options(parser)
    parser.add_argument(
        "--inconclusive",
        choices=("fail", "pass"),
        default="fail",
        help="exit status of an element whose tolerance lies inside its 95%% uncertainty band: "
        "fail (1, default) or pass (0)",
    )
    add_sensor_options(parser, strict=False)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.output import check_output_paths
    from fv_vision.units import parse_length

    from ..check import (
        EXIT_FAILED,
        EXIT_PASSED,
        check_files,
        check_tolerance,
        write_outputs,
    )
    from ..report import format_run
    from ..writeback import check_ifc_path
    from .targets import check_targets_request

    tolerance = check_tolerance(parse_length(args.tolerance), name="--tolerance")
    seeds = [parse_seed(text) for text in args.seed or ()]
    inputs = tuple(p for p in (args.model, args.capture, args.stakes, args.obs) if p)
    inputs += (args.robot_base,) if args.robot_base else ()
    targets_frame, robot_base = check_targets_request(args)
    outputs = [p for p in (args.out, args.report, args.html, args.bcf, args.targets) if p]
    check_output_paths(outputs, inputs=inputs)
    check_ifc_path(args.out, inputs=inputs)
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
        sensor=args.sensor,
    )
    write_outputs(
        model,
        run_,
        out=args.out,
        report=args.report,
        html=args.html,
        bcf=args.bcf,
        bcf_version=args.bcf_version,
        targets=args.targets,
        targets_frame=targets_frame,
        robot_base=robot_base,
        inputs=inputs,
    )
    print(format_run(run_))
    written = ", ".join(outputs)
    print(f"wrote {written}")
    accept = args.inconclusive == "pass"
    return EXIT_PASSED if run_.passes(accept_inconclusive=accept) else EXIT_FAILED
