"""Registration accuracy on simulated captures: pixels and depths weighed against Kabsch.

Run: ``python tests/benchmarks/bench_registration.py [--runs 100] [--model-runs 1000]
[--out DIR]``. Prints three tables and writes ``registration.json`` under
``tests/benchmarks/results/``.

The scene follows the issue: a simulated D455 (848 x 480, 30 frames) 1.5, 2.0 and 2.5 m from
a wall facing it, 2.0 m from a wall turned 30°, and 2.0 m from a facing wall with every
depth read 0.5 % long (a calibration's depth scale error), with four round stake
targets (3 cm radius, 5 mm proud of the wall) near the corners of the image. Each stake is surveyed with
Gaussian noise of 2 mm on each coordinate and observed at its pixel with Gaussian noise of
1 px (picked by hand) or 0.3 px (an AprilTag) on u and on v. Every run draws a new capture,
a new camera→project pose and new noise, and registers the same observations three ways:

- **Kabsch**: the pixels deprojected on the filtered depth (``fv_bim.stakes.observe``) and
  the least-squares rigid motion of the points (``fv_bim.register.register`` before this
  issue);
- **weighed**: the sightings (``fv_bim.stakes.sightings``: pixel, depth, slope and their
  standard deviations, the depth's from ``depth_noise_share``) fitted on pixels and depths
  (``register(..., intrinsics=...)``);
- **weighed, sim depth σ**: the same with the depth's standard deviation as the simulator
  gives it (its share of the one-frame noise measured beforehand on ten other captures of
  the scenario, at the stakes' true pixels), to tell the fit's covariance from the noise
  model's choice.

Per run: the turn's error (mrad), the camera position's error (mm), the error of a point
1 m in front of the wall on the optical axis where a frame would be (mm), the registration
RMS and the RMS its standard deviations predict, and whether the true frame point lies
inside the fit's 95 % ellipsoid (``Registration.point_covariance``) and the true pose inside
the 6-D one. A third table draws the noise from the model itself (no rendering; the depth
noise ``depth_noise_share(30)`` times the D455 law), 1000 runs a scenario without a scale
error: the check of the covariance's algebra. Speed: the median time of one registration (four stakes), weighed
and Kabsch on the same input, and of reading the sightings against ``observe``.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from timing import median_ms

from fv_bim.register import register
from fv_bim.stakes import Observations, StakeSighting, depth_noise_share, observe, sightings
from fv_vision.camera import D455
from fv_vision.errors import FvWarning
from fv_vision.filters import filter_capture
from fv_vision.observe import depth_at
from fv_vision.output import write_json
from fv_vision.sim import FrameShape, d455_intrinsics, pose_facing, simulate_scene

# (label, camera's distance from the wall along the optical axis m, the wall's yaw degrees,
# the depth's scale error: 1.005 reads every depth 0.5 % long, as a D4xx whose calibration
# is a little off may)
SCENARIOS = (
    ("facing, 1.5 m", 1.5, 0.0, 1.0),
    ("facing, 2.0 m", 2.0, 0.0, 1.0),
    ("facing, 2.5 m", 2.5, 0.0, 1.0),
    ("turned 30°, 2.0 m", 2.0, 30.0, 1.0),
    ("facing, 2.0 m, +0.5%", 2.0, 0.0, 1.005),
)
PIXEL_SIGMAS = {"hand-picked": 1.0, "marker": 0.3}
SURVEY_SIGMA = 0.002
FRAMES = 30
CAMERA = d455_intrinsics()
# Where the four stakes are, as shares of the image's width and height, moved by up to
# JITTER_PX each run.
CORNERS = ((0.18, 0.2), (0.82, 0.2), (0.18, 0.8), (0.82, 0.8))
JITTER_PX = 25.0
STAKE_PROUD = 0.005  # metres in front of the wall: a target on a plate
FRAME_IN_FRONT = 1.0  # metres: where the frame stands before the wall
CALIBRATION_RUNS = 10
WALL = FrameShape("wall", np.array([[-5.0, -4.0], [5.0, -4.0], [5.0, 4.0], [-5.0, 4.0]]))
# 95 % points of chi² with 3 and 6 degrees of freedom.
CHI2_95 = {3: 7.8147, 6: 12.5916}
METHODS = ("Kabsch", "weighed", "weighed, sim depth σ")


def geometry(distance: float, yaw: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wall's pose (local -> camera), the stakes' centres (4, 3) and the frame point (3,),
    camera frame, metres."""
    pose = pose_facing(distance, yaw_deg=yaw)
    normal, origin = pose[:3, 2], pose[:3, 3]  # the wall's front, towards the camera
    size = np.array([CAMERA.width, CAMERA.height])
    pixels = np.array(CORNERS) * size + rng.uniform(-JITTER_PX, JITTER_PX, (4, 2))
    rays = CAMERA.rays(pixels[:, 0], pixels[:, 1])
    on_wall = rays * ((origin @ normal) / (rays @ normal))[:, None]
    return pose, on_wall + STAKE_PROUD * normal, origin + FRAME_IN_FRONT * normal


