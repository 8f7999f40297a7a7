"""The paper's error figures: Hausdorff distance and mean vertex error."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.distance import directed_hausdorff

from fv_vision.errors import FvError
from fv_vision.metrics import hausdorff, match_vertices, mean_vertex_error

coordinates = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def point_sets(dimension: int = 3):
    return st.integers(1, 12).flatmap(
        lambda n: arrays(np.float64, (n, dimension), elements=coordinates)
    )


@settings(max_examples=60, deadline=None)
@given(point_sets(), point_sets())
def test_hausdorff_is_symmetric_and_agrees_with_scipy(a, b):
    expected = max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])
    assert hausdorff(a, b) == pytest.approx(expected, abs=1e-12)
    assert hausdorff(a, b) == hausdorff(b, a)


@settings(max_examples=40, deadline=None)
@given(point_sets(), st.randoms(use_true_random=False))
def test_hausdorff_is_zero_on_equal_sets_in_any_order(a, rnd):
    order = list(range(len(a)))
    rnd.shuffle(order)
    assert hausdorff(a, a[order]) == 0.0


def test_hausdorff_known_values():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert hausdorff(square, square + [0.3, 0.4]) == pytest.approx(0.5)
    # The worst case decides: one far outlier among good points.
    assert hausdorff(square, np.vstack([square, [[4.0, 5.0]]])) == pytest.approx(5.0)
    assert hausdorff(np.array([[0.0], [1.0]]), np.array([[0.0], [3.0]])) == pytest.approx(2.0)


@settings(max_examples=40, deadline=None)
@given(point_sets(), st.randoms(use_true_random=False))
def test_mean_vertex_error_does_not_depend_on_order(true, rnd):
    measured = true + np.linspace(0.01, 0.02, true.size).reshape(true.shape)
    order = list(range(len(true)))
    rnd.shuffle(order)
    assert mean_vertex_error(measured[order], true) == pytest.approx(
        mean_vertex_error(measured, true), abs=1e-12
    )
    assert mean_vertex_error(measured, true[order]) == pytest.approx(
        mean_vertex_error(measured, true), abs=1e-12
    )


def test_mean_vertex_error_known_values():
    true = np.array([[0.0, 0.0, 1.0], [0.8, 0.0, 1.0], [0.8, 0.8, 1.0], [0.0, 0.8, 1.0]])
    assert mean_vertex_error(true, true) == 0.0
    shifted = np.roll(true, 2, axis=0) + [0.0, 0.0, 0.01]
    assert mean_vertex_error(shifted, true) == pytest.approx(0.01)
    one_off = true.copy()
    one_off[1] += [0.03, 0.04, 0.0]
    assert mean_vertex_error(one_off, true) == pytest.approx(0.05 / 4)
    # A missing corner leaves three pairs.
    assert mean_vertex_error(one_off[:3], true) == pytest.approx(0.05 / 3)


def test_match_vertices_undoes_a_shuffle():
    rng = np.random.default_rng(4)
    true = rng.uniform(-1, 1, (9, 3))
    order = rng.permutation(9)
    measured = true[order] + rng.normal(0, 0.001, (9, 3))
    rows, cols = match_vertices(measured, true)
    assert rows.tolist() == list(range(9))
    assert cols.tolist() == order.tolist()
    assert rows.dtype == np.int64 and cols.dtype == np.int64


def test_match_vertices_with_unequal_counts_pairs_the_nearest():
    true = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    rows, cols = match_vertices(np.array([[2.1, 0.0], [0.1, 0.0]]), true)
    assert rows.tolist() == [0, 1] and cols.tolist() == [2, 0]


@pytest.mark.parametrize("function", [hausdorff, mean_vertex_error, match_vertices])
def test_bad_point_sets_are_refused_with_one_sentence(function):
    good = np.zeros((3, 3))
    with pytest.raises(FvError, match="non-empty"):
        function(np.zeros((0, 3)), good)
    with pytest.raises(FvError, match="non-empty"):
        function(good, np.zeros(3))
    with pytest.raises(FvError, match="expected one D"):
        function(good, np.zeros((3, 2)))
    with pytest.raises(FvError, match="finite"):
        function(np.array([[0.0, np.nan, 0.0]]), good)


def test_pairing_is_as_cheap_as_scipys_on_random_sets_ties_included():
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    rng = np.random.default_rng(11)
    for trial in range(300):
        n, m = rng.integers(1, 15, 2)
        if trial % 3:
            measured, true = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (m, 3))
        else:  # grid points: many equal distances
            measured, true = rng.integers(0, 3, (n, 2)) * 1.0, rng.integers(0, 3, (m, 2)) * 1.0
        rows, cols = match_vertices(measured, true)
        cost = cdist(measured, true)
        best_rows, best_cols = linear_sum_assignment(cost)
        assert len(rows) == min(n, m) and len(set(cols.tolist())) == len(cols)
        assert np.all(np.diff(rows) > 0)
        assert cost[rows, cols].sum() == pytest.approx(cost[best_rows, best_cols].sum(), abs=1e-9)


def test_hausdorff_agrees_with_scipys_directed_distances():
    from scipy.spatial.distance import directed_hausdorff

    rng = np.random.default_rng(12)
    a, b = rng.uniform(-1, 1, (3000, 3)), rng.uniform(-1, 1, (40, 3))
    expected = max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])
    assert hausdorff(a, b) == pytest.approx(expected, rel=1e-12)
