"""Outlines on real RealSense frames: corners, holes, plane RMS and time per surface.

Run: ``python tests/benchmarks/bench_real_frames.py [--repeats 5] [--out tests/benchmarks/results]``.
Prints a table and writes ``real_frames.json``. The frames are
``../shared/data/depth/realsense_d4xx_box_floor`` (one 640x480 frame each, filtered); the
seeds and surfaces are those of ``tests/test_real_frames.py``. Times are medians of the
repeats on this machine: grow + outline, the growth alone, and the outline with the old,
fixed settings (``edge_sigmas=0``: a 3 px Douglas–Peucker tolerance and a 1 px cleaning),
measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_real_frames import FRAMES, SURFACES  # noqa: E402
from timing import median_ms  # noqa: E402

from fv_vision.capture import load_capture  # noqa: E402
from fv_vision.errors import FvError, FvWarning  # noqa: E402
from fv_vision.filters import filter_capture  # noqa: E402
from fv_vision.outline import OutlineOptions, extract_outline  # noqa: E402
from fv_vision.plane import grow_plane  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
OLD = OutlineOptions(edge_sigmas=0.0)


def measure(repeats: int) -> list[dict]:
    rows, depths = [], {}
    warnings.simplefilter("ignore", FvWarning)
    for frame, seed, surface, _kind, _most in SURFACES:
        if frame not in depths:
            capture = load_capture(DATA / FRAMES / frame)
            depths[frame] = (capture.intrinsics, filter_capture(capture))
        cam, depth = depths[frame]
        region = grow_plane(depth, cam, seed)
        outline = extract_outline(region, cam)
        try:
            old = extract_outline(region, cam, options=OLD)
            old_counts = (len(old.outer), len(old.holes))
            old_ms = median_ms(
                lambda r=region, cam=cam: extract_outline(r, cam, options=OLD), repeats
            )
        except FvError:
            old_counts, old_ms = (None, None), None
        rows.append(
            {
                "frame": frame,
                "surface": surface,
                "seed": list(seed),
                "pixels": region.pixels,
                "corners": len(outline.outer),
                "holes": len(outline.holes),
                "corners_old": old_counts[0],
                "holes_old": old_counts[1],
                "rms_mm": 1000 * region.rms,
                "time_ms": median_ms(
                    lambda s=seed, depth=depth, cam=cam: extract_outline(
                        grow_plane(depth, cam, s), cam
                    ),
                    repeats,
                ),
                "grow_ms": median_ms(
                    lambda s=seed, depth=depth, cam=cam: grow_plane(depth, cam, s), repeats
                ),
                "outline_ms": median_ms(lambda r=region, cam=cam: extract_outline(r, cam), repeats),
                "outline_old_ms": old_ms,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    rows = measure(args.repeats)
    print(
        "| frame | surface | seed | pixels | corners (old) | holes (old) | plane RMS mm "
        "| grow + outline ms | grow ms | outline ms (old) |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|"
    )
    for r in rows:
        old_ms = "—" if r["outline_old_ms"] is None else f"{r['outline_old_ms']:.0f}"
        print(
            f"| {r['frame']} | {r['surface']} | ({r['seed'][0]}, {r['seed'][1]}) | {r['pixels']:,} "
            f"| {r['corners']} ({r['corners_old']}) | {r['holes']} ({r['holes_old']}) "
            f"| {r['rms_mm']:.1f} | {r['time_ms']:.0f} | {r['grow_ms']:.0f} "
            f"| {r['outline_ms']:.0f} ({old_ms}) |"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = {"machine": platform.machine(), "python": platform.python_version(), "cores": 2}
    (out / "real_frames.json").write_text(
        json.dumps({"machine": machine, "repeats": args.repeats, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
