"""The ``+brake`` rule (cobev.planning.brake): safety first among near-equal candidates."""

import numpy as np
import pytest

from cobev.planning.brake import BRAKE_BAND_M, path_lengths, safety_first


def _line(*xs):
    """(T, 3) poses straight ahead at the given x positions."""
    return np.array([[x, 0.0, 0.0] for x in xs])


def test_path_length_runs_from_the_origin_through_every_pose():
    c = np.stack([_line(1.0, 2.0), np.array([[3.0, 4.0, 0.0], [3.0, 4.0, 0.0]])])
    assert path_lengths(c) == pytest.approx([2.0, 5.0])  # 3-4-5 then standing still


def test_the_shortest_path_inside_the_band_goes_first():
    # lengths 2, 1, 2, 0.5; scores: the first three within 0.1 m of the best (5.0).
    cands = np.stack([_line(1.0, 2.0), _line(0.5, 1.0), _line(1.0, 2.0), _line(0.25, 0.5)])
    scores = np.array([5.0, 4.95, 4.99, 3.0])
    ranking, out = safety_first(scores, cands, np.arange(4))
    # In the band: candidate 1 (1 m) before 0 and 2 (2 m, higher score first); 3 is outside
    # the band (3.0 < 4.9) although its path is the shortest.
    assert ranking.tolist() == [1, 0, 2, 3]
    assert out.tolist() == [7.0, 8.0, 6.0, 3.0]
    assert BRAKE_BAND_M == 0.1


def test_equal_path_and_score_stay_tied_and_the_tie_order_breaks_them():
    cands = np.stack([_line(1.0, 2.0), _line(1.0, 2.0), _line(1.0, 3.0)])
    scores = np.array([2.0, 2.0, 1.0])  # candidate 2 is out of the band
    for order in ([0, 1, 2], [1, 0, 2]):
        ranking, out = safety_first(scores, cands, np.array(order))
        assert out[0] == out[1] > out[2] == 1.0
        assert ranking.tolist() == order[:2] + [2]


def test_a_band_of_zero_is_eq17_with_a_brake_first_tie_break():
    cands = np.stack([_line(1.0, 2.0), _line(0.5, 1.0), _line(1.0, 2.0)])
    scores = np.array([1.0, 1.0, 0.99])
    ranking, _ = safety_first(scores, cands, np.arange(3), band_m=0.0)
    assert ranking.tolist() == [1, 0, 2]


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match="3 scores but 2 candidates"):
        safety_first(np.zeros(3), np.stack([_line(1.0), _line(2.0)]), np.arange(3))
    with pytest.raises(ValueError, match=r"\(N, T, 3\)"):
        path_lengths(np.zeros((2, 3)))
