"""The exact geometric render: rays through pixel centres (and sub-pixels at depth edges)
cast at solids, round targets, square marker plates and the wall."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from ._shapes import FrameShape

# What the centre ray of a pixel hits first; SimCapture.surface holds the index.
SURFACES = ("none", "wall", "front", "side", "back", "stake")
_NONE, _WALL, _FRONT, _SIDE, _BACK, _STAKE = range(6)

_EPS = 1e-9


class Solid:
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


class Disc:
    """A round target facing the camera (its plane is camera z = constant)."""

    def __init__(self, centre: np.ndarray, radius: float) -> None:
        self.centre = centre
        self.radius = radius

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`Solid.cast`: t : (n,) float64 (inf on a miss), surface : (n,) uint8."""
        d = np.asarray(directions, np.float64)
        o = np.broadcast_to(np.asarray(origins, np.float64), d.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.centre[2] - o[:, 2]) / d[:, 2]
        offset = o[:, :2] + t[:, None] * d[:, :2] - self.centre[:2]
        hit = (t > _EPS) & (np.einsum("ij,ij->i", offset, offset) <= self.radius**2)
        return np.where(hit, t, np.inf), np.where(hit, _STAKE, _NONE).astype(np.uint8)


class Plate:
    """A square plate carrying a printed tag, with its centre on the target.

    centre : (3,) metres, camera frame. normal : (3,) unit, pointing from the plate towards
    the viewer. The plate's own axes: ``down`` is the camera's +y laid into the plate's
    plane (a stake's plate stands upright), ``right = normal x down``; for a plate facing the
    camera squarely they are the camera's +y and +x, so the tag is seen as printed.
    half : half the plate's side, metres.
    """

    def __init__(self, centre: np.ndarray, normal: np.ndarray, half: float) -> None:
        self.centre = centre
        self.normal = normal
        down = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
        self.down = down / np.linalg.norm(down)
        self.right = np.cross(normal, self.down)
        self.half = half

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`Solid.cast`: t : (n,) float64 (inf on a miss), surface : (n,) uint8."""
        d = np.asarray(directions, np.float64)
        o = np.broadcast_to(np.asarray(origins, np.float64), d.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((self.centre - o) @ self.normal) / (d @ self.normal)
        a, b = self.local(o + t[:, None] * d)
        hit = (t > _EPS) & (np.abs(a) <= self.half) & (np.abs(b) <= self.half)
        return np.where(hit, t, np.inf), np.where(hit, _STAKE, _NONE).astype(np.uint8)

    def local(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, 3) camera frame on the plate's plane -> (right, down) metres from its centre."""
        offset = points - self.centre
        return offset @ self.right, offset @ self.down

    def corners(self, half: float) -> np.ndarray:
        """(4, 3) metres, camera frame: the corners of the centred square of half side ``half``,
        top-left, top-right, bottom-right, bottom-left (the order OpenCV reports a marker's)."""
        signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64) * half
        return self.centre + signs[:, :1] * self.right + signs[:, 1:] * self.down


class Objects:
    """Everything in front of the wall: the first hit over several solids, discs and plates."""

    def __init__(self, objects: Sequence[Solid | Disc | Plate]) -> None:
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
class Render:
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


def render(objects, camera, sensor, wall_distance, model) -> Render:
    height, width = camera.shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = camera.rays(u, v).reshape(-1, 3)
    depth, surface, owner = cast_scene(objects, rays, wall_distance)
    shadow = np.zeros(depth.shape, bool)
    if model.shadows:
        shadow = _shadow_mask(objects, rays, depth, sensor.baseline)
    depth = depth.reshape(height, width)
    surface = surface.reshape(height, width)
    edge = np.zeros((height, width), bool)
    mixed = (np.zeros(0, np.intp), *np.zeros((3, 0)))
    if model.flying > 0 or model.edge_dropout > 0:
        edge, mixed = _depth_edges(objects, camera, depth, wall_distance, model)
    return Render(
        depth, surface, owner.reshape(height, width), shadow.reshape(height, width), edge, *mixed
    )


def cast_scene(
    objects, rays, wall_distance, origin: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (camera z, NaN for no hit), surface and owner of rays from the camera origin (or
    from ``origin``, (3,) metres, camera frame: the projector's rays)."""
    start = np.zeros(3) if origin is None else origin
    t, surface, owner = objects.cast(start, rays)
    if wall_distance is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t_wall = (wall_distance - start[2]) / rays[:, 2]
        behind = (t_wall > 0) & (t_wall < t)
        t = np.where(behind, t_wall, t)
        surface = np.where(behind, _WALL, surface).astype(np.uint8)
        owner = np.where(behind, -1, owner).astype(np.int32)
    depth = start[2] + t * rays[:, 2]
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


def target_visibility(objects, first, centres, camera, sensor, wall_distance, model):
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
    _, _, owner = cast_scene(objects, ray, wall_distance)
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
    depth, _, _ = cast_scene(objects, rays, wall_distance)
    return np.where(np.isnan(depth), np.inf, depth).reshape(len(pixels), count * count)
