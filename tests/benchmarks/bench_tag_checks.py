"""Whole checks with AprilTag stakes and no observations file: offset, registration, band.

Run: ``python tests/benchmarks/bench_tag_checks.py [--runs 100] [--out DIR]``. Prints a
table and writes ``tag_checks_survey_<sigma>mm.json`` under ``tests/benchmarks/results/``.
``--survey-sigma`` sets the stakes' survey noise (metres on each coordinate, default 0.002).

Each run is what ``fv check MODEL CAPTURE --element GUID`` does with tag stakes and no
``--obs``, on a new simulated D455 capture (848 x 480, 30 frames, left infrared with the
emitter off): the paper's square frame (sample plan ``square_extrusion.ifc``) 1.5–2.5 m from
the camera, walked round by up to 15°, built shifted in its plane by 0–25 mm (a new draw
each run); four stakes with 15 cm tags on plates on a wall 0.5 m behind the frame, beyond its
corners, surveyed with Gaussian noise of the registration's assumed 2 mm on each coordinate.
The tags are found in the infrared (``fv_bim.find_stakes``), their pixels and depths weighed
in the registration (``fv_bim.stakes.sightings``, ``fv_bim.register.register``), and the frame
is checked plan-guided (``fv_bim.check.check_capture``).

Per run, against the simulator's truth: the error of the frame's measured offset (the mean
displacement of its matched vertices, as-built minus planned) against the true one, mm; the
registration RMS beside the RMS its sigmas predict; and whether the 95 % band of
``DeviationUncertainty`` covers the true Hausdorff distance of the matched vertices, and how
wide it is. The figures to reach (issue 10): offset within 3 mm in 95 % of runs; the RMS
within 1.5x of the prediction; the band covering in 90 % of runs or more, and not in all.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import warnings
from pathlib import Path

import numpy as np

from fv_bim.check import check_capture
from fv_bim.faces import frame_face
from fv_bim.find_stakes import find_stakes, marker_points, sighting_depths
from fv_bim.model import open_model
from fv_bim.register import DEFAULT_SIGMA_SURVEY, register
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate
from fv_bim.stakes import sightings
from fv_vision.filters import filter_capture
from fv_vision.output import write_json

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "sample_models" / "square_extrusion.ifc"
ELEMENT = "2wm$rOUkDVYxf97ugwTJKF"
# The tags' plates: in the face's 2-D frame beyond the frame's corners (metres from its
# centre), on a wall this far behind the face.
CORNERS = ((-0.75, -0.55), (0.75, -0.55), (-0.75, 0.55), (0.75, 0.55))
BEHIND = 0.5
MARKERS = {"T1": 11, "T2": 12, "T3": 13, "T4": 14}


def wall_stakes(face) -> dict[str, np.ndarray]:
    """The four tag stakes, project frame, metres: on a plane ``BEHIND`` the face."""
    centre = np.array(face.polygon.centroid.coords[0])
    points = face.from_plane(centre + np.array(CORNERS)) - BEHIND * face.normal
    return dict(zip(MARKERS, points, strict=True))


def true_figures(sim, element) -> tuple[np.ndarray, float]:
    """The true offset (3,) and Hausdorff distance of the square frame's matched vertices,
    metres: each planned vertex the check matched, against where the simulator built it."""
    truth = next(e for e in sim.truth_json()["elements"] if e["global_id"] == ELEMENT)
    built = np.vstack(
        [truth["as_built"]["project"]["outer"], *truth["as_built"]["project"]["holes"]]
    )
    planned = np.vstack(
        [truth["planned"]["project"]["outer"], *truth["planned"]["project"]["holes"]]
    )
    index = [int(np.argmin(np.linalg.norm(planned - p, axis=1))) for p in element.planned]
    moved = built[index] - planned[index]
    return moved.mean(axis=0), float(np.linalg.norm(moved, axis=1).max())


def one_run(model, face, seed: int, survey_sigma: float) -> dict:
    rng = np.random.default_rng(seed)
    distance = rng.uniform(1.5, 2.5)
    along = face.axes[np.argmin(np.abs(face.axes[:, 2]))]
    shift = rng.uniform(0.0, 0.025) * along / np.linalg.norm(along)
    camera = CameraPose(
        camera_facing(model, ELEMENT, distance=distance, yaw_deg=rng.uniform(-15, 15)),
        frames=30,
        seed=seed,
    )
    stakes = wall_stakes(face)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(
            model,
            [ELEMENT],
            camera,
            moves=[Move(ELEMENT, shift=tuple(shift))],
            stakes=stakes,
            markers=MARKERS,
        )
        capture = sim.scene.capture
        depth = filter_capture(capture)
        found = find_stakes(capture, MARKERS)
        seen = sightings(
            found.observations,
            depth,
            capture.intrinsics,
            frames=capture.frames,
            sigma_px=found.sigma_px,
            depths=sighting_depths(marker_points(capture, found, depth=depth)),
        )
        surveyed = {n: p + rng.normal(0, survey_sigma, 3) for n, p in stakes.items()}
        registration = register(seen, surveyed, intrinsics=capture.intrinsics)
        check = check_capture(model, capture, registration, elements=[ELEMENT], depth=depth)
    element = check.elements[0]
    true_offset, true_hausdorff = true_figures(sim, element)
    deviation = element.deviation
    return {
        "seed": seed,
        "distance_m": round(distance, 3),
        "shift_mm": round(1000 * float(np.linalg.norm(shift)), 2),
        "stakes_found": len(found.markers),
        "offset_error_mm": 1000 * float(np.linalg.norm(deviation.offset - true_offset)),
        "hausdorff_mm": 1000 * deviation.hausdorff,
        "true_hausdorff_mm": 1000 * true_hausdorff,
        "band_mm": 1000 * deviation.uncertainty,
        "covered": bool(abs(deviation.hausdorff - true_hausdorff) <= deviation.uncertainty),
        "registration_rms_mm": 1000 * registration.rms,
        "predicted_rms_mm": 1000 * registration.predicted_rms,
        "verdict": deviation.verdict,
    }


def summary(runs: list[dict]) -> dict:
    offsets = [r["offset_error_mm"] for r in runs]
    rms = [r["registration_rms_mm"] for r in runs]
    predicted = [r["predicted_rms_mm"] for r in runs]
    bands = [r["band_mm"] for r in runs]
    errors = [abs(r["hausdorff_mm"] - r["true_hausdorff_mm"]) for r in runs]
    return {
        "runs": len(runs),
        "offset_error_mm_median": statistics.median(offsets),
        "offset_error_mm_p95": float(np.percentile(offsets, 95)),
        "offset_within_3mm": sum(e <= 3.0 for e in offsets) / len(runs),
        "registration_rms_mm_median": statistics.median(rms),
        "predicted_rms_mm_median": statistics.median(predicted),
        "rms_over_predicted_median": statistics.median(np.divide(rms, predicted)),
        "rms_over_predicted_p95": float(np.percentile(np.divide(rms, predicted), 95)),
        "coverage": sum(r["covered"] for r in runs) / len(runs),
        "band_mm_median": statistics.median(bands),
        "band_mm_p10_p90": [float(np.percentile(bands, 10)), float(np.percentile(bands, 90))],
        "hausdorff_error_mm_median": statistics.median(errors),
        "hausdorff_error_mm_p95": float(np.percentile(errors, 95)),
        "all_stakes_found": sum(r["stakes_found"] == len(MARKERS) for r in runs) / len(runs),
    }


def table(*summaries: dict) -> str:
    """The Markdown table of one or more runs' summaries, a row each."""
    rows = [_rows(s) for s in summaries]
    return "\n".join([*rows[0][:2], *(row[2] for row in rows)])


