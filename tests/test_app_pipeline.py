"""cobev.pipeline's caches give the reference numbers: per-frame observations equal
``observation_sequence`` / ``future_observations``, footprint scores equal ``score_candidates``,
batched forecasts equal one-at-a-time ones, and a far occluder leaves an agent's frames cached."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from test_app_scene import FRAME0, road_recording

from cobev import pipeline as pl
from cobev.forecast import ForecastNet, save_forecaster
from cobev.planning import score_candidates
from cobev.scenarios.augment import Augmentation, apply_augmentation
from cobev.scenarios.windows import WindowConfig, make_scenario
from cobev.sensing import future_observations, observation_sequence

SIM = pl.PipelineSettings().sim


@pytest.fixture(scope="module")
def scenario():
    rec = road_recording()
    sc = make_scenario(rec, FRAME0, rec.index_of("1"), WindowConfig(), 0)
    sc = sc.__class__(**{**sc.__dict__, "comm": (1, 2, 3), "comm_ids": ("2", "3", "4")})
    return rec, sc


@pytest.fixture(scope="module")
def cnn_settings(tmp_path_factory):
    torch.manual_seed(0)
    path = save_forecaster(tmp_path_factory.mktemp("w") / "net.pt", ForecastNet())
    return pl.PipelineSettings(forecaster="cnn", weights=str(path))


def test_scene_observation_matches_sensing_reference(scenario):
    rec, sc = scenario
    cache = pl.StageCache()
    for agent, body in ((0, ()), (2, (0,))):
        frames = sc.obs_frames[-6:]
        ref = observation_sequence(rec, agent, frames, SIM, body=body)
        grid = rec.state_at(agent, int(frames[-1]))[:3]
        got = [
            pl.scene_observation(rec, agent, int(f), SIM, None, grid, False, body, cache)[1]
            for f in frames
        ]
        assert np.array_equal(np.stack([o.classes for o in got]), ref)
        fut = future_observations(rec, agent, sc.frame0, sc.plan_frames, SIM, True, body=body)
        pose = rec.state_at(agent, sc.frame0)[:3]
        got = [
            pl.scene_observation(rec, agent, int(f), SIM, pose, None, True, body, cache)[1]
            for f in sc.plan_frames
        ]
        assert np.array_equal(np.stack([o.classes for o in got]), fut)


@pytest.mark.parametrize("strategy", ["min", "max", "avg"])
def test_footprint_scores_equal_score_candidates(scenario, strategy):
    rec, sc = scenario
    st = pl.PipelineSettings(forecaster="oracle")
    cands = pl.candidates_ego(rec, sc, st.candidates)
    ego_pose = rec.state_at(sc.ego, sc.frame0)[:3]
    size = (float(rec.length[sc.ego]), float(rec.width[sc.ego]))
    for agent in (0, 1, 3):
        af = pl.agent_forecast(rec, sc, agent, st)
        fp = pl.footprint_plan(cands, ego_pose, af.pose, SIM, *size)
        got = pl.footprint_scores(af.forecast, af.sdf, fp, strategy)
        ref = score_candidates(
            af.forecast, af.sdf, cands, ego_pose, af.pose, SIM.grid, *size, strategy
        )
        for k in ("C", "f_o", "p_o", "f_s", "p_s"):
            assert np.array_equal(getattr(got, k), getattr(ref, k)), k


def test_batched_cnn_forecasts_equal_single_ones(scenario, cnn_settings):
    rec, sc = scenario
    req = [pl.ForecastRequest(a, gt, "cnn") for a, gt in ((0, False), (1, False), (2, False),
                                                           (0, True))]
    batch = pl.agent_forecasts(rec, sc, req, cnn_settings)
    for r in req:
        one = pl.agent_forecast(rec, sc, r.agent, cnn_settings, r.ground_truth)
        np.testing.assert_allclose(batch[r].forecast.P, one.forecast.P, atol=1e-5)


def test_far_occluder_keeps_frames_and_result_equals_uncached(scenario, cnn_settings):
    rec, sc = scenario
    cache = pl.StageCache()
    pl.run_scenario(rec, None, sc, cnn_settings, cache)
    frames = sc.frames
    far = rec.state_at(0, FRAME0)[:3] + [0.0, 200.0, 0.0]
    aug = Augmentation.manual("1", FRAME0, frames, np.tile(far, (len(frames), 1)))
    rec2 = apply_augmentation(rec, aug)
    n_before = len(cache._data["obsframe"])
    res = pl.run_scenario(rec2, None, sc, cnn_settings, cache)
    assert len(cache._data["obsframe"]) == n_before  # nothing re-simulated
    ref = pl.run_scenario(rec2, None, sc, cnn_settings)
    assert np.array_equal(res.ranking, ref.ranking)
    assert res.outcomes == ref.outcomes
    # A near occluder changes the ego's frames.
    near = rec.state_at(0, FRAME0)[:3] + [6.0, 3.0, 0.0]
    aug = Augmentation.manual("1", FRAME0, frames, np.tile(near, (len(frames), 1)))
    pl.run_scenario(apply_augmentation(rec, aug), None, sc, cnn_settings, cache)
    assert len(cache._data["obsframe"]) > n_before


def test_session_recording_reapplies_only_what_moved(monkeypatch):
    """Moving the last placed agent re-applies only it (the others' recording is reused), an
    equal placement gives the same recording object back, and every one equals a recording
    built from scratch."""
    from test_app_scene import TEST_SETTINGS, ego_entry, road_catalog

    from cobev_app.model import session as session_mod
    from cobev_app.model.session import Session

    cat = road_catalog()
    s = Session(cat, TEST_SETTINGS)
    s.load(ego_entry(cat))
    s.add_occluder()
    s.add_pedestrian()
    first = s.recording
    calls = []
    real = session_mod.apply_augmentation
    monkeypatch.setattr(session_mod, "apply_augmentation",
                        lambda rec, aug: calls.append(aug) or real(rec, aug))
    p = s.state.placed[1].pose_at(FRAME0)
    s.move_placed(1, p[0] + 1.0, p[1], p[2])
    moved = s.recording
    assert len(calls) == 1 and calls[0].pedestrian_id == s.state.placed[1].track_id
    assert s.undo() and s.recording is first and len(calls) == 1
    assert s.redo() and s.recording is moved
    # The same placement again, as new objects: the same recording.
    s.state = s.state.__class__(**{**s.state.__dict__, "placed": tuple(
        q.__class__(**q.__dict__) for q in s.state.placed)})
    assert s.recording is moved and len(calls) == 1
    ref = s.base
    for q in s.state.placed:
        ref = real(ref, q.augmentation(s.scenario0.ego_id, s.scenario0.frame0))
    for field in ("track_ids", "frame_ids", "agent_index", "state", "length", "width"):
        assert np.array_equal(getattr(moved, field), getattr(ref, field)), field


def test_stage_cache_bounds_each_stage():
    c = pl.StageCache(limits={"forecast": 2})
    for i in range(5):
        c.get(("forecast", i), lambda i=i: i)
        c.get(("table", i), lambda i=i: i)
    assert len(c._data["forecast"]) == 2 and len(c._data["table"]) == 5
    assert c.get(("forecast", 4), lambda: -1) == 4


def test_stage_cache_computes_a_key_once_for_threads_asking_at_once():
    """Two of a session's threads (the plan worker, a client's action) asking for the same
    stage at once get one computation and one value; a failed one leaves the key to the next
    caller; a stage asking for its own key computes it (no wait on itself)."""
    import threading

    cache = pl.StageCache()
    calls, gate, out = [], threading.Event(), []

    def compute():
        calls.append(threading.get_ident())
        gate.wait(5.0)
        return object()

    threads = [threading.Thread(target=lambda: out.append(cache.get(("result", 1), compute)))
               for _ in range(3)]
    for th in threads:
        th.start()
    t0 = time.monotonic()
    while not calls and time.monotonic() - t0 < 5.0:
        time.sleep(0.01)
    time.sleep(0.2)  # the other two are asking by now
    gate.set()
    for th in threads:
        th.join(5.0)
    assert len(calls) == 1 and len(out) == 3 and all(v is out[0] for v in out)

    def fails():
        raise ValueError("no")

    with pytest.raises(ValueError):
        cache.get(("frame", 2), fails)
    assert cache.get(("frame", 2), lambda: 7) == 7
    assert cache.get(("seen", 3), lambda: cache.get(("seen", 3), lambda: 4) + 1) == 5


def test_quick_index_is_cached_outside_the_root_and_twins_regenerate(tmp_path, monkeypatch):
    from cobev.data import default_data_root
    from cobev_app.model.catalog import Catalog, rank_key

    root = default_data_root()
    before = sorted(p.name for p in root.rglob("*"))
    monkeypatch.setenv("COBEV_CACHE", str(tmp_path))
    cat = Catalog([root], quick_windows=3)
    rows = cat.entries()
    assert (
        rows and cat.ready and rows == sorted(rows, key=rank_key)
    )
    assert list(tmp_path.glob("dashboard-index/*/criticality.csv"))  # cached in the cache dir
    assert sorted(p.name for p in root.rglob("*")) == before  # nothing written into the root
    twins = [e for e in rows if e.twin]
    assert twins and twins[0] == rows[0]  # the most critical row is an augmented twin
    aug = cat.twin(twins[0])
    assert aug is not None and aug.occluder_id is not None
    again = Catalog([root], quick_windows=3)
    assert again.entries() == rows  # read back from the cache
