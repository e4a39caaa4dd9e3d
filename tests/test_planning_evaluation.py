"""Table 1 plumbing: one hand-built scenario through every method, and aggregation by hand."""

import numpy as np
import torch

from cobev.data.recording import Recording
from cobev.evaluation.scenario import EvalConfig, MethodOutcome, ScenarioResult, evaluate_scenario
from cobev.evaluation.table1 import aggregate, markdown
from cobev.forecast import ForecastConfig, ForecastNet, ground_truth_forecast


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
    torch.manual_seed(0)
    fcfg = ForecastConfig()
    model = ForecastNet(fcfg).eval()

    def truth_forecaster(obs):  # a "model" that repeats the last observation
        return [ground_truth_forecast(np.repeat(o[-1:], fcfg.horizon, 0)) for o in obs]

    res = evaluate_scenario(rec, sc, truth_forecaster, model.cfg, EvalConfig())
    names = {(o.method, o.n_com) for o in res.outcomes}
    for key in [("ego", 0), ("randTraj", 0), ("rand", 1), ("ego+all", 3), ("ego*", 0), ("oracle", 0),
                ("ego+concern", 1), ("ego+concern", 3), ("ego+concern+uncertainty", 2)]:
        assert key in names
    assert res.collides.any()  # the stopped car ahead is hit by the fast candidates
    by = {(o.method, o.n_com): o for o in res.outcomes}
    assert by[("ego", 0)].bytes == 0 and by[("ego+all", 3)].links == len(sc.comm)
    # The oracle ranks a non-colliding candidate first.
    assert not res.collides[by[("oracle", 0)].ranking[0]]
    noisy = evaluate_scenario(rec, sc, truth_forecaster, model.cfg,
                              EvalConfig(pose_noise_m=0.2, pose_noise_deg=0.2, latency_ms=100))
    assert len(noisy.outcomes) == len(res.outcomes)


def test_aggregate_by_hand():
    collides = np.array([True, False, False, True])
    a = ScenarioResult(("s", "r", 1, "e"), collides, 1, (
        MethodOutcome("ego", 0, np.array([0, 1, 2, 3]), 0, 0),
        MethodOutcome("ego+concern", 1, np.array([1, 0, 2, 3]), 1, 20),
    ))
    b = ScenarioResult(("s", "r", 2, "e"), collides, 1, (
        MethodOutcome("ego", 0, np.array([1, 2, 0, 3]), 0, 0),
        MethodOutcome("ego+concern", 1, np.array([3, 0, 1, 2]), 0, 4),
    ))
    rows = {(r.method, r.n_com): r for r in aggregate([a, b])}
    # ego: top-1 collides in a, not in b -> 50%; ego+concern: not in a, yes in b -> 50%.
    assert rows[("ego", 0)].top1 == 50.0 and rows[("ego+concern", 1)].top1_rel == 100.0
    # top-10 (all 4 candidates here): 2 of 4 collide in each -> 50%.
    assert rows[("ego", 0)].top10 == 50.0
    assert rows[("ego+concern", 1)].links == 0.5 and rows[("ego+concern", 1)].bytes == 12.0
    assert "[5.8]" in markdown(list(rows.values()))


def test_truth_forecaster_diagnostic(hidden_pedestrian):
    import pytest

    from cobev.scenarios.windows import WindowConfig, make_scenario

    rec = hidden_pedestrian()
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    res = evaluate_scenario(rec, sc, None, ForecastConfig(), EvalConfig(forecaster="truth"))
    assert 0 < res.collides.sum() < 64  # the pedestrian steps into some candidates' way
    by = {(o.method, o.n_com): o for o in res.outcomes}
    # With its true future observation the ego sees the pedestrian once it steps out from
    # behind the truck, so no top-10 candidate of ego (or of the oracle) collides.
    for key in (("ego", 0), ("oracle", 0), ("ego+concern", 1)):
        assert not res.collides[by[key].ranking[:10]].any(), key
    with pytest.raises(ValueError, match="forecaster"):
        EvalConfig(forecaster="crystal-ball")
