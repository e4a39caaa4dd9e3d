"""CommonRoad export (issue 22): a hand-built window whose every exported value is worked out
by hand, read back with commonroad-io; the drivability checker against cobev's collision label
on every candidate (a hand window, a twin, and >= 50 windows of the built-in root); the CLI's
errors and its --out rule."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

pytest.importorskip("commonroad")
pytest.importorskip("commonroad_dc")

from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap  # noqa: E402
from cobev.scenarios.windows import WindowConfig, make_scenario  # noqa: E402


def _road() -> RoadMap:
    """Two road lanelets along +x, y in [-1.75, 1.75]: 1 from x = -60 to 100 (its ways stored
    running west, so the exporter must turn it round to put the left boundary on the left) and
    2 from 100 to 150 (stored running east): 2 follows 1."""
    l1, r1 = np.array([[100.0, 1.75], [-60.0, 1.75]]), np.array([[100.0, -1.75], [-60.0, -1.75]])
    l2, r2 = np.array([[100.0, 1.75], [150.0, 1.75]]), np.array([[100.0, -1.75], [150.0, -1.75]])
    ways = tuple(LaneBoundary(str(i), "line_thin", "solid", p)
                 for i, p in enumerate((l1, r1, l2, r2)))
    return RoadMap("LANE", ways, (Lanelet("10", "road", l1, r1), Lanelet("20", "road", l2, r2)))


def _tracks():
    """Frames 1..60, t = (frame - 30) / 10. Ego "1" (4.5 x 2 m) east along y = 0 at 10 m/s,
    at the origin at frame 30; car "2" parked at (14, 0); pedestrian "P1" (1 x 1 m) standing at
    (5, 6) at frames 10..40 only; truck "3" (10 x 2.5 m) parked at (40, 7); car "4" at (-20, 5)
    present at frames 1..20 and 25..60 (a gap: two obstacles)."""
    f = np.arange(1, 61)
    t = (f - 30) * 0.1
    ego = np.stack([10.0 * t, 0 * t, 0 * t, 10 + 0 * t, 0 * t], axis=1)
    fp = np.arange(10, 41)
    f4 = np.concatenate([np.arange(1, 21), np.arange(25, 61)])
    return [
        {"id": "1", "type": "car", "length": 4.5, "width": 2.0, "frames": f, "state": ego},
        {"id": "2", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
         "state": np.tile([14.0, 0.0, 0.0, 0.0, 0.0], (60, 1))},
        {"id": "P1", "type": "pedestrian/bicycle", "length": 1.0, "width": 1.0, "frames": fp,
         "state": np.tile([5.0, 6.0, 0.0, 0.0, 0.0], (len(fp), 1))},
        {"id": "3", "type": "truck", "length": 10.0, "width": 2.5, "frames": f,
         "state": np.tile([40.0, 7.0, 0.0, 0.0, 0.0], (60, 1))},
        {"id": "4", "type": "car", "length": 4.5, "width": 2.0, "frames": f4,
         "state": np.tile([-20.0, 5.0, 0.0, 0.0, 0.0], (len(f4), 1))},
    ]


@pytest.fixture
def hand_window(make_recording):
    rec = make_recording(_tracks(), scene="LANE")
    return rec, _road(), make_scenario(rec, 30, 0, WindowConfig(), 0)


def test_hand_window_reads_back_with_every_value(tmp_path, hand_window):
    from commonroad.common.util import Interval
    from commonroad.scenario.obstacle import ObstacleType

    from cobev.export.commonroad import export_window, read_back, read_solution

    rec, roadmap, sc = hand_window
    paths = export_window(rec, roadmap, sc, tmp_path / "out")
    names = sorted(p.name for p in paths if p.parent == tmp_path / "out")
    assert names == ["LANE+000+30+1.cobev.json", "LANE+000+30+1.xml"]
    assert len(list((tmp_path / "out" / "LANE+000+30+1.candidates").glob("*.xml"))) == 64
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing outside --out
    side = json.loads((tmp_path / "out" / "LANE+000+30+1.cobev.json").read_text())
    scenario, problems = read_back(tmp_path / "out" / "LANE+000+30+1.xml")
    assert scenario.dt == 0.1
    # Lanelets: 1 turned round (x increasing, left boundary at y = +1.75), 2 follows 1.
    by_osm = {v: int(k) for k, v in side["lanelets"].items()}
    one = scenario.lanelet_network.find_lanelet_by_id(by_osm["10"])
    two = scenario.lanelet_network.find_lanelet_by_id(by_osm["20"])
    np.testing.assert_allclose(one.left_vertices, [[-60, 1.75], [100, 1.75]])
    np.testing.assert_allclose(one.right_vertices, [[-60, -1.75], [100, -1.75]])
    assert one.successor == [two.lanelet_id] and two.predecessor == [one.lanelet_id]
    # Obstacles: every agent but the ego, one per run of consecutive frames (window: 1..40).
    tracks = {int(k): v for k, v in side["obstacles"].items()}
    assert sorted(v["track_id"] for v in tracks.values()) == ["2", "3", "4", "4", "P1"]
    assert len(scenario.dynamic_obstacles) == 5
    obs = {v["track_id"]: scenario.obstacle_by_id(k) for k, v in tracks.items()
           if v["track_id"] != "4"}
    assert obs["2"].obstacle_type == ObstacleType.CAR
    assert obs["3"].obstacle_type == ObstacleType.TRUCK
    assert obs["P1"].obstacle_type == ObstacleType.PEDESTRIAN
    assert (obs["P1"].obstacle_shape.length, obs["P1"].obstacle_shape.width) == (1.0, 1.0)
    assert obs["P1"].initial_state.time_step == 9  # frame 10 = step 10 - 1
    assert obs["P1"].prediction.trajectory.final_state.time_step == 39  # frame 40
    np.testing.assert_allclose(obs["2"].state_at_time(29).position, [14.0, 0.0])
    runs = sorted((v["first_step"], v["last_step"]) for v in tracks.values()
                  if v["track_id"] == "4")
    assert runs == [(0, 19), (24, 39)]  # frames 1..20 and 25..40
    # The planning problem: the ego at t = 0 (step 29); the goal: its recorded box at t = 1 s
    # (x = 10) grown by 2 m along and 1 m across, at steps 30..39.
    (pp,) = problems.planning_problem_dict.values()
    assert pp.initial_state.time_step == 29
    np.testing.assert_allclose(pp.initial_state.position, [0.0, 0.0])
    assert pp.initial_state.velocity == 10.0 and pp.initial_state.orientation == 0.0
    (goal,) = pp.goal.state_list
    assert goal.time_step == Interval(30, 39)
    rect = goal.position
    np.testing.assert_allclose(rect.center, [10.0, 0.0], atol=1e-9)
    assert (rect.length, rect.width) == (8.5, 4.0)
    assert pp.goal.lanelets_of_goal_position is None
    # Candidate 44 = (0 m/s^2, 0 rad/s^2): straight at 10 m/s, x = 10 at step 39. Candidate 4 =
    # (-6, 0): x = 10 t - 3 t^2 = 7 at t = 1, speed 4.
    straight = read_solution(tmp_path / "out" / side["candidates"]["files"][44])
    traj = straight.planning_problem_solutions[0].trajectory
    assert traj.initial_time_step == 29 and len(traj.state_list) == 11
    end = traj.state_list[-1]
    assert end.time_step == 39
    np.testing.assert_allclose(end.position, [10.0, 0.0], atol=1e-9)
    assert abs(end.velocity - 10.0) < 1e-9 and end.steering_angle == 0.0
    brake = read_solution(tmp_path / "out" / side["candidates"]["files"][4])
    end = brake.planning_problem_solutions[0].trajectory.state_list[-1]
    np.testing.assert_allclose(end.position, [7.0, 0.0], atol=1e-6)
    assert abs(end.velocity - 4.0) < 1e-9
    # cobev's label: the straight candidate's front (x + 2.25) reaches the parked car's rear
    # (11.75) at t = 0.95, so it overlaps car 2 first at step 10; braking at -6 stays clear.
    c = side["candidates"]
    assert c["collides"][44] and c["colliders"][44] == ["2"] and c["first_step"][44] == 10
    assert not c["collides"][4] and c["first_step"][4] == -1


def test_checker_agrees_on_the_hand_window(tmp_path, hand_window):
    from cobev.export.agreement import check_exported
    from cobev.export.commonroad import export_window

    rec, roadmap, sc = hand_window
    export_window(rec, roadmap, sc, tmp_path)
    a = check_exported(tmp_path / "LANE+000+30+1.xml")
    assert a.n_candidates == 64 and a.agree
    assert a.checker[44] and not a.checker[4]
    assert 0 < a.checker.sum() < 64
    np.testing.assert_array_equal(a.checker, a.cobev)


def test_a_wrong_label_is_found_and_explained(tmp_path, hand_window):
    """The check is not a tautology: flip cobev's label of two candidates in the sidecar and
    both come back as disagreements, with the checker's collider and contact step."""
    from cobev.export.agreement import check_exported
    from cobev.export.commonroad import export_window

    rec, roadmap, sc = hand_window
    export_window(rec, roadmap, sc, tmp_path)
    side_path = tmp_path / "LANE+000+30+1.cobev.json"
    side = json.loads(side_path.read_text())
    side["candidates"]["collides"][44] = False
    side["candidates"]["colliders"][44] = []
    side["candidates"]["collides"][4] = True
    side_path.write_text(json.dumps(side))
    a = check_exported(tmp_path / "LANE+000+30+1.xml")
    got = {d["candidate"]: d for d in a.disagreements}
    assert sorted(got) == [4, 44]
    assert got[44]["checker"] == ["2"] and got[44]["steps"] == [10] and got[44]["gap_m"] == 0.0
    assert got[4]["checker"] == []


