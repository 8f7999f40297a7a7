"""RealSense recordings (``.bag``, ``.db3``) played back and written, and live cameras.

pyrealsense2 is imported by :func:`import_realsense` when one of these is used, never when
the package is imported; every function here takes the module as ``rs``.
"""

from __future__ import annotations

import gc
import threading
import time
import warnings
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
_CAMERA_TIMEOUT_MS = 5000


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


class _FrameReader:
    """Collects depth frames and the first colour frame from RealSense frame callbacks, which
    may come from a playback thread. With ``dedupe`` a frame number is kept once (a playback
    can hand a frame out twice); a live camera's frames are all kept."""

    def __init__(
        self, rs, depth_uid: int, color_uid: int | None, limit: int | None, *, dedupe: bool
    ) -> None:
        self._rs = rs
        self._dedupe = dedupe
        self._depth_uid = depth_uid
        self._color_uid = color_uid
        self._limit = limit
        self._lock = threading.Lock()
        self.depth: dict[int, tuple[np.ndarray, float]] = {}
        self.color: tuple[np.ndarray, float, object] | None = None
        self.full = threading.Event()
        self.last_frame = time.monotonic()

    def on_frame(self, frame) -> None:
        uid = frame.get_profile().unique_id()
        with self._lock:
            self.last_frame = time.monotonic()
            if uid == self._depth_uid and not self.full.is_set():
                number = frame.get_frame_number() if self._dedupe else len(self.depth)
                if number not in self.depth:
                    self.depth[number] = (
                        np.asanyarray(frame.get_data()).copy(),
                        frame.get_timestamp(),
                    )
                if self._limit is not None and len(self.depth) >= self._limit:
                    self.full.set()
            elif uid == self._color_uid and self.color is None:
                rgb = _to_rgb(self._rs, frame)
                if rgb is not None:
                    self.color = (rgb, frame.get_timestamp(), frame.get_profile())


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


def load_recording(path: Path, limit: int | None) -> Capture:
    rs = import_realsense(path)
    try:
        device = rs.context().load_device(str(path))
    except RuntimeError as error:
        raise CaptureError(
            f"{path}: cannot be read as a RealSense recording ({_rs_message(error)})."
        ) from None
    sensors, depth_profile, color_profile, depth_scale = _recorded_streams(rs, device, path)
    reader = _FrameReader(
        rs,
        depth_profile.unique_id(),
        color_profile and color_profile.unique_id(),
        limit,
        dedupe=True,
    )
    try:
        _play(rs, device.as_playback(), sensors, reader)
    except RuntimeError as error:
        raise CaptureError(f"{path}: the playback failed ({_rs_message(error)}).") from None
    if not reader.depth:
        raise CaptureError(
            f"{path}: the recording's depth stream has no frames; expected depth frames."
        )
    name = device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else None
    return _assemble(rs, reader, depth_profile, color_profile, depth_scale, name, str(path))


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
    for sensor, profiles in sensors:
        sensor.open(profiles)
    for sensor, _ in sensors:
        sensor.start(reader.on_frame)
    playback.resume()
    try:
        while not (ended.wait(0.05) or reader.full.is_set()):
            if time.monotonic() - reader.last_frame > _STALL_SECONDS:
                break
        # "stopped" comes when the file is read, while sensors may still be handing out frames.
        while not reader.full.is_set() and time.monotonic() - reader.last_frame < _QUIET_SECONDS:
            time.sleep(0.02)
    finally:
        for sensor, _ in sensors:
            sensor.stop()
            sensor.close()


