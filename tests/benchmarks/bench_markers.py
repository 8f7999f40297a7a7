"""Accuracy and speed of the stake markers (AprilTag 36h11) on simulated D455 captures.

Run: ``python tests/benchmarks/bench_markers.py [--views 100] [--repeats 30] [--out DIR]
[--speed-only]``.
Prints two tables and writes ``markers.json``.

Each view is an 848 x 480 capture (10 depth frames, one infrared frame) of four 15 cm tags
with random ids, placed at random in the image's quarters at a random distance in the
condition's range, facing the camera or turned by a random yaw and pitch, in front of a wall
1 m behind the farthest. Every condition is run with the emitter off and on (the depth is the
same: the emitter only adds its dots to the infrared). Per condition: the share of tags found
with their id, the centre's error against the projected truth (RMS and 95th percentile, px),
the mean corner offset (u, v), how the reported sigma compares with the error (RMS error /
RMS sigma), the 3D point's error against the tag's true centre from the filtered depth (mm)
and its sigma's ratio likewise, and the median time of ``find_markers`` plus ``marker_point``
for the four tags beside OpenCV's ``ArucoDetector.detectMarkers`` alone (the peer, timed on
the same image in the same run). OpenCV's own corner refinements are scored beside ours on
the same images: sub-pixel (``CORNER_REFINE_SUBPIX``) and AprilTag (``CORNER_REFINE_APRILTAG``)
centres as their quads' diagonals cross.

Speed, apart: one 848 x 480 view of five tags 1.2 to 2.3 m away, the median of ``--repeats``
calls of ``find_markers`` plus ``marker_point`` for every tag found, and of the peer
``detectMarkers`` alone on the same image, timed in turns; and what ``fv observe`` does once
the capture is loaded, on a 30-frame capture of the same view with 3 infrared frames:
``fv_bim.find_stakes.find_stakes`` (the infrared's mean, the tags) and ``marker_points`` (their
points, from the depth filtered round each tag).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
from timing import median_ms

from fv_bim.find_stakes import find_stakes, marker_points
from fv_vision import sim
from fv_vision.filters import filter_capture
from fv_vision.markers import find_markers, marker_point
from fv_vision.output import write_json

# (distance range m, tilt range degrees): the tag's yaw and pitch are each drawn from
# +-tilt range, a random sign for each.
CONDITIONS = (
    ((1.0, 1.5), (0.0, 0.0)),
    ((1.5, 2.0), (0.0, 0.0)),
    ((2.0, 2.5), (0.0, 0.0)),
    ((1.0, 1.75), (20.0, 40.0)),
    ((1.75, 2.5), (20.0, 40.0)),
)
CAMERA = sim.d455_intrinsics(848, 480)
TAGS = 4
FRAMES = 10
# Where in the image each tag's centre may fall: the middle of each quarter, +-30 % of it.
QUARTERS = ((0.25, 0.27), (0.75, 0.27), (0.25, 0.73), (0.75, 0.73))
# Pixels a cell from which every tag must be found (issue 10: >= 99 %).
LARGE_CELL_PX = 3.5


def _peer(method: int) -> cv2.aruco.ArucoDetector:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = method
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    return cv2.aruco.ArucoDetector(dictionary, parameters)


PEERS = {
    "none": _peer(cv2.aruco.CORNER_REFINE_NONE),
    "subpix": _peer(cv2.aruco.CORNER_REFINE_SUBPIX),
    "apriltag": _peer(cv2.aruco.CORNER_REFINE_APRILTAG),
}


def view(rng: np.random.Generator, distances, tilts, seed: int):
    """One view's targets (T, 3), ids, plate normals and the scene (emitter off and on)."""
    targets, normals = [], []
    for u_share, v_share in QUARTERS:
        z = rng.uniform(*distances)
        u = (u_share + rng.uniform(-0.3, 0.3) * 0.25) * CAMERA.width
        v = (v_share + rng.uniform(-0.3, 0.3) * 0.25) * CAMERA.height
        targets.append(CAMERA.rays(u, v) * z)
        yaw, pitch = (math.radians(rng.uniform(*tilts)) * rng.choice([-1, 1]) for _ in range(2))
        normal = np.array([math.sin(yaw), 0.0, -math.cos(yaw)])
        tip = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)],
                        [0, math.sin(pitch), math.cos(pitch)]])  # fmt: skip
        normals.append(tip @ normal)
    ids = [int(i) for i in rng.choice(587, size=TAGS, replace=False)]
    common = {
        "targets": targets,
        "markers": ids,
        "marker_normals": normals,
        "intrinsics": CAMERA,
        "wall_distance": distances[1] + 1.0,
        "seed": seed,
        "ir_frames": 1,
    }
    off = sim.simulate_scene([], frames=FRAMES, **common)
    on = sim.simulate_scene([], frames=1, emitter=True, **common)
    return off, on.capture.ir[0]


