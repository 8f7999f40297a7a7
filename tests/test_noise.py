"""The noise model of a capture: a named camera's, ``--sensor``'s, or one measured from the data."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from conftest import shared_data

from fv_vision import sim
from fv_vision.camera import D435, D455, KINECT_V1, KNOWN_SENSORS, Intrinsics, StereoSensor
from fv_vision.capture import Capture, load_capture
from fv_vision.errors import CaptureError
from fv_vision.noise import estimate_noise, noise_model

SMALL = sim.d455_intrinsics(424, 240)
NARROW = StereoSensor("40 mm baseline", baseline=0.040)


def unnamed(shot) -> Capture:
    return dataclasses.replace(shot.capture, device=None)


@pytest.mark.parametrize("sensor", [sim.D455, NARROW], ids=["D455", "40mm"])
@pytest.mark.parametrize("distance", [1.0, 2.0, 3.0])
def test_the_estimate_recovers_the_simulated_noise(sensor, distance):
    shot = sim.simulate_capture(
        sim.paper_frame("square"),
        sim.pose_facing(distance),
        frames=15,
        intrinsics=SMALL,
        sensor=sensor,
        wall_distance=distance + 0.5,
        seed=3,
    )
    model, reason = noise_model(unnamed(shot))
    truth = sensor.depth_rms(distance, SMALL.fx)
    assert abs(model.depth_rms(distance, SMALL.fx) / truth - 1) < 0.25
    assert reason.startswith("no device named; noise estimated from 15 frames: ")
    assert reason.endswith("z² law")


def test_one_frame_is_measured_from_local_planes():
    shot = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.5), frames=1, intrinsics=SMALL, seed=4
    )
    estimate = estimate_noise(unnamed(shot))
    assert estimate.method == "local planes"
    # The simulator's noise is correlated over neighbouring pixels, which a 7 x 7 plane
    # partly follows: one frame reads about 20 % low.
    truth = sim.D455.depth_rms(1.5, SMALL.fx)
    assert abs(estimate.law.depth_rms(1.5, SMALL.fx) / truth - 1) < 0.25


def test_a_named_camera_uses_its_model_without_estimating(d435_bag):
    capture = load_capture(d435_bag)
    model, reason = noise_model(capture)
    assert model is D435
    assert reason == "device 'Intel RealSense D435' → D435 model"


def test_the_d435_recording_without_its_name_gets_a_plausible_figure(d435_bag):
    capture = dataclasses.replace(load_capture(d435_bag), device=None)
    model, reason = noise_model(capture)
    at_1m = model.depth_rms(1.0, capture.intrinsics.fx)
    assert 0.5e-3 < at_1m < 5e-3, reason
    # Two frames are too few for a temporal spread; one frame's local planes read 1.4 mm at
    # 1 m, under the D455's at this focal length, a lower bound: the D455 model stands.
    assert "one frame's local plane fits read" in reason and model is D455


def test_sensor_overrides_and_unknown_names_list_the_known_ones():
    shot = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(1.0), frames=2, intrinsics=SMALL
    )
    model, reason = noise_model(shot.capture, sensor="kinect v1")
    assert model is KINECT_V1 and reason == "--sensor kinect v1"
    with pytest.raises(CaptureError, match="unknown sensor 'D999'; expected one of D405, "):
        noise_model(shot.capture, sensor="D999")
    assert set(KNOWN_SENSORS) >= {"D405", "D415", "D435", "D435i", "D455", "L515"}


def test_known_models_give_their_sources_figures():
    fx = 580.0
    assert abs(KINECT_V1.depth_rms(5.0, fx) - 0.04) < 0.002  # Khoshelham & Elberink: 4 cm at 5 m
    assert KNOWN_SENSORS["Azure Kinect"].depth_rms(3.0, fx) == pytest.approx(0.017)
    assert KNOWN_SENSORS["L515"].depth_rms(1.0, fx) == pytest.approx(0.0025)


def realsense_frame(folder: str) -> Capture:
    base = shared_data(f"depth/realsense_d4xx_box_floor/{folder}")
    meta = json.loads((base / "intrinsics.json").read_text())
    image = cv2.imread(str(base / "000000.png"), cv2.IMREAD_UNCHANGED)
    cam = Intrinsics(
        width=meta["width"],
        height=meta["height"],
        fx=meta["fx"],
        fy=meta["fy"],
        ppx=meta["ppx"],
        ppy=meta["ppy"],
    )
    return Capture(image[None], meta["depth_scale"], cam, source=folder)


def test_a_real_realsense_frame_gets_a_plausible_figure():
    capture = realsense_frame("f1")
    model, reason = noise_model(capture)
    # A D4xx at 640 x 480: D415/D435 data sheets give 2-3 mm at 1 m for one frame; the local
    # planes read low on correlated noise, so anything from 0.5 to 5 mm is plausible.
    assert 0.5e-3 < model.depth_rms(1.0, capture.intrinsics.fx) < 5e-3, reason
    assert 0.5e-3 < estimate_noise(capture).law.depth_rms(1.0, capture.intrinsics.fx) < 5e-3
    assert reason.startswith("no device named; one frame's local plane fits read ")


def test_one_frame_of_a_noisier_camera_than_the_fallback_gets_its_own_law():
    # The Kinect v1 case: one frame, no device name, more noise than a D455.
    shot = sim.simulate_capture(
        sim.paper_frame("square"), sim.pose_facing(2.0), frames=1, intrinsics=SMALL,
        sensor=NARROW, wall_distance=2.5, seed=4,
    )  # fmt: skip
    model, reason = noise_model(unnamed(shot))
    assert model is not D455 and reason.startswith(
        "no device named; noise estimated from one frame"
    )
    assert model.depth_rms(2.0, SMALL.fx) > D455.depth_rms(2.0, SMALL.fx)


def test_a_synthetic_render_gets_next_to_no_noise():
    folder = shared_data("depth/icl_nuim_living_room_synthetic")
    k = np.loadtxt(folder / "ICL_living_room.K")
    image = cv2.imread(str(folder / "0.png"), cv2.IMREAD_UNCHANGED)
    height, width = image.shape
    # ICL-NUIM writes fy negative (its y axis points up); the focal length is |fy|.
    cam = Intrinsics(width, height, k[0, 0], abs(k[1, 1]), k[0, 2], k[1, 2])
    capture = Capture(image[None].astype(np.uint16), 1 / 5000, cam, source="icl")
    # A render: its depth only steps; the local planes read next to nothing, and the model
    # falls back to the D455's rather than trusting a one-frame lower bound.
    assert estimate_noise(capture).law.depth_rms(2.0, cam.fx) < 1e-3
    model, reason = noise_model(capture)
    assert model is D455 and "no more than a D455" in reason
