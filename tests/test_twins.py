"""Twins (``cobev.scenarios.twins``): the crossing occluder crosses the ego's view ahead during
the observation window and is off its path by the planning window; the pedestrian is unseen by
the ego and meets its recorded path; the family is recorded; eligibility; mining, evaluate's
collect and the dashboard catalog build the identical twin of a window."""

from __future__ import annotations

import numpy as np
import pytest
from test_augment import _road

from cobev.config import SimConfig
from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap
from cobev.scenarios import (
    AugmentationError,
    WindowConfig,
    apply_augmentation,
    make_scenario,
    make_twin,
    scenario_rng,
    twin_seed,
)
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.constructive import segments_hit_box
from cobev.sensing import seen_during

N_OBS = 30


def _cross_road(c: float = 5.0) -> RoadMap:
    """The two-lane east-west road of test_augment crossed by a two-lane north-south road
    (southbound lane centred on x = c, northbound on x = c + 3.5)."""
    x = np.linspace(-150.0, 150.0, 31)
    y = np.linspace(60.0, -60.0, 25)
    ew = lambda yy: np.stack([x, np.full_like(x, yy)], axis=1)  # noqa: E731
    ns = lambda xx: np.stack([np.full_like(y, xx), y], axis=1)  # noqa: E731  north -> south
    lanes = (
        Lanelet("10", "road", ew(1.75), ew(-1.75)),
        Lanelet("11", "road", ew(1.75)[::-1], ew(5.25)[::-1]),
        Lanelet("20", "road", ns(c + 1.75), ns(c - 1.75)),
        Lanelet("21", "road", ns(c + 1.75)[::-1], ns(c + 5.25)[::-1]),
    )
    return RoadMap("ROAD", (LaneBoundary("1", "line_thin", "solid", ew(-1.75)),), lanes)


