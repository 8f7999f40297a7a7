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
        "in the capture's infrared image (or colour, without infrared), print each tag's "
        "centre (sub-pixel) and 3D point (camera frame, from the plane of the depth over the "
        "tag) and write the observations CSV (name,u,v) that fv register and fv check read. "
        "Without --stakes every tag found is listed. --overlay draws what was found; --pick "
        "writes a page to click plain stakes by hand (markers found are placed already).",
    )
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of PNGs")
    parser.add_argument("--stakes", metavar="S.csv", help="surveyed stakes: name,x,y,z[,marker]")
    parser.add_argument(
        "-o", "--out", metavar="OBS.csv", help="the observations CSV (name,u,v: pixels)"
    )
    parser.add_argument(
        "--points",
        metavar="PTS.csv",
        help="the tags' 3D points as an observations CSV (name,x,y,z: metres, camera frame)",
    )
    parser.add_argument("--overlay", metavar="O.png", help="the image with the tags found")
    parser.add_argument("--pick", metavar="PICK.html", help="a page to pick the stakes by hand")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import load_capture
    from fv_vision.output import all_or_nothing, check_output_paths

    from ..find_stakes import find_stakes, marker_points
    from ..stakes import read_stake_markers, read_stakes

    outputs = [p for p in (args.out, args.points, args.overlay, args.pick) if p]
    inputs = tuple(p for p in (args.capture, args.stakes) if p)
    check_output_paths(outputs, inputs=inputs)
    if args.stakes is None and (args.out or args.points or args.pick):
        raise FvError(
            "fv observe: -o, --points and --pick name the stakes; give --stakes S.csv (its "
            "marker column says which tag each stake carries)."
        )
    names = list(read_stakes(args.stakes)) if args.stakes else []
    markers = read_stake_markers(args.stakes) if args.stakes else None
    capture = load_capture(args.capture)
    found = None
    if markers is None:
        found = find_stakes(capture, None, least=1)  # every tag, named by its id
    elif markers or args.out or args.points:
        required = bool(args.out or args.points)
        found = _found(capture, markers, required=required)
    points = {} if found is None else marker_points(capture, found)
    _print_table(found, points, markers)
    with all_or_nothing(outputs, inputs=inputs) as temps:
        written = dict(zip(outputs, temps, strict=True))
        if args.out:
            rows = [f"{n},{u:.3f},{v:.3f}" for n, (u, v) in found.observations.values.items()]
            written[args.out].write_text("name,u,v\n" + "\n".join(rows) + "\n")
        if args.points:
            rows = [f"{n},{x:.5f},{y:.5f},{z:.5f}" for n, ((x, y, z), _) in points.items()]
            written[args.points].write_text("name,x,y,z\n" + "\n".join(rows) + "\n")
        if args.overlay:
            _write_overlay(written[args.overlay], capture, found)
        if args.pick:
            from fv_vision.picker import picker_image, write_picker

            image, kind = picker_image(capture)
            known = None if found is None else dict(found.observations.values)
            write_picker(
                written[args.pick],
                image,
                names=names,
                kind=kind,
                source=capture.source,
                known=known,
            )
    if outputs:
        print(f"wrote {', '.join(outputs)}")
    if args.pick:
        print(f"{args.pick}: pick the stakes there and download the observations CSV")
    return 0


def _print_table(found, points, markers) -> None:
    if found is None:
        return
    kind = found.image_kind
    total = f" of {len(markers)} marker stakes" if markers is not None else " tags"
    print(f"{len(found.markers)}{total} found in the {kind} image")
    print(
        f"{'stake':<10} {'tag':>4} {'u px':>9} {'v px':>9} {'σ px':>6} "
        f"{'x m':>9} {'y m':>9} {'z m':>9} {'σ mm':>6}"
    )
    for name, marker in found.markers.items():
        u, v = marker.centre
        if name in points:
            (x, y, z), sigma = points[name]
            where = f"{x:9.4f} {y:9.4f} {z:9.4f} {1000 * sigma:6.2f}"
        else:  # its depth fits no plane (warned)
            where = f"{'–':>9} {'–':>9} {'–':>9} {'–':>6}"
        print(f"{name:<10} {marker.id:>4} {u:9.3f} {v:9.3f} {found.sigma_px[name]:6.3f} {where}")


def _found(capture, markers, *, required: bool):
    import warnings

    from fv_vision.errors import StakeError

    from ..find_stakes import find_stakes

    try:
        return find_stakes(capture, markers)
    except StakeError:
        if required:
            raise
        warnings.warn(
            "no usable markers found; the page starts with no stake placed.", stacklevel=2
        )
        return None


def _write_overlay(path, capture, found) -> None:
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
    write_png(path, rgb)
