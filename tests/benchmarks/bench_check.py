"""End-to-end accuracy and speed of ``fv check`` on simulated captures with a known deviation.

Run: ``python tests/benchmarks/bench_check.py [--trials 5]``. Prints two tables and writes
``check_accuracy.json`` and ``check_speed.json`` under ``tests/benchmarks/results/``.

Accuracy follows the issue: the paper's three frames (sample plan models, extrusion
variants) seen from 1.5 m by a simulated D455, four stakes surveyed to ±2 mm (uniform noise
on each coordinate) and observed to ±1 px (uniform noise on u and v), with an injected
as-built shift of 0, 10 and 25 mm (in the frame's plane) and a 2° turn in its plane. For each
run: the error of the recovered offset (measured minus true mean displacement), the largest
error of a vertex's recovered displacement, the registration RMS, and the Hausdorff distance
of the measured outline against the true as-built one.

Speed: ``fv check`` of one frame as a command (start-up included), and the time each
additional element in the same capture adds (the assembly's members checked one by one).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fv_bim.check import check_capture
from fv_bim.faces import frame_face
from fv_bim.georef import stakes_from_model
from fv_bim.model import open_model
from fv_bim.register import register
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate, write_simulation
from fv_bim.stakes import Observations, observe
from fv_vision.filters import filter_capture
from fv_vision.metrics import hausdorff

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_models"
FRAMES = {
    "square": ("square_extrusion.ifc", "2wm$rOUkDVYxf97ugwTJKF"),
    "rectangle": ("rectangle_extrusion.ifc", "0phgXNje1PWPPAgyrtMffC"),
    "pentagon": ("pentagon_extrusion.ifc", "0FhvqkWMfQFfFQzXL4Dwmc"),
}
DISTANCE = 1.5
STAKES_USED = 4
SURVEY_NOISE = 0.002  # metres, uniform ± on each coordinate
PIXEL_NOISE = 1.0  # pixels, uniform ± on u and v
LIMIT_OFFSET = 0.005
LIMIT_HAUSDORFF = 0.012


def deviations(model, element: str) -> dict[str, list[Move]]:
    """The issue's injected deviations, in the frame's plane: shifts along its width, a turn."""
    axes = frame_face(model, element).axes
    along = axes[np.argmin(np.abs(axes[:, 2]))]
    along = along / np.linalg.norm(along)
    return {
        "shift 0 mm": [],
        "shift 10 mm": [Move(element, shift=tuple(0.010 * along))],
        "shift 25 mm": [Move(element, shift=tuple(0.025 * along))],
        "rotation 2°": [Move(element, rotate_deg=2.0)],
    }


def one_run(model, element, moves, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    camera = CameraPose(
        camera_facing(model, element, distance=DISTANCE, yaw_deg=rng.uniform(-15, 15)),
        frames=30,
        seed=seed,
    )
    sim = simulate(model, [element], camera, moves=moves)
    capture = sim.scene.capture
    names = sorted(sim.observations)[:STAKES_USED]
    surveyed = stakes_from_model(model)
    stakes = {n: surveyed[n] + rng.uniform(-SURVEY_NOISE, SURVEY_NOISE, 3) for n in names}
    pixels = {n: sim.observations[n] + rng.uniform(-PIXEL_NOISE, PIXEL_NOISE, 2) for n in names}
    depth = filter_capture(capture)
    observed = observe(Observations(kind="pixel", values=pixels), depth, capture.intrinsics)
    registration = register(observed, stakes)
    check = check_capture(model, capture, registration, elements=[element], depth=depth).elements[0]
    truth = next(e for e in sim.truth_json()["elements"] if e["global_id"] == element)
    built = truth["as_built"]["project"]
    planned = truth["planned"]["project"]
    built_corners = np.vstack([built["outer"], *built["holes"]])
    planned_corners = np.vstack([planned["outer"], *planned["holes"]])
    # The true displacement of each matched planned corner (the truth keeps the planned order).
    index = [int(np.argmin(np.linalg.norm(planned_corners - p, axis=1))) for p in check.planned]
    true_displacement = built_corners[index] - planned_corners[index]
    measured_displacement = check.measured - check.planned
    vertex_error = np.linalg.norm(measured_displacement - true_displacement, axis=1)
    offset_error = check.deviation.offset - true_displacement.mean(axis=0)
    return {
        "offset_error_mm": 1000 * float(np.linalg.norm(offset_error)),
        "vertex_error_max_mm": 1000 * float(vertex_error.max()),
        "registration_rms_mm": 1000 * registration.rms,
        "hausdorff_vs_truth_mm": 1000 * hausdorff(np.vstack(check.measured_loops), built_corners),
        "hausdorff_vs_plan_mm": 1000 * check.deviation.hausdorff,
    }


def accuracy(trials: int) -> list[dict]:
    rows = []
    for frame, (file, element) in FRAMES.items():
        model = open_model(SAMPLES / file)
        for label, moves in deviations(model, element).items():
            runs = [one_run(model, element, moves, seed=1000 * t + 7) for t in range(trials)]
            row = {"frame": frame, "deviation": label, "trials": trials}
            for key in runs[0]:
                values = [r[key] for r in runs]
                row[f"{key}_median"] = statistics.median(values)
                row[f"{key}_max"] = max(values)
            rows.append(row)
    return rows


def speed(repeats: int) -> dict:
    file, element = FRAMES["square"]
    model = open_model(SAMPLES / file)
    with tempfile.TemporaryDirectory() as folder:
        camera = CameraPose(camera_facing(model, element, distance=DISTANCE), frames=30)
        npz, obs, _ = write_simulation(simulate(model, [element], camera), Path(folder) / "cap.npz")
        command = [
            sys.executable,
            "-m",
            "fv_bim.cli",
            "check",
            str(SAMPLES / file),
            str(npz),
            "--obs",
            str(obs),
            "--element",
            element,
            "--out",
            str(Path(folder) / "o.ifc"),
        ]
        command_s = []
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True)
            command_s.append(time.perf_counter() - start)
        from fv_bim.check import check_files

        _, run = check_files(SAMPLES / file, npz, obs_path=obs, elements=[element])
        from fv_vision.capture import load_capture

        capture = load_capture(npz)

        def timed(elements):
            start = time.perf_counter()
            check_capture(model, capture, run.registration, elements=elements, depth=run.depth)
            return time.perf_counter() - start

        # With the capture filtered once, each further element costs one check of it alone
        # (its members come with it: checking a member on its own beside it is refused).
        one = statistics.median(timed([element]) for _ in range(repeats))
    return {
        "fv_check_one_frame_s": statistics.median(command_s),
        "check_one_element_s": one,
        "members_of_the_element": len(run.elements[0].members),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    rows = accuracy(args.trials)
    print(
        f"{'frame':<10} {'deviation':<12} {'offset err mm':>14} {'vertex err mm':>14} "
        f"{'reg RMS mm':>11} {'H vs truth mm':>14}   (median / max of {args.trials})"
    )
    for r in rows:
        print(
            f"{r['frame']:<10} {r['deviation']:<12} "
            f"{r['offset_error_mm_median']:6.1f} / {r['offset_error_mm_max']:5.1f} "
            f"{r['vertex_error_max_mm_median']:6.1f} / {r['vertex_error_max_mm_max']:5.1f} "
            f"{r['registration_rms_mm_median']:5.1f} / {r['registration_rms_mm_max']:4.1f} "
            f"{r['hausdorff_vs_truth_mm_median']:6.1f} / {r['hausdorff_vs_truth_mm_max']:5.1f}"
        )
    limits = {
        "offset_error_mm": 1000 * LIMIT_OFFSET,
        "hausdorff_vs_truth_mm": 1000 * LIMIT_HAUSDORFF,
    }
    (out / "check_accuracy.json").write_text(json.dumps({"limits": limits, "rows": rows}, indent=2))

    figures = speed(args.repeats)
    print(f"\nfv check, one frame, start-up included: {figures['fv_check_one_frame_s']:.2f} s")
    print(
        f"check_capture, each element once the capture is filtered (with its "
        f"{figures['members_of_the_element']} members): {figures['check_one_element_s']:.3f} s"
    )
    (out / "check_speed.json").write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
