"""Left infrared in every capture source: .npz, PNG folders, .bag/.db3 recordings, live capture.

The live path runs against a pyrealsense2 software device standing in for a D4xx: its
infrared frames show the dot pattern while its emitter option is on, and carry the emitter
mode in their metadata, as a camera's do.
"""

from __future__ import annotations

import collections
import gc
import json
import threading
import time
import warnings

import cv2
import numpy as np
import pytest

from fv_bim.cli import main
from fv_vision.camera import Intrinsics
from fv_vision.capture import Capture, load_capture, record_capture, save_capture
from fv_vision.capture._realsense import record_live, stack_infrared
from fv_vision.errors import CaptureError, FvWarning

try:
    import pyrealsense2 as rs
except ImportError:
    rs = None

needs_realsense = pytest.mark.skipif(
    rs is None, reason="pyrealsense2 is not installed (pip install 'framevision[realsense]')"
)

CAM = Intrinsics(width=32, height=24, fx=30.5, fy=30.25, ppx=15.5, ppy=11.75)
META = {"fx": 30.5, "fy": 30.25, "ppx": 15.5, "ppy": 11.75, "depth_scale": 0.001}
LIT, DARK = 200, 40  # infrared grey levels with the emitter's dot pattern and without


def _capture(frames: int = 6, ir_frames: int = 4, *, color: bool = False) -> Capture:
    rng = np.random.default_rng(11)
    return Capture(
        depth=rng.integers(1, 6000, (frames, 24, 32), dtype=np.uint16),
        depth_scale=0.001,
        intrinsics=CAM,
        color=rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) if color else None,
        ir=rng.integers(0, 256, (ir_frames, 24, 32), dtype=np.uint8),
        timestamps=1000.0 + np.arange(frames) * 1000.0 / 30,
        source="test",
    )


def _bad(path, *fragments: str) -> str:
    """Loading ``path`` fails with one sentence containing every fragment."""
    with pytest.raises(CaptureError) as caught:
        load_capture(path)
    message = str(caught.value)
    assert all(fragment in message for fragment in fragments), message
    assert "\n" not in message and message.endswith(".")
    return message


# --- choosing the frames ---------------------------------------------------------------------


def _frames(modes):
    """One (2, 3) infrared frame per mode, lit where the emitter was not off, numbered."""
    return [
        (np.full((2, 3), DARK + index if mode == 0 else LIT, np.uint8), mode)
        for index, mode in enumerate(modes)
    ]


def test_emitter_off_frames_are_preferred():
    ir, emitter = stack_infrared(_frames([1, 0, 1, 0, 1, 0]))
    assert emitter == "off" and ir.dtype == np.uint8
    assert ir[:, 0, 0].tolist() == [DARK + 1, DARK + 3, DARK + 5]


def test_without_emitter_off_frames_every_frame_is_kept():
    ir, emitter = stack_infrared(_frames([1, 1, 1]))
    assert emitter == "on" and ir.shape == (3, 2, 3)
    ir, emitter = stack_infrared(_frames([None, None]))
    assert emitter == "unknown" and ir.shape == (2, 2, 3)
    # Emitter-off frames win over frames that do not say.
    ir, emitter = stack_infrared(_frames([None, 0, None]))
    assert emitter == "off" and ir[:, 0, 0].tolist() == [DARK + 1]


def test_keep_takes_the_last_frames():
    ir, _ = stack_infrared(_frames([1, 0, 0, 0, 1, 0]), keep=2)
    assert ir[:, 0, 0].tolist() == [DARK + 3, DARK + 5]
    assert stack_infrared(_frames([0]), keep=5)[0].shape == (1, 2, 3)
    assert stack_infrared([]) == (None, "unknown")


# --- .npz ------------------------------------------------------------------------------------


def test_npz_round_trip_keeps_infrared(tmp_path):
    original = _capture(ir_frames=3)
    loaded = load_capture(save_capture(original, tmp_path / "scan.npz"))
    assert loaded.ir.dtype == np.uint8 and np.array_equal(loaded.ir, original.ir)