def random_pose(rng) -> np.ndarray:
    """A camera -> project pose anywhere on a site."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    pose[:3, 3] = rng.uniform(-200.0, 200.0, 3)
    return pose


def captured(pose: np.ndarray, stakes: np.ndarray, seed: int, depth_scale: float = 1.0):
    """The filtered 30-frame depth of the wall and its stakes (times ``depth_scale``), and
    the stakes' true pixels."""
    scene = simulate_scene(
        [(WALL, pose)],
        targets=stakes,
        frames=FRAMES,
        intrinsics=CAMERA,
        wall_distance=None,
        seed=seed,
    )
    if any(scene.target_hidden):
        raise RuntimeError(f"a stake is hidden: {scene.target_hidden}")
    return depth_scale * filter_capture(scene.capture), scene.target_pixels


def depth_share(distance: float, yaw: float, depth_scale: float, seed: int) -> float:
    """The simulator's depth noise at the stakes of ``CALIBRATION_RUNS`` captures of the
    scenario, as a share of the D455's one-frame figure (RMS over the stakes)."""
    ratios = []
    for run in range(CALIBRATION_RUNS):
        rng = np.random.default_rng(seed + run)
        pose, stakes, _frame = geometry(distance, yaw, rng)
        depth, pixels = captured(pose, stakes, seed + run, depth_scale)
        for (u, v), truth in zip(pixels, stakes, strict=True):
            z = depth_at(depth, u, v, CAMERA)
            ratios.append((z - truth[2]) / float(D455.depth_rms(truth[2], CAMERA.fx)))
    return float(np.sqrt(np.mean(np.square(ratios))))


