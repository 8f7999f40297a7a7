"""How far an element's deviation can be off: the 95 % band of its Hausdorff distance.

Two things move a measured vertex from where the element really is: the registration (the
camera's pose in the project frame, known to its covariance from the stakes) and the
outline (a corner found to a fraction of a pixel in the image, lifted onto the measured
plane). The pose moves every vertex of a view together; the outline moves each on its own.
:func:`deviation_uncertainty` draws both many times (a fixed seed, so a check gives the same
figure every run) and takes the spread of the Hausdorff distance they give, so that the
correlation of the vertices through the pose and the maximum in the Hausdorff distance are
both honoured without a linearisation.

The band decides the verdict (DESIGN.md): PASS when the Hausdorff distance plus its
uncertainty is within the tolerance, FAIL when minus its uncertainty it is beyond, and
INCONCLUSIVE when the tolerance lies inside the band.

Example: three corners 2 m ahead, seen 5 mm off their plan, with a pose known to 1 mm and
1 mrad and corners to 0.4 px.

    >>> from fv_vision.camera import Intrinsics
    >>> cam = Intrinsics(width=640, height=480, fx=400.0, fy=400.0, ppx=320.0, ppy=240.0)
    >>> corners = np.array([[0.0, 0.0, 2.0], [0.3, 0.0, 2.0], [0.3, 0.3, 2.0]])
    >>> noise = corner_covariances(corners, cam, np.array([0.0, 0.0, -1.0]), 2.0, 0.4)
    >>> pose = np.diag([1e-6] * 6)
    >>> band = deviation_uncertainty(corners, noise, corners + [0.005, 0, 0], np.eye(4), pose)
    >>> 0.004 < band < 0.012
    True
"""

from __future__ import annotations

import numpy as np

from fv_vision.camera import Intrinsics

__all__ = ["corner_covariances", "corner_sigma_px", "deviation_uncertainty", "verdict_of"]

#: The two-sided 95 % quantile of a normal distribution: the band is this many sigmas.
Z95 = 1.959964
# The measured figure's own bias above the truth is taken this many times the draws' (see
# deviation_uncertainty).
_BIAS_TIMES = 1.0
# Draws of the pose and the corners; the band's own error is about 1/sqrt(2 * draws) of it.
_DRAWS = 400
# A corner's error along each image axis, pixels: a fixed part (the digital edge's
# quantisation and the cleaning) and a share of the edge's lateral noise (the depth noise
# seen across the edge). Fitted on simulated 30-frame D455 captures of the paper's frames
# at 1-3 m, turned up to 25°: corner errors of 0.37-0.67 px RMS (in the plane, both axes).
_CORNER_FIXED_PX = 0.33
_CORNER_EDGE_SHARE = 0.25


def corner_sigma_px(edge_noise_px: float) -> float:
    """One image axis's sigma of an outline corner, pixels, for an edge whose boundary
    pixels wander ``edge_noise_px`` (1 sigma) across it."""
    return float(np.hypot(_CORNER_FIXED_PX, _CORNER_EDGE_SHARE * edge_noise_px))


def corner_covariances(
    corners: np.ndarray,
    intrinsics: Intrinsics,
    normal: np.ndarray,
    d: float,
    edge_noise_px: float,
) -> np.ndarray:
    """The covariance of outline corners that lie on the plane ``normal . p + d = 0``.

    corners : (K, 3) float64, metres, camera frame. A corner is found in the image to
    :func:`corner_sigma_px` on each axis and lifted along its ray onto the plane, so its
    covariance is that of the pixel carried by the lift's Jacobian (the foreshortening of a
    turned face included). Returns (K, 3, 3) float64, m², camera frame.
    """
    corners = np.asarray(corners, np.float64).reshape(-1, 3)
    normal = np.asarray(normal, np.float64)
    u, v = intrinsics.project(corners).T
    jacobian = np.empty((len(corners), 3, 2))
    for axis, (du, dv) in enumerate(((0.5, 0.0), (0.0, 0.5))):
        ahead = _lift(intrinsics, u + du, v + dv, normal, d)
        behind = _lift(intrinsics, u - du, v - dv, normal, d)
        jacobian[:, :, axis] = ahead - behind
    sigma = corner_sigma_px(edge_noise_px)
    return sigma**2 * jacobian @ np.swapaxes(jacobian, 1, 2)