def test_npz_infrared_of_another_size(tmp_path):
    path = save_capture(_capture(), tmp_path / "scan.npz")
    arrays = dict(np.load(path))
    arrays["ir"] = np.zeros((2, 12, 16), np.uint8)
    np.savez_compressed(tmp_path / "small.npz", **arrays)
    _bad(tmp_path / "small.npz", "key 'ir'", "pixel-aligned with depth")


# --- PNG folder ------------------------------------------------------------------------------


def _png_folder(folder, frames: int = 3, *, ir: bool = True):
    """depth_0.png, depth_5.png, depth_10.png ... (natural order) and ir/ PNGs of the same names;
    depth frame i holds 1000 + i and infrared frame i holds 10 + i."""
    folder.mkdir()
    (folder / "intrinsics.json").write_text(json.dumps(META))
    if ir:
        (folder / "ir").mkdir()
    for index in range(frames):
        name = f"depth_{index * 5}.png"
        cv2.imwrite(str(folder / name), np.full((24, 32), 1000 + index, np.uint16))
        if ir:
            cv2.imwrite(str(folder / "ir" / name), np.full((24, 32), 10 + index, np.uint8))
    return folder


def test_png_folder_with_infrared(tmp_path):
    folder = _png_folder(tmp_path / "scan")
    capture = load_capture(folder)
    assert capture.ir.shape == (3, 24, 32) and capture.ir.dtype == np.uint8
    # Infrared frames come in the depth frames' order: depth_0, depth_5, depth_10.
    assert capture.depth[:, 0, 0].tolist() == [1000, 1001, 1002]
    assert capture.ir[:, 0, 0].tolist() == [10, 11, 12]
    two = load_capture(folder, max_frames=2)
    assert two.ir[:, 0, 0].tolist() == [10, 11]
    assert load_capture(_png_folder(tmp_path / "plain", ir=False)).ir is None


def test_png_folder_infrared_round_trip_through_npz(tmp_path):
    capture = load_capture(_png_folder(tmp_path / "scan"))
    again = load_capture(save_capture(capture, tmp_path / "scan.npz"))
    assert np.array_equal(again.ir, capture.ir)


@pytest.mark.parametrize(
    ("image", "expected"),
    [
        (np.zeros((24, 32, 3), np.uint8), "8-bit, 3 channels"),
        (np.zeros((24, 32), np.uint16), "16-bit, 1 channel"),
    ],
)
def test_png_infrared_that_is_not_8_bit_grey(tmp_path, image, expected):
    folder = _png_folder(tmp_path / "scan")
    cv2.imwrite(str(folder / "ir" / "depth_5.png"), image)
    _bad(folder, str(folder / "ir" / "depth_5.png"), expected, "8-bit single-channel")


def test_png_infrared_of_another_size(tmp_path):
    folder = _png_folder(tmp_path / "scan")
    cv2.imwrite(str(folder / "ir" / "depth_10.png"), np.zeros((12, 16), np.uint8))
    _bad(folder, str(folder / "ir" / "depth_10.png"), "16x12", "32x24")


def test_png_infrared_names_that_do_not_match(tmp_path):
    folder = _png_folder(tmp_path / "scan", frames=3)
    (folder / "ir" / "depth_5.png").unlink()
    (folder / "ir" / "depth_10.png").rename(folder / "ir" / "ir_10.png")
    message = _bad(folder, str(folder / "ir"), "depth_5.png, depth_10.png")
    assert "depth_0.png" not in message
    (folder / "ir" / "depth_5.png").write_bytes((folder / "ir" / "depth_0.png").read_bytes())
    (folder / "ir" / "depth_10.png").write_bytes((folder / "ir" / "depth_0.png").read_bytes())
    _bad(folder, "ir_10.png", "match no depth PNG")


