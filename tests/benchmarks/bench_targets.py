"""Do as-built robot targets land on the member as built? Simulated checks.

Run: ``python tests/benchmarks/bench_targets.py [--runs 30]``. Prints a table and writes
``targets.json`` under ``tests/benchmarks/results/``.

Each run: the sample rectangle frame (``rectangle_extrusion.ifc``, 1.6 x 0.8 m, studs
89 mm wide) with its centre stud built 25 mm off its layout (as the sample
``rectangle_stud_25mm``) or turned 2° in the frame's plane, seen by a simulated D455 from
1.5–2.5 m, turned up to 15° (a new draw each run); the capture is checked the way
``fv check`` does (registration from the stakes' observations, the plan-guided check) and
``fv_bim.targets.as_built_targets`` gives the targets. Each target is compared with the
simulator's truth, the member's as-built face: its distance from the true centre line (the
long axis of the true face), how far it lies inside the true face along the centre line
(from the ends; the edge margin is 20 mm) and across it (half the width is 44.5 mm), and
for the members built as planned, its distance from the planned target with the same index
(``fv targets`` with the same end distance, ``edge`` + the guard) and from the planned centre
line. To reach: 95 % of the targets within 3 mm of the true centre line, every target at
least the edge margin inside the true face along it, and the members built as planned within
3 mm of their planned targets.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import shapely

from fv_bim.axes import long_direction
from fv_bim.check import check_files
from fv_bim.faces import frame_face
from fv_bim.model import open_model
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate, write_simulation
from fv_bim.targets import DEFAULT_EDGE, DEFAULT_GUARD, _long_axis, as_built_targets, target_points
from fv_vision.geometry import newell_normal, plane_axes

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "sample_models" / "rectangle_extrusion.ifc"
FRAME = "0phgXNje1PWPPAgyrtMffC"
STUD = "2S$hMQbHTNpOfjKjV0_HAC"  # stud 2, the centre stud
CASES = ("stud 25 mm off", "stud turned 2°")


def moves_for(model, case: str) -> list[Move]:
    """The sample's moves: the centre stud 25 mm along the frame's width, or turned 2°."""
    if case == CASES[0]:
        axes = frame_face(model, FRAME).axes
        along = axes[np.argmin(np.abs(axes[:, 2]))]
        return [Move(STUD, shift=tuple(0.025 * along / np.linalg.norm(along)))]
    return [Move(STUD, rotate_deg=2.0)]


def simulated_check(model, case: str, seed: int, folder: Path, *, frames: int = 30):
    """(run, truth JSON) of one simulated check, written and read back as ``fv check`` does."""
    rng = np.random.default_rng(seed)
    camera = CameraPose(
        camera_facing(
            model, FRAME, distance=rng.uniform(1.5, 2.5), yaw_deg=rng.uniform(-15.0, 15.0)
        ),
        frames=frames,
        seed=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(model, [FRAME], camera, moves=moves_for(model, case))
        capture, obs, truth = write_simulation(sim, folder / f"run{seed}.npz")
        _, run = check_files(MODEL, capture, obs_path=obs, elements=[FRAME])
    return run, json.loads(Path(truth).read_text())


def target_errors(targets, truth: dict, frame: str = "project") -> list[dict]:
    """Per target: the member's name, its distance from the true centre line (``across``),
    along it from the true ends (``end``), from the true long edges (``side``) and off the
    true plane (``normal``), metres, and whether it lies inside the true face; the targets
    and the truth in ``frame``, "project" or "camera" (the simulator's camera, exact)."""
    members = {m["global_id"]: m for e in truth["elements"] for m in e["members"]}
    rows = []
    for point in targets.points:
        built = np.asarray(members[point.member]["as_built"][frame]["outer"])
        origin = built.mean(axis=0)
        normal = newell_normal(built - origin)
        axes = plane_axes(normal / np.linalg.norm(normal))
        face = shapely.Polygon((built - origin) @ axes.T)
        start, end = np.asarray(_long_axis(face).coords)
        length = float(np.linalg.norm(end - start))
        along = (end - start) / length
        _, _, _, width = long_direction(face)
        xy = (point.position - origin) @ axes.T
        s = float((xy - start) @ along)
        across = abs(float((xy - start) @ np.array([-along[1], along[0]])))
        rows.append(
            {
                "member": point.name,
                "source": point.source,
                "across": across,
                "end": min(s, length - s),
                "side": width / 2 - across,
                "normal": abs(float((point.position - origin) @ normal) / np.linalg.norm(normal)),
                "inside": bool(face.contains(shapely.Point(xy))),
            }
        )
    return rows


def planned_errors(model, targets, run) -> np.ndarray:
    """For the members built as planned (every member but the moved stud) and measured: each
    target's distance from the planned target of the same index (planned with the same end
    distance, edge + guard), then that distance's part along the planned centre line and its
    part off it (across and out of the face): (N, 3) metres, NaN where the counts differ."""
    normal = np.cross(*run.elements[0].face_axes)
    planned = target_points(model, FRAME, toward=normal, edge=DEFAULT_EDGE + DEFAULT_GUARD)
    by_member: dict[str, list] = {}
    for point in planned.points:
        by_member.setdefault(point.member, []).append(point)
    built: dict[str, list[np.ndarray]] = {}
    for point in targets.points:
        if point.member != STUD and point.source == "measured":
            built.setdefault(point.member, []).append(point.position)
    rows = []
    for member, points in built.items():
        plan = by_member[member]
        if len(plan) != len(points):
            rows += [[float("nan")] * 3] * len(points)
            continue
        for position, target in zip(points, plan, strict=True):
            shift = position - target.position
            along = float(shift @ target.axis)
            rows.append(
                [np.linalg.norm(shift), abs(along), np.linalg.norm(shift - along * target.axis)]
            )
    return np.array(rows, dtype=float).reshape(-1, 3)


def summary(rows: list[dict], planned: np.ndarray) -> dict:
    across = np.array([r["across"] for r in rows])
    distance, along, off = planned.T
    return {
        "targets": len(rows),
        "across_rms_mm": 1000 * float(np.sqrt(np.mean(across**2))),
        "across_p95_mm": 1000 * float(np.percentile(across, 95)),
        "across_max_mm": 1000 * float(across.max()),
        "within_3mm": float(np.mean(across <= 0.003)),
        "end_margin_min_mm": 1000 * min(r["end"] for r in rows),
        "side_margin_min_mm": 1000 * min(r["side"] for r in rows),
        "normal_max_mm": 1000 * max(r["normal"] for r in rows),
        "inside": float(np.mean([r["inside"] for r in rows])),
        "planned_p95_mm": 1000 * float(np.nanpercentile(distance, 95)),
        "planned_max_mm": 1000 * float(np.nanmax(distance)),
        "planned_within_3mm": float(np.mean(distance <= 0.003)),
        "planned_along_p95_mm": 1000 * float(np.nanpercentile(along, 95)),
        "planned_off_line_p95_mm": 1000 * float(np.nanpercentile(off, 95)),
        "planned_count_mismatch": int(np.isnan(distance).sum()),
    }


FRAMES_COMPARED = ("project", "camera")


def main(argv: list[str] | None = None) -> int:
    from fv_vision.output import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="simulated checks per case")
    args = parser.parse_args(argv)
    model = open_model(MODEL)
    results = {}
    rotations = {case: [] for case in CASES}
    with tempfile.TemporaryDirectory() as folder:
        for case in CASES:
            rows = {frame: [] for frame in FRAMES_COMPARED}
            planned = []
            for seed in range(args.runs):
                run, truth = simulated_check(model, case, seed, Path(folder))
                project = as_built_targets(run)
                camera = as_built_targets(run, transform=run.registration.matrix, frame="camera")
                rows["project"] += target_errors(project, truth, "project")
                rows["camera"] += target_errors(camera, truth, "camera")
                planned.append(planned_errors(model, project, run))
                stud = next(c for c in run.all_checks if c.global_id == STUD)
                rotations[case].append(float(np.degrees(stud.deviation.rotation_in_plane)))
            for frame, found in rows.items():
                studs = [r for r in found if r["member"] == "stud 2"]
                results[f"{case}, {frame}"] = {
                    "all": summary(found, np.vstack(planned)),
                    "moved stud": summary(studs, np.vstack(planned)),
                }
            results[f"{case}, rotation"] = {
                "stud RotationInPlane mean deg": float(np.mean(rotations[case])),
                "stud RotationInPlane sd deg": float(np.std(rotations[case])),
            }
    print(f"as-built targets, {args.runs} simulated checks per case (mm)")
    print(
        f"{'case, frame':<26} {'targets':<10} {'n':>5} {'RMS':>5} {'p95':>5} {'max':>5} "
        f"{'≤3mm':>6} {'end≥':>6} {'side≥':>6} {'inside':>7} {'plan p95':>8} {'plan max':>8} "
        f"{'plan≤3mm':>8} {'along':>6} {'off':>6}"
    )
    for case, parts in results.items():
        if case.endswith("rotation"):
            continue
        for part, s in parts.items():
            print(
                f"{case:<26} {part:<10} {s['targets']:>5} {s['across_rms_mm']:5.2f} "
                f"{s['across_p95_mm']:5.2f} {s['across_max_mm']:5.2f} {100 * s['within_3mm']:5.1f}% "
                f"{s['end_margin_min_mm']:6.1f} {s['side_margin_min_mm']:6.1f} "
                f"{100 * s['inside']:6.1f}% {s['planned_p95_mm']:8.2f} {s['planned_max_mm']:8.2f} "
                f"{100 * s['planned_within_3mm']:7.1f}% {s['planned_along_p95_mm']:6.2f} "
                f"{s['planned_off_line_p95_mm']:6.2f}"
            )
    for case, angles in rotations.items():
        print(
            f"{case}: the moved stud's RotationInPlane {np.mean(angles):.3f}° "
            f"(sd {np.std(angles):.3f}°)"
        )
    out = Path(__file__).parent / "results" / "targets.json"
    write_json(out, {"runs": args.runs, "edge_m": DEFAULT_EDGE, "guard_m": DEFAULT_GUARD} | results)
    print(f"wrote {out.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
