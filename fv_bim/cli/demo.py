"""``fv demo``: the method on the bundled sample captures, measured beside true vertices."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fv_samples import sample_path
from fv_vision._io import write_json
from fv_vision.capture import load_capture
from fv_vision.errors import FvError
from fv_vision.extract import extract_frame
from fv_vision.metrics import hausdorff, match_vertices, mean_vertex_error
from fv_vision.overlay import render_overlay, write_png

SAMPLE_CAPTURES = Path(str(sample_path("captures")))


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run the method on the bundled sample captures and print the table",
        description="Extract the outline of each bundled sample capture and print the measured "
        "corners beside the true ones; outlines and overlays go to the output folder.",
    )
    parser.add_argument("--out", default="fv-demo", metavar="DIR",
                        help="folder for the outlines and overlays (default: ./fv-demo)")
    parser.add_argument("--samples", default=str(SAMPLE_CAPTURES), metavar="DIR",
                        help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    samples = Path(args.samples)
    manifest_path = samples / "manifest.json"
    if not manifest_path.is_file():
        raise FvError(f"{manifest_path}: the sample captures are missing; reinstall from a clone.")
    manifest = json.loads(manifest_path.read_text())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = []
    for entry in manifest["captures"]:
        summary.append(_run_one(samples, entry, out))
    print()
    print(f"{'capture':<28} {'corners':>8} {'Hausdorff mm':>13} {'mean mm':>8}")
    for name, corners, h, m in summary:
        print(f"{name:<28} {corners:>8} {1000 * h:13.1f} {1000 * m:8.1f}")
    print(f"\noutlines and overlays: {out.resolve()}")
    return 0


def _run_one(samples: Path, entry: dict, out: Path) -> tuple[str, str, float, float]:
    capture = load_capture(samples / entry["file"])
    result = extract_frame(capture, tuple(entry["seed"]))
    outline = result.outline
    measured = np.vstack([outline.outer, *outline.holes])
    truth = np.vstack([np.asarray(entry["truth"]["outer"]), *map(np.asarray, entry["truth"]["holes"])])
    stem = Path(entry["file"]).stem
    print(f"{entry['file']}: {entry['description']} — {capture.frames} frames, seed {entry['seed']}")
    print(f"  {'measured x, y, z (mm)':>30}   {'true x, y, z (mm)':>30}   {'error mm':>8}")
    i_measured, i_true = match_vertices(measured, truth)
    for i, j in zip(i_measured, i_true, strict=True):
        m, t = 1000 * measured[i], 1000 * truth[j]
        print(f"  {m[0]:9.1f} {m[1]:9.1f} {m[2]:9.1f}   {t[0]:9.1f} {t[1]:9.1f} {t[2]:9.1f}   "
              f"{np.linalg.norm(m - t):8.1f}")
    write_json(out / f"{stem}.outline.json", outline.to_json())
    image = render_overlay(result.depth, region_mask=result.region.mask,
                           polygons=[outline.outer_px, *outline.holes_px], seed=outline.seed)
    write_png(out / f"{stem}.overlay.png", image)
    corners = f"{len(outline.outer)}+" + "+".join(str(len(h)) for h in outline.holes)
    return entry["file"], corners, hausdorff(measured, truth), mean_vertex_error(measured, truth)
