"""``fv observe``: where each stake is in the capture, found by its marker or picked by hand."""

from __future__ import annotations

import argparse

from fv_vision.errors import FvError

HELP = "find the stakes' AprilTag markers in a capture (or write a page to pick them)"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "observe",
        help=HELP,
        description="Find each stake's AprilTag 36h11 marker (the stakes CSV's marker column) "
        "in the capture's infrared image (or colour, without infrared) and write the "
        "observations CSV (name,u,v: the tags' centres, sub-pixel) that fv register and fv "
        "check read. --overlay draws what was found; --pick writes a page to click plain "
        "stakes by hand (markers found are placed already).",
    )
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of PNGs")
    parser.add_argument(
        "--stakes", required=True, metavar="S.csv", help="surveyed stakes: name,x,y,z[,marker]"
    )
    parser.add_argument("-o", "--out", metavar="OBS.csv", help="the observations CSV")
    parser.add_argument("--overlay", metavar="O.png", help="the image with the tags found")
    parser.add_argument("--pick", metavar="PICK.html", help="a page to pick the stakes by hand")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import warnings

    from fv_vision.capture import load_capture
    from fv_vision.output import check_output_paths, write_text

    from ..stakes import read_stake_markers, read_stakes

    outputs = [p for p in (args.out, args.overlay, args.pick) if p]
    if not outputs:
        raise FvError("fv observe: nothing to write; give -o OBS.csv, --overlay or --pick.")
    inputs = (args.capture, args.stakes)
    check_output_paths(outputs, inputs=inputs)
    names = list(read_stakes(args.stakes))
    markers = read_stake_markers(args.stakes)
    capture = load_capture(args.capture)
    found = None
    if markers or args.out:
        found = _found(capture, markers, required=bool(args.out), warn=warnings.warn)
    if args.out:
        rows = [f"{name},{u:.3f},{v:.3f}" for name, (u, v) in found.observations.values.items()]
        write_text(args.out, "name,u,v\n" + "\n".join(rows) + "\n", inputs=inputs)
        print(
            f"{len(rows)} of {len(markers)} marker stakes found in the {found.image_kind} image: "
            f"wrote {args.out}"
        )
    if args.overlay:
        _write_overlay(args.overlay, capture, found, inputs)
        print(f"wrote {args.overlay}")
    if args.pick:
        from fv_vision.picker import picker_image, write_picker

        image, kind = picker_image(capture)
        known = None if found is None else dict(found.observations.values)
        write_picker(
            args.pick,
            image,
            names=names,
            kind=kind,
            source=capture.source,
            known=known,
            inputs=inputs,
        )
        print(f"wrote {args.pick}: pick the stakes there and download the observations CSV")
    return 0


def _found(capture, markers, *, required: bool, warn):
    from fv_vision.errors import StakeError

    from ..find_stakes import find_stakes

    try:
        return find_stakes(capture, markers)
    except StakeError:
        if required:
            raise
        warn("no usable markers found; the page starts with no stake placed.")
        return None


def _write_overlay(path, capture, found, inputs) -> None:
    import cv2
    import numpy as np

    from fv_vision.overlay import write_png

    from ..find_stakes import marker_image

    image, _ = marker_image(capture)
    rgb = np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image.copy()
    for name, marker in ({} if found is None else found.markers).items():
        quad = np.round(marker.corners * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(rgb, [quad], True, (0, 200, 255), 1, cv2.LINE_AA, shift=4)
        u, v = marker.centre
        cv2.drawMarker(rgb, (int(round(u)), int(round(v))), (255, 60, 60), cv2.MARKER_CROSS, 10, 1)
        cv2.putText(
            rgb,
            f"{name} #{marker.id}",
            (int(round(u)) + 8, int(round(v)) - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (255, 255, 0),
            1,
            cv2.LINE_AA,
        )
    write_png(path, rgb, inputs=inputs)
