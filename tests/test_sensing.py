"""CoBEV-Sim with answers worked out by hand (scan, raster, conventions, sequences)."""

from __future__ import annotations

import numpy as np
import pytest

from cobev.classes import BevClass
from cobev.config import GridConfig, LidarConfig, SimConfig
from cobev.data.recording import AgentBoxes, Recording
from cobev.geometry import transform_points
from cobev.sensing import (
    cast_scan,
    cast_scan_bruteforce,
    future_observations,
    observation_sequence,
    observe,
    observe_boxes,
    raster_bruteforce,
    seen_during,
    visibility,
    visible_agents,
)

LIDAR = LidarConfig()  # 720 rays, 40 m
CFG = SimConfig()
ORIGIN = np.zeros(3)


def boxes(rows, index=None) -> AgentBoxes:
    """rows of (x, y, yaw, length, width)."""
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    idx = np.arange(len(a)) if index is None else np.asarray(index)
    return AgentBoxes(idx, a[:, :2], a[:, 2], a[:, 3], a[:, 4], np.zeros((len(a), 2)))


def recording(tracks) -> Recording:
    """tracks: {agent: [(frame, x, y, yaw), ...]} with 4 x 2 m boxes."""
    rows = [(a, f, x, y, yaw) for a, tr in tracks.items() for f, x, y, yaw in tr]
    a = np.array(rows, dtype=np.float64)
    n = max(tracks) + 1
    state = np.concatenate([a[:, 2:5], np.zeros((len(a), 2))], axis=1)
    return Recording.from_rows(
        "TEST",
        "000",
        [str(i) for i in range(n)],
        ["car"] * n,
        np.full(n, 4.0),
        np.full(n, 2.0),
        np.zeros(n, bool),
        a[:, 1],
        a[:, 0],
        state,
    )


