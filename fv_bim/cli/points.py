"""``fv points``: the planned points of IFC elements, with the trace that served each."""

from __future__ import annotations

import argparse
import time
from collections import Counter
from typing import TYPE_CHECKING

from fv_vision.errors import ElementError, FvError

if TYPE_CHECKING:
    from ..model import Model

HELP = "planned cartesian points of IFC elements (the D-READ traces)"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "points",
        help=HELP,
        description="Trace each element's body through the IFC entities to its cartesian points "
        "(metres, project frame). Elements the traces do not cover (booleans, openings, curved "
        "or advanced geometry) get IfcOpenShell's geometry, marked 'geom'. Without --element, "
        "every IfcElement except openings; elements without a body are listed as skipped.",
    )
    parser.add_argument(
        "models", nargs="+", metavar="MODEL.ifc", help="IFC2X3, IFC4 or IFC4X3 file"
    )
    parser.add_argument(
        "--element",
        nargs="+",
        action="extend",
        metavar="GUID",
        default=None,
        help="only these elements (GlobalIds); one without a body is an error",
    )
    parser.add_argument(
        "--ifc-class",
        metavar="CLASS",
        default=None,
        help="only instances of this IFC class (subtypes included), e.g. IfcMember",
    )
    output = parser.add_mutually_exclusive_group()
    output.add_argument("--json", metavar="OUT", help="write the Points JSON (one MODEL only)")
    output.add_argument(
        "--csv",
        metavar="OUT",
        help="write one row per point: global_id,ifc_class,name,source,x,y,z",
    )
    parser.add_argument(
        "--trace",
        action="store_true",
        help="print every point with the chain of entities it came from",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fv_vision.output import check_output_path, write_json_arrays, write_text

    from ..dread import points_csv, points_json, trace_model
    from ..model import open_model

    out = args.json or args.csv
    if out:
        if len(args.models) > 1:
            flag = "--json" if args.json else "--csv"
            raise FvError(f"{flag} writes one model's points; got {len(args.models)} MODEL files.")
        check_output_path(out, inputs=tuple(args.models))
    for path in args.models:
        started = time.perf_counter()
        model = open_model(path)
        traced, skipped = trace_model(model, elements=args.element, ifc_class=args.ifc_class)
        seconds = time.perf_counter() - started
        if args.element and skipped:
            global_id, reason = skipped[0]
            raise ElementError(f"{path}: element {global_id!r} {reason}.")
        if args.trace or not out:
            print(format_listing(model, traced, skipped, trace=args.trace))
        print(summary_line(model, traced, skipped, seconds))
        if args.json:
            write_json_arrays(args.json, points_json(model, traced, skipped), inputs=(path,))
        elif args.csv:
            write_text(args.csv, points_csv(traced), inputs=(path,))
    return 0


def summary_line(model: Model, traced, skipped, seconds: float) -> str:
    """``file.ifc: 425 elements (brep 0, ..., geom 56), 46 skipped, 0.84 s``."""
    from ..dread import SOURCES

    counts = Counter(e.source for e in traced)
    by_source = ", ".join(f"{source} {counts.get(source, 0)}" for source in SOURCES)
    return (
        f"{model.path.name}: {len(traced)} elements ({by_source}), "
        f"{len(skipped)} skipped, {seconds:.2f} s"
    )


def format_listing(model: Model, traced, skipped, *, trace: bool) -> str:
    """One line per element (and with ``trace``, one per point with its entity chain)."""
    from ..model import placement_chain

    lines = []
    for e in traced:
        lines.append(
            f"{e.global_id}  {e.ifc_class}  {e.name or '-'}  {e.source}  {len(e.points)} points"
            + (f"  ({e.reason})" if e.reason else "")
        )
        if not trace:
            continue
        placements = placement_chain(model.file.by_guid(e.global_id))
        lines.append("    placement: " + (_chain(placements) if placements else "none (origin)"))
        for (x, y, z), chain in zip(e.points.tolist(), e.traces, strict=True):
            tail = " > ifcopenshell.geom" if e.source == "geom" else ""
            lines.append(f"    {x:.6f} {y:.6f} {z:.6f}  {_chain(chain)}{tail}")
    for global_id, reason in skipped:
        ifc_class = model.file.by_guid(global_id).is_a()
        lines.append(f"{global_id}  {ifc_class}  skipped: {reason}")
    return "\n".join(lines)


def _chain(chain) -> str:
    return " > ".join(f"#{step} {kind}" for step, kind in chain)
