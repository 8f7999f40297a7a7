"""The camera→project transform, from staked reference points seen in the capture.

Each stake is known twice: surveyed in the project frame (:mod:`fv_bim.stakes`) and observed in
the capture. :func:`register` finds the rigid motion (or, when asked, the similarity) that
carries the observations onto the surveyed points. A stake observed as a pixel with the depth
around it (a :class:`~fv_bim.stakes.StakeSighting`) is weighed as it was measured: the fit
minimises each stake's pixel error (u, v) and depth error, and the survey's error carried into
them, each whitened by its standard deviation (pixels, metres), robustly (Huber), starting
from the least-squares rigid motion of the deprojected points (Kabsch). Camera-frame points
(``name,x,y,z``) have no pixel: for them that 3D fit (Kabsch, with Umeyama's scale) is the
answer, each coordinate given one standard deviation. Either way the fit reports each
stake's residual, the pose's covariance and the RMS the standard deviations predict; and with
four or more stakes it finds a wrong stake — a typo in the survey, a swapped name — from the
largest set of stakes that agree with each other: a stake that they place far from where it
was surveyed is named, left out, and the fit is made without it. It refuses, with one sentence
saying why, what cannot give a trustworthy transform: fewer than three stakes whose names
join, stakes on one line, and a fit whose RMS exceeds a limit. :func:`read_transform` reads a
transform JSON back.

Example: four stakes seen by a camera 2 m in front, turned 90° about the vertical.

    >>> project = {"S1": [0.0, 0.0, 0.0], "S2": [1.0, 0.0, 0.0], "S3": [0.0, 1.0, 0.0],
    ...            "S4": [0.0, 0.0, 1.0]}
    >>> camera = {n: [-y, -z, x + 2.0] for n, (x, y, z) in project.items()}
    >>> fit = register(camera, project)
    >>> fit.to_project(np.array([0.0, 1.0, 2.0])).round(9) + 0.0     # a point 1 m below the lens
    array([ 0., 0., -1.])
    >>> round(1000 * fit.rms, 6), fit.rejected
    (0.0, ())
"""

from __future__ import annotations

import itertools
import json
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fv_vision.camera import Intrinsics
from fv_vision.errors import FvWarning, RegistrationError, StakeError
from fv_vision.transforms import apply, check_transform, invert

from .results import Registration, camera_point_jacobians, project_point_jacobians

if TYPE_CHECKING:
    from .stakes import StakeSighting

__all__ = [
    "register",
    "register_capture",
    "read_transform",
    "DEFAULT_MAX_RMS",
    "DEFAULT_SIGMA_SURVEY",
    "DEFAULT_SIGMA_POINT",
]

#: The registration RMS, metres, above which :func:`register` refuses the fit.
DEFAULT_MAX_RMS = 0.02
#: The standard deviation, metres, of each coordinate of a surveyed stake (a total station).
DEFAULT_SIGMA_SURVEY = 0.002
#: The standard deviation, metres, of each coordinate of a camera-frame observation, which
#: comes with no noise model of its own: a point read off a D455 at about 2 m, where a pixel
#: picked by hand is 4.7 mm across (fx 428 px) and a 30-frame depth is good to about 5 mm.
DEFAULT_SIGMA_POINT = 0.005
# Whitened residuals beyond this many standard deviations weigh linearly (Huber): a stake a
# little off, short of the wrong-stake limit, pulls less than least squares would let it;
# within it the fit is least squares, whose Gauss-Newton covariance is the one reported.
_HUBER_SIGMAS = 2.0
# Metres: the step of the central differences that give d(u, v, z) / d(camera point).
_STEP = 1e-6
# Stakes whose RMS distance from their best-fit line is below this (metres, or this fraction
# of their spread) leave the rotation about that line to the noise: refused as collinear.
_MIN_OFF_LINE = 0.01
_MIN_OFF_LINE_FRACTION = 1e-3
# A stake is wrong when the others place it further off than the larger of this many times
# the RMS of the others and ``_OUTLIER_OVER_MAX_RMS`` times the RMS limit.
_OUTLIER_SIGMAS = 5.0
_OUTLIER_OVER_MAX_RMS = 1.25
# Triples tried in the search for the stakes that agree (all of them up to 15 stakes).
_MAX_TRIPLES = 455


