"""The left imager's infrared image: what each pixel's rays hit, under uniform ambient light,
with the printed tags on the marker plates, blurred by the optics, exposed and read out with
shot and read noise; with the emitter on, the projector's dots land on whatever they hit."""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np
from scipy import ndimage

from ..errors import FvError
from ..markers import TAG_CELLS, TAG_IDS
from ._raycast import Plate, cast_scene
from ._stereo import at_least

#: White cells of quiet zone on each side of the black square: a plate is 12 cells across, so
#: the detector sees a clean white ring round the border and the plate's depth edge (flying
#: pixels, dropouts) stays two cells clear of the tag.
PLATE_MARGIN = 2
TAG_DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11

# Near-infrared (850 nm) reflectance of each surface, in the order of SURFACES: grey wall, pine
# faces (the sawn front brighter than the sides and back), the orange paint of round targets.
_ALBEDO = np.array([0.0, 0.45, 0.65, 0.55, 0.5, 0.75])
# A tag printed with carbon toner on white plastic: toner absorbs near infrared.
_WHITE, _BLACK = 0.85, 0.05
# The projector's pattern is a property of the camera, not of the capture: one fixed pattern.
_DOT_PATTERN_SEED = 455
# The dot pattern spans tan(angle) in [-1.3, 1.3] about the projector's axis, wider than any
# D4xx depth field of view (87 degrees: tan 0.95).
_DOT_FIELD = 1.3
# Rays cast at once when supersampling, to bound the memory of a large image.
_CHUNK = 1 << 16


@dataclasses.dataclass(frozen=True)
class InfraredModel:
    """How the left imager turns the scene into an 8-bit infrared image.

    exposure : digital numbers (DN) of a surface of albedo 1 under the ambient light (220: the
        white of a tag plate reads about 190, its black about 11, the wall about 100).
    gain : DN per photo-electron, which sets the shot noise (0.02: the white reads 2 DN RMS).
    read_noise : DN RMS added to every pixel by the readout (1.0).
    blur : the optics' point spread, the standard deviation of a Gaussian, px (0.7).
    subsamples : rays per axis through the pixels on and round a tag where the brightness
        changes (4, so 16 stratified, jittered rays a pixel: the tags' edges are anti-aliased
        without a bias; nothing is measured at the other edges in the infrared).
    dot_pitch : the emitter's dot spacing, radians (4 px at the D455's 428 px focal length).
    dot_power : a dot's energy at 1 m from the projector on a surface of albedo 1, in units of
        one pixel of albedo 1 (5.0: a dot at 1 m saturates the white of a plate, one at 2.5 m
        adds about 30 DN to the wall); it falls with the square of the distance.

    Example:
        >>> InfraredModel().blur, InfraredModel.ideal().read_noise
        (0.7, 0.0)
    """

    exposure: float = 220.0
    gain: float = 0.02
    read_noise: float = 1.0
    blur: float = 0.7
    subsamples: int = 4
    dot_pitch: float = 4.0 / 428.0
    dot_power: float = 5.0

    def __post_init__(self) -> None:
        for name in ("exposure", "gain", "read_noise", "blur", "dot_power"):
            if not at_least(getattr(self, name), 0.0):
                raise FvError(f"infrared {name} is {getattr(self, name)}; expected a number >= 0.")
        if not (isinstance(self.subsamples, int) and self.subsamples >= 1):
            raise FvError(f"infrared subsamples is {self.subsamples!r}; expected an integer >= 1.")
        if not (at_least(self.dot_pitch, 0.0) and self.dot_pitch >= 1e-3):
            raise FvError(f"infrared dot_pitch is {self.dot_pitch}; expected radians >= 0.001.")

    @classmethod
    def ideal(cls) -> InfraredModel:
        """A noiseless imager: the optics' blur and the 8-bit rounding only."""
        return cls(gain=0.0, read_noise=0.0)


def tag_albedo(marker: int) -> np.ndarray:
    """(8, 8) float64: the albedo of each cell of AprilTag 36h11 ``marker``, row 0 at the top.

    Example:
        >>> cells = tag_albedo(0)
        >>> cells.shape, bool((cells[0] < 0.5).all())     # the black border
        ((8, 8), True)
    """
    dictionary = cv2.aruco.getPredefinedDictionary(TAG_DICTIONARY)
    image = cv2.aruco.generateImageMarker(dictionary, int(marker), TAG_CELLS, borderBits=1)
    return np.where(image > 127, _WHITE, _BLACK)


@dataclasses.dataclass(frozen=True)
class Tag:
    """A tag on a plate: the plate, its cells' albedo (8, 8) and the cell side, metres."""

    plate: Plate
    cells: np.ndarray
    cell: float