def test_export_refuses_to_overwrite_and_zips(tmp_path, hand_window):
    import zipfile

    from cobev.export.commonroad import export_window, export_window_zip

    rec, roadmap, sc = hand_window
    export_window(rec, roadmap, sc, tmp_path)
    with pytest.raises(FileExistsError, match="overwrite"):
        export_window(rec, roadmap, sc, tmp_path)
    export_window(rec, roadmap, sc, tmp_path, overwrite=True)
    assert not list(tmp_path.glob(".cobev-stage-*"))
    name, data = export_window_zip(rec, roadmap, sc)
    assert name == "LANE+000+30+1.commonroad.zip"
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        members = zf.namelist()
    assert "LANE+000+30+1.xml" in members and len(members) == 66


def test_cli_twin_is_the_one_evaluate_scores(tmp_path):
    from cobev.cli.main import main
    from cobev.data.root import DataRoot, default_data_root
    from cobev.export.commonroad import read_back
    from cobev.scenarios.twins import make_twin

    out = tmp_path / "x"
    assert main(["export", "commonroad", "--scene", "SYN_Roundabout", "--frame0", "130",
                 "--ego", "11", "--twin", "--check", "--no-progress", "--out", str(out)]) == 0
    stem = "SYN_Roundabout+000+130+11+twin-crossing"
    (row,) = csv.DictReader(io.StringIO((out / "index.csv").read_text()))
    assert row["stem"] == stem and row["kind"] == "twin-crossing"
    assert row["disagreements"] == "0" and row["checker_n_collide"] == row["n_collide"]
    assert int(row["n_collide"]) > 0
    side = json.loads((out / f"{stem}.cobev.json").read_text())
    root = DataRoot(default_data_root())
    rec = root.load("SYN_Roundabout", "000")
    sc = make_scenario(rec, 130, rec.index_of("11"), WindowConfig(), 0)
    aug = make_twin(rec, root.map("SYN_Roundabout"), sc, "crossing", 0)
    assert side["twin"]["pedestrian_id"] == aug.pedestrian_id
    scenario, _ = read_back(out / f"{stem}.xml")
    ped = next(scenario.obstacle_by_id(int(k)) for k, v in side["obstacles"].items()
               if v["track_id"] == aug.pedestrian_id)
    assert ped.obstacle_type.name == "PEDESTRIAN"
    k = int(np.flatnonzero(aug.pedestrian_frames == 130)[0])
    np.testing.assert_array_equal(ped.state_at_time(29).position, aug.pedestrian_state[k, :2])