def register(
    camera_points: Mapping[str, np.ndarray | StakeSighting],
    project_points: Mapping[str, np.ndarray],
    *,
    intrinsics: Intrinsics | None = None,
    sigma_survey: float = DEFAULT_SIGMA_SURVEY,
    sigma_point: float = DEFAULT_SIGMA_POINT,
    similarity: bool = False,
    max_rms: float = DEFAULT_MAX_RMS,
    outlier: float | None = None,
) -> Registration:
    """The transform carrying observed stakes onto their surveyed positions, weighed by how
    well each was measured.

    camera_points : stake name → the observation: either a
        :class:`~fv_bim.stakes.StakeSighting` (pixel and depth with their standard deviations,
        :func:`fv_bim.stakes.sightings`; then ``intrinsics`` is needed), or a (3,) float camera
        point, metres, camera frame. One kind for all stakes.
    project_points : stake name → (3,) float, metres, project frame (the survey). Surveyed
        stakes that were not observed are ignored; an observation of a stake that was not
        surveyed is refused.
    intrinsics : the capture's, to project the stakes into its image (sightings only).
    sigma_survey : metres, the standard deviation of each surveyed coordinate.
    sigma_point : metres, the standard deviation of each coordinate of a camera point.
    similarity : fit a scale as well (Umeyama); otherwise the motion is rigid.
    max_rms : metres; a fit whose RMS over the stakes it uses is larger is refused.
    outlier : metres; with four or more stakes, a stake that the others place further off than
        this is left out, with an :class:`FvWarning` naming it — as long as those that agree
        are more than half of the stakes beyond the third (so one of 4 or 5, two of 6 or 7).
        Default: the larger of 1.25 × ``max_rms`` and 5 × the RMS of the stakes that agree.
        Exactly three stakes are never judged: nothing could tell which one is wrong.

    Returns a :class:`~fv_bim.results.Registration`: the (4, 4) camera→project matrix, the RMS
    of the used stakes' distances from their surveyed points (the observed point carried to
    the project frame), each stake's residual (used or not), the names left out, the pose's
    covariance and the RMS the standard deviations predict. Sightings are fitted on their
    pixels and depths (the module's docstring); camera points by Kabsch, the least-squares
    fit for equal, round spreads. Raises :class:`RegistrationError` (one sentence) as
    described above.

    Example: four stakes about 2 m away seen as pixels (to 1 px) with their depths (to 3 mm),
    surveyed to 2 mm; how far a point 1 m in front of the camera can be off (1 sigma, mm).
    (``+ 0.0`` makes the -0.0 some BLAS kernels leave in a zero translation print as 0.0.)

        >>> from fv_bim.stakes import StakeSighting
        >>> cam = Intrinsics(width=640, height=480, fx=400.0, fy=400.0, ppx=320.0, ppy=240.0)
        >>> camera = {"S1": [-0.5, -0.4, 2.0], "S2": [0.5, -0.4, 2.2], "S3": [-0.5, 0.4, 2.1],
        ...           "S4": [0.6, 0.3, 1.9]}
        >>> seen = {n: StakeSighting(cam.project(np.array(p)), p, sigma_px=1.0, sigma_depth=0.003)
        ...         for n, p in camera.items()}
        >>> project = {n: np.array(p) + [10.0, 5.0, 0.0] for n, p in camera.items()}
        >>> fit = register(seen, project, intrinsics=cam)
        >>> (fit.matrix[:3, 3].round(9) + 0.0).tolist(), round(1000 * fit.predicted_rms, 1)
        ([10.0, 5.0, 0.0], 6.5)
        >>> (1000 * np.sqrt(np.diagonal(fit.point_covariance(np.array([0.0, 0.0, 1.0]))))).round(1)
        array([4.7, 5.8, 1.8])
    """
    max_rms = _positive(max_rms, "max_rms")
    sigma_survey = _positive(sigma_survey, "sigma_survey")
    sigma_point = _positive(sigma_point, "sigma_point")
    if outlier is not None:
        outlier = _positive(outlier, "outlier")
    seen = _sightings(camera_points, intrinsics)
    points = camera_points if seen is None else {n: s.point for n, s in seen.items()}
    names, camera, project = _joined(points, project_points)
    _check_spread(names, project, "surveyed")
    _check_spread(names, camera, "observed")
    used, rejected = _left_out(camera, project, names, similarity, max_rms, outlier)
    matrix, scale = _fit(camera[used], project[used], similarity)
    if seen is None:
        spread = math.hypot(scale * sigma_point, sigma_survey)
        covariance, predicted = _point_fit_spread(camera[used], matrix, spread, similarity)
    else:
        chosen = [seen[name] for name, use in zip(names, used, strict=True) if use]
        matrix, scale, covariance, predicted = _weighted_fit(
            chosen, project[used], matrix, scale, intrinsics, sigma_survey, similarity
        )
    residuals = _residuals(matrix, camera, project)
    rms = float(np.sqrt(np.mean(residuals[used] ** 2)))
    _check_rms(rms, max_rms, names, residuals, used, rejected)
    return Registration(
        matrix=matrix,
        rms=rms,
        residuals={name: float(r) for name, r in zip(names, residuals, strict=True)},
        rejected=tuple(rejected),
        scale=scale,
        covariance=covariance,
        predicted_rms=predicted,
        stakes={name: (camera[k], project[k]) for k, name in enumerate(names)},
    )


