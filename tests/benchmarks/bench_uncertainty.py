"""Does the 95 % band of ``DeviationUncertainty`` cover the true deviation? Simulated checks.

Run: ``python tests/benchmarks/bench_uncertainty.py [--runs 100] [--sigma-px 1.0]``. Prints a
table and writes ``uncertainty.json`` under ``tests/benchmarks/results/``.

Each run: the paper's square frame (sample plan ``square_extrusion.ifc``) seen by a simulated
D455 from 1.5–2.5 m, turned up to 15°, shifted in its plane by 0–25 mm (a new draw each run),
four stakes surveyed with Gaussian noise of the registration's assumed 2 mm on each coordinate
and their pixels observed with Gaussian noise of ``--sigma-px`` (the registration is told that
sigma): registration from pixels and depth, the plan-guided check, and the band against the
true Hausdorff distance of the matched planned corners (the simulator's as-built ones). The
band covers when ``|HausdorffDistance - true| <= DeviationUncertainty``; the figure to reach
is 90 % or more of the runs, and not every run (a band that always covers is too wide).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import warnings
from pathlib import Path

import numpy as np
from bench_tag_checks import true_figures

from fv_bim.check import check_capture
from fv_bim.faces import frame_face
from fv_bim.georef import stakes_from_model
from fv_bim.model import open_model
from fv_bim.register import DEFAULT_SIGMA_SURVEY, register
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate
from fv_bim.stakes import Observations, sightings
from fv_vision.filters import filter_capture

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "sample_models" / "square_extrusion.ifc"
ELEMENT = "2wm$rOUkDVYxf97ugwTJKF"
STAKES_USED = 4


def one_run(model, seed: int, sigma_px: float, depth_share: float | None) -> dict:
    rng = np.random.default_rng(seed)
    distance = rng.uniform(1.5, 2.5)
    axes = frame_face(model, ELEMENT).axes
    along = axes[np.argmin(np.abs(axes[:, 2]))]
    shift = rng.uniform(0.0, 0.025) * along / np.linalg.norm(along)
    camera = CameraPose(
        camera_facing(model, ELEMENT, distance=distance, yaw_deg=rng.uniform(-15, 15)),
        frames=30,
        seed=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(model, [ELEMENT], camera, moves=[Move(ELEMENT, shift=tuple(shift))])
        capture = sim.scene.capture
        names = sorted(sim.observations)[:STAKES_USED]
        surveyed = stakes_from_model(model)
        stakes = {n: surveyed[n] + rng.normal(0, DEFAULT_SIGMA_SURVEY, 3) for n in names}
        pixels = {n: sim.observations[n] + rng.normal(0, sigma_px, 2) for n in names}
        depth = filter_capture(capture)
        seen = sightings(
            Observations("pixel", pixels),
            depth,
            capture.intrinsics,
            sigma_px=sigma_px,
            depth_share=depth_share,
        )
        registration = register(seen, stakes, intrinsics=capture.intrinsics)
        check = check_capture(model, capture, registration, elements=[ELEMENT], depth=depth)
    element = check.elements[0]
    _, true_hausdorff = true_figures(sim, element)
    deviation = element.deviation
    return {
        "seed": seed,
        "distance_m": round(distance, 3),
        "shift_mm": round(1000 * float(np.linalg.norm(shift)), 2),
        "hausdorff_mm": 1000 * deviation.hausdorff,
        "true_hausdorff_mm": 1000 * true_hausdorff,
        "band_mm": 1000 * deviation.uncertainty,
        "covered": bool(abs(deviation.hausdorff - true_hausdorff) <= deviation.uncertainty),
        "registration_rms_mm": 1000 * registration.rms,
        "predicted_rms_mm": 1000 * registration.predicted_rms,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--sigma-px", type=float, default=1.0)
    parser.add_argument(
        "--depth-share",
        type=float,
        default=None,
        help="the stakes' depth sigma as a share of the one-frame law (default the "
        "registration's, 0.61 for 30 frames; the simulator's stakes read to about 0.22)",
    )
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    model = open_model(MODEL)
    runs = [one_run(model, 7919 * k + 3, args.sigma_px, args.depth_share) for k in range(args.runs)]
    covered = sum(r["covered"] for r in runs)
    widths = [r["band_mm"] for r in runs]
    errors = [abs(r["hausdorff_mm"] - r["true_hausdorff_mm"]) for r in runs]
    summary = {
        "runs": len(runs),
        "sigma_px": args.sigma_px,
        "depth_share": args.depth_share,
        "covered": covered,
        "coverage": covered / len(runs),
        "band_mm_median": statistics.median(widths),
        "band_mm_p10_p90": [float(np.percentile(widths, 10)), float(np.percentile(widths, 90))],
        "error_mm_median": statistics.median(errors),
        "error_mm_p95": float(np.percentile(errors, 95)),
    }
    print(
        f"{'runs':>5} {'pixel sigma':>11} {'covered':>8} {'band median mm':>15} "
        f"{'band p10-p90 mm':>16} {'|H - true| median / p95 mm':>27}"
    )
    low, high = summary["band_mm_p10_p90"]
    print(
        f"{len(runs):5d} {args.sigma_px:11.2f} {100 * summary['coverage']:7.0f}% "
        f"{summary['band_mm_median']:15.1f} {low:7.1f} – {high:5.1f} "
        f"{summary['error_mm_median']:13.1f} / {summary['error_mm_p95']:.1f}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    share = "default" if args.depth_share is None else f"{args.depth_share:g}"
    name = f"uncertainty_{args.sigma_px:g}px_depth_{share}.json"
    (out / name).write_text(json.dumps({"summary": summary, "runs": runs}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
