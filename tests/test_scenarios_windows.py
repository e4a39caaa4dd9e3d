"""Scenario windows: eligibility, supporters, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from cobev.scenarios import WindowConfig, make_scenario, make_scenarios
from cobev.scenarios.windows import window_starts


def _still(tid, x, y, frames, typ="car"):
    return {"id": tid, "type": typ, "length": 4.0, "width": 2.0, "frames": frames,
            "state": np.tile([x, y, 0.0, 0.0, 0.0], (len(frames), 1))}


def test_windows_eligibility_and_supporters(make_recording):
    f = np.arange(1, 101)
    rec = make_recording([
        _still("1", 0, 0, f),
        _still("2", 10, 0, f),
        _still("3", 0, 20, f),
        _still("4", 100, 0, f),              # out of communication range
        _still("5", 0, -10, np.arange(1, 50)),  # leaves at frame 49
        _still("P1", 5, 5, f, "pedestrian/bicycle"),
    ])
    cfg = WindowConfig()
    starts = window_starts(rec, cfg)
    assert starts[0] == 30 and starts[-1] <= 90 and np.all(np.diff(starts) == 10)
    scs = make_scenarios(rec, cfg, seed=0)
    egos = {s.ego_id for s in scs}
    assert "P1" not in egos
    at30 = {s.ego_id: s for s in scs if s.frame0 == 30}
    assert "5" in at30  # present 1..49 covers window 1..40
    assert all(s.ego_id != "5" for s in scs if s.frame0 >= 40)  # window reaches 50
    s1 = at30["1"]
    assert set(s1.comm_ids) == {"2", "3", "5"} and "4" not in s1.comm_ids
    assert len(s1.obs_frames) == 30 and s1.obs_frames[-1] == 30 and s1.plan_frames[0] == 31
    assert len(s1.plan_frames) == 10
    few = make_scenarios(rec, WindowConfig(max_comm=1), seed=0)
    assert all(len(s.comm) <= 1 for s in few)
    assert all(s.ego not in s.comm for s in scs)


def test_supporter_draw_is_seeded_per_window(make_recording):
    f = np.arange(1, 101)
    rec = make_recording([_still(str(i), 3.0 * i, 0, f) for i in range(1, 9)])
    cfg = WindowConfig(max_comm=2)
    a = make_scenarios(rec, cfg, seed=5)
    b = make_scenarios(rec, cfg, seed=5)
    assert [s.comm_ids for s in a] == [s.comm_ids for s in b]
    # One window alone draws what it drew in the full pass.
    one = make_scenario(rec, a[17].frame0, a[17].ego, cfg, seed=5)
    assert one.comm_ids == a[17].comm_ids
    c = make_scenarios(rec, cfg, seed=6)
    assert [s.comm_ids for s in a] != [s.comm_ids for s in c]


def test_make_scenario_rejects_bad_requests(make_recording):
    f = np.arange(1, 61)
    rec = make_recording([_still("1", 0, 0, f), _still("P1", 3, 3, f, "pedestrian/bicycle")])
    with pytest.raises(ValueError, match="outside recording"):
        make_scenario(rec, 55, 0, WindowConfig(), 0)
    with pytest.raises(ValueError, match="not a vehicle"):
        make_scenario(rec, 30, 1, WindowConfig(), 0)
    with pytest.raises(ValueError):
        WindowConfig(obs_frames=0)