def quad_centre(quad: np.ndarray) -> np.ndarray:
    """Where the diagonals of a (4, 2) quad cross."""
    p, r = quad[0], quad[2] - quad[0]
    q, s = quad[1], quad[3] - quad[1]
    return p + np.cross(q - p, s) / np.cross(r, s) * r


def score_view(scene, image, depth, sums: dict) -> None:
    """Add one image's results to the condition's lists in ``sums``."""
    truth = {marker: k for k, marker in enumerate(scene.markers)}
    start = time.perf_counter()
    found = find_markers(image)
    points = [marker_point(depth, scene.capture.intrinsics, m) for m in found if m.id in truth]
    sums["ours_ms"].append(1000 * (time.perf_counter() - start))
    start = time.perf_counter()
    PEERS["none"].detectMarkers(image)
    sums["peer_ms"].append(1000 * (time.perf_counter() - start))
    sums["tags"] += len(scene.markers)
    sums["wrong"] += sum(m.id not in truth for m in found)
    right = [m for m in found if m.id in truth]
    sums["found"] += len(right)
    # The issue's bar: tags seen at 3.5 px a cell or more (their sides' mean length / 8).
    ids = {m.id for m in right}
    for k, marker in enumerate(scene.markers):
        sides = np.linalg.norm(np.diff(scene.tag_pixels[k][[0, 1, 2, 3, 0]], axis=0), axis=1)
        if sides.mean() / sim.TAG_CELLS >= LARGE_CELL_PX:
            sums["large"] += 1
            sums["large_found"] += marker in ids
    for marker, (point, sigma) in zip(right, points, strict=True):
        k = truth[marker.id]
        sums["centre"].append(float(np.hypot(*(marker.centre - scene.target_pixels[k]))))
        sums["sigma"].append(marker.sigma)
        sums["bias"].append((marker.corners - scene.tag_pixels[k]).mean(axis=0))
        sums["cell_px"].append(float(np.mean(np.linalg.norm(np.diff(
            scene.tag_pixels[k][[0, 1, 2, 3, 0]], axis=0), axis=1))) / sim.TAG_CELLS)  # fmt: skip
        error = point - scene.targets[k]
        ray = point / np.linalg.norm(point)
        sums["point"].append(1000 * float(np.linalg.norm(error)))
        sums["point_along"].append(1000 * float(error @ ray))
        sums["point_sigma"].append(1000 * sigma)
    for name in ("subpix", "apriltag"):
        corners, ids, _ = PEERS[name].detectMarkers(image)
        for quad, marker in zip(corners, [] if ids is None else ids.ravel(), strict=True):
            if int(marker) in truth:
                k = truth[int(marker)]
                quad = quad.reshape(4, 2).astype(np.float64)
                centre = quad_centre(quad) - scene.target_pixels[k]
                sums[f"{name}_centre"].append(float(np.hypot(*centre)))
                sums[f"{name}_bias"].append((quad - scene.tag_pixels[k]).mean(axis=0))


def rms(values) -> float | None:
    return math.sqrt(float(np.mean(np.square(values)))) if len(values) else None


def p95(values) -> float | None:
    return float(np.percentile(values, 95)) if len(values) else None