# --- recordings ------------------------------------------------------------------------------


def _video(kind, index: int, uid: int, fmt, bpp: int, size=(8, 6), fps: int = 30):
    intr = rs.intrinsics()
    intr.width, intr.height = size
    intr.fx, intr.fy, intr.ppx, intr.ppy = 8.0, 8.0, size[0] / 2, size[1] / 2
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = kind, index, uid
    stream.width, stream.height = size
    stream.fps, stream.bpp, stream.fmt, stream.intrinsics = fps, bpp, fmt, intr
    return stream


def _frame(pixels, number: int, profile, units=None):
    frame = rs.software_video_frame()
    frame.pixels = np.ascontiguousarray(pixels)
    frame.bpp = pixels.dtype.itemsize
    frame.stride = pixels.dtype.itemsize * pixels.shape[1]
    frame.timestamp = number * 1000.0 / 30
    frame.domain = rs.timestamp_domain.hardware_clock
    frame.frame_number = number
    frame.profile = profile.as_video_stream_profile()
    if units is not None:
        frame.depth_units = units
    return frame


def _recording(path, modes, *, ir_format=None, ir_size=(8, 6)):
    """A .db3 of depth (8x6) and left infrared frames, one pair per mode; an infrared frame's
    metadata carries its emitter mode (none where the mode is None) and it is lit unless 0."""
    device = rs.software_device()
    sensor = device.add_sensor("Stereo Module")
    depth = sensor.add_video_stream(_video(rs.stream.depth, 0, 0, rs.format.z16, 2))
    fmt = ir_format or rs.format.y8
    bpp = 2 if fmt == rs.format.y16 else 1
    ir = sensor.add_video_stream(_video(rs.stream.infrared, 1, 1, fmt, bpp, ir_size))
    sensor.add_read_only_option(rs.option.depth_units, 0.001)
    recorder = rs.recorder(str(path), device)
    sensor.open([depth, ir])
    sensor.start(rs.frame_queue(2 * len(modes) + 1))
    for number, mode in enumerate(modes, start=1):
        sensor.on_video_frame(
            _frame(np.full((6, 8), 1000 + number, np.uint16), number, depth, 0.001)
        )
        if mode is not None:
            sensor.set_metadata(rs.frame_metadata_value.frame_emitter_mode, mode)
        image = np.full(ir_size[::-1], DARK + number if mode == 0 else LIT, np.uint8)
        sensor.on_video_frame(_frame(image.astype(np.uint16) if bpp == 2 else image, number, ir))
        time.sleep(1 / 30)  # recorded frame times are arrival times
    sensor.stop()
    sensor.close()
    del recorder
    gc.collect()
    return path


@pytest.fixture(scope="module")
def infrared_db3(tmp_path_factory):
    original = _capture(frames=8, ir_frames=5, color=True)
    return original, save_capture(original, tmp_path_factory.mktemp("ir") / "scan.db3")


@needs_realsense
def test_db3_round_trip_keeps_infrared_bit_exact(infrared_db3):
    original, path = infrared_db3
    loaded = load_capture(path)
    assert loaded.ir.dtype == np.uint8 and np.array_equal(loaded.ir, original.ir)
    assert np.array_equal(loaded.depth, original.depth)
    assert np.array_equal(loaded.color, original.color)


@needs_realsense
def test_db3_max_frames_limits_infrared_too(infrared_db3):
    original, path = infrared_db3
    loaded = load_capture(path, max_frames=3)
    assert np.array_equal(loaded.depth, original.depth[:3])
    assert np.array_equal(loaded.ir, original.ir[:3])


@needs_realsense
def test_db3_with_more_infrared_than_depth_frames(tmp_path):
    original = _capture(frames=2, ir_frames=4)
    loaded = load_capture(save_capture(original, tmp_path / "scan.db3"))
    assert loaded.frames == 2 and np.array_equal(loaded.ir, original.ir)


