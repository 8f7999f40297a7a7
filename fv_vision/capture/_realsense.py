"""RealSense recordings (``.bag``, ``.db3``) played back and written, and live cameras.

pyrealsense2 is imported by :func:`import_realsense` when one of these is used, never when
the package is imported; every function here takes the module as ``rs``. Recordings and
cameras are both read through their sensors' frame callbacks into one ``_FrameReader`` (a
pipeline's syncer drops frames); :func:`stack_infrared` chooses the infrared frames to keep.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import threading
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..camera import DISTORTION_MODELS, Intrinsics
from ..errors import CaptureError, FvWarning
from ._capture import Capture, make_intrinsics

_INSTALL = "pip install 'framevision[realsense]'"
# Playback with real time off runs as fast as the callbacks; a recording that sends nothing
# for this long has ended even if its end-of-file status never arrived.
_STALL_SECONDS = 5.0
_QUIET_SECONDS = 0.1
_CAMERA_TIMEOUT_SECONDS = 5.0
# The left imager's stream index: on a D4xx its infrared image is the one depth is computed
# for, so at the depth's size it is pixel-aligned with depth.
_LEFT_INFRARED = 1
# A live capture's infrared burst. The emitter goes off a few frames after it is switched
# (up to 6 have been reported) and the imager's auto-exposure takes a few more to follow the
# darker image, so the last 5 emitter-off frames of 15 are kept.
_BURST_FRAMES = 15
_INFRARED_FRAMES = 5


def import_realsense(name: object):
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise CaptureError(
            f"{name}: RealSense recordings and cameras need pyrealsense2; "
            f"install it with {_INSTALL}."
        ) from None
    return rs


def _rs_message(error: Exception) -> str:
    """librealsense's message as a clause: its first line, without the final full stop."""
    lines = str(error).strip().splitlines()
    return lines[0].rstrip(".") if lines else type(error).__name__


def _float32(value: float) -> float:
    # librealsense stores intrinsics and depth units as float32; the shortest decimal that
    # rounds to the same float32 is the value that was set (0.001, not 0.0010000000474974513).
    return float(str(np.float32(value)))


def stack_infrared(
    frames: Sequence[tuple[np.ndarray, int | None]], *, keep: int | None = None
) -> tuple[np.ndarray | None, str]:
    """The infrared frames to keep, stacked, preferring those taken with the emitter off.

    The emitter's dot pattern hides fine detail such as a stake's marker, so where any frame
    is known to be an emitter-off one, only those are kept.

    frames : (image, mode) pairs in arrival order: image (H, W) uint8, one infrared frame;
        mode the emitter mode from its metadata (0 = emitter off, 1 = laser on, ...), None
        where the frame does not carry it.
    keep : keep at most this many, the last ones (the imager's auto-exposure has had longest
        to settle); all when None.
    Returns ``(ir, emitter)``: ir (M, H, W) uint8, None when there are no frames; emitter
    ``"off"`` when the kept frames are known emitter-off ones, ``"on"`` when none is but some
    are known to be lit (all are kept), ``"unknown"`` when no frame says (all are kept).

    Example:
        >>> dark, lit = np.zeros((2, 3), np.uint8), np.full((2, 3), 90, np.uint8)
        >>> ir, emitter = stack_infrared([(lit, 1), (dark, 0), (lit, 1), (dark, 0)])
        >>> ir.shape, emitter, int(ir.max())
        ((2, 2, 3), 'off', 0)
        >>> stack_infrared([(lit, None)] * 4, keep=3)[0].shape
        (3, 2, 3)
    """
    off = [image for image, mode in frames if mode == 0]
    if off:
        chosen, emitter = off, "off"
    else:
        chosen = [image for image, _ in frames]
        emitter = "unknown" if all(mode is None for _, mode in frames) else "on"
    if keep is not None:
        chosen = chosen[max(len(chosen) - keep, 0) :]
    return (np.stack(chosen) if chosen else None), emitter


@dataclasses.dataclass(frozen=True)
class _Streams:
    """The stream profiles read from a recording or a camera, and the sensors to open: a list
    of (sensor, [profiles]) pairs."""

    depth: object
    color: object | None
    ir: object | None
    sensors: list


