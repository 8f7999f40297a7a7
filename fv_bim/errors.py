"""Errors of the BIM half; all are :class:`fv_vision.errors.FvError`, one sentence each."""

from __future__ import annotations

from fv_vision.errors import FvError, FvWarning

__all__ = ["FvError", "FvWarning", "ModelError", "ElementError"]


class ModelError(FvError):
    """An IFC file that cannot be opened or understood (missing, not IFC, truncated, schema)."""


class ElementError(FvError):
    """An element that is unknown or has no usable geometry."""