# ---------------------------------------------------------------- scan
def test_ray_hits_axis_aligned_box_at_known_range():
    scan = cast_scan(boxes([(10, 0, 0, 2, 2)]), ORIGIN, LIDAR, None)
    assert scan.ranges_m[0] == pytest.approx(9.0, abs=1e-12)
    assert scan.hit_index[0] == 0
    # Silhouette half-angle atan(1/9) = 6.34 deg: rays 0..12 (0.5 deg apart) and their mirror.
    hit = np.flatnonzero(scan.hit_index == 0)
    assert hit.tolist() == list(range(13)) + list(range(708, 720))
    assert scan.ranges_m[12] == pytest.approx(9.0 / np.cos(np.radians(6.0)), rel=1e-12)
    assert np.all(np.isinf(scan.ranges_m[scan.hit_index < 0]))
    assert scan.angles_rad[0] == 0.0 and scan.angles_rad[180] == pytest.approx(np.pi / 2)
    ends = scan.endpoints(40.0)
    np.testing.assert_allclose(ends[0], [9.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ends[180], [0.0, 40.0], atol=1e-12)


def test_sensor_yaw_rotates_rays_and_angles_wrap():
    yaw = np.pi / 2  # ray 0 points north
    scan = cast_scan(boxes([(0, 10, 0, 2, 2)]), np.array([0, 0, yaw]), LIDAR)
    assert scan.hit_index[0] == 0 and scan.ranges_m[0] == pytest.approx(9.0)
    assert np.all((scan.angles_rad >= -np.pi) & (scan.angles_rad < np.pi))


def test_out_of_range_hits_are_inf():
    scan = cast_scan(boxes([(45, 0, 0, 2, 2)]), ORIGIN, LIDAR)  # front face at 44 m > 40 m
    assert np.all(scan.hit_index == -1) and np.all(np.isinf(scan.ranges_m))
    scan = cast_scan(boxes([(40.5, 0, 0, 2, 2)]), ORIGIN, LIDAR)  # front face at 39.5 m
    assert scan.hit_index[0] == 0 and scan.ranges_m[0] == pytest.approx(39.5)


def test_wraparound_box_straddling_minus_x_axis():
    b = boxes([(-10, 0, 0.3, 2, 2)])
    fast, slow = cast_scan(b, ORIGIN, LIDAR), cast_scan_bruteforce(b, ORIGIN, LIDAR)
    assert fast.hit_index[360] == 0  # ray at 180 deg
    hit = np.flatnonzero(fast.hit_index == 0)
    assert hit.min() < 360 < hit.max() and len(hit) > 20
    np.testing.assert_array_equal(fast.hit_index, slow.hit_index)
    np.testing.assert_allclose(fast.ranges_m, slow.ranges_m, rtol=1e-12)
    # Wrap in ray-index space: the sensor faces the box, so rays 0.. and ..719 hit it.
    fast = cast_scan(boxes([(-10, 0, 0, 2, 2)]), np.array([0, 0, np.pi]), LIDAR)
    assert np.flatnonzero(fast.hit_index == 0).tolist() == list(range(13)) + list(range(708, 720))


def test_exclude_self_and_boxes_containing_the_sensor_are_ignored():
    b = boxes([(0, 0, 0, 4, 2), (10, 0, 0, 2, 2), (0.5, 0.2, 1.0, 3, 3)])
    scan = cast_scan(b, ORIGIN, LIDAR, exclude=0)
    assert scan.ranges_m[0] == pytest.approx(9.0) and scan.hit_index[0] == 1
    assert set(scan.visible().tolist()) == {1}
    # Not excluding the own box changes nothing either: it contains the sensor.
    np.testing.assert_array_equal(cast_scan(b, ORIGIN, LIDAR).hit_index, scan.hit_index)
    # Sensor exactly on a box edge counts as inside.
    on_edge = cast_scan(boxes([(1, 0, 0, 2, 2)]), ORIGIN, LIDAR)
    assert np.all(on_edge.hit_index == -1)


def test_near_box_hides_far_box():
    b = boxes([(10, 0, 0, 2, 2), (20, 0, 0, 1, 1)])
    assert visible_agents(b, ORIGIN, LIDAR).tolist() == [0]
    _, obs = observe_boxes(b, ORIGIN, CFG, None)
    far = _cells_inside(obs, (20, 0, 0, 1, 1))
    near = _cells_inside(obs, (10, 0, 0, 2, 2))
    assert far.sum() == 4 and near.sum() == 16  # 0.5 m cells
    assert np.all(obs.classes[far] == BevClass.SHADOW)
    assert np.all(obs.classes[near] == BevClass.OCCUPIED)
    assert obs.visible.tolist() == [0]
    # Directly behind the near box, in range: shadow; in front of it: empty.
    assert obs.classes[_cell(obs, 30, 0)] == BevClass.SHADOW
    assert obs.classes[_cell(obs, 5, 0)] == BevClass.EMPTY
    assert obs.classes[_cell(obs, 30, 10)] == BevClass.EMPTY


def test_tie_goes_to_lower_agent_index():
    b = boxes([(10, 0, 0, 2, 2), (10, 0, 0, 2, 2)], index=[7, 3])
    scan = cast_scan(b, ORIGIN, LIDAR)
    assert set(scan.hit_index[scan.hit_index >= 0].tolist()) == {3}


# ---------------------------------------------------------------- raster
def _cell(obs, x, y):
    r, c = transform_points(obs.cell_from_world, np.array([x, y], float))
    return int(np.floor(r)), int(np.floor(c))


def _cells_inside(obs, box):
    x, y, yaw, length, width = box
    world = transform_points(np.linalg.inv(obs.cell_from_world), _centres(obs.classes.shape))
    d = world - np.array([x, y])
    c, s = np.cos(yaw), np.sin(yaw)
    return (np.abs(c * d[..., 0] + s * d[..., 1]) <= length / 2) & (
        np.abs(c * d[..., 1] - s * d[..., 0]) <= width / 2
    )


def _centres(shape):
    r, c = np.meshgrid(np.arange(shape[0]) + 0.5, np.arange(shape[1]) + 0.5, indexing="ij")
    return np.stack([r, c], axis=-1)


def test_out_of_range_cells():
    _, obs = observe_boxes(boxes([]), ORIGIN, CFG, None)
    rows, cols = CFG.grid.size
    world = transform_points(np.linalg.inv(obs.cell_from_world), _centres((rows, cols)))
    far = np.hypot(world[..., 0], world[..., 1]) > 40.0
    assert far.any() and (~far).any()
    np.testing.assert_array_equal(obs.classes == BevClass.OUT_OF_RANGE, far)
    assert np.all(obs.classes[~far] == BevClass.EMPTY)
    assert obs.classes[0, 0] == BevClass.OUT_OF_RANGE  # grid corner is 56 m away
    assert obs.classes[80, 159] == BevClass.EMPTY  # 39.75 m ahead


def test_ground_truth_draws_every_box_in_range_and_no_shadow():
    b = boxes([(10, 0, 0, 2, 2), (20, 0, 0, 1, 1), (-30, 30, 0, 4, 2)])  # last one 41 m away
    _, obs = observe_boxes(b, ORIGIN, CFG, None, ground_truth=True)
    assert not np.any(obs.classes == BevClass.SHADOW)
    assert np.all(obs.classes[_cells_inside(obs, (20, 0, 0, 1, 1))] == BevClass.OCCUPIED)
    assert obs.visible.tolist() == [0, 1]
    ref = raster_bruteforce(b, ORIGIN, CFG, None, ground_truth=True)
    np.testing.assert_array_equal(obs.classes, ref)


def test_conventions_ahead_is_right_and_left_is_up():
    rows, cols = CFG.grid.size
    for yaw in (0.0, 0.7, -2.5):
        pose = np.array([100.0, -50.0, yaw])
        fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        ahead = (*(pose[:2] + 10 * fwd), yaw, 2, 2)
        side = (*(pose[:2] + 10 * left), yaw, 2, 2)
        _, obs = observe_boxes(boxes([ahead, side]), pose, CFG, None)
        r, c = np.nonzero(_cells_inside(obs, ahead) & (obs.classes == BevClass.OCCUPIED))
        assert len(r) == 16 and np.all(c > cols / 2) and np.all(np.abs(r + 0.5 - rows / 2) <= 2)
        r, c = np.nonzero(_cells_inside(obs, side) & (obs.classes == BevClass.OCCUPIED))
        assert len(r) == 16 and np.all(r < rows / 2) and np.all(np.abs(c + 0.5 - cols / 2) <= 2)


def test_own_box_cells_stay_empty():
    b = boxes([(0, 0, 0, 4, 2), (10, 0, 0, 2, 2)])
    _, obs = observe_boxes(b, ORIGIN, CFG, exclude=0)
    assert np.all(obs.classes[_cells_inside(obs, (0, 0, 0, 4, 2))] == BevClass.EMPTY)


def test_grid_pose_other_than_sensor():
    b = boxes([(10, 0, 0, 2, 2)])
    grid_pose = np.array([5.0, 5.0, 1.0])
    _, obs = observe_boxes(b, ORIGIN, CFG, None, grid_pose=grid_pose)
    np.testing.assert_array_equal(obs.classes, raster_bruteforce(b, ORIGIN, CFG, None, grid_pose))
    assert np.all(obs.classes[_cells_inside(obs, (10, 0, 0, 2, 2))] == BevClass.OCCUPIED)


def test_raster_agrees_with_bruteforce_except_near_shadow_edges():
    cfg = SimConfig(grid=GridConfig(size=(96, 96), resolution_m=0.9))
    bins = cfg.lidar.shadow_bins
    total_bad = 0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        k = 30
        b = boxes(
            np.column_stack(
                [
                    rng.uniform(-35, 35, (k, 2)),
                    rng.uniform(-np.pi, np.pi, k),
                    rng.uniform(1, 6, k),
                    rng.uniform(0.5, 2.5, k),
                ]
            )
        )
        pose = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)])
        _, obs = observe_boxes(b, pose, cfg, None)
        ref = raster_bruteforce(b, pose, cfg, None)
        bad = np.argwhere(obs.classes != ref)
        total_bad += len(bad)
        assert len(bad) <= 0.005 * ref.size
        world = transform_points(np.linalg.inv(obs.cell_from_world), bad + 0.5)
        d = world - pose[:2]
        r_cell = np.hypot(d[:, 0], d[:, 1])
        ang = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
        ang_bin = (np.floor((ang % (2 * np.pi)) / (2 * np.pi) * bins) + 0.5) * 2 * np.pi / bins
        for (r, c), rc, a, ab in zip(bad, r_cell, ang, ang_bin, strict=True):
            # Only SHADOW/EMPTY swaps, and the cell's range lies between the exact depth at its
            # own angle and at its bin centre: the bin approximation, nothing else.
            assert {obs.classes[r, c], ref[r, c]} == {BevClass.SHADOW, BevClass.EMPTY}
            d_cell = _depth(b, pose, a)
            d_bin = _depth(b, pose, ab)
            assert min(d_cell, d_bin) - 1e-9 <= rc <= max(d_cell, d_bin) + 1e-9
            # ...which happens next to a silhouette edge (a depth jump) or just behind a surface.
            assert abs(d_cell - d_bin) > 0.5 or abs(rc - d_cell) < 0.1
    assert total_bad > 0  # the approximation is real; the counts are printed by -s
    print(f"raster vs brute force: {total_bad} disagreeing cells in 4 x {96 * 96}")


