"""Accuracy and speed of the vision method on simulated D455 captures of the paper's frames.

Run: ``python tests/benchmarks/bench_vision.py [--trials 5] [--speed-only] [--out DIR]``.
Prints two tables and writes ``vision_accuracy.json`` and ``vision_speed.json``.

Accuracy is the paper's measure, the Hausdorff distance between the measured and the true
vertex sets (outer loop and holes together), with the mean vertex error beside it, for
30-frame captures in the issue's three conditions. Speed is the median wall-clock time on this
machine of growing and of outlining one filtered frame (the paper's frames at 1.5 m and a
2.4 x 1.2 m stud wall at 2.5 m, at 848x480 and 1280x720), beside OpenCV's connected
components of the same image's valid pixels (a peer timed in the same run), and of the whole
30-frame capture with filtering (targets: 300 ms at 1280x720); Open3D's RANSAC
``segment_plane`` on the 848x480 frame's points is timed beside it when Open3D is installed (it
is not a dependency of FrameVision).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from timing import median_ms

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


def stud_wall(width: float = 1.2, height: float = 2.4, studs: int = 4) -> sim.FrameShape:
    """A timber stud wall: 38 x 89 mm studs and plates, seen on their 38 mm faces."""
    face = 0.038
    outer = np.array([[0, 0], [width, 0], [width, height], [0, height]]) - [width / 2, height / 2]
    bay = (width - studs * face) / (studs - 1)
    holes = tuple(
        np.array([[x, face], [x, height - face], [x + bay, height - face], [x + bay, face]])
        - [width / 2, height / 2]
        for x in (face + i * (face + bay) for i in range(studs - 1))
    )
    return sim.FrameShape("stud wall", outer, holes, board_depth=0.089)


# (name, shape, distance m): the speed scenes, each at 848x480 and 1280x720.
SPEED_SCENES = (
    *((name, lambda name=name: sim.paper_frame(name), 1.5) for name in sim.PAPER_FRAMES),
    ("stud wall 2.4x1.2 m", stud_wall, 2.5),
)
SPEED_SIZES = ((848, 480), (1280, 720))


def _bottom_plate_seed(scene: sim.SimCapture) -> tuple[int, int]:
    """A pixel in the middle of the bottom plate's face (the first outer edge)."""
    a, b = scene.shape.outer[0], scene.shape.outer[1]
    local = [(a[0] + b[0]) / 2 + 0.02, a[1] + 0.019, 0.0]  # off the middle stud
    u, v = scene.capture.intrinsics.project(scene.pose[:3, :3] @ local + scene.pose[:3, 3])
    return int(round(u)), int(round(v))


def speed(repeats: int) -> list[dict]:
    rows = []
    for width, height in SPEED_SIZES:
        camera = sim.d455_intrinsics(width, height)
        for name, make, distance in SPEED_SCENES:
            scene = sim.simulate_capture(
                make(),
                sim.pose_facing(distance),
                wall_distance=distance + WALL_BEHIND,
                intrinsics=camera,
            )
            capture = scene.capture
            seed = sim.board_seed(scene) if name in sim.PAPER_FRAMES else _bottom_plate_seed(scene)
            depth = filter_capture(capture)
            intrinsics = capture.intrinsics
            region = grow_plane(depth, intrinsics, seed)
            valid = np.isfinite(depth).view(np.uint8)
            row = {
                "frame": name,
                "size": f"{width}x{height}",
                "distance_m": distance,
                "pixels": region.pixels,
                "grow_ms": median_ms(partial(grow_plane, depth, intrinsics, seed), repeats),
                "outline_ms": median_ms(partial(extract_outline, region, intrinsics), repeats),
                # A peer measured in the same run: one labelling of the image's valid pixels.
                "opencv_components_ms": median_ms(
                    partial(cv2.connectedComponentsWithStats, valid, connectivity=8), repeats
                ),
                "frames": capture.frames,
            }
            row["grow_outline_ms"] = row["grow_ms"] + row["outline_ms"]
            # The whole capture: filtering its 30 frames, growing and outlining.
            row["capture_ms"] = median_ms(
                partial(extract_frame, capture, seed), max(3, repeats // 5)
            )
            if width == 848:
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

    return {"open3d_ms": median_ms(ransac, max(3, repeats // 5)), "open3d_points": len(points)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--speed-only", action="store_true", help="skip the accuracy table")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = {"machine": platform.machine(), "python": platform.python_version(), "cores": 2}

    if not args.speed_only:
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
        f"\n{'frame':<20} {'size':>9} {'pixels':>7} {'grow ms':>8} {'outline ms':>10} "
        f"{'sum ms':>7} {'target':>6} {'CC ms':>6} {'/CC':>5} {'capture ms':>10} {'RANSAC/ours':>11}"
    )
    for r in rows:
        target = 20 if r["size"] == "848x480" else 40
        ransac = r.get("open3d_ms")
        ratio = f"{ransac / r['grow_outline_ms']:.1f}x" if ransac else "—"
        capture = f"{r['capture_ms']:.0f}" if "capture_ms" in r else "—"
        print(
            f"{r['frame']:<20} {r['size']:>9} {r['pixels']:7d} {r['grow_ms']:8.1f} "
            f"{r['outline_ms']:10.1f} {r['grow_outline_ms']:7.1f} {target:6d} "
            f"{r['opencv_components_ms']:6.2f} {r['grow_outline_ms'] / r['opencv_components_ms']:4.0f}x "
            f"{capture:>10} {ratio:>11}"
        )
    (out / "vision_speed.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
