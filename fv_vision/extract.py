"""The whole vision method in one call: a capture and a seed pixel in, the frame's outline out.

This is the chain of the paper — filter the frames, grow a plane from the seed, reduce it to
polygons and lift their corners into 3D — with each step's result kept, so a caller can show
the region or the filtered depth beside the outline.

Example: a simulated 0.8 m square frame 1 m in front of a D455, seeded on its top plate.

    >>> from fv_vision import sim
    >>> scene = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.0), frames=5)
    >>> u, v = scene.capture.intrinsics.project(scene.truth_outer.mean(axis=0) + [0, -0.355, 0])
    >>> result = extract_frame(scene.capture, (int(u), int(v)))
    >>> len(result.outline.outer), len(result.outline.holes)
    (4, 1)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .camera import NoiseModel
from .capture import Capture
from .filters import filter_capture
from .noise import noise_model
from .outline import FrameOutline, extract_outline
from .plane import PlaneRegion, grow_plane

__all__ = ["Extraction", "extract_frame"]


@dataclasses.dataclass(frozen=True, eq=False)
class Extraction:
    """What :func:`extract_frame` found, step by step.

    depth : (H, W) float64, metres, NaN where no data — the filtered image the plane grew on.
    region : the grown :class:`~fv_vision.plane.PlaneRegion`.
    outline : the :class:`~fv_vision.outline.FrameOutline`, metres, camera frame.
    noise : which noise model was used and why (a sentence).
    """

    depth: np.ndarray
    region: PlaneRegion
    outline: FrameOutline
    noise: str = ""


def extract_frame(
    capture: Capture,
    seed: tuple[int, int],
    *,
    depth: np.ndarray | None = None,
    sensor: NoiseModel | str | None = None,
    strict: bool = False,
) -> Extraction:
    """Measure the planar face of a frame that contains ``seed`` = (u, v), pixels.

    ``depth`` is an already filtered image of ``capture`` ((H, W) float64 metres, NaN = no
    data); pass it when several seeds are measured in one capture so the frames are filtered
    once. ``sensor``: the noise model (a :class:`~fv_vision.camera.StereoSensor` or
    :class:`~fv_vision.camera.NoiseLaw`, or a known sensor's name such as ``"D415"``); by
    default the capture's device's, or one estimated from the capture when the device is
    unknown (:func:`fv_vision.noise.noise_model`; ``Extraction.noise`` says which and why).
    ``strict``: a region that is not one plane (two planes, a curve) is a
    :class:`~fv_vision.errors.RegionError` instead of a warning, as in
    :func:`~fv_vision.plane.grow_plane`.
    """
    if sensor is None or isinstance(sensor, str):
        model, reason = noise_model(capture, sensor=sensor)
    else:
        model, reason = sensor, f"{sensor.name} model, as given"
    if depth is None:
        depth = filter_capture(capture, sensor=model)
    region = grow_plane(depth, capture.intrinsics, seed, sensor=model, strict=strict)
    outline = extract_outline(region, capture.intrinsics)
    return Extraction(depth=depth, region=region, outline=outline, noise=reason)