def register_capture(
    model,
    capture,
    *,
    obs_path: str | os.PathLike | None = None,
    stakes_path: str | os.PathLike | None = None,
    stakes_crs: str = "project",
    depth: np.ndarray | None = None,
    similarity: bool = False,
    max_rms: float = DEFAULT_MAX_RMS,
    sigma_survey: float = DEFAULT_SIGMA_SURVEY,
    sensor=None,
) -> Registration:
    """Register ``capture`` into the project frame: the surveyed stakes (a stakes CSV, or
    without one ``model``'s stake annotations; ``model`` may be None with a project-frame
    CSV), their observations in the capture — pixels read on the filtered ``depth`` ((H, W)
    float64 metres, NaN = no data; filtered here when None) as sightings with the capture's
    noise model (``sensor``; default its device's) and frame count
    (:func:`fv_bim.stakes.sightings`), or camera points as they are — and :func:`register`.
    Without ``obs_path`` the stakes are found by their AprilTags (the stakes CSV's marker
    column, or the stake annotations' ``FV_Stake.Marker``) in the capture's infrared or
    colour image, each tag's centre weighed with its own sigma and the depth of the plane
    over it (:mod:`fv_bim.find_stakes`). The one way ``fv check``, ``fv register`` and the
    add-on register a capture.
    """
    from fv_vision.camera import sensor_for_device
    from fv_vision.filters import filter_capture

    from .georef import stakes_from_model
    from .stakes import observe, read_observations, read_stakes, sightings

    if stakes_path is None and model is None:
        raise StakeError(
            "no stakes: give a stakes CSV, or a model whose IfcAnnotations carry the stakes."
        )
    sensor = sensor or sensor_for_device(capture.device)
    if depth is None:
        depth = filter_capture(capture, sensor=sensor)
    if stakes_path:
        surveyed = read_stakes(stakes_path, crs=stakes_crs, model=model)
    else:
        surveyed = stakes_from_model(model)
    if obs_path is None:
        observed = _marker_sightings(model, capture, depth, sensor, stakes_path)
    else:
        observations = read_observations(obs_path)
        _refuse_stakes_as_observations(obs_path, stakes_path, observations, surveyed)
        if observations.kind == "pixel":
            observed = sightings(
                observations, depth, capture.intrinsics, sensor=sensor, frames=capture.frames
            )
        else:
            observed = observe(observations, None)
    return register(
        observed,
        surveyed,
        intrinsics=capture.intrinsics,
        sigma_survey=sigma_survey,
        similarity=similarity,
        max_rms=max_rms,
    )