def test_cli_errors_name_the_problem(tmp_path, capsys):
    from cobev.cli.main import main

    base = ["export", "commonroad", "--no-progress"]
    assert main(base + ["--scene", "SYN_Roundabout", "--ego", "11", "--out",
                        str(tmp_path / "a")]) == 2
    assert "--frame0" in capsys.readouterr().err
    assert main(base + ["--scene", "SYN_Roundabout", "--frame0", "130", "--ego", "nobody",
                        "--out", str(tmp_path / "b")]) == 2
    assert "'nobody'" in capsys.readouterr().err
    bad = tmp_path / "set.json"
    bad.write_text(json.dumps({"scenarios": [
        {"scene": "SYN_Roundabout", "recording": "000", "frame0": 130, "ego": "11"},
        {"scene": "SYN_Roundabout", "recording": "000", "frame0": "130", "ego": "11"}]}))
    assert main(base + ["--scenarios", str(bad), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "scenarios[1].frame0" in err
    assert main(base + ["--scenarios", str(bad), "--scene", "SYN_Roundabout", "--out",
                        str(tmp_path / "d")]) == 2
    assert "--scenarios names its windows" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set.json"]  # refused: nothing left
    out = tmp_path / "e"
    one = ["--scene", "SYN_Roundabout", "--frame0", "130", "--ego", "11", "--out", str(out)]
    assert main(base + one) == 0
    assert main(base + one) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(base + one + ["--force"]) == 0


@pytest.mark.slow
def test_checker_agrees_with_cobev_on_50_builtin_windows(tmp_path):
    """>= 50 windows of the built-in root (natural windows with and without colliding
    candidates, and crossing twins), exported through ``--scenarios`` and checked by the CLI:
    commonroad-drivability-checker agrees with cobev's label on every one of the 64
    candidates."""
    from cobev.cli.main import main
    from cobev.data.root import DataRoot, default_data_root
    from cobev.scenarios.augment import AugmentationError
    from cobev.scenarios.identify import scenario_collisions
    from cobev.scenarios.twins import make_twin
    from cobev.scenarios.windows import make_scenarios

    root = DataRoot(default_data_root())
    entries = []
    for scene in root.scenes():
        rec = root.load(scene, "000")
        scs = make_scenarios(rec)
        hit = [s for s in scs if scenario_collisions(rec, s).candidate_collides.any()]
        free = [s for s in scs if s not in set(hit)]
        moving = [s for s in free if s.comm and np.hypot(*rec.state_at(s.ego, s.frame0)[3:5]) > 2]
        twins = []
        for s in moving[:: max(len(moving) // 40, 1)]:
            if len(twins) == 3:
                break
            try:
                make_twin(rec, root.map(scene), s, "crossing", 0)
            except AugmentationError:
                continue
            twins.append(s)
        picks = ([(s, None) for s in hit[:: max(len(hit) // 10, 1)][:10]]
                 + [(s, None) for s in free[:: max(len(free) // 5, 1)][:5]]
                 + [(s, "twin-crossing") for s in twins])
        entries += [{"scene": s.scene, "recording": s.recording, "frame0": int(s.frame0),
                     "ego": s.ego_id, **({"kind": k} if k else {})} for s, k in picks]
    spec = tmp_path / "scenario_set.json"
    spec.write_text(json.dumps({"seed": 0, "scenarios": entries}))
    out = tmp_path / "out"
    rc = main(["export", "commonroad", "--scenarios", str(spec), "--check", "--no-progress",
               "--out", str(out)])
    assert rc == 0
    rows = list(csv.DictReader(io.StringIO((out / "index.csv").read_text())))
    assert len(rows) == len(entries) >= 50
    assert sum(r["kind"] == "twin-crossing" for r in rows) >= 6
    checked = sum(int(r["n_candidates"]) for r in rows)
    colliding = sum(int(r["n_collide"]) for r in rows)
    assert checked == 64 * len(rows)
    assert all(r["disagreements"] == "0" for r in rows)
    assert all(r["checker_n_collide"] == r["n_collide"] for r in rows)
    assert 0.1 * checked < colliding < 0.9 * checked  # both verdicts are well represented
    report = json.loads((out / "agreement.json").read_text())
    assert report == {"windows": len(rows), "candidates": checked, "disagreements": []}
