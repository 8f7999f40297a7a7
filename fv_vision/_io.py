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
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix, dir=out.parent or ".")
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private; an output gets the permissions any new file would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, out)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | os.PathLike, text: str, *, inputs: tuple = ()) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path, inputs=inputs) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, payload: object, *, inputs: tuple = ()) -> Path:
    """Write ``payload`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(payload, indent=2) + "\n", inputs=inputs)
