"""Numbers and lengths as people type them: plain decimals, and lengths with their unit.

Used wherever text becomes a number (the command line, the add-on's fields, manifests), so a
pixel or a length reads the same everywhere. ``float()`` and ``int()`` also take ``1_0``
(ten), ``٣`` or ``inf``, which a user typing a pixel or a length never means: they are
refused here. Nothing heavy is imported, so a parser built on this stays quick.

Example:
    >>> plain_int("1_0") is None, plain_float("0.15"), plain_float("inf") is None
    (True, 0.15, True)
    >>> parse_length("20mm"), parse_length("2 cm"), parse_length("0.02")
    (0.02, 0.02, 0.02)
"""

from __future__ import annotations

import re

from .errors import FvError

__all__ = ["plain_int", "plain_float", "parse_length", "MAX_BARE_TOLERANCE"]

_INTEGER = re.compile(r"[+-]?[0-9]+")
_DECIMAL = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")


def plain_int(text: str) -> int | None:
    """``text`` as an integer if it is plain decimal digits (with an optional sign), else None."""
    return int(text) if _INTEGER.fullmatch(text) else None


def plain_float(text: str) -> float | None:
    """``text`` as a float if it is a plain decimal number (``0.15``, ``-2``, ``1e-3``), else None."""
    return float(text) if _DECIMAL.fullmatch(text) else None


#: A bare tolerance above this (metres) is taken for millimetres written without the unit.
MAX_BARE_TOLERANCE = 0.5


def parse_length(text: str, *, name: str = "--tolerance") -> float:
    """A length in metres from ``"0.02"``, ``"20mm"``, ``"2 cm"`` or ``"0.02m"``.

    A bare number above :data:`MAX_BARE_TOLERANCE` is refused as millimetres written without
    the unit. ``name`` is the option or field the text came from, for the message.

    >>> parse_length("1_0mm")
    Traceback (most recent call last):
    ...
    fv_vision.errors.FvError: --tolerance '1_0mm': expected a positive length such as 0.02 or 20mm.
    """
    value = text.strip().lower().replace(" ", "")
    factor, unit = 1.0, ""
    for suffix, scale in (("mm", 0.001), ("cm", 0.01), ("m", 1.0)):
        if value.endswith(suffix):
            value, factor, unit = value[: -len(suffix)], scale, suffix
            break
    number = plain_float(value)
    if number is None:
        raise FvError(f"{name} {text!r}: expected a positive length such as 0.02 or 20mm.")
    length = number * factor
    if not unit and length > MAX_BARE_TOLERANCE:
        raise FvError(
            f"{name} {text}: a bare number is metres, so this is {length:g} m; "
            f"did you mean {value}mm?"
        )
    return length
