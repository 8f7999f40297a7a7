"""``fv targets``: fastening points along each member's centre line on the seen face."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from fv_vision.errors import FvError

from ._args import length, plain_float

if TYPE_CHECKING:
    from ..targets import Targets

HELP = "robot target points along the members of a frame's face"


def parse_vector(text: str, option: str) -> tuple[float, float, float]:
    """``"X,Y,Z"`` -> three floats; :class:`FvError` naming ``option`` otherwise."""
    values = tuple(plain_float(part) for part in text.replace(" ", "").split(","))
    if len(values) != 3 or None in values:
        raise FvError(f"{option} {text!r}: expected three numbers X,Y,Z such as 0.5,-0.87,0.")
    return values


def add_parser(subparsers) -> None:
    from ..targets import DEFAULT_EDGE, DEFAULT_SPACING

    parser = subparsers.add_parser(
        "targets",
        help=HELP,
        description="Points along each member's centre line on the side of a frame a camera "
        "sees, spaced at most SPACING apart and EDGE in from the member's ends; printed in "
        "metres (project frame, or the frame a --transform maps to the project).",
    )
    parser.add_argument("model", help="the plan IFC file")
    parser.add_argument(
        "--element",
        required=True,
        metavar="GUID",
        help="GlobalId of the assembly, elemented wall or member",
    )
    parser.add_argument(
        "--spacing",
        type=length("--spacing"),
        default=DEFAULT_SPACING,
        metavar="M",
        help=f"largest distance between targets, metres (default {DEFAULT_SPACING})",
    )
    parser.add_argument(
        "--edge",
        type=length("--edge"),
        default=DEFAULT_EDGE,
        metavar="M",
        help=f"distance of the end targets from a member's ends, metres (default {DEFAULT_EDGE})",
    )
    parser.add_argument(
        "--transform",
        metavar="T.json",
        help="4x4 output->project transform (fv register's camera->project JSON or "
        "a plain 4x4 list); targets are given in the output frame",
    )
    parser.add_argument(
        "--toward",
        metavar="X,Y,Z",
        help="direction from the frame to the camera, project frame (default: the "
        "side facing the transform's origin, else the largest side)",
    )
    output = parser.add_mutually_exclusive_group()
    output.add_argument("--json", metavar="OUT", help="write the targets JSON here")
    output.add_argument(
        "--csv",
        metavar="OUT",
        help="write one row per target: element,member,name,face,index,x,y,z",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.output import check_output_path, write_json, write_text

    from ..model import open_model
    from ..register import read_transform
    from ..targets import target_points, targets_csv, targets_json

    if not args.spacing > 0:
        raise FvError(f"--spacing {args.spacing:g}: expected a positive length in metres.")
    if not args.edge >= 0:
        raise FvError(f"--edge {args.edge:g}: expected a length of 0 or more metres.")
    toward = parse_vector(args.toward, "--toward") if args.toward else None
    inputs = tuple(p for p in (args.model, args.transform) if p)
    out = args.json or args.csv
    if out:
        check_output_path(out, inputs=inputs)
    transform = read_transform(args.transform).matrix if args.transform else None
    model = open_model(args.model)
    targets = target_points(
        model,
        args.element,
        spacing=args.spacing,
        edge=args.edge,
        toward=toward,
        transform=transform,
    )
    print(format_targets(model.path.name, targets))
    if args.json:
        write_json(args.json, targets_json(targets, file=str(args.model)), inputs=inputs)
    elif args.csv:
        write_text(args.csv, targets_csv([targets]), inputs=inputs)
    return 0


def format_targets(source: str, targets: Targets) -> str:
    """The table ``fv targets`` prints: one line per target, metres, output frame."""
    frame = "project frame" if targets.frame == "project" else "frame of --transform"
    lines = [f"{'member':<22} {'name':<14} {'index':>5} {'x m':>11} {'y m':>11} {'z m':>11}"]
    for point in targets.points:
        x, y, z = (_tidy(v) for v in point.position)
        name = (point.name or "")[:14]
        lines.append(
            f"{point.member:<22} {name:<14} {point.index:>5} {x:11.4f} {y:11.4f} {z:11.4f}"
        )
    for member, reason in targets.skipped:
        lines.append(f"skipped {member}: {reason}")
    nx, ny, nz = (_tidy(v, 3) for v in targets.normal)
    members = len({point.member for point in targets.points})
    lines.append(
        f"{source}: {len(targets.points)} targets on {members} members, face {targets.face_index} "
        f"(normal {nx:+.3f} {ny:+.3f} {nz:+.3f}), metres, {frame}"
    )
    return "\n".join(lines)


def _tidy(value: float, digits: int = 4) -> float:
    """``value`` rounded for printing, without a minus sign on zero."""
    return round(float(value), digits) + 0.0
