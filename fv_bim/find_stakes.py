"""Stakes found, not typed: the stakes' AprilTag markers in the capture, as observations.

Each stake of a stakes CSV may name the AprilTag 36h11 printed on it (its ``marker``
column, :func:`fv_bim.stakes.read_stake_markers`). :func:`find_stakes` looks for those tags
in the capture's left infrared image (pixel-aligned with depth; the frames are averaged,
which quiets the sensor's noise), or in its colour image aligned to depth when it has no
infrared, and gives each found stake its pixel, the tag's centre to a few hundredths of a
pixel (:func:`fv_vision.markers.find_markers`), with the centre's sigma for the
registration that weighs pixels and depth (:func:`fv_bim.stakes.sightings`).

A surveyed marker not found is named in a warning; a tag found that no stake carries is
listed; fewer than three found is refused, as the registration would.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping

import numpy as np

from fv_vision.capture import Capture
from fv_vision.errors import FvWarning, StakeError
from fv_vision.markers import Marker, find_markers

from .stakes import Observations

__all__ = ["FoundStakes", "find_stakes", "marker_image"]

#: The fewest stakes a registration takes.
MIN_STAKES = 3
#: Pixels: the least standard deviation a marker's centre is given on each axis.
MIN_SIGMA_PX = 0.1


@dataclasses.dataclass(frozen=True, eq=False)
class FoundStakes:
    """The stakes found by their markers in one capture.

    observations : pixel observations (``name -> (u, v)``) of the stakes found.
    sigma_px : stake name -> the standard deviation of each of u and v, pixels.
    markers : stake name -> the :class:`~fv_vision.markers.Marker` found.
    missing : names of stakes with a marker that was not found.
    unknown : ids of tags found that no stake carries.
    image_kind : "infrared" or "color", the image they were found in.
    """

    observations: Observations
    sigma_px: dict[str, float]
    markers: dict[str, Marker]
    missing: tuple[str, ...]
    unknown: tuple[int, ...]
    image_kind: str


def marker_image(capture: Capture) -> tuple[np.ndarray, str]:
    """The image stake markers are looked for in: the mean of the capture's infrared frames
    ((H, W) uint8), else its colour aligned to depth ((H, W, 3) uint8 RGB); and its kind.

    Raises :class:`StakeError` when the capture has neither.
    """
    if capture.ir is not None:
        frames = capture.ir.astype(np.float32)
        return np.clip(np.rint(frames.mean(axis=0)), 0, 255).astype(np.uint8), "infrared"
    if capture.color is not None:
        return capture.color, "color"
    raise StakeError(
        f"{capture.source or 'capture'}: has neither an infrared nor a colour image to find "
        "the stakes' markers in; expected a capture with infrared (fv capture records it) "
        "or an observations CSV (--obs)."
    )


def find_stakes(capture: Capture, markers: Mapping[str, int]) -> FoundStakes:
    """The stakes whose ``markers`` (stake name -> AprilTag 36h11 id) the capture shows.

    Raises :class:`StakeError` when no stake has a marker, when the capture has no image to
    look in, when one tag is found twice, or when fewer than three stakes are found.
    """
    if not markers:
        raise StakeError(
            "no stake has a marker id (the stakes CSV's marker column); give an observations "
            "CSV (--obs), or the tags' ids in the stakes CSV."
        )
    image, kind = marker_image(capture)
    by_id = {int(tag): name for name, tag in markers.items()}
    found = find_markers(image)
    named = {by_id[m.id]: m for m in found if m.id in by_id}
    missing = tuple(name for name in markers if name not in named)
    unknown = tuple(m.id for m in found if m.id not in by_id)
    source = capture.source or "capture"
    if missing:
        listed = ", ".join(f"{name} (tag {markers[name]})" for name in missing)
        warnings.warn(f"{source}: stake markers not found: {listed}.", FvWarning, stacklevel=2)
    if unknown:
        listed = ", ".join(map(str, unknown))
        warnings.warn(
            f"{source}: tags found that no stake carries: {listed}.", FvWarning, stacklevel=2
        )
    if len(named) < MIN_STAKES:
        raise StakeError(
            f"{source}: found {len(named)} of the {len(markers)} stakes' markers in its "
            f"{kind} image; expected at least {MIN_STAKES} to register the camera."
        )
    pixels = {name: marker.centre for name, marker in named.items()}
    return FoundStakes(
        observations=Observations("pixel", pixels, source=f"{source} ({kind} markers)"),
        # A marker's sigma is the centre's RMS error over both axes; below the floor what the
        # edge model leaves out (the blur's true shape, the printed tag's flatness) rules.
        sigma_px={
            name: max(marker.sigma / math.sqrt(2.0), MIN_SIGMA_PX) for name, marker in named.items()
        },
        markers=named,
        missing=missing,
        unknown=unknown,
        image_kind=kind,
    )
