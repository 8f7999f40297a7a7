"""The 95 % band of an element's Hausdorff distance, and the verdict it gives."""

from __future__ import annotations

import numpy as np
import pytest

from fv_bim.uncertainty import (
    corner_covariances,
    corner_sigma_px,
    deviation_uncertainty,
    verdict_of,
)
from fv_vision.camera import Intrinsics

CAM = Intrinsics(width=848, height=480, fx=420.0, fy=420.0, ppx=424.0, ppy=240.0)
FACING = np.array([0.0, 0.0, -1.0])


def square(distance: float, side: float = 0.8) -> np.ndarray:
    half = side / 2
    return np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) @ np.array(
        [[1.0, 0, 0], [0, 1.0, 0]]
    ) + [0.0, 0.0, distance]


def test_a_facing_corner_moves_in_its_plane_by_its_pixel_sigma_at_its_depth():
    corners = square(2.0)
    covariances = corner_covariances(corners, CAM, FACING, 2.0, 0.5)
    sigma = corner_sigma_px(0.5) * 2.0 / CAM.fx
    assert np.sqrt(covariances[:, 0, 0]) == pytest.approx(sigma, rel=1e-3)
    assert np.sqrt(covariances[:, 1, 1]) == pytest.approx(sigma, rel=1e-3)
    assert np.abs(covariances[:, 2, :]).max() < 1e-12  # nothing along the face's normal


def test_a_turned_face_spreads_its_corners_further_along_the_turn():
    turned = np.array([np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))])
    corner = np.array([[0.0, 0.0, 2.0]])
    d = -float(turned @ corner[0])
    covariance = corner_covariances(corner, CAM, turned, d, 0.5)[0]
    along = np.array([np.cos(np.radians(60)), 0.0, np.sin(np.radians(60))])
    # Seen at 60°, a pixel covers twice the face's length across the turn.
    ratio = np.sqrt(along @ covariance @ along / covariance[1, 1])
    assert ratio == pytest.approx(2.0, rel=0.02)


def test_nothing_uncertain_gives_no_band():
    corners = square(1.5)
    zero = np.zeros((4, 3, 3))
    assert deviation_uncertainty(corners, zero, corners + 0.01, np.eye(4), None) < 1e-15
    assert np.isnan(
        deviation_uncertainty(np.zeros((0, 3)), np.zeros((0, 3, 3)), [], np.eye(4), None)
    )


def test_the_band_is_reproducible_and_widens_with_the_pose():
    corners = square(2.0)
    noise = corner_covariances(corners, CAM, FACING, 2.0, 0.5)
    planned = corners + [0.004, 0.0, 0.0]
    quiet = deviation_uncertainty(corners, noise, planned, np.eye(4), np.diag([1e-8] * 6))
    again = deviation_uncertainty(corners, noise, planned, np.eye(4), np.diag([1e-8] * 6))
    loud = deviation_uncertainty(corners, noise, planned, np.eye(4), np.diag([4e-6] * 6))
    assert quiet == again
    assert loud > 1.5 * quiet


@pytest.mark.parametrize(
    ("offset", "least"), [(0.0, 0.78), (0.003, 0.88), (0.006, 0.90), (0.015, 0.90)]
)
def test_the_band_covers_the_true_hausdorff_distance_about_95_times_in_100(offset, least):
    # Four corners truly ``offset`` off their plan; a pose known to 1.5 mm and 1 mrad; each
    # view measured with the noise the band assumes. The band is drawn about the measured
    # figure; with no deviation at all, the measured figure is a maximum of noise alone and
    # the band covers less often (about 83 in 100).
    rng = np.random.default_rng(5)
    pose = np.diag([1e-6] * 3 + [1.5e-3**2] * 3)
    truth = square(2.0)
    planned = truth - [offset, 0.0, 0.0]
    true_hausdorff = offset
    noise = corner_covariances(truth, CAM, FACING, 2.0, 0.5)
    covered, widths = 0, []
    trials = 200
    for _ in range(trials):
        error = rng.multivariate_normal(np.zeros(6), pose)
        turn, shift = error[:3], error[3:]
        own = np.array([rng.multivariate_normal(np.zeros(3), c) for c in noise])
        seen = truth + own
        seen = seen + np.cross(turn, seen) + shift  # the registration's error
        hausdorff = float(np.linalg.norm(seen - planned, axis=1).max())
        band = deviation_uncertainty(seen, noise, planned, np.eye(4), pose, draws=200)
        covered += abs(hausdorff - true_hausdorff) <= band
        widths.append(band)
    assert least <= covered / trials <= 0.99  # covers, and is not so wide it always does
    assert 0.004 < np.median(widths) < 0.012


@pytest.mark.parametrize(
    ("hausdorff", "band", "verdict"),
    [
        (0.010, 0.004, "PASS"),
        (0.017, 0.004, "INCONCLUSIVE"),
        (0.023, 0.004, "INCONCLUSIVE"),
        (0.025, 0.004, "FAIL"),
        (0.019, float("nan"), "PASS"),
        (0.021, 0.0, "FAIL"),
    ],
)
def test_the_verdict_weighs_the_band_against_the_tolerance(hausdorff, band, verdict):
    assert verdict_of(hausdorff, band, 0.020) == verdict
