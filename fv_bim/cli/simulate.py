"""``fv simulate``: a synthetic capture of planned IFC elements, moved by an as-built deviation."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from fv_vision.errors import FvError

from ._args import add_out_option

if TYPE_CHECKING:
    from ..simulate import Simulation

HELP = "render what a D455 would see of planned elements, with an injected deviation"


def add_parser(subparsers) -> None:
    from ..stakes import CRS

    parser = subparsers.add_parser(
        "simulate",
        help=HELP,
        description="Render the seen faces of the given elements (assemblies, elemented walls or "
        "members) as a simulated D455 capture from the camera pose, moved by the deviation, with "
        "the stakes as round targets; write the capture, the stakes' observations (name,u,v) and "
        "a truth JSON (camera, moves, planned and as-built faces, metres).",
    )
    parser.add_argument("model", help="the plan IFC file")
    parser.add_argument(
        "--element",
        required=True,
        nargs="+",
        action="extend",
        metavar="GUID",
        help="GlobalId of an assembly, elemented wall or member (several allowed)",
    )
    parser.add_argument(
        "--camera",
        required=True,
        metavar="POSE.json",
        help='{"matrix": 4x4 camera->project} or {"eye": [x,y,z], "target": '
        '[x,y,z], "up": [0,0,1]}, metres, project frame; optional width, height, '
        "frames, seed, noise, background",
    )
    parser.add_argument(
        "--deviation",
        metavar="DEV.json",
        help='{"moves": [{"element": GUID, "shift": [dx,dy,dz], "rotate_deg": a, '
        '"axis": [ax,ay,az]}]}, metres and degrees, project frame',
    )
    parser.add_argument(
        "--stakes",
        metavar="S.csv",
        help="stakes CSV name,x,y,z (metres, project frame); default: the model's "
        "IfcAnnotation stakes",
    )
    parser.add_argument(
        "--stakes-crs",
        choices=CRS,
        default="project",
        help="the stakes CSV's coordinates: project frame (default) or map, converted through "
        "the model's IfcMapConversion",
    )
    add_out_option(parser, metavar="CAPTURE.npz", help="the capture to write")
    parser.add_argument(
        "--obs",
        metavar="OBS.csv",
        help="observations CSV to write (default: CAPTURE with .obs.csv); the "
        "truth JSON goes beside the capture as CAPTURE with .truth.json",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.output import check_output_path

    from ..model import open_model
    from ..simulate import read_camera, read_moves, simulate, write_simulation
    from ..stakes import read_stakes

    inputs = (args.model, args.camera, args.deviation, args.stakes)
    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise FvError(f"--out {out}: expected a capture path ending in .npz.")
    obs = Path(args.obs) if args.obs else out.with_suffix(".obs.csv")
    truth = out.with_suffix(".truth.json")
    for path in (out, obs, truth):
        check_output_path(path, inputs=inputs)
    camera = read_camera(args.camera)
    moves = read_moves(args.deviation) if args.deviation else ()
    model = open_model(args.model)
    stakes = read_stakes(args.stakes, crs=args.stakes_crs, model=model) if args.stakes else None
    result = simulate(model, args.element, camera, moves=moves, stakes=stakes)
    write_simulation(result, out, obs=obs, truth=truth, inputs=inputs)
    print(format_simulation(result, out, obs, truth))
    return 0


def format_simulation(result: Simulation, out: Path, obs: Path, truth: Path) -> str:
    """What ``fv simulate`` prints: one line per element, the stakes, the files written."""
    cam = result.camera.intrinsics
    lines = [f"{'element':<24} {'class':<22} {'members':>7} {'pixels':>7}"]
    for element in result.elements:
        lines.append(
            f"{element.global_id:<24} {element.ifc_class:<22} {len(element.members):>7} "
            f"{element.pixels:>7}"
        )
    seen = ", ".join(result.observations) or "none"
    lines.append(f"stakes observed: {seen} ({len(result.observations)} of {len(result.stakes)})")
    lines.append(
        f"{out}: {result.camera.frames} frames {cam.width}x{cam.height}; observations "
        f"{obs}; truth {truth}"
    )
    return "\n".join(lines)