def _scene(make_recording, speed=8.0, supporters=((-12.0, 2.0), (18.0, 8.0))):
    """Ego "7" eastbound at ``speed`` on y = 0 (x = 0 at frame 40), supporters parked."""
    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([speed * t, 0 * t, 0 * t, speed + 0 * t, 0 * t], axis=1)
    tracks = [{"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego}]
    for i, (x, y) in enumerate(supporters):
        tracks.append({"id": str(20 + i), "type": "car", "length": 4.5, "width": 1.9,
                       "frames": f, "state": np.tile([x, y, -np.pi / 2, 0, 0], (80, 1))})
    return make_recording(tracks, scene="ROAD")


def _assert_crossing_twin(rec, sc, aug):
    """The crossing family's promises, checked on the tracks themselves."""
    assert aug.ok and aug.parameters["family"] == "crossing"
    assert aug.checks["pedestrian_seen_by_supporter"]
    _, st = rec.track(sc.ego)
    ego = st[np.searchsorted(rec.track(sc.ego)[0], sc.frames)]  # Shape: (40, 5)
    occ, ped = aug.occluder_state, aug.pedestrian_state
    ln, wd = aug.occluder_size
    # Its heading crosses the ego's by 30 degrees or more.
    d = np.abs((occ[N_OBS - 1, 2] - ego[N_OBS - 1, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert np.sin(d) >= np.sin(np.deg2rad(30)) - 1e-9
    # During the observation window it crosses the ego's forward sight line (ego -> 10 m beyond
    # the front of its recorded box at the window's end) ...
    end = ego[-1, :2] + np.array([np.cos(ego[-1, 2]), np.sin(ego[-1, 2])]) * (4.5 / 2 + 10.0)
    hit = segments_hit_box(ego[:N_OBS, :2], np.repeat(end[None], N_OBS, 0), occ[:N_OBS, :2],
                           occ[:N_OBS, 2], ln / 2, wd / 2)
    assert hit.any()
    # ... and in the planning window it is off the part of the recorded path still ahead.
    for j in range(N_OBS, len(ego)):
        later = ego[j:]
        assert not obb_overlap(occ[j, :2], occ[j, 2], ln, wd, later[:, :2], later[:, 2],
                               4.5, 1.9).any()
    # The pedestrian: unseen by the ego at every observed frame (re-simulated lidar) ...
    out = apply_augmentation(rec, aug)
    lidar = SimConfig().lidar
    assert not seen_during(out, sc.ego, sc.obs_frames, lidar)[out.index_of(aug.pedestrian_id)]
    # ... meets the recorded path at its conflict step (overlaps the recorded box) ...
    k = aug.parameters["conflict_step"]
    p = ped[N_OBS - 1 + k]
    e = ego[N_OBS - 1 + k]
    assert obb_overlap(p[:2], p[2], 1.0, 1.0, e[:2], e[2], 4.5, 1.9)
    # ... and the two added boxes never touch.
    assert not obb_overlap(occ[:, :2], occ[:, 2], ln, wd, ped[:, :2], ped[:, 2], 1.0, 1.0).any()


def test_crossing_twin_on_a_crossroads_drives_a_lane_across_the_view(make_recording):
    rec = _scene(make_recording)
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    aug = make_twin(rec, _cross_road(), sc)  # the default family
    assert aug.parameters["occluder_path"] == "lane"
    assert aug.seed == twin_seed(0, *sc.key)
    _assert_crossing_twin(rec, sc, aug)
    # The occluder drives the north-south lanes (x = 5 or 8.5), not the ego's road.
    assert np.allclose(np.abs(np.cos(aug.occluder_state[:, 2])), 0.0, atol=1e-6)
    again = make_twin(rec, _cross_road(), sc, "crossing", seed=0)
    assert np.array_equal(again.occluder_state, aug.occluder_state)


def test_crossing_twin_without_a_crossing_lane_crosses_straight(make_recording):
    rec = _scene(make_recording)
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    aug = make_twin(rec, _road(), sc, "crossing", seed=0)
    assert aug.parameters["occluder_path"] == "straight"
    _assert_crossing_twin(rec, sc, aug)


def test_the_parallel_family_and_eligibility(make_recording):
    rec = _scene(make_recording)
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    par = make_twin(rec, _road(), sc, "parallel", seed=0)
    assert par.ok and par.parameters["family"] == "parallel"
    with pytest.raises(AugmentationError, match="no supporter") as err:
        make_twin(rec, _road(), make_scenario(rec, 40, 0, WindowConfig(max_comm=0), seed=0))
    assert err.value.constraint == "no_supporter"
    slow = _scene(make_recording, speed=1.0)
    with pytest.raises(AugmentationError, match="below 2.0 m/s") as err:
        make_twin(slow, _road(), make_scenario(slow, 40, 0, WindowConfig(), seed=0))
    assert err.value.constraint == "ego_too_slow"
    with pytest.raises(AugmentationError, match="unknown occluder family"):
        make_twin(rec, _road(), sc, "diagonal")


def test_scenario_rng_streams_are_independent_and_stable():
    key = ("S", "000", 40, "7")
    a = scenario_rng(0, key, "twin").integers(2**31, size=4)
    assert np.array_equal(a, scenario_rng(0, key, "twin").integers(2**31, size=4))
    assert not np.array_equal(a, scenario_rng(0, key, "supporters").integers(2**31, size=4))
    assert not np.array_equal(a, scenario_rng(1, key, "twin").integers(2**31, size=4))
    assert twin_seed(0, *key) == int(scenario_rng(0, key, "twin").integers(2**31))


def test_mining_evaluate_and_the_dashboard_build_the_same_twin(make_recording, monkeypatch):
    import cobev.scenarios.mining as mining
    import cobev.scenarios.twins as twins
    from cobev.evaluation.collect import CollectConfig, critical_in_recording
    from cobev.scenarios.mining import MiningConfig, window_rows
    from cobev_app.model.catalog import Catalog, InMemorySource, ScenarioEntry

    rec, road = _scene(make_recording), _cross_road()
    made = []
    real = twins.make_twin

    def spy(*args, **kwargs):
        aug = real(*args, **kwargs)
        made.append(aug)
        return aug

    monkeypatch.setattr(mining, "make_twin", spy)
    rows = window_rows(rec, road, "ROAD", "000", [(40, "7", False, True)],
                       MiningConfig(augment=True))
    assert rows[0]["aug_ok"] == 1 and "PA1" in rows[0]["unseen_collider_ids"]
    mined = made[-1]
    # evaluate's collect: the twin of the same window, on its augmented recording.
    found = [cs for cs in critical_in_recording(rec, road, CollectConfig(
        max_per_recording=0, augment_per_recording=10)) if cs.scenario.frame0 == 40]
    assert len(found) == 1 and found[0].family == "crossing"
    assert found[0].table_kind == "twin-crossing"
    # With originals the same window also comes as recorded, once, right after its twin.
    both = [cs for cs in critical_in_recording(rec, road, CollectConfig(
        max_per_recording=0, augment_per_recording=10, originals=True))
        if cs.scenario.frame0 == 40]
    assert [cs.table_kind for cs in both] == ["twin-crossing", "original"]
    assert both[1].recording is rec and both[1].n_collide_unseen == 0
    assert both[1].scenario.recording == "000" and both[0].scenario.recording == "000+aug"
    scored = found[0].recording
    # the dashboard's twin row of that window.
    cat = Catalog([InMemorySource({"ROAD": (road, {"000": rec})})], occluder="crossing")
    shown = cat.twin(ScenarioEntry(0, "ROAD", "000", 40, "7", ("20", "21"), 1, 1, twin=True))
    assert shown is not None
    for tid, state in ((mined.occluder_id, mined.occluder_state),
                       (mined.pedestrian_id, mined.pedestrian_state)):
        fr, st = scored.track(scored.index_of(tid))
        assert np.array_equal(fr, mined.occluder_frames) and np.allclose(st, state)
    assert np.array_equal(shown.occluder_state, mined.occluder_state)
    assert np.array_equal(shown.pedestrian_state, mined.pedestrian_state)
    assert shown.parameters == mined.parameters and shown.seed == mined.seed
    # A row that names its family wins over the catalog's own (the dashboard's is parallel).
    other = Catalog([InMemorySource({"ROAD": (road, {"000": rec})})])
    assert other.occluder == "parallel"
    named = other.twin(ScenarioEntry(0, "ROAD", "000", 40, "7", ("20", "21"), 1, 1, twin=True,
                                     family="crossing"))
    assert named is not None and named.parameters == mined.parameters


def test_the_gap_timed_occluder_waits_for_the_lead_to_pass(make_recording):
    """The ego (x = 8 t, y = 0) follows a lead 16 m ahead (x = 16 + 8 t); a car occluder
    (4.6 x 1.9) heading south stands at (6, -3.7) at t = 0 (off the path: its north edge at
    -1.4 < -0.95 - 0.3). Grown by the 0.2 m margin it overlaps the lead whenever its centre is
    north of -3.45 while |x_lead - 6| <= 2.25 + 0.95 + 0.2, i.e. for t in [-1.675, -0.825]
    (frames -1.6 .. -0.9 s). Every fixed profile is still crossing then and hits the lead. An
    arrival at 6 m/s braking at 3 m/s^2 to stop at t_stop is sqrt(1.4 / 1.5) = 0.966 s from
    its stop when its north edge leaves the sight line (y = 0): it meets the sight line at the
    first frame (-2.9 s) only if t_stop >= -1.934 and is stopped south of -3.45 through the
    lead's passage if t_stop < -1.284 (0.316 s from its stop it is 0.15 m short of it). So
    the first arrival on the 0.1 s grid is t_stop = -1.9 s: it crossed ahead of the lead and
    waits for it to pass; no stand-and-go profile (accelerating from rest, it is fastest last)
    fits."""
    import dataclasses

    import cobev.scenarios.twins as tw
    from cobev.scenarios.constructive import window_recording

    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([8 * t, 0 * t, 0 * t, 8 + 0 * t, 0 * t], axis=1)
    lead = ego + np.array([16.0, 0, 0, 0, 0])
    rec = make_recording([
        {"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego},
        {"id": "8", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": lead}],
        scene="ROAD")
    frames = np.arange(11, 51)
    local = window_recording(rec, 11, 50)
    ego_states = ego[10:50]
    tt = np.arange(-29, 11) * 0.1
    xcfg = dataclasses.replace(tw.CrossingConfig(), gap_accels_mps2=(3.0,),
                               gap_speeds_mps=(12.0,), gap_arrival_speeds_mps=(6.0,),
                               gap_depart_s=(0.0,), gap_cell_m=0.1, gap_per_pose=1)
    prof = tw._gap_profile_rows(xcfg, N_OBS)
    pose = (np.array([[6.0, -3.7]]), np.array([-np.pi / 2]), np.array([-1]))
    hl, hw = np.array([2.3]), np.array([0.95])
    pick = tw._gap_timed({}, *pose, hl, hw, prof, tt, local, frames, ego_states, (4.5, 1.9),
                         N_OBS, None, xcfg)
    u_in, a_in, t_stop, t_go, a, u = prof[pick[0, 0]]
    assert (u_in, a_in, t_go, a, u) == (6.0, 3.0, 0.0, 3.0, 12.0)
    assert t_stop == pytest.approx(-1.9)
    # The exact tests agree: the chosen track is clear of both cars, crosses the view while
    # observed and is off the path when planning; every fixed profile hits the lead.
    for rows, clear in ((prof[pick[0]], True), (tw._fixed_profiles(xcfg), False)):
        n = len(rows)
        occ = tw._occluder_tracks({}, np.repeat(pose[0], n, 0), np.repeat(pose[1], n),
                                  np.repeat(pose[2], n), rows, tt)
        ok = tw._occluder_clear(local, frames, occ, np.repeat(hl, n), np.repeat(hw, n), 0.2)
        assert (ok == clear).all()
    chosen = tw._occluder_tracks({}, *pose, prof[pick[0]], tt)
    keep, _ = tw._track_tests(chosen, hl, hw, ego_states, (4.5, 1.9), N_OBS, None, xcfg)
    assert list(keep) == [0]
    track = chosen[0]
    assert track[0, 1] == pytest.approx(-3.7 + 1.5 * 1.0 ** 2)  # 1 s before its stop
    assert np.allclose(track[10:30, :2], [6.0, -3.7]) and np.allclose(track[10:30, 3:], 0.0)


def test_the_rescue_keeps_placements_the_checks_can_pass_helper_seen_first(make_recording):
    """``_rescue_order`` on hand-made placements. The ego "7" drives east at 8 m/s (x = 8 t);
    its straight candidate covers x = 1.75 .. 10.25 over the planning steps 5 .. 10, so a
    pedestrian standing on the path at (6, 0) or (7, 0) then is hit, one at (6, 8) is not
    (after 1 s the sharpest candidate has turned 0.3 rad, its centre 1.2 m from the axis).
    Helper "20" stands at (6, 15); a parked car "30" (4.5 x 2) at (6, 9) blocks its sight of a
    pedestrian observed at (6, 3.5) (every line to x in 5.5 .. 6.5 crosses x 5.7 .. 6.3 at
    y = 9, inside the car's 3.75 .. 8.25) but not of one observed at (16, 3.5) (that line is
    at x = 11.2 at y = 9), 15.3 m away (lidar range 40 m). The occluder is far off (50, 50).
    So of [blocked, never on the path, seen] the rescue keeps [seen, blocked]."""
    import cobev.scenarios.twins as tw
    from cobev.scenarios.candidates import CandidateConfig
    from cobev.scenarios.constructive import window_recording

    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([8 * t, 0 * t, 0 * t, 8 + 0 * t, 0 * t], axis=1)
    still = lambda x, y, yaw=0.0: np.tile([x, y, yaw, 0.0, 0.0], (len(f), 1))  # noqa: E731
    rec = make_recording([
        {"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego},
        {"id": "20", "type": "car", "length": 4.5, "width": 1.9, "frames": f,
         "state": still(6.0, 15.0, -np.pi / 2)},
        {"id": "30", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
         "state": still(6.0, 9.0)}], scene="ROAD")
    frames = np.arange(11, 51)
    local = window_recording(rec, 11, 50)

    def ped(obs_xy, plan_xy):
        p = np.zeros((40, 5))
        p[:N_OBS, :2], p[N_OBS:, :2] = obs_xy, plan_xy
        return p

    occ = np.tile([50.0, 50.0, 0.0, 0.0, 0.0], (40, 1))
    blocked = (occ, ped((6.0, 3.5), (6.0, 0.0)), (4.6, 1.9), "car", {"name": "blocked"})
    off_path = (occ, ped((6.0, 8.0), (6.0, 8.0)), (4.6, 1.9), "car", {"name": "off"})
    seen = (occ, ped((16.0, 3.5), (7.0, 0.0)), (4.6, 1.9), "car", {"name": "seen"})
    order = tw._rescue_order(local, None, local.index_of("7"), 40, N_OBS, frames, (4.5, 1.9),
                             1.0, [blocked, off_path, seen], [local.index_of("20")], 40.0,
                             CandidateConfig())
    assert [pl[4]["name"] for pl in order] == ["seen", "blocked"]


def test_the_rescue_changes_no_twin_the_first_search_finds(make_recording):
    """The crossing twin of the crossroads window is built by the first search; with the rescue
    switched off it is the same twin (tracks and parameters)."""
    import dataclasses

    import cobev.scenarios.twins as tw

    rec = _scene(make_recording)
    road = _cross_road()
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    seed = twin_seed(0, *sc.key)
    a = tw.construct_crossing(rec, road, sc, "ego", seed)
    b = tw.construct_crossing(rec, road, sc, "ego", seed,
                              xcfg=dataclasses.replace(tw.CrossingConfig(), rescue=False))
    assert "rescue" not in a.parameters and a.parameters == b.parameters
    assert np.array_equal(a.occluder_state, b.occluder_state)
    assert np.array_equal(a.pedestrian_state, b.pedestrian_state)