class _FrameReader:
    """Collects frames from RealSense frame callbacks, which come from a playback or camera
    thread: depth frames, the first colour frame, and infrared frames with their emitter mode.

    :meth:`collect` says how many to gather; ``done`` is set once there are that many. With
    ``dedupe`` a frame number is kept once per stream (a playback can hand a frame out twice);
    a live camera's frames are all kept. ``last_frame`` is when a frame still wanted came.
    """

    def __init__(self, rs, streams: _Streams, *, dedupe: bool) -> None:
        self._rs = rs
        self._dedupe = dedupe
        self._depth_uid = streams.depth.unique_id()
        self._color_uid = None if streams.color is None else streams.color.unique_id()
        self._ir_uid = None if streams.ir is None else streams.ir.unique_id()
        self._lock = threading.Lock()
        self._wanted: tuple[int | None, int | None] = (None, None)
        self._skip = 0
        self.depth: dict[int, tuple[np.ndarray, float]] = {}
        self.ir: dict[int, tuple[np.ndarray, int | None]] = {}
        self.color: tuple[np.ndarray, float, object] | None = None
        self.done = threading.Event()
        self.last_frame = time.monotonic()

    def collect(self, *, depth: int | None, ir: int | None, skip: int = 0) -> None:
        """Gather ``depth`` depth frames and ``ir`` infrared frames in all (None: every one
        that comes), after passing over the next ``skip`` depth frames and the colour meanwhile."""
        with self._lock:
            self._wanted = (depth, ir)
            self._skip = skip
            self.done.clear()
            self.last_frame = time.monotonic()
            self._check_done()

    def on_frame(self, frame) -> None:
        uid = frame.get_profile().unique_id()
        with self._lock:
            want_depth, want_ir = self._wanted
            if uid == self._depth_uid and (self._skip or _short(self.depth, want_depth)):
                self.last_frame = time.monotonic()
                if self._skip:
                    self._skip -= 1
                else:
                    self._keep(self.depth, frame, frame.get_timestamp())
            elif uid == self._ir_uid and _short(self.ir, want_ir):
                self.last_frame = time.monotonic()
                self._keep(self.ir, frame, _emitter_mode(self._rs, frame))
            elif uid == self._color_uid and self.color is None and not self._skip:
                self.last_frame = time.monotonic()
                rgb = _to_rgb(self._rs, frame)
                if rgb is not None:
                    self.color = (rgb, frame.get_timestamp(), frame.get_profile())
            self._check_done()

    def _keep(self, store: dict, frame, extra) -> None:
        number = frame.get_frame_number() if self._dedupe else len(store)
        if number not in store:
            store[number] = (np.asanyarray(frame.get_data()).copy(), extra)

    def _check_done(self) -> None:
        want_depth, want_ir = self._wanted
        if not (_short(self.depth, want_depth) or _short(self.ir, want_ir)):
            self.done.set()


def _short(store: dict, wanted: int | None) -> bool:
    """Whether ``store`` holds fewer frames than ``wanted`` (None: it wants every frame)."""
    return wanted is None or len(store) < wanted


def _emitter_mode(rs, frame) -> int | None:
    """The emitter mode in the frame's metadata (0 = off), None where the frame has none."""
    # frame_laser_power_mode is the older, deprecated name of the same field (0 = off).
    metadata = rs.frame_metadata_value
    for key in (metadata.frame_emitter_mode, metadata.frame_laser_power_mode):
        if frame.supports_frame_metadata(key):
            return int(frame.get_frame_metadata(key))
    return None


def _to_rgb(rs, frame) -> np.ndarray | None:
    data = np.asanyarray(frame.get_data())
    fmt = frame.get_profile().format()
    conversions = {
        rs.format.rgb8: None,
        rs.format.bgr8: cv2.COLOR_BGR2RGB,
        rs.format.rgba8: cv2.COLOR_RGBA2RGB,
        rs.format.bgra8: cv2.COLOR_BGRA2RGB,
        rs.format.yuyv: cv2.COLOR_YUV2RGB_YUYV,
    }
    if fmt not in conversions:
        return None
    code = conversions[fmt]
    return data.copy() if code is None else cv2.cvtColor(data, code)


@contextlib.contextmanager
def _streaming(sensors: list, callback):
    """Every sensor opened with its profiles, then every one started; stopped and closed after."""
    opened, started = [], []
    try:
        for sensor, profiles in sensors:
            sensor.open(profiles)
            opened.append(sensor)
        for sensor in opened:
            sensor.start(callback)
            started.append(sensor)
        yield
    finally:
        for sensor in started:
            sensor.stop()
        for sensor in opened:
            sensor.close()


