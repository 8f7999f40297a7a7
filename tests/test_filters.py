"""Temporal and spatial filtering: less noise, and the planes and edges stay where they are."""

from __future__ import annotations

import dataclasses
import json
import warnings

import cv2
import numpy as np
import pytest
from conftest import shared_data

from fv_vision import sim
from fv_vision.camera import D435, D455, Intrinsics
from fv_vision.capture import Capture
from fv_vision.errors import CaptureError, FvError, FvWarning
from fv_vision.filters import default_fx, filter_capture, spatial_filter, temporal_filter
from fv_vision.plane import fit_plane

CAM = Intrinsics(width=200, height=150, fx=214.0, fy=214.0, ppx=99.2, ppy=75.6)


def pixel_rays(cam: Intrinsics) -> np.ndarray:
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    return cam.rays(u, v)


def plane_depth(normal, d: float, cam: Intrinsics = CAM) -> np.ndarray:
    return d / -(pixel_rays(cam) @ np.asarray(normal, float))


def noisy_frames(depth: np.ndarray, frames: int, seed: int = 0, fx: float = CAM.fx) -> np.ndarray:
    """(N, H, W) uint16 mm: ``depth`` with the D455's one-frame noise, rounded to 1 mm."""
    rng = np.random.default_rng(seed)
    sigma = D455.depth_rms(depth, fx)
    noisy = depth + rng.normal(0.0, 1.0, (frames, *depth.shape)) * sigma
    return np.rint(noisy * 1000).astype(np.uint16)


def signed_offset(depth: np.ndarray, normal, d: float, mask=None) -> float:
    """Mean signed distance, metres, of the image's points from the plane (towards camera +)."""
    points = pixel_rays(CAM) * depth[..., None]
    keep = np.isfinite(depth) if mask is None else mask & np.isfinite(depth)
    return float(-np.mean(points[keep] @ np.asarray(normal, float) + d))


TILTED = np.array([0.3, -0.15, -1.0]) / np.linalg.norm([0.3, -0.15, -1.0])


# --- temporal -------------------------------------------------------------------------------


def test_temporal_filter_averages_noise_without_bias():
    truth = plane_depth(TILTED, 1.0)
    frames = noisy_frames(truth, 30)
    depth = temporal_filter(frames, 0.001, fx=CAM.fx)
    assert depth.shape == truth.shape and depth.dtype == np.float64
    error = depth - truth
    assert abs(np.mean(error)) < 0.1e-3
    one_frame = np.std(frames[0] * 0.001 - truth)
    assert np.std(error) < 0.3 * one_frame  # 30 frames: about 1/sqrt(30) of one frame


def test_temporal_filter_drops_flying_samples():
    truth = np.full((20, 30), 1.0)
    frames = noisy_frames(truth, 30)
    frames[::5, 5:10, 5:10] = 2500  # every fifth frame jumps to the background
    frames[1::7, 12:15, :] = 600  # and some to in between
    depth = temporal_filter(frames, 0.001, fx=CAM.fx, one_view=False)
    # One frame's sigma is 3.9 mm here; a mean of the 24+ samples left is within 1 mm.
    assert np.isfinite(depth).all()
    assert np.abs(depth - truth).max() < 4e-3 and np.abs(np.mean(depth - truth)) < 0.3e-3


def test_temporal_filter_needs_data_in_enough_frames():
    frames = noisy_frames(np.full((10, 10), 1.5), 10)
    frames[:8, 0, 0] = 0  # data in 2 of 10 frames
    frames[:6, 0, 1] = 0  # data in 4 of 10 frames
    frames[:, 0, 2] = 0  # never
    depth = temporal_filter(frames, 0.001, persistence=0.3, fx=CAM.fx)
    assert np.isnan(depth[0, 0]) and np.isfinite(depth[0, 1]) and np.isnan(depth[0, 2])
    assert abs(depth[0, 1] - 1.5) < 10e-3
    assert np.isfinite(depth[1:]).all()
    everything = temporal_filter(frames, 0.001, persistence=0.1, fx=CAM.fx)
    assert np.isfinite(everything[0, 0]) and np.isnan(everything[0, 2])


def test_temporal_filter_of_one_frame_is_that_frame():
    frames = noisy_frames(plane_depth(TILTED, 2.0), 1)
    frames[0, 3, 4] = 0
    depth = temporal_filter(frames, 0.001)
    expected = frames[0] * 0.001
    assert np.isnan(depth[3, 4])
    keep = frames[0] > 0
    assert np.allclose(depth[keep], expected[keep], atol=1e-12)


def test_temporal_filter_does_not_modify_its_input():
    frames = noisy_frames(plane_depth(TILTED, 1.0), 5)
    frames[0, :3] = 0
    before = frames.copy()
    temporal_filter(frames, 0.001)
    assert np.array_equal(frames, before)