def summary(distances, tilts, emitter: bool, views: int, sums: dict) -> dict:
    def bias(key):
        return np.mean(sums[key], axis=0).round(3).tolist() if sums[key] else None

    centre_rms, sigma_rms = rms(sums["centre"]), rms(sums["sigma"])
    along_rms, point_sigma_rms = rms(sums["point_along"]), rms(sums["point_sigma"])
    return {
        "distance_m": list(distances),
        "tilt_deg": list(tilts),
        "emitter": emitter,
        "views": views,
        "tags": sums["tags"],
        "found": sums["found"],
        "found_rate": sums["found"] / sums["tags"],
        "tags_3_5px": sums["large"],
        "found_rate_3_5px": sums["large_found"] / sums["large"] if sums["large"] else None,
        "wrong_ids": sums["wrong"],
        "cell_px": [min(sums["cell_px"]), max(sums["cell_px"])] if sums["cell_px"] else None,
        "centre_rms_px": centre_rms,
        "centre_p95_px": p95(sums["centre"]),
        "corner_bias_px": bias("bias"),
        "sigma_ratio": centre_rms / sigma_rms if centre_rms and sigma_rms else None,
        "opencv_subpix_found": len(sums["subpix_centre"]),
        "opencv_subpix_centre_rms_px": rms(sums["subpix_centre"]),
        "opencv_apriltag_found": len(sums["apriltag_centre"]),
        "opencv_apriltag_centre_rms_px": rms(sums["apriltag_centre"]),
        "opencv_apriltag_corner_bias_px": bias("apriltag_bias"),
        "point_rms_mm": rms(sums["point"]),
        "point_p95_mm": p95(sums["point"]),
        "point_sigma_ratio": along_rms / point_sigma_rms if point_sigma_rms else None,
        "ours_ms": statistics.median(sums["ours_ms"]),
        "peer_ms": statistics.median(sums["peer_ms"]),
    }


def run(views: int) -> list[dict]:
    rows = []
    for index, (distances, tilts) in enumerate(CONDITIONS):
        keys = ("centre", "sigma", "bias", "cell_px", "point", "point_along", "point_sigma",
                "ours_ms", "peer_ms", "subpix_centre", "subpix_bias", "apriltag_centre",
                "apriltag_bias")  # fmt: skip
        counts = {"tags": 0, "found": 0, "wrong": 0, "large": 0, "large_found": 0}
        sums = {emitter: {k: [] for k in keys} | dict(counts) for emitter in (False, True)}
        rng = np.random.default_rng(index)
        for trial in range(views):
            scene, lit = view(rng, distances, tilts, seed=1000 * index + trial)
            depth = filter_capture(scene.capture)
            score_view(scene, scene.capture.ir[0], depth, sums[False])
            score_view(scene, lit, depth, sums[True])
        rows += [summary(distances, tilts, emitter, views, sums[emitter]) for emitter in sums]
    return rows


def speed(repeats: int) -> dict:
    """Median ms of the whole marker step on a five-tag view, beside the peer's detection."""
    targets = [[-0.55, -0.3, 1.2], [0.5, -0.28, 1.5], [-0.6, 0.35, 1.8], [0.7, 0.4, 2.0],
               [0.05, 0.02, 2.3]]  # fmt: skip
    scene = sim.simulate_scene(
        [], targets=targets, markers=[3, 70, 150, 311, 586], frames=FRAMES, intrinsics=CAMERA,
        wall_distance=3.3, ir_frames=1, seed=7,
    )  # fmt: skip
    image, depth = scene.capture.ir[0], filter_capture(scene.capture)

    def ours():
        return [marker_point(depth, CAMERA, m) for m in find_markers(image)]

    # What fv observe does once the capture is loaded (30 depth frames, 3 infrared): the
    # infrared's mean, the tags, and their points from the depth filtered round each tag.
    observed = sim.simulate_scene(
        [], targets=targets, markers=[3, 70, 150, 311, 586], frames=30, intrinsics=CAMERA,
        wall_distance=3.3, ir_frames=3, seed=7,
    )  # fmt: skip
    stakes = {f"S{k}": tag for k, tag in enumerate(observed.markers)}

    def observe():
        return marker_points(observed.capture, find_stakes(observed.capture, stakes))

    found = len(ours())
    ours_ms, peer_ms, observe_ms = [], [], []
    for _ in range(repeats):
        ours_ms.append(median_ms(ours, 1))
        peer_ms.append(median_ms(lambda: PEERS["none"].detectMarkers(image), 1))
        observe_ms.append(median_ms(observe, 1))
    ours_ms, peer_ms = statistics.median(ours_ms), statistics.median(peer_ms)
    observe_ms = statistics.median(observe_ms)
    return {"tags": len(targets), "found": found, "repeats": repeats, "ours_ms": ours_ms,
            "peer_ms": peer_ms, "ratio": ours_ms / peer_ms, "observe_ms": observe_ms,
            "observe_ratio": observe_ms / peer_ms, "observe_points": len(observe())}  # fmt: skip