def _by_sensor(chosen: dict) -> list:
    """{kind: (sensor, profile)} as [(sensor, [profiles])], one entry per sensor."""
    sensors: dict[int, tuple] = {}
    for sensor, profile in chosen.values():
        sensors.setdefault(id(sensor), (sensor, []))[1].append(profile)
    return list(sensors.values())


def _device_name(rs, device) -> str | None:
    return device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else None


def load_recording(path: Path, limit: int | None) -> Capture:
    rs = import_realsense(path)
    try:
        device = rs.context().load_device(str(path))
    except RuntimeError as error:
        raise CaptureError(
            f"{path}: cannot be read as a RealSense recording ({_rs_message(error)})."
        ) from None
    streams, depth_scale = _recorded_streams(rs, device, path)
    reader = _FrameReader(rs, streams, dedupe=True)
    reader.collect(depth=limit, ir=0 if streams.ir is None else limit)
    try:
        _play(rs, device.as_playback(), streams.sensors, reader)
    except RuntimeError as error:
        raise CaptureError(f"{path}: the playback failed ({_rs_message(error)}).") from None
    if not reader.depth:
        raise CaptureError(
            f"{path}: the recording's depth stream has no frames; expected depth frames."
        )
    ir, _ = stack_infrared(list(reader.ir.values()))
    return _assemble(rs, reader, streams, depth_scale, _device_name(rs, device), str(path), ir)


def _play(rs, playback, sensors: list, reader: _FrameReader) -> None:
    """Play the recording once through ``reader`` (or until it has its frames)."""
    # Sensor callbacks, not a pipeline: a pipeline starts playing before real time can be
    # turned off, and its syncer drops frames (it gave 1 of the D435 bag's 2 depth frames,
    # and lost the first frame, or every frame of a depth+colour .db3, in about 1 load of 3).
    playback.set_real_time(False)
    ended = threading.Event()

    def on_status(status) -> None:
        if status == rs.playback_status.stopped:
            ended.set()

    playback.set_status_changed_callback(on_status)
    # Paused, and every sensor opened before any starts: otherwise frames read while a later
    # sensor was still opening were lost (the D435 bag's one colour frame, in 5 loads of 60).
    playback.pause()
    with _streaming(sensors, reader.on_frame):
        playback.resume()
        while not (ended.wait(0.05) or reader.done.is_set()):
            if time.monotonic() - reader.last_frame > _STALL_SECONDS:
                break
        # "stopped" comes when the file is read, while sensors may still be handing out frames.
        while not reader.done.is_set() and time.monotonic() - reader.last_frame < _QUIET_SECONDS:
            time.sleep(0.02)


def _recorded_streams(rs, device, path: Path) -> tuple[_Streams, float]:
    """The recording's depth, colour and left infrared streams, and its depth units."""
    chosen = {}
    for sensor in device.query_sensors():
        for profile in sensor.get_stream_profiles():
            kind = _recorded_kind(rs, profile)
            if kind is not None and kind not in chosen:
                chosen[kind] = (sensor, profile)
    if "depth" not in chosen:
        raise CaptureError(
            f"{path}: the recording has no depth stream; expected a Z16 depth stream."
        )
    depth_sensor, depth_profile = chosen["depth"]
    if "ir" in chosen and not _infrared_fits(rs, chosen["ir"][1], depth_profile, path):
        del chosen["ir"]
    streams = _Streams(
        depth=depth_profile,
        color=chosen.get("color", (None, None))[1],
        ir=chosen.get("ir", (None, None))[1],
        sensors=_by_sensor(chosen),
    )
    return streams, depth_sensor.as_depth_sensor().get_depth_scale()


def _recorded_kind(rs, profile) -> str | None:
    kind = profile.stream_type()
    if kind == rs.stream.depth and profile.format() == rs.format.z16:
        return "depth"
    if kind == rs.stream.color:
        return "color"
    if kind == rs.stream.infrared and profile.stream_index() == _LEFT_INFRARED:
        return "ir"
    return None