@needs_realsense
def test_recording_keeps_its_emitter_off_infrared_frames(tmp_path):
    # As an emitter on-off recording: the emitter alternates frame by frame.
    capture = load_capture(_recording(tmp_path / "alternating.db3", [1, 0, 1, 0, 1, 0]))
    assert capture.frames == 6
    assert capture.ir[:, 0, 0].tolist() == [DARK + 2, DARK + 4, DARK + 6]
    lit = load_capture(_recording(tmp_path / "lit.db3", [1, 1, 1]))
    assert lit.ir.shape == (3, 6, 8) and np.all(lit.ir == LIT)
    unknown = load_capture(_recording(tmp_path / "unknown.db3", [None, None]))
    assert unknown.ir.shape == (2, 6, 8)


@needs_realsense
@pytest.mark.parametrize(
    ("options", "expected"),
    [({"ir_format": "y16"}, "Y16 8x6"), ({"ir_size": (4, 3)}, "Y8 4x3")],
)
def test_recording_with_unaligned_infrared(tmp_path, options, expected):
    if "ir_format" in options:
        options = {"ir_format": getattr(rs.format, options["ir_format"])}
    path = _recording(tmp_path / "scan.db3", [0, 0], **options)
    with pytest.warns(FvWarning, match="left infrared stream") as caught:
        capture = load_capture(path)
    message = str(caught[0].message)
    assert str(path) in message and expected in message and "8x6" in message
    assert capture.ir is None and capture.frames == 2


@needs_realsense
def test_real_d435_recording_has_no_infrared(d435_bag):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        capture = load_capture(d435_bag)
    assert capture.ir is None and capture.frames == 2 and capture.color is not None


# --- live capture ----------------------------------------------------------------------------

LIVE = {"width": 8, "height": 6, "fps": 6}


class FakeCamera:
    """A software device standing in for a connected D4xx, streaming while inside ``with``.

    Its infrared frames are lit while the emitter is on; a switch of ``emitter_enabled``
    reaches the frames ``lag`` frames late. ``metadata`` puts the emitter mode in them;
    ``switchable`` offers the emitter option at all; ``infrared`` offers the stream.
    """

    def __init__(self, *, metadata=True, switchable=True, infrared=True, lag=3):
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, "Intel RealSense D435")
        self.sensor = self.device.add_sensor("Stereo Module")
        self.depth = self.sensor.add_video_stream(
            _video(rs.stream.depth, 0, 0, rs.format.z16, 2, fps=LIVE["fps"])
        )
        self.ir = None
        if infrared:
            self.ir = self.sensor.add_video_stream(
                _video(rs.stream.infrared, 1, 1, rs.format.y8, 1, fps=LIVE["fps"])
            )
        self.sensor.add_read_only_option(rs.option.depth_units, 0.001)
        if switchable:
            self.sensor.add_option(rs.option.emitter_enabled, rs.option_range(0, 1, 1, 1), True)
        self._metadata, self._switchable, self._lag = metadata, switchable, lag
        self.emitter_was_off = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def emitter(self) -> int:
        return int(self.sensor.get_option(rs.option.emitter_enabled)) if self._switchable else 1

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _run(self):
        states = collections.deque([1] * (self._lag + 1), maxlen=self._lag + 1)
        number = 0
        while not self._stop.is_set():
            number += 1
            states.append(self.emitter())
            lit = states[0]
            self.emitter_was_off |= lit == 0
            if self._metadata:
                self.sensor.set_metadata(rs.frame_metadata_value.frame_emitter_mode, lit)
            self.sensor.on_video_frame(
                _frame(np.full((6, 8), 1000 + number, np.uint16), number, self.depth, 0.001)
            )
            if self.ir is not None:
                image = np.full((6, 8), LIT if lit else DARK, np.uint8)
                image[5, :2] = number % 256, number // 256  # the frame number, for its order
                self.sensor.on_video_frame(_frame(image, number, self.ir))
            time.sleep(0.002)