def _share(value) -> str:
    return "—" if value is None else f"{100 * value:.1f} %"


def _number(value, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def table(rows: list[dict]) -> str:
    head = (
        "| distance m | tilt ° | emitter | px a cell | found | found at ≥ 3.5 px a cell | "
        "centre RMS / p95 px | "
        "OpenCV subpix / AprilTag RMS px | corner offset px (ours; OpenCV AprilTag) | "
        "σ ratio | point RMS / p95 mm | point σ ratio | ours ms | peer ms | ratio |"
    )
    lines = [head, "|" + "---|" * 15]
    for r in rows:
        cell = r["cell_px"] or [0, 0]
        lines.append(
            f"| {r['distance_m'][0]:.2f}–{r['distance_m'][1]:.2f} "
            f"| {r['tilt_deg'][0]:.0f}–{r['tilt_deg'][1]:.0f} "
            f"| {'on' if r['emitter'] else 'off'} | {cell[0]:.1f}–{cell[1]:.1f} "
            f"| {r['found']}/{r['tags']} "
            f"| {_share(r['found_rate_3_5px'])} of {r['tags_3_5px']} "
            f"| {_number(r['centre_rms_px'], 3)} / {_number(r['centre_p95_px'], 3)} "
            f"| {_number(r['opencv_subpix_centre_rms_px'], 2)} / "
            f"{_number(r['opencv_apriltag_centre_rms_px'], 2)} "
            f"| {r['corner_bias_px']}; {r['opencv_apriltag_corner_bias_px']} "
            f"| {_number(r['sigma_ratio'], 2)} "
            f"| {_number(r['point_rms_mm'], 2)} / {_number(r['point_p95_mm'], 2)} "
            f"| {_number(r['point_sigma_ratio'], 2)} "
            f"| {r['ours_ms']:.1f} | {r['peer_ms']:.1f} | {r['ours_ms'] / r['peer_ms']:.1f}x |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=100, help="views per condition")
    parser.add_argument("--repeats", type=int, default=30, help="timed calls for the speed")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument(
        "--speed-only",
        action="store_true",
        help="time again and keep the accuracy rows of the markers.json written before",
    )
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    timed = speed(args.repeats)
    if args.speed_only:
        rows = json.loads((out / "markers.json").read_text())["rows"]
    else:
        rows = run(args.views)
        print(table(rows))
    print(
        f"\nspeed, 848x480, {timed['found']} of {timed['tags']} tags: find_markers + marker_point "
        f"{timed['ours_ms']:.1f} ms, detectMarkers alone {timed['peer_ms']:.1f} ms "
        f"({timed['ratio']:.1f}x)"
    )
    print(
        f"fv observe after loading (30 depth frames, 3 infrared; {timed['observe_points']} tags "
        f"with their points): {timed['observe_ms']:.1f} ms ({timed['observe_ratio']:.1f}x the "
        "peer's detection alone)"
    )
    machine = {"machine": platform.machine(), "python": platform.python_version(), "cores": 2}
    settings = {"camera": "D455 848x480", "tag_size_m": sim.TAG_SIZE, "tags_per_view": TAGS,
                "depth_frames": FRAMES, "opencv": cv2.__version__}  # fmt: skip
    payload = {"machine": machine, "settings": settings, "speed": timed, "rows": rows}
    write_json(out / "markers.json", payload)


if __name__ == "__main__":
    main()