def _marker_sightings(model, capture, depth, sensor, stakes_path) -> dict:
    """The stakes found by their markers in the capture, as sightings: each tag's centre with
    its sigma, and the depth of the plane over the tag with its own (a tag whose depth fits
    no plane keeps the depth read round its pixel, with a warning)."""
    from .find_stakes import find_stakes, marker_points, sighting_depths
    from .georef import stake_markers_from_model
    from .stakes import read_stake_markers, sightings

    if stakes_path is None:
        markers, where = stake_markers_from_model(model), f"{model.path.name}'s stake annotations"
    else:
        markers, where = read_stake_markers(stakes_path), f"{stakes_path}"
    if not markers:
        raise StakeError(
            f"no observations and no stake markers: {where} name no AprilTag (the stakes CSV's "
            "marker column, or a stake annotation's FV_Stake.Marker); give an observations CSV "
            "(--obs O.csv), or the tags' ids, to find the stakes in the capture."
        )
    found = find_stakes(capture, markers)
    return sightings(
        found.observations,
        depth,
        capture.intrinsics,
        sensor=sensor,
        frames=capture.frames,
        sigma_px=found.sigma_px,
        depths=sighting_depths(marker_points(capture, found, sensor=sensor, depth=depth)),
    )


def _refuse_stakes_as_observations(obs_path, stakes_path, observations, surveyed) -> None:
    """A stakes file given as the observations (a common mix-up: both are name,x,y,z) would
    register the camera at the project's origin and put every element out of view; say so."""
    same_file = stakes_path is not None and Path(obs_path).resolve() == Path(stakes_path).resolve()
    shared = [name for name in observations.values if name in surveyed]
    same_points = (
        observations.kind == "camera"
        and len(shared) >= 2
        and all(np.allclose(observations.values[n], surveyed[n], atol=1e-6) for n in shared)
    )
    if same_file or same_points:
        what = "is the stakes file" if same_file else "holds the stakes' surveyed coordinates"
        raise StakeError(
            f"{obs_path}: given as the observations, it {what} (project frame), not where the "
            "camera sees the stakes; give the observations CSV (name,u,v pixels or name,x,y,z "
            "in the camera frame, e.g. from fv observe), or leave --obs out to find the stakes' "
            "markers."
        )


