"""Table 1 plumbing: one hand-built scenario through every method, and aggregation by hand."""

import numpy as np

from cobev.data.recording import Recording
from cobev.evaluation.scenario import evaluate_scenario
from cobev.evaluation.table1 import aggregate, markdown
from cobev.pipeline import Decision, PipelineSettings, ScenarioResult


def _recording() -> Recording:
    frames = np.arange(1, 41)
    rows = []
    # 0: ego driving +x at 8 m/s; 1: supporter parked 12 m ahead on the left;
    # 2: a parked truck right of the ego's path; 3: a car stopped in the ego's lane, 14 m ahead.
    for f in frames:
        t = (f - 30) * 0.1
        rows += [(0, f, 8 * t, 0.0, 0.0, 8.0, 0.0), (1, f, 12.0, 6.0, -np.pi / 2, 0, 0),
                 (2, f, 6.0, -5.0, 0.0, 0, 0), (3, f, 14.0, 0.0, 0.0, 0, 0)]
    r = np.array(rows)
    return Recording.from_rows(
        "T", "000", ["1", "2", "3", "4"], ["car", "car", "truck", "car"], [4.5, 4.5, 10.0, 4.5],
        [1.8, 1.8, 2.5, 1.8], [False] * 4, r[:, 1], r[:, 0], r[:, 2:],
    )


def test_every_method_runs_on_one_scenario():
    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = _recording()
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    assert sc.comm  # the other cars are within 25 m
    res = evaluate_scenario(rec, sc, PipelineSettings(forecaster="truth"))
    for key in [("ego", 0), ("randTraj", 0), ("rand", 1), ("ego+all", 3), ("ego*", 0), ("oracle", 0),
                ("ego+concern", 1), ("ego+concern", 3), ("ego+concern+uncertainty", 2)]:
        assert key in res.methods
    assert res.colliding.any()  # the stopped car ahead is hit by the fast candidates
    by = res.methods
    assert by[("ego", 0)].bytes == 0 and len(by[("ego+all", 3)].links) == len(sc.comm)
    # The oracle and the ego (which sees the stopped car) rank a non-colliding candidate first.
    assert not res.colliding[by[("oracle", 0)].ranking[0]]
    assert not res.colliding[by[("ego", 0)].ranking[0]]
    noisy = evaluate_scenario(rec, sc, PipelineSettings(forecaster="truth", pose_noise_m=0.2,
                                                        pose_noise_deg=0.2, latency_ms=100))
    assert noisy.methods.keys() == res.methods.keys()
    # The constant-velocity forecaster: the stopped car ahead stays where it is, so the ego
    # (and the oracle) still rank a free candidate first.
    cv = evaluate_scenario(rec, sc, PipelineSettings(forecaster="cv"))
    assert not cv.colliding[cv.methods[("ego", 0)].ranking[0]]


def _result(key, collides, decisions):
    from cobev.scenarios.windows import Scenario

    sc = Scenario(*key[:2], key[2], 0, key[3], (1,), ("x",), np.arange(3), np.arange(3, 5))
    return ScenarioResult(sc, "ego", np.zeros((4, 2, 3)), collides, np.zeros(4),
                          np.arange(4), (), {}, 0, methods=decisions)


def test_aggregate_by_hand():
    collides = np.array([True, False, False, True])
    a = _result(("s", "r", 1, "e"), collides, {
        ("ego", 0): Decision(np.array([0, 1, 2, 3]), (), 0),
        ("ego+concern", 1): Decision(np.array([1, 0, 2, 3]), (0,), 20),
    })
    b = _result(("s", "r", 2, "e"), collides, {
        ("ego", 0): Decision(np.array([1, 2, 0, 3]), (), 0),
        ("ego+concern", 1): Decision(np.array([3, 0, 1, 2]), (), 4),
    })
    rows = {(r.method, r.n_com): r for r in aggregate([a, b])}
    # ego: top-1 collides in a, not in b -> 50%; ego+concern: not in a, yes in b -> 50%.
    assert rows[("ego", 0)].top1 == 50.0 and rows[("ego+concern", 1)].top1_rel == 100.0
    # top-10 (all 4 candidates here): 2 of 4 collide in each -> 50%.
    assert rows[("ego", 0)].top10 == 50.0
    assert rows[("ego+concern", 1)].links == 0.5 and rows[("ego+concern", 1)].bytes == 12.0
    assert "[5.8]" in markdown(list(rows.values()))


def test_truth_forecaster_knows_only_what_each_agent_saw(hidden_pedestrian):
    import pytest

    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = hidden_pedestrian()
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    res = evaluate_scenario(rec, sc, PipelineSettings(forecaster="truth"))
    assert 0 < res.colliding.sum() < 64  # the pedestrian steps into some candidates' way
    by = res.methods
    # The perfect forecaster of what the ego observed knows nothing of the pedestrian hidden
    # behind the truck: half of the blind ego's ten best plans (32 of its 64 candidates collide)
    # run into it. Ground-truth vision (ego*) and the oracle saw it and keep all ten clear; so
    # does the ego once it fuses every supporter's scores.
    assert res.colliding[by[("ego", 0)].ranking[:10]].mean() == 0.5
    for key in (("ego*", 0), ("oracle", 0), ("ego+all", 3)):
        assert not res.colliding[by[key].ranking[:10]].any(), key
    with pytest.raises(ValueError, match="forecaster"):
        PipelineSettings(forecaster="crystal-ball")