def _record(camera, tmp_path, *, frames=4, color=None, ir=True):
    return record_live(
        rs, camera.device, tmp_path / "scan.npz", frames=frames, color=color, ir=ir, **LIVE
    )


@needs_realsense
def test_live_capture_takes_emitter_off_infrared_after_the_depth(tmp_path):
    with FakeCamera() as camera:
        capture = _record(camera, tmp_path)
    assert capture.frames == 4 and capture.ir.shape == (5, 6, 8)
    # Five emitter-off frames, in the order they came; the emitter is back on.
    assert np.all(capture.ir[:, :5] == DARK)
    numbers = capture.ir[:, 5, 0].astype(int) + 256 * capture.ir[:, 5, 1]
    assert np.all(np.diff(numbers) > 0)
    assert camera.emitter() == 1 and capture.device == "Intel RealSense D435"
    assert capture.depth_scale == 0.001 and capture.color is None


@needs_realsense
def test_live_capture_without_emitter_metadata(tmp_path):
    # Frames that do not say: the burst's first frames are passed over while the emitter goes off.
    with FakeCamera(metadata=False) as camera:
        capture = _record(camera, tmp_path)
    assert capture.ir.shape == (5, 6, 8) and np.all(capture.ir[:, :5] == DARK)
    assert camera.emitter() == 1


@needs_realsense
def test_live_capture_whose_emitter_stays_on(tmp_path):
    with FakeCamera(switchable=False) as camera, pytest.warns(FvWarning, match="emitter stayed on"):
        capture = _record(camera, tmp_path)
    assert capture.ir.shape == (5, 6, 8) and np.all(capture.ir[:, :5] == LIT)


@needs_realsense
def test_live_capture_without_infrared(tmp_path):
    with FakeCamera() as camera:
        capture = _record(camera, tmp_path, ir=False)
    assert capture.ir is None and not camera.emitter_was_off
    with FakeCamera(infrared=False) as camera, pytest.warns(FvWarning, match="left infrared"):
        capture = _record(camera, tmp_path)
    assert capture.ir is None and capture.frames == 4


@needs_realsense
def test_live_capture_refusals(tmp_path):
    with FakeCamera() as camera:
        with pytest.raises(CaptureError, match="^the camera cannot stream 8x6 colour at 6 fps"):
            _record(camera, tmp_path, color=True)
        with pytest.raises(CaptureError, match="^the camera cannot stream 16x12 depth at 6 fps"):
            record_live(rs, camera.device, tmp_path / "x.npz", frames=2, width=16, height=12,
                        fps=6, color=None, ir=True)  # fmt: skip
    assert not list(tmp_path.iterdir())


def test_record_capture_options_are_checked(tmp_path):
    with pytest.raises(CaptureError, match="color is 'yes'"):
        record_capture(tmp_path / "scan.npz", color="yes")
    with pytest.raises(CaptureError, match="ir is 1"):
        record_capture(tmp_path / "scan.npz", ir=1)


def test_cli_capture_passes_the_stream_options(tmp_path, monkeypatch, capsys):
    import fv_vision.capture

    calls = []

    def fake_record(path, **options):
        calls.append(options)
        return _capture(frames=30, ir_frames=5)

    monkeypatch.setattr(fv_vision.capture, "record_capture", fake_record)
    out = str(tmp_path / "scan.npz")
    assert main(["capture", "-o", out]) == 0
    assert calls[-1]["color"] is None and calls[-1]["ir"] is True
    assert (
        capsys.readouterr().out
        == f"recorded 30 frames of 32x24 depth, 5 infrared frames to {out}\n"
    )
    assert main(["capture", "--no-ir", "--color", "-o", out]) == 0
    assert calls[-1]["color"] is True and calls[-1]["ir"] is False
    assert main(["capture", "--no-color", "-o", out]) == 0
    assert calls[-1]["color"] is False
    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        main(["capture", "--color", "--no-color", "-o", out])
    assert done.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
