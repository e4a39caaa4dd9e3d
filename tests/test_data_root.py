"""DataRoot layouts, listing, loading, map coverage, and the lazily generated default root."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from cobev.data import (
    DataError,
    DataRoot,
    LaneBoundary,
    RoadMap,
    check_map_covers,
    default_data_root,
    read_map,
    write_map,
    write_recording,
)


def test_v10_root(interaction_root):
    root = DataRoot(interaction_root / "DR-v1_0")
    assert root.layout == "v1.0"
    # The six shared locations (../shared/interaction/README.md), sorted.
    assert root.scenes() == [
        "DR_CHN_Roundabout_LN", "DR_DEU_Roundabout_OF", "DR_USA_Intersection_EP0",
        "DR_USA_Intersection_MA", "DR_USA_Roundabout_EP", "DR_USA_Roundabout_SR",
    ]
    assert root.recordings("DR_DEU_Roundabout_OF") == ["000"]
    assert root.recordings("DR_CHN_Roundabout_LN") == ["000", "001", "002", "003", "004"]
    rec = root.load("DR_DEU_Roundabout_OF", "000")
    assert rec.num_agents == 107 and rec.name == "000"
    assert root.map_path("DR_DEU_Roundabout_OF").suffix == ".osm_xy"
    assert root.map("DR_DEU_Roundabout_OF") is root.map("DR_DEU_Roundabout_OF")


def test_v12_root(interaction_root):
    root = DataRoot(interaction_root / "v1_2")
    assert root.layout == "v1.2" and len(root.scenes()) == 8
    for scene in root.scenes():
        assert root.recordings(scene) == ["train_1"]
        rec = root.load(scene, "train_1")  # also checks the map covers the tracks
        assert (rec.scene, rec.name) == (scene, "train_1")


def test_parent_of_roots_is_explained(interaction_root):
    with pytest.raises(DataError, match=r"DR-v1_0 \(v1.0\), v1_2 \(v1.2\)"):
        DataRoot(interaction_root)


def test_not_a_root(tmp_path):
    with pytest.raises(DataError, match="not a data root"):
        DataRoot(tmp_path)
    with pytest.raises(DataError, match="no such data root"):
        DataRoot(tmp_path / "missing")


def test_unknown_names_list_the_choices(interaction_root):
    root = DataRoot(interaction_root / "v1_2")
    with pytest.raises(DataError, match=r"unknown scene 'Nowhere'.*DR_CHN_Merging_ZS2"):
        root.recordings("Nowhere")
    with pytest.raises(DataError, match=r"unknown recording 'val_3'.*train_1"):
        root.load("DR_USA_Roundabout_SR", "val_3")
    with pytest.raises(DataError, match="no map for scene"):
        DataRoot(interaction_root / "DR-v1_0").map_path("DR_DEU_Roundabout_OF_x")


def test_map_that_does_not_cover_the_tracks(interaction_root, tmp_path):
    src = DataRoot(interaction_root / "DR-v1_0")
    rec = src.load("DR_DEU_Roundabout_OF", "000")
    write_recording(rec, tmp_path)
    far = RoadMap("DR_DEU_Roundabout_OF",
                  (LaneBoundary("1", "curbstone", "low", np.array([[5000.0, 5000.0], [5100.0, 5100.0]])),),
                  ())
    write_map(far, tmp_path / "maps" / "DR_DEU_Roundabout_OF.osm_xy")
    root = DataRoot(tmp_path)
    with pytest.raises(DataError, match=r"DR_DEU_Roundabout_OF\.osm_xy.*does not match.*100%"):
        root.load("DR_DEU_Roundabout_OF", "000")
    assert root.load("DR_DEU_Roundabout_OF", "000", check_map=False).num_agents == 107
    check_map_covers(rec, read_map(interaction_root / "DR-v1_0/maps/DR_DEU_Roundabout_OF.osm"))


def test_default_root_is_generated_once_and_atomically(tmp_path, monkeypatch):
    calls = []

    def fake_write(out, seed):
        calls.append((out, seed))
        (out / "maps").mkdir(parents=True)
        (out / "recorded_trackfiles").mkdir()

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setitem(sys.modules, "cobev.data.synthetic",
                        types.SimpleNamespace(write_synthetic_root=fake_write))
    root = default_data_root()
    assert root == tmp_path / "cache" / "synthetic-v2" and DataRoot(root).layout == "v1.0"
    assert calls[0][1] == 0 and calls[0][0] != root  # written elsewhere, then renamed
    assert default_data_root() == root and len(calls) == 1
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["synthetic-v2"]


def test_default_root_failure_leaves_nothing(tmp_path, monkeypatch):
    def broken(out, seed):
        (out / "maps").mkdir(parents=True)
        raise RuntimeError("boom")

    monkeypatch.setenv("COBEV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setitem(sys.modules, "cobev.data.synthetic",
                        types.SimpleNamespace(write_synthetic_root=broken))
    with pytest.raises(RuntimeError):
        default_data_root()
    assert list((tmp_path / "cache").iterdir()) == []
