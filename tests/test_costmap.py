"""Eq. (4) SDF: hand-worked values, sign, clipping, 1-Lipschitz, backends agree."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cobev.planning.costmap import sdf


def test_sdf_hand_worked_3x3():
    # One occupied cell at (1, 2), 1 m cells. Free cells: distance between centres minus 0.5;
    # the occupied cell: -(distance to the nearest free centre (1) - 0.5) = -0.5.
    m = np.zeros((3, 3), bool)
    m[1, 2] = True
    d = sdf(m, 1.0, 10.0)
    expected = np.array(
        [
            [np.sqrt(5) - 0.5, np.sqrt(2) - 0.5, 0.5],
            [2.0 - 0.5, 0.5, -0.5],
            [np.sqrt(5) - 0.5, np.sqrt(2) - 0.5, 0.5],
        ]
    )
    np.testing.assert_allclose(d, expected, atol=1e-5)
    assert d.dtype == np.float32


def test_sdf_inside_block_and_resolution():
    # A 3x3 occupied block in a 5x5 grid at 0.5 m: the middle cell is 2 cells from free space.
    m = np.zeros((5, 5), bool)
    m[1:4, 1:4] = True
    d = sdf(m, 0.5, 10.0)
    assert np.isclose(d[2, 2], -(2 * 0.5 - 0.25))
    assert np.isclose(d[1, 1], -0.25)
    assert np.isclose(d[0, 0], np.sqrt(2) * 0.5 - 0.25)


def test_sdf_empty_full_and_clip():
    assert np.all(sdf(np.zeros((4, 6), bool), 0.5, 3.0) == 3.0)
    assert np.all(sdf(np.ones((4, 6), bool), 0.5, 3.0) == -3.0)
    m = np.zeros((1, 40), bool)
    m[0, 0] = True
    d = sdf(m, 1.0, 5.0)
    assert d.max() == 5.0 and np.isclose(d[0, 3], 2.5)


def test_sdf_batched_matches_slices():
    rng = np.random.default_rng(1)
    m = rng.random((2, 3, 12, 9)) < 0.2
    d = sdf(m, 0.5, 4.0)
    assert d.shape == m.shape
    np.testing.assert_array_equal(d[1, 2], sdf(m[1, 2], 0.5, 4.0))


masks = arrays(bool, st.tuples(st.integers(1, 8), st.integers(1, 8)))


@settings(max_examples=80, deadline=None)
@given(masks)
def test_sdf_sign_lipschitz_and_backends(m):
    res = 0.5
    d = sdf(m, res, 100.0).astype(np.float64)
    assert np.all(d[m] < 0) and np.all(d[~m] > 0)
    np.testing.assert_allclose(d, sdf(m, res, 100.0, backend="scipy"), atol=1e-4)
    # 1-Lipschitz over cell centres, in metres.
    rr, cc = np.mgrid[: m.shape[0], : m.shape[1]]
    p = np.stack([rr.ravel(), cc.ravel()], 1) * res
    dist = np.linalg.norm(p[:, None] - p[None], axis=-1)
    diff = np.abs(d.ravel()[:, None] - d.ravel()[None])
    assert np.all(diff <= dist + 1e-4)
