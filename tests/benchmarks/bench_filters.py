"""Which depth filter to adopt: accuracy on simulated captures with known truth, and speed.

For each filter variant, on the paper's square frame simulated in front of a D455 (30 frames,
848 x 480, the realistic :class:`~fv_vision.sim.StereoModel`: correlated noise with a static
part, quantisation, dropouts, flying pixels at edges):

- plane shift, mm: the mean signed depth error over the front face's interior (2 px in from
  its edges; positive = the filtered face is farther than the truth), and the offset error
  of a plane fitted to those pixels;
- noise, mm: the RMS of the depth error over the same pixels, after removing the mean;
- edge shift, px and mm: how far the face's outer left and right edges moved outwards
  (pixels of the board's rows within 10 mm of the front plane, against the truth's).

Variants: one raw frame; our temporal filter; our temporal then our spatial filter; our
temporal then librealsense's ``rs.spatial_filter`` (defaults) on a software-device frame;
librealsense's ``rs.temporal_filter`` then ``rs.spatial_filter`` over the 30 frames. Then the
median times of temporal_filter, spatial_filter and filter_capture at 848 x 480 and
1280 x 720 (30 frames; with and without the one-view check), of ``np.median`` over the same
stack (a peer to compare machines and loads by), of the noise estimate and of grow_plane
(wall and CPU time: the machine is shared; OpenCV's threads do not count in the CPU time). Prints a table and writes
``tests/benchmarks/results/filters.json``.

Run: ``python tests/benchmarks/bench_filters.py`` (about a minute on two cores).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage

from fv_vision import sim
from fv_vision.camera import D455
from fv_vision.errors import FvWarning
from fv_vision.filters import filter_capture, spatial_filter, temporal_filter
from fv_vision.noise import noise_model
from fv_vision.output import write_json
from fv_vision.plane import fit_plane, grow_plane

RESULTS = Path(__file__).resolve().parent / "results" / "filters.json"
DISTANCES = (1.0, 2.0)


def main() -> None:
    rows = []
    for distance in DISTANCES:
        shot = sim.simulate_capture(
            sim.paper_frame("square"), sim.pose_facing(distance), frames=30, seed=11
        )
        for name, depth in variants(shot.capture).items():
            rows.append({"distance_m": distance, "variant": name, **measure(shot, depth)})
    timing = timings()
    print_table(rows, timing)
    RESULTS.parent.mkdir(exist_ok=True)
    write_json(RESULTS, {"frame": "square", "sensor": "D455", "rows": rows, "timing_ms": timing})
    print(f"\nwrote {RESULTS}")


def variants(capture) -> dict[str, np.ndarray]:
    """Each filter's (H, W) float64 metres, NaN = no data."""
    cam = capture.intrinsics
    temporal = temporal_filter(capture.depth, capture.depth_scale, sensor=D455, fx=cam.fx)
    out = {
        "one raw frame": capture.depth_m(0),
        "temporal": temporal,
        "temporal + spatial (ours)": spatial_filter(temporal, cam, sensor=D455),
    }
    rs_variants = librealsense_variants(capture, temporal)
    out.update(rs_variants)
    return out


def librealsense_variants(capture, temporal: np.ndarray) -> dict[str, np.ndarray]:
    try:
        import pyrealsense2 as rs
    except ImportError:
        return {}
    mm = np.where(np.isfinite(temporal), np.rint(temporal / capture.depth_scale), 0)
    ours_then_rs = software_filter(capture, mm.astype(np.uint16)[None], [rs.spatial_filter()])
    rs_both = software_filter(capture, capture.depth, [rs.temporal_filter(), rs.spatial_filter()])
    return {
        "temporal + rs.spatial_filter": ours_then_rs,
        "rs.temporal + rs.spatial": rs_both,
    }


