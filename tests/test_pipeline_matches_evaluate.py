"""The dashboard's pipeline and `cobev evaluate` give the same decisions on the same scenario."""

from __future__ import annotations

import pytest

from cobev.evaluation.scenario import EvalConfig, evaluate_scenario, model_forecaster
from cobev.forecast import load_forecaster
from cobev.pipeline import PipelineSettings, run_scenario
from cobev.scenarios.windows import WindowConfig, make_scenario


@pytest.mark.parametrize("supporter", [True, False])
def test_modes_agree_with_table1_rows(hidden_pedestrian, supporter):
    rec = hidden_pedestrian(supporter=supporter)
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    model, _ = load_forecaster()
    table = evaluate_scenario(rec, sc, model_forecaster(model), model.cfg, EvalConfig())
    assert 0 < table.collides.sum() < len(table.collides)  # rankings matter here
    rows = {(o.method, o.n_com): o for o in table.outcomes}
    k = len(sc.comm)
    pairs = {"ego": ("ego", 0), "naive": ("ego+all", 3), "selective": ("ego+concern", k),
             "uncertainty": ("ego+concern+uncertainty", k), "ego*": ("ego*", 0)}
    res = run_scenario(rec, None, sc, PipelineSettings(forecaster="cnn"))
    for mode, key in pairs.items():
        row = rows[key]
        expected = {kk: float(table.collides[row.ranking[:kk]].mean()) for kk in (1, 10)}
        got = res.outcomes[mode]
        assert got.topk_collision == pytest.approx(expected), mode
        assert (got.links, got.bytes) == (row.links, row.bytes), mode
