"""A supporter scoring for the ego removes the ego's box from the scene it observes."""

from __future__ import annotations

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.geometry import transform_points
from cobev.sensing import future_observations, observation_sequence, observe


def _line_of_three() -> Recording:
    # Supporter S at x=0, the ego E at x=10 (2 x 2), a car C at x=20 hidden behind E from S;
    # all facing +x, standing still over frames 1..3.
    rows = []
    for f in (1, 2, 3):
        for a, x in enumerate((0.0, 10.0, 20.0)):
            rows.append((f, a, x))
    frames, agents, xs = map(np.array, zip(*rows, strict=True))
    state = np.zeros((len(rows), 5))
    state[:, 0] = xs
    return Recording.from_rows(
        "HAND", "000", ["S", "E", "C"], ["car"] * 3, [2.0, 2.0, 2.0], [2.0, 2.0, 2.0],
        [False] * 3, frames, agents, state,
    )


def test_ignoring_the_ego_reveals_what_it_hid_and_frees_its_cells():
    rec, cfg = _line_of_three(), SimConfig()
    _, plain = observe(rec, 0, 1, cfg)
    _, ignoring = observe(rec, 0, 1, cfg, ignore=(1,))
    # Cell centres at the ego's centre (10, 0) and at C's centre (20, 0), supporter frame = world.
    (re, ce), (rc, cc) = np.floor(
        transform_points(plain.cell_from_world, np.array([[10.25, 0.25], [20.25, 0.25]]))
    ).astype(int)
    assert plain.classes[re, ce] == BevClass.OCCUPIED
    assert plain.classes[rc, cc] == BevClass.SHADOW  # C is behind E
    assert sorted(plain.visible.tolist()) == [1]
    assert ignoring.classes[re, ce] == BevClass.EMPTY
    assert ignoring.classes[rc, cc] == BevClass.OCCUPIED
    assert sorted(ignoring.visible.tolist()) == [2]


def test_sequences_and_targets_honour_ignore():
    rec, cfg = _line_of_three(), SimConfig()
    seq = observation_sequence(rec, 0, np.array([1, 2, 3]), cfg, ignore=(1,))
    fut = future_observations(rec, 0, 1, np.array([2, 3]), cfg, ignore=(1,))
    _, ref = observe(rec, 0, 1, cfg, ignore=(1,))
    assert np.array_equal(seq[-1], ref.classes)
    assert np.array_equal(fut[0], ref.classes)
    assert not np.array_equal(seq[-1], observe(rec, 0, 3, cfg)[1].classes)