def _rows(s: dict) -> list[str]:
    low, high = s["band_mm_p10_p90"]
    return [
        "| survey σ mm | runs | offset error median / p95 mm | offset within 3 mm | "
        "registration RMS / predicted, medians mm (the runs' ratio: median; p95) | band "
        "covers | band median (p10–p90) mm | abs(H − true) median / p95 mm | all 4 tags "
        "found |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {s['survey_sigma_mm']:g} | {s['runs']} "
        f"| {s['offset_error_mm_median']:.2f} / {s['offset_error_mm_p95']:.2f} "
        f"| {100 * s['offset_within_3mm']:.0f} % "
        f"| {s['registration_rms_mm_median']:.2f} / {s['predicted_rms_mm_median']:.2f} "
        f"({s['rms_over_predicted_median']:.2f}; {s['rms_over_predicted_p95']:.2f}) "
        f"| {100 * s['coverage']:.0f} % | {s['band_mm_median']:.1f} ({low:.1f}–{high:.1f}) "
        f"| {s['hausdorff_error_mm_median']:.1f} / {s['hausdorff_error_mm_p95']:.1f} "
        f"| {100 * s['all_stakes_found']:.0f} % |",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument(
        "--survey-sigma",
        type=float,
        default=DEFAULT_SIGMA_SURVEY,
        help="metres, the stakes' survey noise on each coordinate (default the registration's "
        "assumed 0.002; the registration is told 0.002 whatever this is)",
    )
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument(
        "--table", action="store_true", help="print the table of the results written before"
    )
    args = parser.parse_args()
    if args.table:
        summaries = []
        for path in Path(args.out).glob("tag_checks_survey_*mm.json"):
            written = json.loads(path.read_text())
            sigma = written["summary"]["survey_sigma_mm"]
            summaries.append({"survey_sigma_mm": sigma, **summary(written["runs"])})
        print(table(*sorted(summaries, key=lambda s: s["survey_sigma_mm"])))
        return
    model = open_model(MODEL)
    face = frame_face(model, ELEMENT)
    runs = []
    for k in range(args.runs):
        runs.append(one_run(model, face, 7919 * k + 11, args.survey_sigma))
        r = runs[-1]
        print(
            f"run {k + 1:3d}: {r['distance_m']:.2f} m, offset error {r['offset_error_mm']:.2f} mm, "
            f"RMS {r['registration_rms_mm']:.2f} / {r['predicted_rms_mm']:.2f} mm, band "
            f"{r['band_mm']:.1f} mm {'covers' if r['covered'] else 'MISSES'}",
            flush=True,
        )
    figures = {"survey_sigma_mm": 1000 * args.survey_sigma, **summary(runs)}
    print()
    print(table(figures))
    machine = {"machine": platform.machine(), "python": platform.python_version()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"tag_checks_survey_{1000 * args.survey_sigma:g}mm.json"
    write_json(out / name, {"machine": machine, "summary": figures, "runs": runs})


if __name__ == "__main__":
    main()
