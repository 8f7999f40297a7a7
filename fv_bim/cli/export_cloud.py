"""``fv export-cloud``: the capture's filtered depth as a point cloud in project coordinates."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from fv_vision.errors import FvError

from ._args import add_out_option, add_sensor_options, length

if TYPE_CHECKING:
    from fv_vision.cloud import PointCloud
    from fv_vision.cloud_write import LengthUnit

HELP = "the capture as a point cloud (LAS, LAZ, PLY) in project coordinates"

#: ``--units`` choices: a unit by name, or the IFC project's length unit (with --model).
UNIT_CHOICES = ("m", "mm", "cm", "ft", "in", "project")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "export-cloud",
        help=HELP,
        description="Filter the capture, deproject every pixel with depth through the "
        "capture's intrinsics and carry the points into the project frame with the "
        "camera->project transform, so the cloud opens beside the model (CloudCompare, Recap, "
        "Bonsai). Intensity from the left infrared and RGB from the colour image go along "
        "where the capture has them. The suffix of -o picks the format.",
    )
    parser.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of 16-bit PNGs")
    parser.add_argument(
        "--transform",
        required=True,
        metavar="T.json",
        help="rigid camera->project transform: fv register's JSON or a plain 4x4 list",
    )
    add_out_option(
        parser,
        metavar="OUT",
        help="the cloud to write: .las (LAS 1.4), .laz (compressed LAS) or .ply (binary, "
        "float64 x, y, z)",
    )
    parser.add_argument(
        "--units",
        choices=UNIT_CHOICES,
        default="m",
        help="length unit of the coordinates: m (default), mm, cm, ft, in, or project: the "
        "length unit of --model",
    )
    parser.add_argument(
        "--model", metavar="M.ifc", help="the IFC model whose length unit --units project takes"
    )
    parser.add_argument(
        "--regions",
        nargs="+",
        metavar="R.json",
        help="keep only the measured regions: outline JSONs of this capture (fv extract "
        "--json): the pixels inside each outline, outside its holes, near its plane",
    )
    parser.add_argument(
        "--band",
        type=length("--band"),
        metavar="M",
        help="with --regions: keep pixels within this distance of a region's plane, metres "
        "(default: 4 times its fit RMS, at least 0.01)",
    )
    add_sensor_options(parser, strict=False)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.capture import load_capture
    from fv_vision.cloud import capture_cloud, read_outline
    from fv_vision.cloud_write import check_cloud_path, write_cloud
    from fv_vision.filters import filter_capture
    from fv_vision.noise import noise_model

    from ..register import read_transform

    if args.units == "project" and args.model is None:
        raise FvError("--units project needs --model M.ifc, whose length unit it takes.")
    if args.model is not None and args.units != "project":
        raise FvError(f"--model is only used with --units project (not --units {args.units}).")
    if args.band is not None and not args.regions:
        raise FvError("--band applies to --regions; give the outline JSONs too.")
    if args.band is not None and not args.band > 0:
        raise FvError(f"--band {args.band:g}: expected a positive distance in metres.")
    inputs = tuple(
        p for p in (args.capture, args.transform, args.model, *(args.regions or ())) if p
    )
    check_cloud_path(args.out, inputs=inputs)  # before the work, not after it
    registration = read_transform(args.transform)
    _check_rigid(args.transform, registration.scale)
    matrix = registration.matrix
    unit = _unit(args)
    capture = load_capture(args.capture)
    outlines = [read_outline(path, capture.intrinsics) for path in args.regions or ()]
    sensor, why = noise_model(capture, sensor=args.sensor)
    depth = filter_capture(capture, sensor=sensor)
    mask = _regions_mask(args, capture, depth, outlines) if outlines else None
    cloud = capture_cloud(capture, depth=depth, transform=matrix, mask=mask)
    write_cloud(cloud, args.out, unit=unit, inputs=inputs)
    print(format_export(args, capture, cloud, unit, why))
    return 0


def _check_rigid(path: str, scale: float) -> None:
    """A cloud keeps the lengths the camera measured: a similarity is refused by name (the
    transform is otherwise checked as it is read, :func:`fv_bim.register.read_transform`)."""
    from fv_vision.errors import RegistrationError
    from fv_vision.transforms import RIGID_TOL

    if abs(scale - 1.0) > RIGID_TOL:
        raise RegistrationError(
            f'{path}: "matrix" scales lengths by {scale:.9g} (a similarity, as fv register '
            "--similarity fits); expected a rigid transform: register without --similarity."
        )


def _unit(args: argparse.Namespace) -> LengthUnit:
    from fv_vision.cloud_write import UNITS, LengthUnit

    if args.units != "project":
        return UNITS[args.units]
    from ..model import open_model

    model = open_model(args.model)
    for unit in UNITS.values():
        if abs(unit.metres - model.unit_scale) <= 1e-12 * unit.metres:
            return unit
    return LengthUnit(model.unit_name.lower(), model.unit_scale)


def _regions_mask(args: argparse.Namespace, capture, depth, outlines: list):
    """The union of the outlines' pixels, (H, W) bool; refused when it is empty, with a
    warning for an outline that keeps under half the pixels its plane grew over."""
    import warnings

    import numpy as np

    from fv_vision.cloud import region_mask
    from fv_vision.errors import FvWarning, RegionError

    masks = [region_mask(depth, capture.intrinsics, [o], band=args.band) for o in outlines]
    union = np.logical_or.reduce(masks)
    if not union.any():
        raise RegionError(
            f"{', '.join(args.regions)}: the outlines hold no pixel with depth near their "
            "planes; expected outlines fv extract made from this capture."
        )
    for path, outline, mask in zip(args.regions, outlines, masks, strict=True):
        if outline.pixels and mask.sum() < 0.5 * outline.pixels:
            warnings.warn(
                f"{path}: keeps {int(mask.sum())} pixels, under half the {outline.pixels} its "
                "plane grew over; was it extracted from this capture?",
                FvWarning,
                stacklevel=2,
            )
    return union


def format_export(
    args: argparse.Namespace, capture, cloud: PointCloud, unit: LengthUnit, noise: str
) -> str:
    """What ``fv export-cloud`` prints: the source, the cloud, and what its values mean."""
    h, w = capture.shape
    lo, hi = cloud.points.min(axis=0) / unit.metres, cloud.points.max(axis=0) / unit.metres
    regions = len(args.regions or ())
    kept = f" in {regions} region{'s' * (regions > 1)}" if regions else ""
    if cloud.intensity is not None:
        intensity = f"intensity: left infrared, mean of {cloud.ir_frames} frames x 257"
    else:
        intensity = "intensity: none (the capture has no infrared)"
    colour = (
        "colour: RGB of the capture's colour image"
        if cloud.color is not None
        else "colour: none (the capture has no colour)"
    )
    return "\n".join(
        [
            f"{args.capture}: {capture.frames} frames {w}x{h}; noise model: {noise}",
            f"{args.out}: {len(cloud)} points{kept}, project frame, {unit.plural}",
            "  from "
            + ", ".join(f"{v:.3f}" for v in lo)
            + "  to "
            + ", ".join(f"{v:.3f}" for v in hi),
            f"{intensity}; {colour}",
        ]
    )
