"""``fv register``: the camera→project transform from staked reference points."""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from fv_vision.errors import FvError

from ._args import length

if TYPE_CHECKING:
    from ..results import Registration

HELP = "camera→project transform from surveyed stakes seen in the capture"


def add_parser(subparsers) -> None:
    from ..register import DEFAULT_MAX_RMS
    from ..stakes import CRS

    parser = subparsers.add_parser(
        "register",
        help=HELP,
        description="Fit the transform that carries the observed stakes (camera frame) onto "
        "their surveyed positions (project frame) by least squares; print the matrix, the RMS "
        "and each stake's residual in mm. With four or more stakes one wrong stake is found, "
        "named and left out. Stakes come from --stakes, or from the model's IfcAnnotation "
        "stakes when only --model is given.",
    )
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of 16-bit PNGs")
    parser.add_argument(
        "--stakes",
        metavar="S.csv",
        help="surveyed stakes: name,x,y,z (metres, project frame, or see --stakes-crs)",
    )
    parser.add_argument(
        "--obs",
        metavar="O.csv",
        help="observations: name,u,v (pixels) or name,x,y,z (metres, camera frame); default: "
        "find the stakes' AprilTag markers (the stakes CSV's marker column, or the model's "
        "FV_Stake.Marker) in the capture",
    )
    parser.add_argument("--json", metavar="OUT", help="write the transform JSON here")
    parser.add_argument(
        "--stakes-crs",
        choices=CRS,
        default="project",
        help="frame of the stakes CSV: project (default) or map coordinates "
        "converted through the model's IfcMapConversion",
    )
    parser.add_argument(
        "--model",
        metavar="M.ifc",
        help="the IFC model: for --stakes-crs map, or its stakes when no --stakes",
    )
    parser.add_argument(
        "--similarity", action="store_true", help="fit a scale as well (default: rigid)"
    )
    parser.add_argument(
        "--max-rms",
        type=length("--max-rms"),
        default=DEFAULT_MAX_RMS,
        metavar="M",
        help=f"refuse a fit with a larger RMS, metres (default {DEFAULT_MAX_RMS})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import load_capture
    from fv_vision.output import check_output_path, write_json

    from ..model import open_model
    from ..register import register_capture

    if args.stakes is None and args.model is None:
        raise FvError("no stakes: give --stakes S.csv, or --model M.ifc with stake annotations.")
    if args.stakes_crs == "map" and args.model is None:
        raise FvError("--stakes-crs map needs --model M.ifc, whose IfcMapConversion converts them.")
    if args.stakes_crs == "map" and args.stakes is None:
        raise FvError("--stakes-crs map applies to a stakes CSV; give --stakes S.csv.")
    if not (math.isfinite(args.max_rms) and args.max_rms > 0):
        raise FvError(f"--max-rms {args.max_rms:g}: expected a positive length in metres.")
    inputs = tuple(p for p in (args.capture, args.stakes, args.obs, args.model) if p)
    if args.json:
        check_output_path(args.json, inputs=inputs)
    model = open_model(args.model) if args.model else None
    registration = register_capture(
        model,
        load_capture(args.capture),
        obs_path=args.obs,
        stakes_path=args.stakes,
        stakes_crs=args.stakes_crs,
        similarity=args.similarity,
        max_rms=args.max_rms,
    )
    print(format_registration(args.capture, registration))
    if args.json:
        write_json(args.json, registration.to_json(), inputs=inputs)
    return 0


def format_registration(source: str, registration: Registration) -> str:
    """The human-readable report of a registration (matrix in metres, residuals in mm)."""
    import numpy as np

    kind = f"similarity, scale {registration.scale:.6f}" if registration.scale != 1.0 else "rigid"
    used = len(registration.residuals) - len(registration.rejected)
    lines = [
        f"{source}: {used} of {len(registration.residuals)} stakes used, {kind}, "
        f"RMS {1000 * registration.rms:.1f} mm"
        + (
            f" (the stakes' sigmas predict {1000 * registration.predicted_rms:.1f} mm)"
            if math.isfinite(registration.predicted_rms)
            else ""
        ),
        "camera -> project (metres):",
    ]
    with np.printoptions(precision=6, suppress=True, floatmode="fixed", sign=" "):
        lines += [f"  {row}" for row in np.array2string(registration.matrix).splitlines()]
    lines.append("residuals (mm):")
    for name, residual in registration.residuals.items():
        mark = "  rejected" if name in registration.rejected else ""
        lines.append(f"  {name:<12} {1000 * residual:8.1f}{mark}")
    return "\n".join(lines)
