"""The camera→project transform, from staked reference points seen in the capture.

Each stake is known twice: surveyed in the project frame (:mod:`fv_bim.stakes`) and observed in
the camera frame. :func:`register` finds the rigid motion (or, when asked, the similarity)
that carries the camera points onto the project points in the least-squares sense (Kabsch,
with Umeyama's scale), reports each stake's residual, and with four or more stakes finds a
wrong stake — a typo in the survey, a swapped name — from the largest set of stakes that
agree with each other: a stake that they place far from where it was surveyed is named, left
out, and the fit is made without it. It refuses, with one sentence saying why, what cannot
give a trustworthy transform: fewer than three stakes whose names join, stakes on one line,
and a fit whose RMS exceeds a limit. :func:`read_transform` reads a transform JSON back.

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

import numpy as np

from fv_vision.errors import FvWarning, RegistrationError, StakeError
from fv_vision.transforms import apply, check_transform

from .results import Registration

__all__ = ["register", "register_capture", "read_transform", "DEFAULT_MAX_RMS"]

#: The registration RMS, metres, above which :func:`register` refuses the fit.
DEFAULT_MAX_RMS = 0.02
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
    camera_points: Mapping[str, np.ndarray],
    project_points: Mapping[str, np.ndarray],
    *,
    similarity: bool = False,
    max_rms: float = DEFAULT_MAX_RMS,
    outlier: float | None = None,
) -> Registration:
    """The least-squares transform carrying observed stakes onto their surveyed positions.

    camera_points : stake name → (3,) float, metres, camera frame (the observations).
    project_points : stake name → (3,) float, metres, project frame (the survey). Surveyed
        stakes that were not observed are ignored; an observation of a stake that was not
        surveyed is refused.
    similarity : fit a scale as well (Umeyama); otherwise the motion is rigid.
    max_rms : metres; a fit whose RMS over the stakes it uses is larger is refused.
    outlier : metres; with four or more stakes, a stake that the others place further off than
        this is left out, with an :class:`FvWarning` naming it — as long as those that agree
        are more than half of the stakes beyond the third (so one of 4 or 5, two of 6 or 7).
        Default: the larger of 1.25 × ``max_rms`` and 5 × the RMS of the stakes that agree.
        Exactly three stakes are never judged: nothing could tell which one is wrong.

    Returns a :class:`~fv_bim.results.Registration`: the (4, 4) camera→project matrix, the RMS
    of the used stakes, each stake's residual (used or not) and the names left out.
    Raises :class:`RegistrationError` (one sentence) as described above.
    """
    max_rms = _positive(max_rms, "max_rms")
    if outlier is not None:
        outlier = _positive(outlier, "outlier")
    names, camera, project = _joined(camera_points, project_points)
    _check_spread(names, project, "surveyed")
    _check_spread(names, camera, "observed")
    used = np.ones(len(names), bool)
    rejected: list[str] = []
    if len(names) >= 4:
        for index, miss, limit in _wrong_stakes(
            camera, project, names, similarity, max_rms, outlier
        ):
            used[index] = False
            rejected.append(names[index])
            warnings.warn(
                f"stake {names[index]} is left out of the registration: the other stakes "
                f"place it {1000 * miss:.1f} mm from where it was surveyed "
                f"(limit {1000 * limit:.1f} mm).",
                FvWarning,
                stacklevel=2,
            )
    matrix, scale = _fit(camera[used], project[used], similarity)
    residuals = _residuals(matrix, camera, project)
    rms = float(np.sqrt(np.mean(residuals[used] ** 2)))
    if rms > max_rms:
        worst = int(np.argmax(np.where(used, residuals, -1.0)))
        left_out = f" after leaving out {', '.join(rejected)}" if rejected else ""
        raise RegistrationError(
            f"the registration RMS is {1000 * rms:.1f} mm{left_out}, over the limit of "
            f"{1000 * max_rms:.1f} mm; the worst stake is {names[worst]} "
            f"({1000 * residuals[worst]:.1f} mm off): check its survey, observation and name."
        )
    return Registration(
        matrix=matrix,
        rms=rms,
        residuals={name: float(r) for name, r in zip(names, residuals, strict=True)},
        rejected=tuple(rejected),
        scale=scale,
    )


def register_capture(
    model,
    capture,
    *,
    obs_path: str | os.PathLike,
    stakes_path: str | os.PathLike | None = None,
    stakes_crs: str = "project",
    depth: np.ndarray | None = None,
    similarity: bool = False,
    max_rms: float = DEFAULT_MAX_RMS,
) -> Registration:
    """Register ``capture`` into the project frame: the surveyed stakes (a stakes CSV, or
    without one ``model``'s stake annotations; ``model`` may be None with a project-frame
    CSV), their observations in the capture deprojected on the filtered ``depth`` ((H, W)
    float64 metres, NaN = no data; filtered here when None) with the capture's noise model,
    and :func:`register`. The one way ``fv check``, ``fv register`` and the add-on register
    a capture.
    """
    from fv_vision.camera import sensor_for_device
    from fv_vision.filters import filter_capture

    from .georef import stakes_from_model
    from .stakes import observe, read_observations, read_stakes

    if stakes_path is None and model is None:
        raise StakeError(
            "no stakes: give a stakes CSV, or a model whose IfcAnnotations carry the stakes."
        )
    if depth is None:
        depth = filter_capture(capture)
    if stakes_path:
        surveyed = read_stakes(stakes_path, crs=stakes_crs, model=model)
    else:
        surveyed = stakes_from_model(model)
    observed = observe(
        read_observations(obs_path),
        depth,
        capture.intrinsics,
        sensor=sensor_for_device(capture.device),
    )
    return register(observed, surveyed, similarity=similarity, max_rms=max_rms)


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
    return Registration(
        matrix=matrix,
        rms=float(rms),
        residuals={str(k): float(v) for k, v in residuals.items()},
        rejected=tuple(rejected),
        scale=scale,
    )
