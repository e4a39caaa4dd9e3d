"""The constructive generator's ``parallel`` family: a pedestrian on the ego's recorded path, a
truck beside the path hiding it, placed by geometry; both variants; errors that say why no
placement exists. (The default ``crossing`` family: tests/test_twins.py.)"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_augment import _road

from cobev.config import SimConfig
from cobev.geometry import box_corners
from cobev.scenarios import AugmentationError, WindowConfig, apply_augmentation, make_scenario
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.constructive import construct_augmentation, segments_hit_box, twin_seed
from cobev.scenarios.identify import identify
from cobev.scenarios.twins import make_twin
from cobev.sensing import seen_during


def _scene(make_recording, supporters=((-12.0, 2.0), (18.0, 8.0))):
    """Ego "7" eastbound at 8 m/s on y = 0 (at x = 0 at frame 40); supporters parked beside the
    road (the second one stands north of the road ahead, looking across it)."""
    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([8.0 * t, 0 * t, 0 * t, 8.0 + 0 * t, 0 * t], axis=1)
    tracks = [{"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego}]
    for i, (x, y) in enumerate(supporters):
        tracks.append({"id": str(20 + i), "type": "car", "length": 4.5, "width": 1.9,
                       "frames": f, "state": np.tile([x, y, -np.pi / 2, 0, 0], (80, 1))})
    return make_recording(tracks, scene="ROAD")


def test_segment_box_test_by_hand():
    # A unit box at the origin: the segment y = 0 from x = -2 to 2 crosses it, y = 0.6 misses.
    p0, p1 = np.array([[-2.0, 0.0], [-2.0, 0.6]]), np.array([[2.0, 0.0], [2.0, 0.6]])
    assert segments_hit_box(p0, p1, np.zeros(2), 0.0, 0.5, 0.5).tolist() == [True, False]
    # Rotated 45 degrees the box reaches 0.707 across: y = 0.6 now hits it.
    assert segments_hit_box(p0, p1, np.zeros(2), np.pi / 4, 0.5, 0.5).tolist() == [True, True]
    # A segment that stops short of the box does not hit it.
    assert not segments_hit_box(np.array([-2.0, 0.0]), np.array([-0.6, 0.0]), np.zeros(2), 0.0,
                                0.5, 0.5)


def test_the_pedestrian_meets_the_recorded_path_unseen_and_a_supporter_sees_it(make_recording):
    rec, road = _scene(make_recording), _road()
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    assert len(sc.comm) == 2
    aug = construct_augmentation(rec, road, sc, "ego", seed=twin_seed(0, "ROAD", "000", 40, "7"))
    assert aug.ok and aug.checks["pedestrian_seen_by_supporter"]
    assert aug.parameters["family"] == "parallel"
    # make_twin's parallel family is this generator with the window's twin seed.
    twin = make_twin(rec, road, sc, "parallel", seed=0)
    assert np.array_equal(twin.occluder_state, aug.occluder_state)
    k = aug.parameters["conflict_step"]
    frames = aug.pedestrian_frames
    n_obs = 30
    # At step k the pedestrian overlaps the ego's recorded box (x = 0.8 k, y = 0).
    ped_k = aug.pedestrian_state[n_obs - 1 + k]
    assert obb_overlap(ped_k[:2], ped_k[2], 1.0, 1.0, np.array([0.8 * k, 0.0]), 0.0, 4.5, 1.9)
    # During the observation window every sight line from the ego to the pedestrian's corners
    # crosses the occluder, and the re-simulated lidar agrees.
    ego_xy = np.stack([8.0 * (frames[:n_obs] - 40) * 0.1, 0 * frames[:n_obs]], axis=1)
    corners = box_corners(aug.pedestrian_state[:n_obs, :2], aug.pedestrian_state[:n_obs, 2], 1, 1)
    l_occ, w_occ = aug.occluder_size
    occ = aug.occluder_state[:n_obs]
    assert segments_hit_box(ego_xy[:, None], corners, occ[:, None, :2], occ[:, None, 2],
                            l_occ / 2, w_occ / 2).all()
    out = apply_augmentation(rec, aug)
    assert not seen_during(out, 0, sc.obs_frames, SimConfig().lidar)[out.index_of(aug.pedestrian_id)]
    # The parallel occluder drives beside the path, never on it: clear of the ego at every
    # frame, parallel to it.
    assert np.allclose(aug.occluder_state[:, 2], 0.0)
    ego_all = np.stack([8.0 * (frames - 40) * 0.1, 0 * frames], axis=1)
    assert not obb_overlap(aug.occluder_state[:, :2], aug.occluder_state[:, 2], l_occ, w_occ,
                           ego_all, 0.0, 4.5, 1.9).any()
    # The twin is communication-critical, and the same seed gives the same augmentation.
    sc2 = make_scenario(out, 40, 0, WindowConfig(), seed=0)
    assert identify(out, sc2).n_collide_unseen > 0
    again = construct_augmentation(rec, road, sc, "ego", seed=twin_seed(0, "ROAD", "000", 40, "7"))
    assert np.array_equal(again.pedestrian_state, aug.pedestrian_state)


def test_the_supporter_variant_also_blinds_one_supporter(make_recording):
    rec = _scene(make_recording, supporters=((-12.0, 2.0), (18.0, 8.0), (20.0, -8.0)))
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    aug = construct_augmentation(rec, _road(), sc, "supporter", seed=1)
    blocked = rec.index_of(aug.parameters["blocked_supporter"])
    out = apply_augmentation(rec, aug)
    ped = out.index_of(aug.pedestrian_id)
    lidar = SimConfig().lidar
    assert not seen_during(out, blocked, sc.obs_frames, lidar)[ped]
    assert not seen_during(out, 0, sc.obs_frames, lidar)[ped]
    assert aug.checks["pedestrian_seen_by_supporter"]


def test_errors_say_why_no_placement_exists(make_recording):
    rec = _scene(make_recording)
    sc = make_scenario(rec, 40, 0, WindowConfig(), seed=0)
    with pytest.raises(AugmentationError, match="needs two supporters"):
        construct_augmentation(rec, _road(), dataclasses.replace(sc, comm=sc.comm[:1]),
                               "supporter")
    # Parked cars line both road sides ahead of the ego: no truck fits beside its path.
    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([8.0 * t, 0 * t, 0 * t, 8.0 + 0 * t, 0 * t], axis=1)
    tracks = [{"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego}]
    for i, x in enumerate(np.arange(-10.0, 30.0, 5.0)):
        for j, y in enumerate((2.6, 5.2, -2.6, -5.2)):
            tracks.append({"id": f"{100 + 4 * i + j}", "type": "car", "length": 4.5,
                           "width": 1.9, "frames": f, "state": np.tile([x, y, 0, 0, 0], (80, 1))})
    boxed = make_recording(tracks, scene="ROAD")
    sc = make_scenario(boxed, 40, 0, WindowConfig(), seed=0)
    with pytest.raises(AugmentationError, match="none keeps (clear of every agent|hidden)"):
        construct_augmentation(boxed, _road(), sc)
