"""Simulated captures of one frame or of a scene, with their truth."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..camera import D455, Intrinsics, StereoSensor
from ..capture import Capture
from ..errors import FvError
from ..transforms import apply, check_transform
from ._infrared import (
    PLATE_MARGIN,
    TAG_CELLS,
    InfraredModel,
    Tag,
    check_markers,
    check_normals,
    infrared_frames,
    tag_albedo,
)
from ._raycast import SURFACES, Disc, Objects, Plate, Solid, render, target_visibility
from ._shapes import BOARD_FACE, FrameShape, d455_intrinsics
from ._stereo import DEPTH_SCALE, StereoModel, at_least, stereo_frames

FRAME_RATE = 30.0  # frames per second, for the timestamps
STAKE_RADIUS = 0.03  # a round survey target's radius, metres
TAG_SIZE = 0.15  # the black square's side of a stake's AprilTag, metres
IR_FRAMES = 3  # infrared frames a simulated capture carries (emitter off, like fv capture's)
# Hostile sizes are refused before anything is allocated. Ten seconds at 30 frames/s is more
# than any capture the library averages; no depth camera streams more than 4096 px a side.
MAX_FRAMES = 300
MAX_IMAGE_SIDE = 4096
# The frames are held at once as uint16 (2 bytes a value): 300 frames of the largest D4xx
# stream (1280 x 800) is 0.6 GB, as much as a simulation may take.
MAX_DEPTH_VALUES = MAX_FRAMES * 1280 * 800
# RGB of each surface for the capture's colour image: grey wall, pine boards, darker end grain,
# orange survey targets.
_SURFACE_RGB = np.array(
    [[0, 0, 0], [170, 170, 165], [205, 170, 120], [160, 125, 85], [120, 95, 65], [240, 110, 30]],
    np.uint8,
)


def board_seed(scene: SimCapture) -> tuple[int, int]:
    """A seed pixel on a simulated frame's face: the middle of the board along the first edge
    of its outer loop (outer loops run counter-clockwise, so the board lies to the left).

    Example:
        >>> from fv_vision.sim import paper_frame, pose_facing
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
    ir_frames: int = IR_FRAMES,
    emitter: bool = False,
    infrared: InfraredModel | None = None,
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
    colour image is flat per surface (grey wall, pine front, darker sides), aligned to depth;
    ``ir_frames`` infrared frames, ``emitter`` and ``infrared`` are as in :func:`simulate_scene`.
    A scene of one solid rendered by :func:`simulate_scene` gives the same frames. Sizes are
    refused beyond :data:`MAX_FRAMES` frames, :data:`MAX_IMAGE_SIDE` pixels a side and
    :data:`MAX_DEPTH_VALUES` depth values in all.

    Example:
        >>> from fv_vision.sim import paper_frame, pose_facing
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
        ir_frames=ir_frames,
        emitter=emitter,
        infrared=infrared,
        **model_options,
    )
    pose = scene.poses[0]
    return SimCapture(
        capture=scene.capture,
        truth_outer=_to_camera(pose, shape.outer),
        truth_holes=tuple(_to_camera(pose, hole) for hole in shape.holes),
        front_mask=scene.surface == SURFACES.index("front"),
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
    targets : (T, 3) float64, metres, camera frame: the centres of the targets. A round one is
        a flat disc of ``target_radius`` facing the camera (fronto-parallel, so every pixel of
        a disc has the depth of its centre); one with a marker is a square plate carrying the
        tag, centred on the target.
    target_hidden : per target, "" when its centre is seen (in the image, in front of the
        camera, not hidden behind anything, not in the stereo shadow), else why not.
    markers : per target, its AprilTag 36h11 id, or None for a round target.
    tag_size : the black square's side of every tag, metres.
    tag_corners : (T, 4, 3) float64, metres, camera frame: the corners of each tag's black
        square, top-left, top-right, bottom-right, bottom-left as printed (OpenCV's order);
        NaN for round targets.
    marker_normals : (T, 3) float64, unit, camera frame: each plate's normal, towards the
        viewer (NaN for round targets).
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
    markers: tuple[int | None, ...] = ()
    tag_size: float = TAG_SIZE
    tag_corners: np.ndarray | None = None
    marker_normals: np.ndarray | None = None

    @property
    def target_pixels(self) -> np.ndarray:
        """(T, 2) float64 (u, v): where the targets' centres project (NaN behind the camera).
        A tag's centre projects where the diagonals of its projected corners cross."""
        pixels = np.full((len(self.targets), 2), np.nan)
        ahead = self.targets[:, 2] > 0
        pixels[ahead] = self.capture.intrinsics.project(self.targets[ahead])
        return pixels

    @property
    def tag_pixels(self) -> np.ndarray:
        """(T, 4, 2) float64 (u, v): where each tag's corners project, in the order of
        ``tag_corners`` (NaN for round targets and corners behind the camera)."""
        corners = np.full((len(self.targets), 4, 3), np.nan)
        if self.tag_corners is not None:
            corners = self.tag_corners
        pixels = np.full((len(self.targets), 4, 2), np.nan)
        ahead = corners[..., 2] > 0
        pixels[ahead] = self.capture.intrinsics.project(corners[ahead])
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
    markers: Sequence[int | None] | None = None,
    tag_size: float = TAG_SIZE,
    marker_normals: np.ndarray | Sequence[float] | None = None,
    frames: int = 30,
    intrinsics: Intrinsics | None = None,
    sensor: StereoSensor = D455,
    wall_distance: float | None = 2.5,
    noise: bool = True,
    seed: int = 0,
    ir_frames: int = IR_FRAMES,
    emitter: bool = False,
    infrared: InfraredModel | None = None,
    **model_options,
) -> SceneCapture:
    """Simulate ``frames`` depth frames of several solids and survey targets in one view, and
    ``ir_frames`` frames of the left infrared image.

    solids : (shape, pose) pairs, each a :class:`FrameShape` placed by its own (4, 4) local ->
    camera pose, so one board of a frame can be moved alone. targets : (T, 3) metres, camera
    frame, the centres of flat discs of ``target_radius`` metres facing the camera (survey
    stakes, so a stake observed as a pixel has depth around it); surface ``"stake"``.
    markers : one AprilTag 36h11 id per target, or None for a round disc (all None by
    default): a target with an id is a flat square plate, centred on the target, carrying the
    tag, whose black square is ``tag_size`` metres a side, in a white margin of
    :data:`PLATE_MARGIN` cells (the plate is 1.5 ``tag_size`` across). marker_normals : (3,)
    or (T, 3), camera frame, each plate's normal towards the viewer (default (0, 0, -1),
    facing the camera squarely); the tag stays upright (its top edge level).

    The infrared frames (``capture.ir``, uint8, pixel-aligned with depth) are what the left
    imager sees of the same scene under uniform ambient light (:class:`InfraredModel`: the
    optics' blur, shot and read noise with ``noise=True``, none with ``noise=False``);
    ``emitter=True`` adds the projector's dot pattern, ``ir_frames=0`` leaves ``ir`` None.
    ``infrared`` overrides the imager model. The other arguments are those of
    :func:`simulate_capture`. Every sensor effect works across objects: any solid or target
    casts a stereo shadow on whatever is behind it, and flying pixels and edge dropouts
    happen at every depth edge. The same ``seed`` gives the same depth and infrared frames;
    the infrared does not change the depth frames a seed gives.

    Example: two boards side by side and a stake below them, without sensor effects.

        >>> from fv_vision.sim import pose_facing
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

    A stake carrying tag 7 at 1 m: where its black square's top-left corner projects, and
    the infrared just inside it (the black border) and just outside (the white margin).

        >>> tagged = simulate_scene([], targets=[[0.0, 0.0, 1.0]], markers=[7], frames=1,
        ...                         intrinsics=d455_intrinsics(424, 240), noise=False)
        >>> tagged.capture.ir.shape, tagged.tag_pixels[0, 0].round(2).tolist()
        ((3, 240, 424), [196.75, 102.5])
        >>> u, v = tagged.tag_pixels[0, 0].round().astype(int)
        >>> int(tagged.capture.ir[0, v + 2, u + 2]), int(tagged.capture.ir[0, v - 2, u - 2])
        (13, 187)
    """
    shapes, poses = _check_solids(solids)
    centres, radius = _check_targets(targets, target_radius)
    tagged = check_markers(markers, len(centres))
    normals = check_normals(marker_normals, centres)
    if not (at_least(tag_size, 0.0) and tag_size > 0):
        raise FvError(f"tag_size is {tag_size}; expected metres > 0.")
    camera = _check_settings(frames, intrinsics, sensor, wall_distance)
    _check_infrared(ir_frames, camera, infrared)
    model = _resolve_model(noise, model_options)
    cell = float(tag_size) / TAG_CELLS
    plates = {
        k: Plate(centres[k], normals[k], cell * (TAG_CELLS / 2 + PLATE_MARGIN))
        for k, marker in enumerate(tagged)
        if marker is not None
    }
    objects = Objects(
        [
            *(Solid(shape, pose) for shape, pose in zip(shapes, poses, strict=True)),
            *(plates[k] if k in plates else Disc(c, radius) for k, c in enumerate(centres)),
        ]
    )
    scene = render(objects, camera, sensor, wall_distance, model)
    depth = stereo_frames(scene, camera, sensor, model, frames, np.random.default_rng(seed))
    ir = None
    if ir_frames:
        tags = {len(shapes) + k: Tag(p, tag_albedo(tagged[k]), cell) for k, p in plates.items()}
        imager = infrared or (InfraredModel() if noise else InfraredModel.ideal())
        # The projector sits between the imagers; the dots are there only with the emitter on.
        projector = np.array([sensor.baseline / 2, 0.0, 0.0]) if emitter else None
        # The infrared draws from its own stream, so a seed's depth frames stay what they were.
        rng = np.random.default_rng([seed, 1])
        ir = infrared_frames(
            objects, tags, camera, wall_distance, scene, imager, ir_frames, projector, rng
        )
    names = ", ".join(shape.name for shape in shapes) or "targets"
    capture = Capture(
        depth=depth,
        depth_scale=DEPTH_SCALE,
        intrinsics=camera,
        color=_SURFACE_RGB[scene.surface],
        ir=ir,
        timestamps=np.arange(frames) * (1000.0 / FRAME_RATE),
        device=f"Intel RealSense {sensor.name} (simulated)",
        source=f"simulated {names}",
    )
    hidden = target_visibility(objects, len(shapes), centres, camera, sensor, wall_distance, model)
    corners, plate_normals = _tag_truth(plates, len(centres), float(tag_size))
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
        markers=tagged,
        tag_size=float(tag_size),
        tag_corners=corners,
        marker_normals=plate_normals,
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
    if not (at_least(radius, 0.0) and radius > 0):
        raise FvError(f"target_radius is {radius}; expected metres > 0.")
    centres.setflags(write=False)
    return centres, float(radius)


def _check_settings(frames, intrinsics, sensor, wall_distance) -> Intrinsics:
    """The camera to render with, once every setting is known to be sane and small enough."""
    if not (isinstance(frames, int | np.integer) and frames >= 1):
        raise FvError(f"frames is {frames!r}; expected an integer >= 1.")
    if frames > MAX_FRAMES:
        raise FvError(f"frames is {frames}; expected at most {MAX_FRAMES}.")
    if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
        raise FvError(f"intrinsics is {type(intrinsics).__name__}; expected Intrinsics or None.")
    camera = intrinsics if intrinsics is not None else d455_intrinsics()
    if max(camera.width, camera.height) > MAX_IMAGE_SIDE:
        raise FvError(
            f"intrinsics are for {camera.width} x {camera.height} pixels; expected at most "
            f"{MAX_IMAGE_SIDE} pixels a side."
        )
    if int(frames) * camera.width * camera.height > MAX_DEPTH_VALUES:
        raise FvError(
            f"frames is {frames} of {camera.width} x {camera.height} pixels; expected at most "
            f"{MAX_DEPTH_VALUES:,} depth values (300 frames of 1280 x 800) in one simulation."
        )
    if not isinstance(sensor, StereoSensor):
        raise FvError(f"sensor is {type(sensor).__name__}; expected a StereoSensor such as D455.")
    if wall_distance is not None and not (at_least(wall_distance, 0.0) and wall_distance > 0):
        raise FvError(f"wall_distance is {wall_distance}; expected metres > 0 or None.")
    return camera


def _tag_truth(plates: dict, count: int, tag_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Each target's tag corners (T, 4, 3) and plate normal (T, 3); NaN for round targets."""
    corners = np.full((count, 4, 3), np.nan)
    normals = np.full((count, 3), np.nan)
    for k, plate in plates.items():
        corners[k] = plate.corners(tag_size / 2)
        normals[k] = plate.normal
    return corners, normals


def _check_infrared(ir_frames, camera: Intrinsics, infrared) -> None:
    if not (isinstance(ir_frames, int | np.integer) and 0 <= ir_frames <= MAX_FRAMES):
        raise FvError(f"ir_frames is {ir_frames!r}; expected an integer from 0 to {MAX_FRAMES}.")
    if int(ir_frames) * camera.width * camera.height > MAX_DEPTH_VALUES:
        raise FvError(
            f"ir_frames is {ir_frames} of {camera.width} x {camera.height} pixels; expected at "
            f"most {MAX_DEPTH_VALUES:,} infrared values in one simulation."
        )
    if infrared is not None and not isinstance(infrared, InfraredModel):
        raise FvError(f"infrared is {type(infrared).__name__}; expected an InfraredModel or None.")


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
    return apply(pose, local)
