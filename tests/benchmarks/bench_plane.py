"""Plane growing on simulated frames (against the true front face) and on the real D435 recording.

Run: ``python tests/benchmarks/bench_plane.py``. Prints two tables and writes
``tests/benchmarks/results/plane.json``; the figures in ``docs/filters.md`` ("Growing the
plane" and "Real D435 recording") come from it.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from fv_vision import sim
from fv_vision.camera import sensor_for_device
from fv_vision.capture import load_capture
from fv_vision.errors import FvWarning
from fv_vision.filters import filter_capture
from fv_vision.plane import fit_plane, grow_plane

REPO = Path(__file__).resolve().parents[2]
D435_BAG = (
    REPO.parent / "shared/data/depth/librealsense_corner_walls_d435/single_depth_color_640x480.bag"
)
# name, frame, distance (m), yaw (degrees), wall behind the frame (m)
SCENES = (
    ("square, 1 m", "square", 1.0, 0.0, 1.0),
    ("square, 2 m", "square", 2.0, 0.0, 1.0),
    ("square, 3 m", "square", 3.0, 0.0, 1.0),
    ("square, 2 m, turned 25°", "square", 2.0, 25.0, 1.0),
    ("rectangle, 2 m", "rectangle", 2.0, 0.0, 1.0),
    ("pentagon, 1.5 m", "pentagon", 1.5, 0.0, 1.0),
    ("square, 1 m, wall 0.1 m behind", "square", 1.0, 0.0, 0.1),
    ("square, 3 m, wall 0.1 m behind", "square", 3.0, 0.0, 0.1),
)
D435_SEEDS = {"far wall (left)": (150, 240), "near wall (right)": (560, 120)}


def simulated() -> list[dict]:
    rows = []
    for name, frame, distance, yaw, behind in SCENES:
        shape = sim.paper_frame(frame)
        shot = sim.simulate_capture(
            shape,
            sim.pose_facing(distance, yaw_deg=yaw),
            wall_distance=distance + behind + 0.1,
            seed=5,
        )
        depth = filter_capture(shot.capture)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FvWarning)
            region = grow_plane(depth, shot.capture.intrinsics, sim.board_seed(shot))
        truth = shot.front_mask
        normal = shot.pose[:3, 2]  # the front face looks at the camera
        d = -float(normal @ shot.pose[:3, 3])
        wall = shot.surface == sim.SURFACES.index("wall")
        rows.append(
            {
                "scene": name,
                "iou": float((region.mask & truth).sum() / (region.mask | truth).sum()),
                "wall_pixels": int((region.mask & wall).sum()),
                "normal_error_deg": float(
                    np.degrees(np.arccos(min(1.0, abs(region.normal @ normal))))
                ),
                "offset_error_mm": 1000 * abs(region.d - d),
                "rms_mm": 1000 * region.rms,
            }
        )
    return rows


def real() -> dict | None:
    if not D435_BAG.exists():
        return None
    capture = load_capture(D435_BAG)
    sensor = sensor_for_device(capture.device)
    depth = filter_capture(capture)
    regions, rows = {}, []
    for name, seed in D435_SEEDS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FvWarning)
            region = grow_plane(depth, capture.intrinsics, seed, sensor=sensor)
        regions[name] = region
        z = depth[region.mask]
        rows.append(
            {
                "wall": name,
                "seed": list(seed),
                "pixels": region.pixels,
                "normal": region.normal.round(3).tolist(),
                "d_m": region.d,
                "rms_mm": 1000 * region.rms,
                "depth_m": [float(np.percentile(z, 1)), float(np.percentile(z, 99))],
                "sensor_sigma_mm": 1000
                * float(sensor.depth_rms(np.median(z), capture.intrinsics.fx)),
            }
        )
    far, near = regions.values()
    angle = float(np.degrees(np.arccos(abs(far.normal @ near.normal))))
    # The far wall's own noise: plane fits to 40 x 40 px patches of one raw frame.
    raw = capture.depth_m(0)
    patches = []
    for u0, v0 in ((100, 200), (150, 240), (200, 300), (60, 100)):
        patch = raw[v0 : v0 + 40, u0 : u0 + 40]
        v, u = np.nonzero(np.isfinite(patch))
        patches.append(
            1000 * fit_plane(capture.intrinsics.deproject(u + u0, v + v0, patch[v, u]))[2]
        )
    return {
        "walls": rows,
        "angle_deg": angle,
        "shared_pixels": int((far.mask & near.mask).sum()),
        "far_wall_raw_patch_rms_mm": patches,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    rows = simulated()
    print(f"{'scene':<32} {'IoU':>6} {'wall px':>7} {'normal °':>9} {'offset mm':>9} {'RMS mm':>7}")
    for r in rows:
        print(
            f"{r['scene']:<32} {r['iou']:6.3f} {r['wall_pixels']:7d} {r['normal_error_deg']:9.3f} "
            f"{r['offset_error_mm']:9.2f} {r['rms_mm']:7.2f}"
        )
    d435 = real()
    if d435:
        print(
            f"\n{'D435 wall':<20} {'seed':>10} {'pixels':>8} {'RMS mm':>7} {'depth m':>11} {'σ model mm':>10}"
        )
        for w in d435["walls"]:
            print(
                f"{w['wall']:<20} {str(tuple(w['seed'])):>10} {w['pixels']:8d} {w['rms_mm']:7.1f} "
                f"{w['depth_m'][0]:5.2f}–{w['depth_m'][1]:4.2f} {w['sensor_sigma_mm']:10.1f}"
            )
        print(
            f"angle between the walls {d435['angle_deg']:.1f}°; shared pixels {d435['shared_pixels']}; "
            f"far-wall raw 40x40 patch RMS {', '.join(f'{p:.1f}' for p in d435['far_wall_raw_patch_rms_mm'])} mm"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "plane.json").write_text(json.dumps({"simulated": rows, "d435": d435}, indent=2))


if __name__ == "__main__":
    main()
