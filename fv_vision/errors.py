"""The error hierarchy shared by every FrameVision package (``fv_vision``, ``fv_bim``, the add-on).

Every error a user can cause (a bad file, a bad argument, a seed on no data) is an
:class:`FvError` whose message is one plain sentence naming the file or argument and what
was expected. The command line prints that sentence and exits with status 2; callers of the
Python API catch :class:`FvError` (a :class:`ValueError`) or one of its kin.

Example:
    >>> try:
    ...     raise CaptureError("scan.npz: key 'depth' is missing; expected uint16 (N, H, W).")
    ... except FvError as error:
    ...     print(error)
    scan.npz: key 'depth' is missing; expected uint16 (N, H, W).
"""

from __future__ import annotations

__all__ = [
    "FvError",
    "CaptureError",
    "SeedError",
    "RegionError",
    "OutputError",
    "ModelError",
    "ElementError",
    "StakeError",
    "RegistrationError",
    "FvWarning",
]


class FvError(ValueError):
    """An input or argument the user can fix; the message is one sentence."""


class CaptureError(FvError):
    """A capture (file, folder or camera) that cannot be read as depth frames."""


class SeedError(FvError):
    """A seed pixel outside the image or on no data."""


class RegionError(FvError):
    """A plane region that cannot be grown or outlined."""


class OutputError(FvError):
    """An output path that cannot be written (missing folder, same as an input)."""


class ModelError(FvError):
    """An IFC file that cannot be opened or understood (missing, not IFC, truncated, schema)."""


class ElementError(FvError):
    """An element that is unknown or has no usable geometry."""


class StakeError(FvError):
    """A stakes or observations file (or an observation) that cannot be used."""


class RegistrationError(FvError):
    """Stakes and observations that give no trustworthy camera→project transform."""


class FvWarning(UserWarning):
    """A result that is usable but may be wrong, such as a region cut by the image border."""
