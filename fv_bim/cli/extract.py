"""``fv extract``: the outline of the frame face under a seed pixel, in camera coordinates."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from fv_vision.errors import OutputError

from ._args import add_sensor_options, parse_seed

if TYPE_CHECKING:
    from fv_vision.extract import Extraction

HELP = "outline the frame face under a seed pixel"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "extract",
        help=HELP,
        description="Filter the capture, grow a plane from the seed pixel and print its outline "
        "(corners in mm, camera frame).",
    )
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of 16-bit PNGs")
    parser.add_argument(
        "--seed",
        required=True,
        type=str,
        metavar="U,V",
        help="seed pixel on the frame face: column,row",
    )
    parser.add_argument("--json", metavar="OUT", help="write the outline JSON here")
    parser.add_argument(
        "--overlay", metavar="OUT.png", help="draw region and outline over the depth"
    )
    add_sensor_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import load_capture
    from fv_vision.extract import extract_frame
    from fv_vision.output import all_or_nothing, check_output_paths, write_json
    from fv_vision.overlay import render_overlay, write_png

    seed = parse_seed(args.seed)
    if args.overlay and Path(args.overlay).suffix.lower() != ".png":
        raise OutputError(f"--overlay {args.overlay}: expected a .png file name.")
    outputs = [p for p in (args.json, args.overlay) if p]
    inputs = (args.capture,)
    check_output_paths(outputs, inputs=inputs)  # before the work, not after it
    capture = load_capture(args.capture)
    result = extract_frame(capture, seed, sensor=args.sensor, strict=args.strict)
    print(format_extraction(args.capture, capture.frames, result))
    with all_or_nothing(outputs, inputs=inputs) as temps:
        written = iter(temps)
        if args.json:
            write_json(next(written), result.outline.to_json(), inputs=inputs)
        if args.overlay:
            outline = result.outline
            image = render_overlay(
                result.depth,
                region_mask=result.region.mask,
                polygons=[outline.outer_px, *outline.holes_px],
                seed=outline.seed,
            )
            write_png(next(written), image, inputs=inputs)
    return 0


def format_extraction(source: str, frames: int, result: Extraction) -> str:
    """The human-readable report of one extraction (millimetres, camera frame)."""
    o = result.outline
    h, w = result.depth.shape
    lines = [
        f"{source}: {frames} frames {w}x{h}, seed {o.seed[0]},{o.seed[1]}",
        f"noise model: {result.noise}",
        f"plane: normal ({o.normal[0]:+.4f}, {o.normal[1]:+.4f}, {o.normal[2]:+.4f}), "
        f"d {1000 * o.d:.1f} mm, fit rms {1000 * o.rms:.2f} mm, {o.pixels} pixels",
    ]
    loops = [("outer", o.outer, o.outer_px)] + [
        (f"hole {i + 1}", hole, px)
        for i, (hole, px) in enumerate(zip(o.holes, o.holes_px, strict=True))
    ]
    for name, loop, px in loops:
        lines.append(f"{name}: {len(loop)} corners (mm, camera frame; pixel)")
        for k, ((x, y, z), (u, v)) in enumerate(zip(loop, px, strict=True)):
            lines.append(
                f"  {k + 1:2d} {1000 * x:9.1f} {1000 * y:9.1f} {1000 * z:9.1f}   ({u:7.2f}, {v:7.2f})"
            )
    return "\n".join(lines)
