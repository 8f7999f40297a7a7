"""``fv capture``: record depth frames, and left infrared frames with the emitter off, from a
connected RealSense into ``.npz`` or ``.db3``."""

from __future__ import annotations

import argparse

from ._args import add_out_option, positive_int

HELP = "record depth and infrared frames from a connected RealSense"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "capture",
        help=HELP,
        description="Record depth frames, then a few left infrared frames with the emitter "
        "switched off (for finding stake markers), and colour aligned to depth when the "
        "camera has it, from a connected Intel RealSense; save them as .npz or .db3.",
    )
    parser.add_argument(
        "--frames", type=positive_int, default=30, help="depth frames to keep (default 30)"
    )
    parser.add_argument(
        "--width", type=positive_int, default=848, help="depth image width, pixels (default 848)"
    )
    parser.add_argument(
        "--height", type=positive_int, default=480, help="depth image height, pixels (default 480)"
    )
    parser.add_argument("--fps", type=positive_int, default=30, help="frame rate (default 30)")
    colour = parser.add_mutually_exclusive_group()
    colour.add_argument(
        "--color",
        dest="color",
        action="store_const",
        const=True,
        default=None,
        help="require colour (default: colour when the camera offers it at this size)",
    )
    colour.add_argument(
        "--no-color", dest="color", action="store_const", const=False, help="record no colour"
    )
    parser.add_argument(
        "--no-ir",
        dest="ir",
        action="store_false",
        help="record no infrared frames (the emitter is then never switched off)",
    )
    add_out_option(
        parser, metavar="OUT.npz|OUT.db3", help="where to save the capture", aliases=("--output",)
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import record_capture

    capture = record_capture(
        args.out,
        frames=args.frames,
        width=args.width,
        height=args.height,
        fps=args.fps,
        color=args.color,
        ir=args.ir,
    )
    height, width = capture.shape
    recorded = f"{capture.frames} frames of {width}x{height} depth"
    extras = [f"{len(capture.ir)} infrared frames"] if capture.ir is not None else []
    extras += ["colour"] if capture.color is not None else []
    if extras:
        recorded = f"{recorded}, {' and '.join(extras)}"
    print(f"recorded {recorded} to {args.out}")
    return 0