def infrared_frames(
    objects, tags: dict[int, Tag], camera, wall_distance, scene, model, frames, projector, rng
) -> np.ndarray:
    """(frames, H, W) uint8: the left imager's infrared frames of the rendered ``scene``.

    tags : object index -> its :class:`Tag`. projector : None with the emitter off, else
    where the emitter is, (3,) metres, camera frame: its dots land on the scene.
    """
    radiance = _radiance(objects, tags, camera, wall_distance, scene, model, rng)
    if projector is not None:
        radiance += _dots(objects, tags, camera, wall_distance, model, projector)
    signal = model.exposure * ndimage.gaussian_filter(radiance, model.blur, mode="nearest")
    return _read_out(signal.astype(np.float32), model, frames, rng)


def _radiance(objects, tags, camera, wall_distance, scene, model, rng) -> np.ndarray:
    """(H, W) float64 albedo seen by each pixel: its centre ray's, and on and round the tags
    the mean over the pixel's area where the brightness changes."""
    radiance = _ALBEDO[scene.surface]
    on_tags = np.isin(scene.owner, list(tags))
    if not on_tags.any():
        return radiance
    pixels = np.flatnonzero(on_tags)
    v, u = np.divmod(pixels, camera.width)
    points = camera.rays(u, v) * scene.depth.flat[pixels][:, None]
    radiance.flat[pixels] = _albedo(
        scene.surface.flat[pixels], scene.owner.flat[pixels], points, tags
    )
    # Where the centre rays of a pixel and its neighbours see the same brightness, the pixel's
    # whole area does too (features far smaller than a pixel aside). Only the tags' edges are
    # measured in the infrared, so the other edges are left as their centre rays see them.
    near = ndimage.binary_dilation(on_tags, np.ones((3, 3), bool))
    changes = ndimage.maximum_filter(radiance, 3) - ndimage.minimum_filter(radiance, 3) > 0
    pixels = np.flatnonzero(near & changes)
    for start in range(0, len(pixels), _CHUNK):
        chunk = pixels[start : start + _CHUNK]
        radiance.flat[chunk] = _supersample(objects, tags, camera, wall_distance, chunk, model, rng)
    return radiance


def _supersample(objects, tags, camera, wall_distance, pixels, model, rng) -> np.ndarray:
    """(len(pixels),) mean albedo over each pixel from count² stratified, jittered rays."""
    count = model.subsamples
    strata = np.arange(count)
    du, dv = (grid.ravel() for grid in np.meshgrid(strata, strata))
    jitter = rng.random((2, len(pixels), count * count))
    v, u = np.divmod(pixels, camera.width)
    rays = camera.rays(
        u[:, None] + (du + jitter[0]) / count - 0.5, v[:, None] + (dv + jitter[1]) / count - 0.5
    ).reshape(-1, 3)
    depth, surface, owner = cast_scene(objects, rays, wall_distance)
    albedo = _albedo(surface, owner, rays * depth[:, None], tags)
    return albedo.reshape(len(pixels), count * count).mean(axis=1)


def _albedo(surface, owner, points, tags) -> np.ndarray:
    """(n,) albedo of hits: by surface, and by the printed cell on a tag's plate."""
    albedo = _ALBEDO[surface]
    for index, tag in tags.items():
        on = np.flatnonzero(owner == index)
        if len(on) == 0:
            continue
        right, down = tag.plate.local(points[on])
        column = np.floor(right / tag.cell + TAG_CELLS / 2).astype(np.intp)
        row = np.floor(down / tag.cell + TAG_CELLS / 2).astype(np.intp)
        printed = (column >= 0) & (column < TAG_CELLS) & (row >= 0) & (row < TAG_CELLS)
        value = np.full(len(on), _WHITE)
        value[printed] = tag.cells[row[printed], column[printed]]
        albedo[on] = value
    return albedo


def _dots(objects, tags, camera, wall_distance, model, projector) -> np.ndarray:
    """(H, W) float64: the energy of the projector's dots where the left imager sees them."""
    height, width = camera.shape
    pattern = _dot_pattern(model.dot_pitch)
    # Only dots that can land in the image: its field seen from the projector, with room for
    # the parallax of a surface at 0.3 m.
    slack = abs(projector[0]) / 0.3 + 2 * model.dot_pitch
    low_x, low_y = (-camera.ppx - 0.5) / camera.fx - slack, (-camera.ppy - 0.5) / camera.fy - slack
    high_x = (width - 0.5 - camera.ppx) / camera.fx + slack
    high_y = (height - 0.5 - camera.ppy) / camera.fy + slack
    x, y = pattern[:, 0], pattern[:, 1]
    keep = (x >= low_x) & (x <= high_x) & (y >= low_y) & (y <= high_y)
    rays = np.column_stack([x[keep], y[keep], np.ones(int(keep.sum()))])
    depth, surface, owner = cast_scene(objects, rays, wall_distance, projector)
    hit = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    points = projector + rays[hit] * (depth[hit] - projector[2])[:, None]
    seen = _seen_from_camera(objects, points)
    points, hit = points[seen], hit[seen]
    distance = np.linalg.norm(points - projector, axis=1)
    energy = model.dot_power * _albedo(surface[hit], owner[hit], points, tags) / distance**2
    return _splat(camera, camera.project(points), energy)


