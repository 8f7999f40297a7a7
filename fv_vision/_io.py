"""Atomic output files: a reader never sees a half-written result."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError


def check_output_path(path: str | os.PathLike, *, inputs: tuple = ()) -> Path:
    """Return ``path`` as a Path after checking its folder exists and it is no input."""
    out = Path(path)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{out}: the output folder {folder} does not exist.")
    if out.is_dir():
        raise OutputError(f"{out}: is a folder; expected the path of a file to write.")
    for source in inputs:
        if source is not None and out.resolve() == Path(source).resolve():
            raise OutputError(
                f"{out}: the output would overwrite an input file; choose another path."
            )
    return out


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, inputs: tuple = ()) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` at once.

    The temporary file keeps the suffix of ``path`` so writers that pick a format from it
    (OpenCV, numpy) behave the same. On an exception the temporary file is removed and
    ``path`` is left as it was.
    """
    out = check_output_path(path, inputs=inputs)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix, dir=out.parent or ".")
    except OSError as error:
        raise OutputError(f"{out}: cannot write there ({error.strerror}).") from None
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private; an output gets the permissions any new file would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        try:
            os.replace(tmp_path, out)
        except OSError as error:
            raise OutputError(f"{out}: cannot write there ({error.strerror}).") from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def check_output_paths(paths, *, inputs: tuple = ()) -> list[Path]:
    """:func:`check_output_path` for each of several outputs, which must also differ."""
    outs = [check_output_path(p, inputs=inputs) for p in paths]
    if len({o.resolve() for o in outs}) < len(outs):
        raise OutputError(f"{', '.join(map(str, outs))}: the outputs must be different files.")
    return outs


@contextlib.contextmanager
def all_or_nothing(paths, *, inputs: tuple = ()) -> Iterator[list[Path]]:
    """Yield one temporary path per output; only when all were written do they replace
    ``paths``, so a failure part-way leaves none of the outputs half-done or stale.

    The temporary files sit beside their outputs and keep their suffixes.
    """
    outs = check_output_paths(paths, inputs=inputs)
    temps = [o.with_name(f".{o.stem}.partial{o.suffix}") for o in outs]
    try:
        yield temps
        for temp, out in zip(temps, outs, strict=True):
            os.replace(temp, out)
    finally:
        for temp in temps:
            if temp.exists():
                temp.unlink()


def write_text(path: str | os.PathLike, text: str, *, inputs: tuple = ()) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, payload: object, *, inputs: tuple = ()) -> Path:
    """Write ``payload`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(payload, indent=2) + "\n", inputs=inputs)
