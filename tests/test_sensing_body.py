"""The ego is a physical object in its supporters' view: it blocks their rays (what lies behind it
is SHADOW), but its own cells are EMPTY, never an obstacle against its own candidates."""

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


def _cells(obs, points):
    return np.floor(transform_points(obs.cell_from_world, np.asarray(points))).astype(int)


def test_the_ego_blocks_a_supporters_rays_and_its_own_cells_are_empty():
    rec, cfg = _line_of_three(), SimConfig()
    _, plain = observe(rec, 0, 1, cfg)
    _, honest = observe(rec, 0, 1, cfg, body=(1,))
    # Cell centres at the ego's centre (10, 0), just behind its front face (10.75, 0) and at
    # C's centre (20, 0); supporter frame = world.
    (re, ce), (rf, cf), (rc, cc) = _cells(plain, [[10.25, 0.25], [10.75, 0.25], [20.25, 0.25]])
    assert plain.classes[re, ce] == BevClass.OCCUPIED
    assert plain.classes[rc, cc] == BevClass.SHADOW  # C is behind E
    assert sorted(plain.visible.tolist()) == [1]
    # With the ego as a planner body: C stays SHADOW (the ego still blocks the rays), the ego's
    # cells, inside and behind its front face, are EMPTY rather than OCCUPIED or SHADOW.
    assert honest.classes[rc, cc] == BevClass.SHADOW
    assert honest.classes[re, ce] == BevClass.EMPTY
    assert honest.classes[rf, cf] == BevClass.EMPTY
    assert sorted(honest.visible.tolist()) == [1]
    # The ego's 2 x 2 m box holds 16 cell centres: they are all that changed.
    changed = plain.classes != honest.classes
    assert int(changed.sum()) == 16
    assert np.all(plain.classes[changed] == BevClass.OCCUPIED)
    assert np.all(honest.classes[changed] == BevClass.EMPTY)


def test_ground_truth_vision_blanks_the_body_too():
    rec, cfg = _line_of_three(), SimConfig()
    _, gt = observe(rec, 0, 1, cfg, ground_truth=True, body=(1,))
    (re, ce), (rc, cc) = _cells(gt, [[10.25, 0.25], [20.25, 0.25]])
    assert gt.classes[re, ce] == BevClass.EMPTY
    assert gt.classes[rc, cc] == BevClass.OCCUPIED  # no occlusion in ground-truth vision


def test_sequences_and_targets_honour_body():
    rec, cfg = _line_of_three(), SimConfig()
    seq = observation_sequence(rec, 0, np.array([1, 2, 3]), cfg, body=(1,))
    fut = future_observations(rec, 0, 1, np.array([2, 3]), cfg, body=(1,))
    _, ref = observe(rec, 0, 1, cfg, body=(1,))
    assert np.array_equal(seq[-1], ref.classes)
    assert np.array_equal(fut[0], ref.classes)
    assert not np.array_equal(seq[-1], observe(rec, 0, 3, cfg)[1].classes)
