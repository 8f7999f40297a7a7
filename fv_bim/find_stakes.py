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

from fv_vision.camera import sensor_for_device
from fv_vision.capture import Capture
from fv_vision.errors import FvWarning, StakeError
from fv_vision.filters import spatial_filter, temporal_filter
from fv_vision.markers import Marker, find_markers, marker_point

from .stakes import Observations

__all__ = ["FoundStakes", "find_stakes", "marker_image", "marker_points", "sighting_depths"]

#: The fewest stakes a registration takes.
MIN_STAKES = 3
#: Pixels: the least standard deviation a marker's centre is given on each axis.
MIN_SIGMA_PX = 0.1
#: Pixels of depth kept round a tag's quad when only the tags' depth is filtered: beyond the
#: spatial filter's reach, so the depth over the tag is what the whole image's filter gives.
_CROP_MARGIN = 8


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


def find_stakes(
    capture: Capture, markers: Mapping[str, int] | None, *, least: int = MIN_STAKES
) -> FoundStakes:
    """The stakes whose ``markers`` (stake name -> AprilTag 36h11 id) the capture shows; with
    ``markers`` None, every tag it shows, each a stake named ``tag <id>``.

    Raises :class:`StakeError` when no stake has a marker, when the capture has no image to
    look in, when one tag is found twice, or when fewer than ``least`` stakes are found
    (three by default, what a registration takes).
    """
    if markers is not None and not markers:
        raise StakeError(
            "no stake has a marker id (the stakes CSV's marker column); give an observations "
            "CSV (--obs), or the tags' ids in the stakes CSV."
        )
    image, kind = marker_image(capture)
    found = find_markers(image)
    if markers is None:
        if not found:
            raise StakeError(
                f"{capture.source or 'capture'}: no AprilTag 36h11 marker found in its {kind} "
                "image."
            )
        markers = {f"tag {m.id}": m.id for m in found}
    by_id = {int(tag): name for name, tag in markers.items()}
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
    if len(named) < least:
        raise StakeError(
            f"{source}: found {len(named)} of the {len(markers)} stakes' markers in its "
            f"{kind} image; expected at least {least}"
            + (" to register the camera." if least == MIN_STAKES else ".")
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


def sighting_depths(
    points: Mapping[str, tuple[np.ndarray, float]],
) -> dict[str, tuple[float, float]]:
    """The stakes' depths for :func:`fv_bim.stakes.sightings` (``depths=``) from their tags'
    points (:func:`marker_points`): name -> (depth along the optical axis, its standard
    deviation), metres. Hundreds of samples over a tag read its depth better than the window
    round one pixel does.

        >>> sighting_depths({"S1": (np.array([0.0, 0.6, 0.8]), 0.001)})
        {'S1': (0.8, 0.0008)}
    """
    return {
        # The sigma along the ray, as one along the optical axis (the sighting's depth).
        name: (float(point[2]), float(sigma * point[2] / np.linalg.norm(point)))
        for name, (point, sigma) in points.items()
    }


def marker_points(
    capture: Capture, found: FoundStakes, *, sensor=None, depth: np.ndarray | None = None
) -> dict[str, tuple[np.ndarray, float]]:
    """Each found stake's 3D point and its sigma along the ray, as
    :func:`fv_vision.markers.marker_point` gives it on the filtered capture: name -> ((3,)
    float64 metres, camera frame; metres). sensor : the noise model (default the capture's
    device's). depth : the capture already filtered ((H, W) float64 metres, NaN = no data),
    when the caller has it; without it only the depth round each tag is filtered (its quad's
    box and a margin beyond the spatial filter's reach), so this takes milliseconds where
    filtering the whole capture takes a second, and the depth over the tag is the same.

    A tag whose depth fits no plane (or has too little depth) gets no point, with a warning
    naming its stake; the others are kept.
    """
    sensor = sensor or sensor_for_device(capture.device)
    points = {}
    for name, marker in found.markers.items():
        if depth is None:
            seen, intrinsics, marker = _tag_crop(capture, marker, sensor)
        else:
            seen, intrinsics = depth, capture.intrinsics
        try:
            points[name] = marker_point(seen, intrinsics, marker, sensor=sensor)
        except StakeError as error:
            warnings.warn(
                f"{capture.source or 'capture'}: stake {name!r}: {error} It gets no 3D point "
                "from its tag.",
                FvWarning,
                stacklevel=2,
            )
    return points


def _tag_crop(capture: Capture, marker: Marker, sensor):
    """The filtered depth round one tag, the crop's intrinsics (the same rays, the principal
    point moved with it) and the marker in the crop's pixels."""
    height, width = capture.depth.shape[1:]
    low = np.maximum(np.floor(marker.corners.min(axis=0)).astype(int) - _CROP_MARGIN, 0)
    high = np.minimum(
        np.ceil(marker.corners.max(axis=0)).astype(int) + _CROP_MARGIN + 1, (width, height)
    )
    (u0, v0), (u1, v1) = low, high
    intrinsics = dataclasses.replace(
        capture.intrinsics,
        width=int(u1 - u0),
        height=int(v1 - v0),
        ppx=capture.intrinsics.ppx - u0,
        ppy=capture.intrinsics.ppy - v0,
    )
    # The filter's own two passes: a Capture would refuse the crop's principal point, which
    # may lie outside it.
    depth = temporal_filter(
        capture.depth[:, v0:v1, u0:u1],
        capture.depth_scale,
        sensor=sensor,
        fx=intrinsics.fx,
        one_view=False,
        source=capture.source,
    )
    depth = spatial_filter(depth, intrinsics, sensor=sensor)
    shifted = dataclasses.replace(marker, corners=marker.corners - low, centre=marker.centre - low)
    return depth, intrinsics, shifted
