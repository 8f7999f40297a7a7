"""``fv capture``: record depth frames from a connected RealSense into ``.npz`` or ``.db3``."""

from __future__ import annotations

import argparse

from ._args import add_out_option, positive_int

HELP = "record depth frames from a connected RealSense"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "capture",
        help=HELP,
        description="Record depth frames (and colour aligned to depth, when the camera has it) "
        "from a connected Intel RealSense and save them as .npz or .db3.",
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
    add_out_option(
        parser, metavar="OUT.npz|OUT.db3", help="where to save the capture", aliases=("--output",)
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import record_capture

    capture = record_capture(
        args.out, frames=args.frames, width=args.width, height=args.height, fps=args.fps
    )
    height, width = capture.shape
    print(f"recorded {capture.frames} frames of {width}x{height} depth to {args.out}")
    return 0
