"""Capture input and recording: .npz, .bag/.db3 and PNG folders, and ``fv capture``."""

from __future__ import annotations

import gc
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import shared_data
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fv_bim.cli import main
from fv_vision.camera import Intrinsics
from fv_vision.capture import Capture, load_capture, record_capture, save_capture
from fv_vision.errors import CaptureError, OutputError

try:
    import pyrealsense2 as rs
except ImportError:
    rs = None

# Only recordings and cameras need pyrealsense2; the .npz and PNG tests run without it.
needs_realsense = pytest.mark.skipif(
    rs is None, reason="pyrealsense2 is not installed (pip install 'framevision[realsense]')"
)

# float32-exact values, so a .db3 (which stores float32) gives them back unchanged.
CAM = Intrinsics(
    width=32, height=24, fx=30.5, fy=30.25, ppx=15.5, ppy=11.75,
    model="inverse_brown_conrady", coeffs=(0.125, -0.0625, 0.001, 0.002, 0.0),
)  # fmt: skip


def _capture(
    frames: int = 10, *, color: bool = True, device: str | None = "Intel RealSense D455"
) -> Capture:
    rng = np.random.default_rng(7)
    return Capture(
        depth=rng.integers(0, 6000, (frames, 24, 32), dtype=np.uint16),
        depth_scale=0.0001,
        intrinsics=CAM,
        color=rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) if color else None,
        timestamps=1000.0 + np.arange(frames) * 1000.0 / 30,
        device=device,
        source="test",
    )


def _npz(path, **arrays):
    base = {
        "depth": np.full((2, 24, 32), 1000, np.uint16),
        "depth_scale": np.float64(0.001),
        "fx": np.float64(30.0),
        "fy": np.float64(30.0),
        "ppx": np.float64(16.0),
        "ppy": np.float64(12.0),
    }
    base.update(arrays)
    np.savez_compressed(path, **{k: v for k, v in base.items() if v is not None})
    return path


def _png_folder(folder, sizes=((24, 32),) * 3, meta=None):
    folder.mkdir()
    for index, (height, width) in enumerate(sizes):
        frame = np.full((height, width), 1000 + index, np.uint16)
        cv2.imwrite(str(folder / f"depth_{index * 5}.png"), frame)
    meta = (
        {"fx": 30.0, "fy": 30.0, "ppx": 16.0, "ppy": 12.0, "depth_scale": 0.001}
        if meta is None
        else meta
    )
    (folder / "intrinsics.json").write_text(json.dumps(meta))
    return folder


def _bad(path, match: str):
    """Loading ``path`` fails with one sentence that names it and contains ``match``."""
    with pytest.raises(CaptureError) as caught:
        load_capture(path)
    message = str(caught.value)
    assert str(path) in message and match in message
    assert "\n" not in message and message.endswith(".")
    return message


@pytest.fixture(scope="module")
def recorded_db3(tmp_path_factory):
    original = _capture()
    path = save_capture(original, tmp_path_factory.mktemp("db3") / "scan.db3")
    return original, path


# --- .npz ------------------------------------------------------------------------------------