def _lift(intrinsics: Intrinsics, u, v, normal, d) -> np.ndarray:
    rays = intrinsics.rays(u, v)
    return rays * (-d / (rays @ normal))[:, None]


def deviation_uncertainty(
    measured_camera: np.ndarray,
    covariances: np.ndarray,
    planned: np.ndarray,
    matrix: np.ndarray,
    pose_covariance: np.ndarray | None,
    *,
    draws: int = _DRAWS,
    seed: int = 0,
) -> float:
    """The half-width, metres, of the 95 % band of the Hausdorff distance of matched vertices.

    measured_camera : (M, 3) float64, metres, camera frame, the matched measured vertices;
    covariances : (M, 3, 3) their own (outline) covariance, m², camera frame (0 for none);
    planned : (M, 3) the planned vertices they pair with, metres, project frame (exact);
    matrix : (4, 4) camera → project; pose_covariance : (6, 6) or (7, 7) as
    :class:`fv_bim.results.Registration` defines it (a turn ``w`` about the camera frame's
    axes, a shift in the project frame, the log of a scale), or None when unknown (the pose
    then adds nothing). Returns 0 (to rounding) when nothing moves the vertices, NaN for no
    vertices.
    """
    measured_camera = np.asarray(measured_camera, np.float64).reshape(-1, 3)
    planned = np.asarray(planned, np.float64).reshape(-1, 3)
    if len(measured_camera) == 0:
        return float("nan")
    rng = np.random.default_rng(seed)
    covariances = np.asarray(covariances, np.float64).reshape(-1, 3, 3)
    points = measured_camera[None] + _draw(rng, covariances, draws)  # (draws, M, 3)
    linear, shift = matrix[:3, :3], matrix[:3, 3]
    if pose_covariance is not None:
        pose = rng.multivariate_normal(np.zeros(len(pose_covariance)), pose_covariance, draws)
        turn, moved = pose[:, :3], pose[:, 3:6]
        # A small turn w carries p to p + w x p; a scale by exp(ds).
        points = points + np.cross(turn[:, None, :], points)
        if len(pose_covariance) == 7:
            points = points * np.exp(pose[:, 6])[:, None, None]
        shift = shift + moved[:, None, :]
    project = points @ linear.T + shift
    spread = np.linalg.norm(project - planned[None], axis=2).max(axis=1)
    nominal = float(np.linalg.norm(_to_project(matrix, measured_camera) - planned, axis=1).max())
    # A maximum of noisy distances lies above the true one: the draws, about the measured
    # figure, show that bias over it, and the measured figure carries it too, so the band
    # takes it once more beside their spread (95 % of |draw - measured|). On simulated views
    # with the noise the band assumes this covers the truth 92-94 % of the time from 3 mm of
    # deviation up, and 83 % with none at all, where a maximum of noise is all there is
    # (test_uncertainty.py); on whole simulated checks see docs/report.md.
    bias = max(float(spread.mean()) - nominal, 0.0)
    return float(np.percentile(np.abs(spread - nominal), 95.0) + _BIAS_TIMES * bias)


def _draw(rng: np.random.Generator, covariances: np.ndarray, draws: int) -> np.ndarray:
    """(draws, M, 3) normal draws, each vertex with its own (3, 3) covariance."""
    values, vectors = np.linalg.eigh(covariances)
    scale = vectors * np.sqrt(np.clip(values, 0.0, None))[:, None, :]
    unit = rng.standard_normal((draws, len(covariances), 3))
    return np.einsum("mij,dmj->dmi", scale, unit)


def _to_project(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def verdict_of(hausdorff: float, uncertainty: float, tolerance: float) -> str:
    """PASS, FAIL or INCONCLUSIVE: the Hausdorff distance's 95 % band against the tolerance.

    >>> verdict_of(0.010, 0.003, 0.020), verdict_of(0.019, 0.003, 0.020), verdict_of(0.03, 0.003, 0.02)
    ('PASS', 'INCONCLUSIVE', 'FAIL')
    """
    if not np.isfinite(uncertainty) or uncertainty <= 0.0:
        return "PASS" if hausdorff <= tolerance else "FAIL"
    if hausdorff + uncertainty < tolerance:
        return "PASS"
    if hausdorff - uncertainty > tolerance:
        return "FAIL"
    return "INCONCLUSIVE"
