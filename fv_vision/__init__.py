"""FrameVision's vision half: depth frames in, the 3D outline of a timber frame out.

A stationary RealSense depth camera looks at a frame of studs and plates. The chain is the
paper's (docs/method.md), each step one module, arrays in and arrays out, metres and the
camera frame (x right, y down, z forward) throughout:

- :mod:`~fv_vision.capture` reads a capture (``.npz``, ``.bag``/``.db3``, PNG folder, a live
  camera) into a :class:`Capture`: (N, H, W) uint16 depth, its scale and :class:`Intrinsics`;
- :mod:`~fv_vision.filters` makes one filtered (H, W) float64 depth image, NaN = no data;
- :mod:`~fv_vision.plane` grows a plane region from one seed pixel (:func:`grow_plane`);
- :mod:`~fv_vision.outline` reduces the region to polygons and lifts their corners into 3D
  (:func:`extract_outline`, a :class:`FrameOutline`);
- :func:`extract_frame` runs the chain in one call; :mod:`~fv_vision.metrics` scores an
  outline against the truth; :mod:`~fv_vision.sim` simulates D4xx captures for tests.

The shared pieces both halves use live here too, one module each: :mod:`~fv_vision.errors`
(the error hierarchy), :mod:`~fv_vision.output` (atomic, all-or-nothing outputs),
:mod:`~fv_vision.transforms` (rigid and similarity matrices) and :mod:`~fv_vision.geometry`
(areas, normals, plane frames). Nothing here imports IFC code.

The names below are imported on first use, so ``import fv_vision`` stays cheap.

Example: a simulated 0.8 m square frame 1 m in front of a D455, measured from one pixel.

    >>> import fv_vision
    >>> from fv_vision import sim
    >>> scene = sim.simulate_capture(sim.paper_frame("square"), sim.pose_facing(1.0), frames=3)
    >>> outline = fv_vision.extract_frame(scene.capture, sim.board_seed(scene)).outline
    >>> len(outline.outer), len(outline.holes)
    (4, 1)
"""

from __future__ import annotations

from .lazy import lazy_exports

#: Public name -> the module that defines it.
_EXPORTS = {
    "Capture": "capture",
    "load_capture": "capture",
    "save_capture": "capture",
    "record_capture": "capture",
    "Intrinsics": "camera",
    "StereoSensor": "camera",
    "sensor_for_device": "camera",
    "filter_capture": "filters",
    "PlaneRegion": "plane",
    "grow_plane": "plane",
    "FrameOutline": "outline",
    "extract_outline": "outline",
    "OutlineOptions": "outline",
    "Extraction": "extract",
    "extract_frame": "extract",
    "hausdorff": "metrics",
    "mean_vertex_error": "metrics",
    "FvError": "errors",
    "FvWarning": "errors",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
