"""Oriented-box overlap and candidate collisions, with answers worked out by hand."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from cobev.geometry import box_corners
from cobev.scenarios import candidate_collisions, obb_overlap


def test_touching_counts_separated_does_not():
    z = np.zeros(2)
    assert obb_overlap(z, 0.0, 4.0, 2.0, np.array([4.0, 0.0]), 0.0, 4.0, 2.0)  # faces touch
    assert not obb_overlap(z, 0.0, 4.0, 2.0, np.array([4.001, 0.0]), 0.0, 4.0, 2.0)
    assert obb_overlap(z, 0.0, 4.0, 2.0, np.array([0.0, 2.0]), 0.0, 4.0, 2.0)
    assert not obb_overlap(z, 0.0, 4.0, 2.0, np.array([0.0, 2.01]), 0.0, 4.0, 2.0)


def test_rotated_boxes():
    z = np.zeros(2)
    # A unit square turned 45 degrees reaches sqrt(2)/2 = 0.707 from its centre.
    b = np.array([1.0 + 0.70, 0.0])
    assert obb_overlap(z, 0.0, 2.0, 2.0, b, np.pi / 4, 1.0, 1.0)
    assert not obb_overlap(z, 0.0, 2.0, 2.0, b + [0.02, 0], np.pi / 4, 1.0, 1.0)
    # Diagonal neighbours that an axis-aligned bounding-box test would call overlapping:
    # a thin 45-degree bar whose AABB covers the square's corner region but misses the square.
    bar = np.array([1.9, 1.9])
    assert not obb_overlap(z, 0.0, 2.0, 2.0, bar, -np.pi / 4, 3.0, 0.2)
    assert obb_overlap(z, 0.0, 2.0, 2.0, bar, np.pi / 4, 3.0, 0.2)


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-6, 6), y=st.floats(-6, 6), ya=st.floats(-3.2, 3.2), yb=st.floats(-3.2, 3.2),
    la=st.floats(0.5, 8), wa=st.floats(0.5, 3), lb=st.floats(0.5, 8), wb=st.floats(0.5, 3),
)
def test_matches_shapely(x, y, ya, yb, la, wa, lb, wb):
    a = Polygon(box_corners(np.zeros(2), np.array(ya), np.array(la), np.array(wa)))
    b = Polygon(box_corners(np.array([x, y]), np.array(yb), np.array(lb), np.array(wb)))
    gap = a.distance(b)
    inter = a.intersection(b).area
    got = bool(obb_overlap(np.zeros(2), ya, la, wa, np.array([x, y]), yb, lb, wb))
    if inter > 1e-6:
        assert got
    elif gap > 1e-6:
        assert not got


def test_vectorised_shapes_broadcast():
    xa = np.zeros((5, 3, 1, 2))
    xb = np.random.default_rng(0).uniform(-5, 5, (1, 3, 7, 2))
    out = obb_overlap(xa, 0.0, 4.0, 2.0, xb, 0.3, 1.0, 1.0)
    assert out.shape == (5, 3, 7)


def test_candidate_clips_box_only_at_last_step(make_recording):
    # Ego 4 m x 2 m; straight candidate x = 1, 2, 3 at steps 0..2; obstacle 1 m long centred
    # at x = 5.4: the ego's front reaches 3 + 2 = 5.0 >= 4.9 only at the last step.
    f = np.arange(1, 4)
    rec = make_recording([
        {"id": "1", "type": "car", "length": 4.0, "width": 2.0, "frames": f,
         "state": np.tile([0.0, 0, 0, 0, 0], (3, 1))},
        {"id": "9", "type": "car", "length": 1.0, "width": 1.0, "frames": f,
         "state": np.tile([5.4, 0.0, 0.0, 0.0, 0.0], (3, 1))},
        {"id": "8", "type": "car", "length": 1.0, "width": 1.0, "frames": f,
         "state": np.tile([40.0, 0.0, 0.0, 0.0, 0.0], (3, 1))},  # far: prefiltered out
    ])
    cand = np.array([[[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]],
                     [[1.0, 0, 0], [2.0, 0, 0], [2.8, 0, 0]]])  # second stops short
    res = candidate_collisions(cand, 4.0, 2.0, rec, f, exclude=0)
    k = int(np.flatnonzero(res.agents == 1)[0])
    assert res.hits[0, :, k].tolist() == [False, False, True]
    assert res.first_step[0, k] == 2 and res.first_step[1, k] == -1
    assert res.candidate_collides.tolist() == [True, False]
    assert 2 not in res.agents.tolist() and 0 not in res.agents.tolist()
    assert res.colliders().tolist() == [1]


def test_absent_agent_never_collides(make_recording):
    rec = make_recording([
        {"id": "1", "type": "car", "length": 4.0, "width": 2.0, "frames": np.arange(1, 4),
         "state": np.zeros((3, 5))},
        {"id": "9", "type": "car", "length": 4.0, "width": 2.0, "frames": np.array([3]),
         "state": np.array([[1.0, 0, 0, 0, 0]])},
    ])
    cand = np.zeros((1, 3, 3))
    res = candidate_collisions(cand, 4.0, 2.0, rec, np.array([1, 2, 3]), exclude=0)
    assert res.hits[0, :, 0].tolist() == [False, False, True]