@pytest.mark.parametrize(
    ("depth", "scale", "options", "error", "match"),
    [
        (np.zeros((2, 3, 4), np.float32), 0.001, {}, CaptureError, "uint16"),
        (np.zeros((3, 4), np.uint16), 0.001, {}, CaptureError, r"\(N, H, W\)"),
        (np.zeros((0, 3, 4), np.uint16), 0.001, {}, CaptureError, "no frames"),
        (np.zeros((2, 3, 4), np.uint16), 0.0, {}, FvError, "depth_scale"),
        (np.zeros((2, 3, 4), np.uint16), 0.001, {"persistence": 0.0}, FvError, "persistence"),
        (np.zeros((2, 3, 4), np.uint16), 0.001, {"fx": -1.0}, FvError, "fx"),
    ],
)
def test_temporal_filter_rejects_bad_input_naming_it(depth, scale, options, error, match):
    with pytest.raises(error, match=match):
        temporal_filter(depth, scale, **options)


def test_default_focal_length_is_a_d4xx_depth_stream():
    assert default_fx(848) == pytest.approx(446.8, abs=0.1)
    assert default_fx(640) == pytest.approx(337.2, abs=0.1)


# --- spatial --------------------------------------------------------------------------------


def test_spatial_filter_does_not_shift_a_plane():
    """Bias under 0.5 mm at 1 m, including the pixels next to holes and at the border."""
    truth = plane_depth(TILTED, 1.0)
    frames = noisy_frames(truth, 30, seed=5)
    depth = temporal_filter(frames, 0.001, fx=CAM.fx)
    depth[40:60, 50:53] = np.nan  # a slot of no data
    smooth = spatial_filter(depth, CAM)
    assert np.array_equal(np.isnan(smooth), np.isnan(depth))
    assert abs(signed_offset(smooth, TILTED, 1.0)) < 0.5e-4
    rim = np.zeros(truth.shape, bool)
    rim[38:62, 48:55] = True
    assert abs(signed_offset(smooth, TILTED, 1.0, rim)) < 0.5e-3
    assert np.nanstd(smooth - truth) < 0.5 * np.nanstd(depth - truth)
    normal, _, _ = fit_plane((pixel_rays(CAM) * smooth[..., None])[np.isfinite(smooth)])
    assert np.degrees(np.arccos(abs(normal @ TILTED))) < 0.05


def test_spatial_filter_keeps_a_plane_exact():
    truth = plane_depth(TILTED, 1.3)
    truth[:, 120:] = np.nan
    truth[60, 60] = np.nan
    # Exact up to its float32 arithmetic: 0.1 um at 1.3 m.
    assert np.allclose(spatial_filter(truth, CAM), truth, rtol=0, atol=1e-6, equal_nan=True)


def test_spatial_filter_does_not_move_a_step_edge():
    """A board 0.1 m in front of a wall at 1 m: nothing crosses the step either way."""
    truth = np.full(CAM.shape, 1.1)
    truth[:, :100] = 1.0
    frames = noisy_frames(truth, 30, seed=7)
    depth = temporal_filter(frames, 0.001, fx=CAM.fx)
    smooth = spatial_filter(depth, CAM)
    near = smooth[:, 95:100]
    far = smooth[:, 100:105]
    assert np.abs(near - 1.0).max() < 2e-3 and np.abs(far - 1.1).max() < 3e-3
    assert abs(np.mean(near) - 1.0) < 0.3e-3 and abs(np.mean(far) - 1.1) < 0.3e-3


def test_spatial_filter_does_not_modify_its_input():
    depth = plane_depth(TILTED, 1.0)
    depth[5:9, 5:9] = np.nan
    before = depth.copy()
    depth.setflags(write=False)
    spatial_filter(depth, CAM)
    assert np.array_equal(depth, before, equal_nan=True)


def test_spatial_filter_rejects_bad_images_naming_them():
    depth = plane_depth(TILTED, 1.0)
    with pytest.raises(FvError, match="200x150"):
        spatial_filter(depth[:, :100], CAM)
    with pytest.raises(FvError, match="metres > 0"):
        spatial_filter(np.where(depth > 0, 0.0, depth), CAM)
    with pytest.raises(FvError, match="float"):
        spatial_filter(depth.astype(np.uint16), CAM)
    with pytest.raises(FvError, match="radius"):
        spatial_filter(depth, CAM, radius=-1)


# --- the whole chain on a simulated capture --------------------------------------------------


def test_filter_capture_keeps_a_simulated_frame_in_place():
    shot = sim.simulate_capture(
        sim.paper_frame("square"),
        sim.pose_facing(1.0),
        frames=10,
        intrinsics=sim.d455_intrinsics(424, 240),
    )
    depth = filter_capture(shot.capture)
    one = filter_capture(shot.capture, spatial=False)
    face = shot.front_mask & np.isfinite(depth)
    error = depth[face] - shot.true_depth[face]
    assert abs(np.median(error)) < 0.5e-3
    assert np.std(error) < np.std(one[face] - shot.true_depth[face])
    assert face.sum() > 0.97 * shot.front_mask.sum()