def test_npz_round_trip_is_bit_exact(tmp_path):
    original = _capture()
    path = save_capture(original, tmp_path / "scan.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["scan.npz"]
    loaded = load_capture(path)
    assert loaded.depth.dtype == np.uint16 and np.array_equal(loaded.depth, original.depth)
    assert loaded.intrinsics == CAM
    assert loaded.depth_scale == 0.0001
    assert np.array_equal(loaded.color, original.color)
    assert np.array_equal(loaded.timestamps, original.timestamps)
    assert loaded.device == "Intel RealSense D455"
    assert loaded.source == str(path)


@settings(max_examples=25, deadline=None)
@given(
    depth=hnp.arrays(np.uint16, st.tuples(st.integers(1, 3), st.integers(1, 5), st.integers(1, 5))),
    scale=st.floats(1e-5, 1.0),
    focal=st.floats(0.5, 2000.0),
)
def test_npz_round_trip_keeps_every_value(tmp_path_factory, depth, scale, focal):
    depth = depth.copy()
    depth.flat[0] = 1  # at least one measured value
    cam = Intrinsics(width=depth.shape[2], height=depth.shape[1], fx=focal, fy=focal / 3,
                     ppx=depth.shape[2] / 2, ppy=0.0)  # fmt: skip
    path = save_capture(Capture(depth, scale, cam), tmp_path_factory.mktemp("h") / "c.npz")
    loaded = load_capture(path)
    assert np.array_equal(loaded.depth, depth) and loaded.depth_scale == scale
    assert loaded.intrinsics == cam and loaded.color is None and loaded.timestamps is None


def test_npz_single_frame_and_max_frames(tmp_path):
    one = load_capture(_npz(tmp_path / "one.npz", depth=np.full((24, 32), 5, np.uint16)))
    assert one.depth.shape == (1, 24, 32) and one.intrinsics.model == "none"
    save_capture(_capture(), tmp_path / "ten.npz")
    three = load_capture(tmp_path / "ten.npz", max_frames=3)
    assert three.frames == 3 and three.timestamps.shape == (3,)


# --- .db3 / .bag ---------------------------------------------------------------------------------


@needs_realsense
def test_db3_round_trip_through_software_device(recorded_db3):
    original, path = recorded_db3
    assert [p.name for p in path.parent.iterdir()] == ["scan.db3"]
    loaded = load_capture(path)
    assert loaded.frames == original.frames
    assert np.array_equal(loaded.depth, original.depth)
    assert loaded.intrinsics == CAM
    assert loaded.depth_scale == 0.0001
    assert loaded.device == "Intel RealSense D455"
    assert np.array_equal(loaded.color, original.color)
    np.testing.assert_allclose(loaded.timestamps, original.timestamps)


@needs_realsense
def test_db3_max_frames(recorded_db3):
    original, path = recorded_db3
    loaded = load_capture(path, max_frames=4)
    assert np.array_equal(loaded.depth, original.depth[:4])


@needs_realsense
def test_real_d435_recording(d435_bag):
    capture = load_capture(d435_bag)
    # The bag holds depth frames 169 and 170; a pipeline playback returns only the second.
    assert capture.frames == 2
    assert capture.shape == (480, 640)
    assert capture.depth_scale == 0.001
    cam = capture.intrinsics
    assert cam.fx == pytest.approx(390.431, abs=1e-3) and cam.fy == pytest.approx(390.431, abs=1e-3)
    assert cam.ppx == pytest.approx(331.388, abs=1e-3) and cam.ppy == pytest.approx(
        242.187, abs=1e-3
    )
    assert "D435" in capture.device
    assert (capture.depth > 0).mean() > 0.9
    # Colour is reprojected into the depth image: black where no depth, mostly filled in the
    # colour camera's narrower view.
    assert capture.color.shape == (480, 640, 3)
    lit = capture.color.any(axis=2)
    assert 0.3 < lit.mean() and np.all(capture.depth.any(axis=0)[lit])


@needs_realsense
def test_recording_without_depth_stream(tmp_path):
    path = tmp_path / "color_only.db3"
    device = rs.software_device()
    sensor = device.add_sensor("RGB Camera")
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid, stream.width, stream.height = rs.stream.color, 0, 0, 8, 6
    stream.fps, stream.bpp, stream.fmt = 30, 3, rs.format.rgb8
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = 8, 6, 8.0, 8.0, 4.0, 3.0
    stream.intrinsics = intr
    profile = sensor.add_video_stream(stream)
    recorder = rs.recorder(str(path), device)
    sensor.open(profile)
    sensor.start(rs.frame_queue(2))
    frame = rs.software_video_frame()
    frame.pixels, frame.bpp, frame.stride = np.zeros((6, 8, 3), np.uint8), 3, 24
    frame.timestamp, frame.frame_number, frame.profile = 0.0, 1, profile.as_video_stream_profile()
    frame.domain = rs.timestamp_domain.hardware_clock
    sensor.on_video_frame(frame)
    sensor.stop()
    sensor.close()
    del recorder
    gc.collect()
    _bad(path, "no depth stream")


def test_recording_needs_pyrealsense2(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    recording = tmp_path / "scan.db3"
    recording.write_bytes(b"\x00" * 64)  # never opened: the import fails first
    message = _bad(recording, "pip install 'framevision[realsense]'")
    assert "pyrealsense2" in message
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(CaptureError, match="framevision\\[realsense\\]"):
        save_capture(_capture(), out / "x.db3")
    assert not list(out.iterdir())


# --- PNG folder ----------------------------------------------------------------------------------


def test_png_folder(tmp_path):
    folder = _png_folder(tmp_path / "pngs")
    capture = load_capture(folder)
    assert capture.depth.shape == (3, 24, 32)
    # Sorted by name with numbers compared as numbers: depth_0, depth_5, depth_10.
    assert capture.depth[:, 0, 0].tolist() == [1000, 1001, 1002]
    assert capture.intrinsics == Intrinsics(
        width=32, height=24, fx=30.0, fy=30.0, ppx=16.0, ppy=12.0
    )
    assert capture.depth_scale == 0.001 and capture.color is None
    assert load_capture(folder, max_frames=2).frames == 2


def test_png_folder_with_a_real_depth_png(tmp_path):
    real = shared_data("depth/icl_nuim_living_room_synthetic/0.png")
    folder = tmp_path / "icl"
    folder.mkdir()
    (folder / "0.png").write_bytes(real.read_bytes())
    meta = {"fx": 481.2, "fy": 480.0, "ppx": 319.5, "ppy": 239.5, "depth_scale": 1 / 5000,
            "width": 640, "height": 480}  # fmt: skip
    (folder / "intrinsics.json").write_text(json.dumps(meta))
    capture = load_capture(folder)
    assert capture.shape == (480, 640)
    metres = capture.depth_m(0)
    assert 1.0 < np.nanmin(metres) < np.nanmax(metres) < 4.0


# --- bad input -----------------------------------------------------------------------------------


def test_missing_and_unknown_files(tmp_path):
    _bad(tmp_path / "nothing.npz", "no such file")
    text = tmp_path / "scan.txt"
    text.write_text("x")
    message = _bad(text, "'.txt'")
    assert all(kind in message for kind in (".npz", ".bag", ".db3", "PNG"))


@pytest.mark.parametrize(
    "suffix",
    [
        ".npz",
        pytest.param(".db3", marks=needs_realsense),
        pytest.param(".bag", marks=needs_realsense),
    ],
)
def test_unreadable_files(tmp_path, suffix):
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(b"\x00not a capture" * 50)
    _bad(path, "cannot be read")


@pytest.mark.parametrize("key", ["depth", "depth_scale", "fx", "fy", "ppx", "ppy"])
def test_npz_missing_key(tmp_path, key):
    _bad(_npz(tmp_path / "scan.npz", **{key: None}), f"key '{key}' is missing")


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("depth", np.full((2, 24, 32), 1.0, np.float32)),
        ("depth", np.full((1, 2, 24, 32), 1, np.uint16)),
        ("fx", np.array([30.0, 30.0])),
        ("depth_scale", np.str_("mm")),
        ("coeffs", np.zeros(4)),
        ("color", np.zeros((24, 32), np.uint8)),
        ("color", np.zeros((24, 32, 3), np.float64)),
        ("timestamps", np.zeros(3)),
        ("model", np.float64(1.0)),
    ],
)
def test_npz_wrong_dtype_or_shape(tmp_path, key, value):
    _bad(_npz(tmp_path / "scan.npz", **{key: value}), f"key '{key}' is")


