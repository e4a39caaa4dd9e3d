"""Augmentations: generation checks, purity, JSON, manual ones, errors, writing a data root."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap
from cobev.scenarios import (
    Augmentation,
    AugmentationError,
    WindowConfig,
    apply_augmentation,
    check_augmentation,
    generate_augmentation,
    identify,
    make_scenario,
    write_augmented_root,
)


def _road(with_lanes: bool = True) -> RoadMap:
    """A straight two-way road along x (eastbound y in [-1.75, 1.75], westbound [1.75, 5.25])."""
    x = np.linspace(-150.0, 150.0, 31)
    line = lambda y: np.stack([x, np.full_like(x, y)], axis=1)  # noqa: E731
    bounds = (
        LaneBoundary("1", "line_thin", "solid", line(-1.75)),
        LaneBoundary("2", "line_thin", "dashed", line(1.75)),
        LaneBoundary("3", "line_thin", "solid", line(5.25)),
    )
    lanes = (
        Lanelet("10", "road", line(1.75), line(-1.75)),
        Lanelet("11", "road", line(1.75)[::-1], line(5.25)[::-1]),
    ) if with_lanes else ()
    return RoadMap("ROAD", bounds, lanes)


def _ego_scene(make_recording, speed=8.0, extra=()):
    f = np.arange(1, 81)
    t = (f - 40) * 0.1
    ego = np.stack([speed * t, 0 * t, 0 * t, speed + 0 * t, 0 * t], axis=1)
    tracks = [{"id": "7", "type": "car", "length": 4.5, "width": 1.9, "frames": f, "state": ego}]
    tracks += list(extra)
    return make_recording(tracks, scene="ROAD")


def test_generated_augmentation_passes_its_checks(make_recording):
    rec = _ego_scene(make_recording)
    road = _road()
    aug = generate_augmentation(rec, road, "7", 40, seed=3)
    assert aug.ok and aug.kind == "adversarial" and 1 <= aug.attempts <= 40
    assert aug.occluder_id == "A1" and aug.pedestrian_id == "PA1"
    assert aug.checks["pedestrian_unseen_by_target"] and aug.checks["pedestrian_collides"]
    assert aug.checks["n_candidates_hit_pedestrian"] >= 1
    assert aug.checks["occluder_on_drivable_area"] and aug.checks["spawn_clear"]
    assert aug.checks["pedestrian_max_speed_mps"] <= 3.0 + 1e-6
    assert aug.occluder_size == (10.0, 2.5)
    assert aug.occluder_frames.tolist() == list(range(11, 51))
    # Same seed, same augmentation.
    again = generate_augmentation(rec, road, "7", 40, seed=3)
    assert np.array_equal(again.pedestrian_state, aug.pedestrian_state)
    # Applying is pure and the twin window is communication-critical.
    out = apply_augmentation(rec, aug)
    assert rec.num_agents == 1 and out.num_agents == 3
    assert out.agent_types[1] == "truck" and out.is_pedestrian[2]
    crit = identify(out, make_scenario(out, 40, 0, WindowConfig(), 0))
    assert "PA1" in crit.unseen_collider_ids and crit.n_collide_unseen >= 1


def test_json_round_trip_and_recheck(make_recording):
    rec = _ego_scene(make_recording)
    aug = generate_augmentation(rec, _road(), "7", 40, seed=1)
    back = Augmentation.from_json(aug.to_json())
    d = json.loads(aug.to_json())
    for key in ("target_id", "frame0", "occluder_id", "pedestrian_id", "checks", "seed"):
        assert key in d
    assert back.checks == {k: (bool(v) if isinstance(v, bool) else float(v))
                           for k, v in aug.checks.items()}
    assert np.allclose(back.occluder_state, aug.occluder_state)
    assert back.ok
    assert check_augmentation(rec, back, _road())["pedestrian_unseen_by_target"]


def test_manual_augmentation_is_the_same_kind(make_recording):
    rec = _ego_scene(make_recording)
    frames = np.arange(11, 51)
    occ = np.tile([14.0, 3.5, np.pi, 0, 0], (40, 1))[:, :3]
    ped = np.tile([20.0, 3.5, 0.0], (40, 1))
    aug = Augmentation.manual("7", 40, frames, occ, frames, ped)
    assert isinstance(aug, Augmentation) and aug.kind == "manual" and aug.seed is None
    checks = check_augmentation(rec, aug, _road())
    assert checks["pedestrian_unseen_by_target"]  # the truck stands between
    assert not checks["pedestrian_collides"]      # but nobody walks into the lane
    assert not aug.with_checks(checks).ok
    only_ped = Augmentation.manual("7", 40, pedestrian_frames=frames, pedestrian_poses=ped)
    assert only_ped.occluder_id is None
    assert apply_augmentation(rec, only_ped).num_agents == 2
    # A pedestrian alone is judged on the pedestrian: no occluder, so none that hits anyone.
    lone = check_augmentation(rec, only_ped, _road())
    assert lone["occluder_clear_all_frames"] and lone["occluder_clear_of_target"]
    with pytest.raises(ValueError, match="consecutive"):
        Augmentation.manual("7", 40, frames[::2], occ[::2])


def test_bad_requests_raise_clear_errors(make_recording):
    rec = _ego_scene(make_recording)
    road = _road()
    with pytest.raises(AugmentationError, match="'99'"):
        generate_augmentation(rec, road, "99", 40)
    with pytest.raises(AugmentationError, match="outside recording"):
        generate_augmentation(rec, road, "7", 75)
    with pytest.raises(AugmentationError, match="outside recording"):
        generate_augmentation(rec, road, "7", 5)
    short = _ego_scene(make_recording, extra=[
        {"id": "8", "type": "car", "length": 4.5, "width": 1.9, "frames": np.arange(30, 81),
         "state": np.tile([-30.0, 0, 0, 0, 0], (51, 1))}])
    with pytest.raises(AugmentationError, match="not present throughout"):
        generate_augmentation(short, road, "8", 40)


def test_no_room_for_an_occluder(make_recording):
    # A moving ego (8 m/s: eligible) between two rows of cars parked bumper to bumper on both
    # sides of its lane: no truck (nor van) fits beside its path clear of every agent. The
    # reason is the parked cars: without them the same window gets an augmentation (the control).
    f = np.arange(1, 81)
    park = [
        {"id": str(10 + i), "type": "car", "length": 4.5, "width": 1.9, "frames": f,
         "state": np.tile([x, y, 0, 0, 0], (80, 1))}
        for i, (x, y) in enumerate((x, y) for y in (-2.6, 2.6) for x in np.arange(-20.0, 61.0, 5.0))
    ]
    assert generate_augmentation(_ego_scene(make_recording), _road(), "7", 40, seed=0).ok
    rec = _ego_scene(make_recording, extra=park)
    with pytest.raises(AugmentationError, match="none keeps clear of every agent") as err:
        generate_augmentation(rec, _road(), "7", 40, seed=0)
    assert err.value.constraint == "geometry:clearance"


def test_id_clash_is_refused(make_recording):
    rec = _ego_scene(make_recording)
    aug = Augmentation.manual("7", 40, pedestrian_frames=np.arange(11, 51),
                              pedestrian_poses=np.zeros((40, 3)), pedestrian_id="7")
    with pytest.raises(AugmentationError, match="already"):
        apply_augmentation(rec, aug)


def test_write_augmented_root_reloads(make_recording, tmp_path):
    from cobev.data.root import DataRoot

    rec = _ego_scene(make_recording)
    road = _road()
    aug = generate_augmentation(rec, road, "7", 40, seed=2)
    path = write_augmented_root(rec, road, aug, tmp_path / "aug")
    assert path.name == "augmentation.json"
    root = DataRoot(tmp_path / "aug")
    assert root.scenes() == ["ROAD"]
    back = root.load("ROAD", root.recordings("ROAD")[0])
    assert {"7", "A1", "PA1"} <= set(back.track_ids.tolist())
    assert back.is_pedestrian[back.index_of("PA1")]
    assert Augmentation.from_json(path.read_text()).pedestrian_id == "PA1"
    with pytest.raises(FileExistsError):
        write_augmented_root(rec, road, aug, tmp_path / "aug")



def test_occluder_driving_through_a_car_fails_the_path_check(make_recording):
    # A car parked in the westbound lane at x = 20; the manual occluder drives west along that
    # lane from x = 40 at 5 m/s over frames 11..50 and passes through it around frame 23.
    f = np.arange(1, 81)
    parked = {"id": "9", "type": "car", "length": 4.5, "width": 1.9, "frames": f,
              "state": np.tile([20.0, 3.5, np.pi, 0.0, 0.0], (len(f), 1))}
    rec = _ego_scene(make_recording, extra=[parked])
    frames = np.arange(11, 51)
    x = 40.0 - 0.5 * (frames - 11)
    occ = np.stack([x, np.full_like(x, 3.5), np.full_like(x, np.pi)], axis=1)
    checks = check_augmentation(rec, Augmentation.manual("7", 40, frames, occ), _road())
    assert checks["spawn_clear"]  # clear at its first frame ...
    assert not checks["occluder_clear_all_frames"]  # ... but not on its way
    clear = check_augmentation(rec, Augmentation.manual("7", 40, frames, occ + [0.0, 60.0, 0.0]))
    assert clear["occluder_clear_all_frames"]


@pytest.mark.parametrize(("ped_x", "avoidable"), [(3.0, False), (14.0, True)])
def test_avoidable_means_some_candidate_escapes(make_recording, ped_x, avoidable):
    # Ego at 8 m/s, front bumper at x = 2.25 at t = 0. Braking at the limit (-6 m/s^2) it still
    # travels 8 - 3 = 5 m in the planning second, so a pedestrian standing at x = 3 (box
    # [2.5, 3.5]) is hit by every candidate; one at x = 14 (box [13.5, 14.5]) lies beyond the
    # braking candidates' reach (their front stops by 2.25 + 5 = 7.25 m), so some escape.
    rec = _ego_scene(make_recording)
    frames = np.arange(11, 51)
    ped = np.tile([ped_x, 0.0, 0.0], (40, 1))
    checks = check_augmentation(rec, Augmentation.manual("7", 40, pedestrian_frames=frames,
                                                         pedestrian_poses=ped))
    assert checks["avoidable"] is avoidable
    assert (checks["n_candidates_free"] == 0) is (not avoidable)
