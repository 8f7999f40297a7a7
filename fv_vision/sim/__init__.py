"""Synthetic D4xx captures of timber frames, for tests and benchmarks with a known truth.

A capture is made in two stages. First the scene is ray-cast exactly, one ray through each
pixel centre (and a few sub-pixel rays where a depth edge crosses a pixel): the frame is the
extrusion of a polygon with holes (front face, back face and every side face of its boards,
the inner sides of the holes included) in front of an optional fronto-parallel wall; a scene
(:func:`simulate_scene`) holds several such solids, each with its own pose, and survey
targets: round discs facing the camera, or square plates carrying an AprilTag 36h11 (the
stake markers), facing it or turned. Then a D4xx stereo model (:class:`StereoModel`) turns
the geometric depth into what the camera reports, frame by frame, in disparity space:
correlated noise with a static and a temporal part, subpixel and depth quantisation,
dropouts, flying pixels at depth edges, occlusion shadows and the working range. The capture
also carries a few frames of the left infrared image, pixel-aligned with depth
(:class:`InfraredModel`: the printed tags, anti-aliased, the optics' blur, exposure, shot and
read noise, and with the emitter on the projector's dots).

Frames of the paper (Lacny & Zhang) are given in their own plane: local x right, y up, z out of
the front face towards the viewer; the front face is at z = 0 and the boards occupy
``-board_depth <= z <= 0``. Metres throughout; the camera frame is librealsense's.

Example: the paper's square frame 1 m in front of a D455, rendered without sensor effects.

    >>> scene = simulate_capture(paper_frame("square"), pose_facing(1.0), frames=2,
    ...                          intrinsics=d455_intrinsics(212, 120), noise=False)
    >>> scene.capture.depth.shape
    (2, 120, 212)
    >>> scene.truth_outer[0].round(3).tolist()     # the bottom-left corner: camera y is down
    [-0.4, 0.4, 1.0]
    >>> int(scene.capture.depth[0, 60, 106])       # the wall at 2.5 m, seen through the hole
    2500
"""

from __future__ import annotations

from ..camera import D455
from ._infrared import PLATE_MARGIN, TAG_CELLS, InfraredModel
from ._raycast import SURFACES
from ._scene import FRAME_RATE as FRAME_RATE
from ._scene import (
    IR_FRAMES,
    MAX_DEPTH_VALUES,
    MAX_FRAMES,
    MAX_IMAGE_SIDE,
    STAKE_RADIUS,
    TAG_SIZE,
    SceneCapture,
    SimCapture,
    board_seed,
    simulate_capture,
    simulate_scene,
)
from ._shapes import (
    BOARD_DEPTH,
    BOARD_FACE,
    PAPER_FRAMES,
    FrameShape,
    d455_intrinsics,
    paper_frame,
    pose_facing,
)
from ._stereo import DEPTH_SCALE as DEPTH_SCALE
from ._stereo import StereoModel

__all__ = [
    "BOARD_FACE",
    "BOARD_DEPTH",
    "PAPER_FRAMES",
    "SURFACES",
    "FrameShape",
    "StereoModel",
    "InfraredModel",
    "SimCapture",
    "SceneCapture",
    "STAKE_RADIUS",
    "TAG_SIZE",
    "TAG_CELLS",
    "PLATE_MARGIN",
    "IR_FRAMES",
    "paper_frame",
    "pose_facing",
    "d455_intrinsics",
    "simulate_capture",
    "board_seed",
    "simulate_scene",
    "D455",
    "MAX_FRAMES",
    "MAX_IMAGE_SIDE",
    "MAX_DEPTH_VALUES",
]
