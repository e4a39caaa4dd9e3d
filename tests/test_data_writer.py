"""Writers: exact round trips of real files, atomic writes, overwrite refusal."""

from __future__ import annotations

import numpy as np
import pytest

from cobev.data import (
    LaneBoundary,
    Lanelet,
    Recording,
    RoadMap,
    read_map,
    read_tracks,
    write_map,
    write_recording,
)

FIELDS = ("track_ids", "agent_types", "length", "width", "is_pedestrian", "frame_ids",
          "agent_index", "state")


def assert_same_recording(a: Recording, b: Recording) -> None:
    assert (a.scene, a.name) == (b.scene, b.name)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def assert_same_map(a: RoadMap, b: RoadMap) -> None:
    assert len(a.boundaries) == len(b.boundaries)
    for p, q in zip(a.boundaries, b.boundaries, strict=True):
        assert (p.way_id, p.type, p.subtype) == (q.way_id, q.type, q.subtype)
        np.testing.assert_array_equal(p.points, q.points)
    assert len(a.lanelets) == len(b.lanelets)
    for p, q in zip(a.lanelets, b.lanelets, strict=True):
        assert (p.lanelet_id, p.subtype) == (q.lanelet_id, q.subtype)
        np.testing.assert_array_equal(p.left, q.left)
        np.testing.assert_array_equal(p.right, q.right)
    assert len(a.keepout) == len(b.keepout)
    for p, q in zip(a.keepout, b.keepout, strict=True):
        np.testing.assert_array_equal(p, q)


def test_real_v10_round_trip(interaction_root, tmp_path):
    src = interaction_root / "DR-v1_0/recorded_trackfiles/DR_DEU_Roundabout_OF/vehicle_tracks_000.csv"
    (rec,) = read_tracks(src)
    veh, ped = write_recording(rec, tmp_path)
    assert veh == tmp_path / "recorded_trackfiles/DR_DEU_Roundabout_OF/vehicle_tracks_000.csv"
    assert ped is not None and ped.name == "pedestrian_tracks_000.csv"
    assert veh.read_bytes() == src.read_bytes()  # the real vehicle file comes back byte for byte
    assert ped.read_text().splitlines()[0] == "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"
    (back,) = read_tracks(veh)
    assert_same_recording(rec, back)
    assert sorted(p.name for p in veh.parent.iterdir()) == [ped.name, veh.name]  # no temp files


def test_real_v12_case_round_trip(interaction_root, tmp_path):
    (rec,) = read_tracks(interaction_root / "v1_2/train/DR_USA_Roundabout_SR_train.csv")
    veh, _ = write_recording(rec, tmp_path)
    assert veh.name == "vehicle_tracks_train_1.csv"
    (back,) = read_tracks(veh)
    assert_same_recording(rec, back)


def test_real_maps_round_trip(interaction_root, tmp_path):
    for src in sorted((interaction_root / "v1_2/maps").glob("*.osm_xy")):
        m = read_map(src)
        out = write_map(m, tmp_path / src.name)
        assert_same_map(m, read_map(out))
    m = read_map(interaction_root / "v1_2/maps/DR_Merging_TR0.osm")  # from lat/lon too
    assert_same_map(m, read_map(write_map(m, tmp_path / "from_osm.osm_xy")))


def test_in_memory_map_round_trip(tmp_path):
    left = np.array([[0.0, 3.5], [10.0, 3.5]])
    right = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    m = RoadMap(
        "toy",
        (LaneBoundary("1", "line_thin", "dashed", left), LaneBoundary("2", "curbstone", "", right[::-1])),
        (Lanelet("7", "road", left, right), Lanelet("8", "crosswalk", left + 10.0, right + 10.0)),
        (np.array([[20.0, 20.0], [21.0, 20.0], [21.0, 21.0]]),),
    )
    back = read_map(write_map(m, tmp_path / "toy.osm_xy"))
    assert_same_map(m, back)  # helper ways for lanelet 8 and the keep-out are not boundaries


def test_in_memory_recording_round_trip_exact(tmp_path):
    rng = np.random.default_rng(0)
    n = 30
    rec = Recording.from_rows(
        "SYN_Test", "000", np.array(["1", "2", "P1"]), np.array(["car", "truck", "pedestrian"]),
        np.array([4.5, 12.0, 1.0]), np.array([1.8, 2.5, 1.0]), np.array([False, False, True]),
        np.tile(np.arange(1, n + 1), 3), np.repeat(np.arange(3), n),
        np.concatenate([rng.normal(size=(2 * n, 5)) + [1000, 1000, 0, 5, 0],
                        np.column_stack([np.linspace(0, 3, n), np.zeros(n), np.zeros(n),
                                         np.ones(n), np.zeros(n)])]),
    )
    veh, _ = write_recording(rec, tmp_path)  # shortest exact repr
    assert_same_recording(rec, read_tracks(veh)[0])
    veh, _ = write_recording(rec, tmp_path / "mm", decimals=3)
    back = read_tracks(veh)[0]
    np.testing.assert_allclose(back.state, rec.state, atol=5e-4)


def test_refuses_to_overwrite(interaction_root, tmp_path):
    (rec,) = read_tracks(interaction_root / "v1_2/train/DR_USA_Roundabout_SR_train.csv")
    veh, ped = write_recording(rec, tmp_path)
    before = veh.read_bytes()
    with pytest.raises(FileExistsError, match="overwrite"):
        write_recording(rec, tmp_path)
    assert veh.read_bytes() == before
    cars = Recording.from_rows(rec.scene, rec.name, rec.track_ids, rec.agent_types, rec.length,
                               rec.width, np.zeros(rec.num_agents, bool), rec.frame_ids,
                               rec.agent_index, rec.state)
    _, ped2 = write_recording(cars, tmp_path, overwrite=True)
    assert ped2 is None and not ped.exists()  # stale pedestrian file removed
    m = read_map(interaction_root / "v1_2/maps/DR_Roundabout_RW.osm_xy")
    write_map(m, tmp_path / "m.osm_xy")
    with pytest.raises(FileExistsError):
        write_map(m, tmp_path / "m.osm_xy")
    write_map(m, tmp_path / "m.osm_xy", overwrite=True)