def test_all_zero_capture(tmp_path):
    _bad(
        _npz(tmp_path / "zero.npz", depth=np.zeros((3, 24, 32), np.uint16)),
        "every depth value is 0",
    )


def test_intrinsics_that_do_not_fit_the_images(tmp_path):
    # Intrinsics of a 1280x720 calibration on 32x24 frames put the principal point off the image.
    _bad(_npz(tmp_path / "hd.npz", ppx=np.float64(640.0), ppy=np.float64(360.0)), "principal point")
    _bad(_npz(tmp_path / "fx.npz", fx=np.float64(0.0)), "fx=0.0")
    meta = {
        "fx": 30,
        "fy": 30,
        "ppx": 16,
        "ppy": 12,
        "depth_scale": 0.001,
        "width": 64,
        "height": 48,
    }
    folder = _png_folder(tmp_path / "pngs", meta=meta)
    _bad(folder, "64x48")


def test_png_folder_problems(tmp_path):
    bare = _png_folder(tmp_path / "bare")
    (bare / "intrinsics.json").unlink()
    _bad(bare, "intrinsics.json")
    mixed = _png_folder(tmp_path / "mixed", sizes=((24, 32), (24, 32), (12, 16)))
    _bad(mixed, "one size")
    eight = _png_folder(tmp_path / "eight", sizes=())  # an 8-bit PNG and no depth
    cv2.imwrite(str(eight / "depth_1.png"), np.zeros((24, 32, 3), np.uint8))
    _bad(eight, "16-bit")
    no_scale = _png_folder(tmp_path / "no_scale", meta={"fx": 30, "fy": 30, "ppx": 16, "ppy": 12})
    _bad(no_scale, "'depth_scale'")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "intrinsics.json").write_text(
        json.dumps({"fx": 1, "fy": 1, "ppx": 1, "ppy": 1, "depth_scale": 1})
    )
    _bad(empty, "no .png files")


def test_bad_arguments(tmp_path):
    with pytest.raises(CaptureError, match="max_frames"):
        load_capture(tmp_path, max_frames=0)
    with pytest.raises(OutputError, match="expected .npz or .db3"):
        save_capture(_capture(), tmp_path / "scan.bag")
    with pytest.raises(OutputError, match="does not exist"):
        save_capture(_capture(), tmp_path / "missing" / "scan.npz")
    with pytest.raises(CaptureError, match="frames is 0"):
        record_capture(tmp_path / "scan.npz", frames=0)
    with pytest.raises(OutputError, match="does not exist"):
        record_capture(tmp_path / "missing" / "scan.db3")


# --- recording and the command line --------------------------------------------------------

_camera_connected = rs is not None and len(rs.context().query_devices()) > 0
no_camera = pytest.mark.skipif(_camera_connected, reason="a RealSense camera is connected")


@needs_realsense
@no_camera
def test_record_without_camera(tmp_path):
    with pytest.raises(CaptureError, match="^no RealSense camera is connected; "):
        record_capture(tmp_path / "scan.npz", frames=3)
    assert not list(tmp_path.iterdir())


@needs_realsense
@no_camera
def test_cli_capture_without_camera(tmp_path):
    out = tmp_path / "x.npz"
    result = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", "capture", "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no RealSense camera is connected")
    assert "Traceback" not in result.stderr and result.stdout == ""
    assert not out.exists()


def test_cli_capture_rejects_other_formats(tmp_path, capsys):
    assert main(["capture", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected .npz or .db3" in err
    assert not list(tmp_path.iterdir())
