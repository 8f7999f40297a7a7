"""How fast ``fv export-cloud`` turns a 30-frame 848 x 480 capture into a LAS, LAZ or PLY file.

The capture is the paper's square frame simulated 1.5 m in front of a D455 (30 depth frames,
3 infrared frames, colour), carried 500 km out into site coordinates. Timed, wall clock: the
median of ``REPEATS`` rounds that each run every step once, so a change in the load of this
shared machine falls on all steps alike (compare the ratios). The steps: loading the capture
(not counted), filtering it, building the cloud from the filtered depth (deprojection,
transform, intensity, colour), writing each format, and the two end-to-end figures the issue
asks for, after loading: with the filtering and without it. Peers on the same points, in the
same rounds: ``laspy`` writing the LAS alone (a ready ``LasData``), ``np.savetxt`` of x, y, z
to 0.1 mm (the text file a user might write instead) and ``np.save`` of the (N, 3) float64
array (the floor: memory to disk). The whole ``fv export-cloud`` process (start-up and loading
included) is timed once per format too.

Prints a table and writes ``tests/benchmarks/results/export_cloud.json``.
Run: ``python tests/benchmarks/bench_export_cloud.py`` (about a minute on two cores).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import laspy
import numpy as np

from fv_vision import sim
from fv_vision.capture import load_capture, save_capture
from fv_vision.cloud import capture_cloud
from fv_vision.cloud_write import write_cloud
from fv_vision.filters import filter_capture
from fv_vision.output import write_json

RESULTS = Path(__file__).resolve().parent / "results" / "export_cloud.json"
SUFFIXES = (".las", ".laz", ".ply")
REPEATS = 5
_C, _S = np.cos(np.radians(30)), np.sin(np.radians(30))
# A turn of 30° about z, camera y down onto project -z, 500 km out (as the tests use).
SITE = np.array(
    [
        [_C, 0.0, -_S, 512345.678],
        [_S, 0.0, _C, 5400123.456],
        [0.0, -1.0, 0.0, 301.25],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def main() -> None:
    folder = Path(tempfile.mkdtemp(prefix="fv-bench-cloud-"))
    shot = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.5), frames=30, seed=5)
    path = save_capture(shot.capture, folder / "square.npz")
    capture = load_capture(path)
    depth = filter_capture(capture)
    cloud = capture_cloud(capture, depth=depth, transform=SITE)
    steps = {
        "load_capture (not counted)": lambda: load_capture(path),
        "filter_capture": lambda: filter_capture(capture),
        "capture_cloud (from filtered depth)": lambda: capture_cloud(
            capture, depth=depth, transform=SITE
        ),
    }
    for suffix in SUFFIXES:
        target = folder / f"cloud{suffix}"
        steps[f"write_cloud {suffix}"] = lambda t=target: write_cloud(cloud, fresh(t))
        for label, filtered in (("filtering included", None), ("from filtered depth", depth)):
            steps[f"end to end {suffix}, {label}"] = lambda t=target, f=filtered: write_cloud(
                capture_cloud(capture, depth=f, transform=SITE), fresh(t)
            )
    steps.update(peers(cloud, folder))
    ms = interleaved_ms(steps, REPEATS)
    process = process_times(path, folder)
    ratios = {
        "write_cloud .las / laspy write alone": ms["write_cloud .las"]
        / ms["peer: laspy write alone (.las)"],
        "write_cloud .ply / np.savetxt xyz": ms["write_cloud .ply"] / ms["peer: np.savetxt xyz"],
        "write_cloud .ply / np.save xyz": ms["write_cloud .ply"] / ms["peer: np.save xyz"],
        "end to end .las with filtering / np.savetxt xyz": ms["end to end .las, filtering included"]
        / ms["peer: np.savetxt xyz"],
    }
    print_table(capture, cloud, ms, ratios, process)
    RESULTS.parent.mkdir(exist_ok=True)
    write_json(
        RESULTS,
        {
            "capture": {
                "frames": capture.frames,
                "width": capture.shape[1],
                "height": capture.shape[0],
                "ir_frames": int(capture.ir.shape[0]),
                "color": True,
            },
            "points": len(cloud),
            "repeats": REPEATS,
            "median_ms": ms,
            "ratios": ratios,
            "fv_export_cloud_process_s": process,
            "file_mb": {s: (folder / f"cloud{s}").stat().st_size / 1e6 for s in SUFFIXES},
        },
    )
    print(f"\nwrote {RESULTS}")


def fresh(target: Path) -> Path:
    """``target`` with any earlier file removed: every run, ours or a peer's, writes a new one."""
    target.unlink(missing_ok=True)
    return target


def interleaved_ms(steps: dict, repeats: int) -> dict[str, float]:
    """Median milliseconds of each step, run in ``repeats`` rounds of every step once, so a
    change in the machine's load falls on ours and the peers alike."""
    times: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(repeats):
        for name, step in steps.items():
            start = time.perf_counter()
            step()
            times[name].append(1000 * (time.perf_counter() - start))
    return {name: statistics.median(values) for name, values in times.items()}


def peers(cloud, folder: Path) -> dict:
    """The peers, on the same points, each writing a new file."""
    header = laspy.LasHeader(point_format=7, version="1.4")
    header.offsets = np.floor(cloud.points.min(axis=0))
    header.scales = np.full(3, 1e-4)
    las = laspy.LasData(header)
    las.x, las.y, las.z = cloud.points.T
    las.intensity = cloud.intensity
    las.red, las.green, las.blue = (cloud.color.astype(np.uint16) * 257).T
    return {
        "peer: laspy write alone (.las)": lambda: las.write(fresh(folder / "peer.las")),
        "peer: np.savetxt xyz": lambda: np.savetxt(
            fresh(folder / "peer.xyz"), cloud.points, fmt="%.4f"
        ),
        "peer: np.save xyz": lambda: np.save(fresh(folder / "peer.npy"), cloud.points),
    }


def process_times(capture: Path, folder: Path) -> dict[str, float]:
    """Seconds of one whole ``fv export-cloud`` run per format (start-up, loading, filtering)."""
    transform = folder / "T.json"
    transform.write_text(json.dumps(SITE.tolist()))
    times = {}
    for suffix in SUFFIXES:
        target = folder / f"process{suffix}"
        argv = [sys.executable, "-m", "fv_bim.cli", "export-cloud", str(capture)]
        start = time.perf_counter()
        subprocess.run(
            [*argv, "--transform", str(transform), "-o", str(target)],
            check=True,
            capture_output=True,
        )
        times[suffix] = time.perf_counter() - start
    return times


def print_table(capture, cloud, ms: dict, ratios: dict, process: dict) -> None:
    h, w = capture.shape
    print(f"capture: {capture.frames} frames {w}x{h}, {len(cloud)} points, IR and colour")
    print(f"{'step':<48} {'median ms':>10}")
    for name, value in ms.items():
        print(f"{name:<48} {value:10.1f}")
    print()
    for name, value in ratios.items():
        print(f"{name:<48} {value:10.2f}x")
    print()
    for suffix, seconds in process.items():
        print(f"{'fv export-cloud process ' + suffix + ' (s)':<48} {seconds:10.2f}")


if __name__ == "__main__":
    main()