def _infrared_fits(rs, ir, depth, path: Path) -> bool:
    """Whether the left infrared stream is 8-bit at the depth's size, so pixel-aligned with it."""
    ir_video, depth_video = ir.as_video_stream_profile(), depth.as_video_stream_profile()
    size = (ir_video.width(), ir_video.height())
    depth_size = (depth_video.width(), depth_video.height())
    if ir.format() == rs.format.y8 and size == depth_size:
        return True
    warnings.warn(
        f"{path}: the left infrared stream ({ir.format().name.upper()} {size[0]}x{size[1]}) is "
        f"left out; expected Y8 at the depth's {depth_size[0]}x{depth_size[1]}, pixel-aligned "
        "with depth.",
        FvWarning,
        stacklevel=5,
    )
    return False


def _rs_intrinsics(rs, profile, name: object) -> Intrinsics:
    intr = profile.as_video_stream_profile().get_intrinsics()
    model = intr.model.name
    if model not in DISTORTION_MODELS:
        raise CaptureError(
            f"{name}: distortion model {model!r} is not supported; "
            f"expected one of {', '.join(DISTORTION_MODELS)}."
        )
    return make_intrinsics(
        name, width=intr.width, height=intr.height, fx=_float32(intr.fx), fy=_float32(intr.fy),
        ppx=_float32(intr.ppx), ppy=_float32(intr.ppy), model=model,
        coeffs=tuple(_float32(c) for c in intr.coeffs),
    )  # fmt: skip


def _assemble(
    rs, reader: _FrameReader, streams: _Streams, depth_scale, device, source, ir
) -> Capture:
    numbers = list(reader.depth)
    depth = np.stack([reader.depth[n][0] for n in numbers])
    timestamps = np.array([reader.depth[n][1] for n in numbers], np.float64)
    cam = _rs_intrinsics(rs, streams.depth, source)
    color = None
    if reader.color is not None:
        color = _aligned_color(
            rs, reader, streams.depth, cam, depth, timestamps, depth_scale, source
        )
    return Capture(
        depth=depth,
        depth_scale=_float32(depth_scale),
        intrinsics=cam,
        color=color,
        ir=ir,
        timestamps=timestamps,
        device=device,
        source=source,
    )


def _aligned_color(rs, reader, depth_profile, cam, depth, timestamps, depth_scale, source):
    """The colour frame as seen from the depth imager, (H, W, 3) uint8, black where no depth."""
    rgb, stamp, color_profile = reader.color
    try:
        color_cam = _rs_intrinsics(rs, color_profile, source)
        extrinsics = depth_profile.get_extrinsics_to(color_profile)
    except (CaptureError, RuntimeError) as error:
        warnings.warn(
            f"{source}: the colour stream is left out ({error}).", FvWarning, stacklevel=5
        )
        return None
    # librealsense stores the rotation column-major, so for row vectors p_color = p @ R + t
    # with R read row-major.
    rotation = np.asarray(extrinsics.rotation, np.float64).reshape(3, 3)
    translation = np.asarray(extrinsics.translation, np.float64)
    if color_cam == cam and np.allclose(rotation, np.eye(3)) and not translation.any():
        return rgb
    frame = depth[int(np.argmin(np.abs(timestamps - stamp)))]
    return _reproject_color(rgb, color_cam, rotation, translation, frame, cam, depth_scale)


def _reproject_color(rgb, color_cam, rotation, translation, depth, cam, depth_scale) -> np.ndarray:
    v, u = np.nonzero(depth)
    points = cam.deproject(u, v, depth[v, u] * depth_scale) @ rotation + translation
    uc, vc = np.rint(color_cam.project(points)).astype(np.int64).T
    inside = (uc >= 0) & (uc < color_cam.width) & (vc >= 0) & (vc < color_cam.height)
    out = np.zeros((*depth.shape, 3), np.uint8)
    out[v[inside], u[inside]] = rgb[vc[inside], uc[inside]]
    return out


