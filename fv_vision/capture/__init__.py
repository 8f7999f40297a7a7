"""Depth captures: what the camera recorded, from any source, as one :class:`Capture`.

A capture is a stack of depth frames of one stationary view plus what turns them into
metres (depth units, intrinsics), and, where the source has them, colour aligned to depth and
left infrared frames pixel-aligned with it (stake markers are found in the infrared, taken
with the emitter off where the source could). It comes from a compressed numpy archive
(``.npz``), a RealSense recording (ROS1 ``.bag`` or ROS2 ``.db3``), a folder of 16-bit depth
PNGs with an ``intrinsics.json`` (and an ``ir/`` folder of 8-bit infrared PNGs), or a
connected camera; :func:`load_capture` reads the first three, :func:`record_capture` the
last, and :func:`save_capture` writes ``.npz`` or ``.db3``.
pyrealsense2 is optional (``pip install 'framevision[realsense]'``) and imported only when a
recording or a camera is used.

Example: save a two-frame capture and read it back.

    >>> import tempfile
    >>> import numpy as np
    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=4, height=3, fx=2.0, fy=2.0, ppx=1.5, ppy=1.0)
    >>> capture = Capture(np.full((2, 3, 4), 1500, np.uint16), 0.001, cam)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     again = load_capture(save_capture(capture, Path(folder) / "scan.npz"))
    >>> again.frames, again.shape, float(again.depth_m(1)[0, 0])
    (2, (3, 4), 1.5)
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import CaptureError
from ..output import atomic_path, check_output_path
from ._capture import (
    ACCEPTED,
    Capture,
    check_has_depth,
    check_save_path,
    positive_int,
    suffix_text,
)
from ._capture import INTRINSICS_JSON as INTRINSICS_JSON
from ._capture import RECORDING_SUFFIXES as RECORDING_SUFFIXES
from ._capture import SAVE_SUFFIXES as SAVE_SUFFIXES
from ._npz import load_npz, write_npz
from ._png import load_png_folder
from ._realsense import import_realsense, load_recording, record_live, write_db3

__all__ = ["Capture", "load_capture", "save_capture", "record_capture"]


def load_capture(path: str | os.PathLike, *, max_frames: int | None = None) -> Capture:
    """Read a capture from a ``.npz``, a ``.bag``/``.db3`` recording or a folder of depth PNGs.

    path : the file or folder; the kind is chosen by the suffix (a folder is a PNG folder).
    max_frames : read at most this many depth frames (the first ones); all when None.
    Returns a :class:`Capture` with depth (N, H, W) uint16 in the source's depth units.
    Every depth frame of a recording is read (playback with real time off, one copy per
    frame number); its colour, when present, is aligned to depth; its left infrared stream
    (index 1, Y8 at the depth's size), when present, gives ``ir``: the frames whose metadata
    says the emitter was off where there are any, else every frame (see ``docs/capture.md``).
    With ``max_frames`` a recording also gives at most that many infrared frames.
    Raises :class:`~fv_vision.errors.CaptureError` naming the file and what was expected.

    Example:
        >>> load_capture("scan.txt")
        Traceback (most recent call last):
        ...
        fv_vision.errors.CaptureError: scan.txt: no such file or folder; expected ...
    """
    source = Path(path)
    limit = None if max_frames is None else positive_int(max_frames, "max_frames")
    if not source.exists():
        raise CaptureError(f"{source}: no such file or folder; expected {ACCEPTED}.")
    suffix = source.suffix.lower()
    if source.is_dir():
        capture = load_png_folder(source, limit)
    elif suffix == ".npz":
        capture = load_npz(source, limit)
    elif suffix in RECORDING_SUFFIXES:
        capture = load_recording(source, limit)
    else:
        raise CaptureError(
            f"{source}: unknown capture type {suffix_text(source)}; expected {ACCEPTED}."
        )
    check_has_depth(capture)
    return capture


def save_capture(capture: Capture, path: str | os.PathLike) -> Path:
    """Write ``capture`` to ``.npz`` (compressed numpy) or ``.db3`` (RealSense ROS2 recording).

    Both are written to a temporary name beside ``path`` and renamed when complete, so a
    reader never sees half a file. ``.db3`` needs pyrealsense2; it holds the depth stream,
    its depth units and intrinsics, the device name, the infrared frames (when the capture
    has them) as the left infrared stream and, when the capture has colour, one colour frame
    already aligned to depth. Recorded intrinsics and depth units are float32.
    Returns ``path`` as a :class:`~pathlib.Path`.

    Example:
        >>> import tempfile
        >>> import numpy as np
        >>> from fv_vision.camera import Intrinsics
        >>> cam = Intrinsics(width=2, height=2, fx=1.0, fy=1.0, ppx=0.5, ppy=0.5)
        >>> capture = Capture(np.ones((1, 2, 2), np.uint16), 0.001, cam)
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     save_capture(capture, Path(folder) / "one.npz").name
        'one.npz'
    """
    if not isinstance(capture, Capture):
        raise TypeError(f"save_capture expects a Capture, got {type(capture).__name__}.")
    out = check_save_path(path)
    if out.suffix.lower() == ".npz":
        with atomic_path(out) as tmp:
            write_npz(capture, tmp)
        return out
    rs = import_realsense(out)
    with atomic_path(out) as tmp:
        # The recorder refuses to write over a file, and atomic_path made an empty one.
        tmp.unlink()
        write_db3(rs, capture, tmp)
    return out


def record_capture(
    path: str | os.PathLike,
    *,
    frames: int = 30,
    width: int = 848,
    height: int = 480,
    fps: int = 30,
    color: bool | None = None,
    ir: bool = True,
) -> Capture:
    """Record ``frames`` depth frames from a connected RealSense and save them to ``path``.

    path : ``.npz`` or ``.db3`` (by suffix). width, height : depth image size, pixels.
    fps : frame rate. The first second of frames is dropped while auto-exposure settles.
    color : colour at the same size, aligned to depth: None records it when the camera offers
        it, True requires it, False leaves it out.
    ir : after the depth frames, switch the emitter off for a burst of left infrared frames
        and keep the last 5 emitter-off ones as ``ir`` (then switch it back); with False,
        no infrared. A camera that cannot stream infrared at this size records without it,
        with a :class:`~fv_vision.errors.FvWarning`.
    Returns the :class:`Capture` that was saved. With no camera connected, raises
    :class:`~fv_vision.errors.CaptureError`.

    Example:
        >>> record_capture("scan.txt")
        Traceback (most recent call last):
        ...
        fv_vision.errors.OutputError: scan.txt: cannot save a capture as '.txt'; expected ...
    """
    out = check_save_path(path)
    sizes = {"frames": frames, "width": width, "height": height, "fps": fps}
    for name, value in sizes.items():
        sizes[name] = positive_int(value, f"record_capture: {name}")
    if not (color is None or isinstance(color, bool)):
        raise CaptureError(
            f"record_capture: color is {color!r}; expected True, False or None (when the "
            "camera offers it)."
        )
    if not isinstance(ir, bool):
        raise CaptureError(f"record_capture: ir is {ir!r}; expected True or False.")
    check_output_path(out)
    rs = import_realsense(out)
    devices = rs.context().query_devices()
    if len(devices) == 0:
        raise CaptureError(
            "no RealSense camera is connected; plug one into a USB 3 port and try again."
        )
    capture = record_live(rs, devices[0], out, **sizes, color=color, ir=ir)
    check_has_depth(capture)
    save_capture(capture, out)
    return capture