def software_filter(capture, frames: np.ndarray, filters: list) -> np.ndarray:
    """Push uint16 frames through a pyrealsense2 software device and ``filters``; the last out."""
    import pyrealsense2 as rs

    cam = capture.intrinsics
    device = rs.software_device()
    sensor = device.add_sensor("Depth")
    intrinsics = rs.intrinsics()
    intrinsics.width, intrinsics.height = cam.width, cam.height
    intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy = cam.fx, cam.fy, cam.ppx, cam.ppy
    intrinsics.model = rs.distortion.brown_conrady
    intrinsics.coeffs = [0.0] * 5
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = rs.stream.depth, 0, 0
    stream.width, stream.height, stream.fps, stream.bpp = cam.width, cam.height, 30, 2
    stream.fmt, stream.intrinsics = rs.format.z16, intrinsics
    profile = sensor.add_video_stream(stream)
    sensor.add_read_only_option(rs.option.depth_units, capture.depth_scale)
    queue = rs.frame_queue(len(frames) + 2, keep_frames=True)
    sensor.open(profile)
    sensor.start(queue)
    buffers, result = [], None
    for index, frame in enumerate(frames):
        pixels = np.ascontiguousarray(frame)
        buffers.append(pixels)  # librealsense reads the buffer after the call returns
        soft = rs.software_video_frame()
        soft.pixels, soft.bpp, soft.stride = pixels, 2, cam.width * 2
        soft.timestamp, soft.frame_number = index * 1000 / 30, index
        soft.domain = rs.timestamp_domain.hardware_clock
        soft.profile = profile.as_video_stream_profile()
        sensor.on_video_frame(soft)
        out = queue.wait_for_frame(2000)
        for block in filters:
            out = block.process(out)
        result = np.asanyarray(out.get_data()).astype(np.float64) * capture.depth_scale
    sensor.stop()
    sensor.close()
    result[result == 0] = np.nan
    return result


def measure(shot, depth: np.ndarray) -> dict:
    cam = shot.capture.intrinsics
    # The face's interior (2 px in from its edges) for position and noise; edges separately.
    interior = ndimage.binary_erosion(shot.front_mask, iterations=2)
    face = interior & np.isfinite(depth)
    error = depth[face] - shot.true_depth[face]
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    points = cam.deproject(u[face], v[face], depth[face])
    normal, offset, _ = fit_plane(points)
    truth_normal, truth_offset, _ = fit_plane(shot.truth_outer)
    edge_px = edge_shift(shot, depth)
    z = float(np.median(shot.true_depth[shot.front_mask]))
    return {
        "mean_error_mm": round(1000 * float(np.mean(error)), 3),
        "plane_offset_error_mm": round(1000 * (offset - truth_offset), 3),
        "plane_angle_error_deg": round(float(np.degrees(np.arccos(abs(normal @ truth_normal)))), 4),
        "noise_mm": round(1000 * float(np.std(error)), 3),
        "edge_shift_px": round(edge_px, 3),
        "edge_shift_mm": round(1000 * edge_px * z / cam.fx, 3),
        "face_fill": round(float(face.sum() / interior.sum()), 4),
    }