def _depth(b, pose, angle):
    one = LidarConfig(range_m=1e6, num_rays=1)
    scan = cast_scan_bruteforce(b, np.array([pose[0], pose[1], pose[2] + angle]), one)
    return float(scan.ranges_m[0])


def test_bev_observation_validates_shapes():
    from cobev.sensing import BevObservation

    with pytest.raises(ValueError, match="uint8"):
        BevObservation(np.zeros((4, 4)), ORIGIN, ORIGIN, np.eye(3), np.zeros(0, np.int64))


def test_cell_from_world_matches_grid_convention():
    pose = np.array([3.0, 4.0, 0.5])
    _, obs = observe_boxes(boxes([]), pose, CFG, None)
    rc = transform_points(obs.cell_from_world, pose[:2])
    np.testing.assert_allclose(rc, [80.0, 80.0], atol=1e-12)


# ---------------------------------------------------------------- recordings
def _moving():
    # Agent 0 drives east; agent 1 parked ahead; agent 2 hidden behind agent 1.
    return recording(
        {
            0: [(f, 1.0 * f, 0.0, 0.0) for f in range(1, 11)],
            1: [(f, 20.0, 0.0, 0.0) for f in range(1, 11)],
            2: [(f, 30.0, 0.0, 0.0) for f in range(1, 11)],
            3: [(f, 10.0, 10.0 + f, np.pi / 2) for f in range(3, 11)],
        }
    )


