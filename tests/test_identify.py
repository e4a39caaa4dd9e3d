"""Identify on hand-built scenarios and on a few real roundabout windows."""

from __future__ import annotations

import numpy as np
import pytest

from cobev.scenarios import Scenario, WindowConfig, identify, make_scenario, make_scenarios


def _scenario(rec, comm_ids=()):
    sc = make_scenario(rec, 30, 0, WindowConfig(max_comm=0), 0)
    comm = tuple(rec.index_of(c) for c in comm_ids)
    return Scenario(sc.scene, sc.recording, sc.frame0, sc.ego, sc.ego_id, comm, tuple(comm_ids),
                    sc.obs_frames, sc.plan_frames)


def test_pedestrian_hidden_behind_truck_is_an_unseen_collider(hidden_pedestrian):
    rec = hidden_pedestrian(truck=True, supporter=True)
    crit = identify(rec, _scenario(rec, ("3",)))
    assert crit.n_candidates == 64
    assert crit.unseen_collider_ids == ("P1",)
    assert 0 < crit.n_collide_unseen <= crit.n_collide
    assert crit.candidate_collides_unseen.sum() == crit.n_collide_unseen
    # The parked car past the truck's front sees the pedestrian: communication resolves it.
    assert crit.resolvable_by == {"3": ("P1",)}
    assert crit.resolvable
    row = crit.to_row()
    assert row["unseen_collider_ids"] == "P1" and row["resolvable_by"] == "3:P1"


def test_supporter_that_cannot_see_does_not_resolve(hidden_pedestrian, make_recording):
    from conftest import _hidden_pedestrian_tracks

    tracks = _hidden_pedestrian_tracks(truck=True, supporter=False)
    # A car far behind the ego, also blinded by the truck.
    f = tracks[0]["frames"]
    tracks.append({"id": "4", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
                   "state": np.tile([-15.0, 0.0, 0.0, 0.0, 0.0], (len(f), 1))})
    rec = make_recording(tracks)
    crit = identify(rec, _scenario(rec, ("4",)))
    assert crit.unseen_collider_ids == ("P1",)
    assert crit.resolvable_by == {"4": ()}
    assert not crit.resolvable


def test_visible_pedestrian_is_not_unseen(hidden_pedestrian):
    rec = hidden_pedestrian(truck=False, supporter=False)
    crit = identify(rec, _scenario(rec))
    assert crit.n_collide > 0 and crit.collider_ids == ("P1",)
    assert crit.n_collide_unseen == 0 and crit.unseen_collider_ids == ()


def test_lazy_and_eager_agree(hidden_pedestrian):
    rec = hidden_pedestrian()
    for sc in make_scenarios(rec, WindowConfig(), 0):
        a, b = identify(rec, sc), identify(rec, sc, lazy=False)
        assert a.to_row() == b.to_row()


def test_steps_must_match_plan_frames(hidden_pedestrian):
    from cobev.scenarios import CandidateConfig

    rec = hidden_pedestrian()
    with pytest.raises(ValueError, match="steps"):
        identify(rec, _scenario(rec), cand_cfg=CandidateConfig(steps=5))


def test_real_roundabout_windows(interaction_root):
    from cobev.data.root import DataRoot

    root = DataRoot(interaction_root / "DR-v1_0")
    scene = "DR_DEU_Roundabout_OF"
    rec = root.load(scene, root.recordings(scene)[0])
    scs = make_scenarios(rec, WindowConfig(), seed=0)
    assert len(scs) > 500
    crits = [identify(rec, s) for s in scs[::40]]
    for c, s in zip(crits, scs[::40], strict=True):
        assert c.n_candidates == 64 and 0 <= c.n_collide_unseen <= c.n_collide <= 64
        assert set(c.resolvable_by) == set(s.comm_ids)
        assert set(c.unseen_collider_ids) <= set(c.collider_ids)
        assert len(s.comm) <= 3
