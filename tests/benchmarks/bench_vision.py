"""Accuracy and speed of the vision method on simulated D455 captures of the paper's frames.

Run: ``python tests/benchmarks/bench_vision.py [--trials 5] [--out tests/benchmarks/results]``.
Prints two tables and writes ``vision_accuracy.json`` and ``vision_speed.json``.

Accuracy is the paper's measure, the Hausdorff distance between the measured and the true
vertex sets (outer loop and holes together), with the mean vertex error beside it, for
30-frame captures in the issue's three conditions. Speed is the median wall-clock time on this
machine of growing and outlining one filtered 848x480 frame, and of the whole capture with
filtering; Open3D's RANSAC ``segment_plane`` on the same frame's points is timed beside it
when Open3D is installed (it is not a dependency of FrameVision).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from fv_vision import sim
from fv_vision.extract import extract_frame
from fv_vision.filters import filter_capture
from fv_vision.metrics import hausdorff, mean_vertex_error
from fv_vision.outline import extract_outline
from fv_vision.plane import grow_plane

# (distance m, yaw degrees, limit on the Hausdorff distance in mm) from the issue.
CONDITIONS = ((1.0, 0.0, 10.0), (2.0, 25.0, 20.0), (3.0, 0.0, 35.0))
# A wall stands this far (metres) behind the frame, as in a workshop.
WALL_BEHIND = 1.0
# The paper's Figure 3, Hausdorff at 1 m facing the frame, mm (the pentagon's figure is printed
# twice in the text, identical to the rectangle's).
PAPER_1M = {"square": 28.44, "rectangle": 79.30, "pentagon": 79.30}


def truth_vertices(scene: sim.SimCapture) -> np.ndarray:
    return np.vstack([scene.truth_outer, *scene.truth_holes])


def accuracy(trials: int) -> list[dict]:
    rows = []
    for name in sim.PAPER_FRAMES:
        shape = sim.paper_frame(name)
        for distance, yaw, limit in CONDITIONS:
            hausdorffs, means, corners = [], [], []
            for trial in range(trials):
                scene = sim.simulate_capture(
                    shape,
                    sim.pose_facing(distance, yaw_deg=yaw),
                    seed=trial,
                    wall_distance=distance + WALL_BEHIND,
                )
                outline = extract_frame(scene.capture, sim.board_seed(scene)).outline
                measured = np.vstack([outline.outer, *outline.holes])
                truth = truth_vertices(scene)
                hausdorffs.append(1000 * hausdorff(measured, truth))
                means.append(1000 * mean_vertex_error(measured, truth))
                corners.append(len(measured) == len(truth))
            rows.append(
                {
                    "frame": name,
                    "distance_m": distance,
                    "yaw_deg": yaw,
                    "trials": trials,
                    "hausdorff_mm_median": statistics.median(hausdorffs),
                    "hausdorff_mm_max": max(hausdorffs),
                    "mean_error_mm_median": statistics.median(means),
                    "corner_count_right": sum(corners),
                    "limit_mm": limit,
                    "paper_1m_mm": PAPER_1M[name] if distance == 1.0 else None,
                }
            )
    return rows


def _median_ms(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(1000 * (time.perf_counter() - start))
    return statistics.median(times)


def speed(repeats: int) -> list[dict]:
    rows = []
    for name in sim.PAPER_FRAMES:
        shape = sim.paper_frame(name)
        scene = sim.simulate_capture(shape, sim.pose_facing(1.5), wall_distance=1.5 + WALL_BEHIND)
        capture, seed = scene.capture, sim.board_seed(scene)
        depth = filter_capture(capture)
        intrinsics = capture.intrinsics

        def grow_and_outline(depth=depth, seed=seed, intrinsics=intrinsics):
            extract_outline(grow_plane(depth, intrinsics, seed), intrinsics)

        row = {
            "frame": name,
            "grow_outline_ms": _median_ms(grow_and_outline, repeats),
            "capture_ms": _median_ms(
                lambda c=capture, s=seed: extract_frame(c, s), max(3, repeats // 5)
            ),
            "frames": capture.frames,
            "size": f"{intrinsics.width}x{intrinsics.height}",
        }
        row.update(_open3d_ms(depth, intrinsics, repeats))
        rows.append(row)
    return rows


def _open3d_ms(depth: np.ndarray, intrinsics, repeats: int) -> dict:
    try:
        import open3d as o3d
    except ImportError:
        return {"open3d_ms": None}
    v, u = np.nonzero(np.isfinite(depth))
    points = intrinsics.deproject(u, v, depth[v, u])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    threshold = 3 * sim.D455.depth_rms(1.5, intrinsics.fx)

    def ransac():
        cloud.segment_plane(distance_threshold=threshold, ransac_n=3, num_iterations=1000)

    return {"open3d_ms": _median_ms(ransac, max(3, repeats // 5)), "open3d_points": len(points)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = {"machine": platform.machine(), "python": platform.python_version(), "cores": 2}

    rows = accuracy(args.trials)
    print(
        f"{'frame':<10} {'dist m':>6} {'yaw':>5} {'Hausdorff mm med/max':>22} {'mean mm':>8} "
        f"{'limit':>6} {'paper':>6} {'corners ok':>10}"
    )
    for r in rows:
        paper = f"{r['paper_1m_mm']:.1f}" if r["paper_1m_mm"] else "—"
        print(
            f"{r['frame']:<10} {r['distance_m']:6.1f} {r['yaw_deg']:5.0f} "
            f"{r['hausdorff_mm_median']:10.1f} / {r['hausdorff_mm_max']:6.1f}    "
            f"{r['mean_error_mm_median']:8.1f} {r['limit_mm']:6.0f} {paper:>6} "
            f"{r['corner_count_right']:>5}/{r['trials']}"
        )
    (out / "vision_accuracy.json").write_text(
        json.dumps({"machine": machine, "rows": rows}, indent=2)
    )

    rows = speed(args.repeats)
    print(
        f"\n{'frame':<10} {'grow+outline ms':>16} {'30-frame capture ms':>20} {'Open3D RANSAC ms':>17} {'ratio':>6}"
    )
    for r in rows:
        o3d_ms = r["open3d_ms"]
        ratio = f"{o3d_ms / r['grow_outline_ms']:.1f}x" if o3d_ms else "—"
        o3d_text = f"{o3d_ms:.1f}" if o3d_ms else "not installed"
        print(
            f"{r['frame']:<10} {r['grow_outline_ms']:16.1f} {r['capture_ms']:20.1f} {o3d_text:>17} {ratio:>6}"
        )
    (out / "vision_speed.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