def test_visibility_batched_and_seen_during():
    rec = _moving()
    vis = visibility(rec, np.array([0, 1, 3]), 5, LIDAR)
    assert vis.shape == (3, 4)
    for i, a in enumerate([0, 1, 3]):
        b = rec.boxes_at(5)
        pose = b.poses()[b.agent_index == a][0]
        assert np.flatnonzero(vis[i]).tolist() == visible_agents(b, pose, LIDAR, a).tolist()
    assert vis[0].tolist() == [False, True, False, True]
    seen = seen_during(rec, 0, np.arange(3, 11), LIDAR)
    assert seen.tolist() == [False, True, False, True]
    with pytest.raises(ValueError, match="not present at frame 1"):
        seen_during(rec, 3, np.arange(1, 5), LIDAR)
    with pytest.raises(ValueError, match="not present"):
        visibility(rec, np.array([3]), 1, LIDAR)


def test_observe_and_errors():
    rec = _moving()
    scan, obs = observe(rec, 0, 5, CFG)
    assert obs.visible.tolist() == [1, 3] and scan.sensor_pose.tolist() == [5.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="agent 3 .* not present at frame 1"):
        observe(rec, 3, 1, CFG)
    with pytest.raises(ValueError, match="outside recording"):
        observe(rec, 0, 99, CFG)


def test_observation_sequence_is_rasterised_in_last_frame_grid():
    rec = _moving()
    frames = np.arange(3, 8)
    seq = observation_sequence(rec, 0, frames, CFG)
    assert seq.shape == (5, 160, 160) and seq.dtype == np.uint8
    last = rec.state_at(0, 7)[:3]
    _, obs = observe(rec, 0, 7, CFG)
    np.testing.assert_array_equal(seq[-1], obs.classes)
    for j, f in enumerate(frames):
        _, o = observe_boxes(rec.boxes_at(f), rec.state_at(0, f)[:3], CFG, 0, grid_pose=last)
        np.testing.assert_array_equal(seq[j], o.classes)
    # The parked agent 1 stays in the same cells across the aligned sequence.
    parked = _cells_inside(obs, (20.0, 0.0, 0.0, 4.0, 2.0))
    assert parked.sum() == 32 and np.all(seq[:, parked] == BevClass.OCCUPIED)
    with pytest.raises(ValueError, match="not present"):
        observation_sequence(rec, 3, np.arange(1, 5), CFG)


def test_future_observations_hold_sensor_and_move_scene():
    rec = _moving()
    fut = future_observations(rec, 0, 3, np.arange(4, 9), CFG)
    assert fut.shape == (5, 160, 160)
    pose0 = rec.state_at(0, 3)[:3]
    for j, f in enumerate(range(4, 9)):
        _, o = observe_boxes(rec.boxes_at(f), pose0, CFG, 0)
        np.testing.assert_array_equal(fut[j], o.classes)
    # Agent 0's own future box (ahead of the held sensor) is never drawn.
    _, obs = observe(rec, 0, 3, CFG)
    own = _cells_inside(obs, (8.0, 0.0, 0.0, 4.0, 2.0))
    assert np.all(fut[-1][own] == BevClass.EMPTY)
    gt = future_observations(rec, 0, 3, np.arange(4, 6), CFG, ground_truth=True)
    assert not np.any(gt == BevClass.SHADOW)
    with pytest.raises(ValueError, match="not present"):
        future_observations(rec, 3, 1, np.arange(2, 4), CFG)
    with pytest.raises(ValueError, match="outside recording"):
        future_observations(rec, 0, 8, np.arange(9, 12), CFG)