def write_db3(rs, capture: Capture, tmp: Path) -> None:
    cam = capture.intrinsics
    fps = _frame_rate(capture.timestamps)
    ir = capture.ir
    device = rs.software_device()
    if capture.device:
        device.register_info(rs.camera_info.name, capture.device)
    depth_sensor = device.add_sensor("Stereo Module")
    depth_profile = depth_sensor.add_video_stream(
        _video_stream(rs, rs.stream.depth, rs.format.z16, 2, cam, fps, 0)
    )
    depth_sensor.add_read_only_option(rs.option.depth_units, float(capture.depth_scale))
    started = [(depth_sensor, [depth_profile])]
    ir_profile = color_sensor = color_profile = None
    if ir is not None:
        ir_profile = depth_sensor.add_video_stream(
            _video_stream(rs, rs.stream.infrared, rs.format.y8, 1, cam, fps, 2, _LEFT_INFRARED)
        )
        depth_profile.register_extrinsics_to(ir_profile, _identity(rs))
        started[0][1].append(ir_profile)
    if capture.color is not None:
        color_sensor = device.add_sensor("RGB Camera")
        color_profile = color_sensor.add_video_stream(
            _video_stream(rs, rs.stream.color, rs.format.rgb8, 3, cam, fps, 1)
        )
        depth_profile.register_extrinsics_to(color_profile, _identity(rs))
        started.append((color_sensor, [color_profile]))
    # The recorder must wrap the device after its streams and options exist, or it records none.
    recorder = rs.recorder(str(tmp), device)
    ir_frames = 0 if ir is None else len(ir)
    for sensor, profiles in started:
        sensor.open(profiles)
        sensor.start(rs.frame_queue(capture.frames + ir_frames + 1))
    count = max(capture.frames, ir_frames)
    times = _frame_times(capture.timestamps, count, fps)
    t0 = time.monotonic()
    for index in range(count):
        # Recorded frame times are arrival times, so frames go in at the real frame interval.
        time.sleep(max(0.0, t0 + index / fps - time.monotonic()))
        if index < capture.frames:
            depth_sensor.on_video_frame(
                _software_frame(
                    rs, capture.depth[index], 2, times[index], index, depth_profile,
                    capture.depth_scale,
                )
            )  # fmt: skip
        if index < ir_frames:
            depth_sensor.on_video_frame(
                _software_frame(rs, ir[index], 1, times[index], index, ir_profile, None)
            )
        if index == 0 and color_sensor is not None:
            color_sensor.on_video_frame(
                _software_frame(rs, capture.color, 3, times[0], 0, color_profile, None)
            )
    for sensor, _ in started:
        sensor.stop()
        sensor.close()
    # The file is finalised when the recorder is destroyed.
    del recorder
    gc.collect()


def _identity(rs):
    identity = rs.extrinsics()
    identity.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    identity.translation = [0.0, 0.0, 0.0]
    return identity


def _frame_rate(timestamps: np.ndarray | None) -> int:
    if timestamps is None or len(timestamps) < 2:
        return 30
    interval = float(np.median(np.diff(timestamps)))
    return int(np.clip(round(1000.0 / interval), 1, 90)) if interval > 0 else 30


def _frame_times(timestamps: np.ndarray | None, count: int, fps: int) -> np.ndarray:
    """``count`` frame times, milliseconds: the depth frames' and, past them, one per interval."""
    step = 1000.0 / fps
    if timestamps is None:
        return np.arange(count) * step
    after = timestamps[-1] + step * np.arange(1, count - len(timestamps) + 1)
    return np.concatenate([np.asarray(timestamps, np.float64), after])


def _video_stream(rs, kind, fmt, bpp: int, cam: Intrinsics, fps: int, uid: int, index: int = 0):
    intr = rs.intrinsics()
    intr.width, intr.height = cam.width, cam.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = cam.fx, cam.fy, cam.ppx, cam.ppy
    intr.model = getattr(rs.distortion, cam.model)
    intr.coeffs = list(cam.coeffs)
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = kind, index, uid
    stream.width, stream.height, stream.fps = cam.width, cam.height, fps
    stream.bpp, stream.fmt, stream.intrinsics = bpp, fmt, intr
    return stream


def _software_frame(rs, pixels: np.ndarray, bpp: int, timestamp: float, index: int, profile, units):
    frame = rs.software_video_frame()
    frame.pixels = np.ascontiguousarray(pixels)
    frame.bpp = bpp
    frame.stride = bpp * pixels.shape[1]
    frame.timestamp = float(timestamp)
    frame.domain = rs.timestamp_domain.hardware_clock
    frame.frame_number = index + 1
    frame.profile = profile.as_video_stream_profile()
    if units is not None:
        frame.depth_units = float(units)
    return frame