def _positive(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RegistrationError(f"{name} is {value!r}; expected a positive length in metres.")
    if value <= 0:
        raise RegistrationError(f"{name} is {value!r}; expected a positive length in metres.")
    return float(value)


def _joined(camera_points, project_points) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The stakes both observed and surveyed, as names and two (N, 3) arrays."""
    camera = {str(k): _point(v, k, "observed") for k, v in dict(camera_points).items()}
    project = {str(k): _point(v, k, "surveyed") for k, v in dict(project_points).items()}
    unknown = [name for name in camera if name not in project]
    if unknown:
        listed = ", ".join(project) or "none"
        raise RegistrationError(
            f"observed stake{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
            f"{'are' if len(unknown) > 1 else 'is'} not among the surveyed stakes ({listed}); "
            "expected the same names in both files."
        )
    names = list(camera)
    if len(names) < 3:
        raise RegistrationError(
            f"only {len(names)} stake{'' if len(names) == 1 else 's'} "
            f"({', '.join(names) or 'none'}) observed and surveyed; expected at least 3 not on "
            "one line."
        )
    return names, np.array([camera[n] for n in names]), np.array([project[n] for n in names])


def _point(value, name, what: str) -> np.ndarray:
    point = np.asarray(value, np.float64)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise RegistrationError(
            f"{what} stake {name}: {value!r}; expected 3 finite numbers (metres)."
        )
    return point


def _left_out(camera, project, names, similarity, max_rms, outlier):
    """Which stakes the fit uses ((N,) bool) and the names of those left out as wrong, each
    named in an :class:`FvWarning`; with fewer than four stakes, all are used."""
    used = np.ones(len(names), bool)
    rejected: list[str] = []
    if len(names) < 4:
        return used, rejected
    for index, miss, limit in _wrong_stakes(camera, project, names, similarity, max_rms, outlier):
        used[index] = False
        rejected.append(names[index])
        warnings.warn(
            f"stake {names[index]} is left out of the registration: the other stakes "
            f"place it {1000 * miss:.1f} mm from where it was surveyed "
            f"(limit {1000 * limit:.1f} mm).",
            FvWarning,
            stacklevel=3,
        )
    return used, rejected


def _check_rms(rms, max_rms, names, residuals, used, rejected) -> None:
    if rms > max_rms:
        worst = int(np.argmax(np.where(used, residuals, -1.0)))
        left_out = f" after leaving out {', '.join(rejected)}" if rejected else ""
        raise RegistrationError(
            f"the registration RMS is {1000 * rms:.1f} mm{left_out}, over the limit of "
            f"{1000 * max_rms:.1f} mm; the worst stake is {names[worst]} "
            f"({1000 * residuals[worst]:.1f} mm off): check its survey, observation and name."
        )


def _sightings(camera_points, intrinsics) -> dict | None:
    """The observations as name → StakeSighting, or None when they are camera points."""
    from .stakes import StakeSighting

    values = dict(camera_points)
    kinds = {isinstance(value, StakeSighting) for value in values.values()}
    if True not in kinds:
        return None
    if False in kinds:
        raise RegistrationError(
            "the observed stakes mix sightings (pixel and depth) and camera points; expected "
            "one kind for all stakes."
        )
    if not isinstance(intrinsics, Intrinsics):
        raise RegistrationError(
            f"intrinsics is {type(intrinsics).__name__}; sightings (pixels and depths) need the "
            "capture's Intrinsics to be weighed."
        )
    return {str(name): value for name, value in values.items()}


def _check_spread(names: list[str], points: np.ndarray, what: str) -> None:
    """Refuse points that lie on one line (or in one spot)."""
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    off_line = singular[1] / math.sqrt(len(points))
    spread = singular[0] / math.sqrt(len(points))
    if off_line < max(_MIN_OFF_LINE, _MIN_OFF_LINE_FRACTION * spread):
        raise RegistrationError(
            f"the {what} stakes {', '.join(names)} lie on one line (within "
            f"{1000 * off_line:.1f} mm RMS of it); expected at least 3 stakes not on one line."
        )


def _fit(camera: np.ndarray, project: np.ndarray, similarity: bool) -> tuple[np.ndarray, float]:
    """Kabsch / Umeyama: the (4, 4) matrix and scale minimising the squared residuals."""
    mean_c, mean_p = camera.mean(axis=0), project.mean(axis=0)
    c, p = camera - mean_c, project - mean_p
    u, s, vt = np.linalg.svd(p.T @ c)
    flip = np.diag([1.0, 1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0])
    rotation = u @ flip @ vt
    scale = float(np.trace(np.diag(s) @ flip) / np.sum(c * c)) if similarity else 1.0
    matrix = np.eye(4)
    matrix[:3, :3] = scale * rotation
    matrix[:3, 3] = mean_p - scale * rotation @ mean_c
    return matrix, scale


def _residuals(matrix: np.ndarray, camera: np.ndarray, project: np.ndarray) -> np.ndarray:
    return np.linalg.norm(apply(matrix, camera) - project, axis=1)


def _point_fit_spread(camera, matrix, spread, similarity) -> tuple[np.ndarray, float]:
    """The pose covariance and predicted RMS of a 3D fit whose every residual coordinate has
    the standard deviation ``spread`` (metres): ``spread² (BᵀB)⁻¹``, and ``spread`` times
    the root of (3 n - parameters) / n, the share of the noise a least-squares fit leaves in
    its residuals."""
    count = 7 if similarity else 6
    design = project_point_jacobians(matrix, camera, count).reshape(-1, count)
    covariance = spread**2 * np.linalg.inv(design.T @ design)
    return covariance, spread * math.sqrt((design.shape[0] - design.shape[1]) / len(camera))


def _weighted_fit(seen, project, matrix, scale, intrinsics, sigma_survey, similarity):
    """Kabsch's ``matrix`` and ``scale`` refined on the sightings' pixels and depths.

    Each stake's residual is (u, v, z) predicted from its surveyed point minus (u, v, z)
    observed, whitened by its covariance: the sighting's own (pixel, depth, and the pixel's
    error read through the surface's slope) plus the survey's carried into the image. The
    parameters are those of :class:`~fv_bim.results.Registration`'s covariance. Returns
    (matrix, scale, pose covariance, predicted RMS).
    """
    from scipy.optimize import least_squares

    observed = np.array([[*s.pixel, s.point[2]] for s in seen])
    own = np.array([s.covariance for s in seen])
    looks = _observation_jacobians(np.array([s.point for s in seen]), intrinsics)
    surveyed = (sigma_survey / scale) ** 2 * looks @ np.swapaxes(looks, 1, 2)
    whiten = np.linalg.inv(np.linalg.cholesky(own + surveyed))
    count = 7 if similarity else 6

    def whitened(parameters: np.ndarray) -> np.ndarray:
        camera = apply(invert(_moved(matrix, parameters)), project)
        return np.einsum("nij,nj->ni", whiten, _observation(camera, intrinsics) - observed).ravel()

    def jacobian(parameters: np.ndarray) -> np.ndarray:
        moved = _moved(matrix, parameters)
        return _design(moved, project, intrinsics, whiten, parameters).reshape(-1, count)

    solution = least_squares(
        whitened, np.zeros(count), jac=jacobian, loss="huber", f_scale=_HUBER_SIGMAS
    )
    fitted = _moved(matrix, solution.x)
    design = _design(fitted, project, intrinsics, whiten, np.zeros(count))
    covariance = np.linalg.inv(np.einsum("nip,niq->pq", design, design))
    rms = _predicted_rms(
        seen, project, fitted, intrinsics, whiten, design, covariance, own, sigma_survey
    )
    scale = scale * math.exp(solution.x[6]) if similarity else 1.0
    return fitted, scale, covariance, rms


def _design(matrix, project, intrinsics, whiten, parameters) -> np.ndarray:
    """(n, 3, p): the whitened residuals' derivatives by the pose parameters, ``matrix`` being
    the start moved by ``parameters``; the turn's through the rotation's right Jacobian, so
    they are exact away from the start too."""
    camera = apply(invert(matrix), project)
    by_pose = camera_point_jacobians(matrix, camera, len(parameters))
    by_pose[..., :3] = by_pose[..., :3] @ _right_jacobian(parameters[:3])
    return whiten @ _observation_jacobians(camera, intrinsics) @ by_pose


def _right_jacobian(turn: np.ndarray) -> np.ndarray:
    """(3, 3): how R exp([w]x) turns with w, as a turn on its right (SO(3)'s right Jacobian)."""
    angle = float(np.linalg.norm(turn))
    cross = np.cross(turn, np.eye(3)).T  # [w]x
    if angle < 1e-6:
        return np.eye(3) - cross / 2 + cross @ cross / 6
    return (
        np.eye(3)
        - (1 - math.cos(angle)) / angle**2 * cross
        + (angle - math.sin(angle)) / angle**3 * cross @ cross
    )


def _predicted_rms(seen, project, matrix, intrinsics, whiten, design, covariance, own, sigma):
    """The RMS that the stakes' 3D residuals should have, from the first-order error budget.

    Each observation's error (u, v, z) and each survey error moves the fitted pose (through
    the weighted fit's gain) and the residual itself (the observed point through the
    deprojection, the surveyed one directly); the residuals' expected mean square is the
    trace of the covariance of those moves, summed over all sources.
    """
    count = len(seen)
    points = np.array([s.point for s in seen])
    camera = apply(invert(matrix), project)
    carried = _observation_jacobians(camera, intrinsics) @ invert(matrix)[:3, :3]  # d(u,v,z)/dP
    pose = project_point_jacobians(matrix, points, covariance.shape[0])  # (n, 3, p)
    gain = covariance @ np.swapaxes(design, 1, 2) @ whiten  # (n, p, 3): pose per (u, v, z)
    by_observation = np.einsum("iap,jpb->ijab", pose, gain)
    by_survey = -np.einsum("iap,jpb->ijab", pose, gain @ carried)
    deprojection = np.linalg.inv(_observation_jacobians(points, intrinsics))
    diagonal = np.arange(count)
    by_observation[diagonal, diagonal] += matrix[:3, :3] @ deprojection
    by_survey[diagonal, diagonal] -= np.eye(3)
    total = np.einsum("ijab,jbc,ijac->", by_observation, own, by_observation)
    total += sigma**2 * float(np.sum(by_survey**2))
    return math.sqrt(total / count)


def _moved(matrix: np.ndarray, parameters: np.ndarray) -> np.ndarray:
    """``matrix`` moved by the pose parameters (turn in the camera frame, shift in the project
    frame, and for seven parameters the log of a scale factor)."""
    from scipy.spatial.transform import Rotation

    moved = matrix.copy()
    factor = math.exp(parameters[6]) if len(parameters) == 7 else 1.0
    moved[:3, :3] = factor * matrix[:3, :3] @ Rotation.from_rotvec(parameters[:3]).as_matrix()
    moved[:3, 3] = matrix[:3, 3] + parameters[3:6]
    return moved


def _observation(points: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(N, 3) camera points → (N, 3): the pixel (u, v) each projects to and its depth z."""
    return np.column_stack([intrinsics.project(points), points[:, 2]])


def _observation_jacobians(points: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(N, 3, 3): d(u, v, z) / d(x, y, z) at each camera point, by central differences (the
    distortion models have no tidy derivative)."""
    jacobians = np.empty((len(points), 3, 3))
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = _STEP
        ahead = _observation(points + step, intrinsics)
        behind = _observation(points - step, intrinsics)
        jacobians[:, :, axis] = (ahead - behind) / (2 * _STEP)
    return jacobians


def _wrong_stakes(camera, project, names, similarity, max_rms, outlier):
    """(index, miss, limit) of each stake the others place too far off; [] when none is.

    The largest set of stakes that agree is found by fitting every triple of stakes and
    counting the stakes it places within the limit (a consensus); the fit of that set judges
    the others. Nothing is rejected unless the set keeps more than half the stakes beyond
    the third, so two bad stakes among four are refused (by the RMS test), not guessed; and
    when two different sets of that size agree equally well (four stakes, one of them moved
    along the normal of the others' triangle) the stakes cannot tell, and that is refused.
    """
    count = len(camera)
    limit = outlier if outlier is not None else _OUTLIER_OVER_MAX_RMS * max_rms
    sets: dict[bytes, tuple[int, float, np.ndarray]] = {}
    for chosen in _triples(count):
        agree = _agreeing(camera, project, chosen, similarity, limit)
        if agree is not None and agree.tobytes() not in sets:
            residuals = _residuals(
                _fit(camera[agree], project[agree], similarity)[0], camera, project
            )
            rms = float(np.sqrt(np.mean(residuals[agree] ** 2)))
            sets[agree.tobytes()] = (int(agree.sum()), rms, agree)
    if not sets:
        return []
    size, rms, best = max(sets.values(), key=lambda entry: (entry[0], -entry[1]))
    if best.all() or (~best).sum() > (count - 2) // 2:
        return []
    rivals = [
        agree
        for n, r, agree in sets.values()
        if n == size and agree is not best and max(r, rms) <= limit / _OUTLIER_SIGMAS
    ]
    if rivals:
        suspects = sorted({names[i] for a in (best, *rivals) for i in np.flatnonzero(~a)})
        raise RegistrationError(
            f"one of the stakes {', '.join(suspects)} is wrong but the others agree with either "
            "left out; survey or observe one more stake."
        )
    matrix, _scale = _fit(camera[best], project[best], similarity)
    residuals = _residuals(matrix, camera, project)
    if outlier is None:
        limit = max(limit, _OUTLIER_SIGMAS * rms)
    wrong = residuals > limit
    if wrong.sum() > (count - 2) // 2 or not _spread_enough(project[~wrong]):
        return []
    return [(int(i), float(residuals[i]), limit) for i in np.flatnonzero(wrong)]


def _agreeing(camera, project, chosen, similarity, limit) -> np.ndarray | None:
    """The stakes within ``limit`` of the fit of ``chosen``, refitted on them until stable.

    None when they are fewer than three or on one line.
    """
    agree = np.zeros(len(camera), bool)
    agree[chosen] = True
    for _ in range(4):
        if agree.sum() < 3 or not (
            _spread_enough(project[agree]) and _spread_enough(camera[agree])
        ):
            return None
        matrix, _scale = _fit(camera[agree], project[agree], similarity)
        again = _residuals(matrix, camera, project) <= limit
        if np.array_equal(again, agree):
            return agree
        agree = again
    return None


def _triples(count: int) -> list[list[int]]:
    """Every triple of stakes, or a fixed sample of them when there are very many stakes."""
    if math.comb(count, 3) <= _MAX_TRIPLES:
        return [list(t) for t in itertools.combinations(range(count), 3)]
    rng = np.random.default_rng(0)
    return [sorted(rng.choice(count, 3, replace=False).tolist()) for _ in range(_MAX_TRIPLES)]


def _spread_enough(points: np.ndarray) -> bool:
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    scale = math.sqrt(len(points))
    return singular[1] / scale >= max(_MIN_OFF_LINE, _MIN_OFF_LINE_FRACTION * singular[0] / scale)


def read_transform(path: str | os.PathLike) -> Registration:
    """Read a transform JSON (``fv register --json``), or a bare 4 × 4 list, as a Registration.

    The matrix maps camera-frame points (metres) to the project frame (metres); its rotation
    part may carry a uniform scale (a similarity). A bare matrix has no RMS: ``rms`` is NaN
    and ``residuals`` empty. Raises :class:`RegistrationError` naming the file.

    Example:
        >>> import json, tempfile
        >>> path = Path(tempfile.mkdtemp()) / "t.json"
        >>> turn = [[0, -1, 0, 5], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
        >>> _ = path.write_text(json.dumps(turn))
        >>> read_transform(path).to_project(np.array([1.0, 0.0, 0.0])).tolist()
        [5.0, 1.0, 0.0]
    """
    path = Path(path)
    if not path.is_file():
        raise RegistrationError(f"{path}: no such file; expected a transform JSON.")
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise RegistrationError(f"{path}: cannot be read ({error.strerror}).") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise RegistrationError(f"{path}: is not JSON ({error}).") from None
    if isinstance(payload, list):
        payload = {"matrix": payload}
    if not isinstance(payload, dict) or "matrix" not in payload:
        raise RegistrationError(
            f'{path}: has no "matrix"; expected a transform JSON or a 4x4 list.'
        )
    scale = check_transform(
        payload["matrix"], name=f'{path}: "matrix"', similarity=True, error=RegistrationError
    )
    matrix = np.array(payload["matrix"], np.float64)
    rms = payload.get("rms", math.nan)
    residuals = payload.get("residuals", {})
    rejected = payload.get("rejected", [])
    if rms is None:
        rms = math.nan
    if isinstance(rms, bool) or not isinstance(rms, int | float) or rms < 0:
        raise RegistrationError(f'{path}: "rms" is {rms!r}; expected a length in metres >= 0.')
    if not isinstance(residuals, dict) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in residuals.values()
    ):
        raise RegistrationError(f'{path}: "residuals" must map stake names to metres.')
    if not isinstance(rejected, list) or not all(isinstance(n, str) for n in rejected):
        raise RegistrationError(f'{path}: "rejected" must be a list of stake names.')
    predicted = payload.get("predicted_rms")
    if predicted is not None and (
        isinstance(predicted, bool)
        or not isinstance(predicted, int | float)
        or not (0 <= predicted < math.inf)
    ):
        raise RegistrationError(
            f'{path}: "predicted_rms" is {predicted!r}; expected a length in metres >= 0.'
        )
    return Registration(
        matrix=matrix,
        rms=float(rms),
        residuals={str(k): float(v) for k, v in residuals.items()},
        rejected=tuple(rejected),
        scale=scale,
        covariance=_read_covariance(payload.get("covariance"), path),
        predicted_rms=math.nan if predicted is None else float(predicted),
    )


def _read_covariance(value, path: Path) -> np.ndarray | None:
    """A transform JSON's pose covariance, or None when it has none (an older file)."""
    if value is None:
        return None
    expected = "a symmetric, positive semi-definite 6x6 (7x7 for a similarity) of numbers"
    try:
        covariance = np.array(value, np.float64)
    except (TypeError, ValueError):
        raise RegistrationError(f'{path}: "covariance" is not {expected}.') from None
    if covariance.shape not in ((6, 6), (7, 7)) or not np.isfinite(covariance).all():
        raise RegistrationError(f'{path}: "covariance" is not {expected}.')
    largest = float(np.abs(covariance).max())
    if not np.allclose(covariance, covariance.T, rtol=0, atol=1e-9 * largest) or (
        np.linalg.eigvalsh(covariance).min() < -1e-9 * largest
    ):
        raise RegistrationError(f'{path}: "covariance" is not {expected}.')
    return covariance