def _seen_from_camera(objects, points) -> np.ndarray:
    """(n,) bool: points the left imager sees (nothing between it and them)."""
    t, _, _ = objects.cast(np.zeros(3), points)
    return (points[:, 2] > 0) & (t >= 1.0 - 1e-7)


def _splat(camera, pixels, energy) -> np.ndarray:
    """(H, W) float64: ``energy`` shared bilinearly between the four pixels round each of
    ``pixels`` (n, 2) (u, v)."""
    height, width = camera.shape
    image = np.zeros(height * width)
    u0, v0 = np.floor(pixels[:, 0]), np.floor(pixels[:, 1])
    fu, fv = pixels[:, 0] - u0, pixels[:, 1] - v0
    for du, dv, weight in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)),
                           (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):  # fmt: skip
        u, v = (u0 + du).astype(np.intp), (v0 + dv).astype(np.intp)
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        index = v[inside] * width + u[inside]
        image += np.bincount(index, (energy * weight)[inside], minlength=height * width)
    return image.reshape(height, width)


@functools.lru_cache(maxsize=4)
def _dot_pattern(pitch: float) -> np.ndarray:
    """(K, 2) float64: the dots' directions, tan of the angles (x right, y down) from the
    projector's axis: a grid of ``pitch`` with each dot moved at random within it."""
    steps = np.arange(-_DOT_FIELD, _DOT_FIELD, pitch)
    x, y = (grid.ravel() for grid in np.meshgrid(steps, steps))
    rng = np.random.default_rng(_DOT_PATTERN_SEED)
    jitter = (rng.random((2, len(x))) - 0.5) * 0.7 * pitch
    pattern = np.column_stack([x + jitter[0], y + jitter[1]])
    pattern.setflags(write=False)
    return pattern


def _read_out(signal: np.ndarray, model: InfraredModel, frames: int, rng) -> np.ndarray:
    """(frames, H, W) uint8: the exposed signal (DN) with shot and read noise, clipped."""
    out = np.empty((frames, *signal.shape), np.uint8)
    if model.gain == 0 and model.read_noise == 0:
        out[:] = np.clip(np.round(signal), 0, 255)
        return out
    sigma = np.sqrt(model.gain * np.maximum(signal, 0) + model.read_noise**2)
    for frame in range(frames):
        noisy = signal + sigma * rng.standard_normal(signal.shape, dtype=np.float32)
        out[frame] = np.clip(np.round(noisy), 0, 255)
    return out


def check_markers(markers, count: int) -> tuple[int | None, ...]:
    """One marker id (or None) per target, each an AprilTag 36h11 id."""
    if markers is None:
        return (None,) * count
    values = tuple(markers)
    if len(values) != count:
        raise FvError(f"markers has {len(values)} entries; expected one per target ({count}).")
    for index, value in enumerate(values):
        ok = value is None or (isinstance(value, int | np.integer) and not isinstance(value, bool))
        if not ok or (value is not None and value not in TAG_IDS):
            raise FvError(
                f"markers[{index}] is {value!r}; expected an AprilTag 36h11 id from 0 to "
                f"{TAG_IDS[-1]}, or None for a round target."
            )
    return tuple(None if value is None else int(value) for value in values)


def check_normals(normals, centres: np.ndarray) -> np.ndarray:
    """(T, 3) unit normals of the plates, each facing the camera; default fronto-parallel."""
    count = len(centres)
    if normals is None:
        return np.tile([0.0, 0.0, -1.0], (count, 1))
    values = np.array(normals, dtype=np.float64)
    if values.shape == (3,):
        values = np.tile(values, (count, 1))
    if values.shape != (count, 3) or not np.isfinite(values).all():
        raise FvError(
            f"marker_normals have shape {np.shape(normals)}; expected finite (3,) or ({count}, 3)."
        )
    length = np.linalg.norm(values, axis=1)
    if (length == 0).any():
        raise FvError("marker_normals has a zero vector; expected directions.")
    values = values / length[:, None]
    for index, (normal, centre) in enumerate(zip(values, centres, strict=True)):
        if abs(normal[1]) > math.cos(math.radians(5)):
            raise FvError(
                f"marker_normals[{index}] is {normal.round(3).tolist()}; expected a plate "
                "standing upright (a normal more than 5 degrees off the camera's y axis)."
            )
        if normal @ centre >= 0:
            raise FvError(
                f"marker_normals[{index}] is {normal.round(3).tolist()}; expected a plate "
                "facing the camera (normal towards the viewer)."
            )
    return values
