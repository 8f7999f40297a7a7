"""Synthetic D4xx captures of timber frames, for tests and benchmarks with a known truth.

A capture is made in two stages. First the scene is ray-cast exactly, one ray through each
pixel centre (and a few sub-pixel rays where a depth edge crosses a pixel): the frame is the
extrusion of a polygon with holes (front face, back face and every side face of its boards,
the inner sides of the holes included) in front of an optional fronto-parallel wall; a scene
(:func:`simulate_scene`) holds several such solids, each with its own pose, and round survey
targets facing the camera. Then a
D4xx stereo model (:class:`StereoModel`) turns the geometric depth into what the camera
reports, frame by frame, in disparity space: correlated noise with a static and a temporal
part, subpixel and depth quantisation, dropouts, flying pixels at depth edges, occlusion
shadows and the working range.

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

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import shapely
from scipy import ndimage

from .camera import D455, Intrinsics, StereoSensor
from .capture import Capture
from .errors import FvError
from .geometry import signed_area
from .transforms import check_transform

__all__ = [
    "BOARD_FACE",
    "BOARD_DEPTH",
    "PAPER_FRAMES",
    "SURFACES",
    "FrameShape",
    "StereoModel",
    "SimCapture",
    "SceneCapture",
    "STAKE_RADIUS",
    "paper_frame",
    "pose_facing",
    "d455_intrinsics",
    "simulate_capture",
    "board_seed",
    "simulate_scene",
    "D455",
]

BOARD_FACE = 0.089  # a 2x4's wide face, metres
BOARD_DEPTH = 0.038  # a 2x4's narrow face, metres
PAPER_FRAMES = ("square", "rectangle", "pentagon")
DEPTH_SCALE = 0.001  # metres per depth unit, the D4xx default
FRAME_RATE = 30.0  # frames per second, for the timestamps
STAKE_RADIUS = 0.03  # a round survey target's radius, metres

# What the centre ray of a pixel hits first; SimCapture.surface holds the index.
SURFACES = ("none", "wall", "front", "side", "back", "stake")
_NONE, _WALL, _FRONT, _SIDE, _BACK, _STAKE = range(6)
# RGB of each surface for the capture's colour image: grey wall, pine boards, darker end grain,
# orange survey targets.
_SURFACE_RGB = np.array(
    [[0, 0, 0], [170, 170, 165], [205, 170, 120], [160, 125, 85], [120, 95, 65], [240, 110, 30]],
    np.uint8,
)

_EPS = 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class FrameShape:
    """A frame as a polygon with holes in its local plane, extruded ``board_depth`` backwards.

    outer : (K, 2) float64, metres, counter-clockwise. holes : each (M, 2) float64, metres,
    clockwise, inside ``outer``. The front face is at local z = 0, the back at
    ``-board_depth``. Arrays are copied and made read-only.

    Example:
        >>> board = FrameShape("board", np.array([[0, 0], [1, 0], [1, 0.1], [0, 0.1]]))
        >>> round(board.area, 3), board.holes
        (0.1, ())
    """

    name: str
    outer: np.ndarray
    holes: tuple[np.ndarray, ...] = ()
    board_depth: float = BOARD_DEPTH

    def __post_init__(self) -> None:
        label = f"frame {self.name!r}"
        outer = _ring(self.outer, f"{label}: outer")
        if signed_area(outer) <= 0:
            raise FvError(f"{label}: the outer loop is clockwise; expected counter-clockwise.")
        holes = []
        for index, hole in enumerate(self.holes):
            ring = _ring(hole, f"{label}: hole {index}")
            if signed_area(ring) >= 0:
                raise FvError(f"{label}: hole {index} is counter-clockwise; expected clockwise.")
            holes.append(ring)
        if not (math.isfinite(self.board_depth) and self.board_depth > 0):
            raise FvError(f"{label}: board_depth is {self.board_depth}; expected metres > 0.")
        polygon = shapely.Polygon(outer, holes)
        if not polygon.is_valid:
            raise FvError(
                f"{label}: {shapely.is_valid_reason(polygon)}; expected holes inside the outer "
                "loop and no crossing edges."
            )
        object.__setattr__(self, "outer", outer)
        object.__setattr__(self, "holes", tuple(holes))
        object.__setattr__(self, "board_depth", float(self.board_depth))

    @property
    def rings(self) -> tuple[np.ndarray, ...]:
        """The outer loop, then the holes."""
        return (self.outer, *self.holes)

    @property
    def polygon(self) -> shapely.Polygon:
        """The front face as a shapely polygon, local metres."""
        return shapely.Polygon(self.outer, self.holes)

    @property
    def area(self) -> float:
        """The front face's area, square metres."""
        return float(self.polygon.area)


def _ring(points: np.ndarray, label: str) -> np.ndarray:
    ring = np.array(points, dtype=np.float64)
    if ring.ndim != 2 or ring.shape[1] != 2 or not np.isfinite(ring).all():
        raise FvError(f"{label} has shape {ring.shape}; expected finite (K, 2) metres.")
    if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(ring) < 3:
        raise FvError(f"{label} has {len(ring)} vertices; expected at least 3.")
    ring.setflags(write=False)
    return ring


