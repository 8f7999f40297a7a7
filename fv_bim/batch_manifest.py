"""Reading a batch manifest: the model, the tolerance and a day's captures (``fv batch``).

DESIGN.md's manifest, JSON or YAML: ``{"model": path, "tolerance": "20mm", "captures":
[{"capture": path, "stakes": path?, "obs": path?, "elements": [GUID, ...]?}]}``. Paths are
relative to the manifest's folder; ``tolerance`` is a length (metres, or with a unit:
:func:`fv_vision.units.parse_length`), default 0.02 m; an entry without ``stakes`` uses the
model's stake annotations, one without ``obs`` finds the stakes' markers, one without
``elements`` checks every element the capture sees. Each refusal is one sentence naming the
manifest, the entry and the field. Whether a capture file exists is not checked here: a
missing capture is that entry's failure, reported with the others checked.

Example:
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "day.yaml").write_text(
    ...     "model: house.ifc\\ntolerance: 15mm\\ncaptures:\\n  - capture: a.npz\\n"
    ...     "    obs: a.obs.csv\\n  - capture: b.npz\\n    elements: [2wm$rOUkDVYxf97ugwTJKF]\\n")
    >>> manifest = read_manifest(folder / "day.yaml")
    >>> manifest.tolerance, [entry.capture.name for entry in manifest.entries]
    (0.015, ['a.npz', 'b.npz'])
    >>> manifest.entries[0].elements is None, manifest.entries[1].elements
    (True, ('2wm$rOUkDVYxf97ugwTJKF',))
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from fv_vision.errors import FvError
from fv_vision.units import parse_length

__all__ = ["Manifest", "ManifestEntry", "read_manifest", "MAX_CAPTURES"]

#: More entries than this is a typo (a generated list run away), not a day on site.
MAX_CAPTURES = 100_000
_TOP_FIELDS = {"model", "tolerance", "captures"}
_ENTRY_FIELDS = {"capture", "stakes", "obs", "elements"}


@dataclasses.dataclass(frozen=True)
class ManifestEntry:
    """One capture to check: paths resolved against the manifest's folder. ``elements`` is
    None for "every element the capture sees". ``index`` is the entry's place (0-based)."""

    index: int
    capture: Path
    stakes: Path | None = None
    obs: Path | None = None
    elements: tuple[str, ...] | None = None


@dataclasses.dataclass(frozen=True)
class Manifest:
    """A batch manifest: ``path`` itself, the model, the tolerance (metres) and the entries."""

    path: Path
    model: Path
    tolerance: float
    entries: tuple[ManifestEntry, ...]


def read_manifest(path: str | os.PathLike) -> Manifest:
    """Read and check a manifest (``.json``, or ``.yaml`` / ``.yml``); :class:`FvError` naming
    the file, the entry and the field for anything it cannot use."""
    from .check import DEFAULT_TOLERANCE, check_tolerance

    source = Path(path)
    data = _load(source)
    _no_unknown(data, _TOP_FIELDS, source, "")
    folder = source.parent
    model = _path(data.get("model"), source, "field 'model'", folder, required=True)
    tolerance = DEFAULT_TOLERANCE
    if data.get("tolerance") is not None:
        value = data["tolerance"]
        label = f"{source}: field 'tolerance'"
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise FvError(f"{label} is {value!r}; expected a length such as 0.02 or 20mm.")
        tolerance = check_tolerance(parse_length(str(value), name=label), name=label)
    captures = data.get("captures")
    if not isinstance(captures, list) or not captures:
        raise FvError(
            f"{source}: field 'captures' is missing, empty or not a list; expected a list of "
            '{"capture": path, ...} entries.'
        )
    if len(captures) > MAX_CAPTURES:
        raise FvError(f"{source}: lists {len(captures)} captures; expected at most {MAX_CAPTURES}.")
    entries = tuple(_entry(item, index, source, folder) for index, item in enumerate(captures))
    return Manifest(source, model, tolerance, entries)


def _load(source: Path) -> dict:
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FvError(f"{source}: the manifest does not exist.") from None
    except IsADirectoryError:
        raise FvError(f"{source}: is a folder; expected a manifest file (JSON or YAML).") from None
    except OSError as error:
        raise FvError(f"{source}: cannot read the manifest ({error.strerror}).") from None
    except UnicodeDecodeError:
        raise FvError(f"{source}: is not text; expected a manifest in JSON or YAML.") from None
    if source.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            where = getattr(error, "problem_mark", None)
            line = f" at line {where.line + 1}" if where is not None else ""
            raise FvError(f"{source}: is not valid YAML{line}; expected a manifest.") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise FvError(
                f"{source}: is not valid JSON (line {error.lineno}: {error.msg}); expected a "
                "manifest (or name it .yaml for YAML)."
            ) from None
    if not isinstance(data, dict):
        raise FvError(
            f"{source}: holds a {type(data).__name__}; expected a manifest object with "
            "'model' and 'captures'."
        )
    return data


def _entry(item, index: int, source: Path, folder: Path) -> ManifestEntry:
    label = f"captures[{index}]"
    if isinstance(item, str):  # a bare path is an entry with the defaults
        item = {"capture": item}
    if not isinstance(item, dict):
        raise FvError(f'{source}: {label} is not an object; expected {{"capture": path, ...}}.')
    _no_unknown(item, _ENTRY_FIELDS, source, label)
    capture = _path(item.get("capture"), source, f"{label} field 'capture'", folder, required=True)
    stakes = _path(item.get("stakes"), source, f"{label} field 'stakes'", folder)
    obs = _path(item.get("obs"), source, f"{label} field 'obs'", folder)
    elements = item.get("elements")
    if elements is not None:
        if not isinstance(elements, list) or not all(
            isinstance(g, str) and g.strip() for g in elements
        ):
            raise FvError(
                f"{source}: {label} field 'elements' is {elements!r}; expected a list of "
                "GlobalIds (or no field for every element the capture sees)."
            )
        elements = tuple(dict.fromkeys(g.strip() for g in elements))
        if not elements:
            raise FvError(
                f"{source}: {label} field 'elements' is empty; expected GlobalIds, or no field "
                "for every element the capture sees."
            )
    return ManifestEntry(index, capture, stakes, obs, elements)


def _path(value, source: Path, label: str, folder: Path, *, required: bool = False):
    if value is None and not required:
        return None
    if not isinstance(value, str) or not value.strip():
        raise FvError(f"{source}: {label} is {value!r}; expected a file path.")
    path = Path(value.strip())
    return path if path.is_absolute() else folder / path


def _no_unknown(data: dict, known: set, source: Path, label: str) -> None:
    unknown = sorted(map(str, set(data) - known))
    if unknown:
        where = f"{label} " if label else ""
        raise FvError(
            f"{source}: {where}field {unknown[0]!r} is unknown; expected one of "
            f"{', '.join(sorted(known))}."
        )