def record_live(
    rs,
    device,
    out: Path,
    *,
    frames: int,
    width: int,
    height: int,
    fps: int,
    color: bool | None,
    ir: bool,
) -> Capture:
    """Record ``frames`` depth frames from ``device`` after a second for auto-exposure, then a
    burst of left infrared frames with the emitter switched off, read through the sensors'
    callbacks. color : None = when the camera has it, True = required, False = none."""
    streams = _camera_streams(rs, device, width=width, height=height, fps=fps, color=color, ir=ir)
    depth_sensor = device.first_depth_sensor()
    reader = _FrameReader(rs, streams, dedupe=False)
    reader.collect(depth=frames, ir=0, skip=fps)
    try:
        with _streaming(streams.sensors, reader.on_frame):
            _wait_for_camera(reader)
            if streams.ir is not None:
                with _emitter_off(rs, depth_sensor):
                    reader.collect(depth=frames, ir=_BURST_FRAMES)
                    _wait_for_camera(reader)
    except RuntimeError as error:
        raise CaptureError(
            f"the camera failed while recording ({_rs_message(error)}); check its USB "
            "connection and try again."
        ) from None
    infrared, emitter = stack_infrared(list(reader.ir.values()), keep=_INFRARED_FRAMES)
    if emitter == "on":
        warnings.warn(
            f"{out}: the camera's emitter stayed on while the infrared frames were taken (HDR "
            "or 'emitter always on' may be set), so they show its dot pattern; expected "
            "emitter-off frames.",
            FvWarning,
            stacklevel=3,
        )
    return _assemble(
        rs, reader, streams, depth_sensor.get_depth_scale(), _device_name(rs, device),
        str(out), infrared,
    )  # fmt: skip


def _camera_streams(rs, device, *, width, height, fps, color, ir) -> _Streams:
    """The camera's depth, colour and left infrared profiles of this size and rate."""
    chosen = {}
    for sensor in device.query_sensors():
        for profile in sensor.get_stream_profiles():
            kind = _camera_kind(rs, profile, width, height, fps)
            if kind is not None and kind not in chosen:
                chosen[kind] = (sensor, profile)
    if "depth" not in chosen:
        raise CaptureError(
            f"the camera cannot stream {width}x{height} depth at {fps} fps; "
            "try another --width/--height/--fps."
        )
    if color and "color" not in chosen:
        raise CaptureError(
            f"the camera cannot stream {width}x{height} colour at {fps} fps; "
            "try another --width/--height/--fps, or leave out --color."
        )
    if ir and "ir" not in chosen:
        warnings.warn(
            f"the camera cannot stream {width}x{height} left infrared (Y8) at {fps} fps; "
            "recording depth without infrared.",
            FvWarning,
            stacklevel=4,
        )
    for kind, wanted in (("color", color is not False), ("ir", ir)):
        if not wanted:
            chosen.pop(kind, None)
    return _Streams(
        depth=chosen["depth"][1],
        color=chosen.get("color", (None, None))[1],
        ir=chosen.get("ir", (None, None))[1],
        sensors=_by_sensor(chosen),
    )


def _camera_kind(rs, profile, width: int, height: int, fps: int) -> str | None:
    if not profile.is_video_stream_profile() or profile.fps() != fps:
        return None
    video = profile.as_video_stream_profile()
    if (video.width(), video.height()) != (width, height):
        return None
    kind, fmt = profile.stream_type(), profile.format()
    if kind == rs.stream.depth and fmt == rs.format.z16:
        return "depth"
    if kind == rs.stream.color and fmt == rs.format.rgb8:
        return "color"
    if (
        kind == rs.stream.infrared
        and profile.stream_index() == _LEFT_INFRARED
        and fmt == rs.format.y8
    ):
        return "ir"
    return None


@contextlib.contextmanager
def _emitter_off(rs, sensor):
    """The depth sensor's emitter switched off inside, then back as it was, where it switches.

    Switched while streaming, unlike ``emitter_on_off``; a camera in HDR mode ignores it.
    """
    option = rs.option.emitter_enabled
    before = sensor.get_option(option) if sensor.supports(option) else 0.0
    if before:
        sensor.set_option(option, 0.0)
    try:
        yield
    finally:
        if before:
            sensor.set_option(option, before)


def _wait_for_camera(reader: _FrameReader) -> None:
    while not reader.done.wait(0.05):
        if time.monotonic() - reader.last_frame > _CAMERA_TIMEOUT_SECONDS:
            raise CaptureError(
                f"the camera sent no frames for {_CAMERA_TIMEOUT_SECONDS:g} s; "
                "check its USB connection."
            )
