"""Synthetic scenes: written in the INTERACTION format, read back through DataRoot, and sane
traffic (no overlapping vehicles, pedestrians cross, busy, deterministic)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from cobev.data import DataRoot
from cobev.data.synthetic import SCENES, box_overlaps, generate_scene, write_synthetic_root
from cobev.geometry import box_corners

VEH_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
PED_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return write_synthetic_root(tmp_path_factory.mktemp("syn") / "root", seed=0)


@pytest.fixture(scope="module")
def generated():
    return {name: generate_scene(name, seed=0) for name in SCENES}


@pytest.fixture(scope="module")
def loaded(root):
    dr = DataRoot(root)
    return {name: (dr.load(name, "000"), dr.map(name)) for name in SCENES}


def test_root_layout_and_headers(root):
    assert sorted(DataRoot(root).scenes()) == sorted(SCENES)
    for name in SCENES:
        assert (root / "maps" / f"{name}.osm_xy").is_file()
        folder = root / "recorded_trackfiles" / name
        for fname, header in (("vehicle_tracks_000.csv", VEH_HEADER),
                              ("pedestrian_tracks_000.csv", PED_HEADER)):
            with open(folder / fname, newline="") as f:
                rows = list(csv.reader(f))
            assert ",".join(rows[0]) == header
            ids = [r[0] for r in rows[1:]]
            frames = np.array([int(r[1]) for r in rows[1:]])
            assert np.array_equal(np.array([int(r[2]) for r in rows[1:]]), 100 * frames)
            # Each track's rows are contiguous and its frames have no gaps.
            starts = [0] + [k for k in range(1, len(ids)) if ids[k] != ids[k - 1]]
            assert len(starts) == len(set(ids))
            for a, b in zip(starts, starts[1:] + [len(ids)], strict=True):
                assert np.all(np.diff(frames[a:b]) == 1)
            assert frames.min() >= 1
            if header == VEH_HEADER:
                assert frames.min() == 1  # parked vehicles are there from the start
            if header == PED_HEADER:
                assert {r[3] for r in rows[1:]} == {"pedestrian/bicycle"}
                assert sorted(set(ids), key=lambda t: int(t[1:])) == [
                    f"P{k}" for k in range(1, len(set(ids)) + 1)]


@pytest.mark.parametrize("name", SCENES)
def test_round_trip_same_rows(name, generated, loaded):
    rec, roadmap = generated[name]
    back, back_map = loaded[name]
    assert (rec.scene, rec.name) == (name, "000") and back.scene == name
    assert sorted(back.track_ids.tolist()) == sorted(rec.track_ids.tolist())
    perm = np.array([back.index_of(t) for t in rec.track_ids])
    assert np.array_equal(back.agent_types[perm], rec.agent_types)
    assert np.array_equal(back.length[perm], rec.length)
    assert np.array_equal(back.width[perm], rec.width)
    assert np.array_equal(back.is_pedestrian[perm], rec.is_pedestrian)
    assert np.array_equal(back.frame_ids, rec.frame_ids)
    for a in range(rec.num_agents):
        f1, s1 = rec.track(a)
        f2, s2 = back.track(int(perm[a]))
        assert np.array_equal(f1, f2)
        assert np.array_equal(s1, s2), rec.track_ids[a]
    assert len(back_map.boundaries) == len(roadmap.boundaries)
    assert len(back_map.lanelets) == len(roadmap.lanelets)
    assert back_map.drivable_area.symmetric_difference(roadmap.drivable_area).area < 1.0


def _vehicle_boxes(rec, frame):
    b = rec.boxes_at(frame)
    return b.select(~rec.is_pedestrian[b.agent_index])


@pytest.mark.parametrize("name", SCENES)
def test_no_vehicle_boxes_overlap(name, loaded):
    rec, _ = loaded[name]
    f0, f1 = rec.frame_range
    for frame in range(f0, f1 + 1):
        b = _vehicle_boxes(rec, frame)
        pairs = box_overlaps(b.xy, b.yaw, b.length, b.width)
        assert len(pairs) == 0, (frame, rec.track_ids[b.agent_index[pairs]])
    # Oracle: shapely polygons on every 50th frame.
    for frame in range(f0, f1 + 1, 50):
        b = _vehicle_boxes(rec, frame)
        polys = [Polygon(c) for c in box_corners(b.xy, b.yaw, b.length, b.width)]
        tree = shapely.STRtree(polys)
        for i, p in enumerate(polys):
            for j in tree.query(p, predicate="intersects"):
                assert j == i or polys[i].intersection(polys[j]).area < 1e-6


@given(st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(-4, 4),
                          st.floats(0.5, 12), st.floats(0.5, 3)), min_size=2, max_size=6))
@settings(max_examples=60, deadline=None)
def test_box_overlaps_matches_shapely(boxes):
    arr = np.array(boxes)
    pairs = {tuple(p) for p in box_overlaps(arr[:, :2], arr[:, 2], arr[:, 3], arr[:, 4]).tolist()}
    polys = [Polygon(c) for c in box_corners(arr[:, :2], arr[:, 2], arr[:, 3], arr[:, 4])]
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            area = polys[i].intersection(polys[j]).area
            if area > 1e-6:
                assert (i, j) in pairs
            elif not polys[i].intersects(polys[j]):
                assert (i, j) not in pairs


def test_busy_moment(loaded):
    # The presets are tuned towards real traffic (realism.py; the first presets, 2-3x denser,
    # had 40+ agents in the intersection's busiest frame, now about 17); rate_scale brings the
    # congested stress scenes back.
    rec, _ = loaded["SYN_Intersection"]
    assert np.bincount(rec.frame_ids).max() >= 12
    busy, _ = generate_scene("SYN_Intersection", seed=0, duration_s=60.0, rate_scale=2.5)
    assert np.bincount(busy.frame_ids).max() >= 40
    with pytest.raises(ValueError, match="rate_scale"):
        generate_scene("SYN_Merge", duration_s=5.0, rate_scale=0.0)


@pytest.mark.parametrize("name, least", [("SYN_Intersection", 0.45), ("SYN_Roundabout", 0.6),
                                         ("SYN_Merge", 0.75)])
def test_traffic_moves_like_real_traffic(name, least, loaded):
    # Real locations: 74-95% of vehicle rows move; the first presets had 26% / 48% / 84%.
    from cobev.data.synthetic.realism import recording_stats

    rec, _ = loaded[name]
    assert recording_stats(rec).moving_share >= least


def test_realism_frame_stats_worked_by_hand():
    from cobev.data.synthetic.realism import TrafficStats, distance, frame_stats

    # Three 4 m cars in a row heading east 10 m apart (centres), one car 50 m north heading
    # west, one oncoming car in the next lane (3.5 m to the side, heading west).
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [0.0, 50.0], [15.0, 3.5]])
    yaw = np.array([0.0, 0.0, 0.0, np.pi, np.pi])
    vel = np.array([[5.0, 0.0], [3.0, 4.0], [0.0, 0.0], [-0.2, 0.0], [-8.0, 0.0]])
    length = np.full(5, 4.0)
    speed, gap, density = frame_stats(xy, yaw, vel, length)
    np.testing.assert_allclose(speed, [5.0, 5.0, 0.0, 0.2, 8.0])
    # Bumper to bumper: 10 - 4 = 6 m behind the next car; the lead car and the two heading west
    # have nobody ahead in their lane (the oncoming car is 3.5 m to the side).
    np.testing.assert_allclose(gap, [6.0, 6.0, np.inf, np.inf, np.inf])
    # Within 40 m: the east-bound three and the oncoming car see each other; 50 m north alone.
    np.testing.assert_array_equal(density, [3, 3, 3, 0, 3])
    a = TrafficStats(speed, gap[np.isfinite(gap)], density.astype(float))
    assert a.moving_share == pytest.approx(3 / 5) and a.leader_share == pytest.approx(2 / 5)
    b = TrafficStats(speed + 1.0, gap[np.isfinite(gap)] + 2.0, density + 1.0)
    d = distance(a, b)
    assert d["w1_speed_mps"] == pytest.approx(1.0) and d["w1_gap_m"] == pytest.approx(2.0)
    # +1 m/s lifts the 0 and 0.2 m/s rows over the 0.5 m/s bar: 3/5 - 5/5.
    assert d["w1_density"] == pytest.approx(1.0) and d["moving_share_diff"] == pytest.approx(-2 / 5)


@pytest.mark.parametrize("name", SCENES)
def test_pedestrians_cross_the_road(name, loaded):
    rec, roadmap = loaded[name]
    road = roadmap.drivable_area
    crossed = 0
    for a in np.nonzero(rec.is_pedestrian)[0]:
        _, s = rec.track(int(a))
        inside = shapely.contains_xy(road, s[:, 0], s[:, 1])
        if inside.any() and not inside[0] and not inside[-1]:
            p0, p1 = s[0, :2], s[-1, :2]
            crossed += np.linalg.norm(p1 - p0) > 6.0
    assert crossed >= 1


@pytest.mark.parametrize("name", SCENES)
def test_vehicles_drive_on_the_road(name, loaded):
    rec, roadmap = loaded[name]
    road = roadmap.drivable_area.buffer(0.5)
    veh = ~rec.is_pedestrian[rec.agent_index]
    xy = rec.state[veh, :2]
    assert shapely.contains_xy(road, xy[:, 0], xy[:, 1]).mean() > 0.999
    moving = veh & (np.hypot(rec.state[:, 3], rec.state[:, 4]) > 1.0)
    s = rec.state[moving]
    err = np.angle(np.exp(1j * (np.arctan2(s[:, 4], s[:, 3]) - s[:, 2])))
    assert np.abs(err).max() < 0.01
    speed = np.hypot(s[:, 3], s[:, 4])
    assert speed.max() < (15.0 if name == "SYN_Merge" else 11.0)
    if name == "SYN_Merge":
        assert np.median(speed) > 8.0


@pytest.mark.parametrize("name", SCENES)
def test_agent_mix(name, loaded):
    rec, _ = loaded[name]
    f0, f1 = rec.frame_range
    types = set(rec.agent_types.tolist())
    assert {"car", "truck", "pedestrian/bicycle"} <= types
    parked = moving = queued = 0
    for a in range(rec.num_agents):
        if rec.is_pedestrian[a]:
            continue
        frames, s = rec.track(a)
        speed = np.hypot(s[:, 3], s[:, 4])
        if speed.max() == 0.0:
            parked += 1
            assert frames[0] == f0 and frames[-1] == f1
            continue
        moving += 1
        kind, length, width = rec.agent_types[a], rec.length[a], rec.width[a]
        if kind == "truck":
            assert 10.0 <= length <= 12.0 and width == 2.5
        else:
            assert 4.0 <= length <= 5.0 and 1.8 <= width <= 2.0
        queued += bool((speed[1:-1] < 0.1).any() and speed[-1] > 1.0)
    assert parked >= 2 and moving >= 20 and queued >= 1
    first, last = rec.first_frame, rec.last_frame
    assert ((first > f0) & ~rec.is_pedestrian).any() and ((last < f1) & ~rec.is_pedestrian).any()


@pytest.mark.parametrize("name", SCENES)
def test_map_is_lanelet2_like(name, generated):
    _, roadmap = generated[name]
    tags = {(b.type, b.subtype) for b in roadmap.boundaries}
    assert {("curbstone", "low"), ("pedestrian_marking", "")} <= tags
    assert any(t == "line_thin" for t, _ in tags)
    if name != "SYN_Roundabout":  # single-lane ring and arms: no lane dividers there
        assert ("line_thin", "dashed") in tags
    if name != "SYN_Merge":
        assert {("virtual", ""), ("stop_line", "")} <= tags
    assert {ll.subtype for ll in roadmap.lanelets} >= {"road", "crosswalk"}
    x0, y0, x1, y1 = roadmap.bounds
    assert 700 < x0 < 1000 < x1 < 1300 and 700 < y0 < 1000 < y1 < 1300
    for ll in roadmap.lanelets:
        # Left boundary lies to the left of the right one in driving direction.
        c = ll.centerline
        d = c[-1] - c[0]
        off = ll.left[len(ll.left) // 2] - ll.right[len(ll.right) // 2]
        assert d[0] * off[1] - d[1] * off[0] > 0, ll.lanelet_id


def test_deterministic_bytes(tmp_path):
    def files(seed, sub):
        out = write_synthetic_root(tmp_path / sub, seed=seed, duration_s=20.0, scenes=("SYN_Merge",))
        return {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    a, b, c = files(0, "a"), files(0, "b"), files(1, "c")
    assert a == b
    key = Path("recorded_trackfiles/SYN_Merge/vehicle_tracks_000.csv")
    assert a[key] != c[key]


def test_generate_scene_api():
    rec, roadmap = generate_scene("SYN_Roundabout", seed=3, duration_s=5.0)
    assert rec.frame_range == (1, 50) and roadmap.name == "SYN_Roundabout"
    with pytest.raises(KeyError, match="SYN_Nowhere"):
        generate_scene("SYN_Nowhere")
    with pytest.raises(ValueError):
        generate_scene("SYN_Merge", duration_s=0.0)
    assert Point(*rec.state[0, :2]).distance(Point(1000, 1000)) < 200
