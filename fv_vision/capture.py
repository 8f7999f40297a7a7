"""Depth captures: what the camera recorded, from any source, as one :class:`Capture`.

A capture is a stack of depth frames of one stationary view plus what turns them into
metres (depth units, intrinsics). It comes from a compressed numpy archive (``.npz``), a
RealSense recording (ROS1 ``.bag`` or ROS2 ``.db3``), a folder of 16-bit depth PNGs with an
``intrinsics.json``, or a connected camera; :func:`load_capture` reads the first three,
:func:`record_capture` the last, and :func:`save_capture` writes ``.npz`` or ``.db3``.
pyrealsense2 is optional (``pip install 'framevision[realsense]'``) and imported only when a
recording or a camera is used.

Example: save a two-frame capture and read it back.

    >>> import tempfile
    >>> cam = Intrinsics(width=4, height=3, fx=2.0, fy=2.0, ppx=1.5, ppy=1.0)
    >>> capture = Capture(np.full((2, 3, 4), 1500, np.uint16), 0.001, cam)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     again = load_capture(save_capture(capture, Path(folder) / "scan.npz"))
    >>> again.frames, again.shape, float(again.depth_m(1)[0, 0])
    (2, (3, 4), 1.5)
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import re
import threading
import time
import warnings
import zipfile
from pathlib import Path

import cv2
import numpy as np

from .camera import DISTORTION_MODELS, Intrinsics
from .errors import CaptureError, FvWarning, OutputError
from .output import atomic_path, check_output_path

__all__ = ["Capture", "load_capture", "save_capture", "record_capture"]

RECORDING_SUFFIXES = (".bag", ".db3")
SAVE_SUFFIXES = (".npz", ".db3")
INTRINSICS_JSON = "intrinsics.json"
_ACCEPTED = ".npz, .bag, .db3, or a folder of 16-bit depth PNGs with intrinsics.json"
_INSTALL = "pip install 'framevision[realsense]'"
# Playback with real time off runs as fast as the callbacks; a recording that sends nothing
# for this long has ended even if its end-of-file status never arrived.
_STALL_SECONDS = 5.0
_QUIET_SECONDS = 0.1
_CAMERA_TIMEOUT_MS = 5000


@dataclasses.dataclass(frozen=True, eq=False)
class Capture:
    """N depth frames of one stationary view, with what is needed to turn them into metres.

    depth : (N, H, W) uint16, raw depth units, 0 = no data.
    depth_scale : metres per depth unit (0.001 for D4xx).
    intrinsics : the depth stream's :class:`~fv_vision.camera.Intrinsics` (size W x H).
    color : optional (H, W, 3) uint8 RGB, aligned to depth.
    timestamps : optional (N,) float64, milliseconds.
    device : the camera's name when known (``"Intel RealSense D435"``), which sets the noise model.
    source : where it came from (a path), for messages.
    """

    depth: np.ndarray
    depth_scale: float
    intrinsics: Intrinsics
    color: np.ndarray | None = None
    timestamps: np.ndarray | None = None
    device: str | None = None
    source: str = ""

    def __post_init__(self) -> None:
        name = self.source or "capture"
        depth = self.depth
        if not isinstance(depth, np.ndarray) or depth.dtype != np.uint16 or depth.ndim != 3:
            got = getattr(depth, "dtype", type(depth).__name__)
            shape = getattr(depth, "shape", "?")
            raise CaptureError(f"{name}: depth is {got} {shape}; expected uint16 (N, H, W).")
        if depth.shape[0] == 0:
            raise CaptureError(f"{name}: the capture has no depth frames.")
        if not (np.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise CaptureError(
                f"{name}: depth_scale is {self.depth_scale}; expected metres per unit > 0."
            )
        if depth.shape[1:] != self.intrinsics.shape:
            raise CaptureError(
                f"{name}: depth images are {depth.shape[2]}x{depth.shape[1]} but the intrinsics "
                f"are for {self.intrinsics.width}x{self.intrinsics.height}."
            )
        cam = self.intrinsics
        # A principal point off the image means intrinsics of another resolution (a 1280x720
        # calibration on 640x480 frames): every deprojected point would be wrong.
        if not (0.0 <= cam.ppx <= cam.width and 0.0 <= cam.ppy <= cam.height):
            raise CaptureError(
                f"{name}: the principal point ({cam.ppx}, {cam.ppy}) lies outside the "
                f"{cam.width}x{cam.height} images; expected intrinsics for this image size."
            )
        if self.color is not None and (
            self.color.dtype != np.uint8 or self.color.shape != (*depth.shape[1:], 3)
        ):
            raise CaptureError(
                f"{name}: color is {self.color.dtype} {self.color.shape}; expected uint8 "
                f"{(*depth.shape[1:], 3)} aligned to depth."
            )
        if self.timestamps is not None and np.shape(self.timestamps) != (depth.shape[0],):
            raise CaptureError(
                f"{name}: timestamps have shape {np.shape(self.timestamps)}; expected "
                f"({depth.shape[0]},), one per depth frame."
            )

    @property
    def frames(self) -> int:
        return int(self.depth.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return self.intrinsics.shape

    def depth_m(self, index: int = 0) -> np.ndarray:
        """Frame ``index`` in metres: (H, W) float64, NaN where no data."""
        frame = self.depth[index].astype(np.float64) * self.depth_scale
        frame[self.depth[index] == 0] = np.nan
        return frame


def load_capture(path: str | os.PathLike, *, max_frames: int | None = None) -> Capture:
    """Read a capture from a ``.npz``, a ``.bag``/``.db3`` recording or a folder of depth PNGs.

    path : the file or folder; the kind is chosen by the suffix (a folder is a PNG folder).
    max_frames : read at most this many depth frames (the first ones); all when None.
    Returns a :class:`Capture` with depth (N, H, W) uint16 in the source's depth units.
    Every depth frame of a recording is read (playback with real time off, one copy per
    frame number); its colour, when present, is aligned to depth (see ``docs/capture.md``).
    Raises :class:`~fv_vision.errors.CaptureError` naming the file and what was expected.

    Example:
        >>> load_capture("scan.txt")
        Traceback (most recent call last):
        ...
        fv_vision.errors.CaptureError: scan.txt: no such file or folder; expected ...
    """
    source = Path(path)
    limit = None if max_frames is None else _positive_int(max_frames, "max_frames")
    if not source.exists():
        raise CaptureError(f"{source}: no such file or folder; expected {_ACCEPTED}.")
    suffix = source.suffix.lower()
    if source.is_dir():
        capture = _load_png_folder(source, limit)
    elif suffix == ".npz":
        capture = _load_npz(source, limit)
    elif suffix in RECORDING_SUFFIXES:
        capture = _load_recording(source, limit)
    else:
        raise CaptureError(
            f"{source}: unknown capture type {_suffix_text(source)}; expected {_ACCEPTED}."
        )
    _check_has_depth(capture)
    return capture


def save_capture(capture: Capture, path: str | os.PathLike) -> Path:
    """Write ``capture`` to ``.npz`` (compressed numpy) or ``.db3`` (RealSense ROS2 recording).

    Both are written to a temporary name beside ``path`` and renamed when complete, so a
    reader never sees half a file. ``.db3`` needs pyrealsense2; it holds the depth stream,
    its depth units and intrinsics, the device name and, when the capture has colour, one
    colour frame already aligned to depth. Recorded intrinsics and depth units are float32.
    Returns ``path`` as a :class:`~pathlib.Path`.

    Example:
        >>> import tempfile
        >>> cam = Intrinsics(width=2, height=2, fx=1.0, fy=1.0, ppx=0.5, ppy=0.5)
        >>> capture = Capture(np.ones((1, 2, 2), np.uint16), 0.001, cam)
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     save_capture(capture, Path(folder) / "one.npz").name
        'one.npz'
    """
    if not isinstance(capture, Capture):
        raise TypeError(f"save_capture expects a Capture, got {type(capture).__name__}.")
    out = _check_save_path(path)
    if out.suffix.lower() == ".npz":
        with atomic_path(out) as tmp:
            _write_npz(capture, tmp)
        return out
    rs = _import_realsense(out)
    with atomic_path(out) as tmp:
        # The recorder refuses to write over a file, and atomic_path made an empty one.
        tmp.unlink()
        _write_db3(rs, capture, tmp)
    return out


def record_capture(
    path: str | os.PathLike,
    *,
    frames: int = 30,
    width: int = 848,
    height: int = 480,
    fps: int = 30,
) -> Capture:
    """Record ``frames`` depth frames from a connected RealSense and save them to ``path``.

    path : ``.npz`` or ``.db3`` (by suffix). width, height : depth image size, pixels.
    fps : frame rate. Colour is recorded at the same size when the camera offers it and
    aligned to depth. The first second of frames is dropped while auto-exposure settles.
    Returns the :class:`Capture` that was saved. With no camera connected, raises
    :class:`~fv_vision.errors.CaptureError`.

    Example:
        >>> record_capture("scan.txt")
        Traceback (most recent call last):
        ...
        fv_vision.errors.OutputError: scan.txt: cannot save a capture as '.txt'; expected ...
    """
    out = _check_save_path(path)
    sizes = {"frames": frames, "width": width, "height": height, "fps": fps}
    for name, value in sizes.items():
        sizes[name] = _positive_int(value, f"record_capture: {name}")
    check_output_path(out)
    rs = _import_realsense(out)
    if len(rs.context().query_devices()) == 0:
        raise CaptureError(
            "no RealSense camera is connected; plug one into a USB 3 port and try again."
        )
    capture = _record_live(rs, out, **sizes)
    _check_has_depth(capture)
    save_capture(capture, out)
    return capture


# --- shared checks -------------------------------------------------------------------------


def _positive_int(value: object, name: str) -> int:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
        raise CaptureError(f"{name} is {value!r}; expected a positive integer.")
    return int(value)


def _suffix_text(path: Path) -> str:
    return repr(path.suffix) if path.suffix else "a name without suffix"


def _check_save_path(path: str | os.PathLike) -> Path:
    out = Path(path)
    if out.suffix.lower() not in SAVE_SUFFIXES:
        raise OutputError(
            f"{out}: cannot save a capture as {_suffix_text(out)}; expected .npz or .db3."
        )
    return out


def _check_has_depth(capture: Capture) -> None:
    if not capture.depth.any():
        raise CaptureError(
            f"{capture.source or 'capture'}: every depth value is 0 (no data in any frame); "
            "expected a capture with measured depth."
        )


def _intrinsics(name: object, **fields) -> Intrinsics:
    try:
        return Intrinsics(**fields)
    except CaptureError as error:
        raise CaptureError(f"{name}: {error}") from None


# --- .npz ------------------------------------------------------------------------------------


def _load_npz(path: Path, limit: int | None) -> Capture:
    try:
        with np.load(path, allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise ValueError("not an archive")
            arrays = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, AttributeError):
        # np.load gives a bare array (no context manager: TypeError) for an .npy renamed .npz.
        raise CaptureError(
            f"{path}: cannot be read as a numpy .npz archive; expected {_ACCEPTED}."
        ) from None
    depth = _npz_array(arrays, path, "depth", "uint16 (N, H, W)")
    if depth.dtype != np.uint16 or depth.ndim not in (2, 3):
        raise CaptureError(
            f"{path}: key 'depth' is {depth.dtype} {depth.shape}; expected uint16 (N, H, W)."
        )
    if depth.ndim == 2:
        depth = depth[np.newaxis]
    scalars = {
        key: _npz_scalar(arrays, path, key) for key in ("depth_scale", "fx", "fy", "ppx", "ppy")
    }
    coeffs = (0.0,) * 5
    if "coeffs" in arrays:
        coeffs = tuple(_npz_numeric(arrays, path, "coeffs", (5,), "float64 (5,)"))
    model = _npz_text(arrays, path, "model")
    if model is None:
        model = "brown_conrady" if any(coeffs) else "none"
    height, width = depth.shape[1:]
    cam = _intrinsics(
        path, width=width, height=height, model=model, coeffs=coeffs,
        **{key: scalars[key] for key in ("fx", "fy", "ppx", "ppy")},
    )  # fmt: skip
    color = None
    if "color" in arrays:
        color = arrays["color"]
        if color.dtype != np.uint8 or color.shape != (height, width, 3):
            raise CaptureError(
                f"{path}: key 'color' is {color.dtype} {color.shape}; expected uint8 "
                f"{(height, width, 3)} aligned to depth."
            )
    timestamps = None
    if "timestamps" in arrays:
        timestamps = _npz_numeric(
            arrays, path, "timestamps", (depth.shape[0],), f"float64 ({depth.shape[0]},)"
        )
    frames = slice(0, limit)
    return Capture(
        depth=np.ascontiguousarray(depth[frames]),
        depth_scale=scalars["depth_scale"],
        intrinsics=cam,
        color=color,
        timestamps=None if timestamps is None else timestamps[frames],
        device=_npz_text(arrays, path, "device"),
        source=str(path),
    )


def _npz_array(arrays: dict, path: Path, key: str, expected: str) -> np.ndarray:
    if key not in arrays:
        raise CaptureError(f"{path}: key {key!r} is missing; expected {expected}.")
    return arrays[key]


def _npz_numeric(arrays: dict, path: Path, key: str, shape: tuple, expected: str) -> np.ndarray:
    value = _npz_array(arrays, path, key, expected)
    if value.dtype.kind not in "fiu" or value.shape != shape or not np.all(np.isfinite(value)):
        raise CaptureError(
            f"{path}: key {key!r} is {value.dtype} {value.shape}; expected finite {expected}."
        )
    return value.astype(np.float64)


def _npz_scalar(arrays: dict, path: Path, key: str) -> float:
    return float(_npz_numeric(arrays, path, key, (), "float64 scalar"))


def _npz_text(arrays: dict, path: Path, key: str) -> str | None:
    if key not in arrays:
        return None
    value = arrays[key]
    if value.dtype.kind != "U" or value.shape != ():
        raise CaptureError(
            f"{path}: key {key!r} is {value.dtype} {value.shape}; expected a text scalar."
        )
    return str(value)


def _write_npz(capture: Capture, tmp: Path) -> None:
    cam = capture.intrinsics
    arrays = {
        "depth": capture.depth,
        "depth_scale": np.float64(capture.depth_scale),
        "fx": np.float64(cam.fx),
        "fy": np.float64(cam.fy),
        "ppx": np.float64(cam.ppx),
        "ppy": np.float64(cam.ppy),
        "coeffs": np.asarray(cam.coeffs, np.float64),
        "model": np.str_(cam.model),
    }
    if capture.color is not None:
        arrays["color"] = capture.color
    if capture.timestamps is not None:
        arrays["timestamps"] = np.asarray(capture.timestamps, np.float64)
    if capture.device is not None:
        arrays["device"] = np.str_(capture.device)
    with open(tmp, "wb") as stream:
        np.savez_compressed(stream, **arrays)


# --- PNG folder --------------------------------------------------------------------------------


def _load_png_folder(folder: Path, limit: int | None) -> Capture:
    meta = _read_intrinsics_json(folder / INTRINSICS_JSON)
    pngs = sorted((p for p in folder.iterdir() if p.suffix.lower() == ".png"), key=_natural_key)
    if not pngs:
        raise CaptureError(f"{folder}: the folder has no .png files; expected 16-bit depth PNGs.")
    frames = [_read_depth_png(png) for png in pngs[:limit]]
    first = frames[0].shape
    for png, frame in zip(pngs, frames, strict=False):
        if frame.shape != first:
            raise CaptureError(
                f"{png}: the image is {frame.shape[1]}x{frame.shape[0]} but {pngs[0].name} is "
                f"{first[1]}x{first[0]}; expected depth PNGs of one size."
            )
    height, width = first
    declared = (meta.get("width", width), meta.get("height", height))
    if declared != (width, height):
        raise CaptureError(
            f"{folder / INTRINSICS_JSON}: the intrinsics are for {declared[0]}x{declared[1]} but "
            f"the PNGs are {width}x{height}; expected intrinsics for this image size."
        )
    coeffs = tuple(meta.get("coeffs", (0.0,) * 5))
    cam = _intrinsics(
        folder / INTRINSICS_JSON, width=width, height=height,
        fx=meta["fx"], fy=meta["fy"], ppx=meta["ppx"], ppy=meta["ppy"],
        model=meta.get("model", "brown_conrady" if any(coeffs) else "none"), coeffs=coeffs,
    )  # fmt: skip
    return Capture(
        depth=np.stack(frames),
        depth_scale=meta["depth_scale"],
        intrinsics=cam,
        device=meta.get("device"),
        source=str(folder),
    )


def _read_intrinsics_json(path: Path) -> dict:
    if not path.is_file():
        raise CaptureError(
            f"{path.parent}: the folder has no {INTRINSICS_JSON}; expected one with fx, fy, ppx, "
            "ppy and depth_scale beside the depth PNGs."
        )
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CaptureError(f"{path}: cannot be read as JSON ({error}).") from None
    if not isinstance(meta, dict):
        raise CaptureError(f"{path}: expected a JSON object with fx, fy, ppx, ppy and depth_scale.")
    for key in ("fx", "fy", "ppx", "ppy", "depth_scale"):
        if not _is_number(meta.get(key)):
            raise CaptureError(f"{path}: {key!r} is {meta.get(key)!r}; expected a number.")
        meta[key] = float(meta[key])
    for key in ("width", "height"):
        if key in meta and not (isinstance(meta[key], int) and not isinstance(meta[key], bool)):
            raise CaptureError(f"{path}: {key!r} is {meta[key]!r}; expected an integer (pixels).")
    coeffs = meta.get("coeffs", [0.0] * 5)
    if not (isinstance(coeffs, list) and len(coeffs) == 5 and all(map(_is_number, coeffs))):
        raise CaptureError(f"{path}: 'coeffs' is {coeffs!r}; expected a list of 5 numbers.")
    for key in ("model", "device"):
        if key in meta and not isinstance(meta[key], str):
            raise CaptureError(f"{path}: {key!r} is {meta[key]!r}; expected text.")
    return meta


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)


def _natural_key(path: Path) -> list:
    # Numbers in names compare as numbers, so frame_2.png comes before frame_10.png.
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _read_depth_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CaptureError(f"{path}: cannot be read as a PNG image; expected a 16-bit depth PNG.")
    if image.dtype != np.uint16 or image.ndim != 2:
        channels = 1 if image.ndim == 2 else image.shape[2]
        bits = image.dtype.itemsize * 8
        raise CaptureError(
            f"{path}: the image is {bits}-bit with {channels} channel(s); expected a 16-bit "
            "single-channel depth PNG."
        )
    return image


# --- RealSense recordings and cameras ------------------------------------------------------------


def _import_realsense(name: object):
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


def _load_recording(path: Path, limit: int | None) -> Capture:
    rs = _import_realsense(path)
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
    return _intrinsics(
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


def _write_db3(rs, capture: Capture, tmp: Path) -> None:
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


def _record_live(rs, out: Path, *, frames: int, width: int, height: int, fps: int) -> Capture:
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