def _recorded_streams(rs, device, path: Path):
    """The sensors to start with their profiles, the depth and colour profiles, depth units."""
    sensors, depth_profile, color_profile, depth_scale = [], None, None, None
    for sensor in device.query_sensors():
        wanted = []
        for profile in sensor.get_stream_profiles():
            kind = profile.stream_type()
            if (
                kind == rs.stream.depth
                and profile.format() == rs.format.z16
                and depth_profile is None
            ):
                depth_profile = profile
                depth_scale = sensor.as_depth_sensor().get_depth_scale()
                wanted.append(profile)
            elif kind == rs.stream.color and color_profile is None:
                color_profile = profile
                wanted.append(profile)
        if wanted:
            sensors.append((sensor, wanted))
    if depth_profile is None:
        raise CaptureError(
            f"{path}: the recording has no depth stream; expected a Z16 depth stream."
        )
    return sensors, depth_profile, color_profile, depth_scale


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
    rs, reader: _FrameReader, depth_profile, color_profile, depth_scale, device, source
) -> Capture:
    numbers = list(reader.depth)
    depth = np.stack([reader.depth[n][0] for n in numbers])
    timestamps = np.array([reader.depth[n][1] for n in numbers], np.float64)
    cam = _rs_intrinsics(rs, depth_profile, source)
    color = None
    if reader.color is not None:
        color = _aligned_color(
            rs, reader, depth_profile, cam, depth, timestamps, depth_scale, source
        )
    return Capture(
        depth=depth,
        depth_scale=_float32(depth_scale),
        intrinsics=cam,
        color=color,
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
    device = rs.software_device()
    if capture.device:
        device.register_info(rs.camera_info.name, capture.device)
    depth_sensor = device.add_sensor("Stereo Module")
    depth_profile = depth_sensor.add_video_stream(
        _video_stream(rs, rs.stream.depth, rs.format.z16, 2, cam, fps, 0)
    )
    depth_sensor.add_read_only_option(rs.option.depth_units, float(capture.depth_scale))
    color_sensor = color_profile = None
    if capture.color is not None:
        color_sensor = device.add_sensor("RGB Camera")
        color_profile = color_sensor.add_video_stream(
            _video_stream(rs, rs.stream.color, rs.format.rgb8, 3, cam, fps, 1)
        )
        identity = rs.extrinsics()
        identity.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        identity.translation = [0.0, 0.0, 0.0]
        depth_profile.register_extrinsics_to(color_profile, identity)
    # The recorder must wrap the device after its streams and options exist, or it records none.
    recorder = rs.recorder(str(tmp), device)
    started = [(depth_sensor, depth_profile)] + (
        [(color_sensor, color_profile)] if color_sensor else []
    )
    for sensor, profile in started:
        sensor.open(profile)
        sensor.start(rs.frame_queue(capture.frames + 1))
    times = (
        capture.timestamps
        if capture.timestamps is not None
        else np.arange(capture.frames) * 1000.0 / fps
    )
    t0 = time.monotonic()
    for index in range(capture.frames):
        # Recorded frame times are arrival times, so frames go in at the real frame interval.
        time.sleep(max(0.0, t0 + index / fps - time.monotonic()))
        depth_sensor.on_video_frame(
            _software_frame(
                rs, capture.depth[index], 2, times[index], index, depth_profile, capture.depth_scale
            )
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


def _frame_rate(timestamps: np.ndarray | None) -> int:
    if timestamps is None or len(timestamps) < 2:
        return 30
    interval = float(np.median(np.diff(timestamps)))
    return int(np.clip(round(1000.0 / interval), 1, 90)) if interval > 0 else 30


def _video_stream(rs, kind, fmt, bpp: int, cam: Intrinsics, fps: int, uid: int):
    intr = rs.intrinsics()
    intr.width, intr.height = cam.width, cam.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = cam.fx, cam.fy, cam.ppx, cam.ppy
    intr.model = getattr(rs.distortion, cam.model)
    intr.coeffs = list(cam.coeffs)
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = kind, 0, uid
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


def record_live(rs, out: Path, *, frames: int, width: int, height: int, fps: int) -> Capture:
    pipeline = rs.pipeline()
    profile = _start_camera(rs, pipeline, width, height, fps)
    try:
        streams = {s.stream_type(): s for s in profile.get_streams()}
        depth_profile, color_profile = streams[rs.stream.depth], streams.get(rs.stream.color)
        reader = _FrameReader(
            rs,
            depth_profile.unique_id(),
            color_profile and color_profile.unique_id(),
            frames,
            dedupe=False,
        )
        for _ in range(fps):
            _next_frameset(rs, pipeline)
        while not reader.full.is_set():
            frameset = _next_frameset(rs, pipeline)
            for frame in frameset:
                reader.on_frame(frame)
        device = profile.get_device()
        depth_scale = device.first_depth_sensor().get_depth_scale()
        name = (
            device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else None
        )
    finally:
        pipeline.stop()
    return _assemble(rs, reader, depth_profile, color_profile, depth_scale, name, str(out))


def _start_camera(rs, pipeline, width: int, height: int, fps: int):
    error = None
    for with_color in (True, False):
        config = rs.config()
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        if with_color:
            config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        try:
            return pipeline.start(config)
        except RuntimeError as caught:
            error = caught
    raise CaptureError(
        f"the camera cannot stream {width}x{height} depth at {fps} fps ({_rs_message(error)}); "
        "try another --width/--height/--fps."
    )


def _next_frameset(rs, pipeline):
    ok, frameset = pipeline.try_wait_for_frames(_CAMERA_TIMEOUT_MS)
    if not ok:
        raise CaptureError(
            f"the camera sent no frames for {_CAMERA_TIMEOUT_MS // 1000} s; "
            "check its USB connection."
        )
    return frameset