def paper_frame(name: str) -> FrameShape:
    """One of the paper's three test frames of 2x4 boards (89 mm face, 38 mm deep).

    ``"square"``: 0.8 x 0.8 m outside, one hole. ``"rectangle"``: 1.6 x 0.8 m with a centre
    stud, two holes. ``"pentagon"``: regular, 0.525 m sides, a vertex up, one hole inset by
    the board face (edges parallel). Each is centred on the local origin.

    Example:
        >>> [len(paper_frame(name).holes) for name in PAPER_FRAMES]
        [1, 2, 1]
    """
    face = BOARD_FACE
    if name == "square":
        return FrameShape(
            name, _rectangle(0.8, 0.8), (_rectangle(0.8 - 2 * face, 0.8 - 2 * face)[::-1],)
        )
    if name == "rectangle":
        width = (1.6 - 3 * face) / 2
        centre = (face + width) / 2
        holes = tuple(_rectangle(width, 0.8 - 2 * face, (x, 0.0))[::-1] for x in (-centre, centre))
        return FrameShape(name, _rectangle(1.6, 0.8), holes)
    if name == "pentagon":
        angle = math.pi / 5
        circumradius = 0.525 / (2 * math.sin(angle))
        inner = (circumradius * math.cos(angle) - face) / math.cos(angle)
        return FrameShape(
            name, _regular_polygon(5, circumradius), (_regular_polygon(5, inner)[::-1],)
        )
    raise FvError(f"frame name {name!r} is not one of {', '.join(PAPER_FRAMES)}.")