def edge_shift(shot, depth: np.ndarray) -> float:
    """Mean outward move, px, of the face's outer left and right edges over the side boards.

    In each row through the side boards, the outermost pixel within 3 one-frame sigma (at
    least 10 mm) of the front plane, against the outermost pixel of the true front face.
    """
    cam = shot.capture.intrinsics
    front = shot.front_mask
    rows = np.flatnonzero(front.any(axis=1))
    band = rows[len(rows) // 3 : 2 * len(rows) // 3]
    moves = []
    for row in band:
        truth = np.flatnonzero(front[row])
        z_front = float(np.median(shot.true_depth[row, truth]))
        tolerance = max(0.010, 3 * float(D455.depth_rms(z_front, cam.fx)))
        reach = 12
        near = np.abs(depth[row] - z_front) < tolerance
        left = np.flatnonzero(near[max(truth[0] - reach, 0) : truth[0] + reach])
        right = np.flatnonzero(near[truth[-1] - reach : truth[-1] + reach + 1])
        if len(left):
            moves.append(truth[0] - (max(truth[0] - reach, 0) + left[0]))
        if len(right):
            moves.append((truth[-1] - reach + right[-1]) - truth[-1])
    return float(np.mean(moves))


def timings(repeats: int = 7) -> dict:
    shot = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.0), frames=30, seed=3)
    capture, cam = shot.capture, shot.capture.intrinsics
    temporal = temporal_filter(capture.depth, capture.depth_scale, fx=cam.fx)
    depth = spatial_filter(temporal, cam)
    top_middle = shot.truth_outer[2:4].mean(axis=0) + shot.pose[:3, :3] @ [0, -0.0445, 0]
    seed = tuple(int(round(c)) for c in cam.project(top_middle))

    def median_ms(call, repeats: int = repeats) -> dict:
        # Wall time, and this thread's CPU time (less hurt by other jobs on a shared machine).
        wall, cpu = [], []
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.thread_time()
            call()
            wall.append(time.perf_counter() - start)
            cpu.append(time.thread_time() - start_cpu)
        return {
            "wall": round(1000 * statistics.median(wall), 1),
            "cpu": round(1000 * statistics.median(cpu), 1),
        }

    big = sim.simulate_capture(
        sim.paper_frame("square"),
        sim.pose_facing(1.0),
        frames=30,
        seed=3,
        intrinsics=sim.d455_intrinsics(1280, 720),
    ).capture
    big_temporal = temporal_filter(big.depth, big.depth_scale, fx=big.intrinsics.fx)
    unnamed = dataclasses.replace(capture, device=None)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        return {
            "temporal_filter_30x848x480": median_ms(
                lambda: temporal_filter(capture.depth, capture.depth_scale, fx=cam.fx)
            ),
            "temporal_filter_30x848x480_no_one_view_check": median_ms(
                lambda: temporal_filter(
                    capture.depth, capture.depth_scale, fx=cam.fx, one_view=False
                )
            ),
            "spatial_filter_848x480": median_ms(lambda: spatial_filter(temporal, cam)),
            "filter_capture_30x848x480": median_ms(lambda: filter_capture(capture)),
            "np_median_30x848x480": median_ms(lambda: np.median(capture.depth, axis=0)),
            "temporal_filter_30x1280x720": median_ms(
                lambda: temporal_filter(big.depth, big.depth_scale, fx=big.intrinsics.fx)
            ),
            "spatial_filter_1280x720": median_ms(
                lambda: spatial_filter(big_temporal, big.intrinsics)
            ),
            "filter_capture_30x1280x720": median_ms(lambda: filter_capture(big)),
            "np_median_30x1280x720": median_ms(lambda: np.median(big.depth, axis=0), 3),
            "noise_model_estimate_30x848x480": median_ms(lambda: noise_model(unnamed)),
            "grow_plane_square_1m": median_ms(lambda: grow_plane(depth, cam, seed)),
        }


def print_table(rows: list[dict], timing: dict) -> None:
    header = (
        f"{'z m':>4}  {'variant':<30}{'mean err':>9}{'plane d':>9}{'angle':>8}"
        f"{'noise':>8}{'edge px':>9}{'edge mm':>9}{'fill':>7}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['distance_m']:>4.1f}  {r['variant']:<30}{r['mean_error_mm']:>9.2f}"
            f"{r['plane_offset_error_mm']:>9.2f}{r['plane_angle_error_deg']:>8.3f}"
            f"{r['noise_mm']:>8.2f}{r['edge_shift_px']:>9.2f}{r['edge_shift_mm']:>9.2f}"
            f"{r['face_fill']:>7.3f}"
        )
    print("\n(mm; plane d = offset error of a plane fitted to the face; angle in degrees)")
    for name, ms in timing.items():
        print(f"{name:<32}{ms['wall']:>8.1f} ms wall, {ms['cpu']:>7.1f} ms CPU (medians)")


if __name__ == "__main__":
    main()