def registrations(depth, pixels, surveyed, sigma_px, share) -> dict:
    """The three registrations of one set of observed pixels (names S1..S4)."""
    observations = Observations("pixel", {f"S{i + 1}": p for i, p in enumerate(pixels)})
    points = observe(observations, depth, CAMERA)
    seen = sightings(observations, depth, CAMERA, frames=FRAMES, sigma_px=sigma_px)
    scaled = share / depth_noise_share(FRAMES)
    measured = {
        name: dataclasses.replace(s, sigma_depth=scaled * s.sigma_depth) for name, s in seen.items()
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        fits = (
            register(points, surveyed, max_rms=1.0),
            register(seen, surveyed, intrinsics=CAMERA, max_rms=1.0),
            register(measured, surveyed, intrinsics=CAMERA, max_rms=1.0),
        )
    return dict(zip(METHODS, fits, strict=True))


def judged(fit, truth: np.ndarray, frame: np.ndarray) -> dict:
    """One fit against the true pose: errors (mrad, mm) and whether the truth is inside the
    95 % ellipsoids (frame point, pose)."""
    turn = Rotation.from_matrix(fit.matrix[:3, :3].T @ truth[:3, :3]).as_rotvec()
    shift = truth[:3, 3] - fit.matrix[:3, 3]
    frame_error = truth[:3, :3] @ frame + truth[:3, 3] - fit.to_project(frame)
    pose_error = np.concatenate([turn, shift])
    return {
        "turn_mrad": 1000 * float(np.linalg.norm(turn)),
        "camera_mm": 1000 * float(np.linalg.norm(shift)),
        "frame_mm": 1000 * float(np.linalg.norm(frame_error)),
        "rms_mm": 1000 * fit.rms,
        "predicted_mm": 1000 * fit.predicted_rms,
        "frame_inside": bool(
            frame_error @ np.linalg.solve(fit.point_covariance(frame), frame_error) <= CHI2_95[3]
        ),
        "pose_inside": bool(pose_error @ np.linalg.solve(fit.covariance, pose_error) <= CHI2_95[6]),
    }


def summary(runs: list[dict]) -> dict:
    """RMS and 95th percentile of the errors, RMS of the RMSs, the coverages."""
    column = {key: np.array([r[key] for r in runs], float) for key in runs[0]}
    return {
        "runs": len(runs),
        "turn_mrad_rms": _rms(column["turn_mrad"]),
        "camera_mm_rms": _rms(column["camera_mm"]),
        "frame_mm_rms": _rms(column["frame_mm"]),
        "frame_mm_p95": float(np.percentile(column["frame_mm"], 95)),
        "registration_rms_mm": _rms(column["rms_mm"]),
        "predicted_rms_mm": _rms(column["predicted_mm"]),
        "frame_coverage": float(column["frame_inside"].mean()),
        "pose_coverage": float(column["pose_inside"].mean()),
    }


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def simulated(runs: int) -> list[dict]:
    rows = []
    for index, (label, distance, yaw, depth_scale) in enumerate(SCENARIOS):
        share = depth_share(distance, yaw, depth_scale, seed=10_000 * (index + 1) + 5000)
        results = {(s, m): [] for s in PIXEL_SIGMAS for m in METHODS}
        for run in range(runs):
            seed = 10_000 * (index + 1) + run
            rng = np.random.default_rng(seed)
            pose, stakes, frame = geometry(distance, yaw, rng)
            truth = random_pose(rng)
            surveyed = {
                f"S{i + 1}": truth[:3, :3] @ p + truth[:3, 3] + rng.normal(0, SURVEY_SIGMA, 3)
                for i, p in enumerate(stakes)
            }
            depth, pixels = captured(pose, stakes, seed, depth_scale)
            for kind, sigma_px in PIXEL_SIGMAS.items():
                picked = pixels + rng.normal(0.0, sigma_px, pixels.shape)
                fits = registrations(depth, picked, surveyed, sigma_px, share)
                for method, fit in fits.items():
                    results[(kind, method)].append(judged(fit, truth, frame))
            print(f"\r{label}: {run + 1}/{runs}", end="", flush=True)
        print()
        for (kind, method), values in results.items():
            rows.append(
                {
                    "scenario": label,
                    "pixels": kind,
                    "sigma_px": PIXEL_SIGMAS[kind],
                    "method": method,
                    "sim_depth_share": share,
                    **summary(values),
                }
            )
    return rows


def model_noise(runs: int) -> list[dict]:
    """The weighed fit on noise drawn from its own model (no rendering)."""
    rows = []
    share = depth_noise_share(FRAMES)
    unbiased = [scenario for scenario in SCENARIOS if scenario[3] == 1.0]
    for index, (label, distance, yaw, _scale) in enumerate(unbiased):
        for kind, sigma_px in PIXEL_SIGMAS.items():
            results = []
            for run in range(runs):
                rng = np.random.default_rng(1_000_000 * (index + 1) + run)
                pose, stakes, frame = geometry(distance, yaw, rng)
                truth = random_pose(rng)
                seen, surveyed = {}, {}
                normal, origin = pose[:3, 2], pose[:3, 3] + STAKE_PROUD * pose[:3, 2]
                for i, point in enumerate(stakes):
                    pixel = CAMERA.project(point) + rng.normal(0.0, sigma_px, 2)
                    ray = CAMERA.rays(*pixel)
                    z = float(((origin @ normal) / (ray @ normal)) * ray[2])  # the plate
                    sigma_depth = share * float(D455.depth_rms(z, CAMERA.fx))
                    z += rng.normal(0.0, sigma_depth)
                    seen[f"S{i + 1}"] = StakeSighting(
                        pixel,
                        CAMERA.deproject(*pixel, z),
                        sigma_px,
                        sigma_depth,
                        _plane_slope(pixel, origin, normal),
                    )
                    surveyed[f"S{i + 1}"] = (
                        truth[:3, :3] @ point + truth[:3, 3] + rng.normal(0, SURVEY_SIGMA, 3)
                    )
                fit = register(seen, surveyed, intrinsics=CAMERA, max_rms=1.0)
                results.append(judged(fit, truth, frame))
            rows.append(
                {"scenario": label, "pixels": kind, "sigma_px": sigma_px, **summary(results)}
            )
    return rows


def _plane_slope(pixel: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(2,) dz/du, dz/dv of the plane through ``origin`` with ``normal`` at ``pixel``."""

    def depth(u, v):
        ray = CAMERA.rays(u, v)
        return float(((origin @ normal) / (ray @ normal)) * ray[2])

    u, v = pixel
    return np.array(
        [(depth(u + 0.5, v) - depth(u - 0.5, v)), (depth(u, v + 0.5) - depth(u, v - 0.5))]
    )


def speed(repeats: int) -> dict:
    rng = np.random.default_rng(7)
    pose, stakes, _frame = geometry(2.0, 0.0, rng)
    truth = random_pose(rng)
    surveyed = {f"S{i + 1}": truth[:3, :3] @ p + truth[:3, 3] for i, p in enumerate(stakes)}
    depth, pixels = captured(pose, stakes, 7)
    observations = Observations("pixel", {f"S{i + 1}": p for i, p in enumerate(pixels)})
    points = observe(observations, depth, CAMERA)
    seen = sightings(observations, depth, CAMERA, frames=FRAMES)
    times = {
        "register_weighed_ms": median_ms(
            lambda: register(seen, surveyed, intrinsics=CAMERA), repeats
        ),
        "register_kabsch_ms": median_ms(lambda: register(points, surveyed), repeats),
        "sightings_ms": median_ms(
            lambda: sightings(observations, depth, CAMERA, frames=FRAMES), repeats
        ),
        "observe_ms": median_ms(lambda: observe(observations, depth, CAMERA), repeats),
    }
    return times | {
        "register_ratio": times["register_weighed_ms"] / times["register_kabsch_ms"],
        "sightings_ratio": times["sightings_ms"] / times["observe_ms"],
    }


def print_simulated(rows: list[dict]) -> None:
    print(
        f"\n{'scenario':<21} {'pixels':<11} {'method':<21} {'turn':>6} {'camera':>7} "
        f"{'frame':>6} {'p95':>6} {'RMS':>6} {'pred.':>6} {'frame':>6} {'pose':>5} {'sim':>5}"
    )
    print(
        f"{'':<21} {'':<11} {'':<21} {'mrad':>6} {'mm':>7} {'mm':>6} {'mm':>6} {'mm':>6} "
        f"{'mm':>6} {'in95':>6} {'in95':>5} {'share':>5}"
    )
    for r in rows:
        print(
            f"{r['scenario']:<21} {r['pixels']:<11} {r['method']:<21} {r['turn_mrad_rms']:6.2f} "
            f"{r['camera_mm_rms']:7.1f} {r['frame_mm_rms']:6.1f} {r['frame_mm_p95']:6.1f} "
            f"{r['registration_rms_mm']:6.1f} {r['predicted_rms_mm']:6.1f} "
            f"{100 * r['frame_coverage']:5.0f}% {100 * r['pose_coverage']:4.0f}% "
            f"{r['sim_depth_share']:5.2f}"
        )


def print_model(rows: list[dict]) -> None:
    print(
        f"\nnoise drawn from the model: {'scenario':<21} {'pixels':<11} {'frame mm':>8} "
        f"{'RMS mm':>7} {'pred. mm':>8} {'frame in95':>10} {'pose in95':>9}"
    )
    for r in rows:
        print(
            f"{'':<28}{r['scenario']:<21} {r['pixels']:<11} {r['frame_mm_rms']:8.1f} "
            f"{r['registration_rms_mm']:7.1f} {r['predicted_rms_mm']:8.1f} "
            f"{100 * r['frame_coverage']:9.1f}% {100 * r['pose_coverage']:8.1f}%"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100, help="simulated captures a scenario")
    parser.add_argument("--model-runs", type=int, default=1000, help="model-noise runs")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = {"machine": platform.machine(), "python": platform.python_version(), "cores": 2}
    start = time.perf_counter()
    simulated_rows = simulated(args.runs)
    print_simulated(simulated_rows)
    model_rows = model_noise(args.model_runs)
    print_model(model_rows)
    times = speed(args.repeats)
    print(
        f"\nregister, 4 stakes: weighed {times['register_weighed_ms']:.1f} ms, Kabsch "
        f"{times['register_kabsch_ms']:.1f} ms ({times['register_ratio']:.1f}x); sightings "
        f"{times['sightings_ms']:.1f} ms, observe {times['observe_ms']:.1f} ms "
        f"({times['sightings_ratio']:.1f}x)"
    )
    write_json(
        out / "registration.json",
        {
            "machine": machine,
            "seconds": time.perf_counter() - start,
            "depth_noise_share_30_frames": depth_noise_share(FRAMES),
            "simulated": simulated_rows,
            "model_noise": model_rows,
            "speed": times,
        },
    )


if __name__ == "__main__":
    main()