def test_temporal_window_follows_the_sensor_noise():
    # A D435's noise at 2 m is about twice a D455's (3 sigma: 90 mm against 47 mm here), so
    # only its window keeps samples 60 mm from the median.
    truth = np.full((12, 16), 2.0)
    frames = noisy_frames(truth, 30, fx=CAM.fx)
    frames[::3] = np.uint16(2000 + 60)  # a third of the frames 60 mm away
    d455 = temporal_filter(frames, 0.001, sensor=D455, fx=CAM.fx, one_view=False)
    d435 = temporal_filter(frames, 0.001, sensor=D435, fx=CAM.fx, one_view=False)
    assert np.nanmean(d435) > np.nanmean(d455) + 5e-3


# --- one view --------------------------------------------------------------------------------

SMALL = sim.d455_intrinsics(424, 240)


def simulated(distance: float = 1.5, x: float = 0.0, frames: int = 30, seed: int = 0):
    pose = sim.pose_facing(distance)
    pose[0, 3] += x
    return sim.simulate_capture(
        sim.paper_frame("square"), pose, frames=frames, intrinsics=SMALL, seed=seed
    ).capture


def with_frames(capture, depth: np.ndarray):
    return dataclasses.replace(capture, depth=depth, source="scan.npz")


def test_a_stationary_capture_passes_silently():
    capture = simulated()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        filter_capture(capture)


def test_the_two_frames_of_the_real_d435_recording_pass(d435_bag):
    from fv_vision.capture import load_capture

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        filter_capture(load_capture(d435_bag))


def test_frames_of_a_moved_camera_are_left_out_with_a_warning():
    still, moved = simulated(1.0), simulated(1.0, x=0.2, seed=1)
    depth = still.depth.copy()
    depth[5:10] = moved.depth[5:10]
    with pytest.warns(
        FvWarning, match=r"scan.npz: frames 5-9 disagree with the others .* left out"
    ):
        mixed = filter_capture(with_frames(still, depth))
    clean = filter_capture(still)
    both = np.isfinite(mixed) & np.isfinite(clean)
    assert np.mean(np.abs(mixed[both] - clean[both]) > 5e-3) < 0.01


def test_a_capture_that_is_half_another_view_is_refused():
    still, moved = simulated(1.0), simulated(1.0, x=0.2, seed=1)
    depth = still.depth.copy()
    depth[15:] = moved.depth[15:]
    with pytest.raises(
        CaptureError,
        match=r"^scan.npz: frames .* disagree with .* of the image "
        r"\(beyond 3 sigma of the noise\); expected one stationary view.$",
    ):
        filter_capture(with_frames(still, depth))


def test_someone_walking_through_a_few_frames_is_left_out():
    still = simulated()
    depth = still.depth.copy()
    for index, frame in enumerate(range(12, 15)):
        left = 80 + 60 * index  # a person 0.8 m from the camera, walking right
        depth[frame, 20:240, left : left + 110] = 800
    with pytest.warns(FvWarning, match=r"frames 12-14 disagree"):
        result = filter_capture(with_frames(still, depth))
    assert np.nanmin(result) > 1.0


def test_frames_from_different_viewpoints_are_refused():
    frames, cam = [], None
    for folder in ("f1", "f4", "f7", "f9"):
        base = shared_data(f"depth/realsense_d4xx_box_floor/{folder}")
        meta = json.loads((base / "intrinsics.json").read_text())
        frames.append(cv2.imread(str(base / "000000.png"), cv2.IMREAD_UNCHANGED))
        cam = cam or Intrinsics(
            meta["width"], meta["height"], meta["fx"], meta["fy"], meta["ppx"], meta["ppy"]
        )
    capture = Capture(np.stack(frames), meta["depth_scale"], cam, source="box-floor")
    with pytest.raises(CaptureError, match=r"^box-floor: frames [\d, -]+ disagree with frames? \d"):
        filter_capture(capture)


def test_the_one_view_check_can_be_switched_off():
    still, moved = simulated(1.0), simulated(1.0, x=0.2, seed=1)
    depth = still.depth.copy()
    depth[15:] = moved.depth[15:]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        filter_capture(with_frames(still, depth), one_view=False)


def test_the_median_network_matches_a_sort():
    rng = np.random.default_rng(2)
    for frames in (1, 2, 3, 7, 30, 33):
        stack = rng.integers(0, 4, (frames, 5, 300)).astype(np.uint16) * rng.integers(
            900, 1100, (frames, 5, 300)
        ).astype(np.uint16)
        got = temporal_filter(stack, 0.001, fx=CAM.fx, one_view=False, persistence=0.01)
        valid = np.where(stack == 0, np.nan, stack.astype(float))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # pixels with no data at all
            centre = np.nanquantile(valid, 0.5, axis=0, method="lower")
        has = np.isfinite(centre)
        assert np.array_equal(np.isfinite(got), has)
        window = np.maximum(3 * D455.depth_rms(centre * 0.001, CAM.fx) / 0.001, 1.0)
        inside = np.abs(valid - centre) <= np.floor(window)
        expected = np.nansum(np.where(inside, valid, 0), axis=0) / np.maximum(inside.sum(0), 1)
        assert np.allclose(got[has], expected[has] * 0.001, rtol=0, atol=1e-9)
