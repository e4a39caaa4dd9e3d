"""INTERACTION track readers: real files, hand-worked pedestrian yaw, malformed input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from cobev.data import DataError, DataWarning, read_tracks, read_v10_recording, read_v12_cases
from cobev.data.interaction import velocity_yaw

VEH_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
PED_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"
CASE_HEADER = "case_id," + VEH_HEADER
GOOD_VEH = [
    "1,1,100,car,10.0,20.0,1.0,0.0,0.0,4.5,1.8",
    "1,2,200,car,10.1,20.0,1.0,0.0,0.0,4.5,1.8",
    "2,2,200,truck,30.0,20.0,0.0,2.0,1.571,10.0,2.5",
]


def write(tmp_path, name, lines, newline="\n"):
    p = tmp_path / name
    p.write_bytes(newline.join(lines).encode() + newline.encode())
    return p


# ---------------------------------------------------------------- real files
def test_real_v10_recording(interaction_root):
    f = interaction_root / "DR-v1_0/recorded_trackfiles/DR_DEU_Roundabout_OF/vehicle_tracks_000.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (rec,) = read_tracks(f)
    assert (rec.scene, rec.name) == ("DR_DEU_Roundabout_OF", "000")
    assert (~rec.is_pedestrian).sum() == 99 and rec.is_pedestrian.sum() == 8
    assert len(rec.frame_ids) == 11939 + 740
    assert rec.frame_range[1] * 0.1 == pytest.approx(327.2)
    a = rec.index_of("1")
    frames, st = rec.track(a)
    assert frames[0] == 1
    np.testing.assert_allclose(st[0, :3], [988.04, 1008.32, -1.97])
    assert (rec.length[a], rec.width[a], rec.agent_types[a]) == (6.06, 2.35, "car")
    p = rec.index_of("P2")
    assert rec.is_pedestrian[p] and rec.length[p] == rec.width[p] == 1.0
    _, pst = rec.track(p)
    assert pst[0, 2] == pytest.approx(math.atan2(-2.247, -3.473))
    assert list(rec.track_ids[-8:]) == [f"P{i}" for i in range(1, 9)]


def test_real_pedestrian_size_option(interaction_root):
    d = interaction_root / "DR-v1_0/recorded_trackfiles/DR_DEU_Roundabout_OF"
    rec = read_v10_recording(None, d / "pedestrian_tracks_000.csv", pedestrian_size_m=1.5)
    assert rec.num_agents == 8 and rec.is_pedestrian.all() and np.all(rec.length == 1.5)


def test_every_real_v12_train_file_loads(interaction_root):
    files = sorted((interaction_root / "v1_2/train").glob("*_train.csv"))
    assert len(files) == 8
    peds = 0
    for f in files:
        recs = read_tracks(f)
        assert [r.name for r in recs] == ["train_1"]
        assert recs[0].scene == f.name[: -len("_train.csv")]
        assert recs[0].frame_range == (1, 40)
        peds += int(recs[0].is_pedestrian.sum())
    assert peds == 6  # EP: 4, SR: 2


def test_v12_pedestrians_inline(interaction_root):
    (rec,) = read_tracks(interaction_root / "v1_2/train/DR_USA_Roundabout_EP_train.csv")
    assert list(rec.track_ids[rec.is_pedestrian]) == ["1", "2", "3", "4"]
    assert np.all(rec.length[rec.is_pedestrian] == 1.0)
    assert np.isfinite(rec.state).all()


# ---------------------------------------------------------------- pedestrian yaw
def test_velocity_yaw_held_when_slow():
    vx = np.array([0.0, 0.0, 1.0, 0.1, 0.0, 0.0, -1.0, 0.05])
    vy = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    new = np.array([True, False, False, False, False, True, False, True])
    yaw = velocity_yaw(vx, vy, new)
    # track 1: back-filled, moving, then held; track 2: first moving yaw (pi wraps to -pi);
    # track 3 never moves: 0.
    q = math.pi / 4
    np.testing.assert_allclose(yaw, [q, q, q, q, q, -math.pi, -math.pi, 0.0])


# ---------------------------------------------------------------- v1.2 specifics
def test_v12_cases_and_id_clash(tmp_path):
    lines = [CASE_HEADER,
             "1.0,1,1,100,car,0,0,1,0,0,4,2",
             "1.0,1,1,100,pedestrian/bicycle,5,5,0,1,,,",
             "2.0,1,1,100,car,0,0,1,0,0,4,2",
             "2.0,3,1,100,bicycle,5,5,0,1,,,"]
    f = write(tmp_path, "X_Scene_val.csv", lines)
    with pytest.warns(DataWarning, match="renamed"):
        recs = read_v12_cases(f)
    assert [(r.scene, r.name) for r in recs] == [("X_Scene", "val_1"), ("X_Scene", "val_2")]
    assert list(recs[0].track_ids) == ["1", "P1"]
    assert list(recs[1].track_ids) == ["1", "3"]
    assert recs[0].state[1, 2] == pytest.approx(math.pi / 2)
    assert [r.name for r in read_v12_cases(f, cases=[2])] == ["val_2"]


def test_v12_vehicle_without_size(tmp_path):
    f = write(tmp_path, "S_train.csv", [CASE_HEADER, "1.0,1,1,100,car,0,0,1,0,0,4,2",
                                        "1.0,2,1,100,car,0,0,1,0,,4,2"])
    with pytest.raises(DataError, match=r"S_train\.csv, line 3, column 'psi_rad'"):
        read_v12_cases(f)


# ---------------------------------------------------------------- malformed input
@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda L: [L[0].replace(",x,", ",xx,")] + L[1:], r"line 1, column 'x'.*missing column"),
        (lambda L: [L[0].replace(",width", "")] + [r.rsplit(",", 1)[0] for r in L[1:]],
         r"line 1, column 'width'"),
        (lambda L: L[:2] + [L[2].replace("10.1", "abc")] + L[3:], r"line 3, column 'x'.*'abc'"),
        (lambda L: L[:2] + [L[2].replace("20.0", "nan", 1)] + L[3:], r"line 3, column 'y'.*'nan'"),
        (lambda L: L[:3] + [L[3].replace(",0.0,2.0,", ",,2.0,")], r"line 4, column 'vx'.*empty"),
        (lambda L: L[:2] + [L[2].replace(",2,200,", ",1,100,")] + L[3:], r"line 3.*duplicate.*line 2"),
        (lambda L: L + [L[-1] + ",9"], r"line 5.*malformed"),
        (lambda L: L[:2] + [L[2].replace(",2,", ",2.5,")] + L[3:], r"line 3, column 'frame_id'"),
        (lambda L: L[:2] + [L[2].replace("car", "truck")] + L[3:], r"line 3, column 'agent_type'"),
        (lambda L: L[:1] + [L[1].replace("4.5", "0.0")] + L[2:], r"line 2, column 'length'"),
        (lambda L: L[:1], r"no data rows"),
        (lambda L: [], r"empty"),
    ],
)
def test_malformed_vehicle_file(tmp_path, edit, pattern):
    f = write(tmp_path, "vehicle_tracks_007.csv", edit([VEH_HEADER, *GOOD_VEH]))
    with pytest.raises(DataError, match=pattern) as info:
        read_tracks(f)
    assert "vehicle_tracks_007.csv" in str(info.value)


def test_good_small_file_and_warnings(tmp_path):
    lines = [VEH_HEADER + ",acc_long"] + [r + ",0.5" for r in GOOD_VEH]
    lines.append("3,1,100,hovercraft,0,0,0,0,0,3,2,0")
    f = write(tmp_path, "vehicle_tracks_000.csv", lines, newline="\r\n")
    with pytest.warns(DataWarning) as rec_warnings:
        (rec,) = read_tracks(f)
    text = " ".join(str(w.message) for w in rec_warnings)
    assert "CRLF" in text and "acc_long" in text and "hovercraft" in text
    assert list(rec.track_ids) == ["1", "2", "3"] and rec.name == "000"
    assert rec.agent_types[2] == "hovercraft" and not rec.is_pedestrian.any()
    assert rec.state[rec.index_of("2") == rec.agent_index][0, 2] == 1.571


def test_pedestrian_file_errors_name_file(tmp_path):
    write(tmp_path, "vehicle_tracks_001.csv", [VEH_HEADER, *GOOD_VEH])
    ped = write(tmp_path, "pedestrian_tracks_001.csv",
                [PED_HEADER, "P1,1,100,pedestrian/bicycle,1,1,1,0", "P1,2,200,pedestrian/bicycle,1,1,1"])
    with pytest.raises(DataError, match=r"pedestrian_tracks_001\.csv, line 3, column 'vy'"):
        read_tracks(ped)


def test_read_tracks_dispatches_on_header(tmp_path):
    (rec,) = read_tracks(write(tmp_path, "my_cars.csv", [VEH_HEADER, *GOOD_VEH]))
    assert (rec.name, rec.num_agents) == ("my_cars", 2)
    (rec,) = read_tracks(write(tmp_path, "walkers.csv", [PED_HEADER, "P4,1,100,pedestrian,0,0,0,1"]))
    assert rec.is_pedestrian.all() and rec.track_ids[0] == "P4"
    with pytest.raises(DataError, match=r"cases\.csv, line 2, column 'case_id'"):
        read_tracks(write(tmp_path, "cases.csv", [CASE_HEADER, "one,1,1,100,car,0,0,1,0,0,4,2"]))
