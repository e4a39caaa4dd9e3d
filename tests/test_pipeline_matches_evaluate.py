"""The dashboard's modes and `cobev evaluate`'s Table 1 rows are the same registered methods of one
pipeline: on the same scenario they give the same decisions."""

from __future__ import annotations

import pytest

from cobev.evaluation.scenario import evaluate_scenario
from cobev.pipeline import MODE_METHODS, PipelineSettings, run_scenario
from cobev.scenarios.windows import WindowConfig, make_scenario


@pytest.mark.parametrize("supporter", [True, False])
def test_modes_agree_with_table1_rows(hidden_pedestrian, supporter):
    rec = hidden_pedestrian(supporter=supporter)
    sc = make_scenario(rec, 30, 0, WindowConfig(), seed=0)
    settings = PipelineSettings(forecaster="cnn")
    table = evaluate_scenario(rec, sc, settings)
    assert 0 < table.colliding.sum() < len(table.colliding)  # rankings matter here
    res = run_scenario(rec, None, sc, settings)
    for mode, outcome in res.outcomes.items():
        row = table.methods[MODE_METHODS[mode](len(sc.comm))]
        expected = {k: float(table.colliding[row.ranking[:k]].mean()) for k in (1, 10)}
        assert outcome.topk_collision == pytest.approx(expected), mode
        assert (outcome.links, outcome.bytes) == (len(row.links), row.bytes), mode
