"""Reading a simulation's input files: the camera pose (``POSE.json``) and the moves
(``DEV.json``), each checked field by field.

Every refusal is one sentence naming the file and the field. Sizes are bounded so that a
typo cannot ask for more memory than a real capture takes: an image at most
:data:`MAX_WIDTH` x :data:`MAX_HEIGHT` pixels and at most :data:`MAX_FRAMES` frames.

Example: a pose that asks for a billion frames.

    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "pose.json"
    >>> _ = path.write_text('{"eye": [0, -2, 1], "target": [0, 0, 1], "frames": 1000000000}')
    >>> read_camera(path)
    Traceback (most recent call last):
    ...
    fv_vision.errors.FvError: ...pose.json: field 'frames' is 1000000000; expected at most 300 frames (10 s at 30 fps).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fv_vision.errors import FvError
from fv_vision.sim import MAX_FRAMES
from fv_vision.transforms import check_transform

from .checks import is_number
from .moves import Move
from .pose import CameraPose, look_at

__all__ = ["read_camera", "read_moves", "MAX_WIDTH", "MAX_HEIGHT", "MAX_FRAMES"]

#: The widest image a pose may ask for, pixels: the D4xx's largest depth stream is 1280 wide.
MAX_WIDTH = 1280
#: The tallest image a pose may ask for, pixels: the D4xx's tallest stream (infrared) is 800.
MAX_HEIGHT = 800

_POSE_FIELDS = {
    "matrix",
    "eye",
    "target",
    "up",
    "width",
    "height",
    "frames",
    "seed",
    "noise",
    "background",
    "stake_radius",
}
# (field, smallest, largest or None, what the largest is).
_COUNTS = (
    ("width", 2, MAX_WIDTH, f"{MAX_WIDTH} pixels, the widest D4xx depth stream"),
    ("height", 2, MAX_HEIGHT, f"{MAX_HEIGHT} pixels, the tallest D4xx stream"),
    ("frames", 1, MAX_FRAMES, f"{MAX_FRAMES} frames (10 s at 30 fps)"),
    ("seed", 0, None, ""),
)


def read_camera(path: str | os.PathLike) -> CameraPose:
    """A camera pose JSON: ``{"matrix": 4x4 camera -> project}`` or ``{"eye": [x, y, z],
    "target": [x, y, z], "up": [0, 0, 1]}`` (project frame, metres), with optional
    ``width``, ``height`` (848 x 480; at most 1280 x 800), ``frames`` (30; at most 300),
    ``seed`` (0), ``noise`` (true), ``background`` (1.0 m, or null) and ``stake_radius``
    (0.03 m). Errors name the file and the field.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "pose.json"
        >>> _ = path.write_text('{"eye": [0, -2, 1], "target": [0, 0, 1], "width": 424, '
        ...                     '"height": 240}')
        >>> pose = read_camera(path)
        >>> pose.matrix[:3, 2].round(6).tolist(), pose.width     # the camera looks along +y
        ([0.0, 1.0, 0.0], 424)
    """
    source = Path(path)
    data = _read_json(source, "camera pose")
    _no_unknown(data, _POSE_FIELDS, source)
    return CameraPose(_pose_matrix(data, source), **_pose_options(data, source))


def _pose_matrix(data: dict, source: Path) -> np.ndarray:
    if "matrix" in data:
        if "eye" in data or "target" in data:
            raise FvError(f"{source}: give either 'matrix' or 'eye' and 'target', not both.")
        matrix = _numbers(data["matrix"], (4, 4), source, "matrix")
        check_transform(matrix, name=f"{source}: field matrix is not rigid")
        return matrix
    if "eye" in data and "target" in data:
        eye = _numbers(data["eye"], (3,), source, "eye")
        target = _numbers(data["target"], (3,), source, "target")
        up = _numbers(data.get("up", [0, 0, 1]), (3,), source, "up")
        try:
            return look_at(eye, target, up=up)
        except FvError as error:
            raise FvError(f"{source}: {error}") from None
    raise FvError(
        f"{source}: expected a field 'matrix' (4x4 camera -> project) or 'eye' and "
        "'target' (metres, project frame)."
    )


def _pose_options(data: dict, source: Path) -> dict:
    options = {}
    for field, low, high, largest in _COUNTS:
        if field in data:
            value = data[field]
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise FvError(
                    f"{source}: field {field!r} is {value!r}; expected an integer >= {low}."
                )
            if high is not None and value > high:
                raise FvError(f"{source}: field {field!r} is {value}; expected at most {largest}.")
            options[field] = value
    if "noise" in data:
        if not isinstance(data["noise"], bool):
            raise FvError(f"{source}: field 'noise' is {data['noise']!r}; expected true or false.")
        options["noise"] = data["noise"]
    if "background" in data:
        value = data["background"]
        if value is not None and not (is_number(value) and value > 0):
            raise FvError(
                f"{source}: field 'background' is {value!r}; expected metres > 0 or null."
            )
        options["background"] = value
    if "stake_radius" in data:
        value = data["stake_radius"]
        if not (is_number(value) and value > 0):
            raise FvError(f"{source}: field 'stake_radius' is {value!r}; expected metres > 0.")
        options["stake_radius"] = value
    return options


def read_moves(path: str | os.PathLike) -> tuple[Move, ...]:
    """The moves of a deviation JSON, ``{"moves": [{"element": GUID, "shift": [dx, dy, dz],
    "rotate_deg": a, "axis": [ax, ay, az]}, ...]}`` (metres, degrees, project frame; shift,
    rotate_deg and axis optional). Errors name the file, the move and the field.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "dev.json"
        >>> _ = path.write_text('{"moves": [{"element": "abc", "shift": [0.01, 0, 0]}]}')
        >>> [(move.element, move.shift.tolist()) for move in read_moves(path)]
        [('abc', [0.01, 0.0, 0.0])]
    """
    source = Path(path)
    data = _read_json(source, "deviation")
    _no_unknown(data, {"moves"}, source)
    moves = data.get("moves")
    if not isinstance(moves, list):
        raise FvError(
            f"{source}: field 'moves' is missing or not a list; expected a list of moves."
        )
    return tuple(_move(entry, f"moves[{index}]", source) for index, entry in enumerate(moves))


def _move(entry, label: str, source: Path) -> Move:
    if not isinstance(entry, dict):
        raise FvError(f'{source}: {label} is not an object; expected {{"element": GUID, ...}}.')
    _no_unknown(entry, {"element", "shift", "rotate_deg", "axis"}, source, label)
    if not isinstance(entry.get("element"), str) or not entry["element"]:
        raise FvError(f"{source}: {label} field 'element' is missing; expected a GlobalId.")
    shift = _numbers(entry.get("shift", [0, 0, 0]), (3,), source, f"{label} field 'shift'")
    angle = entry.get("rotate_deg", 0.0)
    if not is_number(angle):
        raise FvError(f"{source}: {label} field 'rotate_deg' is {angle!r}; expected degrees.")
    axis = None
    if entry.get("axis") is not None:
        axis = _numbers(entry["axis"], (3,), source, f"{label} field 'axis'")
        if not np.linalg.norm(axis) > 0:
            raise FvError(f"{source}: {label} field 'axis' is zero; expected a direction.")
    return Move(entry["element"], shift=shift, rotate_deg=float(angle), axis=axis)


def _read_json(source: Path, what: str) -> dict:
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except OSError as error:
        raise FvError(f"{source}: cannot read the {what} file ({error.strerror}).") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise FvError(f"{source}: not valid JSON ({error}); expected a {what} object.") from None
    if not isinstance(data, dict):
        raise FvError(f"{source}: holds a {type(data).__name__}; expected a {what} object.")
    return data


def _no_unknown(data: Mapping, known: set, source: Path, label: str = "") -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        where = f"{label} " if label else ""
        raise FvError(
            f"{source}: {where}field {unknown[0]!r} is unknown; expected one of "
            f"{', '.join(sorted(known))}."
        )


def _numbers(value, shape: tuple, source: Path, field: str) -> np.ndarray:
    name = field if field.startswith("moves[") else f"field {field!r}"
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape != shape or not np.isfinite(array).all() or _has_bool(value):
        expected = "a 4x4 list of numbers" if shape == (4, 4) else f"{shape[0]} numbers"
        raise FvError(f"{source}: {name} is {value!r}; expected {expected}.")
    return array


def _has_bool(value) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, list) and any(_has_bool(item) for item in value)
