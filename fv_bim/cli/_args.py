"""Argument types and options the subcommands share, at argparse level only (it imports
only :mod:`fv_vision.units` and the errors, so building a parser stays quick).

Numbers on the command line are plain decimals (:func:`fv_vision.units.plain_float`):
``1_0``, ``٣`` or ``inf`` are refused.

Example:
    >>> parse_seed("424,120")
    (424, 120)
    >>> plain_int("1_0") is None, plain_float("0.15"), plain_float("inf") is None
    (True, 0.15, True)
"""

from __future__ import annotations

import argparse

from fv_vision.errors import FvError
from fv_vision.units import plain_float, plain_int


def parse_seed(text: str) -> tuple[int, int]:
    """``"U,V"`` → (u, v) integer pixels (column, row); :class:`FvError` naming --seed otherwise."""
    values = [plain_int(part) for part in text.replace(" ", "").split(",")]
    if len(values) != 2 or None in values:
        raise FvError(
            f"--seed {text!r}: expected two whole pixel numbers U,V in plain digits, "
            "such as 424,120."
        )
    u, v = values
    return u, v


def positive_int(text: str) -> int:
    """An argparse ``type``: a whole number of 1 or more."""
    value = plain_int(text)
    if value is None or value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive integer")
    return value


def length(option: str):
    """An argparse ``type`` for ``option``: a plain decimal number of metres."""

    def parse(text: str) -> float:
        value = plain_float(text)
        if value is None:
            raise argparse.ArgumentTypeError(f"{option} expects a length in metres")
        return value

    return parse


def add_out_option(
    parser: argparse.ArgumentParser,
    *,
    metavar: str,
    help: str,
    default: str | None = None,
    aliases: tuple[str, ...] = (),
) -> None:
    """``-o/--out``: the one name every subcommand gives the option for its main output.

    Required unless there is a ``default``. ``aliases`` are older spellings (``--output``),
    still accepted into the same ``args.out`` but not shown in ``--help``.
    """
    required = default is None
    target = parser.add_mutually_exclusive_group(required=True) if aliases and required else parser
    target.add_argument(
        "-o",
        "--out",
        dest="out",
        metavar=metavar,
        default=default,
        required=required and not aliases,
        help=help,
    )
    for alias in aliases:
        target.add_argument(alias, dest="out", metavar=metavar, help=argparse.SUPPRESS)


def add_sensor_options(parser: argparse.ArgumentParser, *, strict: bool = True) -> None:
    """``--sensor NAME`` (the noise model) and, with ``strict``, ``--strict`` (refuse a region
    that is not one plane), shared by the commands that grow planes."""
    parser.add_argument(
        "--sensor",
        metavar="NAME",
        help="the depth camera's noise model (D405, D415, D435, D435i, D455, L515, "
        "'Azure Kinect', 'Kinect v1'); default: the capture's device, else estimated from "
        "the capture",
    )
    if not strict:
        return
    parser.add_argument(
        "--strict",
        action="store_true",
        help="refuse a region that is not one plane (two planes, a step, a curve) instead "
        "of warning",
    )
