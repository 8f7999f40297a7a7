"""``fv batch``: a day of captures from a manifest, checked on local processes or a Dask
cluster, each element's views fused, one IFC written."""

from __future__ import annotations

import argparse

from ._args import add_out_option, positive_int

HELP = "check a manifest of captures (local processes or Dask) and write one IFC"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "batch",
        help=HELP,
        description="Check every capture a manifest lists against its model, fuse the views "
        "of each element by their uncertainties and write one FV_AsBuiltDeviation per element "
        "into a new IFC. Results are cached by input hash in the output folder "
        "(fv-batch-cache/): a re-run skips the captures already done. Exit status: 0 every "
        "element passed, 1 some did not or some capture could not be checked, 2 nothing "
        "could be checked or bad input. See docs/batch.md.",
    )
    parser.add_argument(
        "manifest",
        help='the manifest, JSON or YAML: {"model": path, "tolerance": "20mm", "captures": '
        '[{"capture": path, "stakes": path?, "obs": path?, "elements": [GUID]?}]}, paths '
        "relative to it",
    )
    add_out_option(parser, metavar="OUT.ifc", help="the new IFC with the fused deviations")
    parser.add_argument("--report", metavar="R.json", help="write the batch report JSON")
    parser.add_argument(
        "--html",
        metavar="INDEX.html",
        help="write the HTML index (worst elements first, every capture, links to each "
        "capture's own report)",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="local processes (default: every core)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on Dask: 'local' for a distributed.LocalCluster (a worker per core), or a "
        "scheduler's address "
        "such as tcp://HOST:8786 (its workers must read the manifest's paths)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.add_argument(
        "--inconclusive",
        choices=("fail", "pass"),
        default="fail",
        help="exit status of an element whose tolerance lies inside its 95%% band: fail (1, "
        "default) or pass (0)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..batch import run_batch

    result = run_batch(
        args.manifest,
        out=args.out,
        report=args.report,
        html=args.html,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet and sys.stderr.isatty(),
    )
    for capture in result.failed_captures:  # each error names its file
        print(f"warning: capture #{capture.index}: {capture.error}", file=sys.stderr)
    if not args.quiet:
        print(format_batch(result))
    if result.written:
        print(f"wrote {', '.join(result.written)}")
    if not result.elements:
        print("error: no element could be checked in any capture.", file=sys.stderr)
    return result.exit_status(accept_inconclusive=args.inconclusive == "pass")


def format_batch(result) -> str:
    """What ``fv batch`` prints: one line per element, worst first, then the captures' tally."""
    lines = [
        f"{'element':<24} {'class':<20} {'verdict':<13} {'Hausdorff':>9} {'±95%':>6} "
        f"{'views':>5}  note"
    ]
    for element in result.elements:
        dev = element.deviation
        h = f"{1000 * dev.hausdorff:.1f}" if dev.measured else "-"
        u = (
            f"{1000 * dev.uncertainty:.1f}"
            if dev.measured and dev.uncertainty == dev.uncertainty
            else "-"
        )
        note = "views disagree" if element.disagreement else ""
        lines.append(
            f"{(element.name or element.global_id)[:24]:<24} {element.ifc_class[:20]:<20} "
            f"{dev.verdict:<13} {h:>9} {u:>6} {len(element.combined):>2}/{len(element.views):<2}  {note}"
        )
    statuses = [c.status for c in result.captures]
    lines.append(
        f"captures: {statuses.count('checked')} checked, {statuses.count('cached')} from the "
        f"cache, {statuses.count('failed')} failed, {statuses.count('duplicate')} duplicates "
        f"(lengths in mm)"
    )
    return "\n".join(lines)
