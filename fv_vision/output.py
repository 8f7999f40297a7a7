"""Output files written whole or not at all, never over an input.

Every file FrameVision writes (IFC, reports, captures, overlays, renders) goes through this
module: the path is checked first (its folder exists, it is not a folder, it is none of the
run's inputs), the content is written to a temporary file of this run's own beside it, and
that file replaces the output only when it is complete. A command that writes several files
uses :func:`all_or_nothing`, so a failure part-way leaves none of them half-done or stale.
Only the temporary files this run created are ever removed.

Example: two outputs, the second fails; neither appears.

    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> try:
    ...     with all_or_nothing([folder / "a.json", folder / "b.json"]) as (a, b):
    ...         _ = a.write_text("{}")
    ...         raise OutputError("b.json: the writer failed.")
    ... except OutputError as error:
    ...     print(error)
    b.json: the writer failed.
    >>> sorted(p.name for p in folder.iterdir())
    []
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import OutputError

__all__ = [
    "check_output_path",
    "check_output_paths",
    "atomic_path",
    "all_or_nothing",
    "write_json_arrays",
    "write_text",
    "write_json",
]


def check_output_path(path: str | os.PathLike, *, inputs: Iterable = ()) -> Path:
    """``path`` as a Path, after checking it can be written as a new file.

    Refused (:class:`OutputError`): a path that ends in a separator or names a folder, a
    missing folder, and a path that is one of ``inputs`` (the run's input files).
    """
    text = os.fspath(path)
    out = Path(text)
    if not text or text.endswith((os.sep, "/")) or out.is_dir():
        raise OutputError(
            f"{text or repr(text)}: is a folder; expected the path of a file to write."
        )
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{out}: the output folder {folder} does not exist.")
    for source in inputs:
        if source is not None and out.resolve() == Path(source).resolve():
            raise OutputError(
                f"{out}: the output would overwrite an input file; choose another path."
            )
    return out


def check_output_paths(paths: Iterable, *, inputs: Iterable = ()) -> list[Path]:
    """:func:`check_output_path` for each of several outputs, which must also differ."""
    inputs = tuple(inputs)
    outs = [check_output_path(p, inputs=inputs) for p in paths]
    if len({o.resolve() for o in outs}) < len(outs):
        raise OutputError(f"{', '.join(map(str, outs))}: the outputs must be different files.")
    return outs


def _temporary(out: Path) -> Path:
    """A new empty file of this run's beside ``out``, with its suffix and the permissions any
    new file would get (writers such as OpenCV and numpy choose the format by suffix)."""
    try:
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix, dir=out.parent)
    except OSError as error:
        raise OutputError(f"{out}: cannot write there ({error.strerror}).") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


@contextlib.contextmanager
def all_or_nothing(paths: Iterable, *, inputs: Iterable = ()) -> Iterator[list[Path]]:
    """Yield one temporary path per output; only when the block ends without an error do they
    replace ``paths``, together.

    The temporary files are this run's own (unique names beside their outputs, same suffixes);
    on an error they, and only they, are removed, and the outputs stay as they were.
    """
    outs = check_output_paths(paths, inputs=inputs)
    temps: list[Path] = []
    try:
        for out in outs:
            temps.append(_temporary(out))
        try:
            yield list(temps)
        except OutputError as error:
            # A writer handed a temporary path names it in its message; the user knows the
            # output by its own name.
            message = str(error)
            for temp, out in zip(temps, outs, strict=False):
                message = message.replace(str(temp), str(out)).replace(temp.name, out.name)
            if message == str(error):
                raise
            raise OutputError(message) from None
        for temp, out in zip(temps, outs, strict=True):
            try:
                os.replace(temp, out)
            except OSError as error:
                raise OutputError(f"{out}: cannot write there ({error.strerror}).") from None
    finally:
        for temp in temps:
            with contextlib.suppress(FileNotFoundError):
                temp.unlink()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, inputs: Iterable = ()) -> Iterator[Path]:
    """:func:`all_or_nothing` for one output: yield its temporary path."""
    with all_or_nothing([path], inputs=inputs) as (temp,):
        yield temp


def write_text(path: str | os.PathLike, text: str, *, inputs: Iterable = ()) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8). Returns ``path`` as a Path."""
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, payload: object, *, inputs: Iterable = ()) -> Path:
    """Write ``payload`` as indented JSON to ``path`` atomically.

    JSON has no NaN or infinity: a payload holding one is refused (:class:`OutputError`),
    and nothing is written.
    """
    try:
        text = json.dumps(payload, indent=2, allow_nan=False) + "\n"
    except ValueError:
        raise _not_finite(path) from None
    return write_text(path, text, inputs=inputs)


def write_json_arrays(path: str | os.PathLike, payload: object, *, inputs: Iterable = ()) -> Path:
    """:func:`write_json` for a payload holding numpy arrays (written as nested lists), fast:
    by orjson, in one pass, without turning each array into Python lists first.

    Numbers round-trip exactly (shortest repr, as :mod:`json`); the text is indented by two
    spaces. A payload holding NaN or infinity is refused as :func:`write_json` refuses it.
    """
    import numpy as np

    if not _finite(payload, np):
        raise _not_finite(path)
    try:
        import orjson
    except ImportError:  # a Blender whose Python lacks it (Bonsai's): the same text, slower
        text = json.dumps(payload, indent=2, default=_as_list)
        data = (text + "\n").encode()
    else:
        options = orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_APPEND_NEWLINE
        # orjson writes C-contiguous arrays itself and hands any other (a slice, a transpose)
        # to ``default``.
        data = orjson.dumps(payload, option=options, default=_as_list)
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _not_finite(path) -> OutputError:
    return OutputError(
        f"{os.fspath(path)}: holds a number that is not finite (NaN or infinity), which JSON "
        "cannot carry; nothing was written."
    )


def _as_list(value):
    """What JSON cannot take natively: numpy arrays and numbers, as lists and numbers."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def _finite(value: object, np) -> bool:
    if isinstance(value, np.ndarray):
        return value.dtype.kind not in "fc" or bool(np.isfinite(value).all())
    if isinstance(value, (float, np.floating)):
        return math.isfinite(float(value))
    if isinstance(value, dict):
        return all(_finite(v, np) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v, np) for v in value)
    return True
