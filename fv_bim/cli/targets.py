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
        "metres (project frame, or the camera or robot frame a --transform maps to the "
        "project). These are the planned targets; fv check --targets gives the as-built ones.",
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
        help="4x4 output->project transform: fv register's transform JSON (camera->project, "
        "frame camera) or a plain 4x4 list (robot base->project, frame robot); targets are "
        "given in that frame",
    )
    add_frame_option(parser, "--frame")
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
        help="write one row per target: element,member,name,face,index,x,y,z (metres), "
        "approach_x..z, axis_x..z (unit vectors), source (docs/targets.md)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.output import check_output_path, write_json, write_text

    from ..model import open_model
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
    transform, frame = read_frame(args.transform, args.frame, option="--frame")
    model = open_model(args.model)
    targets = target_points(
        model,
        args.element,
        spacing=args.spacing,
        edge=args.edge,
        toward=toward,
        transform=transform,
        frame=frame,
    )
    print(format_targets(model.path.name, targets))
    if args.json:
        write_json(args.json, targets_json(targets, file=str(args.model)), inputs=inputs)
    elif args.csv:
        write_text(args.csv, targets_csv([targets]), inputs=inputs)
    return 0


def add_frame_option(parser, option: str) -> None:
    """The option naming the frame of a transform's output (``fv targets --frame``)."""
    parser.add_argument(
        option,
        choices=("camera", "robot"),
        help="the frame --transform maps to the project: camera or robot (default: camera "
        "for a transform JSON object, robot for a plain 4x4 list)",
    )


def read_frame(path, frame: str | None, *, option: str):
    """(4x4 output -> project or None, frame name) from a transform file and a frame option:
    a transform JSON object (``fv register``'s) is the camera's, a plain 4x4 list the
    robot base's, unless ``frame`` says which."""
    import json
    from pathlib import Path

    from ..register import read_transform

    if path is None:
        if frame is not None:
            raise FvError(
                f"{option} {frame} needs --transform T.json, the {frame} -> project matrix."
            )
        return None, "project"
    matrix = read_transform(path).matrix
    if frame is None:
        try:
            plain = isinstance(json.loads(Path(path).read_text(encoding="utf-8")), list)
        except (OSError, ValueError):
            plain = False
        frame = "robot" if plain else "camera"
    return matrix, frame


def add_check_options(parser) -> None:
    """``fv check``'s options for the as-built targets."""
    parser.add_argument(
        "--targets",
        metavar="T.json",
        help="write as-built robot targets (each measured member's centre line on its measured "
        "face; docs/targets.md)",
    )
    parser.add_argument(
        "--targets-frame",
        choices=("project", "camera", "robot"),
        help="frame of --targets: project (default), camera (this check's registration) or "
        "robot (needs --robot-base)",
    )
    parser.add_argument(
        "--robot-base",
        metavar="B.json",
        help='the robot base -> project 4x4 (a plain list or {"matrix": ...}) for '
        "--targets-frame robot (the default frame when given)",
    )


def check_targets_request(args) -> tuple[str, object]:
    """``fv check``'s targets frame and the robot base -> project matrix (or None), read and
    checked before the check runs; :class:`FvError` when the options do not fit together."""
    from ..register import read_transform

    frame = args.targets_frame or ("robot" if args.robot_base else "project")
    if not args.targets and (args.targets_frame or args.robot_base):
        raise FvError("--targets-frame and --robot-base need --targets T.json to write to.")
    if frame == "robot" and not args.robot_base:
        raise FvError(
            "--targets-frame robot needs --robot-base B.json, the robot base -> project 4x4."
        )
    if frame != "robot" and args.robot_base:
        raise FvError(f"--robot-base is for --targets-frame robot, not {frame}.")
    return frame, read_transform(args.robot_base).matrix if args.robot_base else None


def format_targets(source: str, targets: Targets) -> str:
    """The table ``fv targets`` prints: one line per target, metres, output frame."""
    frame = f"{targets.frame} frame"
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