def _rectangle(width: float, height: float, centre: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    x, y = width / 2, height / 2
    return np.array([[-x, -y], [x, -y], [x, y], [-x, y]]) + np.asarray(centre)


def _regular_polygon(sides: int, circumradius: float) -> np.ndarray:
    angles = math.pi / 2 + 2 * math.pi * np.arange(sides) / sides
    return circumradius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def pose_facing(
    distance: float,
    *,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Where a frame stands in front of the camera: (4, 4) float64, local -> camera, metres.

    The frame's local origin sits on the optical axis at z = ``distance`` (moved by
    ``offset`` along camera x, y), facing the camera (local x -> camera x, local y -> camera
    -y, local z -> camera -z). Positive ``yaw_deg`` turns it about its vertical axis so its
    right edge goes away from the camera; positive ``pitch_deg`` tilts its top edge towards
    the camera.

    Example:
        >>> (pose_facing(1.5) @ [0.4, 0.4, 0.0, 1.0]).tolist()
        [0.4, -0.4, 1.5, 1.0]
    """
    values = (distance, yaw_deg, pitch_deg, *offset)
    if len(offset) != 2 or not all(math.isfinite(float(value)) for value in values):
        raise FvError(f"pose_facing: distance, angles and offset {offset} must be finite numbers.")
    if distance <= 0:
        raise FvError(f"pose_facing: distance is {distance}; expected metres > 0.")
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    turn = np.array(
        [[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]]
    )
    tilt = np.array(
        [[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]]
    )
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ turn @ tilt
    pose[:3, 3] = (float(offset[0]), float(offset[1]), float(distance))
    return pose


def board_seed(scene: SimCapture) -> tuple[int, int]:
    """A seed pixel on a simulated frame's face: the middle of the board along the first edge
    of its outer loop (outer loops run counter-clockwise, so the board lies to the left).

    Example:
        >>> shot = simulate_capture(paper_frame("square"), pose_facing(1.0), frames=1,
        ...                         intrinsics=d455_intrinsics(212, 120), noise=False)
        >>> u, v = board_seed(shot)
        >>> bool(shot.front_mask[v, u])
        True
    """
    a, b = scene.shape.outer[0], scene.shape.outer[1]
    inward = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    local = (a + b) / 2 + inward * BOARD_FACE / 2
    u, v = scene.capture.intrinsics.project(scene.pose[:3, :3] @ [*local, 0.0] + scene.pose[:3, 3])
    return int(round(u)), int(round(v))


def d455_intrinsics(width: int = 848, height: int = 480) -> Intrinsics:
    """Depth intrinsics like a real D455's: fx = fy = 428 px at 848 x 480, scaled with width.

    The principal point is a few pixels off the image centre, as on real units (+2.6 px in
    u, -1.9 px in v at 848 x 480), so code that assumes the centre shows its error.

    Example:
        >>> cam = d455_intrinsics()
        >>> cam.fx, round(cam.ppx, 1), round(cam.ppy, 1)
        (428.0, 426.1, 237.6)
    """
    if not (isinstance(width, int | np.integer) and isinstance(height, int | np.integer)):
        raise FvError(f"d455_intrinsics: size {width!r} x {height!r}; expected integer pixels.")
    if width < 2 or height < 2:
        raise FvError(f"d455_intrinsics: size {width} x {height}; expected at least 2 x 2 pixels.")
    scale = width / 848
    return Intrinsics(
        width=int(width),
        height=int(height),
        fx=428.0 * scale,
        fy=428.0 * scale,
        ppx=(width - 1) / 2 + 2.6 * scale,
        ppy=(height - 1) / 2 - 1.9 * scale,
    )


@dataclasses.dataclass(frozen=True)
class StereoModel:
    """What a D4xx stereo camera does to the geometric depth. Each effect has one field.

    The defaults describe a D455 indoors at 848 x 480 with the emitter on, and are what
    :func:`simulate_capture` uses with ``noise=True``; :meth:`ideal` switches every effect off.

    disparity_rms : RMS disparity error, px; None takes the sensor's ``subpixel`` (0.08 px on
        D4xx, Intel's figure for a textured scene), which gives depth RMS
        ``z² · subpixel / (fx · baseline)``: 2.0 mm at 1 m, 7.9 mm at 2 m on a D455.
    static_fraction : the share of the disparity noise *variance* that is fixed for the whole
        capture (0.35, a judgement: Intel publishes no split). Real D4xx depth does not average
        to the truth over time, since the projector pattern, the scene texture and the
        calibration leave a stable error; with 0.35 a 30-frame mean keeps about 60 % of the
        single-frame RMS, where white temporal noise would keep 18 %.
    correlation_px : the standard deviation, px, of the Gaussian that correlates the noise
        over neighbouring pixels (1.0): block matching over a window shares errors between
        neighbours. The field is renormalised so each pixel's RMS is ``disparity_rms``.
    disparity_step : subpixel quantum, px (1/32: D4xx disparities carry 5 fractional bits).
        Depth is then rounded to the 1 mm depth unit.
    dropout : per-frame chance that any pixel has no depth (0.002: fill rates of 99+ % on
        textured indoor scenes).
    edge_dropout : per-frame chance of no depth for pixels within a pixel of a depth edge
        (0.25: matching windows that straddle an edge often fail the left-right check).
    flying : per-frame chance that a pixel whose footprint straddles a depth edge reports a
        disparity between foreground and background, weighted by how much of the pixel each
        covers (0.3).
    edge_jump : the depth step, m, that counts as a depth edge (0.02 m; a 2x4 turned away
        from the camera has no step between its front and side faces).
    subsamples : sub-pixel rays per axis used to find how much of a pixel each surface covers
        at depth edges (3, so 9 rays a pixel).
    shadows : background seen by the left (depth) imager but hidden from the right imager,
        ``baseline`` to its right, gets no depth: the invalid band left of near objects.
    min_z, max_z : the working range, m (0.4 m: the D455's min-Z at 848 x 480; 10 m).
        Depth outside it is reported as 0.

    Example:
        >>> StereoModel().static_fraction, StereoModel.ideal().shadows
        (0.35, False)
    """

    disparity_rms: float | None = None
    static_fraction: float = 0.35
    correlation_px: float = 1.0
    disparity_step: float = 1 / 32
    dropout: float = 0.002
    edge_dropout: float = 0.25
    flying: float = 0.3
    edge_jump: float = 0.02
    subsamples: int = 3
    shadows: bool = True
    min_z: float = 0.4
    max_z: float = 10.0

    def __post_init__(self) -> None:
        if self.disparity_rms is not None and not _at_least(self.disparity_rms, 0.0):
            raise FvError(f"disparity_rms is {self.disparity_rms}; expected pixels >= 0 or None.")
        for name in ("static_fraction", "dropout", "edge_dropout", "flying"):
            value = getattr(self, name)
            if not (_at_least(value, 0.0) and value <= 1.0):
                raise FvError(f"{name} is {value}; expected a fraction between 0 and 1.")
        for name in ("correlation_px", "disparity_step", "min_z"):
            if not _at_least(getattr(self, name), 0.0):
                raise FvError(f"{name} is {getattr(self, name)}; expected a number >= 0.")
        if not (_at_least(self.edge_jump, 0.0) and self.edge_jump > 0):
            raise FvError(f"edge_jump is {self.edge_jump}; expected metres > 0.")
        if not (isinstance(self.subsamples, int) and self.subsamples >= 1):
            raise FvError(f"subsamples is {self.subsamples!r}; expected an integer >= 1.")
        if not self.max_z > self.min_z:
            raise FvError(f"max_z is {self.max_z}; expected metres beyond min_z = {self.min_z}.")

    @classmethod
    def ideal(cls) -> StereoModel:
        """A perfect depth camera: the geometric depth, rounded only to the depth unit."""
        return cls(
            disparity_rms=0.0,
            disparity_step=0.0,
            dropout=0.0,
            edge_dropout=0.0,
            flying=0.0,
            shadows=False,
            min_z=0.0,
            max_z=math.inf,
        )


def _at_least(value: float, low: float) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value >= low


@dataclasses.dataclass(frozen=True, eq=False)
class SimCapture:
    """A simulated capture with its truth.

    capture : the :class:`~fv_vision.capture.Capture` (uint16 depth (N, H, W), scale 0.001).
    truth_outer : (K, 3) float64, metres, camera frame: the front face's outer vertices, in the
        order of ``FrameShape.outer``. truth_holes : each (M, 3), likewise.
    front_mask : (H, W) bool, pixels whose centre ray first hits the front face.
    pose : (4, 4) float64, local -> camera.
    true_depth : (H, W) float64, metres, the geometric depth of each centre ray (NaN where it
        hits nothing), before any sensor effect.
    surface : (H, W) uint8, what each centre ray hits first, an index into :data:`SURFACES`.
    shape : the :class:`FrameShape` rendered.
    """

    capture: Capture
    truth_outer: np.ndarray
    truth_holes: tuple[np.ndarray, ...]
    front_mask: np.ndarray
    pose: np.ndarray
    true_depth: np.ndarray | None = None
    surface: np.ndarray | None = None
    shape: FrameShape | None = None


def simulate_capture(
    shape: FrameShape,
    pose: np.ndarray,
    *,
    frames: int = 30,
    intrinsics: Intrinsics | None = None,
    sensor: StereoSensor = D455,
    wall_distance: float | None = 2.5,
    noise: bool = True,
    seed: int = 0,
    **model_options,
) -> SimCapture:
    """Simulate ``frames`` depth frames of ``shape`` placed by ``pose`` (local -> camera).

    ``intrinsics`` defaults to :func:`d455_intrinsics` (848 x 480); ``sensor`` sets the
    baseline and the disparity noise. ``wall_distance`` is the camera z, metres, of a
    fronto-parallel background wall (None: nothing behind the frame). ``noise=True`` applies
    the realistic :class:`StereoModel`; ``noise=False`` starts from :meth:`StereoModel.ideal`,
    the exact geometric depth rounded to 1 mm. ``model_options`` override single fields of
    that model (``shadows=True``, ``flying=0.0``, ...). The result depends only on the
    arguments: the same ``seed`` gives the same frames. Timestamps are at 30 frames/s; the
    colour image is flat per surface (grey wall, pine front, darker sides), aligned to depth.
    A scene of one solid rendered by :func:`simulate_scene` gives the same frames.

    Example:
        >>> scene = simulate_capture(paper_frame("pentagon"), pose_facing(1.2), frames=3,
        ...                          intrinsics=d455_intrinsics(212, 120), seed=7)
        >>> scene.capture.frames, scene.front_mask.shape, scene.capture.device
        (3, (120, 212), 'Intel RealSense D455 (simulated)')
    """
    scene = simulate_scene(
        [(shape, pose)],
        frames=frames,
        intrinsics=intrinsics,
        sensor=sensor,
        wall_distance=wall_distance,
        noise=noise,
        seed=seed,
        **model_options,
    )
    pose = scene.poses[0]
    return SimCapture(
        capture=scene.capture,
        truth_outer=_to_camera(pose, shape.outer),
        truth_holes=tuple(_to_camera(pose, hole) for hole in shape.holes),
        front_mask=scene.surface == _FRONT,
        pose=pose,
        true_depth=scene.true_depth,
        surface=scene.surface,
        shape=shape,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class SceneCapture:
    """A simulated capture of several solids and survey targets, with its truth.

    capture : the :class:`~fv_vision.capture.Capture` (uint16 depth (N, H, W), scale 0.001).
    true_depth : (H, W) float64, metres, the geometric depth of each centre ray (NaN where it
        hits nothing), before any sensor effect.
    surface : (H, W) uint8, what each centre ray hits first, an index into :data:`SURFACES`.
    owner : (H, W) int32, which object the centre ray hits first: ``i`` for ``solids[i]``,
        ``len(solids) + k`` for target ``k``, -1 for the wall or nothing.
    shadow : (H, W) bool, pixels the right imager cannot see (no depth in any frame); all
        False when the model has ``shadows=False``.
    shapes, poses : the solids as given, poses (4, 4) float64 local -> camera.
    targets : (T, 3) float64, metres, camera frame: the centres of the round targets, each a
        flat disc of ``target_radius`` facing the camera (fronto-parallel, so every pixel of
        a disc has the depth of its centre).
    target_hidden : per target, "" when its centre is seen (in the image, in front of the
        camera, not hidden behind anything, not in the stereo shadow), else why not.
    """

    capture: Capture
    true_depth: np.ndarray
    surface: np.ndarray
    owner: np.ndarray
    shadow: np.ndarray
    shapes: tuple[FrameShape, ...]
    poses: tuple[np.ndarray, ...]
    targets: np.ndarray
    target_radius: float
    target_hidden: tuple[str, ...]

    @property
    def target_pixels(self) -> np.ndarray:
        """(T, 2) float64 (u, v): where the targets' centres project (NaN behind the camera)."""
        pixels = np.full((len(self.targets), 2), np.nan)
        ahead = self.targets[:, 2] > 0
        pixels[ahead] = self.capture.intrinsics.project(self.targets[ahead])
        return pixels

    @property
    def target_visible(self) -> np.ndarray:
        """(T,) bool: the targets whose centre the camera sees."""
        return np.array([reason == "" for reason in self.target_hidden], bool)

    def solid_mask(self, index: int, surface: str = "front") -> np.ndarray:
        """(H, W) bool: pixels whose centre ray first hits ``surface`` of ``solids[index]``."""
        return (self.owner == index) & (self.surface == SURFACES.index(surface))


def simulate_scene(
    solids: Sequence[tuple[FrameShape, np.ndarray]],
    *,
    targets: np.ndarray | Sequence[Sequence[float]] = (),
    target_radius: float = STAKE_RADIUS,
    frames: int = 30,
    intrinsics: Intrinsics | None = None,
    sensor: StereoSensor = D455,
    wall_distance: float | None = 2.5,
    noise: bool = True,
    seed: int = 0,
    **model_options,
) -> SceneCapture:
    """Simulate ``frames`` depth frames of several solids and round targets in one view.

    solids : (shape, pose) pairs, each a :class:`FrameShape` placed by its own (4, 4) local ->
    camera pose, so one board of a frame can be moved alone. targets : (T, 3) metres, camera
    frame, the centres of flat discs of ``target_radius`` metres facing the camera (survey
    stakes, so a stake observed as a pixel has depth around it); surface ``"stake"``. The
    other arguments are those of :func:`simulate_capture`. Every sensor effect works across
    objects: any solid or target casts a stereo shadow on whatever is behind it, and flying
    pixels and edge dropouts happen at every depth edge.

    Example: two boards side by side and a stake below them, without sensor effects.

        >>> board = FrameShape("board", np.array([[0, 0], [0.3, 0], [0.3, 0.1], [0, 0.1]]))
        >>> scene = simulate_scene([(board, pose_facing(1.0, offset=(-0.35, 0))),
        ...                         (board, pose_facing(1.0, offset=(0.05, 0)))],
        ...                        targets=[[0.0, 0.2, 1.2]], frames=1,
        ...                        intrinsics=d455_intrinsics(212, 120), noise=False)
        >>> [int(np.count_nonzero(scene.owner == i)) > 0 for i in range(3)], scene.target_hidden
        ([True, True, True], ('',))
        >>> u, v = scene.target_pixels[0].round().astype(int)
        >>> SURFACES[scene.surface[v, u]], int(scene.capture.depth[0, v, u])
        ('stake', 1200)
    """
    shapes, poses = _check_solids(solids)
    centres, radius = _check_targets(targets, target_radius)
    _check_settings(frames, intrinsics, sensor, wall_distance)
    camera = intrinsics if intrinsics is not None else d455_intrinsics()
    model = _resolve_model(noise, model_options)
    objects = _Objects(
        [
            *(_Solid(shape, pose) for shape, pose in zip(shapes, poses, strict=True)),
            *(_Disc(centre, radius) for centre in centres),
        ]
    )
    scene = _render_scene(objects, camera, sensor, wall_distance, model)
    depth = _stereo_frames(scene, camera, sensor, model, frames, np.random.default_rng(seed))
    names = ", ".join(shape.name for shape in shapes) or "targets"
    capture = Capture(
        depth=depth,
        depth_scale=DEPTH_SCALE,
        intrinsics=camera,
        color=_SURFACE_RGB[scene.surface],
        timestamps=np.arange(frames) * (1000.0 / FRAME_RATE),
        device=f"Intel RealSense {sensor.name} (simulated)",
        source=f"simulated {names}",
    )
    hidden = _target_visibility(objects, len(shapes), centres, camera, sensor, wall_distance, model)
    return SceneCapture(
        capture=capture,
        true_depth=scene.depth,
        surface=scene.surface,
        owner=scene.owner,
        shadow=scene.shadow,
        shapes=shapes,
        poses=poses,
        targets=centres,
        target_radius=radius,
        target_hidden=hidden,
    )


def _check_solids(solids) -> tuple[tuple[FrameShape, ...], tuple[np.ndarray, ...]]:
    try:
        pairs = [tuple(pair) for pair in solids]
    except TypeError:
        raise FvError("solids must be a sequence of (FrameShape, pose) pairs.") from None
    poses = []
    for index, pair in enumerate(pairs):
        if len(pair) != 2:
            raise FvError(f"solids[{index}] has {len(pair)} items; expected (FrameShape, pose).")
        label = "pose" if len(pairs) == 1 else f"solids[{index}] pose"
        poses.append(_check_pose(pair[0], pair[1], label))
    return tuple(pair[0] for pair in pairs), tuple(poses)


def _check_pose(shape, pose, label: str) -> np.ndarray:
    if not isinstance(shape, FrameShape):
        raise FvError(f"shape is {type(shape).__name__}; expected a FrameShape.")
    matrix = np.array(pose, dtype=np.float64)
    check_transform(matrix, name=f"{label} (local -> camera)")
    matrix.setflags(write=False)
    return matrix


def _check_targets(targets, radius) -> tuple[np.ndarray, float]:
    centres = np.array(targets, dtype=np.float64)
    if centres.size == 0:
        centres = np.zeros((0, 3))
    if centres.ndim != 2 or centres.shape[1] != 3 or not np.isfinite(centres).all():
        raise FvError(f"targets have shape {np.shape(targets)}; expected finite (T, 3) metres.")
    if not (_at_least(radius, 0.0) and radius > 0):
        raise FvError(f"target_radius is {radius}; expected metres > 0.")
    centres.setflags(write=False)
    return centres, float(radius)


def _check_settings(frames, intrinsics, sensor, wall_distance) -> None:
    if not (isinstance(frames, int | np.integer) and frames >= 1):
        raise FvError(f"frames is {frames!r}; expected an integer >= 1.")
    if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
        raise FvError(f"intrinsics is {type(intrinsics).__name__}; expected Intrinsics or None.")
    if not isinstance(sensor, StereoSensor):
        raise FvError(f"sensor is {type(sensor).__name__}; expected a StereoSensor such as D455.")
    if wall_distance is not None and not (_at_least(wall_distance, 0.0) and wall_distance > 0):
        raise FvError(f"wall_distance is {wall_distance}; expected metres > 0 or None.")


def _resolve_model(noise: bool, options: dict) -> StereoModel:
    base = StereoModel() if noise else StereoModel.ideal()
    known = {field.name for field in dataclasses.fields(StereoModel)}
    unknown = sorted(set(options) - known)
    if unknown:
        expected = ", ".join(sorted(known))
        raise FvError(
            f"simulate_capture: unknown model option {unknown[0]!r}; expected one of {expected}."
        )
    return dataclasses.replace(base, **options)


def _to_camera(pose: np.ndarray, ring: np.ndarray) -> np.ndarray:
    local = np.column_stack([ring, np.zeros(len(ring))])
    return local @ pose[:3, :3].T + pose[:3, 3]


class _Solid:
    """The frame's prism, intersected with rays given in the camera frame."""

    def __init__(self, shape: FrameShape, pose: np.ndarray) -> None:
        self.rotation = pose[:3, :3]
        self.translation = pose[:3, 3]
        self.depth = shape.board_depth
        self.starts = np.vstack(shape.rings)
        self.ends = np.vstack([np.roll(ring, -1, axis=0) for ring in shape.rings])
        low, high = self.starts.min(axis=0), self.starts.max(axis=0)
        centre = np.array([*(low + high) / 2, -self.depth / 2])
        self.centre = self.rotation @ centre + self.translation  # camera frame
        self.radius = float(np.linalg.norm([*(high - low), self.depth]) / 2) * (1 + 1e-9)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays ``origins + t * directions``, t > 0.

        origins : (3,) or (n, 3), directions : (n, 3), camera frame. Returns t : (n,) float64
        (inf where the ray misses) and the surface hit : (n,) uint8, an index into SURFACES.
        """
        d = np.asarray(directions, np.float64)
        o = np.broadcast_to(np.asarray(origins, np.float64), d.shape)
        t_best = np.full(len(d), np.inf)
        label = np.zeros(len(d), np.uint8)
        # The bounding-sphere test runs in the camera frame, so only the few rays that pass it
        # are turned into the local frame.
        index = self._near_sphere(o, d)
        d = d[index] @ self.rotation
        o = (o[index] - self.translation) @ self.rotation
        # Components as contiguous rows: the tests below run over one coordinate at a time.
        o, d = np.ascontiguousarray(o.T), np.ascontiguousarray(d.T)
        t_sub, label_sub = t_best[index], label[index]
        for plane_z, surface in ((0.0, _FRONT), (-self.depth, _BACK)):
            self._cast_cap(o, d, plane_z, surface, t_sub, label_sub)
        for a, b in zip(self.starts, self.ends, strict=True):
            self._cast_side(o, d, a, b, t_sub, label_sub)
        t_best[index], label[index] = t_sub, label_sub
        return t_best, label

    def _near_sphere(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        # Only rays passing the bounding sphere can hit: most pixels miss a frame.
        to_centre = self.centre - o
        along = np.einsum("ij,ij->i", to_centre, d) / np.einsum("ij,ij->i", d, d)
        closest = to_centre - along[:, None] * d
        return np.flatnonzero(np.einsum("ij,ij->i", closest, closest) <= self.radius**2)

    def _cast_cap(self, o, d, plane_z, surface, t_best, label) -> None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane_z - o[2]) / d[2]
        index = np.flatnonzero((t > _EPS) & (t < t_best))
        t = t[index]
        hit = self._inside(o[0, index] + t * d[0, index], o[1, index] + t * d[1, index])
        t_best[index[hit]] = t[hit]
        label[index[hit]] = surface

    def _cast_side(self, o, d, a, b, t_best, label) -> None:
        (ax, ay), (ex, ey) = a, b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ey * (ax - o[0]) - ex * (ay - o[1])) / (ey * d[0] - ex * d[1])
        index = np.flatnonzero((t > _EPS) & (t < t_best))
        t = t[index]
        qx, qy, qz = (o[k, index] + t * d[k, index] for k in range(3))
        along = ((qx - ax) * ex + (qy - ay) * ey) / (ex * ex + ey * ey)
        hit = (along >= 0) & (along <= 1) & (qz >= -self.depth) & (qz <= 0)
        t_best[index[hit]] = t[hit]
        label[index[hit]] = _SIDE

    def _inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # Even-odd crossings over every ring at once: inside the outer loop and no hole.
        inside = np.zeros(len(x), bool)
        for (ax, ay), (bx, by) in zip(self.starts, self.ends, strict=True):
            if ay == by:
                continue
            crosses = (ay > y) != (by > y)
            x_cross = ax + (y - ay) * ((bx - ax) / (by - ay))
            inside ^= crosses & (x < x_cross)
        return inside


class _Disc:
    """A round target facing the camera (its plane is camera z = constant)."""

    def __init__(self, centre: np.ndarray, radius: float) -> None:
        self.centre = centre
        self.radius = radius

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`_Solid.cast`: t : (n,) float64 (inf on a miss), surface : (n,) uint8."""
        d = np.asarray(directions, np.float64)
        o = np.broadcast_to(np.asarray(origins, np.float64), d.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.centre[2] - o[:, 2]) / d[:, 2]
        offset = o[:, :2] + t[:, None] * d[:, :2] - self.centre[:2]
        hit = (t > _EPS) & (np.einsum("ij,ij->i", offset, offset) <= self.radius**2)
        return np.where(hit, t, np.inf), np.where(hit, _STAKE, _NONE).astype(np.uint8)


class _Objects:
    """Everything in front of the wall: the first hit over several solids and discs."""

    def __init__(self, objects: Sequence[_Solid | _Disc]) -> None:
        self.objects = tuple(objects)

    def cast(self, origins, directions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """t : (n,) float64 (inf on a miss), surface : (n,) uint8, owner : (n,) int32 (the
        index of the object hit, -1 for none)."""
        n = len(directions)
        t_best, label, owner = np.full(n, np.inf), np.zeros(n, np.uint8), np.full(n, -1, np.int32)
        for index, item in enumerate(self.objects):
            t, surface = item.cast(origins, directions)
            nearer = t < t_best
            t_best[nearer], label[nearer], owner[nearer] = t[nearer], surface[nearer], index
        return t_best, label, owner


@dataclasses.dataclass(frozen=True)
class _Scene:
    """The geometric render. depth, surface, owner, shadow, edge: (H, W). The mixed_* arrays
    hold, for pixels straddling a depth edge with every sub-ray on a surface, the flat pixel
    index, the near and far depth and the fraction of the pixel at the near depth."""

    depth: np.ndarray
    surface: np.ndarray
    owner: np.ndarray
    shadow: np.ndarray
    edge: np.ndarray
    mixed_index: np.ndarray
    mixed_near: np.ndarray
    mixed_far: np.ndarray
    mixed_cover: np.ndarray


def _render_scene(objects, camera, sensor, wall_distance, model) -> _Scene:
    height, width = camera.shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = camera.rays(u, v).reshape(-1, 3)
    depth, surface, owner = _cast_scene(objects, rays, wall_distance)
    shadow = np.zeros(depth.shape, bool)
    if model.shadows:
        shadow = _shadow_mask(objects, rays, depth, sensor.baseline)
    depth = depth.reshape(height, width)
    surface = surface.reshape(height, width)
    edge = np.zeros((height, width), bool)
    mixed = (np.zeros(0, np.intp), *np.zeros((3, 0)))
    if model.flying > 0 or model.edge_dropout > 0:
        edge, mixed = _depth_edges(objects, camera, depth, wall_distance, model)
    return _Scene(
        depth, surface, owner.reshape(height, width), shadow.reshape(height, width), edge, *mixed
    )


def _cast_scene(objects, rays, wall_distance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (camera z, NaN for no hit), surface and owner of rays from the camera origin."""
    t, surface, owner = objects.cast(np.zeros(3), rays)
    if wall_distance is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t_wall = wall_distance / rays[:, 2]
        behind = (t_wall > 0) & (t_wall < t)
        t = np.where(behind, t_wall, t)
        surface = np.where(behind, _WALL, surface).astype(np.uint8)
        owner = np.where(behind, -1, owner).astype(np.int32)
    depth = t * rays[:, 2]
    depth[~np.isfinite(depth)] = np.nan
    return depth, surface, owner


def _shadow_mask(objects, rays, depth, baseline) -> np.ndarray:
    """Pixels whose surface point the right imager, at +baseline along x, cannot see."""
    index = np.flatnonzero(np.isfinite(depth))
    points = rays[index] * depth[index, None]
    right = np.array([baseline, 0.0, 0.0])
    t, _, _ = objects.cast(right, points - right)
    shadow = np.zeros(len(depth), bool)
    shadow[index] = t < 1.0 - 1e-7
    return shadow


def _target_visibility(objects, first, centres, camera, sensor, wall_distance, model):
    """Per target, "" when the camera sees its centre, else the reason it does not."""
    return tuple(
        _hidden_reason(objects, first + k, centre, camera, sensor, wall_distance, model)
        for k, centre in enumerate(centres)
    )


def _hidden_reason(objects, index, centre, camera, sensor, wall_distance, model) -> str:
    if centre[2] <= _EPS:
        return "behind the camera"
    u, v = camera.project(centre)
    if not (-0.5 <= u < camera.width - 0.5 and -0.5 <= v < camera.height - 0.5):
        return f"outside the image at ({u:.1f}, {v:.1f})"
    ray = (centre / centre[2])[None]
    _, _, owner = _cast_scene(objects, ray, wall_distance)
    if owner[0] != index:
        return "hidden behind the wall" if owner[0] < 0 else f"hidden behind object {owner[0]}"
    if model.shadows and _shadow_mask(objects, ray, np.array([centre[2]]), sensor.baseline)[0]:
        return "in the stereo shadow of an object beside it"
    if not (model.min_z <= centre[2] <= model.max_z):
        return f"at {centre[2]:.2f} m, outside the working range"
    return ""


def _depth_edges(objects, camera, depth, wall_distance, model):
    """Pixels near depth edges, and how the edge splits each pixel that it crosses."""
    far = np.where(np.isfinite(depth), depth, np.inf)
    step = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):
            jump = np.abs(np.diff(far, axis=axis))
        jump = np.where(np.isnan(jump), 0.0, jump)  # inf - inf: both rays miss
        big = jump > model.edge_jump
        lead = [slice(None)] * 2
        lead[axis] = slice(None, -1)
        trail = list(lead)
        trail[axis] = slice(1, None)
        step[tuple(lead)] |= big
        step[tuple(trail)] |= big
    candidates = np.flatnonzero(ndimage.binary_dilation(step, np.ones((3, 3), bool)))
    samples = _subsample_depths(objects, camera, candidates, wall_distance, model.subsamples)
    near, farthest = samples.min(axis=1), samples.max(axis=1)
    with np.errstate(invalid="ignore"):
        mixed = farthest - near > model.edge_jump  # inf - inf: no sub-ray hits, no edge
    edge = np.zeros(depth.size, bool)
    edge[candidates[mixed]] = True
    edge = ndimage.binary_dilation(edge.reshape(depth.shape), np.ones((3, 3), bool))
    whole = mixed & np.isfinite(farthest)
    cover = (samples[whole] <= near[whole, None] + model.edge_jump).mean(axis=1)
    return edge, (candidates[whole], near[whole], farthest[whole], cover)


def _subsample_depths(objects, camera, pixels, wall_distance, count) -> np.ndarray:
    """(len(pixels), count²) depths of sub-pixel rays on a count x count grid, inf = no hit."""
    offsets = (np.arange(count) + 0.5) / count - 0.5
    du, dv = (grid.ravel() for grid in np.meshgrid(offsets, offsets))
    v, u = np.divmod(pixels, camera.width)
    rays = camera.rays(u[:, None] + du, v[:, None] + dv).reshape(-1, 3)
    depth, _, _ = _cast_scene(objects, rays, wall_distance)
    return np.where(np.isnan(depth), np.inf, depth).reshape(len(pixels), count * count)


def _stereo_frames(scene, camera, sensor, model, frames, rng) -> np.ndarray:
    """The D4xx model, frame by frame in disparity space: (N, H, W) uint16 depth units."""
    focal_baseline = camera.fx * sensor.baseline
    valid = np.isfinite(scene.depth) & ~scene.shadow
    disparity = np.zeros(scene.depth.shape)
    np.divide(focal_baseline, scene.depth, out=disparity, where=valid)
    rms = sensor.subpixel if model.disparity_rms is None else model.disparity_rms
    static = np.sqrt(model.static_fraction) * rms * _correlated_noise(rng, disparity.shape, model)
    fly_disparity = focal_baseline * (
        scene.mixed_cover / scene.mixed_near + (1 - scene.mixed_cover) / scene.mixed_far
    )
    edge_index = np.flatnonzero(scene.edge)
    out = np.zeros((frames, *disparity.shape), np.uint16)
    for frame in range(frames):
        d = disparity.copy()
        if model.flying > 0:
            flies = rng.random(len(fly_disparity)) < model.flying
            d.flat[scene.mixed_index[flies]] = fly_disparity[flies]
        if rms > 0:
            temporal = _correlated_noise(rng, d.shape, model)
            d += static + np.sqrt(1 - model.static_fraction) * rms * temporal
        if model.disparity_step > 0:
            d = np.round(d / model.disparity_step) * model.disparity_step
        ok = valid & (d > 0)
        if model.dropout > 0:
            ok &= rng.random(d.shape) >= model.dropout
        if model.edge_dropout > 0:
            ok.flat[edge_index] &= rng.random(len(edge_index)) >= model.edge_dropout
        out[frame] = _to_depth_units(d, ok, focal_baseline, model)
    return out


def _to_depth_units(disparity, ok, focal_baseline, model) -> np.ndarray:
    z = np.full(disparity.shape, np.inf)
    np.divide(focal_baseline, disparity, out=z, where=ok)
    units = np.round(z / DEPTH_SCALE)
    keep = ok & (z >= model.min_z) & (z <= model.max_z) & (units >= 1) & (units <= 65535)
    return np.where(keep, units, 0).astype(np.uint16)


def _correlated_noise(rng, shape, model) -> np.ndarray:
    """A zero-mean field with unit RMS per pixel, Gaussian-correlated over correlation_px."""
    field = rng.standard_normal(shape, dtype=np.float32)
    sigma = model.correlation_px
    if sigma == 0:
        return field
    field = ndimage.gaussian_filter(field, sigma, mode="wrap")
    return field / _kernel_rms(sigma)


def _kernel_rms(sigma: float) -> float:
    # The RMS of unit white noise after the filter is the root of the kernel's energy.
    radius = int(4.0 * sigma + 0.5)
    delta = np.zeros((4 * radius + 3, 4 * radius + 3))
    delta[2 * radius + 1, 2 * radius + 1] = 1.0
    kernel = ndimage.gaussian_filter(delta, sigma, mode="constant")
    return float(np.sqrt(np.sum(kernel**2)))
